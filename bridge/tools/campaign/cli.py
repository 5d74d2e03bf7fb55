"""`auvemu campaign FILE` and `auvemu campaign report RESULTS` (bridge/cli/campaign.py hands `campaign` here).

Exit status: 0 if every run finished and every criterion is met, 1 if not, 2 for a usage error (one
line on stderr, before anything runs), 130 after Ctrl-C (what finished is saved; the same command
resumes).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

from bridge.files.shipped import path_or_shipped, shipped_names
from bridge.tools.progress import quiet_option

EXIT_USAGE, EXIT_INTERRUPTED = 2, 130


class UsageError(Exception):
    pass


def metric_names() -> dict:
    from bridge.harness.metrics import LEG_KEYS, WAYPOINT_KEYS

    return {"leg": LEG_KEYS, "wp": WAYPOINT_KEYS}


def build_parser(parser_class: type[argparse.ArgumentParser] = argparse.ArgumentParser) -> argparse.ArgumentParser:
    """`auvemu campaign`'s options (`parser_class`: the CLI's, with one-line usage errors)."""
    ap = parser_class(
        allow_abbrev=False,  # --work is not --workers
        prog="auvemu campaign",
        usage="auvemu campaign FILE [--workers N | --cluster tcp://HOST:8786] [--out DIR] [--samples N]\n"
              "                       [--timeout S] [--retry-errors] [--csv FILE] [--plot DIR] [--json] [--verbose]\n"
              "                       [--quiet]\n"
              "       auvemu campaign report RESULTS [--csv FILE] [--plot DIR] [--json]",
        description="Run a campaign file's cases (a base mission with sampled or gridded overrides, each also "
                    "flown as every one of its variants: with the same draws) in lockstep on every local core, or on "
                    "a Dask cluster, and judge them against its require: criteria. Results "
                    "go to a Parquet directory as they arrive; the same command again resumes. `report RESULTS` "
                    "summarises and plots a results directory again without running anything. See "
                    "docs/campaigns.md.")
    ap.add_argument("file", metavar="FILE", help="the campaign file (or the name of a shipped campaign: "
                                                 f"{', '.join(shipped_names('campaigns'))}), or 'report'")
    ap.add_argument("results", nargs="?", metavar="RESULTS", help=argparse.SUPPRESS)
    where = ap.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: one per core)")
    where.add_argument("--cluster", metavar="tcp://HOST:8786",
                       help="a Dask scheduler with its workers (default: none; a local pool of --workers)")
    ap.add_argument("--out", metavar="DIR", help="results directory (default: NAME.parquet here)")
    ap.add_argument("--samples", type=int, metavar="N", help="replace the file's samples (default: the file's)")
    ap.add_argument("--timeout", type=float, metavar="S",
                    help="replace the file's per-run timeout_s (default: the file's; 600 s)")
    ap.add_argument("--retry-errors", action="store_true",
                    help="run again the cases saved as error, timeout or crashed")
    ap.add_argument("--csv", metavar="FILE", help="also write every row (without the traces) as CSV (default: none)")
    ap.add_argument("--plot", metavar="DIR",
                    help="write the pictures here: CDFs, heading envelope, sensitivities (default: none)")
    ap.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    ap.add_argument("--verbose", action="store_true", help="one line on stderr per finished run")
    quiet_option(ap)
    return ap


def main(argv: list[str] | None = None, parser_class: type[argparse.ArgumentParser] = argparse.ArgumentParser) -> int:
    from bridge.files.config import ConfigError
    from bridge.files.text import OutputError
    from bridge.tools.campaign.engine import CampaignError
    from bridge.tools.campaign.results import ResultsError

    args = build_parser(parser_class).parse_intermixed_args(argv)
    try:
        if args.file == "report":
            return cmd_report(args)
        return cmd_run(args)
    except (ConfigError, UsageError, CampaignError, ResultsError, OutputError) as e:
        print(f"auvemu: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("auvemu: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as e:  # a bug: one line unless asked for the traceback, as bridge/cli/app.py does
        if os.environ.get("AUVEMU_DEBUG"):
            raise
        print(f"auvemu: internal error (a bug; AUVEMU_DEBUG=1 shows the traceback): {type(e).__name__}: {e}",
              file=sys.stderr)
        return 3


def _campaign_path(arg: str) -> Path:
    """A campaign file: the path as given, else a shipped campaign by its name, wherever auvemu is installed."""
    try:
        return path_or_shipped(arg, "campaigns", "campaign")
    except ValueError as e:
        raise UsageError(str(e)) from None


def _check_outputs(args) -> None:
    if args.csv:
        p = Path(args.csv)
        if p.is_dir():
            raise UsageError(f"--csv {args.csv}: is a directory; expected a file name")
        if not p.resolve().parent.is_dir():
            raise UsageError(f"--csv {args.csv}: no such directory {p.resolve().parent}")
    if args.plot:
        p = Path(args.plot)
        if p.exists() and not p.is_dir():
            raise UsageError(f"--plot {args.plot}: is a file; expected a directory (it is created)")
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise UsageError("--plot needs matplotlib: pip install 'auvemu[plot]'") from None


def _needs() -> None:
    """The campaign extra, before anything is read or written."""
    import importlib.util

    missing = [m for m in ("distributed", "pyarrow") if importlib.util.find_spec(m) is None]
    if missing:
        raise UsageError(f"campaigns need {', '.join(missing)}: pip install 'auvemu[campaign]'")


def cmd_run(args) -> int:
    from bridge.files import campaign as C
    from bridge.tools.campaign.results import ResultStore

    if args.results is not None:
        raise UsageError(f"unexpected argument {args.results!r}; `auvemu campaign FILE` runs one campaign file")
    if args.workers is not None and not 1 <= args.workers <= 1024:
        raise UsageError(f"--workers {args.workers}: expected a number of worker processes in [1, 1024]")
    if args.timeout is not None and not (math.isfinite(args.timeout) and args.timeout > 0):
        raise UsageError(f"--timeout {args.timeout:g}: expected a finite number of seconds > 0")
    if args.cluster is not None and not args.cluster.startswith(("tcp://", "tls://", "ucx://", "inproc://")):
        raise UsageError(f"--cluster {args.cluster}: expected a Dask scheduler address, tcp://HOST:PORT")
    _check_outputs(args)
    _needs()
    path = _campaign_path(args.file)
    camp = C.load(path, metric_names(), samples=args.samples)
    if args.timeout is not None:
        camp.timeout_s = args.timeout
    cases = list(camp.runs())  # every case, and its twin as each variant
    out = Path(args.out) if args.out else Path(f"{camp.name}.parquet")
    store = ResultStore.for_campaign(out, camp)
    try:
        return _run_cases(camp, cases, store, args)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM, from the pool's start-up to the summary
        n = len([c for c in cases if c.case_id in store.read()])
        print(f"auvemu campaign: interrupted; {n} of {len(cases)} runs are saved in {out}; the same command "
              "resumes", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        store.close()


def _run_cases(camp, cases, store, args) -> int:
    """The campaign's cases not yet in `store`, run; then its summary."""
    from bridge.tools.campaign import engine as E

    saved = store.read()
    again = {"error", "timeout", "crashed"} if args.retry_errors else set()
    todo = [c for c in cases if c.case_id not in saved or saved[c.case_id]["status"] in again]
    done = len(cases) - len(todo)
    stats = E.RunStats()
    workers = 0
    if todo:
        from bridge.tools.progress import Bar

        with E.Engine(workers=args.workers, cluster=args.cluster) as engine, \
                Bar(camp.name, total=len(cases), unit=" runs", quiet=args.quiet) as bar:
            def verbose(row, n=[done]):  # noqa: B006 -- a counter
                n[0] += 1
                twin = f", as {row['variant']}" if row["variant"] else ""
                bar.write(f"auvemu campaign: {n[0]}/{len(cases)} {row['status']} case {row['case_id']} "
                          f"(index {row['index']}{twin}) {_secs(row['wall_time_s'])}", file=sys.stderr)

            workers = engine.workers
            bar.set(done)
            stats = E.run(camp, todo, store, engine, done=done, on_row=verbose if args.verbose else None, bar=bar)
    rows_by_id = store.read()
    rows = [rows_by_id[c.case_id] for c in cases if c.case_id in rows_by_id]
    if len(rows) == len(cases):
        store.compact()
    summary = _summary(camp.name, store, rows, camp.criteria, camp.legs, camp.waypoints,
                       [a.path for a in camp.axes], camp.worst, [v.name for v in camp.variants], args)
    summary.update(expected=len(cases), ran=stats.ran, resumed=done, wall_time_s=round(stats.wall_time_s, 3),
                   workers=workers, runs_per_minute=E.rate_per_minute(stats.ran, stats.wall_time_s))
    if args.csv:
        store.write_csv(args.csv, rows)
        summary["csv"] = args.csv
    return _finish(summary, args)


