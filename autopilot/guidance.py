"""Waypoint guidance: line-of-sight along the path between consecutive waypoints (Fossen 2021,
Handbook of Marine Craft Hydrodynamics and Motion Control, 2nd ed., sect. 12.4).

For the straight line from p_k to p_(k+1) with path angle π_p, the along-track and cross-track
errors of the vehicle at (n, e) are

    x_e =  (n − n_k) cos π_p + (e − e_k) sin π_p
    y_e = −(n − n_k) sin π_p + (e − e_k) cos π_p

and the lookahead-based LOS law asks for the course χ_d = π_p − atan(y_e / Δ) (eq. 12.79), with
the lookahead distance Δ (GUID_LOOKAHEAD, about two hull lengths).

A current makes the vehicle crab: its course over ground χ differs from its heading ψ by the crab
angle β = atan2(v_g, u_g) of its velocity over ground in body axes, which the navigation solution
(a bottom-locked DVL or INS) measures. Steering the *heading* χ_d − β (GUID_CRAB on) keeps the
course on the line; plain LOS on heading would settle with a steady cross-track offset in a cross
current. β is low-pass filtered (GUID_CRAB_TAU) so that the fast sway of a turn does not feed back.
An integral term on y_e (ILOS, Børhaug, Pavlov & Pettersen 2008; Fossen 2021 eq. 12.108),
GUID_KI > 0, removes what a biased velocity measurement would leave.

Switching to the next line. A fly-over waypoint (the default, GUID_WP_TURN) is flown over: the
vehicle switches when it comes abeam of it (x_e ≥ the segment's length), at its closest approach on
the line, and the turn begins there; the acceptance radius judges whether it passed close enough
(the report's `reached`), and a missed circle never makes it loop back. (Switching on entering the
circle would turn radius_m early, and end a mission radius_m short of its last waypoint.) A
wheel-over waypoint starts the turn onto the next line at the wheel-over point, R·tan(Δχ/2) before
the corner, with R = U/r the radius of a turn at GUID_TURN_RATE and Δχ the change of course: the
vehicle then rolls out onto the next line instead of overshooting it by its turning radius (a
standard of marine track control; Fossen 2021, sect. 12.4, waypoint switching), and cuts the corner
by R(1/cos(Δχ/2) − 1). Δχ counts up to 90° only: past it tan(Δχ/2) grows without bound (11.4 R at
170°) while no early turn can roll out onto a line that doubles back, so the wheel-over distance is
at most R (26 m at 1.8 m/s and 4°/s), and at most half of either line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.geo import wrap_pi


@dataclass
class LosState:
    start: tuple[float, float]  # north, east of p_k [m]
    end: tuple[float, float]  # north, east of p_(k+1) [m]
    y_int: float = 0.0  # ILOS integral state [m]
    crab: float = 0.0  # filtered crab angle [rad]
    cross_track_m: float = 0.0
    along_track_m: float = 0.0
    distance_m: float = 0.0  # to the waypoint
    bearing_rad: float = 0.0  # the course asked for

    @property
    def path_angle(self) -> float:
        return math.atan2(self.end[1] - self.start[1], self.end[0] - self.start[0])

    @property
    def length_m(self) -> float:
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])


def cross_track(start: tuple[float, float], end: tuple[float, float], north: float, east: float) -> tuple[float, float]:
    """(along-track x_e, cross-track y_e) of a point relative to the line start → end; y_e > 0 to
    the right (starboard) of the direction of travel."""
    pi_p = math.atan2(end[1] - start[1], end[0] - start[0])
    dn, de = north - start[0], east - start[1]
    c, s = math.cos(pi_p), math.sin(pi_p)
    return dn * c + de * s, -dn * s + de * c


def los_heading(
    st: LosState,
    north: float,
    east: float,
    u_ground: float,
    v_ground: float,
    dt: float,
    lookahead_m: float,
    crab_compensation: bool,
    crab_tau_s: float,
    ki: float,
) -> float:
    """The heading setpoint for this tick; updates the guidance state (errors, ILOS, crab)."""
    x_e, y_e = cross_track(st.start, st.end, north, east)
    st.along_track_m, st.cross_track_m = x_e, y_e
    st.distance_m = math.hypot(st.end[0] - north, st.end[1] - east)
    pi_p = st.path_angle
    if ki > 0.0:
        denom = (y_e + ki * st.y_int) ** 2 + lookahead_m**2
        st.y_int += dt * lookahead_m * y_e / denom
        chi_d = pi_p - math.atan((y_e + ki * st.y_int) / lookahead_m)
    else:
        chi_d = pi_p - math.atan(y_e / lookahead_m)
    st.bearing_rad = wrap_pi(chi_d)
    if crab_compensation and math.hypot(u_ground, v_ground) > 0.2:
        beta = math.atan2(v_ground, u_ground)
        a = dt / (crab_tau_s + dt)
        st.crab += a * wrap_pi(beta - st.crab)
        return wrap_pi(chi_d - st.crab)
    return st.bearing_rad


WHEEL_OVER_MAX_TURN_RAD = math.pi / 2  # the course change a wheel-over point is computed for, at most


def wheel_over_m(st: LosState, next_end: tuple[float, float] | None, speed_mps: float, turn_rate_radps: float) -> float:
    """How far before the corner the turn onto the next line should start (0 without one)."""
    if next_end is None or turn_rate_radps <= 0.0:
        return 0.0
    nxt = math.atan2(next_end[1] - st.end[1], next_end[0] - st.end[0])
    turn = abs(wrap_pi(nxt - st.path_angle))
    next_len = math.hypot(next_end[0] - st.end[0], next_end[1] - st.end[1])
    d = max(speed_mps, 0.1) / turn_rate_radps * math.tan(min(turn, WHEEL_OVER_MAX_TURN_RAD) / 2.0)
    return min(d, 0.5 * st.length_m, 0.5 * next_len)


def reached(st: LosState, wheel_over: float | None = None) -> bool:
    """Whether to switch to the next line: abeam of the waypoint (fly-over, wheel_over None), or at
    the wheel-over point `wheel_over` metres before it (or within that of it, or abeam)."""
    if st.along_track_m >= st.length_m:
        return True
    return wheel_over is not None and (st.distance_m <= wheel_over or st.length_m - st.along_track_m <= wheel_over)
