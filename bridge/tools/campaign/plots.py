"""A campaign's pictures (`--plot DIR`), from its rows alone:

    cdf.png                    the empirical CDF of every metric (each leg or waypoint one sample),
                               with each criterion's line: a per-run limit as a vertical line, a
                               percentile limit as the point the CDF must pass
    envelope.png               per base mission, quantile bands of the heading ψ(t) (5–95 %, 25–75 %,
                               the median) around the median setpoint
    sensitivity-METRIC.png     for each metric a criterion names (or the main ones), the metric of
                               each run (its worst leg or waypoint) against each varied input, runs
                               that miss a per-run criterion in red

A criterion is drawn where it is of one metric of the case's own run (`Criterion.metric`); a
difference, a ratio or a variant's metric is judged in the summary, not drawn.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

from bridge.files.campaign import Criterion
from bridge.files.criteria import unit_of
from bridge.files.text import OutputError, counted
from bridge.harness.metrics import LEG_KEYS, WAYPOINT_KEYS
from bridge.tools.campaign.summary import row_values
from bridge.tools.report import _pyplot, _save

DEFAULT_SENSITIVITY = ("settling_time_2pct_s", "overshoot_pct", "steady_state_error_deg", "rudder_total_variation_deg",
                       "cross_track_error_rms_on_line_m", "time_to_reach_s")


def _label(metric: str) -> str:
    unit = unit_of(metric)
    return f"{metric} [{unit}]" if unit else metric


def plot_all(directory: str | Path, rows: list[dict], criteria: Sequence[Criterion], legs: Sequence[int],
             waypoints: Sequence[int], inputs: Sequence[str], name: str) -> list[Path]:
    d = Path(directory)
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"--plot {d}: cannot create it: {e.strerror or e}") from None
    ok = [r for r in rows if r["status"] == "ok"]
    counts = {"leg": legs, "wp": waypoints}
    families = [(m, "leg") for m in LEG_KEYS if m != "heading_deg"] + [(m, "wp") for m in WAYPOINT_KEYS]
    present = [(m, f) for m, f in families if any(row_values(r, f, m, None, counts[f]) for r in ok)]
    out = []
    if present:
        out.append(_cdf(d / "cdf.png", ok, present, criteria, counts, name))
    if any(r.get("trace_heading_deg") is not None for r in ok):
        out.append(_envelope(d / "envelope.png", ok, name))
    named = [c.metric for c in criteria]
    chosen = [(m, f) for m, f in present if m in named] or [(m, f) for m, f in present if m in DEFAULT_SENSITIVITY]
    if inputs:
        for m, f in chosen:
            out.append(_sensitivity(d / f"sensitivity-{m}.png", ok, m, f, counts, inputs,
                                    [c for c in criteria if c.metric == m], name))
    return out


def _grid(n: int, ncols: int = 4, size: tuple[float, float] = (4.2, 3.2)):
    plt = _pyplot()
    ncols = min(ncols, n)
    nrows = math.ceil(n / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(size[0] * ncols, size[1] * nrows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return plt, fig, list(axes.flat[:n])


def _finish(plt, fig, path: Path, title: str, **title_kw) -> Path:
    """Every campaign figure's end: its suptitle, tight_layout below it (as many lines as the title
    has), saved to `path`, closed."""
    fig.suptitle(title, **title_kw)
    lines = title.count("\n") + 1
    fig.tight_layout(rect=(0, 0, 1, 1 - (0.15 + 0.22 * lines) / fig.get_figheight()))
    _save(fig, path)
    plt.close(fig)
    return path


def _cdf(path: Path, ok: list[dict], present, criteria, counts, name: str) -> Path:
    import numpy as np

    plt, fig, axes = _grid(len(present))
    for ax, (m, fam) in zip(axes, present):
        vals = np.sort(np.array([x for r in ok for x in row_values(r, fam, m, None, counts[fam])], dtype=float))
        finite = vals[np.isfinite(vals)]
        y = np.arange(1, len(vals) + 1) / len(vals)
        shown = np.where(np.isfinite(vals), vals, np.nan)
        ax.step(shown, y, where="post", color="C0", lw=1.4)
        if len(finite) < len(vals):
            ax.text(0.02, 0.04, f"{len(vals) - len(finite)} never", transform=ax.transAxes, color="C3", fontsize=8)
        for c in criteria:
            if c.metric != m:
                continue
            label = c.text
            if c.per_run or c.aggregate in ("max", "min", "mean"):
                for i, x in enumerate((c.threshold, -c.threshold) if c.absolute else (c.threshold,)):
                    ax.axvline(x, color="C3", ls="--", lw=1.2, label=label if i == 0 else None)
            else:
                q = c.quantile
                ax.plot([c.threshold], [q], "x", color="C3", ms=9, mew=2, label=label)
                ax.axhline(q, color="C3", ls=":", lw=0.8)
        ax.set_xlabel(_label(m))
        ax.set_ylabel("fraction of samples ≤ x")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
        if any(c.metric == m for c in criteria):
            ax.legend(fontsize=7, loc="lower right")
    return _finish(plt, fig, path, f"{name}: empirical CDFs over {counted(len(ok), 'run')} (red: requirements)")


def _envelope(path: Path, ok: list[dict], name: str) -> Path:
    import numpy as np

    missions = sorted({r["mission"] for r in ok if r.get("trace_heading_deg") is not None})
    plt, fig, axes = _grid(len(missions), ncols=2, size=(7.0, 4.5))
    for ax, mission in zip(axes, missions):
        runs = [r for r in ok if r["mission"] == mission and r.get("trace_heading_deg") is not None]
        dt = min(r["trace_dt_s"] for r in runs)
        n = max(round(len(r["trace_heading_deg"]) * r["trace_dt_s"] / dt) for r in runs)
        t = np.arange(n) * dt + min(r["trace_t0_s"] for r in runs)
        psi = np.full((len(runs), n), np.nan)
        ref = np.full((len(runs), n), np.nan)
        for i, r in enumerate(runs):
            ti = r["trace_t0_s"] + np.arange(len(r["trace_heading_deg"])) * r["trace_dt_s"]
            sel = t <= ti[-1] + 1e-9
            psi[i, sel] = np.interp(t[sel], ti, np.asarray(r["trace_heading_deg"], dtype=float))
            ref[i, sel] = np.interp(t[sel], ti, np.asarray(r["trace_setpoint_deg"], dtype=float))
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # columns after every run ended are all NaN
            q = {k: np.nanquantile(psi, k / 100.0, axis=0) for k in (5, 25, 50, 75, 95)}
            ref_med = np.nanmedian(ref, axis=0)
        ax.fill_between(t, q[5], q[95], color="C0", alpha=0.2, lw=0, label="ψ 5–95 %")
        ax.fill_between(t, q[25], q[75], color="C0", alpha=0.4, lw=0, label="ψ 25–75 %")
        ax.plot(t, q[50], color="C0", lw=1.3, label="ψ median")
        ax.plot(t, ref_med, color="k", lw=1.0, ls="--", label="setpoint (median)")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("heading [°]")
        ax.set_title(f"{mission}: {counted(len(runs), 'run')}", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    return _finish(plt, fig, path, f"{name}: heading envelope")


def _sensitivity(path: Path, ok: list[dict], metric: str, fam: str, counts, inputs: Sequence[str],
                 criteria: list[Criterion], name: str) -> Path:
    import numpy as np

    per_run = [c for c in criteria if c.per_run]
    worse_high = per_run[0].worse_is_higher if per_run else True
    runs = []
    for r in ok:
        v = row_values(r, fam, metric, None, counts[fam])
        if not v:
            continue
        bad = any(not all(c.holds(x) for x in row_values(r, fam, metric, c.scope, counts[fam], c.absolute))
                  for c in per_run if c.applies_to(r))
        if any(c.absolute for c in per_run):
            runs.append((r, max(v, key=abs), bad))  # the value farthest from 0, with its sign
        else:
            runs.append((r, max(v) if worse_high else min(v), bad))
    finite = [y for _, y, _ in runs if math.isfinite(y)]
    top = (max(finite) if finite else 1.0)
    plt, fig, axes = _grid(len(inputs), ncols=min(4, len(inputs)))
    for ax, key in zip(axes, inputs):
        xs = [r.get(key) for r, _, _ in runs]
        numeric = all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in xs if x is not None)
        if numeric:
            xv = np.array([np.nan if x is None else float(x) for x in xs])
        else:
            cats = sorted({str(x) for x in xs})
            xv = np.array([cats.index(str(x)) for x in xs], dtype=float)
            xv += np.linspace(-0.15, 0.15, len(xv)) if len(xv) > 1 else 0.0
            ax.set_xticks(range(len(cats)), cats, rotation=20, fontsize=8)
        yv = np.array([y if math.isfinite(y) else top * 1.05 for _, y, _ in runs])
        never = np.array([not math.isfinite(y) for _, y, _ in runs], dtype=bool)
        bad = np.array([b for _, _, b in runs], dtype=bool)
        ax.scatter(xv[~bad], yv[~bad], s=10, color="C0", alpha=0.7, lw=0)
        ax.scatter(xv[bad & ~never], yv[bad & ~never], s=14, color="C3", alpha=0.9, lw=0)
        if never.any():
            ax.scatter(xv[never], yv[never], s=22, color="C3", marker="^", label="never")
            ax.legend(fontsize=7)
        for c in per_run:
            for y in ((c.threshold, -c.threshold) if c.absolute else (c.threshold,)):
                ax.axhline(y, color="C3", ls="--", lw=1.0)
        ax.set_xlabel(key, fontsize=9)
        ax.set_ylabel(_label(metric), fontsize=9)
        if numeric:
            from matplotlib.ticker import MaxNLocator

            ax.xaxis.set_major_locator(MaxNLocator(4))
        ax.grid(alpha=0.3)
    return _finish(plt, fig, path, f"{name}: {metric} of each run ({'its worst' if per_run else 'largest'} leg or "
                   "waypoint) against each input" + ("\nred: misses " + ", ".join(c.text for c in per_run)
                                                     if per_run else ""), fontsize=10)
