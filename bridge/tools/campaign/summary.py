"""A campaign's verdict from its rows: the criteria met or missed, quantiles of every metric, the worst
cases, and the failed runs. The same function serves `auvemu campaign FILE` and `auvemu campaign
report RESULTS`.

A metric without a leg (`settling_time_2pct_s`) pools every heading leg of every run (each leg's
value is one sample), `leg2.settling_time_2pct_s` takes the heading leg that is item 2 only; the
same for waypoints. A per-run criterion holds for a run when each of its values holds; a run
without the metric (a mission with no heading legs) is not judged by it; a run that did not finish
(status other than ok) fails the campaign on its own. A settling time that never came is +inf: it
fails any `<=`. pNN is the empirical quantile (numpy's "inverted_cdf": the smallest sample with at
least NN % of the samples at or below it), so that it is always one of the runs' values.

A criterion scoped to a mission (`step_90: ...`) judges that base mission's runs alone. One that
reads a variant's metrics (`ideal.rudder_total_variation_deg`) judges each case with its twin,
leg by leg; a case whose twin did not finish is not judged by it (the twin's failure fails the
campaign). The metrics' quantiles are of the cases' own runs, and of each variant's twins under
`VARIANT.METRIC`. Rows of a variant the campaign no longer declares are left out.
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Sequence

from bridge.files.campaign import Criterion
from bridge.files.text import counted
from bridge.harness.metrics import LEG_KEYS, WAYPOINT_KEYS

QUANTILES = (("min", 0.0), ("p5", 0.05), ("p25", 0.25), ("p50", 0.5), ("p75", 0.75), ("p95", 0.95), ("max", 1.0))
ERRORS_SHOWN = 10


def _number(x: Any) -> float | None:
    if x is None:
        return None
    if isinstance(x, bool):
        return 1.0 if x else 0.0
    x = float(x)
    return None if math.isnan(x) else x


def prefixes(family: str, numbers: Sequence[int]) -> list[str]:
    """The column prefixes of every leg (family "leg") or waypoint ("wp"), `numbers` the items of
    that kind in any base mission: leg2, leg5, ... (leg2: the heading leg that is item 2)."""
    return [f"{family}{n}" for n in numbers]


def row_values(row: dict, family: str, metric: str, scope: str | None, numbers: Sequence[int],
               absolute: bool = False) -> list[float]:
    """A row's values of a metric: of one leg or waypoint (scope "leg2": the one that is item 2),
    or of every one (`numbers`: the items of that kind in any base mission)."""
    out = []
    for p in [scope] if scope else prefixes(family, numbers):
        v = _number(row.get(f"{p}.{metric}"))
        if v is not None:
            out.append(abs(v) if absolute else v)
    return out


def aggregate(values: Sequence[float], how: str) -> float:
    import numpy as np

    a = np.asarray(values, dtype=float)
    if how == "mean":
        return float(np.mean(a))
    if how == "min":
        return float(np.min(a))
    if how == "max":
        return float(np.max(a))
    q = 0.5 if how == "median" else float(how[1:]) / 100.0
    return float(np.quantile(a, q, method="inverted_cdf"))


def summarize(rows: Iterable[dict], criteria: Sequence[Criterion], legs: Sequence[int], waypoints: Sequence[int],
              inputs: Sequence[str], worst: int = 3, variants: Sequence[str] = ()) -> dict:
    """`rows`: the runs, the cases' own and their twins (a row's `variant`: None, or the variant's
    name it was flown as); `legs`, `waypoints`: the item numbers of each kind in any base mission
    (their columns legN., wpN.); `variants`: the campaign's variants, in order."""
    order = {None: 0, **{v: i + 1 for i, v in enumerate(variants)}}
    rows = sorted((r for r in rows if r.get("variant") in order), key=lambda r: (r["index"], order[r.get("variant")]))
    cases = [r for r in rows if r.get("variant") is None]
    ok = [r for r in cases if r["status"] == "ok"]
    twins = {(r["variant_of"], r["variant"]): r for r in rows if r.get("variant") is not None and r["status"] == "ok"}
    status: dict[str, int] = {}
    for r in rows:
        status[r["status"]] = status.get(r["status"], 0) + 1
    numbers = {"leg": legs, "wp": waypoints}

    def values(c: Criterion, r: dict) -> list[float]:
        def fetch(variant: str | None, column: str) -> float | None:
            src = r if variant is None else twins.get((r["case_id"], variant))
            return None if src is None else _number(src.get(column))

        return c.values(fetch, prefixes(c.family, numbers[c.family]))

    judged = []
    worst_cases = []
    for c in criteria:
        per_row = [(r, values(c, r)) for r in ok if c.applies_to(r)]
        per_row = [(r, v) for r, v in per_row if v]
        pooled = [x for _, v in per_row for x in v]
        entry: dict[str, Any] = {"criterion": c.text, "per_run": c.per_run, "samples": len(pooled),
                                 "mission": c.mission, "variants": list(c.variants), "expression": c.expression}
        pick = max if c.worse_is_higher else min
        ranked = sorted(per_row, key=lambda rv: (-pick(rv[1]) if c.worse_is_higher else pick(rv[1]), rv[0]["index"]))
        if c.per_run:
            bad = [r for r, v in per_row if not all(c.holds(x) for x in v)]
            value = pick(pooled) if pooled else None
            entry.update(runs=len(per_row), violations=len(bad), met=bool(per_row) and not bad)
        else:
            value = aggregate(pooled, c.aggregate) if pooled else None
            entry.update(met=value is not None and c.holds(value))
        entry.update(_value(value))
        if not pooled:
            entry["note"] = "no run has this metric" if not c.variants else "no case has these metrics"
        judged.append(entry)
        for rank, (r, v) in enumerate(ranked[:worst], 1):
            w = {"criterion": c.text, "rank": rank, "case_id": r["case_id"], "index": r["index"],
                 "mission": r["mission"], **_value(pick(v)), "inputs": {k: _json_number(r.get(k)) for k in inputs}}
            if c.variants:
                w["twins"] = {name: twins[(r["case_id"], name)]["case_id"] for name in c.variants}
            worst_cases.append(w)
    failed = [r for r in rows if r["status"] != "ok"]
    metrics = {}
    for variant in order:
        done = ok if variant is None else [r for r in rows if r.get("variant") == variant and r["status"] == "ok"]
        for family, keys in (("leg", LEG_KEYS), ("wp", WAYPOINT_KEYS)):
            for k in keys:
                pooled = [x for r in done for x in row_values(r, family, k, None, numbers[family])]
                if pooled:
                    metrics[k if variant is None else f"{variant}.{k}"] = quantiles(pooled)
    passed = sum(1 for r in ok if all(all(c.holds(x) for x in values(c, r))
                                      for c in criteria if c.per_run and c.applies_to(r)))
    return {
        "runs": len(rows), "cases": len(cases), "variants": list(variants), "status": status,
        "failures": len(failed), "runs_meeting_every_run_criterion": passed,
        "criteria": judged, "met": all(j["met"] for j in judged), "ok": not failed and all(j["met"] for j in judged),
        "metrics": metrics, "worst": worst_cases,
        "failed": [{"case_id": r["case_id"], "index": r["index"], "variant": r.get("variant"), "status": r["status"],
                    "error": r["error"], "inputs": {k: _json_number(r.get(k)) for k in inputs}}
                   for r in failed[:ERRORS_SHOWN]],
    }


