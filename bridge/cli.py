"""The `auvemu` command.

Every user error (a bad configuration key, an unreadable file, an impossible option) ends in one
line on stderr, `auvemu: error: ...`, and exit status 2; nothing is half-written. Set
AUVEMU_DEBUG=1 to get a traceback for an unexpected failure, which is always a bug.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
from pathlib import Path

# The firmware's linear algebra is on 4×4 matrices at design time; a BLAS thread pool only adds
# threads that spin on this 2-core class of machine and disturb the loop's timing.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from bridge.files.text import counted  # noqa: E402  (after the environment above)

EXIT_USAGE = 2
EXIT_BUG = 3


class UsageError(Exception):
    pass


# options that must be finite and positive (or, zero_ok, not negative): (attribute, flag, what it is, zero_ok)
POSITIVE_OPTIONS = (("speedup", "--speedup", "times real time", False),
                    ("duration", "--duration", "simulated seconds", False), ("wait", "--wait", "seconds", False),
                    ("realtime", "--realtime", "seconds (0 skips the run)", True),
                    ("log_download", "--log-download", "megabytes (0 skips the download)", True),
                    ("repeats", "--repeats", "runs per figure", False))


def check_options(args) -> None:
    """The numeric options argparse cannot judge: NaN, infinities, zero and negative values."""
    for attr, flag, what, zero_ok in POSITIVE_OPTIONS:
        x = getattr(args, attr, None)
        if x is None:
            continue
        if not (math.isfinite(x) and (x >= 0 if zero_ok else x > 0)):
            raise UsageError(f"{flag} {x:g}: expected a finite number {'≥' if zero_ok else '>'} 0 of {what}")


def _log_directory(path: str | None) -> None:
    """Refuse a --log-dir that could not hold the run's logs, before anything opens and without
    writing anything: an existing one must be a writable directory; a missing one, made by the
    run, needs its nearest existing parent to be one."""
    if path is None:
        return
    p = Path(path)
    if p.exists():
        if not p.is_dir():
            raise UsageError(f"--log-dir {path}: is a file; expected a directory for the run's logs")
        if not os.access(p, os.W_OK | os.X_OK):
            raise UsageError(f"--log-dir {path}: the directory cannot be written")
        return
    parent = p.absolute().parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise UsageError(f"--log-dir {path}: cannot be made: {parent} is a file, not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"--log-dir {path}: cannot be made: {parent} cannot be written")


def _logs_opened(emus, owner=None) -> None:
    """After start-up, before the first tick: a --log-dir the system refused to make (which the
    checks above cannot foresee, e.g. under /proc, or as root) stops the run, closed, as a usage
    error; a vehicle run through the API would go on without its logs and say so."""
    for emu in emus:
        if emu.log_failures:
            path, reason = next(iter(emu.log_failures.items()))
            (owner or emu).close()
            raise UsageError(f"--log-dir {path}: {reason}")


def _writable_output(path: str, flag: str, in_place: bool = True) -> None:
    """Refuse an output that cannot be written, before a long run: its directory missing, or not
    writable. An output written in place (a plot, a frame log) may also be an existing writable
    file in a read-only directory; one written atomically (a temporary file renamed) may not."""
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{flag} {path}: is a directory; expected a file name")
    if in_place and p.exists():
        if not os.access(p, os.W_OK):
            raise UsageError(f"{flag} {path}: the file cannot be written")
        return
    parent = p.resolve().parent
    if not parent.is_dir():
        raise UsageError(f"{flag} {path}: no such directory {parent}")
    if not os.access(parent, os.W_OK):
        raise UsageError(f"{flag} {path}: cannot write in {parent}")


def _mission_path(arg: str) -> Path:
    """A mission file: the path as given, else a shipped mission by its name (paper_step, or
    paper_step.yaml), wherever auvemu is installed."""
    from bridge.files.shipped import path_or_shipped

    try:
        return path_or_shipped(arg, "missions", "mission")
    except ValueError as e:
        raise UsageError(str(e)) from None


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


def cmd_convert(src: str, dst: str, home: tuple[float, float] | None) -> int:
    from bridge.files import config
    from bridge.files.mission import MissionFileError, kind_of, render
    from bridge.files.atomic import atomic_write

    if Path(dst).resolve() == Path(src).resolve():
        raise UsageError(f"mission convert: {dst} is the input file; a conversion keeps only the mission's items "
                         "and home, so write it to another file")
    try:
        kind_of(dst)
        mission, file_home = config.read_mission(src)
    except MissionFileError as e:
        raise UsageError(str(e)) from None
    defaults = config.load()
    home = home or file_home or (defaults.home_lat_deg, defaults.home_lon_deg)
    try:
        atomic_write(dst, render(mission, kind_of(dst), home))
    except MissionFileError as e:  # e.g. a north/east waypoint that has no latitude from this home
        raise UsageError(f"{src}: {e} (writing {dst})") from None
    except OSError as e:
        raise UsageError(f"{dst}: cannot write: {e.strerror or e}") from None
    lost = _not_held(src, kind_of(src), kind_of(dst), file_home is not None, bool(mission.name))
    if lost:
        print(f"auvemu: warning: {dst}: {HOLDS[kind_of(dst)]}; not written: {', '.join(lost)}", file=sys.stderr)
    print(f"wrote {len(mission.items)} items to {dst}")
    return 0


# what `mission convert` writes in each format
HOLDS = {
    "yaml": "a converted YAML mission holds the mission's name, home and items only",
    "plan": "a QGroundControl .plan holds a mission's name, home and items only",
    "wpl": "a WPL 110 file holds a mission's items only (its waypoints as latitude/longitude), no name or home",
}


def _not_held(src: str, src_kind: str, dst_kind: str, src_has_home: bool, src_has_name: bool) -> list[str]:
    """What the source mission file says that the output format cannot hold: a YAML mission's other
    top-level keys (environment, plant, seed, initial, events, ...), and the name and home in a
    WPL file."""
    from bridge.files import config

    held = {"items", "home", "name"} if dst_kind != "wpl" else {"items"}
    if src_kind != "yaml":  # a .plan or WPL file holds nothing but items and (a .plan) name and home
        return sorted({"home"} - held if src_has_home else set()) + sorted({"name"} - held if src_has_name else set())
    layer = config.load_layer(src)  # read once already, without an error
    said = set(layer.tree) | ({"autopilot"} if layer.params else set()) | ({"events"} if layer.events else set())
    if layer.items:
        said.add("items")
    return sorted(said - held)


def cmd_mission(args) -> int:
    from bridge.files import config
    from bridge.files.runlog import write_csv
    from bridge.tools import progress
    from bridge.tools.report import summary_lines
    from bridge.harness.runner import run_mission

    if args.file == "convert":
        if len(args.extra) != 2:
            raise UsageError("mission convert: expected IN and OUT files (.yaml, .plan or .waypoints)")
        src = args.extra[0]
        if "/" not in src and not Path(src).exists():  # a shipped mission's name
            src = str(_mission_path(src))
        return cmd_convert(src, args.extra[1], None)
    if args.extra:
        raise UsageError(f"mission: unexpected arguments {' '.join(args.extra)}")

    path = _mission_path(args.file)
    for value, flag, in_place in ((args.plot, "--plot", True), (args.log, "--log", False),
                                  (args.can_log, "--can-log", True)):
        if value:
            _writable_output(value, flag, in_place)
    cfg = config.load(config=args.config, mission=path, overrides=_overrides(args))
    if not cfg.mission.items and cfg.duration_s is None:
        raise UsageError(f"{path}: items: the mission has no items and no duration_s, so there is nothing to run; "
                         "expected at least one heading, waypoint, speed or hold item, or duration_s")
    with progress.SimBar(f"mission {cfg.name}", quiet=args.quiet) as bar:
        run = run_mission(cfg, can_log=args.can_log, bus=_bus(args), progress=bar if bar.active else None)
        if run.finished:
            bar.finish()
    if args.log:
        write_csv(args.log, run.sim.recorder.rows)
    if args.plot:
        _plot_report(args.plot, run.report, run.sim, cfg)
    if args.json:
        print(json.dumps(run.report, allow_nan=False))
    else:
        print("\n".join(summary_lines(run.report)))
        if not run.finished and not run.report.get("diverged"):  # why the report's "not completed" line
            print(f"mission     stopped by its max_duration_s ({cfg.max_duration_s:g} s)")
        for label, path in (("log", args.log), ("plot", args.plot), ("CAN log", args.can_log)):
            if path:
                print(f"{label:<11} {path}")
    return 0


def _plot_report(path: str, report: dict, sim, cfg) -> None:
    """The run's time plots (and its track, with waypoints) as `auvemu mission --plot` draws them."""
    from bridge.tools.report import plot_run

    wps = [dict(w, default_radius_m=sim.params["GUID_WP_RADIUS"]) for w in report.get("waypoints") or []]
    plot_run(path, sim.recorder.columns(), f"{cfg.name}: {report['controller']} on {cfg.plant_name}", wps or None,
             (cfg.initial.north_m, cfg.initial.east_m))


