"""Nonlinear 6-DOF model of the NPS AUV II: surge, sway, heave, roll, pitch and yaw.

Coefficients: Healey, A.J. and Lienard, D. (1993), "Multivariable sliding mode control for
autonomous diving and steering of unmanned underwater vehicles", IEEE J. Oceanic Eng. 18(3),
327–339, as Fossen's MSS toolbox codes them in `npsauv.m` (github.com/cybergalactic/MSS,
CRAFT/AUV/models/npsauv.m, commit 736a3d1, revision 2025-06-05). Every number below is that
file's, in its names; the 3-DOF model (`plant.nps_auv2`) is the horizontal cut of this one.

Notation (Fossen 2021, ch. 3 and sect. 10.3): ν = (u, v, w, p, q, r) are the velocities relative
to the water in body axes (forward, starboard, down), η = (n, e, z, φ, θ, ψ) the NED position
and the ZYX Euler angles. The scale factors are r2 = ρL²/2, r3 = ρL³/2, r4 = ρL⁴/2, r5 = ρL⁵/2,
and the model is

    M ν̇ = τ_hd(ν) + τ_cf(ν) + τ_δ(ν, δ, n) − g(η)
    η̇  = J(η) ν + (V_c cos β_c, V_c sin β_c, 0, 0, 0, 0)

M = M_RB + M_A (constant, inverted once):
    M_RB = [[m I₃, −m S(r_G)], [m S(r_G), I_G]],  r_G = (x_G, y_G, z_G),
    I_G = [[Ix, −Ixy, −Ixz], [−Ixy, Iy, −Iyz], [−Ixz, −Iyz, Iz]],
    M_A = −[[r3 X_u̇, 0, 0, 0, 0, 0], [0, r3 Y_v̇, 0, r4 Y_ṗ, 0, r4 Y_ṙ], [0, 0, r3 Z_ẇ, 0, r4 Z_q̇, 0],
            [0, r4 K_v̇, 0, r5 K_ṗ, 0, r5 K_ṙ], [0, 0, r4 M_ẇ, 0, r5 M_q̇, 0], [0, r4 N_v̇, 0, r5 N_ṗ, 0, r5 N_ṙ]].

τ_hd, the hydrodynamic and rigid-body Coriolis terms (npsauv.m's X_h … N_h, m the mass):
    X = r2(X_vv v² + X_ww w²) + r3(X_vr v r + X_wq w q + X_vp v p) + r4(X_qq q² + X_rr r² + X_pr p r + X_pp p²)
        + m(v r − w q + x_G(q² + r²) − y_G p q − z_G p r)
    Y = r2(Y_v u v + Y_vw v w) + r3(Y_p u p + Y_r u r + Y_vq v q + Y_wp w p + Y_wr w r) + r4(Y_pq p q + Y_qr q r)
        − m(u r − w p + x_G p q − y_G(p² + r²) + z_G q r)
    Z = r2(Z_w u w + Z_vv v²) + r3(Z_q u q + Z_vp v p + Z_vr v r) + r4(Z_pp p² + Z_pr p r + Z_rr r²)
        + m(v p − u q + x_G p r + y_G q r − z_G(p² + q²))
    K = r3(K_v u v + K_vw v w) + r4(K_p u p + K_r u r + K_vq v q + K_wp w p + K_wr w r) + r5(K_pq p q + K_qr q r)
        + (Iy − Iz) q r − Ixy p r − Iyz(r² − q²) + Ixz p q − m(y_G(v p − u q) − z_G(u r − w p))
    M = r3(M_uw u w + M_vv v²) + r4(M_uq u q + M_vp v p + M_vr v r) + r5(M_pp p² + M_pr p r + M_rr r²)
        − (Iz − Ix) p r + Ixy q r − Iyz p q − Ixz(p² − r²) + m(x_G(v p − u q) − z_G(w q − v r))
    N = r3(N_v u v + N_vw v w) + r4(N_p u p + N_r u r + N_vq v q + N_wp w p + N_wr w r) + r5(N_pq p q + N_qr q r)
        + (Ix − Iy) p q + Ixy(p² − q²) + Iyz p r − Ixz q r − m(x_G(u r − w p) − y_G(w q − v r))

τ_δ, the control surfaces and the propeller: rudder δr, stern planes δs, and a bow-plane pair at δb
each (npsauv.m's port and starboard bow planes enter only as their sum, with K_δb/2 = 0, so one
angle drives both: δbp + δbs = 2 δb); E = u·ε, with ε npsauv.m's propeller-wash factor:
    X_δ = r3(X_rδr u r δr + (X_qδs δs + 2 X_qδb/2 δb) u q) + r2(X_vδr u v δr + (X_wδs δs + 2 X_wδb/2 δb) u w
          + (X_δsδs δs² + X_δrδr δr²) u²) + E (r3 X_qδsn q δs + r2 (X_wδsn w δs + X_δsδsn u δs²))
          + r2 Cd0 (a|a| − u|u|),  a = 0.012 n  (n the shaft speed in rad/s)
    Y_δ = r2 Y_δr u² δr
    Z_δ = r2 u² (Z_δs δs + 2 Z_δb/2 δb) + E (r3 Z_qn q + r2 (Z_wn w + Z_δsn u δs))
    K_δ = r4 K_pn p E + r3 K_prop u³ + 2 r3 K_δb/2 u² δb
    M_δ = E (r4 M_qn q + r3 (M_wn w + M_δsn u δs)) + r3 u² (M_δs δs + 2 M_δb/2 δb)
    N_δ = r3 u² (N_prop + N_δr δr) + N_ext
  npsauv.m writes the propulsion as r2 Cd0 (|η|η − 1) u² with η = 0.012 n/u, and
  ε = −1 + sgn(n)/sgn(u)·(√(C_t + 1) − 1)/(√(C_t1 + 1) − 1), C_t = 0.004 L² |η|η, C_t1 = 0.004 L².
  Both divide by u. As in the 3-DOF model they are rewritten to stay finite at u = 0, identical for
  u > 0: the propulsion as above, and E = u ε = −u + sgn(n)(√(u² + 0.004 L² sgn(u) a|a|) − |u|)/(√(C_t1 + 1) − 1)
  (sgn(0) = +1 for u; the square root's argument, negative only for a propeller running astern
  hard while the vehicle moves ahead, where npsauv.m turns complex, is taken as 0). At the trim
  shaft speed n = u/0.012, η = 1 and E = 0.

τ_cf, the cross-flow drag: Healey & Lienard's strip integrals (`plant.crossflow`) with C_dy = 0.5
and C_dz = 0.6 over a hull 0.53 m high and 0.53 m wide (npsauv.m's Hx, Bx), integrated exactly
over x ∈ [−L/2, L/2]. npsauv.m's pitch moment takes the heave cross-flow as (w + x q) where its
force takes (w − x q); here both are (w − x q), the moment of the same strip force (see
`plant.crossflow`); the two agree wherever w = 0 or q = r = 0.

g(η), the restoring forces of a submerged body (Fossen 2021, sect. 4.1; MSS gvect.m), with the weight W = m g at r_G and
the buoyancy B at r_B = (x_B, y_B, z_B):
    g = [(W − B) sθ, −(W − B) cθ sφ, −(W − B) cθ cφ,
         −(y_G W − y_B B) cθ cφ + (z_G W − z_B B) cθ sφ,
          (z_G W − z_B B) sθ + (x_G W − x_B B) cθ cφ,
         −(x_G W − x_B B) cθ sφ − (y_G W − y_B B) sθ]
  z_G − z_B = 6.1 cm is the metacentric height of the submerged hull: roll and pitch are
  pendulums of stiffness W (z_G − z_B), natural frequencies √(W (z_G − z_B)/(Ix − r5 K_ṗ)) and
  √(W (z_G − z_B)/(Iy − r5 M_q̇)) (0.88 and 0.26 rad/s; Fossen's remus100.py computes them so).

Net buoyancy. npsauv.m trims the vehicle neutral (W = B); here B = W + `net_buoyancy_N`, default
+0.5 % of W (267 N), so that a vehicle that stops floats up, as a real AUV is ballasted to: the
REMUS 100 is trimmed +2.3 % (W = 299 N, B = 306 N; Prestero 2001, MIT/WHOI thesis) or +0.75 lbf
(+1.1 %; Hall & Anstee 2011, DSTO), small vehicles with coarse ballast. 0.5 % exceeds the ±0.3 %
by which sea-water density changes the buoyancy over a coastal survey (1022–1028 kg/m³), so the
vehicle still surfaces in lighter water.

The surface and the seafloor are contacts of the vehicle, not forces of the hull: see
`plant.vehicle_6dof`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Callable, Mapping

import numpy as np

from plant.crossflow import strip_cross_flow
from plant.nps_auv2 import GRAVITY_MPS2, LENGTH_M, MASS_KG, PROPELLER_ADVANCE_M, RHO_KGM3, WEIGHT_N
from plant.nps_auv2 import HYDRO_COEFFICIENTS as HORIZONTAL_COEFFICIENTS

NET_BUOYANCY_FRACTION = 0.005  # of the weight; see the module docstring
_PROP_WASH_CT = 0.008 / 2  # npsauv.m: C_t = 0.008 L² |η|η / 2


@dataclass(frozen=True, slots=True)
class NpsAuv2Hull6Dof:
    # Surge (Healey & Lienard 1993, via MSS npsauv.m)
    X_pp: float = 7.0e-3
    X_qq: float = -1.5e-2
    X_rr: float = 4.0e-3
    X_pr: float = 7.5e-4
    X_udot: float = -7.6e-3
    X_wq: float = -2.0e-1
    X_vp: float = -3.0e-3
    X_vr: float = 2.0e-2
    X_qds: float = 2.5e-2
    X_qdb2: float = -1.3e-3
    X_rdr: float = -1.0e-3
    X_vv: float = 5.3e-2
    X_ww: float = 1.7e-1
    X_vdr: float = 1.7e-3
    X_wds: float = 4.6e-2
    X_wdb2: float = 0.5e-2
    X_dsds: float = -1.0e-2
    X_drdr: float = -1.0e-2
    X_qdsn: float = 2.0e-3
    X_wdsn: float = 3.5e-3
    X_dsdsn: float = -1.6e-3
    Cd0: float = 0.00385
    # Sway
    Y_pdot: float = 1.2e-4
    Y_rdot: float = 1.2e-3
    Y_pq: float = 4.0e-3
    Y_qr: float = -6.5e-3
    Y_vdot: float = -5.5e-2
    Y_p: float = 3.0e-3
    Y_r: float = 3.0e-2
    Y_vq: float = 2.4e-2
    Y_wp: float = 2.3e-1
    Y_wr: float = -1.9e-2
    Y_v: float = -1.0e-1
    Y_vw: float = 6.8e-2
    Y_dr: float = 2.7e-2
    # Heave
    Z_qdot: float = -6.8e-3
    Z_pp: float = 1.3e-4
    Z_pr: float = 6.7e-3
    Z_rr: float = -7.4e-3
    Z_wdot: float = -2.4e-1
    Z_q: float = -1.4e-1
    Z_vp: float = -4.8e-2
    Z_vr: float = 4.5e-2
    Z_w: float = -3.0e-1
    Z_vv: float = -6.8e-2
    Z_ds: float = -7.3e-2
    Z_db2: float = -1.3e-2
    Z_qn: float = -2.9e-3
    Z_wn: float = -5.1e-3
    Z_dsn: float = -1.0e-2
    # Roll
    K_pdot: float = -1.0e-3
    K_rdot: float = -3.4e-5
    K_pq: float = -6.9e-5
    K_qr: float = 1.7e-2
    K_vdot: float = 1.2e-4
    K_p: float = -1.1e-2
    K_r: float = -8.4e-4
    K_vq: float = -5.1e-3
    K_wp: float = -1.3e-4
    K_wr: float = 1.4e-2
    K_v: float = 3.1e-3
    K_vw: float = -1.9e-1
    K_db2: float = 0.0
    K_pn: float = -5.7e-4
    K_prop: float = 0.0
    # Pitch
    M_qdot: float = -1.7e-2
    M_pp: float = 5.3e-5
    M_pr: float = 5.0e-3
    M_rr: float = 2.9e-3
    M_wdot: float = -6.8e-3
    M_uq: float = -6.8e-2
    M_vp: float = 1.2e-3
    M_vr: float = 1.7e-2
    M_uw: float = 1.0e-1
    M_vv: float = -2.6e-2
    M_ds: float = -4.1e-2
    M_db2: float = 3.5e-3
    M_qn: float = -1.6e-3
    M_wn: float = -2.9e-3
    M_dsn: float = -5.2e-3
    # Yaw
    N_pdot: float = -3.4e-5
    N_rdot: float = -3.4e-3
    N_pq: float = -2.1e-2
    N_qr: float = 2.7e-3
    N_vdot: float = 1.2e-3
    N_p: float = -8.4e-4
    N_r: float = -1.6e-2
    N_vq: float = -1.0e-2
    N_wp: float = -1.7e-2
    N_wr: float = 7.4e-3
    N_v: float = -7.4e-3
    N_vw: float = -2.7e-2
    N_dr: float = -1.3e-2
    N_prop: float = 0.0
    # Cross-flow drag: coefficients and the block-shaped hull's height and width (npsauv.m Hx, Bx)
    Cdy: float = 0.5
    Cdz: float = 0.6
    height_m: float = 0.53
    width_m: float = 0.53
    # Vehicle (npsauv.m: W = B = 53 400 N, m = W/g; CG 6.1 cm below the origin, CB at it)
    length_m: float = LENGTH_M
    mass_kg: float = MASS_KG
    Ix_kgm2: float = 2038.0
    Iy_kgm2: float = 13587.0
    Iz_kgm2: float = 13587.0
    Ixy_kgm2: float = -13.58
    Iyz_kgm2: float = -13.58
    Ixz_kgm2: float = -13.58
    xG_m: float = 0.0
    yG_m: float = 0.0
    zG_m: float = 0.061
    xB_m: float = 0.0
    yB_m: float = 0.0
    zB_m: float = 0.0
    net_buoyancy_N: float = NET_BUOYANCY_FRACTION * WEIGHT_N  # B − W; positive floats up
    rho_kgm3: float = RHO_KGM3
    gravity_mps2: float = GRAVITY_MPS2
    surge_speed_mps: float = 1.8  # initial (trim) speed
    # Derived once: the mass matrix, its inverse and the compiled right-hand side
    mass_matrix: tuple = field(init=False, repr=False, compare=False)
    mass_matrix_inverse: tuple = field(init=False, repr=False, compare=False)
    rates: Callable = field(init=False, repr=False, compare=False)

    name = "nps_auv2_6dof"

    def __post_init__(self) -> None:
        M = _mass_matrix(self)
        sym = 0.5 * (M + M.T)
        if not (np.all(np.isfinite(M)) and np.linalg.eigvalsh(sym).min() > 0.0):
            diag = ", ".join(f"{x:.4g}" for x in np.diag(M))
            raise ValueError(
                f"the mass matrix is not physical (diagonal {diag}; not positive definite): the mass, the "
                "inertias or the added-mass coefficients (X_udot … N_rdot) are out of proportion")
        Minv = np.linalg.inv(M)
        object.__setattr__(self, "mass_matrix", tuple(tuple(float(x) for x in row) for row in M))
        object.__setattr__(self, "mass_matrix_inverse", tuple(tuple(float(x) for x in row) for row in Minv))
        object.__setattr__(self, "rates", _compile(self, Minv))

    def __reduce__(self):  # the compiled closure does not pickle; rebuild from the coefficients
        return (_rebuild, (type(self), {f.name: getattr(self, f.name) for f in fields(self) if f.init}))

    @property
    def weight_N(self) -> float:
        return self.mass_kg * self.gravity_mps2

    @property
    def buoyancy_N(self) -> float:
        return self.weight_N + self.net_buoyancy_N

    @property
    def yaw_inertia_kgm2(self) -> float:
        return self.Iz_kgm2 - self.rho_kgm3 / 2 * self.length_m**5 * self.N_rdot

    @property
    def metacentric_height_m(self) -> float:
        """z_G − z_B: the restoring arm of roll and pitch (positive: CG below CB, stable)."""
        return self.zG_m - self.zB_m

    def trim_propeller_radps(self, speed_mps: float) -> float:
        """Shaft speed for straight, level running at `speed_mps` (a = u: the propulsion balances the drag)."""
        return speed_mps / PROPELLER_ADVANCE_M


def _rebuild(cls, kwargs):
    return cls(**kwargs)


HYDRO_COEFFICIENTS: tuple[str, ...] = tuple(
    f.name for f in fields(NpsAuv2Hull6Dof)
    if f.name[0] in "XYZKMN" and f.name[1] == "_" or f.name in ("Cd0", "Cdy", "Cdz"))
"""Every hydrodynamic coefficient: what `scaled` takes factors for, with `overall`."""

VERTICAL_COEFFICIENTS: tuple[str, ...] = tuple(
    c for c in HYDRO_COEFFICIENTS
    if c[0] in "ZM" and not any(ch in c[2:] for ch in "vpr")) + ("Cdz",)
"""The diving plane's 19: heave and pitch terms in u, w, q, δs, δb and the propeller only, and C_dz."""

