"""`auvemu soak`: many simulated hours in lockstep, judged on memory growth and time drift
(bridge/tools/soak.py)."""

from __future__ import annotations

import json
import math
import sys

from bridge.cli.common import UsageError, _mission_path
from bridge.cli.options import _quiet_option


def cmd_soak(args) -> int:
    from bridge.tools import progress
    from bridge.tools.soak import MIN_HOURS, MISSION, rss_mb, run

    if not MIN_HOURS <= args.hours <= 8760:
        raise UsageError(f"--hours {args.hours:g}: expected simulated hours in [{MIN_HOURS:g}, 8760] "
                         "(a ten-minute warm-up, then memory every ten minutes)")
    if not (math.isfinite(args.max_rss_growth_mb) and args.max_rss_growth_mb >= 0):
        raise UsageError(f"--max-rss-growth-mb {args.max_rss_growth_mb:g}: expected a finite number of MB ≥ 0")
    if not (math.isfinite(args.max_rss_slope_mb_h) and args.max_rss_slope_mb_h >= 0):
        raise UsageError(f"--max-rss-slope-mb-h {args.max_rss_slope_mb_h:g}: expected a finite number of MB per "
                         "hour ≥ 0")
    with progress.SimBar("soak", hours=True, extra=lambda: f"RSS {rss_mb():.1f} MB", quiet=args.quiet) as bar:
        result = run(args.hours, args.seed, _mission_path(args.mission) if args.mission else MISSION,
                     args.max_rss_growth_mb, progress=bar if bar.active else None,
                     max_slope_mb_h=args.max_rss_slope_mb_h)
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


def register(sub, name: str) -> None:
    s = sub.add_parser(name, help="many simulated hours in lockstep: memory growth, time drift; prints JSON",
                       usage="auvemu soak [options]",
                       description="Run the whole vehicle in lockstep with a looping mission and a MAVLink client "
                                   "polling parameters on loopback. Exit 1 if resident memory grows by more than "
                                   "--max-rss-growth-mb after warm-up, or steadily by more than "
                                   "--max-rss-slope-mb-h over the second half, or if simulated time or time_boot_ms "
                                   "drift.")
    s.add_argument("--hours", type=float, default=24.0, metavar="H",
                   help="simulated hours, at least 0.5 (default %(default)g; CI runs 1)")
    s.add_argument("--mission", metavar="FILE", help="the mission to loop (default: the shipped box_loop)")
    s.add_argument("--seed", type=int, default=1, metavar="N", help="the random seed of the client's polling and of "
                                                                   "sensor noise (default %(default)s)")
    s.add_argument("--max-rss-growth-mb", type=float, default=5.0, metavar="MB",
                   help="the resident-memory growth after the warm-up that fails the soak (default %(default)g MB)")
    s.add_argument("--max-rss-slope-mb-h", type=float, default=0.1, metavar="MB",
                   help="the resident-memory slope over the second half (MB per simulated hour, least squares "
                        "over a sample a minute) that fails the soak (default %(default)g)")
    s.add_argument("--out", metavar="FILE", help="also write the JSON here (default: stdout only)")
    _quiet_option(s)
    s.set_defaults(func=cmd_soak)