CHATTERS_HF_SHARE = 0.4  # compare --plot draws a rudder with more of its power above 1 Hz as the band it sweeps
COMPARE_SET = (
    ("smc_paper", "sign"), ("smc_paper", "sat"), ("hosmc_paper", "sign"), ("hosmc_paper", "sat"), ("hosmc", None),
)


def cmd_compare(args) -> int:
    from bridge.files import config
    from bridge.tools import progress
    from bridge.harness.runner import run_mission
    from bridge.tools.report import compare_lines, plot_compare

    path = _mission_path(args.file)
    if args.plot:
        _writable_output(args.plot, "--plot")
    sensors = config.nav_overrides(args.sensors) if args.sensors != "mission" else {}
    runs = []
    with progress.SimBar("compare", quiet=args.quiet) as bar:
        for i, (ctl, sw) in enumerate(COMPARE_SET):
            ov = {"autopilot.controller": ctl, **sensors}
            if sw:
                ov[f"autopilot.{ctl}.switching"] = sw
            if args.plant:
                ov["plant.model"] = args.plant
            if args.rate is not None:
                ov["autopilot.rate_hz"] = args.rate
            cfg = config.load(config=args.config, mission=path, overrides=ov)
            label = f"compare: {ctl}{f' ({sw})' if sw else ''}, {i + 1} of {len(COMPARE_SET)}"
            hook = (lambda now, end, i=i, label=label: bar(i * end + now, len(COMPARE_SET) * end, label)) \
                if bar.active else None
            runs.append(run_mission(cfg, progress=hook))
    if args.json:
        print(json.dumps({"mission": runs[0].report["mission"], "runs": [r.report for r in runs]}, allow_nan=False))
    else:
        print("\n".join(compare_lines(runs, sensors=args.sensors)))
    if args.plot:
        plot_compare(args.plot, [(r.report["controller"], r.columns,
                                  any(m["rudder_hf_power_share"] > CHATTERS_HF_SHARE for m in r.report["legs"])) for r in runs],
                     f"{runs[0].report['mission']}: controllers compared on {runs[0].report['plant']}")
        if not args.json:
            print(f"\nplot {args.plot}")
    return 0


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


def _split_config(args):
    from bridge.files import config

    mission = _mission_path(args.mission) if args.mission else None
    return config.load(config=args.config, mission=mission, overrides=_overrides(args))


def _duration(args, cfg) -> float:
    if args.duration is not None:
        return args.duration
    if cfg.duration_s is not None:
        return cfg.duration_s
    if cfg.mission.items:
        return cfg.mission_duration_s
    raise UsageError("give --duration S, or a --mission with legs")


def _run_split(cls, args, peer: str):
    prio = _priority(args)
    cfg = _split_config(args)
    bus = _bus(args) or cfg.bus
    if args.lockstep and not bus.in_memory and not bus.split_lockstep:
        raise UsageError(f"--lockstep --can {bus}: two processes keep lockstep only on a bus that delivers every "
                         f"frame in order (remote:ws://HOST:PORT/, socketcan:IFACE, slcan:PORT); on {bus.interface} "
                         "run both paced (--speedup X)")
    proc = cls(cfg, bus, lockstep=args.lockstep, clock=_clock(args), can_log=args.can_log,
               startup_wait_s=args.wait)
    try:
        with _prioritised(prio, quiet=True):
            proc.run(_duration(args, cfg))
    except TimeoutError as e:
        raise UsageError(f"lockstep: {e}; is `auvemu {peer} --lockstep` running on the same bus?") from None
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


STATUS_WIDTH = 100  # the console's status line never exceeds this (docs/ground-stations.md, "The console")


def _angle(rad: float | None) -> str:
    return "---.-°" if rad is None else f"{round(math.degrees(rad), 1) % 360:05.1f}°"


def status_line(now_s: float, mode: str, armed: bool, heading_rad: float | None, setpoint_rad: float | None,
                rudder_rad: float, lost: list[str], overruns: int, p99_s: float | None,
                gcs_age_s: float | None) -> str:
    """The status line of `auvemu run`, at most STATUS_WIDTH columns whatever the state:

        time  mode  armed  hdg (estimated heading)  sp (setpoint)  rud (rudder command)
        nodes ok | LOST rud,esc,nav (bus nodes lost)   loop ok P99 | loop N over (overruns)
        gcs AGE (since the last ground-station HEARTBEAT) | gcs none
    """
    t = f"{now_s:7.1f}s" if now_s < 99999.95 else f"{now_s:7.0f}s"
    names = {"rudder": "rud"}
    nodes = "nodes ok" if not lost else "LOST " + ("all" if len(lost) >= 3 else ",".join(names.get(r, r) for r in lost))
    if overruns:
        loop = f"loop {overruns if overruns < 1000 else '999+'} over"
    elif p99_s is None:
        loop = "loop ok"
    else:
        ms = p99_s * 1e3
        loop = f"loop ok {ms:.2f}ms" if ms < 9.995 else f"loop ok {min(ms, 999):.0f}ms"
    if gcs_age_s is None:
        gcs = "gcs none"
    elif gcs_age_s < 9.95:
        gcs = f"gcs {gcs_age_s:.1f}s"
    else:
        gcs = f"gcs {gcs_age_s:.0f}s" if gcs_age_s < 999.5 else "gcs old"
    return (f"{t} {mode:<12} {'ARMED' if armed else 'disarmed':<8} hdg {_angle(heading_rad)} sp {_angle(setpoint_rad)} "
            f"rud {math.degrees(rudder_rad):+5.1f}° {nodes} {loop} {gcs}")