INERTIAS: tuple[str, ...] = ("mass_kg", "Ix_kgm2", "Iy_kgm2", "Iz_kgm2", "Ixy_kgm2", "Iyz_kgm2", "Ixz_kgm2")
"""Rigid-body inertias `scaled` also takes factors for (the weight follows the mass; B − W stays)."""

assert set(HORIZONTAL_COEFFICIENTS) <= set(HYDRO_COEFFICIENTS)


def scaled(factors: Mapping[str, float] | None = None, overall: float = 1.0, **vehicle) -> NpsAuv2Hull6Dof:
    """The hull with each coefficient c of HYDRO_COEFFICIENTS taken as c·overall·factors[c] and each
    inertia of INERTIAS as i·factors[i] (1 where not given), and `vehicle` fields (net_buoyancy_N,
    zG_m, surge_speed_mps, ...) set as given. HORIZONTAL_COEFFICIENTS (the 3-DOF model's 19) and
    VERTICAL_COEFFICIENTS name the two planes' sets."""
    factors = dict(factors or {})
    unknown = set(factors) - set(HYDRO_COEFFICIENTS) - set(INERTIAS)
    if unknown:
        raise ValueError(f"not coefficients or inertias of the NPS AUV II: {', '.join(sorted(unknown))}")
    base = NpsAuv2Hull6Dof()
    values = {c: getattr(base, c) * overall * factors.get(c, 1.0) for c in HYDRO_COEFFICIENTS}
    values.update({i: getattr(base, i) * factors[i] for i in INERTIAS if i in factors})
    values.update(vehicle)
    return NpsAuv2Hull6Dof(**values)