def cmd_report(args) -> int:
    from bridge.files.campaign import parse_criteria
    from bridge.tools.campaign.results import ResultStore

    if args.results is None:
        raise UsageError("report: expected RESULTS, a results directory that `auvemu campaign FILE` wrote")
    for flag in ("workers", "cluster", "out", "samples", "timeout"):
        if getattr(args, flag) is not None:
            raise UsageError(f"report: --{flag} applies to running a campaign; report only reads RESULTS")
    _check_outputs(args)
    _needs()
    store = ResultStore.existing(args.results)
    meta = store.meta
    variants = list(meta.get("variants") or {})
    criteria = parse_criteria(meta["require"], str(store.path / "_campaign.json"), metric_names(),
                              {b["name"]: (tuple(b["legs"]), tuple(b["waypoints"])) for b in meta["bases"]}, variants)
    rows = sorted(_declared(store.read().values(), meta), key=lambda r: r["index"])
    summary = _summary(meta["name"], store, rows, criteria, meta["legs"], meta["waypoints"], meta["inputs"],
                       meta["worst"], variants, args)
    summary["expected"] = meta.get("runs", meta.get("size"))
    if args.csv:
        store.write_csv(args.csv, rows)
        summary["csv"] = args.csv
    return _finish(summary, args)


def _summary(name, store, rows, criteria, legs, waypoints, inputs, worst, variants, args) -> dict:
    from bridge.tools.campaign.summary import summarize

    s = {"campaign": name, "identity": store.meta["identity"], "results": str(store.path)}
    s.update(summarize(rows, criteria, legs, waypoints, inputs, worst, variants))
    s["worst_dir"] = write_worst(store, s["worst"], rows) if s["worst"] else None
    if args.plot:
        from bridge.tools.campaign.plots import plot_all

        own = [r for r in rows if r.get("variant") is None]  # the pictures are of the cases' own runs
        s["plots"] = [str(p) for p in plot_all(args.plot, own, criteria, legs, waypoints, inputs, name)]
    return s


