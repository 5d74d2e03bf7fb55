"""The simulated vehicle in six degrees of freedom: the NPS AUV II hull (`plant.nps_auv2_6dof`), its
rudder, stern planes, bow planes and propeller, the surface and the seafloor, stepped by RK4.

State (SI units; NED frame, body axes forward–starboard–down; the first eight fields are
`plant.vehicle.PlantState`'s, with the same names and meaning):
    u, v, w        surge, sway and heave velocity relative to the water [m/s]
    p, q, r        roll, pitch and yaw rate [rad/s]
    north_m, east_m, depth_m   position of the body origin; depth positive down [m]
    phi, theta, psi            roll, pitch and heading (ZYX Euler angles) [rad], unwrapped
    rudder, stern, bow         rudder, stern-plane and bow-plane angles [rad] (both bow planes at `bow`)
    prop           propeller shaft speed [rad/s]
    grounded       the hull rests on the seafloor (set by `step`)

`step(state, inputs, params, env, dt)` is a pure function. The current enters the kinematics
only, as in `plant.vehicle`: (ṅ, ė) = R(φ, θ, ψ)(u, v, w) restricted to north and east, plus
(V_c cos β_c, V_c sin β_c); it is horizontal, so ż = −u sθ + v cθ sφ + w cθ cφ.

Contacts, applied after each step. Each is inelastic: the hull meets a boundary it cannot pass and
loses the velocity of its contact point into it, by the impulse the boundary gives it. For a
contact point r_c (body axes) and d = (−sθ, cθ sφ, cθ cφ) the unit downward vertical in body
axes, that point's depth rate is G·ν with G = (d, r_c × d); the impulse λG changes ν by λ M⁻¹G
(M with its added mass), λ chosen so that G·ν = 0 after it. (Removing the vertical velocity
directly would not do: with 6.0 t of surge and 23.8 t of heave mass, a tilted buoyant hull pressed
on a boundary would be driven along it for ever, energy from nowhere.)
- The surface. The centreline never rises above the waterline: depth_m ≥ 0, the contact at the
  origin. A vehicle that reaches it keeps its motion along the surface and, with its net
  buoyancy, rests there at depth 0 until its planes or its weight take it down. A breaching hull
  loses buoyancy as its volume leaves the water, which would float it with the deck awash (the
  centreline 0.26 m down) and bob it about that; but the bob, of stiffness B/height ≈ 101 kN/m on
  23.8 t of heave mass (ω ≈ 2 rad/s), is damped in reality by the waves it makes, which the data
  do not give (a stopped model hull would bob for minutes). The lid bounds the depth where the
  breach would, within half the hull's height, settles at once, and reads 0 at the surface as a
  ground station expects.
- The seafloor, flat at `env.water_depth_m`. The hull is a block of length × width × height about
  the origin; its lowest point, r_c = (±L/2, ±b/2, ±h/2) by the signs of d, lies
  (L/2)|sθ| + (b/2)|cθ sφ| + (h/2)|cθ cφ| below the origin. When that point reaches the bottom the
  vehicle is grounded: held there (the depth set so that the point rests on the bottom), the
  impulse at r_c taking the point's downward velocity (so a hull that lands bow first pivots about
  its bow); it slides on without friction (the data have none) and lifts off when its dynamics
  carry the point up. `altitude_m` is the clearance of that point (0 when grounded), the DVL's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from plant.actuators import PropellerParams, RudderParams, ServoParams, clamp, rudder_lagless_step
from plant.environment import Environment
from plant.nps_auv2_6dof import NpsAuv2Hull6Dof
from plant.vehicle import DIVERGED_SPEED_MPS, DIVERGED_YAW_RATE_RADPS

# Beyond these the simulation has diverged (plant.vehicle's argument, in six degrees of freedom):
# - every rate, roll and pitch as yaw, 180°/s: half a turn a second, an order of magnitude beyond
#   any manoeuvre of a 5.3 m, 5.4 t hull (its full-rudder turn is about 14°/s; its pitch and roll
#   pendulums, 0.26 and 0.88 rad/s, swing at 3°/s and 10°/s for a 10° amplitude);
# - every speed through the water, heave as surge and sway, 20 m/s;
# - pitch 85°: ZYX Euler angles are singular at ±90° (ψ̇ = (q sφ + r cφ)/cos θ); nearer than 5°
#   the kinematics, not the vehicle, decide the result. In service the depth autopilot keeps the
#   pitch within a few tens of degrees;
# - roll 90°: the vehicle on its side. Its metacentric height (6.1 cm) gives a righting moment of
#   W·0.061·sin φ, 3.3 kN·m at 90°, twenty times the heeling moment of a full-rudder turn
#   (m z_G u r ≈ 150 N·m), so only a broken integration gets there.
DIVERGED_PITCH_RAD = math.radians(85.0)
DIVERGED_ROLL_RAD = math.radians(90.0)


class PlantState6Dof(NamedTuple):
    u: float
    v: float
    r: float
    north_m: float
    east_m: float
    psi: float
    rudder: float
    prop: float
    w: float = 0.0
    p: float = 0.0
    q: float = 0.0
    depth_m: float = 0.0
    phi: float = 0.0
    theta: float = 0.0
    stern: float = 0.0
    bow: float = 0.0
    grounded: bool = False

    def ground_velocity_body(self, env: Environment) -> tuple[float, float, float]:
        """Velocity over ground in body axes, (forward, starboard, down): what a bottom-locked DVL
        reports. The current (horizontal, in NED) turned into body axes, Rᵀ v_c, plus (u, v, w)."""
        cn, ce = env.current_ned_mps
        sph, cph = math.sin(self.phi), math.cos(self.phi)
        sth, cth = math.sin(self.theta), math.cos(self.theta)
        sps, cps = math.sin(self.psi), math.cos(self.psi)
        return (self.u + cps * cth * cn + sps * cth * ce,
                self.v + (cps * sth * sph - sps * cph) * cn + (cps * cph + sph * sth * sps) * ce,
                self.w + (sps * sph + cps * cph * sth) * cn + (sth * sps * cph - cps * sph) * ce)

    @property
    def climb_rate_mps(self) -> float:
        """−ż: the rate of rise (positive up), from the body velocity."""
        sph, cph = math.sin(self.phi), math.cos(self.phi)
        sth, cth = math.sin(self.theta), math.cos(self.theta)
        return self.u * sth - self.v * cth * sph - self.w * cth * cph


class PlantInputs6Dof(NamedTuple):
    rudder_cmd_rad: float = 0.0
    prop_cmd_radps: float = 0.0
    rudder_stuck_rad: float | None = None  # a jammed rudder: held at this angle whatever the command
    stern_cmd_rad: float = 0.0
    bow_cmd_rad: float = 0.0  # both bow planes; 0 by default (the NPS AUV II dives on its stern planes)
    stern_stuck_rad: float | None = None  # jammed stern planes


@dataclass(frozen=True, slots=True)
class PlantParams6Dof:
    hull: NpsAuv2Hull6Dof = NpsAuv2Hull6Dof()
    rudder: RudderParams = RudderParams()
    propeller: PropellerParams = PropellerParams()
    stern: ServoParams = ServoParams()  # the rudder's servo: ±20° and a 0.1 s lag as npsauv.m, and 20°/s
    bow: ServoParams = ServoParams()


_new_state = tuple.__new__  # PlantState6Dof from a tuple of all its fields, without the keyword-handling __new__


def _servo(cmd: float, p: ServoParams, dynamic: bool) -> tuple[float, float, float]:
    """(target, 1/lag, slew limit) for the rates function; 1/lag = 0 when the angle is not a state."""
    if not dynamic:
        return (0.0, 0.0, 0.0)
    return (clamp(cmd, -p.limit_rad, p.limit_rad), 1.0 / p.lag_s, p.rate_limit_radps)


def _args(inputs: PlantInputs6Dof, params: PlantParams6Dof, env: Environment,
          rudder_dynamic: bool, prop_dynamic: bool, stern_dynamic: bool, bow_dynamic: bool) -> tuple:
    """What the rates function holds constant over a step, in its order."""
    cn, ce = env.current_ned_mps
    pp = params.propeller
    t_n, k_n = ((clamp(inputs.prop_cmd_radps, -pp.max_speed_radps, pp.max_speed_radps), 1.0 / pp.lag_s)
                if prop_dynamic else (0.0, 0.0))
    return (cn, ce, env.yaw_moment_Nm, *_servo(inputs.rudder_cmd_rad, params.rudder, rudder_dynamic), t_n, k_n,
            *_servo(inputs.stern_cmd_rad, params.stern, stern_dynamic),
            *_servo(inputs.bow_cmd_rad, params.bow, bow_dynamic))


def _held(state: PlantState6Dof, hull: NpsAuv2Hull6Dof, depth_m: float, arm: tuple[float, float, float] | None,
          into: float) -> PlantState6Dof:
    """The state at `depth_m`, the velocity of its contact point (the origin, or `arm` from it) into
    the boundary (`into` +1: down, −1: up) removed by the contact's impulse, ν += λ M⁻¹G."""
    s = state
    sph, cph = math.sin(s.phi), math.cos(s.phi)
    sth, cth = math.sin(s.theta), math.cos(s.theta)
    d = (-sth, cth * sph, cth * cph)  # the unit down vector in body axes
    if arm is None:
        G = (*d, 0.0, 0.0, 0.0)
    else:
        x, y, z = arm
        G = (*d, y * d[2] - z * d[1], z * d[0] - x * d[2], x * d[1] - y * d[0])
    nu = (s.u, s.v, s.w, s.p, s.q, s.r)
    rate = sum(g * n for g, n in zip(G, nu))
    if rate * into > 0.0:
        MG = [sum(m * g for m, g in zip(row, G)) for row in hull.mass_matrix_inverse]
        lam = -rate / sum(g * m for g, m in zip(G, MG))
        u, v, w, p, q, r = (n + lam * m for n, m in zip(nu, MG))
        s = s._replace(u=u, v=v, w=w, p=p, q=q, r=r)
    return s._replace(depth_m=depth_m)


