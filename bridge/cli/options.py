"""The options that several commands take, and what they turn into: the configuration overrides
(--controller, --switching, --plant, --rate), the CAN bus (--can, --can-log), the clock (--lockstep,
--speedup), --realtime-priority, --quiet."""

from __future__ import annotations

import argparse
import contextlib
import sys

from bridge.cli.common import UsageError


def _overrides(args) -> dict:
    ov = {}
    if getattr(args, "controller", None):
        ov["autopilot.controller"] = args.controller
    if getattr(args, "switching", None):
        if args.controller == "hosmc":
            raise UsageError("--switching applies to the paper's controllers (smc_paper, hosmc_paper)")
        # only the active controller reads its own switching parameter
        ov["autopilot.smc_paper.switching"] = args.switching
        ov["autopilot.hosmc_paper.switching"] = args.switching
    if getattr(args, "plant", None):
        ov["plant.model"] = args.plant
    if getattr(args, "rate", None) is not None:
        ov["autopilot.rate_hz"] = args.rate
    return ov


def _bus(args):
    from bridge.bus.canbus import parse_bus_spec

    return parse_bus_spec(args.can) if getattr(args, "can", None) else None


def _clock(args):
    from autopilot.scheduler import LockstepClock, WallClock

    return LockstepClock() if args.lockstep else WallClock(args.speedup)


PRIORITY_HELP = ("a paced run's loop under SCHED_FIFO N (Linux, 1-99; needs root, CAP_SYS_NICE or `ulimit -r N`), "
                 "so that other processes cannot delay its ticks; refused with --lockstep (default: normal priority)")


def _priority(args):
    """--realtime-priority N, checked before anything opens: the run's RealtimePriority."""
    from bridge.harness.priority import RealtimePriority

    n = getattr(args, "realtime_priority", None)
    if n is not None and getattr(args, "lockstep", False):
        raise UsageError(f"--realtime-priority {n} --lockstep: a lockstep run never waits, so under SCHED_FIFO it "
                         "would hold a core; real-time priority is for paced runs (--speedup X)")
    try:
        return RealtimePriority(n)
    except ValueError as e:
        raise UsageError(str(e)) from None


@contextlib.contextmanager
def _prioritised(prio, quiet: bool = False):
    """`prio` for the block, saying what came of it: a refusal always (one line on stderr), a grant
    unless quiet."""
    with prio:
        if prio.priority is not None:
            if not prio.granted:
                print(f"auvemu: --realtime-priority {prio.priority}: {prio.reason}", file=sys.stderr, flush=True)
            elif not quiet:
                print(f"auvemu: loop under {prio.describe()}", flush=True)
        yield prio


PLANTS = ("linear", "nps_auv2")
RATE_HELP = "control loop rate, 10-400 Hz (default: the mission's or configuration's; 50)"


def _quiet_option(p: argparse.ArgumentParser) -> None:
    from bridge.tools.progress import quiet_option

    quiet_option(p)


def _mission_run_options(p: argparse.ArgumentParser, registry) -> None:
    p.add_argument("--config", metavar="FILE", help="a configuration file under the mission (default: the embedded "
                                                    "one, written out in config/default.yaml)")
    p.add_argument("--controller", choices=sorted(registry),
                   help="the heading controller (default: the mission's; hosmc)")
    p.add_argument("--switching", choices=("sign", "sat"),
                   help="the switching function of smc_paper or hosmc_paper: sign as printed, or the boundary layer "
                        "sat (default: the mission's; sign)")
    p.add_argument("--plant", choices=PLANTS, help="the plant model (default: the mission's; nps_auv2)")
    p.add_argument("--rate", type=int, metavar="HZ", help=RATE_HELP)


def _can_options(p: argparse.ArgumentParser, required: bool = False) -> None:
    p.add_argument("--can", metavar="INTERFACE:CHANNEL", required=required,
                   help="the CAN bus: virtual[:NAME] (in-process), mcast:N (CAN over UDP multicast 239.65.82.N, "
                        "as ArduPilot SITL and the DroneCAN GUI tool; on loopback), remote:ws://127.0.0.1:PORT/ "
                        "(python-can-remote), socketcan:can0, slcan:/dev/ttyACM0, or memory (no CAN framing)"
                        + ("" if required else " (default: the configuration's; loopback)"))
    p.add_argument("--can-log", metavar="FILE", help="write every frame (.log candump, .asc, .blf or .csv); "
                                                   "timestamps are simulated time (default: none)")
