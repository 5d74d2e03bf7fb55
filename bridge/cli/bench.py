"""`auvemu bench`: the emulator's speed and real-time behaviour (bridge/tools/bench.py)."""

from __future__ import annotations

import json
import sys

from bridge.cli.options import _priority, _quiet_option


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


def register(sub, name: str) -> None:
    b = sub.add_parser(name, help="measure speed and real-time behaviour; prints JSON", usage="auvemu bench [options]",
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
