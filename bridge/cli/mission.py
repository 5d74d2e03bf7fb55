"""`auvemu mission FILE`: a mission in lockstep and its report; `auvemu mission convert IN OUT`."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from bridge.cli.common import EXIT_CODES_HELP, EXIT_DIVERGED, UsageError, _mission_path, _plot_report, _writable_output
from bridge.cli.options import _bus, _can_options, _mission_run_options, _overrides, _quiet_option
from bridge.files.text import counted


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
    if home is None and file_home is None and kind_of(src) == "wpl" and kind_of(dst) != "wpl":
        print(f"auvemu: warning: {src}: no home row (line 0 is a mission item, not a NAV_WAYPOINT home in "
              f"MAV_FRAME_GLOBAL as ArduPilot and QGroundControl write it); {dst} gets the configuration's home "
              f"{defaults.home_lat_deg:g}, {defaults.home_lon_deg:g}", file=sys.stderr)
    home = home or file_home or (defaults.home_lat_deg, defaults.home_lon_deg)
    try:
        atomic_write(dst, render(mission, kind_of(dst), home))
    except MissionFileError as e:  # e.g. a north/east waypoint that has no latitude from this home
        raise UsageError(f"{src}: {e} (writing {dst})") from None
    except OSError as e:
        raise UsageError(f"{dst}: cannot write: {e.strerror or e}") from None
    lost = _not_held(src, kind_of(src), kind_of(dst), file_home is not None, bool(mission.name))
    if kind_of(dst) != "yaml":
        from autopilot.mission import Waypoint, item_number

        flown = [str(item_number(i)) for i, x in enumerate(mission.items) if isinstance(x, Waypoint) and x.turn == "fly_over"]
        if flown:  # MAVLink's pass radius has "pass through" (0: the vehicle's GUID_WP_TURN) and "pass by" only
            lost.append(f"turn: fly_over of item{'s' * (len(flown) > 1)} {', '.join(flown)} (written as pass radius 0, "
                        "which a vehicle reads as its GUID_WP_TURN)")
    if lost:
        print(f"auvemu: warning: {dst}: {HOLDS[kind_of(dst)]}; not written: {', '.join(lost)}", file=sys.stderr)
    print(f"wrote {counted(len(mission.items), 'item')} to {dst}")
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
    from bridge.tools.report import NEVER_STARTED_LOCKSTEP, summary_lines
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
        print("\n".join(summary_lines(run.report, NEVER_STARTED_LOCKSTEP)))
        if not run.finished and not run.report.get("diverged"):  # why the report's "not completed" line
            print(f"mission     stopped by its max_duration_s ({cfg.max_duration_s:g} s)")
        for label, path in (("log", args.log), ("plot", args.plot), ("CAN log", args.can_log)):
            if path:
                print(f"{label:<11} {path}")
    return EXIT_DIVERGED if run.report.get("diverged") else 0


def register(sub, name: str) -> None:
    from autopilot.control.selection import REGISTRY
    from bridge.files.shipped import shipped_missions

    m = sub.add_parser(name, help="run a YAML mission in lockstep and report; or convert a mission file",
                       usage="auvemu mission FILE [options]\n       auvemu mission convert IN OUT",
                       description="auvemu mission FILE: run the mission in lockstep and report control quality "
                                   "per heading leg and per waypoint (docs/missions.md defines the metrics). "
                                   "auvemu mission convert IN OUT: convert between YAML (.yaml), QGroundControl "
                                   "(.plan) and QGC WPL 110 (.waypoints, .txt; MAVProxy's wp load/save); what the "
                                   "output format cannot hold is named in a warning. " + EXIT_CODES_HELP + ".")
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