def _lowest_point(state: PlantState6Dof, hull: NpsAuv2Hull6Dof) -> tuple[tuple[float, float, float], float]:
    """(r_c, its depth below the origin): the corner of the block hull that lies deepest."""
    sph, cph = math.sin(state.phi), math.cos(state.phi)
    sth, cth = math.sin(state.theta), math.cos(state.theta)
    d = (-sth, cth * sph, cth * cph)
    half = (0.5 * hull.length_m, 0.5 * hull.width_m, 0.5 * hull.height_m)
    arm = tuple(h if di >= 0.0 else -h for h, di in zip(half, d))
    return arm, sum(a * di for a, di in zip(arm, d))


def hull_bottom_depth_m(state: PlantState6Dof, hull: NpsAuv2Hull6Dof) -> float:
    """Depth of the lowest point of the block hull (length × width × height about the origin)."""
    sph, cph = math.sin(state.phi), math.cos(state.phi)
    sth, cth = math.sin(state.theta), math.cos(state.theta)
    return state.depth_m + (0.5 * hull.length_m * abs(sth) + 0.5 * hull.width_m * abs(cth * sph)
                            + 0.5 * hull.height_m * abs(cth * cph))  # = _lowest_point's depth


def altitude_m(state: PlantState6Dof, params: PlantParams6Dof, env: Environment) -> float | None:
    """Clearance of the hull's lowest point above the seafloor (what the DVL reports as altitude;
    0 when grounded); None in deep water (env.water_depth_m None)."""
    if env.water_depth_m is None:
        return None
    return env.water_depth_m - hull_bottom_depth_m(state, params.hull)


