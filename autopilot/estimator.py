"""The firmware's state estimate, from the navigation solution and the measured rudder.

The controllers need v, r, ψ and the derivatives v̇, ṙ. The derivatives come from the firmware's
design model driven by the *measured* rudder (the servo's Status), never from the plant: the
firmware does not know it is simulated. Each tick the model predicts the state from the previous
estimate; the navigation measurement then corrects it with weight EST_GAIN (1: the measurement
as it is, smaller values filter sensor noise at the cost of lag).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

from autopilot.geo import LocalFrame, quaternion_xyzw_to_yaw, wrap_pi
from autopilot.messages import GlobalNavigationSolution

if TYPE_CHECKING:  # autopilot.control imports this module
    from autopilot.control.design import DesignModel


class Estimate(NamedTuple):
    t: float  # simulated time of the estimate [s]
    u: float  # surge over ground [m/s]
    v: float  # sway [m/s]
    r: float  # yaw rate [rad/s]
    psi: float  # heading [rad], in [−π, π)
    v_dot: float  # design-model sway acceleration [m/s²]
    r_dot: float  # design-model yaw acceleration [rad/s²]
    rudder: float  # measured rudder [rad]
    north_m: float
    east_m: float
    valid: bool  # a navigation solution has been received


class Estimator:
    def __init__(self, model: DesignModel, dt: float, gain: float, frame: LocalFrame) -> None:
        self.model = model
        self.dt = dt
        self.gain = gain
        self.frame = frame
        self._nav: GlobalNavigationSolution | None = None
        self._nav_fresh = False
        self.rudder_rad = 0.0
        self._x: tuple[float, float, float] | None = None  # (v, r, psi)
        self._pos = (0.0, 0.0)
        self._u = 0.0

    def retune(self, model: DesignModel, gain: float) -> None:
        self.model, self.gain = model, gain

    def on_nav(self, nav: GlobalNavigationSolution) -> None:
        self._nav = nav
        self._nav_fresh = True

    def realign(self, nav: GlobalNavigationSolution) -> None:
        """Take this solution as it is, whatever the gain: the sensor has realigned."""
        self._x = None
        self.on_nav(nav)

    def predicted_heading(self) -> float | None:
        """The heading one step ahead of the last estimate, or None before the first."""
        return None if self._x is None else self._x[2] + self.dt * self._x[1]

    def moving(self, threshold_mps: float) -> bool:
        return self._x is not None and math.hypot(self._u, self._x[0]) > threshold_mps

    def on_rudder(self, position_rad: float) -> None:
        if math.isfinite(position_rad):
            self.rudder_rad = position_rad

    def step(self, t: float) -> Estimate:
        m = self.model
        d = self.rudder_rad
        if self._x is not None:
            v, r, psi = self._x
            vd, rd = m.accelerations(v, r, d)
            v, r, psi = v + self.dt * vd, r + self.dt * rd, psi + self.dt * r
        if self._nav_fresh and self._nav is not None:
            nav = self._nav
            mv = nav.linear_velocity_body[1]
            mr = nav.angular_velocity_body[2]
            mpsi = quaternion_xyzw_to_yaw(nav.orientation_xyzw)
            if self._x is None or self.gain >= 1.0:
                v, r, psi = mv, mr, mpsi
            else:
                g = self.gain
                v += g * (mv - v)
                r += g * (mr - r)
                psi += g * wrap_pi(mpsi - psi)
            self._u = nav.linear_velocity_body[0]
            self._pos = self.frame.to_local(nav.latitude, nav.longitude)
            self._nav_fresh = False
        elif self._x is None:
            return Estimate(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, d, 0.0, 0.0, False)
        psi = wrap_pi(psi)
        self._x = (v, r, psi)
        vd, rd = m.accelerations(v, r, d)
        return Estimate(t, self._u, v, r, psi, vd, rd, d, self._pos[0], self._pos[1], True)
