"""A heading reference that the design model can follow exactly.

The setpoint ψ_sp passes through a third-order, rate-limited filter

    r_des = clamp(ω_o · wrap(ψ_sp − ψ_r), ±r_max)
    ȧ_r   = ω_i² (r_des − r_r) − 2ζ ω_i a_r,   ṙ_r = a_r,   ψ̇_r = r_r

whose small-step characteristic polynomial s³ + 2ζ_iω_i s² + ω_i² s + ω_o ω_i² is matched to
(s + p)(s² + 2ζ ω_n s + ω_n²): one real pole p and a complex pair (ω_n, ζ). A real pole with a
lightly damped pair asks for about 20 % less rudder travel than a triple real pole for the same
2 % settling time (the default 0.3 rad/s, 0.475 rad/s, 0.6 settles a step in 12 s on the design
model). For large heading changes the turn rate is capped at r_max. The sway v_r and rudder δ_r that make the design model produce exactly this yaw motion
follow from inverting its yaw equation:

    δ_r  = (a_r − a21 v_r − a22 r_r) / b2
    v̇_r  = a11 v_r + a12 r_r + b1 δ_r        (the zero dynamics, pole a11 − b1 a21/b2)
    δ̇_r  = (ȧ_r − a21 v̇_r − a22 a_r) / b2

so a controller can use δ_r, δ̇_r as feedforward and close the loop on the error to (v_r, r_r, ψ_r).
The state is integrated with one RK4 step per control period.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from autopilot.control.design import DesignError, DesignModel
from autopilot.geo import wrap_pi


class Reference(NamedTuple):
    psi: float  # heading [rad], unwrapped
    r: float  # yaw rate [rad/s]
    a: float  # yaw acceleration [rad/s²]
    v: float  # sway [m/s]
    rudder: float  # δ_r [rad]
    rudder_rate: float  # δ̇_r [rad/s]
    v_dot: float


class HeadingReference:
    def __init__(
        self, model: DesignModel, pole_radps: float, wn_radps: float, zeta: float, max_rate_radps: float, dt: float
    ) -> None:
        self.dt = dt
        self.turn_cap: float | None = None  # the turn-rate cap of the turn in progress
        self.retune(model, pole_radps, wn_radps, zeta, max_rate_radps)
        self._x = (0.0, 0.0, 0.0, 0.0)  # psi_r, r_r, a_r, v_r
        self._target = 0.0
        self._turn: tuple[int, float | None] | None = None  # a commanded turn waiting for its setpoint
        self._locked_for: float | None = None  # the setpoint a directed turn was planned for

    def retune(self, model: DesignModel, pole_radps: float, wn_radps: float, zeta: float, max_rate_radps: float) -> None:
        if model.zero_dynamics_pole() >= 0.0:
            raise DesignError(
                f"design model has unstable sway zero dynamics (pole {model.zero_dynamics_pole():.3f} 1/s); "
                "a yaw reference cannot be inverted through it"
            )
        p, wn = pole_radps, wn_radps
        self.model = model
        wi2 = wn * wn + 2.0 * zeta * wn * p
        self.w_i = math.sqrt(wi2)
        self.two_zeta_wi = p + 2.0 * zeta * wn
        self.w_o = p * wn * wn / wi2
        self.r_max_param = max_rate_radps
        self.r_max = min(max_rate_radps, self.turn_cap or math.inf)

    def reset(self, psi: float, r: float, a: float, v: float) -> None:
        self._x = (psi, r, a, v)
        self._locked_for = None

    def track(self, psi: float, r: float, a: float, v: float) -> None:
        """Move the reference onto the vehicle's state (keeping a planned turn): while the rudder
        is saturated the vehicle cannot follow, and a reference that ran ahead would wind up."""
        x = self._x
        self._x = (x[0] + wrap_pi(psi - x[0]), r, a, v)

    def command_turn(self, direction: int, max_rate_radps: float | None) -> None:
        """The next setpoint is to be reached turning this way (0: the shorter way), no faster
        than max_rate_radps (None: the configured limit)."""
        self._turn = (direction, max_rate_radps)

    def _plan(self, psi_r: float, setpoint_rad: float) -> float:
        """The unwrapped target for the setpoint: directed turns keep their planned target."""
        if self._turn is not None:
            direction, rate = self._turn
            self._turn = None
            self.turn_cap = rate  # kept across retunes (speed scheduling) until the next turn
            self.r_max = self.r_max_param if rate is None else min(self.r_max_param, rate)
            delta = wrap_pi(setpoint_rad - psi_r)
            if direction > 0 and delta < 0.0:
                delta += 2.0 * math.pi
            elif direction < 0 and delta > 0.0:
                delta -= 2.0 * math.pi
            self._locked_for = setpoint_rad if direction else None
            return psi_r + delta
        if self._locked_for is not None and setpoint_rad == self._locked_for:
            return self._target
        self._locked_for = None
        return psi_r + wrap_pi(setpoint_rad - psi_r)

    def _f(self, psi: float, r: float, a: float, v: float) -> tuple[float, float, float, float, float]:
        """(ψ̇_r, ṙ_r, ȧ_r, v̇_r) and δ_r at a reference state."""
        m = self.model
        r_des = self.w_o * (self._target - psi)
        r_des = self.r_max if r_des > self.r_max else -self.r_max if r_des < -self.r_max else r_des
        jerk = self.w_i * self.w_i * (r_des - r) - self.two_zeta_wi * a
        rudder = (a - m.a21 * v - m.a22 * r) / m.b2
        v_dot = m.a11 * v + m.a12 * r + m.b1 * rudder
        return r, a, jerk, v_dot, rudder

    def update(self, setpoint_rad: float) -> Reference:
        """Advance by one period towards `setpoint_rad` (any multiple of 2π away: the short way)."""
        psi, r, a, v = self._x
        self._target = self._plan(psi, setpoint_rad)
        dt, h = self.dt, 0.5 * self.dt
        f = self._f
        k1 = f(psi, r, a, v)
        k2 = f(psi + h * k1[0], r + h * k1[1], a + h * k1[2], v + h * k1[3])
        k3 = f(psi + h * k2[0], r + h * k2[1], a + h * k2[2], v + h * k2[3])
        k4 = f(psi + dt * k3[0], r + dt * k3[1], a + dt * k3[2], v + dt * k3[3])
        s = dt / 6.0
        psi += s * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0])
        r += s * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1])
        a += s * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2])
        v += s * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3])
        self._x = (psi, r, a, v)
        _, _, jerk, v_dot, rudder = f(psi, r, a, v)
        m = self.model
        rudder_rate = (jerk - m.a21 * v_dot - m.a22 * a) / m.b2
        return Reference(psi, r, a, v, rudder, rudder_rate, v_dot)