def _contacts(s: PlantState6Dof, hull: NpsAuv2Hull6Dof, env: Environment) -> PlantState6Dof:
    if s.depth_m < 0.0:
        s = _held(s, hull, 0.0, None, -1.0)
    floor = env.water_depth_m
    if floor is not None:
        arm, below_origin = _lowest_point(s, hull)
        if s.depth_m + below_origin >= floor:
            return _held(s, hull, floor - below_origin, arm, 1.0)._replace(grounded=True)
    return s._replace(grounded=False) if s.grounded else s


def step(state: PlantState6Dof, inputs: PlantInputs6Dof, params: PlantParams6Dof, env: Environment,
         dt: float) -> PlantState6Dof:
    """Advance the vehicle by dt seconds with the inputs held constant (zero-order hold).

    Classical RK4 (as `plant.integrator.rk4_step`), unrolled over the state for speed (a test checks
    both give the same step), then the surface and seafloor contacts. Actuators without lag, or
    stuck, are set before the step, as in `plant.vehicle.step`.
    """
    x = state
    rudder_dynamic = stern_dynamic = False
    if inputs.rudder_stuck_rad is not None:
        x = x._replace(rudder=inputs.rudder_stuck_rad)
    elif params.rudder.ideal_lag:
        x = x._replace(rudder=rudder_lagless_step(x.rudder, inputs.rudder_cmd_rad, params.rudder, dt))
    else:
        rudder_dynamic = True
    if inputs.stern_stuck_rad is not None:
        x = x._replace(stern=inputs.stern_stuck_rad)
    elif params.stern.ideal_lag:
        x = x._replace(stern=rudder_lagless_step(x.stern, inputs.stern_cmd_rad, params.stern, dt))
    else:
        stern_dynamic = True
    bow_dynamic = False
    if params.bow.ideal_lag:
        x = x._replace(bow=rudder_lagless_step(x.bow, inputs.bow_cmd_rad, params.bow, dt))
    elif inputs.bow_cmd_rad != 0.0 or x.bow != 0.0:  # held at zero (the default) its rate is 0: skip it
        bow_dynamic = True
    prop_dynamic = params.propeller.lag_s > 0.0
    if not prop_dynamic:
        lim = params.propeller.max_speed_radps
        x = x._replace(prop=clamp(inputs.prop_cmd_radps, -lim, lim))
    a = _args(inputs, params, env, rudder_dynamic, prop_dynamic, stern_dynamic, bow_dynamic)
    f = params.hull.rates
    u, v, r, n, e, psi, d, pr, w, p, q, z, ph, th, ds, db, _ = x
    h = 0.5 * dt
    # each stage's ẋ unpacked once (cheaper than indexing it twice); north, east and depth enter no rate
    (du1, dv1, dr1, dn1, de1, dpsi1, dd1, dpr1, dw1, dp1, dq1, dz1, dph1, dth1, dds1, ddb1) = f(
        u, v, r, psi, d, pr, w, p, q, ph, th, ds, db, a)
    (du2, dv2, dr2, dn2, de2, dpsi2, dd2, dpr2, dw2, dp2, dq2, dz2, dph2, dth2, dds2, ddb2) = f(
        u + h * du1, v + h * dv1, r + h * dr1, psi + h * dpsi1, d + h * dd1, pr + h * dpr1, w + h * dw1,
        p + h * dp1, q + h * dq1, ph + h * dph1, th + h * dth1, ds + h * dds1, db + h * ddb1, a)
    (du3, dv3, dr3, dn3, de3, dpsi3, dd3, dpr3, dw3, dp3, dq3, dz3, dph3, dth3, dds3, ddb3) = f(
        u + h * du2, v + h * dv2, r + h * dr2, psi + h * dpsi2, d + h * dd2, pr + h * dpr2, w + h * dw2,
        p + h * dp2, q + h * dq2, ph + h * dph2, th + h * dth2, ds + h * dds2, db + h * ddb2, a)
    (du4, dv4, dr4, dn4, de4, dpsi4, dd4, dpr4, dw4, dp4, dq4, dz4, dph4, dth4, dds4, ddb4) = f(
        u + dt * du3, v + dt * dv3, r + dt * dr3, psi + dt * dpsi3, d + dt * dd3, pr + dt * dpr3, w + dt * dw3,
        p + dt * dp3, q + dt * dq3, ph + dt * dph3, th + dt * dth3, ds + dt * dds3, db + dt * ddb3, a)
    c = dt / 6.0
    s = _new_state(PlantState6Dof, (
        u + c * (du1 + 2.0 * (du2 + du3) + du4),
        v + c * (dv1 + 2.0 * (dv2 + dv3) + dv4),
        r + c * (dr1 + 2.0 * (dr2 + dr3) + dr4),
        n + c * (dn1 + 2.0 * (dn2 + dn3) + dn4),
        e + c * (de1 + 2.0 * (de2 + de3) + de4),
        psi + c * (dpsi1 + 2.0 * (dpsi2 + dpsi3) + dpsi4),
        d + c * (dd1 + 2.0 * (dd2 + dd3) + dd4),
        pr + c * (dpr1 + 2.0 * (dpr2 + dpr3) + dpr4),
        w + c * (dw1 + 2.0 * (dw2 + dw3) + dw4),
        p + c * (dp1 + 2.0 * (dp2 + dp3) + dp4),
        q + c * (dq1 + 2.0 * (dq2 + dq3) + dq4),
        z + c * (dz1 + 2.0 * (dz2 + dz3) + dz4),
        ph + c * (dph1 + 2.0 * (dph2 + dph3) + dph4),
        th + c * (dth1 + 2.0 * (dth2 + dth3) + dth4),
        ds + c * (dds1 + 2.0 * (dds2 + dds3) + dds4),
        db + c * (ddb1 + 2.0 * (ddb2 + ddb3) + ddb4),
        x.grounded,
    ))
    floor = env.water_depth_m
    if s.depth_m < 0.0 or s.grounded or floor is not None and s.depth_m > floor - params.hull.length_m:
        return _contacts(s, params.hull, env)  # near a boundary: the exact test (L/2 + b/2 + h/2 ≤ L here)
    return s