def _status_line(emu) -> str:
    fw = emu.firmware
    st = fw.status
    est = st.est
    sched = emu.sim.scheduler
    last = fw.gcs_last_heartbeat_s
    return status_line(
        emu.now_s, fw.mode.name, fw.armed, est.psi if est is not None and est.valid else None, st.setpoint_rad,
        st.rudder_cmd_rad, [n.role for n in fw.health.failing()], sched.overruns,
        sched.tick_period_error.percentile(99) if sched.clock.paced else None,
        None if last is None else max(0.0, emu.now_s - last))


def banner_lines(emu, mission_arg: str | None) -> list[str]:
    """What `auvemu run` says at start beyond its endpoints: the parameter file and the mission
    store in use, and what they changed: a stored parameter file silently changing the controller
    was a newcomer's surprise."""
    from autopilot.params import Params

    lines = []
    store = emu.store
    if store.path is None:
        lines.append("parameters: not kept (--params none); the configuration's values")
    elif not store.path.exists():
        lines.append(f"parameters: none stored in {store.path}; values set from a ground station will be kept there")
    else:
        table = Params()
        changed = {n: v for n, v in store.values.items() if emu.cfg.params.get(n) != v}
        shown = ", ".join(f"{n} {table.definition(n).display(v)}" for n, v in changed.items())
        same = len(store.values) - len(changed)
        also = f" ({same} more stored at the configuration's value)" if same else ""
        if not changed:
            lines.append(f"parameters: {store.path}: no stored value differs from the configuration{also}")
        elif len(changed) <= 6:
            lines.append(f"parameters: {store.path} changes {len(changed)} from the configuration: {shown}{also}")
        else:
            lines.append(f"parameters: {store.path} changes {len(changed)} from the configuration{also}; "
                         f"auvemu params list --params {store.path} shows them")
    ms = emu.mission_store
    where = "uploads are not kept (--mission-store none)" if ms.path is None else f"uploads are kept in {ms.path}"
    items = len(emu.cfg.mission.items)
    if mission_arg:
        lines.append(f"mission: {emu.cfg.items_source} ({items} items); {where}")
    elif ms.path is not None and emu.cfg.items_source == str(ms.path):
        lines.append(f"mission: {ms.path}, the stored mission ({items} items); {where}")
    elif items:
        lines.append(f"mission: {emu.cfg.items_source} ({items} items); {where}")
    else:
        lines.append(f"mission: none loaded; {where}")
    return lines


def _loop_summary(s: dict, speedup: float = 1.0) -> str:
    """The real-time record of a paced run, in one line (Scheduler.realtime_summary, or a fleet's
    Fleet.realtime_summary, whose control budget names the vehicle that came nearest to it)."""
    ctl = s["budgets"].get("control")
    wall = "" if speedup == 1.0 else f" (wall time at {speedup:g}x)"
    who = f" ({ctl['vehicle']})" if ctl and "vehicle" in ctl else ""
    budget = (f"; control at most {ctl['max_ms']:.2f} ms{who} of its {ctl['budget_ms']:g} ms budget{wall}"
              if ctl else "")
    at = s["worst_start_error_at_s"]
    worst = f", worst tick start {s['worst_start_error_ms']:.2f} ms off at {at:.2f} s" if at is not None else ""
    tasks = f", {counted(s['task_overruns'], 'task')} over budget" if "task_overruns" in s else ""
    return (f"loop {counted(s['ticks'], 'tick')}, {counted(s['overruns'], 'overrun')} "
            f"({counted(s['late_ticks'], 'late tick')}{tasks}){worst}, "
            f"longest tick {s['longest_tick_ms']:.2f} ms of a {s['period_ms']:g} ms period{budget}")


class ConsoleFeed:
    """What a ground station gets as STATUSTEXT, for the console of `auvemu run`: the firmware's
    events and the vehicle's own texts (refusals, protocol notices), new ones in time order."""

    def __init__(self, emu) -> None:
        self.logs = (emu.firmware.events, emu.vehicle.texts)
        self.seen = [0, 0]

    def lines(self, prefix: str = "") -> list[str]:
        """New texts, in time order; `prefix`: the vehicle's name, in a fleet."""
        new = []
        for i, log in enumerate(self.logs):
            new.extend(log.since(self.seen[i]))
            self.seen[i] = log.total
        name = f"{prefix:<10} " if prefix else ""
        return [f"{e.t:8.2f} s  {name}{e.severity.upper():<9} {e.text}" for e in sorted(new, key=lambda e: e.t)]


def cmd_run(args) -> int:
    if args.signing_passphrase is not None:
        try:
            args.signing_passphrase.encode("utf-8")
        except UnicodeEncodeError:
            raise UsageError("--signing-passphrase: not valid UTF-8 text; expected the passphrase as text "
                             "(its SHA-256 is the key)") from None
    fleet = args.vehicles is not None or args.fleet is not None
    if args.base_port is not None and not fleet:
        raise UsageError(f"--base-port {args.base_port}: applies to a fleet (--vehicles N or --fleet FILE); "
                         "one vehicle takes its endpoints from --mavlink")
    if (args.json or args.plot) and not args.mission and not fleet:
        raise UsageError(f"{'--json' if args.json else '--plot'} reports on a mission: give --mission FILE too")
    if args.plot and not fleet:
        _writable_output(args.plot, "--plot")
    _log_directory(args.log_dir)
    run = _run_fleet if fleet else _run_vehicle
    real_stdout = sys.stdout
    if not args.json:
        return run(args, real_stdout)
    with contextlib.redirect_stdout(sys.stderr):  # stdout carries the report alone
        return run(args, real_stdout)