def _base(meta: dict, name: str):
    """A base mission of a results directory, as far as case ids need it."""
    from bridge.files.campaign import Base

    b = next(x for x in meta["bases"] if x["name"] == name)
    return Base(b["name"], b["mapping"], b["source"], b["digest"], tuple(b["legs"]), tuple(b["waypoints"]), {})


def _declared(rows, meta: dict) -> list[dict]:
    """The stored rows but the twins the campaign, as last run, does not fly: of a variant it no
    longer declares, or whose keys have changed since (its twins have other ids now)."""
    from bridge.files.campaign import case_id

    variants = meta.get("variants") or {}
    return [r for r in rows if r.get("variant") is None or (
        r["variant"] in variants and r["case_id"] == case_id(_base(meta, r["mission"]),
                                                             {k: r[k] for k in meta["inputs"]},
                                                             variants[r["variant"]]))]


def write_worst(store, worst: list[dict], rows: list[dict]) -> str:
    """Each worst case as a stand-alone mission YAML in RESULTS/_worst/ (`auvemu mission FILE` on it
    reproduces its row's metrics exactly), and for a criterion that reads a variant's metrics each
    twin it read as another (NAME.VARIANT.yaml); the files of an earlier summary are replaced."""
    import yaml

    from bridge.files.atomic import atomic_write
    from bridge.files.campaign import apply_overrides, case_id
    from bridge.files.yamlio import StrictDumper
    from bridge.tools.campaign.results import WORST_DIR, ResultsError

    d = store.path / WORST_DIR
    try:
        d.mkdir(exist_ok=True)
        for old in d.glob("*.yaml"):
            old.unlink()
    except OSError as e:
        raise ResultsError(f"{d}: cannot write the worst cases: {e.strerror or e}") from None
    meta = store.meta
    variants = meta.get("variants") or {}
    by_id = {r["case_id"]: r for r in rows}

    def write(row: dict, w: dict, variant: str | None) -> str:
        base = _base(meta, row["mission"])
        inputs = {k: row[k] for k in meta["inputs"]}
        overrides = variants[variant] if variant else None
        if case_id(base, inputs, overrides) != row["case_id"]:  # cannot happen for a directory of one identity
            raise ResultsError(f"{store.path}: case {row['case_id']} does not follow from its inputs")
        mapping = apply_overrides(base.mapping, inputs)
        if overrides:
            mapping = apply_overrides(mapping, overrides)
        twin = f", its twin as {variant} ({row['case_id']})" if variant else ""
        mapping["description"] = (f"campaign {meta['name']}, case {w['case_id']} (index {row['index']}){twin}: "
                                  f"worst #{w['rank']} of {w['criterion']}")
        name = f"{_slug(w['criterion'])}-{w['rank']}-{w['case_id']}" + (f".{variant}" if variant else "") + ".yaml"
        head = (f"# {mapping['description']}\n# stand-alone: `auvemu mission {name}` reproduces the row's metrics\n")
        text = head + yaml.dump(mapping, Dumper=StrictDumper, sort_keys=False, allow_unicode=True)
        atomic_write(d / name, text)
        return str(d / name)

    for w in worst:
        w["file"] = write(by_id[w["case_id"]], w, None)
        if w.get("twins"):
            w["twin_files"] = {v: write(by_id[twin], w, v) for v, twin in w["twins"].items()}
    return str(d)


