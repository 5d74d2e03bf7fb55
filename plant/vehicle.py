"""The simulated vehicle: a hull model, its rudder and propeller, and the environment, stepped by RK4.

State (SI units, NED frame, body axes forward–starboard–down):
    u, v      surge and sway velocity relative to the water [m/s]
    r         yaw rate [rad/s]
    north_m, east_m   position [m]
    psi       heading [rad], unwrapped (the integral of r)
    rudder    rudder angle [rad]
    prop      propeller shaft speed [rad/s]

`step(state, inputs, params, env, dt)` is a pure function. The current enters the kinematics only:
ṅ = u cos ψ − v sin ψ + V_c cos β_c and ė = u sin ψ + v cos ψ + V_c sin β_c.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol, Union

from plant.actuators import (
    PropellerParams,
    RudderParams,
    clamp,
    propeller_rate,
    rudder_lagless_step,
    rudder_rate,
)
from plant.environment import Environment
from plant.linear import LinearHull
from plant.nps_auv2 import NpsAuv2Hull


class Hull(Protocol):
    name: str
    surge_speed_mps: float

    def accelerations(
        self, u: float, v: float, r: float, rudder_rad: float, prop_radps: float, yaw_moment_Nm: float
    ) -> tuple[float, float, float]: ...

    def trim_propeller_radps(self, speed_mps: float) -> float: ...


HullModel = Union[LinearHull, NpsAuv2Hull]


# Beyond these the simulation has diverged: no state of the vehicle is this, whatever its model
# (a destabilising coefficient, a blown-up integration). The NPS AUV II, 5.3 m long, cruises at
# 1.8 m/s and tops out near 2.5 m/s; at full rudder (30°) it turns at about 14°/s (the linear
# model's steady turn, eq. 19: r = 0.24 rad/s with v = 1.06 m/s). A yaw rate of 180°/s is a half
# turn a second, thirteen times that; 20 m/s through the water, ahead or sideways, is eight times
# its top speed. Real runs, faults and currents included, stay an order of magnitude inside both.
DIVERGED_YAW_RATE_RADPS = math.pi  # 180°/s
DIVERGED_SPEED_MPS = 20.0


def diverged(state: "PlantState") -> tuple[str, float, float] | None:
    """(name, value, bound) of the first state beyond what the vehicle can do (the bound inf for
    a state that is only required to be finite, e.g. the position); None while every state is
    plausible. SI units, as the state's."""
    for name, value, bound in (("yaw_rate_radps", state.r, DIVERGED_YAW_RATE_RADPS),
                               ("sway_mps", state.v, DIVERGED_SPEED_MPS), ("surge_mps", state.u, DIVERGED_SPEED_MPS)):
        if not abs(value) <= bound:  # NaN too
            return name, value, bound
    for name, value in (("heading_rad", state.psi), ("north_m", state.north_m), ("east_m", state.east_m),
                        ("rudder_rad", state.rudder), ("prop_radps", state.prop)):
        if not math.isfinite(value):
            return name, value, math.inf
    return None


class PlantState(NamedTuple):
    u: float
    v: float
    r: float
    north_m: float
    east_m: float
    psi: float
    rudder: float
    prop: float

    def ground_velocity_body(self, env: Environment) -> tuple[float, float]:
        """Velocity over ground in body axes (what a bottom-locked DVL or INS reports)."""
        cn, ce = env.current_ned_mps
        c, s = math.cos(self.psi), math.sin(self.psi)
        return (self.u + cn * c + ce * s, self.v - cn * s + ce * c)


class PlantInputs(NamedTuple):
    rudder_cmd_rad: float = 0.0
    prop_cmd_radps: float = 0.0
    rudder_stuck_rad: float | None = None  # a jammed rudder: held at this angle whatever the command


@dataclass(frozen=True, slots=True)
class PlantParams:
    hull: HullModel
    rudder: RudderParams = RudderParams()
    propeller: PropellerParams = PropellerParams()


def initial_state(
    params: PlantParams,
    heading_rad: float = 0.0,
    north_m: float = 0.0,
    east_m: float = 0.0,
    sway_mps: float = 0.0,
    yaw_rate_radps: float = 0.0,
    rudder_rad: float = 0.0,
    surge_mps: float | None = None,
) -> PlantState:
    u = params.hull.surge_speed_mps if surge_mps is None else surge_mps
    prop = params.hull.trim_propeller_radps(u)
    return PlantState(u, sway_mps, yaw_rate_radps, north_m, east_m, heading_rad, rudder_rad, prop)