def _run_vehicle(args, real_stdout) -> int:
    import signal

    from autopilot.scheduler import Task, rate_at_most
    from bridge.harness.emulator import DEFAULT_ENDPOINTS, Emulator
    from bridge.tools import progress
    from bridge.mavlink.links import LinkError
    from bridge.files.mission import MissionFileError
    from bridge.files.params import ParamFileError

    endpoints = []
    for url in args.mavlink or ["default"]:
        endpoints.extend(DEFAULT_ENDPOINTS if url == "default" else [url])
    overrides = _overrides(args)
    prio = _priority(args)
    from bridge.files.params import checked_suffix

    try:
        if args.params not in (None, "none"):
            checked_suffix(args.params, "--params")  # the suffix names the format the file is kept in
        emu = Emulator(args.config, _mission_path(args.mission) if args.mission else None, overrides,
                       mavlink=endpoints, speedup=None if args.lockstep else args.speedup,
                       params_file=_kept(args.params, "auvemu.parm"), log_dir=args.log_dir,
                       bus=_bus(args), signing_passphrase=args.signing_passphrase, start_mission=args.start,
                       keep_log=bool(args.mission), can_log=args.can_log,
                       mission_file=_kept(args.mission_store, "auvemu-mission.plan"),
                       require_mission_items=bool(args.mission))
    except (LinkError, ParamFileError, MissionFileError) as e:
        raise UsageError(str(e)) from None
    _logs_opened([emu])
    stop = lambda *_: emu.stop()  # noqa: E731
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    every_s = 10.0 if args.lockstep else max(1.0, round(args.speedup))
    # in lockstep, a progress bar on a terminal (the console's lines print above it)
    bar = progress.SimBar("run", quiet=args.quiet or not args.lockstep, stdout=real_stdout)
    if not args.quiet:
        emu.add_task(Task("status_line", 1.0 / every_s if every_s > 1 else 1,
                          lambda t: bar.write(_status_line(emu))))
        feed = ConsoleFeed(emu)

        def console(now_s: float) -> None:
            for line in feed.lines():
                bar.write(line)

        emu.add_task(Task("console", rate_at_most(emu.sim.rate_hz, 10), console))
        print(f"auvemu: vehicle: system {emu.vehicle.sysid}, component {emu.vehicle.compid}, on "
              f"{', '.join(emu.addresses())}; "
              f"{'lockstep' if args.lockstep else f'{args.speedup:g}x real time'}; Ctrl-C stops", flush=True)
        for line in banner_lines(emu, args.mission):
            print(f"auvemu: {line}", flush=True)
    try:
        with bar, _prioritised(prio, quiet=args.quiet):
            emu.run(args.duration, progress=bar if bar.active else None)
    finally:
        emu.close()
    if not args.quiet:
        saved = f"; parameters in {emu.store.path}" if emu.store.path and emu.store.values else ""
        print(f"auvemu: stopped at {emu.now_s:.1f} s{saved}", flush=True)
        if emu.sim.scheduler.clock.paced:
            print(f"auvemu: {_loop_summary(emu.sim.scheduler.realtime_summary(), args.speedup)}", flush=True)
    if args.mission and emu.sim.recorder.rows:
        from bridge.tools.report import summary_lines
        from bridge.harness.runner import mission_report

        report, _ = mission_report(emu.sim, emu.cfg)
        if args.json:  # the report first: a plot that fails must not lose it
            print(json.dumps(report, allow_nan=False), file=real_stdout, flush=True)
        else:
            print("\n".join(summary_lines(report)), flush=True)
        if args.plot:
            _plot_report(args.plot, report, emu.sim, emu.cfg)
            print(f"{'plot':<11} {args.plot}")  # on stderr with --json
    return 0


def _kept(path: str | None, default: str) -> str | None:
    """A kept file's path from its option: the default when not given, None for 'none'."""
    if path is None:
        return default
    return None if path == "none" else path


def _fleet_path(arg: str) -> Path:
    """A fleet file: the path as given, else a shipped fleet by its name, wherever auvemu is installed."""
    from bridge.files.shipped import path_or_shipped

    try:
        return path_or_shipped(arg, "fleets", "fleet")
    except ValueError as e:
        raise UsageError(f"--fleet {e}") from None


def _fleet_status_line(name: str, emu) -> str:
    """One vehicle's compact status line."""
    fw = emu.firmware
    st = fw.status
    est = st.est
    hdg = _angle(est.psi if est is not None and est.valid else None)  # as the one-vehicle status line
    sp = _angle(st.setpoint_rad)
    nodes = "nodes ok" if fw.health.all_ok else "LOST " + ",".join(n.role for n in fw.health.failing())
    peers = sum(len(link.channels) for link in emu.vehicle.links[:1]) if emu.vehicle.links else 0
    return (f"{emu.now_s:8.1f} s  {name:<10} {fw.mode.name:<12} {'ARMED' if fw.armed else 'disarmed':<8} "
            f"hdg {hdg}  sp {sp}  rudder {math.degrees(st.rudder_cmd_rad):+5.1f}°  {nodes}  tcp {peers}")


def _fleet_line(fleet) -> str:
    sched = fleet.scheduler
    over = fleet.overruns
    loop = f"{sched.base_rate_hz} Hz {'ok' if not over else counted(over, 'overrun')}"
    if sched.clock.paced:
        loop += f" p99 {sched.tick_period_error.percentile(99) * 1e3:.2f} ms"
    r = fleet.routing()
    shared = ", ".join(f"{s.address} ({counted(len(s.link.channels), 'peer')})" for s in fleet.shared) \
        or "no shared endpoint"
    failed = f"  STOPPED {','.join(fleet.failed)}" if fleet.failed else ""
    return (f"{fleet.now_s:8.1f} s  {'fleet':<10} {len(fleet)} vehicles  loop {loop}  {shared}  "
            f"dropped {r.get('no_such_system', 0)} (to no system){failed}")