def derivatives(state: PlantState6Dof, inputs: PlantInputs6Dof, params: PlantParams6Dof,
                env: Environment) -> tuple:
    """ẋ of the vehicle with every servo lagged (the ODE that `step` integrates), in state order
    without `grounded`, for tests and analysis. The contacts are not in it."""
    a = _args(inputs, params, env, not params.rudder.ideal_lag, params.propeller.lag_s > 0.0,
              not params.stern.ideal_lag, not params.bow.ideal_lag)
    s = state
    return params.hull.rates(s.u, s.v, s.r, s.psi, s.rudder, s.prop, s.w, s.p, s.q, s.phi, s.theta, s.stern,
                             s.bow, a)


def diverged(state: PlantState6Dof) -> tuple[str, float, float] | None:
    """(name, value, bound) of the first state beyond what the vehicle can do (the bound inf for
    a state that is only required to be finite, e.g. the position); None while every state is
    plausible. SI units, as the state's. `plant.vehicle.diverged`'s checks come first, in its order."""
    s = state
    for name, value, bound in (
            ("yaw_rate_radps", s.r, DIVERGED_YAW_RATE_RADPS), ("sway_mps", s.v, DIVERGED_SPEED_MPS),
            ("surge_mps", s.u, DIVERGED_SPEED_MPS), ("heave_mps", s.w, DIVERGED_SPEED_MPS),
            ("roll_rate_radps", s.p, DIVERGED_YAW_RATE_RADPS), ("pitch_rate_radps", s.q, DIVERGED_YAW_RATE_RADPS),
            ("pitch_rad", s.theta, DIVERGED_PITCH_RAD), ("roll_rad", s.phi, DIVERGED_ROLL_RAD)):
        if not abs(value) <= bound:  # NaN too
            return name, value, bound
    for name, value in (("heading_rad", s.psi), ("north_m", s.north_m), ("east_m", s.east_m),
                        ("depth_m", s.depth_m), ("rudder_rad", s.rudder), ("prop_radps", s.prop),
                        ("stern_rad", s.stern), ("bow_rad", s.bow)):
        if not math.isfinite(value):
            return name, value, math.inf
    return None


