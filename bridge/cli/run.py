"""`auvemu run`: one vehicle, or a fleet (--vehicles N, --fleet FILE), for ground stations in real time."""

from __future__ import annotations

import contextlib
import json
import sys
from pathlib import Path

from bridge.cli.common import (EXIT_CODES_HELP, EXIT_DIVERGED, UsageError, _log_directory, _logs_opened, _mission_path,
                               _plot_report, _writable_output, version_text)
from bridge.cli.console import ConsoleFeed, _fleet_line, _fleet_status_line, _loop_summary, _status_line, banner_lines
from bridge.cli.options import (PLANTS, PRIORITY_HELP, RATE_HELP, _bus, _can_options, _overrides, _priority,
                                _prioritised)


def cmd_run(args) -> int:
    if args.signing_passphrase is not None:
        try:
            args.signing_passphrase.encode("utf-8")
        except UnicodeEncodeError:
            raise UsageError("--signing-passphrase: not valid UTF-8 text; expected the passphrase as text "
                             "(its SHA-256 is the key)") from None
    fleet = args.vehicles is not None or args.fleet is not None
    if args.sysid is not None and fleet:
        raise UsageError(f"--sysid {args.sysid}: applies to one vehicle; a fleet numbers its vehicles 1..N "
                         "(--vehicles N), or its file gives each one its sysid")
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
    overrides = {**_overrides(args), **_run_overrides(args)}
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
                       require_mission_items=bool(args.mission),
                       fixed=None if args.sysid is None else {"MAV_SYS_ID": args.sysid}, fixed_by="--sysid")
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
              f"{', '.join(emu.endpoints())}; "
              f"{'lockstep' if args.lockstep else f'{args.speedup:g}x real time'}; {version_text()}; Ctrl-C stops",
              flush=True)
        for line in banner_lines(emu, args.mission):
            print(f"auvemu: {line}", flush=True)
    # --duration, else the configuration's or mission file's duration_s; in lockstep a mission that
    # completes ends the run, as `auvemu mission` does (paced, the vehicle stays up for its ground station)
    duration = args.duration if args.duration is not None else emu.cfg.duration_s
    if args.lockstep and args.mission:
        emu.add_task(Task("mission_end", emu.sim.rate_hz, lambda t: emu.stop() if (
            emu.firmware.mission_executor is not None and emu.firmware.mission_executor.finished) else None))
    try:
        with bar, _prioritised(prio, quiet=args.quiet):
            emu.run(duration, progress=bar if bar.active else None)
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
        if report.get("diverged"):
            return EXIT_DIVERGED
    return 0


def _run_overrides(args) -> dict:
    """--home LAT,LON and --sysid N (as ArduPilot SITL's --home and --sysid), checked with the
    configuration's own ranges: the home's latitude and longitude, MAV_SYS_ID's 1..254."""
    from autopilot.params import Params
    from bridge.files.config import SCHEMA

    ov = {}
    if args.home is not None:
        parts = args.home.split(",")
        lat_leaf, lon_leaf = SCHEMA["home"]["lat_deg"], SCHEMA["home"]["lon_deg"]
        try:
            lat, lon = (float(x) for x in parts) if len(parts) == 2 else (None, None)
        except ValueError:
            lat = lon = None
        if lat is None or not (lat_leaf.lo <= lat <= lat_leaf.hi and lon_leaf.lo <= lon <= lon_leaf.hi):
            raise UsageError(f"--home {args.home}: expected LAT,LON in degrees, latitude in [{lat_leaf.lo:g}, "
                             f"{lat_leaf.hi:g}] and longitude in [{lon_leaf.lo:g}, {lon_leaf.hi:g}] (e.g. "
                             "--home -35.363,149.165)")
        ov.update({"home.lat_deg": lat, "home.lon_deg": lon})
    if args.sysid is not None:
        p = Params().definition("MAV_SYS_ID")
        if not p.min <= args.sysid <= p.max:
            raise UsageError(f"--sysid {args.sysid}: expected a MAVLink system ID in [{int(p.min)}, {int(p.max)}] "
                             "(255 is the ground stations')")
        ov["autopilot.mavlink.system_id"] = args.sysid
    return ov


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
                          overrides={**_overrides(args), **_run_overrides(args)},
                          params=_kept(args.params, "auvemu-{sysid}.parm"),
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
                  f"{', '.join(emu.endpoints())}", flush=True)
        print(f"auvemu: fleet of {len(fleet)} ({plan.source}), shared "
              f"{', '.join(s.endpoint for s in fleet.shared) or 'none'}; "
              f"{'lockstep' if args.lockstep else f'{args.speedup:g}x real time'}; {version_text()}; Ctrl-C stops",
              flush=True)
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


def register(sub, name: str) -> None:
    from autopilot.control.selection import REGISTRY

    r = sub.add_parser(name, help="run the vehicle for ground stations (MAVLink) in real time",
                       usage="auvemu run [options]",
                       description="Run the emulated vehicle: plant, DroneCAN bus and firmware, with MAVLink "
                                   "endpoints for QGroundControl, MAVProxy, MAVSDK or scripts. It says at start "
                                   "which parameter file and mission store it uses and what they changed, prints a "
                                   "status line a second (docs/ground-stations.md explains each field) and every "
                                   "STATUSTEXT it sends. Writes ./auvemu.parm when a parameter is set, "
                                   "./auvemu.parm.seed (the hardware UID's seed) at the first start, and "
                                   "./auvemu-mission.plan when a mission is uploaded. " + EXIT_CODES_HELP
                                   + " (1: with --mission, its report).")
    r.add_argument("--config", metavar="FILE", help="configuration file (default: the embedded one, "
                                                     "written out in config/default.yaml)")
    r.add_argument("--mission", metavar="FILE", help="load a mission, a file or shipped name (AUTO runs it); a report "
                                                     "is printed at the end (default: the mission store's)")
    r.add_argument("--start", action="store_true", help="arm and start the mission as soon as the nodes are up")
    r.add_argument("--home", metavar="LAT,LON", help="the vehicle's home and start, in degrees, as SITL's --home "
                                                     "(default: the configuration's; 36.803,-121.88, Monterey Bay)")
    r.add_argument("--sysid", type=int, metavar="N", help="the MAVLink system ID, 1-254, over a stored MAV_SYS_ID, "
                                                          "as SITL's --sysid (default: the configuration's; 1)")
    r.add_argument("--controller", choices=sorted(REGISTRY),
                   help="the heading controller (default: the configuration's; hosmc)")
    r.add_argument("--switching", choices=("sign", "sat"),
                   help="the switching function of smc_paper or hosmc_paper (default: the configuration's; sign)")
    r.add_argument("--plant", choices=PLANTS, help="the plant model (default: the configuration's; nps_auv2)")
    r.add_argument("--rate", type=int, metavar="HZ", help=RATE_HELP)
    pace = r.add_mutually_exclusive_group()
    pace.add_argument("--speedup", type=float, default=1.0, metavar="X", help="X times real time (default %(default)g)")
    pace.add_argument("--lockstep", action="store_true", help="as fast as the CPU allows")
    r.add_argument("--duration", type=float, metavar="S",
                   help="stop after S simulated seconds (default: the configuration's or mission's duration_s; "
                        "without one at Ctrl-C, and with --lockstep --mission when the mission completes)")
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