def _value(x: float | None) -> dict:
    """A value as JSON holds it: a number, or null with `value_is` saying which infinity."""
    out: dict[str, Any] = {"value": _json_number(x)}
    if isinstance(x, float) and math.isinf(x):
        out["value_is"] = "+inf" if x > 0 else "-inf"
    return out


def quantiles(values: Sequence[float]) -> dict:
    import numpy as np

    a = np.asarray(values, dtype=float)
    out = {"n": int(a.size)}
    for name, q in QUANTILES:
        out[name] = _json_number(float(np.quantile(a, q, method="inverted_cdf")))
    finite = a[np.isfinite(a)]
    out["mean"] = _json_number(float(np.mean(finite))) if finite.size else None
    out["infinite"] = int(a.size - finite.size)
    return out


def _json_number(x: Any) -> Any:
    """JSON has no infinity: a settling time that never came is reported as null ("never")."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if hasattr(x, "item"):  # a numpy scalar
        return _json_number(x.item())
    return x


def _fmt(x: Any) -> str:
    if x is None:
        return "never"
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


def _shown(entry: dict, plain: bool = True) -> str:
    """A criterion's or a worst case's value: a plain settling time's +inf is "never", an
    expression's "+inf" or "-inf"."""
    if entry.get("value_is") and not plain:
        return entry["value_is"]
    return _fmt(entry["value"])


