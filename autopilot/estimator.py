"""The firmware's state estimate, from the navigation solution and the measured rudder.

The controllers need v, r, ψ and the derivatives v̇, ṙ; guidance needs the position and the
surge speed. Everything comes from the navigation sensor's solution and the servo's measured
rudder (its Status), never from the plant: the firmware does not know it is simulated.

Two estimators, by EST_TYPE:

- `kalman` (the default): the navigation filter, `autopilot.navfilter.KalmanEstimator`: a Kalman
  filter on the design model, driven by the measured rudder, with the gyro's bias, the yaw
  acceleration the model does not explain and the current across the hull as states; its trust in
  the model falls while the vehicle manoeuvres, and it hands on each fusion's normalised
  innovation squared for the firmware's consistency check (docs/navigation.md);
- `blend`: the estimator of release 0.1 (`BlendEstimator`): each tick the design model predicts
  (v, r, ψ) one Euler step and the measurement corrects it by the fixed weight EST_GAIN (1: the
  measurement as it is). It is kept for comparison and for old parameter files.

Both hand on an `Estimate`: the sway over ground (what guidance and the paper's laws measure), the
yaw rate and heading, and v̇, ṙ from the design model driven by the measured rudder, as the laws
are written.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

from autopilot.geo import LocalFrame, quaternion_xyzw_to_yaw, wrap_pi
from autopilot.messages import GlobalNavigationSolution
from autopilot.params import EST_TYPES

if TYPE_CHECKING:  # autopilot.control imports this module
    from autopilot.control.design import DesignModel
    from autopilot.params import Params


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
    gyro_bias: float = 0.0  # estimated gyro bias [rad/s] (Kalman only)
    yaw_disturbance: float = 0.0  # estimated unknown yaw acceleration d [rad/s²] (Kalman only)
    heading_sd: float = 0.0  # the filter's 1σ heading uncertainty [rad] (Kalman only)


@dataclass(frozen=True)
class NoiseFigures:
    """The filter's noise figures, SI units: measurement standard deviations and process-noise
    densities (the standard deviation a random walk gains in one second, or of white noise
    integrated over one second)."""

    heading_rad: float
    yaw_rate_radps: float
    velocity_mps: float
    position_m: float
    gyro_bias_walk: float  # rad/s per √s
    yaw_accel: float  # rad/s² per √s (white, on ṙ)
    accel: float  # m/s² per √s (white, on v̇ and on the surge speed)
    disturbance_walk: float  # rad/s² per √s
    sway_offset_walk: float  # m/s per √s
    gyro_bias_initial: float = 0.0  # rad/s, 1σ at start
    model_error: float = 0.0  # the design model's relative error in a manoeuvre (share of each term)

    @classmethod
    def from_params(cls, p: "Params") -> "NoiseFigures":
        d = math.radians
        return cls(d(p["EST_HDG_NOISE"]), d(p["EST_RATE_NOISE"]), p["EST_VEL_NOISE"], p["EST_POS_NOISE"],
                   d(p["EST_GBIAS_RW"]), d(p["EST_YACC_NOISE"]), p["EST_ACC_NOISE"], d(p["EST_DIST_RW"]),
                   p["EST_SWAY_RW"], d(p["EST_GBIAS_INIT"]), p["EST_MODEL_ERR"])


class _Nav:
    """What the estimators share: the latest solution and the measured rudder."""

    def __init__(self, dt: float, frame: LocalFrame) -> None:
        self.dt = dt
        self.frame = frame
        self._nav: GlobalNavigationSolution | None = None
        self._nav_fresh = False
        self.rudder_rad = 0.0
        self.reset_reason: str | None = None

    def on_nav(self, nav: GlobalNavigationSolution) -> None:
        self._nav = nav
        self._nav_fresh = True

    def on_rudder(self, position_rad: float) -> None:
        if math.isfinite(position_rad):
            self.rudder_rad = position_rad


class BlendEstimator(_Nav):
    """Release 0.1's estimator: design-model prediction, blended with the measurement by EST_GAIN."""

    kind = "blend"

    def __init__(self, model: DesignModel, dt: float, gain: float, frame: LocalFrame) -> None:
        super().__init__(dt, frame)
        self.model = model
        self.gain = gain
        self._x: tuple[float, float, float] | None = None  # (v, r, psi)
        self._pos = (0.0, 0.0)
        self._u = 0.0

    def retune(self, model: DesignModel, params: "Params") -> None:
        self.model, self.gain = model, params["EST_GAIN"]

    def realign(self, nav: GlobalNavigationSolution) -> None:
        """Take this solution as it is, whatever the gain: the sensor has realigned."""
        self._x = None
        self.on_nav(nav)

    def predicted_heading(self) -> float | None:
        """The heading one step ahead of the last estimate, or None before the first."""
        return None if self._x is None else self._x[2] + self.dt * self._x[1]

    def moving(self, threshold_mps: float) -> bool:
        return self._x is not None and math.hypot(self._u, self._x[0]) > threshold_mps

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


def build_estimator(params: "Params", model: DesignModel, dt: float, frame: LocalFrame):
    """The estimator EST_TYPE selects."""
    if EST_TYPES[int(params["EST_TYPE"])] == "blend":
        return BlendEstimator(model, dt, params["EST_GAIN"], frame)
    from autopilot.navfilter import KalmanEstimator  # it builds on this module's Estimate and _Nav

    return KalmanEstimator(model, dt, NoiseFigures.from_params(params), frame)
