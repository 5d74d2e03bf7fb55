"""What a run shows a person: the summary table and the plots (the JSON report's legs are
`bridge.harness.metrics.leg_json`, the CSV log `bridge.files.runlog`)."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

from bridge.files.text import OutputError, counted


def _fmt(x, unit: str, digits: int) -> str:
    if x is None:
        return "never"
    return f"{x:.{digits}f}{unit}"


def signed(x: float, digits: int) -> str:
    """x to `digits` decimals, without the minus sign of a value that rounds to zero (-0.0000)."""
    text = f"{x:.{digits}f}"
    return text[1:] if text.startswith("-") and float(text) == 0.0 else text


def _opt(x, digits: int, unit: str) -> str:
    return "-" if x is None else f"{x:.{digits}f}{unit}"


def _signed_opt(x, digits: int) -> str:
    """signed(x) with its degree sign; "-" for a metric the report has not (None: a diverged leg)."""
    return "-" if x is None else signed(x, digits) + "°"


def _pct(share) -> str:
    return "-" if share is None else f"{100 * share:.2f} %"


def _leg_cells(m: dict) -> tuple[str, ...]:
    """A leg's cells of the first table: settle 2 %, 5 %, overshoot, ss error, rudder TV, max, HF share."""
    fmt = _relative(m)
    return (fmt(m["settling_time_2pct_s"], " s", 2), fmt(m["settling_time_5pct_s"], " s", 2),
            fmt(m["overshoot_pct"], " %", 2), _signed_opt(m["steady_state_error_deg"], 4),
            _opt(m["rudder_total_variation_deg"], 2, "°"), _opt(m["rudder_max_deg"], 2, "°"),
            _pct(m["rudder_hf_power_share"]))


def _hold_cells(m: dict) -> tuple[str, ...]:
    """A leg's cells of the second table: settle 0.5 %, hold error, rudder rate, estimate error."""
    return (_relative(m)(m.get("settling_time_0p5pct_s"), " s", 2), _opt(m.get("heading_error_rms_deg"), 4, "°"),
            _opt(m.get("rudder_rate_rms_dps"), 3, " °/s"), _opt(m.get("estimate_heading_error_rms_deg"), 4, "°"))


def _relative(m: dict):
    """The formatter of a leg's metrics relative to its step: a leg without a step (overshoot None)
    has none, "-" rather than "never"."""
    return _fmt if m["overshoot_pct"] is not None else (lambda *_: "-")


def _cells(cells, widths, sep: str) -> str:
    return sep.join(f"{c:>{w}}" for c, w in zip(cells, widths))


LEG_NOTES = ("item: the mission item's number, from 1 (MAVLink's seq + 1); settle: the last time |ψ − ψd| > 2 % (5 %) of the step; ss error: the mean error over the "
             "leg's last 10 s ('-' for a leg held until settled, or shorter than 10 s: it has no steady part); "
             "HF share: the rudder's power above 1 Hz")
HOLD_NOTES = ("settle 0.5%: the last time |ψ − ψd| > 0.5 % of the step or 0.05°, whichever is larger; "
              "hold error: RMS of ψ − ψd over the leg's last 10 s ('-' as for ss error); rudder rate: RMS of "
              "the servo's rate; "
              "estimate error: RMS of the firmware's heading against the true one")


WAYPOINT_NOTES = ("closest: the true track's closest approach to the waypoint, on its leg and the next item's; "
                  "reached: within the radius (a wheel-over waypoint without its own radius: its wheel-over "
                  "distance, if larger than GUID_WP_RADIUS); time to reach: until the track first came within it")


NEVER_STARTED = ("mission never started: the vehicle was not put in AUTO (give --start, or switch to AUTO "
                 "from a ground station)")


def divergence_text(div: dict) -> str:
    """A report's `divergence` in words."""
    from bridge.harness.sim import diverged_state

    return f"the simulation diverged at {div['t_s']:.2f} s: {diverged_state(div, ': no vehicle does this')}"


# `auvemu mission` starts the mission itself, at the first tick every node is up: a node never up
NEVER_STARTED_LOCKSTEP = ("mission never started: it starts once every node is up (servo, ESC, nav), and the run "
                          "ended before they were")


