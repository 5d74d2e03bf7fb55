"""`auvemu compare FILE`: the five heading controllers on one mission, side by side."""

from __future__ import annotations

import json

from bridge.cli.common import _mission_path, _writable_output
from bridge.cli.options import PLANTS, RATE_HELP, _quiet_option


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


def register(sub, name: str) -> None:
    c = sub.add_parser(name, help="run every controller on one mission, side by side",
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