def trim(params: PlantParams6Dof, speed_mps: float, depth_m: float = 10.0) -> tuple[float, float, float, float]:
    """(w, θ, δs, n): straight, level running at `speed_mps` and constant depth, the net buoyancy
    carried by pitch and stern planes (v = p = q = r = φ = 0, rudder and bow planes at 0). Newton's
    method on u̇ = ẇ = q̇ = ż = 0 with a numerical Jacobian. At speed 0 there is no trim: zeros."""
    if speed_mps == 0.0:
        return (0.0, 0.0, 0.0, 0.0)
    hull = params.hull
    a = _args(PlantInputs6Dof(), params, Environment(), False, False, False, False)

    def residual(x):
        w, th, ds, n = x
        k = hull.rates(speed_mps, 0.0, 0.0, 0.0, 0.0, n, w, 0.0, 0.0, 0.0, th, ds, 0.0, a)
        return np.array([k[0], k[8], k[10], k[11]])

    x = np.array([0.0, 0.0, 0.0, hull.trim_propeller_radps(speed_mps)])
    scale = np.array([1e-3, 1e-4, 1e-4, 1e-2])
    for _ in range(30):
        f = residual(x)
        if np.all(np.abs(f) < 1e-13):
            break
        J = np.column_stack([(residual(x + dx) - residual(x - dx)) / (2 * dx[i])
                             for i, dx in enumerate(np.diag(scale))])
        x = x - np.linalg.solve(J, f)
    else:
        raise ValueError(f"no level trim of the NPS AUV II at {speed_mps} m/s and {depth_m} m "
                         f"(residual {np.abs(residual(x)).max():.3g})")
    limit = params.stern.limit_rad
    if not abs(x[2]) <= limit:
        raise ValueError(f"no level trim of the NPS AUV II at {speed_mps} m/s: the stern planes would need "
                         f"{math.degrees(x[2]):.1f}°, beyond their ±{math.degrees(limit):.0f}°")
    return tuple(float(t) for t in x)