def warning_lines(report: dict, never_started: str = NEVER_STARTED) -> list[str]:
    """What makes a report's figures mean less than they seem: a mission that never started (why:
    `never_started`, the words for the command that ran it) or did not complete, the legs and
    waypoints the end of the run cut short."""
    out = []
    if report.get("divergence"):
        out.append(divergence_text(report["divergence"]) + "; the plant stopped there and the metrics of what "
                   "ran then are null")
    if report.get("mission_started") is False:
        out.append(never_started)
    elif report.get("mission_completed") is False:
        out.append(f"mission not completed: the run ended at {report['sim_time_s']:.1f} s, before its last item was done")
    for m in report["legs"]:
        if m.get("cut_short"):
            hold = m.get("hold_s")
            out.append(f"item {m['item']} (heading) cut short at {m['elapsed_s']:.1f} s of its {hold:g} s hold"
                       if hold is not None else
                       f"item {m['item']} (heading) cut short at {m['elapsed_s']:.1f} s, before it settled")
    for w in report.get("waypoints") or []:
        if w.get("cut_short"):
            out.append(f"item {w['item']} (waypoint) cut short: not reached when the run ended")
        elif not w["reached"] and w.get("closest_approach_m") is not None:
            out.append(f"item {w['item']} (waypoint) missed: the track came within {w['closest_approach_m']:.1f} m of it, "
                       f"outside its {w['radius_m']:.1f} m radius")
    return [f"warning     {line}" for line in out]


def summary_lines(report: dict, never_started: str = NEVER_STARTED) -> list[str]:
    loop = report["loop"]
    wall = report["wall_time_s"]  # under a clock's resolution for a very short run: no ratio to show
    rt = f" ({report['sim_time_s'] / wall:,.0f}× real time)" if wall > 0 else ""
    lines = [
        f"mission     {report['mission']}",
        f"plant       {report['plant']}",
        f"controller  {report['controller']}",
        f"loop        {loop['rate_hz']} Hz, {counted(loop['ticks'], 'tick')}, {counted(loop['overruns'], 'overrun')}",
        f"time        {report['sim_time_s']:.1f} s simulated in {wall:.2f} s{rt}",
        *warning_lines(report, never_started),
        "",
        "item  heading   settle 2%  settle 5%  overshoot   ss error  rudder TV  rudder max  HF share",
    ]
    for m in report["legs"]:
        lines.append(f"{m['item']:>4}  {m['heading_deg']:>6.1f}°  "
                     + _cells(_leg_cells(m), (9, 9, 9, 9, 9, 10, 8), "  "))
    if not report["legs"]:
        lines.append("  (no heading legs)")
    else:
        lines += ["", "item  heading   settle 0.5%  hold error RMS  rudder rate RMS  estimate error RMS"]
        for m in report["legs"]:
            lines.append(f"{m['item']:>4}  {m['heading_deg']:>6.1f}°  "
                         + _cells(_hold_cells(m), (11, 14, 15, 18), "  "))
        lines += ["", *textwrap.wrap(LEG_NOTES, 96), *textwrap.wrap(HOLD_NOTES, 96)]
    wps = report.get("waypoints") or []
    if wps:
        lines += ["", "item  waypoint (north, east)     turn        closest / radius  reached  time to reach  "
                      "cross-track RMS  max     RMS on line"]
        for w in wps:
            lines.append(f"{w['item']:>4}  ({w['north_m']:>9.1f}, {w['east_m']:>9.1f}) m  {w['turn']:<10}  "
                         + _waypoint_cells(w))
        lines += [*textwrap.wrap(WAYPOINT_NOTES, 96)]
    return lines