def _mass_matrix(h: NpsAuv2Hull6Dof) -> np.ndarray:
    """M = M_RB + M_A, as npsauv.m builds it."""
    rho, L, m = h.rho_kgm3, h.length_m, h.mass_kg
    r3, r4, r5 = (rho / 2 * L**k for k in (3, 4, 5))
    xg, yg, zg = h.xG_m, h.yG_m, h.zG_m
    S = np.array([[0.0, -zg, yg], [zg, 0.0, -xg], [-yg, xg, 0.0]])
    Ig = np.array([[h.Ix_kgm2, -h.Ixy_kgm2, -h.Ixz_kgm2],
                   [-h.Ixy_kgm2, h.Iy_kgm2, -h.Iyz_kgm2],
                   [-h.Ixz_kgm2, -h.Iyz_kgm2, h.Iz_kgm2]])
    MRB = np.block([[m * np.eye(3), -m * S], [m * S, Ig]])
    MA = -np.array([
        [r3 * h.X_udot, 0, 0, 0, 0, 0],
        [0, r3 * h.Y_vdot, 0, r4 * h.Y_pdot, 0, r4 * h.Y_rdot],
        [0, 0, r3 * h.Z_wdot, 0, r4 * h.Z_qdot, 0],
        [0, r4 * h.K_vdot, 0, r5 * h.K_pdot, 0, r5 * h.K_rdot],
        [0, 0, r4 * h.M_wdot, 0, r5 * h.M_qdot, 0],
        [0, r4 * h.N_vdot, 0, r5 * h.N_pdot, 0, r5 * h.N_rdot]], dtype=float)
    return MRB + MA