def _run_fleet(args, real_stdout) -> int:
    """`auvemu run --vehicles N` and `auvemu run --fleet FILE`: every vehicle on one clock, one
    shared ground-station endpoint (bridge/harness/fleet.py)."""
    import signal

    from autopilot.scheduler import Task, rate_at_most
    from bridge.files import fleet as fleetfile
    from bridge.files.mission import MissionFileError
    from bridge.files.params import ParamFileError
    from bridge.harness.fleet import Fleet
    from bridge.mavlink.links import LinkError

    if args.vehicles is not None and args.fleet is not None:
        raise UsageError(f"--vehicles {args.vehicles} --fleet {args.fleet}: give one (a fleet file lists its "
                         "vehicles; --vehicles N copies the configuration N times)")
    prio = _priority(args)
    fleet_file = _fleet_path(args.fleet) if args.fleet is not None else None
    mission = None
    if args.mission:
        if fleet_file is not None:
            raise UsageError(f"{fleet_file}: --mission {args.mission}: a fleet file gives each vehicle its mission "
                             "(mission: under each vehicle); remove --mission")
        mission = _mission_path(args.mission)
    shared = None
    if args.mavlink:
        shared = [u for url in args.mavlink for u in ((fleetfile.DEFAULT_GROUND_STATION,) if url == "default"
                                                       else (url,))]
    plan = fleetfile.plan(fleet_file, args.vehicles, config_file=args.config, mission=mission,
                          overrides=_overrides(args), params=_kept(args.params, "auvemu-{sysid}.parm"),
                          mission_store=_kept(args.mission_store, "auvemu-mission-{sysid}.plan"),
                          can_log=args.can_log, plot=args.plot, bus=_bus(args), base_port=args.base_port,
                          ground_station=shared)
    with_mission = [v for v in plan.vehicles if v.cfg.mission.items]
    if (args.json or args.plot) and not with_mission:
        raise UsageError(f"{'--json' if args.json else '--plot'} reports on missions: no vehicle of {plan.source} "
                         "has one (--mission FILE, or mission: in the fleet file)")
    for v in plan.vehicles:
        for path, flag in ((v.plot, "--plot"), (v.can_log, "--can-log")):
            if path:
                _writable_output(path, flag)
    try:
        fleet = Fleet(plan=plan, speedup=None if args.lockstep else args.speedup, log_dir=args.log_dir,
                      signing_passphrase=args.signing_passphrase, start_mission=args.start, keep_log=None,
                      isolate=True)
    except (LinkError, ParamFileError, MissionFileError) as e:
        raise UsageError(str(e)) from None
    _logs_opened(fleet.vehicles, fleet)
    stop = lambda *_: fleet.stop()  # noqa: E731
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    every_s = 10.0 if args.lockstep else max(1.0, round(args.speedup))
    if not args.quiet:
        def status(now_s: float) -> None:
            lines = [_fleet_status_line(n, emu) for n, emu in zip(fleet.names, fleet.vehicles) if n not in fleet.failed]
            print("\n".join([*lines, _fleet_line(fleet)]), flush=True)

        feeds = [(n, ConsoleFeed(emu)) for n, emu in zip(fleet.names, fleet.vehicles)]

        def console(now_s: float) -> None:  # every STATUSTEXT, prefixed with its vehicle's name
            for name, feed in feeds:
                for line in feed.lines(prefix=name):
                    print(line, flush=True)

        rate = fleet.scheduler.base_rate_hz
        fleet.add_task(Task("status_line", 1.0 / every_s if every_s > 1 else 1, status))
        fleet.add_task(Task("console", rate_at_most(rate, 10), console))
        for v, emu in zip(plan.vehicles, fleet.vehicles):
            print(f"auvemu: vehicle {v.name}: system {emu.vehicle.sysid}, component {emu.vehicle.compid}, on "
                  f"{', '.join(emu.addresses())}", flush=True)
        print(f"auvemu: fleet of {len(fleet)} ({plan.source}), shared "
              f"{', '.join(s.address for s in fleet.shared) or 'none'}; "
              f"{'lockstep' if args.lockstep else f'{args.speedup:g}x real time'}; Ctrl-C stops", flush=True)
    try:
        with _prioritised(prio, quiet=args.quiet):
            fleet.run(args.duration)
    finally:
        fleet.close()
    if not args.quiet:
        kept = [str(emu.store.path) for emu in fleet.vehicles if emu.store.path and emu.store.values]
        saved = f"; parameters in {', '.join(kept)}" if kept else ""
        print(f"auvemu: fleet stopped at {fleet.now_s:.1f} s{saved}", flush=True)
        if fleet.scheduler.clock.paced:
            print(f"auvemu: {_loop_summary(fleet.realtime_summary(), args.speedup)}", flush=True)
    if not with_mission:
        return 0
    from bridge.harness.runner import mission_report
    from bridge.tools.report import summary_lines

    reports = []
    for v, emu in zip(plan.vehicles, fleet.vehicles):
        if not v.cfg.mission.items or not emu.sim.recorder.rows:
            continue
        report, _ = mission_report(emu.sim, emu.cfg)
        reports.append((v, emu, report))
    if args.json:  # the reports first: a plot that fails must not lose them
        print(json.dumps({"fleet": plan.name, "source": plan.source, "routing": fleet.routing(),
                          "vehicles": [{"name": v.name, "sysid": v.sysid, "report": r} for v, _, r in reports]},
                         allow_nan=False), file=real_stdout, flush=True)
    else:
        for v, _, report in reports:
            print(f"\n{v.name} (system {v.sysid})", flush=True)
            print("\n".join(summary_lines(report)), flush=True)
    for v, emu, report in reports:
        if v.plot:
            _plot_report(v.plot, report, emu.sim, emu.cfg)
            print(f"{'plot':<11} {v.plot}")  # on stderr with --json
    return 0


def cmd_params(args) -> int:
    from autopilot.params import PARAMS, Params, node_id_problem
    from bridge.files import params as paramfile
    from bridge.files.atomic import atomic_write

    if args.action == "list":
        if args.file:
            raise UsageError(f"params list: unexpected argument {args.file}; the stored values come from --params FILE")
        stored = {}
        if args.params != "none":
            try:
                stored = paramfile.ParamStore(paramfile.checked_suffix(args.params, "--params")).load()
            except paramfile.ParamFileError as e:
                raise UsageError(str(e)) from None
        if stored:
            print(f"# {len(stored)} stored in {args.params} (marked *, their default after the description); "
                  "the others at their default")
        elif args.params != "none":
            print(f"# none stored in {args.params}: every parameter at its default")
        for p in PARAMS:
            flags = " (reboot)" if p.reboot_required else ""
            mark = "*" if p.name in stored else " "
            value = stored.get(p.name, p.default)
            print(f"{p.name:<16}{mark}{p.display(value):>11} {p.unit:<8} autopilot.{p.yaml:<34} {p.allowed()}{flags}")
            default = f" (default {p.display(p.default)})" if p.name in stored else ""
            print(f"{'':18}{p.doc}{default}")
        return 0
    if not args.file:
        raise UsageError(f"params {args.action}: give the FILE to {'write' if args.action == 'export' else 'read'}")
    if args.params == "none" and not (args.action == "export" and args.all):  # `run --params none`: no file
        raise UsageError(f"params {args.action}: --params none names no parameter file; give the vehicle's "
                         "(default ./auvemu.parm)")
    try:
        store = paramfile.ParamStore(None if args.params == "none" else paramfile.checked_suffix(args.params, "--params"))
        if not (args.action == "export" and args.format):
            paramfile.format_of(args.file)  # an unknown suffix is refused, not taken for MAVProxy's
        stored = store.load()
        if args.action == "export":
            values = Params(values=stored).as_dict() if args.all else stored
            fmt = args.format or paramfile.format_of(args.file)
            try:
                atomic_write(args.file, paramfile.render(values, fmt))
            except OSError as e:
                raise UsageError(f"{args.file}: cannot write: {e.strerror or e}") from None
            print(f"wrote {len(values)} parameters to {args.file} ({fmt} format)")
        else:
            values = paramfile.read(args.file)
            merged = {**{p.name: p.default for p in PARAMS}, **stored, **values}  # what the vehicle would start with
            problem = node_id_problem(merged)
            if problem:
                raise UsageError(f"{args.file}: {problem} (with the defaults and the values stored in {args.params}); "
                                 "nothing imported")
            store.remember(values.items())
            if not store.save():
                raise UsageError(f"cannot save: {store.error}")
            print(f"imported {len(values)} parameters from {args.file} into {args.params}")
    except paramfile.ParamFileError as e:
        raise UsageError(str(e)) from None
    return 0


def cmd_bench(args) -> int:
    from bridge.tools import progress
    from bridge.tools.bench import REPORT_REALTIME_S, run_bench

    _priority(args)  # checked before the first figure
    realtime_s = args.realtime
    if realtime_s is None and args.report and not args.quick:
        realtime_s = REPORT_REALTIME_S  # the report shows the worst tick over ten minutes
    with progress.Bar("bench", unit=" figures", quiet=args.quiet) as bar:
        hook = (lambda i, n, name: bar.set(i, total=n, desc=f"bench: {name}")) if bar.active else None
        result = run_bench(quick=args.quick, repeats=args.repeats, realtime_s=realtime_s,
                           log_download_mb=args.log_download, progress=hook, priority=args.realtime_priority)
    print(json.dumps(result, indent=None if args.compact else 2))
    if args.report:
        from bridge.tools.bench import write_report

        js, png = write_report(result, args.report)
        print(f"auvemu bench: wrote {js} and {png}", file=sys.stderr)
    return 0