def compare_lines(runs, sensors: str = "mission") -> list[str]:
    """`auvemu compare`'s tables: every controller's legs and waypoints on one mission, what the
    columns mean, and the step each leg ran."""
    first = runs[0]
    rep = first.report
    nav = {"mission": "the mission's", "ideal": "ideal", "realistic": "the NPS AUV II's realistic"}[sensors]
    lines = [f"mission {rep['mission']} on {rep['plant']}, {rep['loop']['rate_hz']} Hz, {nav} navigation sensors"]
    for m in first.legs:
        step = m.get("step_deg")
        lines.append(f"item {m['item']}: to {m['heading_deg']:.1f}°" + ("" if step is None else f" (a {step:+.1f}° step)"))
    lines.append("(sign): the law as printed, switching on sign(s); (sat): with a boundary layer, sat(s/Φ)")
    if first.legs:
        lines += ["", f"{'controller':<19} {'item':>4} {'settle 2%':>9} {'settle 5%':>9} {'overshoot':>9} "
                      f"{'ss error':>9} {'rudder TV':>11} {'rudder max':>10} {'HF share':>8}"]
        for r in runs:
            for m in r.report["legs"]:
                lines.append(f"{r.report['controller']:<19} {m['item']:>4} "
                             + _cells(_leg_cells(m), (9, 9, 9, 9, 11, 10, 8), " "))
        lines += ["", f"{'controller':<19} {'item':>4} {'settle 0.5%':>11} {'hold error RMS':>15} "
                      f"{'rudder rate RMS':>16} {'estimate error RMS':>19}"]
        for r in runs:
            for m in r.report["legs"]:
                lines.append(f"{r.report['controller']:<19} {m['item']:>4} "
                             + _cells(_hold_cells(m), (11, 15, 16, 19), " "))
        lines += ["", *textwrap.wrap(LEG_NOTES, 96), *textwrap.wrap(HOLD_NOTES, 96)]
    elif not rep.get("waypoints"):
        lines += ["", "(no heading legs and no waypoints)"]
    if rep.get("waypoints"):
        lines += ["", f"{'controller':<19} {'item':>4} {'closest / radius':>17} {'reached':>7} {'time to reach':>13} "
                      f"{'cross-track RMS':>15} {'max':>8} {'RMS on line':>11}"]
        for r in runs:
            for w in r.report.get("waypoints") or []:
                lines.append(f"{r.report['controller']:<19} {w['item']:>4} {_waypoint_cells(w, ' ')}")
        lines += [*textwrap.wrap(WAYPOINT_NOTES, 96)]
    return lines


def _waypoint_cells(w: dict, gap: str = "  ") -> str:
    """A waypoint's figures in the tables: closest approach / radius, reached, time to reach, the
    cross-track RMS, max and RMS on the line."""
    def metres(x, width):
        return f"{'-' if x is None else f'{x:.2f} m':>{width}}"

    closest = "-" if w["closest_approach_m"] is None else f"{w['closest_approach_m']:.2f}"
    t = "-" if w["time_to_reach_s"] is None else f"{w['time_to_reach_s']:.1f} s"
    return gap.join([f"{closest:>7} / {w['radius_m']:>5.1f} m", f"{'yes' if w['reached'] else 'NO':>7}", f"{t:>13}",
                     metres(w["cross_track_error_rms_m"], 15), metres(w["cross_track_error_max_m"], 8 if gap == " " else 7),
                     metres(w["cross_track_error_rms_on_line_m"], 11)])


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise OutputError("plotting needs matplotlib: pip install 'auvemu[plot]'") from None
    return plt


def _save(fig, path: str | Path) -> None:
    p = Path(path)
    fmt = p.suffix[1:].lower()
    if fmt not in fig.canvas.get_supported_filetypes():
        fmt = "png"  # written at exactly the path given (matplotlib would append .png)
    try:
        fig.savefig(p, dpi=110, format=fmt)
    except OSError as e:
        raise OutputError(f"{p}: cannot write the plot: {e.strerror or e}") from None


def plot_run(path: str | Path, cols: dict, title: str, waypoints: list[dict] | None = None,
             start: tuple[float, float] | None = None) -> None:
    """The quantities of the paper's Figures 5–9 against time, in one PNG; with waypoints, the
    north/east track with the waypoints and their acceptance circles beside them."""
    plt = _pyplot()
    fig = run_figure(plt, cols, title, waypoints, start)
    _save(fig, path)
    plt.close(fig)


def estimate_like_truth(heading_deg, est_heading_deg):
    """The estimated heading on the true heading's convention. The log's true heading is the
    plant's, continuous (a vehicle that turns past 180° reads 190°), the estimate is the firmware's,
    wrapped to ±180°: drawn as they are, the estimate would drop by 360° where the truth crosses
    180°. Each estimate is moved by whole turns to within 180° of the truth (as the log's setpoint
    is); NaN (no estimate yet) stays NaN."""
    import numpy as np

    truth = np.asarray(heading_deg, dtype=float)
    est = np.asarray(est_heading_deg, dtype=float)
    return truth + (est - truth + 180.0) % 360.0 - 180.0