class _Args(NamedTuple):
    rudder_cmd: float
    prop_cmd: float
    rudder_dynamic: bool  # the rudder is a state of the ODE (lag > 0, not stuck)
    env: Environment


def _derivatives(
    u: float, v: float, r: float, psi: float, rudder: float, prop: float, a: _Args, p: PlantParams
) -> tuple[float, float, float, float, float, float, float, float]:
    du, dv, dr = p.hull.accelerations(u, v, r, rudder, prop, a.env.yaw_moment_Nm)
    c, s = math.cos(psi), math.sin(psi)
    cn, ce = a.env.current_ned_mps
    drudder = rudder_rate(rudder, a.rudder_cmd, p.rudder) if a.rudder_dynamic else 0.0
    dprop = propeller_rate(prop, a.prop_cmd, p.propeller)
    return (du, dv, dr, u * c - v * s + cn, u * s + v * c + ce, r, drudder, dprop)


def step(state: PlantState, inputs: PlantInputs, params: PlantParams, env: Environment, dt: float) -> PlantState:
    """Advance the vehicle by dt seconds with the inputs held constant (zero-order hold).

    Classical RK4 (as `plant.integrator.rk4_step`), unrolled over the state for speed; a test
    checks that both give the same step.
    """
    x = state
    rudder_dynamic = False
    if inputs.rudder_stuck_rad is not None:
        x = x._replace(rudder=inputs.rudder_stuck_rad)
    elif params.rudder.ideal_lag:
        x = x._replace(rudder=rudder_lagless_step(x.rudder, inputs.rudder_cmd_rad, params.rudder, dt))
    else:
        rudder_dynamic = True
    if params.propeller.lag_s <= 0.0:
        lim = params.propeller.max_speed_radps
        x = x._replace(prop=clamp(inputs.prop_cmd_radps, -lim, lim))
    a = _Args(inputs.rudder_cmd_rad, inputs.prop_cmd_radps, rudder_dynamic, env)
    u, v, r, n, e, psi, d, pr = x
    h = 0.5 * dt
    k1 = _derivatives(u, v, r, psi, d, pr, a, params)
    k2 = _derivatives(u + h * k1[0], v + h * k1[1], r + h * k1[2], psi + h * k1[5], d + h * k1[6], pr + h * k1[7],
                      a, params)
    k3 = _derivatives(u + h * k2[0], v + h * k2[1], r + h * k2[2], psi + h * k2[5], d + h * k2[6], pr + h * k2[7],
                      a, params)
    k4 = _derivatives(u + dt * k3[0], v + dt * k3[1], r + dt * k3[2], psi + dt * k3[5], d + dt * k3[6],
                      pr + dt * k3[7], a, params)
    w = dt / 6.0
    return PlantState(
        u + w * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]),
        v + w * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]),
        r + w * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2]),
        n + w * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3]),
        e + w * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4]),
        psi + w * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5]),
        d + w * (k1[6] + 2.0 * (k2[6] + k3[6]) + k4[6]),
        pr + w * (k1[7] + 2.0 * (k2[7] + k3[7]) + k4[7]),
    )


def derivatives(state: PlantState, inputs: PlantInputs, params: PlantParams, env: Environment) -> tuple:
    """ẋ of the vehicle with a lagged rudder (the ODE that `step` integrates), for tests and analysis."""
    a = _Args(inputs.rudder_cmd_rad, inputs.prop_cmd_radps, not params.rudder.ideal_lag, env)
    u, v, r, _n, _e, psi, d, pr = state
    return _derivatives(u, v, r, psi, d, pr, a, params)


def linearise(params: PlantParams, speed_mps: float = 1.8, eps: float = 1e-6):
    """Numerical sway–yaw Jacobians (A 2×2, B 2) of the hull at straight running at `speed_mps`."""
    hull = params.hull
    n0 = hull.trim_propeller_radps(speed_mps)

    def f(v: float, r: float, d: float) -> tuple[float, float]:
        _, dv, dr = hull.accelerations(speed_mps, v, r, d, n0, 0.0)
        return dv, dr

    def col(dfun):
        plus, minus = dfun(eps), dfun(-eps)
        return ((plus[0] - minus[0]) / (2 * eps), (plus[1] - minus[1]) / (2 * eps))

    cv = col(lambda e: f(e, 0.0, 0.0))
    cr = col(lambda e: f(0.0, e, 0.0))
    cd = col(lambda e: f(0.0, 0.0, e))
    A = ((cv[0], cr[0]), (cv[1], cr[1]))
    B = (cd[0], cd[1])
    return A, B