def initial_state(
    params: PlantParams6Dof,
    heading_rad: float = 0.0,
    north_m: float = 0.0,
    east_m: float = 0.0,
    sway_mps: float = 0.0,
    yaw_rate_radps: float = 0.0,
    rudder_rad: float = 0.0,
    surge_mps: float | None = None,
    *,
    depth_m: float = 0.0,
    trimmed: bool = True,
) -> PlantState6Dof:
    """The vehicle at `surge_mps` (the hull's trim speed by default) and `depth_m` (0: at the
    surface). `plant.vehicle.initial_state`'s arguments, in its order. `trimmed`: below the surface
    and under way, the pitch, heave, stern planes and shaft speed of level running at that depth
    (`trim`), so that it holds it; at the surface, held there by the lid, and at rest (every
    velocity and the shaft speed zero), the vehicle starts level."""
    hull = params.hull
    u = hull.surge_speed_mps if surge_mps is None else surge_mps
    w = th = ds = 0.0
    prop = hull.trim_propeller_radps(u)
    if trimmed and depth_m > 0.0 and u != 0.0:
        w, th, ds, prop = trim(params, u, depth_m)
    return PlantState6Dof(u, sway_mps, yaw_rate_radps, north_m, east_m, heading_rad, rudder_rad, prop,
                          w=w, depth_m=depth_m, theta=th, stern=ds)


def _jacobian(params: PlantParams6Dof, state: PlantState6Dof, rows: tuple[int, ...], cols: tuple[int, ...],
              inputs: PlantInputs6Dof, eps: float = 1e-6):
    """Central-difference ∂ẋ[rows]/∂x[cols] at `state`, and ∂ẋ[rows]/∂(stern, rudder) through the
    servo states (the actuators frozen: their own dynamics not part of the hull's)."""
    base = list(state[:16])

    def f(x):
        return np.array(derivatives(PlantState6Dof(*x), inputs, params, Environment()))[list(rows)]

    out = []
    for c in cols:
        xp, xm = list(base), list(base)
        xp[c] += eps
        xm[c] -= eps
        out.append((f(xp) - f(xm)) / (2 * eps))
    return np.column_stack(out)


_V, _R, _RUDDER, _W, _Q, _Z, _THETA, _STERN = 1, 2, 6, 8, 10, 11, 13, 14


def linearise(params: PlantParams6Dof, speed_mps: float = 1.8):
    """Sway–yaw Jacobians (A 2×2 over v, r; B 2 over δr) at straight, level running at `speed_mps`
    at depth: `plant.vehicle.linearise`'s, the roll and the diving plane held at trim."""
    s = initial_state(params, surge_mps=speed_mps, depth_m=10.0)
    inp = PlantInputs6Dof(s.rudder, s.prop, stern_cmd_rad=s.stern)
    J = _jacobian(params, s, (_V, _R), (_V, _R, _RUDDER), inp)
    return tuple(map(tuple, J[:, :2])), tuple(J[:, 2])


def linearise_dive(params: PlantParams6Dof, speed_mps: float = 1.8, depth_m: float = 10.0):
    """The diving subsystem's Jacobians at level trim at `speed_mps` and `depth_m`: A (4×4) over
    (w, q, θ, z) and B (4) over the stern-plane angle δs, the other states held at trim."""
    s = initial_state(params, surge_mps=speed_mps, depth_m=depth_m)
    inp = PlantInputs6Dof(s.rudder, s.prop, stern_cmd_rad=s.stern)
    J = _jacobian(params, s, (_W, _Q, _THETA, _Z), (_W, _Q, _THETA, _Z, _STERN), inp)
    return tuple(map(tuple, J[:, :4])), tuple(J[:, 4])