def run_figure(plt, cols: dict, title: str, waypoints: list[dict] | None = None,
               start: tuple[float, float] | None = None):
    """plot_run's figure: sway, yaw rate, heading, (with an estimate) the estimate's error, the
    sliding surface and the rudder, against time; the track beside them with waypoints."""
    t = cols["t_s"]
    with_estimate = "est_heading_deg" in cols and _estimate_error(cols) is not None
    rows = 6 if with_estimate else 5
    if waypoints:
        fig = plt.figure(figsize=(16, 11 + 1.6 * (rows - 5)))
        grid = fig.add_gridspec(rows, 2, width_ratios=(1.1, 1.0))
        ax = [fig.add_subplot(grid[i, 0]) for i in range(rows)]
        for a in ax[1:]:
            a.sharex(ax[0])
        _track(fig.add_subplot(grid[:, 1]), cols, waypoints, start)
    else:
        fig, ax = plt.subplots(rows, 1, figsize=(9, 11 + 1.6 * (rows - 5)), sharex=True)
        ax = list(ax)
    ax[0].plot(t, cols["sway_mps"], color="tab:blue")
    ax[0].set_ylabel("sway v [m/s]")
    ax[0].set_title(f"{title}\n(paper Fig. 5–9: sway, yaw rate, heading, sliding surface, rudder)", fontsize=10)
    ax[1].plot(t, cols["yaw_rate_dps"], color="tab:blue", label="truth")
    if "est_yaw_rate_dps" in cols:
        ax[1].plot(t, cols["est_yaw_rate_dps"], color="tab:purple", lw=0.8, alpha=0.8, label="estimate")
        ax[1].legend(loc="upper right", fontsize=8)
    ax[1].set_ylabel("yaw rate r [°/s]")
    ax[2].plot(t, cols["heading_deg"], label="heading ψ (truth)", color="tab:blue")
    if "est_heading_deg" in cols:
        ax[2].plot(t, estimate_like_truth(cols["heading_deg"], cols["est_heading_deg"]), label="estimate ψ̂",
                   color="tab:purple", lw=0.8, alpha=0.8)
    ax[2].plot(t, cols["setpoint_deg"], "--", label="setpoint ψd", color="tab:red")
    ax[2].plot(t, cols["heading_ref_deg"], ":", label="controller reference", color="tab:green")
    ax[2].set_ylabel("heading [°]")
    ax[2].legend(loc="best", fontsize=8)
    rest = ax[3:]
    if with_estimate:
        # the estimate's error, on its own axis: on the heading's it is a hair's width
        rest[0].plot(t, _estimate_error(cols), color="tab:purple", lw=0.6)
        rest[0].axhline(0.0, color="grey", lw=0.5)
        rest[0].set_ylabel("estimate − truth [°]")
        rest = rest[1:]
    rest[0].plot(t, cols["s"], label="s", color="tab:blue")
    rest[0].plot(t, cols["s_c"], label="s_c = ṡ + βs", color="tab:orange", alpha=0.7)
    rest[0].set_ylabel("sliding surface")
    rest[0].legend(loc="upper right", fontsize=8)
    rest[1].plot(t, cols["rudder_cmd_deg"], label="command", color="tab:blue", lw=0.8)
    rest[1].plot(t, cols["rudder_deg"], label="rudder angle", color="tab:orange", lw=0.8, alpha=0.8)
    rest[1].set_ylabel("rudder δ [°]")
    rest[1].set_xlabel("time [s]")
    rest[1].legend(loc="upper right", fontsize=8)
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def _estimate_error(cols: dict):
    """The estimate's heading error against the truth, wrapped to ±180°; None if there is no
    estimate (all NaN) or it is the truth itself (nothing to draw)."""
    import numpy as np

    err = (np.asarray(cols["est_heading_deg"], dtype=float) - np.asarray(cols["heading_deg"], dtype=float)
           + 180.0) % 360.0 - 180.0
    if not np.any(np.isfinite(err)) or np.nanmax(np.abs(err)) == 0.0:
        return None
    return err


