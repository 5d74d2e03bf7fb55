"""`auvemu plant` and `auvemu autopilot`: the vehicle in two processes over one CAN bus
(bridge/harness/split.py; docs/dronecan.md, 'Two processes over one bus')."""

from __future__ import annotations

import argparse
import json

from bridge.cli.common import UsageError, _mission_path
from bridge.cli.options import (PLANTS, PRIORITY_HELP, RATE_HELP, _bus, _can_options, _clock, _overrides, _priority,
                                _prioritised)


def _split_config(args):
    from bridge.files import config

    mission = _mission_path(args.mission) if args.mission else None
    return config.load(config=args.config, mission=mission, overrides=_overrides(args))


def _duration(args, cfg) -> float | None:
    """--duration, else the mission's; None (until Ctrl-C, as a hardware-in-the-loop rig runs) without either."""
    if args.duration is not None:
        return args.duration
    if cfg.duration_s is not None:
        return cfg.duration_s
    if cfg.mission.items:
        return cfg.mission_duration_s
    return None


def _run_split(cls, args, peer: str):
    import signal

    prio = _priority(args)
    cfg = _split_config(args)
    bus = _bus(args) or cfg.bus
    if args.lockstep and not bus.in_memory and not bus.split_lockstep:
        raise UsageError(f"--lockstep --can {bus}: two processes keep lockstep only on a bus that delivers every "
                         f"frame in order (remote:ws://HOST:PORT/, socketcan:IFACE, slcan:PORT); on {bus.interface} "
                         "run both paced (--speedup X)")
    duration = _duration(args, cfg)  # every usage error before the bus opens
    proc = cls(cfg, bus, lockstep=args.lockstep, clock=_clock(args), can_log=args.can_log,
               startup_wait_s=args.wait)

    def stop(signum, frame):  # Ctrl-C, SIGTERM: the run ends after its tick, and reports
        if args.lockstep and proc.scheduler.tick == 0:  # still waiting for its peer: nothing to report
            raise KeyboardInterrupt
        proc.scheduler.request_stop()

    old = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with _prioritised(prio, quiet=True):
            proc.run(duration)
    except TimeoutError as e:
        raise UsageError(f"lockstep: {e}; is `auvemu {peer} --lockstep` running on the same bus?") from None
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    return proc


def cmd_plant(args) -> int:
    from bridge.files.runlog import write_csv
    from bridge.harness.split import PlantProcess

    proc = _run_split(PlantProcess, args, "autopilot")
    if args.log:
        write_csv(args.log, proc.recorder.rows)
    print(json.dumps(proc.report(), allow_nan=False, indent=None if args.json else 2))
    return 0


def cmd_autopilot(args) -> int:
    from bridge.harness.split import AutopilotProcess

    proc = _run_split(AutopilotProcess, args, "plant")
    print(json.dumps(proc.report(), allow_nan=False, indent=None if args.json else 2))
    return 0


PROCESSES = {  # name -> (what runs it, what it does)
    "plant": (cmd_plant, "run the plant and its servo, ESC and navigation nodes on a CAN bus"),
    "autopilot": (cmd_autopilot, "run the firmware on a CAN bus"),
}


def register(sub, name: str) -> None:
    from autopilot.control.selection import REGISTRY

    func, text = PROCESSES[name]
    sp = sub.add_parser(name, help=text, usage=f"auvemu {name} --can INTERFACE:CHANNEL [options]",
                        description=text[0].upper() + text[1:] + "; prints a JSON report at the end. Start the autopilot first, then "
                                           "the plant, with the same mission (docs/dronecan.md, "
                                           "'Two processes over one bus').")
    sp.add_argument("--mission", metavar="FILE", help="the mission file or shipped name; both processes should "
                                                      "load the same (default: none)")
    sp.add_argument("--config", metavar="FILE", help="a configuration file under the mission (default: the "
                                                     "embedded one)")
    if name == "autopilot":
        sp.add_argument("--controller", choices=sorted(REGISTRY),
                        help="the heading controller (default: the mission's; hosmc)")
        sp.add_argument("--switching", choices=("sign", "sat"),
                        help="the switching function of smc_paper or hosmc_paper (default: the mission's; sign)")
    else:  # the plant process runs no controller; accepted so that both take the same options
        sp.add_argument("--controller", choices=sorted(REGISTRY), help=argparse.SUPPRESS)
        sp.add_argument("--switching", choices=("sign", "sat"), help=argparse.SUPPRESS)
    sp.add_argument("--plant", choices=PLANTS, help="the plant model (default: the mission's; nps_auv2)")
    sp.add_argument("--rate", type=int, metavar="HZ", help=RATE_HELP)
    pace = sp.add_mutually_exclusive_group()
    pace.add_argument("--lockstep", action="store_true",
                      help="plant and autopilot advance tick by tick together (the plant is the time master)")
    pace.add_argument("--speedup", type=float, default=1.0, metavar="X",
                      help="wall-clock pacing, X times real time (default %(default)g)")
    sp.add_argument("--duration", type=float, metavar="S",
                    help="simulated seconds (default: the mission's; without a mission, until Ctrl-C or SIGTERM, "
                         "which end the run and print its report)")
    sp.add_argument("--realtime-priority", type=int, metavar="N", help=PRIORITY_HELP)
    sp.add_argument("--wait", type=float, default=30.0, metavar="S",
                    help="lockstep: how long to wait for the other process at start (default %(default)g s)")
    sp.add_argument("--json", action="store_true", help="the report as one JSON line (default: indented)")
    if name == "plant":
        sp.add_argument("--log", metavar="CSV", help="write the plant's full-rate log (default: none)")
    _can_options(sp, required=True)
    sp.set_defaults(func=func)