RatesFunction = Callable[..., tuple]


def _compile(h: NpsAuv2Hull6Dof, Minv: np.ndarray) -> RatesFunction:
    """The right-hand side with every constant folded in, as a closure (its constants are cell
    variables, read as fast as locals: no unpacking per call). Its arguments are the state's fields
    that the rates depend on (not the position), its result ẋ in `plant.vehicle_6dof.PlantState6Dof`
    order; `a` carries what is constant over a step (vehicle_6dof._args)."""
    rho, L, m = h.rho_kgm3, h.length_m, h.mass_kg
    r2, r3, r4, r5 = (rho / 2 * L**k for k in (2, 3, 4, 5))
    xg, yg, zg = h.xG_m, h.yG_m, h.zG_m
    Ix, Iy, Iz = h.Ix_kgm2, h.Iy_kgm2, h.Iz_kgm2
    Ixy, Iyz, Ixz = h.Ixy_kgm2, h.Iyz_kgm2, h.Ixz_kgm2
    # τ_hd: one coefficient per force and velocity product (npsauv.m's X_h … N_h, m(…) folded in)
    xvv, xww, xvr, xwq = r2 * h.X_vv, r2 * h.X_ww, r3 * h.X_vr + m, r3 * h.X_wq - m
    xvp, xqq, xrr = r3 * h.X_vp, r4 * h.X_qq + m * xg, r4 * h.X_rr + m * xg
    xpq, xpr, xpp = -m * yg, r4 * h.X_pr - m * zg, r4 * h.X_pp
    yuv, yvw, yup, yur = r2 * h.Y_v, r2 * h.Y_vw, r3 * h.Y_p, r3 * h.Y_r - m
    yvq, ywp, ywr = r3 * h.Y_vq, r3 * h.Y_wp + m, r3 * h.Y_wr
    ypq, yqr, ypp, yrr = r4 * h.Y_pq - m * xg, r4 * h.Y_qr - m * zg, m * yg, m * yg
    zuw, zvv, zuq, zvp, zvr = r2 * h.Z_w, r2 * h.Z_vv, r3 * h.Z_q - m, r3 * h.Z_vp + m, r3 * h.Z_vr
    zpp, zpr, zrr, zqr, zqq = r4 * h.Z_pp - m * zg, r4 * h.Z_pr + m * xg, r4 * h.Z_rr, m * yg, -m * zg
    kuv, kvw, kup, kur = r3 * h.K_v, r3 * h.K_vw, r4 * h.K_p, r4 * h.K_r + m * zg
    kvq, kwp, kwr = r4 * h.K_vq, r4 * h.K_wp - m * zg, r4 * h.K_wr
    kpq, kqr, kpr, krr, kqq = r5 * h.K_pq + Ixz, r5 * h.K_qr + (Iy - Iz), -Ixy, -Iyz, Iyz
    kvp, kuq = -m * yg, m * yg
    muw, mvv, muq, mvp = r3 * h.M_uw, r3 * h.M_vv, r4 * h.M_uq - m * xg, r4 * h.M_vp + m * xg
    mvr, mpp, mpr = r4 * h.M_vr + m * zg, r5 * h.M_pp - Ixz, r5 * h.M_pr - (Iz - Ix)
    mrr, mqr, mpq, mwq = r5 * h.M_rr + Ixz, Ixy, -Iyz, -m * zg
    nuv, nvw, nup, nur = r3 * h.N_v, r3 * h.N_vw, r4 * h.N_p, r4 * h.N_r - m * xg
    nvq, nwp, nwr = r4 * h.N_vq, r4 * h.N_wp + m * xg, r4 * h.N_wr
    npq, nqr, npp, nqq = r5 * h.N_pq + (Ix - Iy), r5 * h.N_qr - Ixz, Ixy, -Ixy
    npr, nwq, nvr = Iyz, m * yg, -m * yg
    # τ_δ
    xrdr, xqds, xqdb = r3 * h.X_rdr, r3 * h.X_qds, 2 * r3 * h.X_qdb2
    xvdr, xwds, xwdb = r2 * h.X_vdr, r2 * h.X_wds, 2 * r2 * h.X_wdb2
    xdsds, xdrdr = r2 * h.X_dsds, r2 * h.X_drdr
    xqdsn, xwdsn, xdsdsn, xprop = r3 * h.X_qdsn, r2 * h.X_wdsn, r2 * h.X_dsdsn, r2 * h.Cd0
    ydr = r2 * h.Y_dr
    zds, zdb, zqn, zwn, zdsn = r2 * h.Z_ds, 2 * r2 * h.Z_db2, r3 * h.Z_qn, r2 * h.Z_wn, r2 * h.Z_dsn
    kpn, kprop, kdb = r4 * h.K_pn, r3 * h.K_prop, 2 * r3 * h.K_db2
    mqn, mwn, mdsn, mds, mdb = r4 * h.M_qn, r3 * h.M_wn, r3 * h.M_dsn, r3 * h.M_ds, 2 * r3 * h.M_db2
    nprop, ndr = r3 * h.N_prop, r3 * h.N_dr
    adv = PROPELLER_ADVANCE_M
    ct = _PROP_WASH_CT * L * L
    inv_ct1 = 1.0 / (math.sqrt(ct + 1.0) - 1.0)
    # τ_cf
    cfy, cfz, half_l, half_rho = h.Cdy * h.height_m, h.Cdz * h.width_m, L / 2, rho / 2
    # g(η)
    W, B = h.weight_N, h.buoyancy_N
    wb = W - B
    hx, hy, hz = xg * W - h.xB_m * B, yg * W - h.yB_m * B, zg * W - h.zB_m * B
    # M⁻¹, row by row
    ((i11, i12, i13, i14, i15, i16), (i21, i22, i23, i24, i25, i26), (i31, i32, i33, i34, i35, i36),
     (i41, i42, i43, i44, i45, i46), (i51, i52, i53, i54, i55, i56), (i61, i62, i63, i64, i65, i66)) = (
        tuple(float(x) for x in row) for row in Minv)
    sin, cos, sqrt = math.sin, math.cos, math.sqrt

    def rates(u, v, r, psi, rud, prop, w, p, q, phi, theta, stern, bow, a):
        (cn, ce, n_ext, t_r, k_r, l_r, t_n, k_n, t_s, k_s, l_s, t_b, k_b, l_b) = a
        uv, uw, up, uq, ur, uu = u * v, u * w, u * p, u * q, u * r, u * u
        vv, vw, vp, vq, vr = v * v, v * w, v * p, v * q, v * r
        ww, wp, wq, wr = w * w, w * p, w * q, w * r
        pp, pq, pr, qq, qr, rr = p * p, p * q, p * r, q * q, q * r, r * r
        # propeller: a = 0.012 n; E = u·ε, finite at u = 0
        ap = adv * prop
        aa = ap * ap if ap >= 0.0 else -ap * ap  # a|a|
        au, arg = (u, uu + ct * aa) if u >= 0.0 else (-u, uu - ct * aa)  # |u|, u² + C sgn(u) a|a|
        if prop == 0.0:
            E = -u
        else:
            wash = ((sqrt(arg) if arg > 0.0 else 0.0) - au) * inv_ct1
            E = -u + wash if prop > 0.0 else -u - wash
        cfa, cfb, cma, cmb = strip_cross_flow(v, w, q, r, cfy, cfz, half_l)
        # g(η)
        sph, cph, sth, cth = sin(phi), cos(phi), sin(theta), cos(theta)
        cc, cs = cth * cph, cth * sph
        X = (xvv * vv + xww * ww + xvr * vr + xwq * wq + xvp * vp + xqq * qq + xrr * rr + xpq * pq + xpr * pr
             + xpp * pp + xrdr * ur * rud + (xqds * stern + xqdb * bow) * uq + xvdr * uv * rud
             + (xwds * stern + xwdb * bow) * uw + (xdsds * stern * stern + xdrdr * rud * rud) * uu
             + E * stern * (xqdsn * q + xwdsn * w + xdsdsn * u * stern) + xprop * (aa - u * au)
             - wb * sth)
        Y = (yuv * uv + yvw * vw + yup * up + yur * ur + yvq * vq + ywp * wp + ywr * wr + ypq * pq + yqr * qr
             + ypp * pp + yrr * rr + ydr * uu * rud - half_rho * cfa + wb * cs)
        Z = (zuw * uw + zvv * vv + zuq * uq + zvp * vp + zvr * vr + zpp * pp + zpr * pr + zrr * rr + zqr * qr
             + zqq * qq + uu * (zds * stern + zdb * bow) + E * (zqn * q + zwn * w + zdsn * u * stern)
             - half_rho * cfb + wb * cc)
        K = (kuv * uv + kvw * vw + kup * up + kur * ur + kvq * vq + kwp * wp + kwr * wr + kpq * pq + kqr * qr
             + kpr * pr + krr * rr + kqq * qq + kvp * vp + kuq * uq + kpn * p * E + kprop * uu * u
             + kdb * uu * bow + hy * cc - hz * cs)
        Mp = (muw * uw + mvv * vv + muq * uq + mvp * vp + mvr * vr + mpp * pp + mpr * pr + mrr * rr + mqr * qr
              + mpq * pq + mwq * wq + E * (mqn * q + mwn * w + mdsn * u * stern) + uu * (mds * stern + mdb * bow)
              + half_rho * cmb - hz * sth - hx * cc)
        N = (nuv * uv + nvw * vw + nup * up + nur * ur + nvq * vq + nwp * wp + nwr * wr + npq * pq + nqr * qr
             + npp * pp + nqq * qq + npr * pr + nwq * wq + nvr * vr + uu * (nprop + ndr * rud)
             - half_rho * cma + hx * cs + hy * sth + n_ext)
        # kinematics: J(η) ν (ZYX Euler angles), the current in NED
        sps, cps = sin(psi), cos(psi)
        spsth = sph * sth
        cpsth = cph * sth
        tq = sph * q + cph * r
        # actuators: a first-order lag k = 1/τ (0: not a state this step) towards t, slew-limited to ±l
        d_r = (t_r - rud) * k_r
        d_r = l_r if d_r > l_r else -l_r if d_r < -l_r else d_r
        d_s = (t_s - stern) * k_s
        d_s = l_s if d_s > l_s else -l_s if d_s < -l_s else d_s
        d_b = (t_b - bow) * k_b
        d_b = l_b if d_b > l_b else -l_b if d_b < -l_b else d_b
        return (
            i11 * X + i12 * Y + i13 * Z + i14 * K + i15 * Mp + i16 * N,
            i21 * X + i22 * Y + i23 * Z + i24 * K + i25 * Mp + i26 * N,
            i61 * X + i62 * Y + i63 * Z + i64 * K + i65 * Mp + i66 * N,
            cps * cth * u + (cps * spsth - sps * cph) * v + (sps * sph + cps * cpsth) * w + cn,
            sps * cth * u + (cps * cph + spsth * sps) * v + (cpsth * sps - cps * sph) * w + ce,
            tq / cth,
            d_r,
            (t_n - prop) * k_n,
            i31 * X + i32 * Y + i33 * Z + i34 * K + i35 * Mp + i36 * N,
            i41 * X + i42 * Y + i43 * Z + i44 * K + i45 * Mp + i46 * N,
            i51 * X + i52 * Y + i53 * Z + i54 * K + i55 * Mp + i56 * N,
            -sth * u + cs * v + cc * w,
            p + tq * sth / cth,
            cph * q - sph * r,
            d_s,
            d_b,
        )

    return rates
