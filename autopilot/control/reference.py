"""A planned heading reference that the design model can follow exactly, and the vehicle too.

A setpoint is reached by a plan made when it arrives, from where the reference is, and flown to
the end: the reference heading ψ_r(t) is a chain of segments, each a quintic polynomial in time
(continuous heading, rate and acceleration; bounded jerk), or a turn at a constant rate:

1. **a step** (the default when the limits allow it): one quintic from the reference's state
   (ψ, r, ṙ) to the setpoint at rest in HSM_REF_TIME seconds. It reaches the setpoint exactly, so
   the reference has no tail: 2 %, 0.5 % and any band are reached together, and what is left after
   it is the error the feedback has still to close. On the paper's design model a quintic of
   13.7 s settles a step within 2 % at 11.9 s asking 1.31° of rudder travel per degree of step;
   the filter reference of release 0.2 (a real pole and a damped pair) needed 1.35° for 12 s and
   reached 0.5 % only at 21 s.
2. **a turn** (when the step would turn faster than HSM_REF_RATE or accelerate beyond
   HSM_REF_ACC): a change of rate to a cruise rate U ≤ HSM_REF_RATE (a cubic smooth step of the
   rate: peak acceleration 1.5 ΔU/T), a turn at U, and a stop planned to end on the setpoint at
   rest. U is the largest that leaves room to stop: 0.75 (2U² − u₀²)/HSM_REF_ACC covers the
   distance.
3. **a stop** (moving towards the setpoint with no room to turn at a constant rate): one quintic
   over 2D/u₀, the time a symmetric deceleration takes.

The sway v_r and rudder δ_r that make the design model produce exactly this yaw motion follow from
inverting its yaw equation:

    δ_r  = (a_r − a21 v_r − a22 r_r) / b2
    v̇_r  = a11 v_r + a12 r_r + b1 δ_r        (the zero dynamics, pole a11 − b1 a21/b2)
    δ̇_r  = (j_r − a21 v̇_r − a22 a_r) / b2

so a controller can use δ_r, δ̇_r as feedforward and close the loop on the error to (v_r, r_r, ψ_r).
v_r is integrated with one RK4 step per control period.

**A moving setpoint.** A setpoint that changes while a plan runs (a guidance law's, every tick) is
planned for with the running plan's end kept, never less than MIN_PLAN_S on: a ramp of 1°/s is
followed 0.5° behind, where a fresh HSM_REF_TIME step for each new setpoint stayed 8.2° behind.

**Governed by the vehicle.** The design model believes the NPS AUV II turns at 9°/s on full
rudder; the hull turns at 4.5°/s, and a hull 25 % off the model at 3°/s. A reference that runs
ahead of what the vehicle can do winds the controller up and overshoots at the end of the turn.
So when the rudder saturates the controller `track`s: the plan is made again from the vehicle's
own state (its heading, rate, acceleration and sway), keeping its end time for a step; the turn
then proceeds at the rate the vehicle achieves, and the stop is planned from where the vehicle
really is, so it ends on the setpoint.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from autopilot.control.design import DesignError, DesignModel
from autopilot.geo import turn_angle, wrap_pi

STEP_SAMPLES = 24  # a step's quintic is checked against the limits at this many points
MIN_PLAN_S = 2.0  # no plan made again (after saturation, or for a moving setpoint) is shorter than this
GOVERNED_STOP = 0.5  # a governed stop decelerates at this share of HSM_REF_ACC
GOVERNED_LEAD_S = 1.0  # a governed turn's rate cap: the vehicle's rate this long on at its acceleration
GOVERNED_MIN_RATE = math.radians(0.5)  # a governed turn's rate cap is never below this


class Reference(NamedTuple):
    psi: float  # heading [rad], unwrapped
    r: float  # yaw rate [rad/s]
    a: float  # yaw acceleration [rad/s²]
    v: float  # sway [m/s]
    rudder: float  # δ_r [rad]
    rudder_rate: float  # δ̇_r [rad/s]
    v_dot: float


def quintic(p0: float, v0: float, a0: float, p1: float, v1: float, a1: float, T: float) -> tuple:
    """The coefficients (c0 … c5) of the quintic with these positions, rates and accelerations at
    0 and T (the minimum-jerk boundary-value solution)."""
    T2, T3 = T * T, T * T * T
    d = p1 - p0
    c3 = (20.0 * d - (8.0 * v1 + 12.0 * v0) * T - (3.0 * a0 - a1) * T2) / (2.0 * T3)
    c4 = (-30.0 * d + (14.0 * v1 + 16.0 * v0) * T + (3.0 * a0 - 2.0 * a1) * T2) / (2.0 * T3 * T)
    c5 = (12.0 * d - 6.0 * (v1 + v0) * T - (a0 - a1) * T2) / (2.0 * T3 * T2)
    return (p0, v0, 0.5 * a0, c3, c4, c5)


def quintic_at(c: tuple, t: float) -> tuple[float, float, float, float]:
    """(position, rate, acceleration, jerk) of a quintic at t."""
    c0, c1, c2, c3, c4, c5 = c
    p = c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
    v = c1 + t * (2.0 * c2 + t * (3.0 * c3 + t * (4.0 * c4 + t * 5.0 * c5)))
    a = 2.0 * c2 + t * (6.0 * c3 + t * (12.0 * c4 + t * 20.0 * c5))
    j = 6.0 * c3 + t * (24.0 * c4 + t * 60.0 * c5)
    return p, v, a, j


class Segment(NamedTuple):
    duration_s: float  # math.inf for the hold that ends a plan
    quintic: tuple | None  # its coefficients, or None for a constant rate from `start`
    start: float  # the heading at the segment's start (a constant-rate turn, a hold)
    rate: float  # the constant rate (0 for a hold)

    def at(self, t: float) -> tuple[float, float, float, float]:
        if self.quintic is not None:
            return quintic_at(self.quintic, t)
        return self.start + self.rate * t, self.rate, 0.0, 0.0


def _hold(heading: float) -> Segment:
    return Segment(math.inf, None, heading, 0.0)


class HeadingReference:
    """The planned reference (module docstring)."""

    def __init__(self, model: DesignModel, max_rate_radps: float, max_accel_radps2: float, step_s: float,
                 dt: float) -> None:
        self.dt = dt
        self.turn_cap: float | None = None  # the turn-rate cap of the turn in progress
        self._turn: tuple[int, float | None] | None = None  # a commanded turn waiting for its setpoint
        self._locked_for: float | None = None  # the setpoint a directed turn was planned for
        self._x = (0.0, 0.0, 0.0, 0.0)  # psi_r, r_r, a_r, v_r
        self._target: float | None = None  # the unwrapped heading the plan ends on
        self._setpoint: float | None = None  # the setpoint it was made for
        self._segments: list[Segment] = [_hold(0.0)]
        self._t = 0.0  # time into the first segment
        self._t_end = 0.0  # time left until the plan ends
        self._kind = "hold"  # what the plan is: step, turn, stop or hold (module docstring)
        self._governed = False  # planned again from the vehicle's state since the setpoint came
        self.retune(model, max_rate_radps, max_accel_radps2, step_s)

    def retune(self, model: DesignModel, max_rate_radps: float, max_accel_radps2: float, step_s: float) -> None:
        """New limits or a new design model (speed scheduling): the plan in flight is kept."""
        if model.zero_dynamics_pole() >= 0.0:
            raise DesignError(
                f"design model has unstable sway zero dynamics (pole {model.zero_dynamics_pole():.3f} 1/s); "
                "a yaw reference cannot be inverted through it"
            )
        self.model = model
        self.r_max_param = max_rate_radps
        self.r_max = min(max_rate_radps, self.turn_cap or math.inf)
        self.a_max = max_accel_radps2
        self.step_s = step_s

    @property
    def holding(self) -> bool:
        """The plan has ended: the reference rests on the setpoint."""
        return self._segments[0].duration_s == math.inf

    def reset(self, psi: float, r: float, a: float, v: float) -> None:
        """Start from the vehicle's state; the next setpoint is planned from here."""
        self._x = (psi, r, a, v)
        self._target = self._setpoint = None
        self._locked_for = None
        self._segments = [_hold(psi)]
        self._t = self._t_end = 0.0
        self._kind = "hold"

    def track(self, psi: float, r: float, a: float, v: float) -> None:
        """The vehicle cannot follow (its rudder is saturated): plan again from its own state,
        towards the same heading, ending no sooner than the plan it replaces."""
        if self._target is None:
            return
        x = self._x
        self._x = (x[0] + wrap_pi(psi - x[0]), r, a, v)
        self._governed = True
        self._plan(self._target, self._t_end if self._kind == "step" else 0.0)

    def command_turn(self, direction: int, max_rate_radps: float | None) -> None:
        """The next setpoint is to be reached turning this way (0: the shorter way), no faster
        than max_rate_radps (None: the configured limit)."""
        self._turn = (direction, max_rate_radps)

    # ---- planning --------------------------------------------------------------------------
    def _unwrapped(self, setpoint_rad: float) -> float | None:
        """The heading to plan for when the setpoint is new (or a turn was commanded), else None."""
        psi = self._x[0]
        if self._turn is not None:
            direction, rate = self._turn
            self._turn = None
            self.turn_cap = rate  # kept across retunes (speed scheduling) until the next turn
            self.r_max = self.r_max_param if rate is None else min(self.r_max_param, rate)
            self._locked_for = setpoint_rad if direction else None
            return psi + turn_angle(psi, setpoint_rad, direction)
        if setpoint_rad == self._setpoint and self._target is not None:
            return None
        if self._locked_for is not None and setpoint_rad == self._locked_for:
            return None
        self._locked_for = None
        return psi + turn_angle(psi, setpoint_rad)  # the shorter way from where the reference is

    def _plan(self, target: float, min_duration_s: float | None = None) -> None:
        """The plan from the reference's state to `target` (module docstring). min_duration_s:
        a plan made again while one runs (after saturation, or for a setpoint that moved), which
        keeps the running plan's end for a step."""
        p0, v0, a0, _ = self._x
        distance = target - p0
        s = 1.0 if distance > 0.0 else -1.0 if distance < 0.0 else (1.0 if v0 >= 0.0 else -1.0)
        dist, u0, b0 = abs(distance), v0 * s, a0 * s
        R, A = self._limits(u0, b0)
        self._target = target
        self._t = 0.0
        # 1. a step: a fresh setpoint's takes HSM_REF_TIME; one planned again after saturation keeps
        # the end of the step it replaces, unless the turn would get there sooner
        if min_duration_s is None:
            T = self.step_s
        else:
            T = max(min_duration_s, MIN_PLAN_S, math.sqrt(5.77 * dist / A), 1.875 * dist / R)
        c = quintic(p0, v0, a0, target, 0.0, 0.0, T)
        if (min_duration_s is None or T <= self._turn_duration(dist, u0, b0)) and all(
                abs(r) <= R * (1 + 1e-9) and abs(a) <= A * (1 + 1e-9) and (target - p) * s >= -1e-12
                for p, r, a, _ in (quintic_at(c, T * k / STEP_SAMPLES) for k in range(STEP_SAMPLES + 1))):
            self._segments = [Segment(T, c, p0, 0.0), _hold(target)]
            self._t_end, self._kind = T, "step"
            return
        # 3. a stop: moving towards the setpoint, with no room to change the rate at HSM_REF_ACC
        if u0 > 0.0 and 0.75 * u0 * u0 / self._stop_accel() >= dist:
            T = max(2.0 * dist / u0, self.dt)
            self._segments = [Segment(T, quintic(p0, v0, a0, target, 0.0, 0.0, T), p0, 0.0), _hold(target)]
            self._t_end, self._kind = T, "stop"
            return
        # 2. a turn: to the cruise rate U, at U, then a stop on the setpoint
        U, ta, pa, cruise, td = self._turn_plan(dist, u0, b0)
        pa = p0 + s * pa
        pd = pa + s * cruise
        self._segments = [Segment(ta, quintic(p0, v0, a0, pa, s * U, 0.0, ta), p0, 0.0),
                          Segment(cruise / U, None, pa, s * U),
                          Segment(td, quintic(pd, s * U, 0.0, target, 0.0, 0.0, td), pd, 0.0),
                          _hold(target)]
        self._t_end, self._kind = ta + cruise / U + td, "turn"

    def _turn_plan(self, dist: float, u0: float, b0: float) -> tuple[float, float, float, float, float]:
        """(U, the change of rate's duration and distance, the cruise's distance, the stop's
        duration) of a turn over `dist` from the rate u0 and acceleration b0 towards it."""
        R, A = self._limits(u0, b0)
        D = self._stop_accel()
        # the largest U with room to stop: 0.75 (U² − u0²)/A + 0.75 U²/D = dist
        U = max(min(math.sqrt((dist / 0.75 + u0 * u0 / A) / (1.0 / A + 1.0 / D)), R), 1e-9)
        ta = max(1.5 * abs(U - u0) / A, self.dt)
        da = ta * (u0 + U) / 2.0 + ta * ta * b0 / 12.0
        td = 1.5 * U / D
        return U, ta, da, max(0.0, dist - da - U * td / 2.0), td

    def _limits(self, u0: float, b0: float = 0.0) -> tuple[float, float]:
        """The rate and acceleration a plan may ask: a governed one (planned again from the vehicle's
        state because it could not follow) turns no faster than the vehicle will a moment on, at
        the acceleration it has now (GOVERNED_LEAD_S): not slower, which would ask the rudder to
        come off its limit at once, only to need it again."""
        R = self.r_max
        if self._governed:
            R = min(R, max(abs(u0) + GOVERNED_LEAD_S * max(0.0, b0), GOVERNED_MIN_RATE))
        return R, self.a_max

    def _stop_accel(self) -> float:
        """The deceleration a stop is planned with: a governed turn's rudder is at its limit, and
        the stop leaves it the time to come over (GOVERNED_STOP of HSM_REF_ACC)."""
        return self.a_max * (GOVERNED_STOP if self._governed else 1.0)

    def _turn_duration(self, dist: float, u0: float, b0: float) -> float:
        U, ta, _, cruise, td = self._turn_plan(dist, u0, b0)
        return ta + cruise / U + td

    # ---- the tick ------------------------------------------------------------------------
    def _advance(self) -> tuple[float, float, float, float]:
        """(ψ, r, a, jerk) one period on."""
        self._t += self.dt
        self._t_end = max(0.0, self._t_end - self.dt)
        segments = self._segments
        while self._t > segments[0].duration_s:
            self._t -= segments.pop(0).duration_s
        return segments[0].at(self._t)

    def update(self, setpoint_rad: float) -> Reference:
        """Advance by one period towards `setpoint_rad` (any multiple of 2π away: the short way,
        unless a directed turn was commanded)."""
        target = self._unwrapped(setpoint_rad)
        if target is not None:
            self._setpoint = setpoint_rad
            self._governed = False
            # a setpoint that moves while the plan runs (a guidance law's, every tick) keeps the plan's
            # end, so that a moving setpoint is followed within MIN_PLAN_S rather than always a step away
            self._plan(target, self._t_end if self._t_end > 0.0 else None)
        psi0, r0, a0, v0 = self._x
        psi, r, a, jerk = self._advance()
        # the zero dynamics: v̇ = a11 v + a12 r + b1 δ_r(v, r, a) with r, a along the plan (RK4; the
        # midpoint's r and a by their Taylor step, exact for the constant-jerk part)
        m = self.model
        k1v, k1r, k1a = m.a11 - m.b1 * m.a21 / m.b2, m.a12 - m.b1 * m.a22 / m.b2, m.b1 / m.b2
        h = 0.5 * self.dt
        r_mid = r0 + h * a0 + 0.5 * h * h * jerk
        a_mid = 0.5 * (a0 + a)

        def v_dot(v: float, rr: float, aa: float) -> float:
            return k1v * v + k1r * rr + k1a * aa

        s1 = v_dot(v0, r0, a0)
        s2 = v_dot(v0 + h * s1, r_mid, a_mid)
        s3 = v_dot(v0 + h * s2, r_mid, a_mid)
        s4 = v_dot(v0 + self.dt * s3, r, a)
        v = v0 + self.dt / 6.0 * (s1 + 2.0 * (s2 + s3) + s4)
        self._x = (psi, r, a, v)
        rudder = (a - m.a21 * v - m.a22 * r) / m.b2
        vd = m.a11 * v + m.a12 * r + m.b1 * rudder
        rudder_rate = (jerk - m.a21 * vd - m.a22 * a) / m.b2
        return Reference(psi, r, a, v, rudder, rudder_rate, vd)
