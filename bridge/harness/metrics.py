"""Control-quality metrics, one definition everywhere (tests, reports, benchmarks; docs/missions.md).

For a heading leg with step Δ = ψd − ψ(0) and error e = ψ − ψd, ψd the target as the leg asked
for it (the shorter way, wrapped to ±180° from ψ(0); a clockwise or counter-clockwise turn however
far it goes):

    settling time (band b)  the last time |e| > b·|Δ| (0 if never); infinite (None) if still
                            outside the band at the end of the leg. Reported for b = 2 % and 5 %,
                            and for the tight band max(0.5 % of |Δ|, 0.05°)
    overshoot               max(0, max over the leg of sign(Δ)·e) / |Δ|, in %
    steady-state error      mean of e over the last 10 s of the leg, in degrees; None for a leg
                            without a steady part: one held until settled (it ends as soon as it
                            has settled, so its last 10 s are the end of its transient) or one
                            shorter than 10 s
    rudder total variation  Σ |δ_k − δ_(k−1)| over the leg in degrees, from the rudder at the
                            start of the leg
    rudder HF power share   with the leg's mean removed, the share of the rudder signal's power
                            (FFT) above 1 Hz
    rudder max              max |δ| in degrees
    heading error RMS       RMS of e over the last 10 s of the leg, in degrees (the hold's quality);
                            None where the steady-state error is
    rudder rate RMS         RMS of the servo's rate dδ_s/dt over the leg, in °/s (what wears a
                            real rudder: δ_s is the servo's position, not the command)
    estimate heading error  RMS over the leg of the firmware's estimated heading against the true
                            heading, in degrees (how well the navigation filter knows ψ)
    estimate yaw-rate error RMS over the leg of the estimated yaw rate against the true one, in °/s
    yaw rate within 3σ      the share (0..1) of the leg's samples whose estimated yaw rate is
                            within 3σ of the true one, σ the gyro's white noise (1σ) as the
                            mission configures it (sensors.nav.yaw_rate_noise_dps): an estimate
                            that trusts its gyro stays there ≥ 99.7 % of the time; None for a
                            gyro without noise (no σ to measure against)

ψ is the plant's true heading; δ is the rudder the controller commands (identical to the rudder
angle with an ideal actuator). For a leg without a step (Δ = 0) the relative metrics are None;
the last five are None when the log does not hold what they need.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.geo import turn_angle

SSE_WINDOW_S = 10.0
HF_CUTOFF_HZ = 1.0
TIGHT_BAND = 0.005  # settling_time_0p5pct_s: 0.5 % of the step ...
TIGHT_BAND_MIN_DEG = 0.05  # ... or this, whichever is larger (a small step's 0.5 % is below what sensors resolve)
YAW_RATE_SIGMAS = 3.0  # estimate_yaw_rate_within_3sigma: the band, in the gyro's white-noise σ


LEG_KEYS = (
    "heading_deg", "settling_time_2pct_s", "settling_time_5pct_s", "settling_time_0p5pct_s", "overshoot_pct",
    "steady_state_error_deg", "rudder_total_variation_deg", "rudder_max_deg", "rudder_hf_power_share",
    "heading_error_rms_deg", "rudder_rate_rms_dps", "estimate_heading_error_rms_deg",
    "estimate_yaw_rate_error_rms_dps", "estimate_yaw_rate_within_3sigma",
    "estimate_nis_heading", "estimate_nis_yaw_rate", "estimate_nis_velocity",
)
# the navigation filter's consistency over a leg: the mean of each sensor's normalised innovation
# squared (nis_* in the run log); 1 for a filter whose innovations are within their predicted
# covariance, well above 1 for one that trusts its model over that sensor
NIS_KEYS = (("estimate_nis_heading", "nis_heading"), ("estimate_nis_yaw_rate", "nis_yaw_rate"),
            ("estimate_nis_velocity", "nis_velocity"))


# the settling times (None: never settled, infinite in a campaign's rows)
SETTLING_KEYS = ("settling_time_2pct_s", "settling_time_5pct_s", "settling_time_0p5pct_s")


# the metrics of each waypoint in a mission report (waypoint_metrics also gives its item, position and radius)
WAYPOINT_KEYS = (
    "reached", "closest_approach_m", "time_to_reach_s", "cross_track_error_rms_m", "cross_track_error_max_m",
    "cross_track_error_rms_on_line_m",
)


# what a report says besides the metrics of a leg: its item's number (autopilot.mission.item_number),
# its hold (None: until settled), how long its clock ran (its time in AUTO), and whether the end of the
# run cut it short (mission_status)
LEG_STATUS_KEYS = ("item", "hold_s", "elapsed_s", "cut_short")


def leg_json(m: dict) -> dict:
    return {k: m[k] for k in LEG_KEYS + LEG_STATUS_KEYS if k in m}


def _wrap_deg(x):
    return (np.asarray(x) + 180.0) % 360.0 - 180.0


def settling_time(t: np.ndarray, err: np.ndarray, band: float) -> float | None:
    """Last time |err| > band, from t[0]; 0 if never; None if outside the band at the end."""
    outside = np.abs(err) > band
    if not outside.any():
        return 0.0
    if outside[-1]:
        return None
    last = int(np.nonzero(outside)[0][-1])
    # the first sample back inside the band after the last excursion
    return float(t[last + 1] - t[0])


def steady_window(duration_s: float, until_settled: bool) -> bool:
    """Whether a leg has a steady part for the steady-state error and the hold error: its last
    SSE_WINDOW_S, if it lasted that long and its end was not the moment it settled (a leg held
    until settled ends MIS_SETTLE_S after it came within MIS_SETTLE_DEG: its last 10 s are the
    end of its transient)."""
    return not until_settled and duration_s >= SSE_WINDOW_S - 1e-9


def hf_power_share(x: np.ndarray, rate_hz: float, cutoff_hz: float = HF_CUTOFF_HZ) -> float:
    if len(x) < 2:
        return 0.0
    spec = np.abs(np.fft.rfft(x - np.mean(x))) ** 2
    f = np.fft.rfftfreq(len(x), d=1.0 / rate_hz)
    total = float(spec[1:].sum())
    if total <= 0.0:
        return 0.0
    return float(spec[f > cutoff_hz].sum() / total)


def leg_metrics(
    t: np.ndarray,
    heading_deg: np.ndarray,
    setpoint_deg: float,
    rudder_deg: np.ndarray,
    rate_hz: float,
    rudder_before_deg: float | None = None,
    servo_deg: np.ndarray | None = None,
    estimate_deg: np.ndarray | None = None,
    servo_before_deg: float | None = None,
    est_yaw_rate_dps: np.ndarray | None = None,
    yaw_rate_dps: np.ndarray | None = None,
    yaw_rate_noise_dps: float | None = None,
    direction: int = 0,
    until_settled: bool = False,
    nis: dict | None = None,
) -> dict:
    """Metrics of one heading leg; t, heading, rudder (commanded), servo (its position), the
    estimated heading and the estimated and true yaw rates are the leg's samples, the heading on a
    continuous convention (the plant's: past 180° it reads 190°); yaw_rate_noise_dps the gyro's white
    noise (1σ). The step is the turn the leg asked for from the heading it began at: the shorter way
    (direction 0), or clockwise (1) or counter-clockwise (−1) however far that is (350° clockwise from
    0° is a +350° step, not −10°); e is the heading's error from that target.
    until_settled: the leg ended when it settled (no steady window: see steady_window). nis: the
    leg's nis_* columns of the run log (NIS_KEYS), averaged over the ticks that have one."""
    step = float(turn_angle(float(heading_deg[0]), float(setpoint_deg), direction, 360.0))
    e = np.asarray(heading_deg) - (float(heading_deg[0]) + step)
    start_rudder = rudder_deg[0] if rudder_before_deg is None else rudder_before_deg
    tv = float(np.abs(np.diff(np.concatenate(([start_rudder], rudder_deg)))).sum())
    window = t >= t[-1] - SSE_WINDOW_S + 1e-9
    duration = float(t[-1] - t[0] + 1.0 / rate_hz)
    steady = steady_window(duration, until_settled)
    out = {
        "heading_deg": round(float(setpoint_deg), 9),  # 2.0, not 2.0000000000000027 from radians
        "step_deg": step,
        "duration_s": duration,
        "settling_time_2pct_s": None,
        "settling_time_5pct_s": None,
        "settling_time_0p5pct_s": None,
        "overshoot_pct": None,
        "steady_state_error_deg": float(np.mean(e[window])) if steady else None,
        "rudder_total_variation_deg": tv,
        "rudder_max_deg": float(np.max(np.abs(rudder_deg))),
        "rudder_hf_power_share": hf_power_share(rudder_deg, rate_hz),
        "heading_error_rms_deg": float(np.sqrt(np.mean(e[window] ** 2))) if steady else None,
        "rudder_rate_rms_dps": None,
        "estimate_heading_error_rms_deg": None,
        "estimate_yaw_rate_error_rms_dps": None,
        "estimate_yaw_rate_within_3sigma": None,
        **{key: None for key, _ in NIS_KEYS},
    }
    for key, column in NIS_KEYS:
        values = None if nis is None else nis.get(column)
        if values is not None and np.any(np.isfinite(values)):
            out[key] = float(np.nanmean(values))
    if servo_deg is not None and len(servo_deg):
        start_servo = servo_deg[0] if servo_before_deg is None else servo_before_deg
        rate = np.diff(np.concatenate(([start_servo], servo_deg))) * rate_hz
        out["rudder_rate_rms_dps"] = float(np.sqrt(np.mean(rate ** 2)))
    if estimate_deg is not None and len(estimate_deg) and np.all(np.isfinite(estimate_deg)):
        est_err = _wrap_deg(estimate_deg - heading_deg)
        out["estimate_heading_error_rms_deg"] = float(np.sqrt(np.mean(est_err ** 2)))
    if (est_yaw_rate_dps is not None and yaw_rate_dps is not None and len(est_yaw_rate_dps)
            and np.all(np.isfinite(est_yaw_rate_dps))):
        rate_err = np.abs(np.asarray(est_yaw_rate_dps) - np.asarray(yaw_rate_dps))
        out["estimate_yaw_rate_error_rms_dps"] = float(np.sqrt(np.mean(rate_err ** 2)))
        if yaw_rate_noise_dps:
            out["estimate_yaw_rate_within_3sigma"] = float(np.mean(rate_err <= YAW_RATE_SIGMAS * yaw_rate_noise_dps))
    if abs(step) > 1e-9:
        out["settling_time_2pct_s"] = settling_time(t, e, 0.02 * abs(step))
        out["settling_time_5pct_s"] = settling_time(t, e, 0.05 * abs(step))
        out["settling_time_0p5pct_s"] = settling_time(t, e, max(TIGHT_BAND * abs(step), TIGHT_BAND_MIN_DEG))
        out["overshoot_pct"] = max(0.0, float(np.max(math.copysign(1.0, step) * e))) / abs(step) * 100.0
    return out


def rudder_before(cols: dict, first_row: int) -> float:
    """The rudder a leg starts from: the command of the row before it, or for a leg that starts
    the log, the rudder's actual initial angle (no command has acted yet)."""
    return cols["rudder_cmd_deg"][first_row - 1] if first_row > 0 else cols["rudder_deg"][0]


ON_LINE_M = 1.0  # a vehicle is "on the line" once it has come this close to it ...
ON_LINE_COURSE_DEG = 10.0  # ... with its course over ground within this of the line's direction


def mission_legs(cols: dict, rate_hz: float, items, yaw_rate_noise_dps: float | None = None) -> list[dict]:
    """Heading-leg metrics from a run's log columns, for the mission's HeadingLeg items; each
    says its `item`, the item's number (autopilot.mission.item_number), as the log's item column
    does. yaw_rate_noise_dps: the gyro's white noise (1σ), as the mission configures it."""
    from autopilot.mission import HeadingLeg, item_number

    item = cols["item"]
    out = []
    for i, leg in enumerate(items):
        if not isinstance(leg, HeadingLeg):
            continue
        idx = np.nonzero(item == item_number(i))[0]
        if len(idx) == 0:
            continue
        before = rudder_before(cols, idx[0])
        m = leg_metrics(
            cols["t_s"][idx], cols["heading_deg"][idx], math.degrees(leg.heading_rad),
            cols["rudder_cmd_deg"][idx], rate_hz, before,
            servo_deg=cols["rudder_deg"][idx], estimate_deg=cols["est_heading_deg"][idx],
            servo_before_deg=cols["rudder_deg"][idx[0] - 1] if idx[0] > 0 else None,
            est_yaw_rate_dps=cols["est_yaw_rate_dps"][idx], yaw_rate_dps=cols["yaw_rate_dps"][idx],
            yaw_rate_noise_dps=yaw_rate_noise_dps, direction=leg.direction, until_settled=leg.hold_s is None,
            nis={column: cols[column][idx] for _, column in NIS_KEYS if column in cols},
        )
        m["item"] = item_number(i)
        m["hold_s"] = leg.hold_s
        m["elapsed_s"] = len(idx) / rate_hz  # the leg's clock runs in AUTO only, one row a tick
        out.append(m)
    return out


def _item_ran_s(cols: dict, rate_hz: float, number: int) -> float:
    return int(np.count_nonzero(cols["item"] == number)) / rate_hz


def mission_status(cols: dict, rate_hz: float, executor, legs: list[dict], waypoints: list[dict]) -> dict:
    """Whether the mission started (AUTO entered, armed: the log's item column is the number of
    the mission's item then, 0 otherwise) and completed, and for each leg (from `mission_legs`) and waypoint
    (from `waypoint_metrics`, in place) whether the end of the run cut it short: it began and was
    neither left for the next item nor, for a timed item, ran its whole hold (a timed mission's
    run ends on the tick its last hold runs out, before the executor moves past it)."""
    started = bool(len(cols["item"]) and np.any(cols["item"] > 0))
    if executor is None:  # no items: nothing to complete once it started
        return {"mission_started": started, "mission_completed": started}
    items = executor.mission.items
    tick = 0.5 / rate_hz

    def cut_short(number: int) -> bool:
        i = number - 1  # the executor's index
        if i in executor.reached_s or i not in executor.started_s:
            return False
        hold = getattr(items[i], "hold_s", None) if i < len(items) else None
        return hold is None or _item_ran_s(cols, rate_hz, number) < hold - tick

    for m in legs:
        m["cut_short"] = cut_short(m["item"])
    for w in waypoints:
        w["cut_short"] = cut_short(w["item"])
    done = executor.finished or (executor.index == len(items) - 1 and executor.index in executor.started_s
                                 and not cut_short(executor.index + 1))
    return {"mission_started": started, "mission_completed": started and done}


def approach_rows(item_col: np.ndarray, number: int) -> np.ndarray:
    """The rows in which a waypoint may be approached: its own, and the next item's that ran after
    it (the vehicle goes on towards a fly-over waypoint after it switched, inside its circle), or
    to the end of the log if none did."""
    own = np.nonzero(item_col == number)[0]
    if not len(own):
        return own
    after = np.nonzero((item_col[own[-1] + 1:] > 0) & (item_col[own[-1] + 1:] != number))[0]
    if not len(after):
        return np.arange(own[0], len(item_col))
    start = own[-1] + 1 + after[0]
    later = np.nonzero(item_col[start:] != item_col[start])[0]
    return np.arange(own[0], start + (later[0] if len(later) else len(item_col) - start))


def waypoint_metrics(cols: dict, executor, frame, params) -> list[dict]:
    """Per-waypoint metrics from the plant's true track: its closest approach to the waypoint (over
    `approach_rows`) and whether that is within the acceptance radius it was judged by (`reached`:
    the radius_m it gives or GUID_WP_RADIUS, a wheel-over waypoint's default one widened to its
    wheel-over distance; its `turn`), the time from the item's start until the track first came
    within it, the cross-track error to the line the vehicle followed (from the previous waypoint,
    or from where it started), RMS and max over the leg and RMS once on the line (from the first
    sample within ON_LINE_M of it with the course over ground within ON_LINE_COURSE_DEG of its
    direction: a leg that starts from where the vehicle is begins on its line, but not yet along it)."""
    from autopilot.guidance import cross_track
    from autopilot.mission import Waypoint, item_number
    from autopilot.params import WAYPOINT_TURNS

    if executor is None:
        return []
    out = []
    for i, wp in enumerate(executor.mission.items):
        if not isinstance(wp, Waypoint):
            continue
        north, east = wp.position(frame)
        radius, turn = executor.acceptance.get(i, (wp.radius_m or params["GUID_WP_RADIUS"],
                                                   wp.turn or WAYPOINT_TURNS[int(params["GUID_WP_TURN"])]))
        entry = {
            "item": item_number(i), "north_m": north, "east_m": east, "radius_m": radius, "turn": turn,
            "reached": False, "closest_approach_m": None, "closest_approach_t_s": None,
            "time_to_reach_s": None, "cross_track_error_rms_m": None, "cross_track_error_max_m": None,
            "cross_track_error_rms_on_line_m": None,
        }
        near_rows = approach_rows(cols["item"], item_number(i))
        if len(near_rows):
            d = np.hypot(cols["north_m"][near_rows] - north, cols["east_m"][near_rows] - east)
            k = int(np.argmin(d))
            entry["closest_approach_m"] = float(d[k])
            entry["closest_approach_t_s"] = float(cols["t_s"][near_rows[k]])
            inside = np.nonzero(d <= radius)[0]
            if len(inside):
                entry["reached"] = True
                entry["time_to_reach_s"] = float(cols["t_s"][near_rows[inside[0]]] - executor.started_s[i])
        path = executor.paths.get(i)
        idx = np.nonzero(cols["item"] == item_number(i))[0]
        if path is not None and len(idx):
            y = np.array([cross_track(path.start, path.end, n, e)[1]
                          for n, e in zip(cols["north_m"][idx], cols["east_m"][idx])])
            entry["cross_track_error_rms_m"] = float(np.sqrt(np.mean(y**2)))
            entry["cross_track_error_max_m"] = float(np.max(np.abs(y)))
            north_i, east_i = cols["north_m"][idx], cols["east_m"][idx]
            course = np.arctan2(np.gradient(east_i), np.gradient(north_i)) if len(idx) > 1 else np.zeros(1)
            line = math.atan2(path.end[1] - path.start[1], path.end[0] - path.start[0])
            along = np.abs(np.angle(np.exp(1j * (course - line)))) <= math.radians(ON_LINE_COURSE_DEG)
            near = np.nonzero((np.abs(y) <= ON_LINE_M) & along)[0]
            if len(near):
                entry["cross_track_error_rms_on_line_m"] = float(np.sqrt(np.mean(y[near[0]:] ** 2)))
        out.append(entry)
    return out


# a waypoint's figures that describe the track (its reaching, if before, is a fact of the run)
WAYPOINT_TRACK_KEYS = ("closest_approach_m", "closest_approach_t_s", "cross_track_error_rms_m",
                       "cross_track_error_max_m", "cross_track_error_rms_on_line_m")


def null_diverged(cols: dict, rate_hz: float, divergence: dict | None, legs: list[dict], waypoints: list[dict]) -> None:
    """After the plant diverged (PlantBoard.diverged) the log holds no vehicle: the metrics of the
    leg or waypoint in progress then, and of any after it, become None (in place); the items
    done before keep theirs. An item is in progress if it has a row of the tick the divergence
    came in (the plant stops there, so that tick is the log's last of it) or later."""
    if divergence is None:
        return
    since = divergence["t_s"] - 1.0 / rate_hz - 1e-9
    t = cols["t_s"]

    def reached_it(number: int) -> bool:
        rows = t[cols["item"] == number]
        return bool(len(rows)) and float(rows[-1]) >= since

    for m in legs:
        if reached_it(m["item"]):
            m.update({k: None for k in LEG_KEYS if k != "heading_deg"})
    for w in waypoints:
        if reached_it(w["item"]):
            w.update({k: None for k in WAYPOINT_TRACK_KEYS})