def text(summary: dict) -> list[str]:
    """The summary for a person."""
    s = summary
    head = f"campaign {s.get('campaign', '')}: {s['runs']} runs"
    if s.get("expected") is not None and s["expected"] != s["runs"]:
        head += f" of {s['expected']}"
    head += " (" + ", ".join(f"{n} {k}" for k, n in sorted(s["status"].items())) + ")" if s["status"] else ""
    if s.get("variants"):
        head += f": {counted(s['cases'], 'case')}, each also flown as " + ", ".join(s["variants"])
    lines = [head]
    if s.get("ran") == 0:
        lines.append(f"this run   nothing to run: all {s['runs']} runs were saved before")
    elif s.get("ran") is not None:
        rate = f", {s['runs_per_minute']:.1f} runs/min" if s.get("runs_per_minute") else ""
        lines.append(f"this run   {counted(s['ran'], 'run')} in {s['wall_time_s']:.1f} s on "
                     f"{counted(s['workers'], 'worker')}{rate}"
                     + (f"; {s['resumed']} done before (resumed)" if s.get("resumed") else ""))
    if s.get("results"):
        lines.append(f"results    {s['results']}")
    width = max([44] + [len(c["criterion"]) for c in s["criteria"]])
    plain = {c["criterion"]: not c.get("expression") for c in s["criteria"]}
    if s["criteria"]:
        lines.append("")
        lines.append("require")
        for c in s["criteria"]:
            mark = "met   " if c["met"] else "MISSED"
            shown = _shown(c, plain[c["criterion"]])
            if c["per_run"]:
                detail = (f"{c['runs'] - c['violations']}/{c['runs']} runs, worst {shown}"
                          if c["samples"] else c.get("note", ""))
            else:
                detail = f"value {shown} over {c['samples']} samples" if c["samples"] else c.get("note", "")
            lines.append(f"  {mark}  {c['criterion']:<{width}} {detail}")
    if s["metrics"]:
        lines.append("")
        w = max([34] + [len(k) for k in s["metrics"]])
        lines.append(f"{'metric':<{w}} {'n':>5} {'min':>10} {'p5':>10} {'p50':>10} {'p95':>10} {'max':>10}")
        for k, q in s["metrics"].items():
            lines.append(f"{k:<{w}} {q['n']:>5} " + " ".join(f"{_fmt(q[n]):>10}" for n in ("min", "p5", "p50", "p95", "max")))
    if s["worst"]:
        lines.append("")
        lines.append("worst cases" + (f" (stand-alone missions in {s['worst_dir']})" if s.get("worst_dir") else ""))
        for w in s["worst"]:
            where = f"  {w['file']}" if w.get("file") else ""
            lines.append(f"  {w['criterion']:<{width}} #{w['rank']} {_shown(w, plain.get(w['criterion'], True)):>10}  "
                         f"case {w['case_id']} (index {w['index']}, {w['mission']}){where}")
            for name, path in (w.get("twin_files") or {}).items():
                lines.append(f"  {'':<{width}}    {'':>10}  its twin as {name}: {path}")
    if s["failed"]:
        lines.append("")
        lines.append(f"failed runs ({s['failures']}; the first {len(s['failed'])})" if s["failures"] > len(s["failed"])
                     else f"failed runs ({s['failures']})")
        for f in s["failed"]:
            twin = f", as {f['variant']}" if f.get("variant") else ""
            lines.append(f"  case {f['case_id']} (index {f['index']}{twin}): {f['status']}: {f['error']}")
    lines.append("")
    lines.append("verdict    " + ("PASS" if s["ok"] else "FAIL") + ("" if s["ok"] else (
        " (" + ", ".join(x for x in (f"{s['failures']} runs failed" if s["failures"] else "",
                                       "criteria missed" if not s["met"] else "") if x) + ")")))
    return lines