def cmd_soak(args) -> int:
    from bridge.tools import progress
    from bridge.tools.soak import MIN_HOURS, MISSION, rss_mb, run

    if not MIN_HOURS <= args.hours <= 8760:
        raise UsageError(f"--hours {args.hours:g}: expected simulated hours in [{MIN_HOURS:g}, 8760] "
                         "(a ten-minute warm-up, then memory every ten minutes)")
    if not (math.isfinite(args.max_rss_growth_mb) and args.max_rss_growth_mb >= 0):
        raise UsageError(f"--max-rss-growth-mb {args.max_rss_growth_mb:g}: expected a finite number of MB ≥ 0")
    with progress.SimBar("soak", hours=True, extra=lambda: f"RSS {rss_mb():.1f} MB", quiet=args.quiet) as bar:
        result = run(args.hours, args.seed, _mission_path(args.mission) if args.mission else MISSION,
                     args.max_rss_growth_mb, progress=bar if bar.active else None)
    text = json.dumps(result, allow_nan=False)
    print(text)
    if args.out:
        from bridge.files.atomic import atomic_write

        try:
            atomic_write(args.out, text + "\n")
        except OSError as e:
            raise UsageError(f"--out {args.out}: cannot write: {e.strerror or e}") from None
    for failure in result["failures"]:
        print(f"auvemu soak: FAILED: {failure}", file=sys.stderr)
    return 0 if result["ok"] else 1


def cmd_schema(args) -> int:
    from bridge.files import schema
    from bridge.files.atomic import atomic_write

    if args.kind is None:
        if args.out:
            raise UsageError("schema --out: name the KIND to write, or all (auvemu schema all --out DIR)")
        for k in schema.kinds():
            also = f" (also: {', '.join(k.aliases)})" if k.aliases else ""
            print(f"{k.name:<10} {k.title}{also}; shipped as {k.path}")
        return 0
    if args.kind == "all":
        if not args.out:
            raise UsageError("schema all: give --out DIR, the directory to write every schema in")
        d = Path(args.out)
        if d.exists() and not d.is_dir():
            raise UsageError(f"--out {args.out}: not a directory; `schema all` writes one file per kind in a directory")
        targets = [(k, d / k.file_name) for k in schema.kinds()]
    else:
        try:
            k = schema.kind(args.kind)
        except schema.SchemaKindError as e:
            raise UsageError(str(e)) from None
        if args.out is None:
            sys.stdout.write(schema.render(k))
            return 0
        _writable_output(args.out, "--out", in_place=False)
        targets = [(k, Path(args.out))]
    for k, path in targets:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write(path, schema.render(k))
        except OSError as e:
            raise UsageError(f"--out {args.out}: cannot write {path}: {e.strerror or e}") from None
        print(f"wrote the {k.name} schema to {path}")
    return 0
class Parser(argparse.ArgumentParser):
    """argparse, with a command's usage errors in one line as every other user error:
    `auvemu: error: COMMAND: MESSAGE; usage: USAGE`, exit status 2."""

    def error(self, message: str):
        formatter = self.formatter_class(prog=self.prog, width=100_000)  # no wrapping: one line
        formatter.add_usage(self.usage, self._actions, self._mutually_exclusive_groups, prefix="")
        usage = ""
        for line in (" ".join(line.split()) for line in formatter.format_help().splitlines()):
            if line:  # a usage of several forms, one a line, reads "A | B"; a wrapped one is one line again
                usage += (" | " if line.startswith(self.prog + " ") else " ") + line if usage else line
        command = self.prog.removeprefix("auvemu").strip()
        self.exit(EXIT_USAGE, f"auvemu: error: {command + ': ' if command else ''}{message}; usage: {usage} "
                              f"({self.prog} --help says more)\n")


PLANTS = ("linear", "nps_auv2")
RATE_HELP = "control loop rate, 10-400 Hz (default: the mission's or configuration's; 50)"