SLUG_MAX = 80


def _slug(criterion: str) -> str:
    """A criterion as part of a file name: p95(rudder_total_variation_deg) <= 9 -> p95-rudder_total_variation_deg-le-9,
    a - b / c -> a-minus-b-per-c; past SLUG_MAX characters cut, with a hash of the whole criterion
    (two long criteria that begin alike get two names)."""
    import hashlib
    import re

    text = criterion
    for op, word in (("<=", "-le-"), (">=", "-ge-"), ("<", "-lt-"), (">", "-gt-"), (" - ", "-minus-"), ("/", "-per-")):
        text = text.replace(op, word)
    slug = re.sub(r"-+", "-", re.sub(r"[^A-Za-z0-9_.+-]+", "-", text)).strip("-")
    if len(slug) > SLUG_MAX:
        slug = slug[:SLUG_MAX - 9].rstrip("-") + "-" + hashlib.sha256(criterion.encode()).hexdigest()[:8]
    return slug


def _finish(summary: dict, args) -> int:
    from bridge.tools.campaign.summary import text

    if args.json:
        print(json.dumps(summary, allow_nan=False, default=str))
    else:
        print("\n".join(text(summary)))
        for p in summary.get("plots") or []:
            print(f"plot       {p}")
        if summary.get("csv"):
            print(f"csv        {summary['csv']}")
    return 0 if summary["ok"] else 1


def _secs(x) -> str:
    return "-" if x is None else f"{x:.2f} s"


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    sys.exit(main())