def _track(ax, cols: dict, waypoints: list[dict], start: tuple[float, float] | None) -> None:
    import matplotlib.patches as patches

    import numpy as np

    ax.plot(cols["east_m"], cols["north_m"], color="tab:blue", lw=1.2, label="track (truth)")
    prev = start
    said_closest = False
    for w in waypoints:
        n, e = w["north_m"], w["east_m"]
        if prev is not None:
            ax.plot([prev[1], e], [prev[0], n], "--", color="grey", lw=0.8)
        colour = "tab:red" if w["reached"] else "black"
        ax.add_patch(patches.Circle((e, n), w["radius_m"], fill=False, color=colour, ls="-" if w["reached"] else "--"))
        ax.plot(e, n, "o", color=colour, ms=4)
        ax.annotate(f"{w['item']}" + ("" if w["reached"] else " missed"), (e, n), textcoords="offset points",
                    xytext=(5, 5), fontsize=8, color=colour)
        if w.get("closest_approach_t_s") is not None:  # the closest approach, joined to its waypoint
            k = int(np.argmin(np.abs(cols["t_s"] - w["closest_approach_t_s"])))
            ax.plot([e, cols["east_m"][k]], [n, cols["north_m"][k]], ":", color=colour, lw=0.8)
            ax.plot(cols["east_m"][k], cols["north_m"][k], "x", color=colour, ms=5,
                    label="closest approach" if not said_closest else None)
            said_closest = True
        prev = (n, e)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_title("track, waypoints and acceptance circles (red: reached, the track came within the circle; "
                 "black dashed: missed)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)


def _envelope(x, n: int):
    """The min and max of x over windows of n samples, repeated over each window (a band)."""
    import numpy as np

    m = len(x) // n * n
    if m == 0:
        return x, x
    w = np.asarray(x[:m]).reshape(-1, n)
    lo, hi = np.repeat(w.min(axis=1), n), np.repeat(w.max(axis=1), n)
    return np.concatenate([lo, np.full(len(x) - m, lo[-1])]), np.concatenate([hi, np.full(len(x) - m, hi[-1])])


def plot_compare(path: str | Path, runs: list[tuple[str, dict, bool]], title: str) -> None:
    """Heading and rudder of several controllers on one mission, overlaid.

    `runs` are (label, log columns, chatters). A rudder that chatters is drawn as the light band it
    sweeps (its min and max over each half second), behind the others, which are drawn as lines on
    top, the smoothest last; the rudder axis is scaled to the runs that do not chatter, so that a
    bang-bang rudder does not hide them, and the clipped runs say so.
    """
    import numpy as np

    plt = _pyplot()
    fig, ax = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    calm = [c["rudder_cmd_deg"] for _, c, chatters in runs if not chatters]
    lim = 1.3 * max((float(np.percentile(np.abs(r), 99)) for r in calm if len(r)), default=0.0)
    colours = {label: f"C{i}" for i, (label, _, _) in enumerate(runs)}
    # the rudder panel, roughest first: the total variation per sample orders them
    order = sorted(runs, key=lambda run: -float(np.mean(np.abs(np.diff(run[1]["rudder_cmd_deg"])))) if len(run[1]["t_s"]) > 1 else 0.0)
    for label, cols, chatters in order:
        t, rudder = cols["t_s"], cols["rudder_cmd_deg"]
        rl = label + (" (chatters: the band it sweeps)" if chatters else "")
        if lim > 0 and len(t) and float(np.max(np.abs(rudder))) > lim:
            rl += " (clipped)"
        if chatters and len(t) > 1:
            lo, hi = _envelope(rudder, max(1, int(round(0.5 / (t[1] - t[0])))))
            ax[1].fill_between(t, lo, hi, color=colours[label], alpha=0.2, lw=0, label=rl)
        else:
            ax[1].plot(t, rudder, label=rl, color=colours[label], lw=1.2)
    for label, cols, _ in runs:
        ax[0].plot(cols["t_s"], cols["heading_deg"], label=label, color=colours[label], lw=1)
        ax[2].plot(cols["t_s"], cols["s"], label=label, color=colours[label], lw=1)
    if lim > 0:
        ax[1].set_ylim(-lim, lim)
    ax[1].legend(fontsize=7, loc="upper right")
    for label, cols, _ in runs:  # each controller's own: on waypoints the guidance steers each its own way
        ax[0].plot(cols["t_s"], cols["setpoint_deg"], "--", color=colours[label], lw=0.8,
                   label="setpoints (dashed)" if label == runs[0][0] else None)
    ax[0].set_ylabel("heading [°]")
    ax[0].set_title(title, fontsize=10)
    ax[0].legend(fontsize=8, loc="lower right")
    ax[1].set_ylabel("rudder command [°]")
    ax[2].set_ylabel("sliding variable s")
    ax[2].set_xlabel("time [s]")
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def _priority_text(p: dict | None) -> str:
    """A real-time run's scheduling (bench's `priority`, bridge/harness/priority.py) in words."""
    if not p or p.get("requested") is None:
        return "normal"
    return f"{p['policy']} {p['requested']}" if p["granted"] else f"normal ({p['policy']} {p['requested']} refused)"


def _met(rt: dict, target: str) -> str:
    """': met' or ': MISSED' for one of a real-time run's targets (bench's `targets_met`)."""
    met = (rt.get("targets_met") or {}).get(target)
    return "" if met is None else (": met" if met else ": MISSED")


def _during_text(d: dict | None) -> str:
    """What the whole machine did during a real-time run (bench's `machine_during_run`)."""
    if not d:
        return "machine during the run: not known here"
    return (f"machine busy {d['busy_percent_of_all_cpus']:g} % of {d['cpus']} CPUs, "
            f"host steal {d['steal_percent_of_all_cpus']:g} %")


def _plot_fleet(top, bottom, fleet: dict, machine: dict) -> None:
    """The fleet figure: CPU per vehicle-tick in lockstep against the fleet's size (flat if a
    vehicle costs the same however many fly), and the real-time run against its targets."""
    rows = fleet.get("lockstep") or []
    if rows:
        ns = [r["vehicles"] for r in rows]
        top.plot(ns, [r["us_per_vehicle_tick"] for r in rows], "o-")
        for r in rows:
            top.annotate(f"{r['vehicle_ticks_per_s']:,.0f} vehicle-ticks/s", (r["vehicles"], r["us_per_vehicle_tick"]),
                         textcoords="offset points", xytext=(4, -12), fontsize=7)
        top.set_xscale("log")
        top.minorticks_off()
        top.set_xticks(ns, [str(n) for n in ns])
        top.set_ylim(bottom=0)
    top.set_xlabel("vehicles in the fleet")
    top.set_ylabel("wall time per vehicle-tick, lockstep [µs]")
    top.set_title("fleet in lockstep: cost per vehicle (flat is good)", fontsize=9)
    bottom.axis("off")
    rt = fleet.get("realtime")
    if rt:
        e, t = rt["tick_period_error_ms"], rt["targets"]
        lines = [
            f"fleet in real time: {rt['vehicles']} vehicles at {rt['rate_hz']} Hz, {rt['seconds']:g} s,",
            f"  a ground station on the shared UDP endpoint ({rt['ground_station'].get('systems_heard')} systems heard)",
            f"tick start error p50 {e['p50_ms']:.3f} ms, p99 {e['p99_ms']:.3f} ms (target <= "
            f"{t['tick_period_error_p99_ms_max']:g}{_met(rt, 'tick_period_error_p99')}), max {e['max_ms']:.2f} ms",
            f"overruns {rt['overruns']} (late ticks {rt['late_ticks']}, task {rt['task_overruns']}; target 0"
            f"{_met(rt, 'overruns')})",
            f"CPU {rt['cpu_percent_of_one_core']} % of one core (target <= {t['cpu_percent_of_one_core_max']:g}"
            f"{_met(rt, 'cpu')})",
            f"load average (1, 5, 15 min) at its start: {rt.get('load_average_at_start')}",
            f"loop priority: {_priority_text(rt.get('priority'))}; {_during_text(rt.get('machine_during_run'))}",
        ]
        bottom.text(0.0, 0.95, "\n".join(lines), va="top", fontsize=9, family="monospace")


def plot_bench(path: str | Path, result: dict) -> None:
    """`auvemu bench --report`: one figure of the benchmark's figures."""
    plt = _pyplot()
    fig, ax = plt.subplots(2, 3, figsize=(18, 8))
    # lockstep speed, layer by layer, both plants
    rows = result["results"]
    def label(r: dict) -> str:
        return "+".join(r["layers"]) + (" (virtual)" if r["bus"] == "virtual" else "")

    labels = list(dict.fromkeys(label(r) for r in rows))
    width = 0.38
    for j, plant in enumerate(("linear", "nps_auv2")):
        by_label = {label(r): r["ticks_per_s"] for r in rows if r["plant"] == plant}
        vals = [by_label.get(k, 0) for k in labels]
        xs = [i + (j - 0.5) * width for i in range(len(labels))]
        bars = ax[0, 0].bar(xs, vals, width, label=plant)
        ax[0, 0].bar_label(bars, labels=[f"{v:,.0f}" for v in vals], fontsize=7)
    ax[0, 0].set_xticks(range(len(labels)), labels, fontsize=8)
    ax[0, 0].set_ylabel("lockstep ticks per second (median)")
    ax[0, 0].set_title("lockstep speed by layer\n(50 Hz loop: 2,500 ticks/s is 50x real time)", fontsize=9)
    ax[0, 0].legend(fontsize=8)
    rt = result.get("realtime")
    if rt:
        import numpy as np

        hist = rt.get("tick_period_error_histogram") or []
        e = rt["tick_period_error_ms"]
        if hist:
            # the scheduler's fine buckets, summed into 40 log-spaced bins
            top = max(edge for edge, _ in hist)
            bins = np.geomspace(1e-3, max(top, 2e-3) * 1.0001, 41)
            counts, _ = np.histogram([edge for edge, _ in hist], bins=bins, weights=[n for _, n in hist])
            ax[0, 1].stairs(counts, bins, fill=True, alpha=0.7)
            ax[0, 1].set_xscale("log")
            ax[0, 1].set_yscale("log")
            for q, style in (("p50_ms", ":"), ("p99_ms", "--"), ("max_ms", "-")):
                ax[0, 1].axvline(max(e[q], 1e-3), color="k", ls=style, lw=0.8, label=q.replace("_ms", ""))
            ax[0, 1].legend(fontsize=8)
        loop = rt.get("loop") or {}
        worst = (f"\nworst tick: start {loop['worst_start_error_ms']:.2f} ms off at {loop['worst_start_error_at_s']} s, "
                 f"longest {loop['longest_tick_ms']:.2f} ms of a {loop['period_ms']:g} ms period"
                 if loop.get("worst_start_error_at_s") is not None else "")
        ax[0, 1].set_title(f"real-time tick start error ({rt['seconds']:g} s, a ground station connected)\n"
                           f"p50 {e['p50_ms']:.3f} ms, p99 {e['p99_ms']:.3f} ms, max {e['max_ms']:.2f} ms, "
                           f"{rt['overruns']} overruns{worst}", fontsize=9)
        ax[0, 1].set_xlabel("lateness against the tick's due time [ms]")
        ax[0, 1].set_ylabel("ticks")
        lat = rt["command_to_actuator_ms"]
        samples = lat.get("samples_ms") or []
        if samples:
            ax[1, 0].plot(range(1, len(samples) + 1), samples, "o", ms=4)
        ax[1, 0].axhline(lat["control_period"], color="k", ls="--", lw=0.8, label="control period")
        ax[1, 0].set_title(f"command-to-actuator latency: CONDITION_YAW sent -> first ArrayCommand on it\n"
                           f"median {lat['median']} ms, max {lat['max']} ms", fontsize=9)
        ax[1, 0].set_xlabel("command number")
        ax[1, 0].set_ylabel("latency [ms]")
        ax[1, 0].set_ylim(bottom=0)
        ax[1, 0].legend(fontsize=8)
    m = result.get("machine", {})
    codec = result.get("codec_us_per_tick", {})
    text = [
        f"start-up to first HEARTBEAT: {result.get('startup_to_first_heartbeat_s')} s",
        f"peak RSS (real-time run): {rt['peak_rss_mb'] if rt else '-'} MB",
        f"CPU, real time: {rt['cpu_percent_of_one_core'] if rt else '-'} % of one core",
        f"real-time loop priority: {_priority_text(rt.get('priority')) if rt else '-'}",
        f"  {_during_text(rt.get('machine_during_run')) if rt else '-'}",
        "DroneCAN codec per tick (encode / decode):",
        f"  ours {codec.get('ours_encode_us')} / {codec.get('ours_decode_us')} µs, "
        f"pydronecan {codec.get('pydronecan_encode_us')} / {codec.get('pydronecan_decode_us')} µs",
        f"statistic: {result.get('statistic')} of repeated {result.get('sim_time_s')} s runs",
        f"machine: {m.get('cpu', '')}, {m.get('cores')} cores, {m.get('implementation')} {m.get('python')}",
    ]
    ax[1, 1].axis("off")
    ax[1, 1].text(0.0, 0.95, "\n".join(text), va="top", fontsize=9, family="monospace")
    _plot_fleet(ax[0, 2], ax[1, 2], result.get("fleet") or {}, m)
    for a in (ax[0, 0], ax[0, 1], ax[1, 0], ax[0, 2]):
        a.grid(alpha=0.3)
    fig.suptitle("auvemu bench", fontsize=11)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