def build_parser() -> argparse.ArgumentParser:
    from autopilot.control import REGISTRY
    from bridge.files.shipped import shipped_missions

    ap = Parser(
        prog="auvemu",
        usage="auvemu COMMAND [options]",
        description="Emulated AUV firmware: sliding-mode heading control over DroneCAN, flown over MAVLink. "
                    "Options may come in any order; `auvemu COMMAND --help` describes a command.",
    )
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")
    ap.commands = sub.choices  # main() hands a command's arguments to its own parser (any order)

    m = sub.add_parser("mission", help="run a YAML mission in lockstep and report; or convert a mission file",
                       usage="auvemu mission FILE [options]\n       auvemu mission convert IN OUT",
                       description="auvemu mission FILE: run the mission in lockstep and report control quality "
                                   "per heading leg and per waypoint (docs/missions.md defines the metrics). "
                                   "auvemu mission convert IN OUT: convert between YAML (.yaml), QGroundControl "
                                   "(.plan) and QGC WPL 110 (.waypoints, .txt; MAVProxy's wp load/save); what the "
                                   "output format cannot hold is named in a warning.")
    m.add_argument("file", metavar="FILE", help="the mission: a .yaml, .plan or WPL file, or the name of a shipped "
                                               f"mission ({', '.join(shipped_missions())}); or 'convert'")
    m.add_argument("extra", nargs="*", default=[], metavar="IN OUT", help=argparse.SUPPRESS)
    _mission_run_options(m, REGISTRY)
    m.add_argument("--json", action="store_true", help="print one JSON object instead of the tables")
    m.add_argument("--plot", metavar="PNG", help="write the paper's Figures 5-9 quantities (and the track) to a PNG "
                                                 "(default: none)")
    m.add_argument("--log", metavar="CSV", help="write the full-rate log (default: none)")
    _quiet_option(m)
    _can_options(m)
    m.set_defaults(func=cmd_mission)

    c = sub.add_parser("compare", help="run every controller on one mission, side by side",
                       usage="auvemu compare FILE [options]",
                       description="Run the five heading controllers (smc_paper with sign and with sat, hosmc_paper "
                                   "with sign and with sat, hosmc) on one mission in lockstep, and print their "
                                   "control-quality metrics side by side (docs/missions.md defines them).")
    c.add_argument("file", metavar="FILE", help="the mission: a .yaml, .plan or WPL file, or the name of a shipped "
                                               "mission (e.g. paper_step)")
    c.add_argument("--config", metavar="FILE", help="a configuration file under the mission (default: the embedded "
                                                    "one, written out in config/default.yaml)")
    c.add_argument("--plant", choices=PLANTS, help="the plant for every run (default: the mission's; nps_auv2)")
    c.add_argument("--rate", type=int, metavar="HZ", help=RATE_HELP)
    c.add_argument("--json", action="store_true", help="print one JSON object (every run's report) instead of the "
                                                       "table")
    c.add_argument("--plot", metavar="PNG", help="overlay the runs in one figure (default: none)")
    c.add_argument("--sensors", choices=("mission", "ideal", "realistic"), default="mission",
                   help="navigation sensors for every run: the mission's (default), ideal, or the NPS AUV II's "
                        "realistic set")
    _quiet_option(c)
    c.set_defaults(func=cmd_compare)

    for name, func, text in (
        ("plant", cmd_plant, "run the plant and its servo, ESC and navigation nodes on a CAN bus"),
        ("autopilot", cmd_autopilot, "run the firmware on a CAN bus"),
    ):
        sp = sub.add_parser(name, help=text, usage=f"auvemu {name} --can INTERFACE:CHANNEL [options]",
                            description=text + "; prints a JSON report at the end. Start the autopilot first, then "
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
        sp.add_argument("--duration", type=float, metavar="S", help="simulated seconds (default: the mission's)")
        sp.add_argument("--realtime-priority", type=int, metavar="N", help=PRIORITY_HELP)
        sp.add_argument("--wait", type=float, default=30.0, metavar="S",
                        help="lockstep: how long to wait for the other process at start (default %(default)g s)")
        sp.add_argument("--json", action="store_true", help="the report as one JSON line (default: indented)")
        if name == "plant":
            sp.add_argument("--log", metavar="CSV", help="write the plant's full-rate log (default: none)")
        _can_options(sp, required=True)
        sp.set_defaults(func=func)

    b = sub.add_parser("bench", help="measure speed and real-time behaviour; prints JSON", usage="auvemu bench [options]",
                       description="Measure the emulator: lockstep ticks per second layer by layer (core; + DroneCAN "
                                   "on the loopback and python-can virtual buses; + MAVLink telemetry) on both "
                                   "plants, each the median of --repeats runs; the DroneCAN codec against "
                                   "pydronecan; a real-time run with a ground station connected (tick start error "
                                   "p50/p99/max, the worst tick and when, overruns, garbage collections between "
                                   "ticks, CPU, command-to-actuator latency); start-up time and peak RSS. Prints "
                                   "JSON. docs/speed.md has figures measured with it.")
    b.add_argument("--quick", action="store_true", help="one short run per figure and a 3 s real-time run (smoke "
                                                        "tests)")
    b.add_argument("--repeats", type=int, default=5, metavar="N",
                   help="runs per figure; the median is reported (default %(default)s)")
    b.add_argument("--compact", action="store_true", help="one-line JSON (default: indented)")
    b.add_argument("--realtime", type=float, metavar="S",
                   help="length of the real-time run (default 60 s; 600 s with --report, for the worst tick over "
                        "ten minutes; 3 s with --quick; 0 skips it)")  # bench.REALTIME_S, REPORT_REALTIME_S
    b.add_argument("--log-download", type=float, metavar="MB",
                   help="size of the log downloaded over TCP with the loop in real time (default 10 MB; "
                        "0.5 with --quick; 0 skips)")
    b.add_argument("--report", metavar="DIR", help="also write bench.json and bench.png (needs matplotlib) in DIR "
                                                   "(default: none)")
    b.add_argument("--realtime-priority", type=int, metavar="N",
                   help="the real-time runs' loops (one vehicle, and the fleet) under SCHED_FIFO N, their ground "
                        "stations at normal priority (Linux, 1-99; needs root, CAP_SYS_NICE or `ulimit -r N`) "
                        "(default: normal priority)")
    _quiet_option(b)
    b.set_defaults(func=cmd_bench)

    s = sub.add_parser("soak", help="many simulated hours in lockstep: memory growth, time drift; prints JSON",
                       usage="auvemu soak [options]",
                       description="Run the whole vehicle in lockstep with a looping mission and a MAVLink client "
                                   "polling parameters on loopback. Exit 1 if resident memory grows by more than "
                                   "--max-rss-growth-mb after warm-up, or if simulated time or time_boot_ms drift.")
    s.add_argument("--hours", type=float, default=24.0, metavar="H",
                   help="simulated hours, at least 0.5 (default %(default)g; CI runs 1)")
    s.add_argument("--mission", metavar="FILE", help="the mission to loop (default: the shipped box_loop)")
    s.add_argument("--seed", type=int, default=1, metavar="N", help="the random seed of the client's polling and of "
                                                                   "sensor noise (default %(default)s)")
    s.add_argument("--max-rss-growth-mb", type=float, default=5.0, metavar="MB",
                   help="the resident-memory growth after the warm-up that fails the soak (default %(default)g MB)")
    s.add_argument("--out", metavar="FILE", help="also write the JSON here (default: stdout only)")
    _quiet_option(s)
    s.set_defaults(func=cmd_soak)

    sc = sub.add_parser("schema", help="JSON Schema of a kind of file, for editors (docs/schema.md)",
                        description="Print the JSON Schema (draft 2020-12) of a kind of file users edit, generated "
                                    "from the schema tables: config (configuration and mission files; also "
                                    "'configuration', 'mission'), vehicle, fleet or campaign. Without KIND: list "
                                    "the kinds and where the shipped schemas are. 'all --out DIR' writes every "
                                    "kind's schema into DIR.")
    sc.add_argument("kind", nargs="?", metavar="KIND",
                    help="config (also configuration, mission), vehicle, fleet, campaign, or all")
    sc.add_argument("--out", metavar="FILE", help="write the schema to FILE (with all: a directory) (default: stdout)")
    sc.set_defaults(func=cmd_schema)

    # listed here for --help; main() hands `auvemu fuzz ...` to bridge.tools.fuzz.campaign's own parser
    sub.add_parser("fuzz", add_help=False, help="the long fuzzing campaign (auvemu fuzz --help); prints JSON")
    sub.add_parser("campaign", add_help=False, help="Monte-Carlo runs and sweeps on every core or a Dask cluster "
                                                    "(auvemu campaign --help)")

    p = sub.add_parser("params", help="the parameter table; export or import parameter files",
                       usage="auvemu params list [--params FILE]\n"
                             "       auvemu params export FILE [--params FILE] [--format mavproxy|qgc] [--all]\n"
                             "       auvemu params import FILE [--params FILE]",
                       description="list: every parameter with its value, unit, range and YAML key; the values "
                                   "stored in --params FILE (those set from a ground station or imported) are "
                                   "marked, with their default. export/import: the stored parameters (with --all, "
                                   "every parameter) to or from a MAVProxy .parm or QGroundControl .params file.")
    p.add_argument("action", choices=("list", "export", "import"), help="what to do")
    p.add_argument("file", nargs="?", metavar="FILE", help="export: the file to write; import: the file to read "
                                                           "(.parm/.param MAVProxy, .params/.txt QGroundControl)")
    p.add_argument("--params", default="auvemu.parm", metavar="FILE",
                   help="the vehicle's stored parameters, as `auvemu run --params` keeps them (default: "
                        "./%(default)s)")
    p.add_argument("--format", choices=("mavproxy", "qgc"),
                   help="export format (default: from FILE's suffix: .parm/.param mavproxy, .params/.txt qgc)")
    p.add_argument("--all", action="store_true", help="export every parameter, not only the stored ones")
    p.set_defaults(func=cmd_params)

    r = sub.add_parser("run", help="run the vehicle for ground stations (MAVLink) in real time",
                       usage="auvemu run [options]",
                       description="Run the emulated vehicle: plant, DroneCAN bus and firmware, with MAVLink "
                                   "endpoints for QGroundControl, MAVProxy, MAVSDK or scripts. It says at start "
                                   "which parameter file and mission store it uses and what they changed, prints a "
                                   "status line a second (docs/ground-stations.md explains each field) and every "
                                   "STATUSTEXT it sends. Writes ./auvemu.parm when a parameter is set, "
                                   "./auvemu.parm.seed (the hardware UID's seed) at the first start, and "
                                   "./auvemu-mission.plan when a mission is uploaded.")
    r.add_argument("--config", metavar="FILE", help="configuration file (default: the embedded one, "
                                                     "written out in config/default.yaml)")
    r.add_argument("--mission", metavar="FILE", help="load a mission, a file or shipped name (AUTO runs it); a report "
                                                     "is printed at the end (default: the mission store's)")
    r.add_argument("--start", action="store_true", help="arm and start the mission as soon as the nodes are up")
    r.add_argument("--controller", choices=sorted(REGISTRY),
                   help="the heading controller (default: the configuration's; hosmc)")
    r.add_argument("--switching", choices=("sign", "sat"),
                   help="the switching function of smc_paper or hosmc_paper (default: the configuration's; sign)")
    r.add_argument("--plant", choices=PLANTS, help="the plant model (default: the configuration's; nps_auv2)")
    r.add_argument("--rate", type=int, metavar="HZ", help=RATE_HELP)
    pace = r.add_mutually_exclusive_group()
    pace.add_argument("--speedup", type=float, default=1.0, metavar="X", help="X times real time (default %(default)g)")
    pace.add_argument("--lockstep", action="store_true", help="as fast as the CPU allows")
    r.add_argument("--duration", type=float, metavar="S", help="stop after S simulated seconds (default: at Ctrl-C)")
    r.add_argument("--realtime-priority", type=int, metavar="N", help=PRIORITY_HELP)
    r.add_argument("--mavlink", action="append", metavar="URL",
                   help="an endpoint (repeatable): tcpin:HOST:PORT (a server), tcp:HOST:PORT (a client), "
                        "udpin:HOST:PORT (listen), udpout:HOST:PORT or udpbcast:HOST:PORT (send), "
                        "serial:DEVICE:BAUD or DEVICE:BAUD (a serial port: /dev/ttyUSB0:57600); 'default' is "
                        "tcpin:127.0.0.1:5760 and udpout:127.0.0.1:14550 (default: those two)")
    r.add_argument("--params", metavar="FILE",
                   help="parameters set from a ground station persist here, .parm (MAVProxy) or .params (QGC) "
                        "(default: ./auvemu.parm, in a fleet ./auvemu-{sysid}.parm; 'none': do not keep them)")
    r.add_argument("--mission-store", metavar="FILE",
                   help="missions uploaded over MAVLink persist here, and load at start when no --mission is "
                        "given (default: ./auvemu-mission.plan, in a fleet ./auvemu-mission-{sysid}.plan; "
                        "'none': do not keep them)")
    r.add_argument("--log-dir", metavar="DIR", help="write run.csv, can.log and mavlink.tlog here; the previous "
                   "run moves to DIR/run-NNNN/ first, and ground stations download those runs as logs (default: none)")
    r.add_argument("--signing-passphrase", metavar="TEXT",
                   help="MAVLink 2 signing: the key is SHA-256 of this (MAVProxy: signing key TEXT) (default: "
                        "unsigned)")
    r.add_argument("--quiet", action="store_true",
                   help="no banner, status lines or STATUSTEXT on the console (and, with --lockstep, no progress bar)")
    r.add_argument("--json", action="store_true",
                   help="with --mission: print the mission report as one JSON object (status lines go to stderr)")
    r.add_argument("--plot", metavar="PNG", help="with --mission: write the run's time and track plots at the end "
                                                 "(default: none)")
    r.add_argument("--vehicles", type=int, metavar="N",
                   help="a fleet of N copies of the configuration (1-250): system IDs 1..N, homes 50 m apart "
                        "abeam, vehicle i on tcpin:127.0.0.1:5760+10*i, all sharing udpout:127.0.0.1:14550 "
                        "(--mavlink replaces it); per-vehicle files may hold {name} and {sysid} (docs/fleets.md) "
                        "(default: one vehicle)")
    r.add_argument("--fleet", metavar="FILE", help="a fleet file (or a shipped fleet's name): vehicles with "
                                                   "their names, system IDs, missions and overrides (default: none)")
    r.add_argument("--base-port", type=int, metavar="PORT",
                   help="in a fleet: vehicle i serves TCP PORT+10*i (default 5760; 0: each any free port)")
    _can_options(r)
    r.set_defaults(func=cmd_run)
    for name, command in sub.choices.items():
        command.prog = f"auvemu {name}"  # not the top-level usage, in its own usage and errors
    return ap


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


def parse_args(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.Namespace:
    """A command's arguments, its options and operands in any order (`params export --all all.parm`),
    parsed by the command's own parser so that an error shows its usage."""
    import difflib

    commands = parser.commands
    if argv and argv[0] in commands:
        args = commands[argv[0]].parse_intermixed_args(argv[1:])
        args.command = argv[0]
        return args
    if argv and not argv[0].startswith("-"):
        near = difflib.get_close_matches(argv[0], list(commands), n=1)
        hint = f" (did you mean '{near[0]}'?)" if near else ""
        parser.error(f"{argv[0]!r} is not a command{hint}; the commands: {', '.join(commands)}")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    from bridge.bus.canbus import BusSpecError
    from bridge.files.config import ConfigError
    from bridge.files.text import OutputError

    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["fuzz"]:
        from bridge.tools.fuzz.campaign import main as fuzz_main

        return fuzz_main(argv[1:], parser_class=Parser)
    if argv[:1] == ["campaign"]:
        from bridge.tools.campaign.cli import main as campaign_main

        return campaign_main(argv[1:], parser_class=Parser)
    parser = build_parser()
    args = parse_args(parser, argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USAGE
    try:
        check_options(args)
        return args.func(args)
    except (ConfigError, UsageError, OutputError, BusSpecError) as e:
        print(f"auvemu: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("auvemu: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # whoever read stdout stopped (`auvemu params list | head`): not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit's flush
        return 0
    except Exception as e:  # a bug: say so in one line unless asked for the traceback
        if os.environ.get("AUVEMU_DEBUG"):
            raise
        print(f"auvemu: internal error (a bug; AUVEMU_DEBUG=1 shows the traceback): {type(e).__name__}: {e}",
              file=sys.stderr)
        return EXIT_BUG


if __name__ == "__main__":
    sys.exit(main())
