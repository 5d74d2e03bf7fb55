"""The 6-DOF NPS AUV II against written-down references: MSS's npsauv.m itself, run by GNU Octave
(tests/plant/data/npsauv_xdot.json, made by tests/plant/make_npsauv_fixture.py from MSS commit
736a3d1), the exact cross-flow integrals, the 3-DOF model as its horizontal cut, the hydrostatic
pendulums, Healey & Lienard's linear diving model, buoyancy, the surface and the seafloor."""

from __future__ import annotations

import json
import math
import pickle
from pathlib import Path

import numpy as np
import pytest

from plant.actuators import PropellerParams, ServoParams
from plant.crossflow import strip_cross_flow
from plant.environment import Environment
from plant.integrator import rk4_step
from plant.nps_auv2 import NpsAuv2Hull, cross_flow_integrals
from plant.nps_auv2_6dof import (
    HORIZONTAL_COEFFICIENTS,
    HYDRO_COEFFICIENTS,
    VERTICAL_COEFFICIENTS,
    NpsAuv2Hull6Dof,
    scaled,
)
from plant.vehicle import PlantParams, PlantState
from plant.vehicle import linearise as linearise_3dof
from plant.vehicle_6dof import (
    DIVERGED_PITCH_RAD,
    PlantInputs6Dof,
    PlantParams6Dof,
    PlantState6Dof,
    altitude_m,
    derivatives,
    diverged,
    hull_bottom_depth_m,
    initial_state,
    linearise,
    linearise_dive,
    step,
    trim,
)

FIXTURE = json.loads((Path(__file__).parent / "data" / "npsauv_xdot.json").read_text())
RPM = 2 * math.pi / 60
SERVO = ServoParams(math.radians(20), math.inf, 0.1)  # npsauv.m: ±20°, T = 0.1 s, no slew limit
DEEP = Environment(water_depth_m=None)
NEUTRAL = scaled(net_buoyancy_N=0.0)  # npsauv.m's W = B


def oracle_params(cross_flow: bool = True) -> PlantParams6Dof:
    hull = scaled({} if cross_flow else {"Cdy": 0.0, "Cdz": 0.0}, net_buoyancy_N=0.0)
    return PlantParams6Dof(hull, SERVO, PropellerParams(0.1, 1500 * RPM), SERVO, SERVO)


def from_npsauv(case: dict) -> tuple[PlantState6Dof, PlantInputs6Dof, Environment]:
    """npsauv.m's x (velocities over ground) as the plant's state (through the water), its ui, its current.
    Both bow planes enter npsauv.m only as their sum (K_δb/2 = 0): the plant's one angle is their mean."""
    x, ui = case["x"], case["ui"]
    vc, beta = case["Vc"], case["betaVc"]
    uc, vcb = vc * math.cos(beta - x[11]), vc * math.sin(beta - x[11])
    s = PlantState6Dof(x[0] - uc, x[1] - vcb, x[5], x[6], x[7], x[11], x[12], x[16] * RPM, w=x[2], p=x[3], q=x[4],
                       depth_m=x[8], phi=x[9], theta=x[10], stern=x[13], bow=0.5 * (x[14] + x[15]))
    inp = PlantInputs6Dof(ui[0], ui[4] * RPM, None, ui[1], 0.5 * (ui[2] + ui[3]))
    return s, inp, Environment(vc, beta, water_depth_m=None)


def in_npsauv_order(k: tuple, case: dict) -> np.ndarray:
    """The plant's ẋ as npsauv.m's, with its ν̇_c = (v_c r, −u_c r, 0, …) added; the bow planes' rates left out."""
    vc, beta, psi, r = case["Vc"], case["betaVc"], case["x"][11], case["x"][5]
    uc, vcb = vc * math.cos(beta - psi), vc * math.sin(beta - psi)
    return np.array([k[0] + vcb * r, k[1] - uc * r, k[8], k[9], k[10], k[2], k[3], k[4], k[11], k[12], k[13], k[5],
                     k[6], k[14], k[7] / RPM])


def npsauv_xdot(case: dict, key: str) -> np.ndarray:
    return np.array(case[key])[[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 16]]


AHEAD = [c for c in FIXTURE["cases"] if c["x"][0] >= 0.0]
ASTERN = [c for c in FIXTURE["cases"] if c["x"][0] < 0.0]


def test_the_fixture_is_npsauv_m_from_mss():
    src = FIXTURE["source"]
    assert src["repository"] == "github.com/cybergalactic/MSS" and src["commit"].startswith("736a3d1")
    assert "GNU Octave" in src["evaluated_by"] and len(AHEAD) >= 45 and len(ASTERN) == 1


def test_mass_matrix_is_npsauvs():
    np.testing.assert_allclose(np.array(NEUTRAL.mass_matrix), np.array(FIXTURE["M"]), rtol=1e-13, atol=1e-9)


@pytest.mark.parametrize("case", AHEAD, ids=range(len(AHEAD)))
def test_derivatives_are_npsauvs_without_the_cross_flow(case):
    """Every term but the cross-flow, against npsauv.m with its Cdy, Cdz set to 0 (the fixture's second
    run): states, actuators, propeller wash, currents (level, propeller stopped: see the fixture's
    docstring). The tolerance is npsauv.m's own: it offsets u by 1e-10 in η and the wash factor's
    denominator by 1e-10 (relative 2e-9)."""
    s, inp, env = from_npsauv(case)
    mine = in_npsauv_order(derivatives(s, inp, oracle_params(cross_flow=False), env), case)
    np.testing.assert_allclose(mine, npsauv_xdot(case, "xdot_no_crossflow"), rtol=1e-8, atol=1e-10)


def test_backing_up_differs_from_npsauv_by_the_propulsion_rewrite_only():
    """u < 0 with the propeller astern: npsauv.m's r2 Cd0 u²(|η|η − 1) gives an astern propeller ahead
    thrust; the plant's r2 Cd0 (a|a| − u|u|) does not. The difference, through M⁻¹, is the whole gap."""
    (case,) = ASTERN
    s, inp, env = from_npsauv(case)
    p = oracle_params(cross_flow=False)
    mine = in_npsauv_order(derivatives(s, inp, p, env), case)
    h = p.hull
    u, a = s.u, 0.012 * s.prop
    eta = a / u
    r2 = h.rho_kgm3 / 2 * h.length_m**2
    dX = r2 * h.Cd0 * ((a * abs(a) - u * abs(u)) - u * u * (abs(eta) * eta - 1.0))
    gap = np.linalg.inv(np.array(h.mass_matrix))[:, 0] * dX  # ν̇ in (u, v, w, p, q, r)
    expected = npsauv_xdot(case, "xdot_no_crossflow")
    expected[:6] += gap
    assert abs(gap[0]) > 1e-3  # 24 N of thrust the other way: far above the tolerance
    np.testing.assert_allclose(mine, expected, rtol=1e-8, atol=1e-10)


def npsauv_cross_flow(v, w, q, r, pitch_sign: float = +1.0) -> np.ndarray:
    """npsauv.m lines 218–236 transcribed: the 11-station sum and its τ_crossflow. pitch_sign +1 is the
    file's (w_r + xL q) in Cm; −1 the plant's (the moment of the strip's own heave force)."""
    L, rho, Cdy, Cdz, Hx, Bx = 5.3, 1025.0, 0.5, 0.6, 0.53, 0.53
    dxL = L / 10
    Cy = Cz = Cm = Cn = 0.0
    for xL in np.arange(-L / 2, L / 2 + 1e-9, dxL):
        Ucf = math.sqrt((v + xL * r) ** 2 + (w - xL * q) ** 2) + 1e-6
        drag = Cdy * Hx * (v + xL * r) ** 2 + Cdz * Bx * (w - xL * q) ** 2
        Cy += dxL * drag * (v + xL * r) / Ucf
        Cz += dxL * drag * (w - xL * q) / Ucf
        Cm += dxL * drag * (pitch_sign * w + xL * q) / Ucf * xL
        Cn += dxL * drag * (v + xL * r) / Ucf * xL
    return rho / 2 * np.array([0, -Cy, -Cz, 0, -Cm, -Cn])


@pytest.mark.parametrize("case", FIXTURE["cases"], ids=range(len(FIXTURE["cases"])))
def test_npsauvs_cross_flow_is_healey_and_lienards_strip_sum(case):
    """M (ẋ − ẋ without cross-flow) from Octave is the transcribed sum: the fixture isolates the term
    the plant integrates exactly (test_strip_cross_flow_is_the_exact_integral). Where w = 0 the pitch
    moments of npsauv.m and of the plant's integrand agree; elsewhere they differ by npsauv.m's sign."""
    x = case["x"]
    u_c, v_c = case["Vc"] * math.cos(case["betaVc"] - x[11]), case["Vc"] * math.sin(case["betaVc"] - x[11])
    v, w, q, r = x[1] - v_c, x[2], x[4], x[5]
    M = np.array(FIXTURE["M"])
    tau = M @ (np.array(case["xdot"]) - np.array(case["xdot_no_crossflow"]))[:6]
    file_sum = npsauv_cross_flow(v, w, q, r)
    np.testing.assert_allclose(tau, file_sum, rtol=1e-9, atol=1e-6)
    consistent = npsauv_cross_flow(v, w, q, r, pitch_sign=-1.0)
    if w == 0.0:
        assert consistent[4] == pytest.approx(file_sum[4], rel=1e-12, abs=1e-12)


STRIP_CASES = [(0.3, 0, 0, 0), (0, 0.2, 0, 0), (0.3, 0.1, 0, 0), (0, 0, 0.1, 0), (0, 0, 0, 0.1),
               (0.1, 0.05, 0.02, 0.03), (0.1, 0.0, 0.0, 0.1), (0.0, 0.1, 0.1, 0.0), (-0.2, 0.15, -0.04, 0.07),
               (0.1, 0.2, 0.2, -0.1),  # the cross-flow vanishes at x0 = 1 m: a kink in the integrand
               (0.3, -0.1, 1e-5, 2e-5), (1e-4, 2e-4, 0.05, -0.08)]


@pytest.mark.parametrize("v, w, q, r", STRIP_CASES)
def test_strip_cross_flow_is_the_exact_integral(v, w, q, r):
    """Against the trapezoidal rule on 400 001 stations of the strip integrand (plant/crossflow.py)."""
    cy, cz, a = 0.5 * 0.53, 0.6 * 0.53, 2.65
    x = np.linspace(-a, a, 400_001)
    av, bw = v + x * r, w - x * q
    U = np.hypot(av, bw)
    D = np.where(U > 0, (cy * av**2 + cz * bw**2) / np.where(U > 0, U, 1.0), 0.0)
    ref = [float(np.sum((f[1:] + f[:-1]) * np.diff(x)) / 2) for f in (D * av, D * bw, D * av * x, D * bw * x)]
    got = strip_cross_flow(v, w, q, r, cy, cz, a)
    scale = max(abs(t) for t in ref)
    assert got == pytest.approx(ref, abs=1e-8 * scale)


def test_strip_cross_flow_is_continuous_where_its_method_changes():
    """At |Q|ℓ = 0.05 |P| the closed form hands over to three-point Gauss–Legendre: both sides agree."""
    cy, cz, a = 0.265, 0.318, 2.65
    for v, w, dirq, dirr in [(0.3, 0.1, 0.6, 0.8), (0.0, 0.2, 1.0, 0.0), (0.2, -0.2, -0.3, 0.9)]:
        k = 0.05 * math.hypot(v, w) / a
        lo = strip_cross_flow(v, w, dirq * k * (1 - 1e-9), dirr * k * (1 - 1e-9), cy, cz, a)
        hi = strip_cross_flow(v, w, dirq * k * (1 + 1e-9), dirr * k * (1 + 1e-9), cy, cz, a)
        scale = max(abs(t) for t in lo)
        assert hi == pytest.approx(lo, abs=1e-8 * scale)


@pytest.mark.parametrize("v, r", [(0.3, 0.0), (0.0, 0.1), (0.2, -0.05), (-0.1, 0.2), (0.05, 1e-12), (0.3, 0.001)])
def test_strip_cross_flow_without_heave_is_the_3dof_models(v, r):
    """rel 1e-10: as r → 0 the 3-DOF closed form (a difference of cubes over r²) loses digits to
    cancellation, its moment to 5e-11 at r = 0.001 rad/s; the 6-DOF integral is exact there (Gauss)."""
    cy, a = 0.265, 2.65
    f, m = cross_flow_integrals(v, r, a)
    fy, fz, gy, gz = strip_cross_flow(v, 0.0, 0.0, r, cy, 0.318, a)
    assert (fy, gy) == pytest.approx((cy * f, cy * m), rel=1e-10, abs=1e-15) and fz == gz == 0.0


def forces(state: PlantState6Dof, hull: NpsAuv2Hull6Dof) -> np.ndarray:
    """τ = M ν̇: the generalised force the rates function integrates."""
    k = derivatives(state, PlantInputs6Dof(state.rudder, state.prop, stern_cmd_rad=0.0), PlantParams6Dof(hull), DEEP)
    return np.array(hull.mass_matrix) @ np.array([k[0], k[1], k[8], k[9], k[10], k[2]])


def test_the_3dof_model_is_the_horizontal_cut():
    """Level (φ = θ = 0, w = p = q = 0, planes at 0): the 6-DOF surge, sway and yaw forces are the 3-DOF
    model's, and so is its (u, v, r) mass block (plant/nps_auv2.py's m11, the sway–yaw block)."""
    h6, h3 = NpsAuv2Hull6Dof(), NpsAuv2Hull()
    rho, L = h3.rho_kgm3, h3.length_m
    r3, r4, r5 = (rho / 2 * L**k for k in (3, 4, 5))
    M3 = np.array([[h3.mass_kg - r3 * h3.X_udot, 0, 0], [0, h3.mass_kg - r3 * h3.Y_vdot, -r4 * h3.Y_rdot],
                   [0, -r4 * h3.N_vdot, h3.Iz_kgm2 - r5 * h3.N_rdot]])
    M6 = np.array(h6.mass_matrix)
    np.testing.assert_allclose(M6[np.ix_([0, 1, 5], [0, 1, 5])], M3, rtol=1e-14)
    rng = np.random.default_rng(3)
    for _ in range(20):
        u, v, r = rng.uniform(0.3, 2.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3)
        d, n = rng.uniform(-0.35, 0.35), rng.uniform(0, 300)
        tau6 = forces(PlantState6Dof(u, v, r, 0, 0, 0.4, d, n), h6)[[0, 1, 5]]
        tau3 = M3 @ np.array(h3.accelerations(u, v, r, d, n, 0.0))
        np.testing.assert_allclose(tau6, tau3, rtol=1e-11, atol=1e-9)


def test_horizontal_linearisation_is_the_3dofs_with_roll_frozen_and_within_1_2_pct_with_it():
    """With the roll decoupled (no sway–roll or roll–yaw inertia: z_G, Y_ṗ, K_v̇, K_ṙ, N_ṗ and the
    products of inertia 0) the 6-DOF sway–yaw Jacobians at 1.8 m/s are the 3-DOF's. With the roll as
    npsauv.m couples it, M⁻¹ mixes the roll moments (K_v u v, m z_G u r) into v̇ and ṙ: measured,
    every entry moves by at most 1.2 % (a11 by −1.1 %), and B by 0.5 %."""
    A3, B3 = map(np.array, linearise_3dof(PlantParams(NpsAuv2Hull()), 1.8))
    frozen = scaled({"Y_pdot": 0.0, "K_vdot": 0.0, "K_rdot": 0.0, "N_pdot": 0.0, "Ixy_kgm2": 0.0, "Iyz_kgm2": 0.0,
                     "Ixz_kgm2": 0.0}, zG_m=0.0, net_buoyancy_N=0.0)
    A, B = map(np.array, linearise(PlantParams6Dof(frozen), 1.8))
    np.testing.assert_allclose(A, A3, rtol=1e-7)
    np.testing.assert_allclose(B, B3, rtol=1e-7)
    A, B = map(np.array, linearise(PlantParams6Dof(NEUTRAL), 1.8))
    assert np.all(np.abs(A - A3) <= 0.012 * np.abs(A3)) and np.all(np.abs(B - B3) <= 0.005 * np.abs(B3))
    assert A == pytest.approx(np.array([[-0.2685, -0.6197], [-0.05525, -0.5721]]), abs=2e-4)


def diving_model(h: NpsAuv2Hull6Dof, U: float, with_surge: bool) -> tuple[np.ndarray, np.ndarray]:
    """Healey & Lienard's linear diving model, in (w, q, θ, z) and δs, from the hull's coefficients:
    M_d [ẇ; q̇] = [[Z_w U r2, (Z_q r3 − m) U], [M_w U r3, M_q U r4]] [w; q] + [0; −W (z_G − z_B)] θ
                 + [Z_δs r2; M_δs r3] U² δs,  θ̇ = q,  ż = w − U θ
    with M_d the heave–pitch mass block; `with_surge` adds the surge row (the u–q coupling m z_G of
    M_RB, which the decoupled model leaves out) and eliminates u̇ (X has no first-order w, q or δs)."""
    rho, L, m = h.rho_kgm3, h.length_m, h.mass_kg
    r2, r3, r4, r5 = (rho / 2 * L**k for k in (2, 3, 4, 5))
    Mfull = np.array(h.mass_matrix)
    idx = [0, 2, 4] if with_surge else [2, 4]
    Md = Mfull[np.ix_(idx, idx)]
    D = np.array([[r2 * h.Z_w * U, (r3 * h.Z_q - m) * U], [r3 * h.M_uw * U, r4 * h.M_uq * U]])
    K = np.array([0.0, -h.weight_N * (h.zG_m - h.zB_m)])
    Bd = np.array([r2 * h.Z_ds * U * U, r3 * h.M_ds * U * U])
    if with_surge:
        D, K, Bd = np.vstack([np.zeros(2), D]), np.concatenate([[0.0], K]), np.concatenate([[0.0], Bd])
    Mi = np.linalg.inv(Md)
    rows = slice(1, 3) if with_surge else slice(0, 2)
    A = np.zeros((4, 4))
    A[:2, :2], A[:2, 2] = (Mi @ D)[rows], (Mi @ K)[rows]
    A[2, 1], A[3, 0], A[3, 2] = 1.0, 1.0, -U
    B = np.zeros(4)
    B[:2] = (Mi @ Bd)[rows]
    return A, B


def test_vertical_linearisation_is_the_diving_model():
    """At 1.8 m/s, level and neutral (npsauv.m's trim), the 6-DOF Jacobians in (w, q, θ, z) and δs are
    Healey & Lienard's diving model built from the same coefficients: within 4e-4 of the decoupled
    model (the u–q coupling m z_G, (m z_G)²/(m11 M55) = 3.7e-4, is what it leaves out) and within 1e-5
    with the surge row kept (what remains is the roll and yaw coupling of the 13.6 kg·m² products of
    inertia). docs/plant.md quotes the matrices."""
    A, B = map(np.array, linearise_dive(PlantParams6Dof(NEUTRAL), 1.8))
    A0, B0 = diving_model(NEUTRAL, 1.8, with_surge=False)
    A1, B1 = diving_model(NEUTRAL, 1.8, with_surge=True)
    np.testing.assert_allclose(A, A0, rtol=4e-4, atol=1e-9)
    np.testing.assert_allclose(B, B0, rtol=4e-4, atol=1e-9)
    np.testing.assert_allclose(A, A1, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(B, B1, rtol=1e-5, atol=1e-9)
    assert A[:2, :3] == pytest.approx(np.array([[-0.3613, -1.1144, 0.00759], [0.2945, -0.9286, -0.06556]]), abs=2e-4)
    assert B[:2] == pytest.approx([-0.1206, -0.1961], abs=2e-4)
    # stable: a real pair (the pitch–heave oscillation) and a slow real pole, and z integrates
    ev = np.linalg.eigvals(A)
    assert sorted(ev.real)[-1] == pytest.approx(0.0, abs=1e-9) and max(ev.real[np.abs(ev) > 1e-9]) < 0


def free_oscillation_period(field: str, amplitude_rad: float, seconds: float, dt: float = 0.02) -> float:
    params = PlantParams6Dof(NEUTRAL)
    s = initial_state(params, surge_mps=0.0, depth_m=50.0)._replace(**{field: amplitude_rad})
    crossings, prev, t = [], amplitude_rad, 0.0
    for _ in range(int(round(seconds / dt))):
        s = step(s, PlantInputs6Dof(), params, DEEP, dt)
        t += dt
        x = getattr(s, field)
        if (prev > 0.0) != (x > 0.0):
            crossings.append(t - dt + dt * prev / (prev - x))
        prev = x
    return 2.0 * float(np.mean(np.diff(crossings)))


@pytest.mark.parametrize("field, inertia, seconds", [("phi", "roll", 40.0), ("theta", "pitch", 130.0)])
def test_roll_and_pitch_are_hydrostatic_pendulums(field, inertia, seconds):
    """Stopped, neutral, released at 2°: the period of the free oscillation is 2π/ω with
    ω = √(W (z_G − z_B)/I'), I' = Ix − r5 K_ṗ (roll) or Iy − r5 M_q̇ (pitch) (Fossen's remus100.py
    computes them so): 7.12 s and 24.6 s. Measured 7.106 s and 24.54 s, 0.17 % and 0.33 % quicker, by
    the sway–roll and heave–pitch added-mass coupling the formula leaves out; the eigenvalues of the
    linearised 6-DOF model at rest, which keep it, give both to 1e-4."""
    h = NEUTRAL
    r5 = h.rho_kgm3 / 2 * h.length_m**5
    I = h.Ix_kgm2 - r5 * h.K_pdot if inertia == "roll" else h.Iy_kgm2 - r5 * h.M_qdot
    T_formula = 2 * math.pi / math.sqrt(h.weight_N * h.metacentric_height_m / I)
    T = free_oscillation_period(field, math.radians(2.0), seconds)
    assert T == pytest.approx(T_formula, rel=5e-3)
    assert T == pytest.approx({"roll": 7.106, "pitch": 24.54}[inertia], rel=1e-3)
    # the linearised model at rest: ν̇ = −M⁻¹ G η over (v, p, r, w, q, φ, θ) through the plant's own Jacobian
    from plant.vehicle_6dof import _jacobian

    idx = (0, 1, 2, 5, 8, 9, 10, 12, 13)
    s0 = initial_state(PlantParams6Dof(h), surge_mps=0.0, depth_m=50.0)
    J = _jacobian(PlantParams6Dof(h), s0, idx, idx, PlantInputs6Dof(), eps=1e-7)
    periods = sorted(2 * math.pi / w for w in set(np.round(np.abs(np.linalg.eigvals(J).imag), 9)) if w > 0)
    assert T == pytest.approx(periods[0] if inertia == "roll" else periods[1], rel=5e-4)


def test_a_stopped_vehicle_floats_up_and_rests_at_the_surface():
    """Stopped at 20 m with +0.5 % of W (267 N) of net buoyancy: its first acceleration is M⁻¹ times
    that force (ν̇ = M⁻¹ (0, 0, −ΔB, 0, 0, 0)), up; it rises (npsauv.m's X_ww w² and the Munk moment
    M_uw u w turn the rise into a glide, 8° nose down at 0.14 m/s up, measured), reaches the surface
    in under four minutes and rests there at depth 0, never above, level, its forward speed dying away."""
    params = PlantParams6Dof()
    h = params.hull
    s = initial_state(params, surge_mps=0.0, depth_m=20.0)
    assert (s.u, s.w, s.prop, s.theta, s.stern) == (0.0, 0.0, 0.0, 0.0, 0.0)
    k = derivatives(s, PlantInputs6Dof(), params, Environment())
    first = np.array(h.mass_matrix_inverse) @ np.array([0.0, 0.0, -h.net_buoyancy_N, 0.0, 0.0, 0.0])
    np.testing.assert_allclose([k[0], k[1], k[8], k[9], k[10], k[2]], first, rtol=1e-12, atol=1e-15)
    assert first[2] == pytest.approx(-267.0 / 23604.0, rel=1e-3)  # the heave mass less its pitch coupling
    depths, speeds = [], []
    for _ in range(20000):  # 400 s
        s = step(s, PlantInputs6Dof(), params, Environment(), 0.02)
        depths.append(s.depth_m)
        speeds.append(s.u)
    arrival = depths.index(0.0) * 0.02
    assert 150.0 < arrival < 240.0 and min(depths) == 0.0
    assert depths[int(arrival / 0.02):] == [0.0] * (len(depths) - int(arrival / 0.02))
    assert abs(s.climb_rate_mps) < 1e-9 and abs(s.theta) < math.radians(0.1) and abs(s.phi) < 1e-6
    assert speeds[-1] < 0.7 * max(speeds)


def test_the_surface_bounds_a_vehicle_that_arrives_fast():
    """Climbing at 2 m/s, 25° nose up, stern planes full rise: the centreline stops at the waterline
    (depth 0, its upward speed removed, ż = 0) and goes on along the surface. The impulse acts through
    M⁻¹, so a hull 30° nose up there loses forward speed with its heave (surge is the lighter axis)."""
    params = PlantParams6Dof()
    s = initial_state(params, surge_mps=2.0, depth_m=3.0)._replace(theta=math.radians(25))
    inp = PlantInputs6Dof(0.0, s.prop, None, -math.radians(20))
    reached = None
    for k in range(1500):
        s = step(s, inp, params, Environment(), 0.02)
        assert s.depth_m >= 0.0
        if s.depth_m == 0.0 and reached is None:
            reached = k
            assert abs(s.climb_rate_mps) <= 1e-12 and s.u > 0.5  # vertical speed gone, forward speed kept
    assert reached is not None and reached < 200


def test_a_vehicle_driven_down_is_grounded_held_and_lifts_off():
    """30 m of water; at 20 m, 1.8 m/s, the stern planes full dive: the lowest point of the hull (its
    bow, 37° nose down) meets the seafloor and the plant says grounded, altitude 0. The impact's
    impulse at the bow pitches the hull up about it: it rocks off by about a millimetre for under a
    second (measured 1.3 mm, 0.7 s), then stays grounded, held there while the planes press it down,
    never below the bottom. Full rise lifts it off."""
    params = PlantParams6Dof()
    env = Environment(water_depth_m=30.0)
    s = initial_state(params, depth_m=20.0)
    dive = PlantInputs6Dof(0.0, s.prop, None, math.radians(20))
    grounded, alt = [], []
    for _ in range(3000):
        s = step(s, dive, params, env, 0.02)
        assert hull_bottom_depth_m(s, params.hull) <= 30.0 + 1e-12
        grounded.append(s.grounded)
        alt.append(altitude_m(s, params, env))
    first = grounded.index(True)
    assert first < 1000 and min(alt) >= -1e-12 and max(alt[first:]) < 0.005
    settled = first + 50  # 1 s after the impact
    assert all(grounded[settled:]) and max(alt[settled:]) < 1e-12
    assert s.depth_m < 30.0 and s.u > 0.3  # held on the bottom, ploughing on
    rise = PlantInputs6Dof(0.0, params.hull.trim_propeller_radps(1.8), None, -math.radians(20))
    for _ in range(1000):
        s = step(s, rise, params, env, 0.02)
    assert not s.grounded and altitude_m(s, params, env) > 1.0


def test_altitude_is_the_clearance_of_the_hulls_lowest_point():
    params = PlantParams6Dof()
    s = initial_state(params, depth_m=40.0)._replace(theta=0.0)
    assert altitude_m(s, params, Environment(water_depth_m=100.0)) == pytest.approx(60.0 - 0.265)
    tilted = s._replace(theta=math.radians(10.0))
    below = 2.65 * math.sin(math.radians(10.0)) + 0.265 * math.cos(math.radians(10.0))
    assert altitude_m(tilted, params, Environment(water_depth_m=100.0)) == pytest.approx(60.0 - below)
    assert altitude_m(s, params, DEEP) is None


def test_trim_holds_depth_at_speed():
    """The trimmed state at 10 m and 1.8 m/s, with +267 N of buoyancy carried by pitch and planes: a
    minute on the trim commands moves it by less than a millimetre."""
    params = PlantParams6Dof()
    w, theta, stern, n = trim(params, 1.8, 10.0)
    assert math.degrees(theta) == pytest.approx(-0.720, abs=1e-3) and math.degrees(stern) == pytest.approx(-1.523, abs=1e-3)
    assert n == pytest.approx(150.715, abs=1e-3)
    s = initial_state(params, depth_m=10.0)
    assert (s.w, s.theta, s.stern, s.prop) == (w, theta, stern, n)
    inp = PlantInputs6Dof(0.0, n, None, stern)
    for _ in range(3000):
        s = step(s, inp, params, Environment(), 0.02)
    assert abs(s.depth_m - 10.0) < 1e-3 and abs(s.theta - theta) < 1e-6 and abs(s.psi) < 1e-9


def test_at_rest_is_at_rest():
    """Neutral and stopped, at depth or at the surface, the vehicle stays exactly where it is."""
    params = PlantParams6Dof(NEUTRAL)
    for depth in (0.0, 25.0):
        s0 = initial_state(params, surge_mps=0.0, depth_m=depth)
        assert s0 == PlantState6Dof(0, 0, 0, 0, 0, 0, 0, 0, depth_m=depth)
        s = s0
        for _ in range(500):
            s = step(s, PlantInputs6Dof(), params, Environment(), 0.02)
        assert s == s0


def test_unrolled_step_equals_the_generic_rk4():
    params = PlantParams6Dof()
    env = Environment(0.3, math.radians(70), 200.0)
    s = PlantState6Dof(1.7, 0.05, 0.02, 3.0, -4.0, 0.4, 0.05, 140.0, w=0.03, p=0.01, q=-0.02, depth_m=12.0,
                       phi=0.05, theta=-0.1, stern=0.04, bow=0.01)
    inp = PlantInputs6Dof(0.2, 160.0, None, -0.1, 0.05)
    generic = rk4_step(lambda x, u, p: derivatives(PlantState6Dof(*x), u, p, env), tuple(s[:16]), inp, params, 0.02)
    assert step(s, inp, params, env, 0.02)[:16] == pytest.approx(generic, abs=1e-14)


def test_step_is_pure_and_deterministic():
    params = PlantParams6Dof()
    s = initial_state(params, heading_rad=0.3, depth_m=5.0)
    inp = PlantInputs6Dof(0.1, 150.0, None, 0.05)
    a = step(s, inp, params, Environment(0.2, 1.0), 0.02)
    b = step(s, inp, params, Environment(0.2, 1.0), 0.02)
    assert a == b and s == initial_state(params, heading_rad=0.3, depth_m=5.0)
    assert inp == PlantInputs6Dof(0.1, 150.0, None, 0.05)
    run = []
    for _ in range(2):
        x = s
        for k in range(500):
            x = step(x, PlantInputs6Dof(0.2 * math.sin(k / 50), 150.0, None, 0.1 * math.cos(k / 70)), params,
                     Environment(0.3, 2.0), 0.02)
        run.append(x)
    assert run[0] == run[1]


def test_the_state_carries_the_3dof_fields_first_and_the_bow_planes_stay_at_zero():
    assert PlantState6Dof._fields[:8] == PlantState._fields
    params = PlantParams6Dof()
    s = initial_state(params, depth_m=10.0)
    for _ in range(100):
        s = step(s, PlantInputs6Dof(0.2, s.prop, None, 0.1), params, Environment(), 0.02)
    assert s.bow == 0.0 and s.rudder > 0.0 and s.stern > 0.0


def test_stuck_stern_planes_ignore_commands():
    params = PlantParams6Dof()
    s = initial_state(params, depth_m=10.0)
    for _ in range(10):
        s = step(s, PlantInputs6Dof(0.0, s.prop, None, 0.3, stern_stuck_rad=math.radians(5)), params,
                 Environment(), 0.02)
    assert s.stern == pytest.approx(math.radians(5))


def test_ground_velocity_in_body_axes():
    env = Environment(0.4, math.radians(60))
    level = PlantState6Dof(1.5, 0.1, 0.0, 0, 0, 0.7, 0, 0, w=0.05)
    u, v, w = level.ground_velocity_body(env)
    cn, ce = env.current_ned_mps
    assert (u, v, w) == pytest.approx((1.5 + cn * math.cos(0.7) + ce * math.sin(0.7),
                                       0.1 - cn * math.sin(0.7) + ce * math.cos(0.7), 0.05))
    pitched = level._replace(theta=0.3, phi=-0.2)
    g = np.array(pitched.ground_velocity_body(env)) - np.array([1.5, 0.1, 0.05])
    assert np.linalg.norm(g) == pytest.approx(0.4)  # a rotation of the current


def test_diverged_names_the_first_implausible_state():
    s = initial_state(PlantParams6Dof(), depth_m=10.0)
    assert diverged(s) is None
    assert diverged(s._replace(theta=DIVERGED_PITCH_RAD * 1.01))[0] == "pitch_rad"
    assert diverged(s._replace(phi=-math.radians(95)))[0] == "roll_rad"
    assert diverged(s._replace(w=25.0)) == ("heave_mps", 25.0, 20.0)
    assert diverged(s._replace(q=4.0))[0] == "pitch_rate_radps"
    assert diverged(s._replace(r=float("nan")))[0] == "yaw_rate_radps"
    assert diverged(s._replace(depth_m=float("inf"))) == ("depth_m", float("inf"), math.inf)
    assert diverged(s._replace(stern=float("nan")))[0] == "stern_rad"


def test_a_full_stern_plane_dive_stays_inside_the_bounds():
    """Stern planes held at +20° for two minutes in deep water (a jammed plane): the steepest the
    vehicle gets is still inside every divergence bound."""
    params = PlantParams6Dof()
    s = initial_state(params, depth_m=10.0)
    for _ in range(6000):
        s = step(s, PlantInputs6Dof(0.0, s.prop, None, math.radians(20)), params, DEEP, 0.02)
        assert diverged(s) is None


def test_scaled_hulls_and_the_coefficient_sets():
    assert scaled() == NpsAuv2Hull6Dof() and scaled({c: 1.0 for c in HYDRO_COEFFICIENTS}) == NpsAuv2Hull6Dof()
    assert len(HORIZONTAL_COEFFICIENTS) == 19 and set(HORIZONTAL_COEFFICIENTS) <= set(HYDRO_COEFFICIENTS)
    assert len(VERTICAL_COEFFICIENTS) == 19 and {"Z_w", "M_uq", "M_ds", "Z_ds", "Cdz"} <= set(VERTICAL_COEFFICIENTS)
    assert not set(VERTICAL_COEFFICIENTS) & set(HORIZONTAL_COEFFICIENTS)
    h = scaled({"M_uw": 1.2, "Iy_kgm2": 1.1}, 0.9, net_buoyancy_N=100.0)
    base = NpsAuv2Hull6Dof()
    assert h.M_uw == pytest.approx(base.M_uw * 1.2 * 0.9) and h.Z_w == pytest.approx(base.Z_w * 0.9)
    assert h.Iy_kgm2 == pytest.approx(base.Iy_kgm2 * 1.1) and h.net_buoyancy_N == 100.0
    with pytest.raises(ValueError, match="not coefficients or inertias of the NPS AUV II: mass"):
        scaled({"mass": 2.0})
    with pytest.raises(ValueError, match="mass matrix is not physical"):
        scaled({"Z_wdot": 0.0}, mass_kg=1.0)


def test_a_factor_on_m_ds_moves_the_plane_gain_by_the_models_formula():
    """∂ν̇/∂δs = M⁻¹ ∂τ/∂δs: a factor f on M_δs adds (M⁻¹)_q,M · r3 M_δs U² (f − 1) to ∂q̇/∂δs and
    (M⁻¹)_w,M · the same to ∂ẇ/∂δs; A does not move."""
    U, f = 1.8, 1.25
    h0 = NEUTRAL
    h1 = scaled({"M_ds": f}, net_buoyancy_N=0.0)
    A0, B0 = map(np.array, linearise_dive(PlantParams6Dof(h0), U))
    A1, B1 = map(np.array, linearise_dive(PlantParams6Dof(h1), U))
    Minv = np.linalg.inv(np.array(h0.mass_matrix))
    dM = h0.rho_kgm3 / 2 * h0.length_m**3 * h0.M_ds * U * U * (f - 1)
    assert B1[1] - B0[1] == pytest.approx(Minv[4, 4] * dM, rel=1e-6)
    assert B1[0] - B0[0] == pytest.approx(Minv[2, 4] * dM, rel=1e-6)
    np.testing.assert_allclose(A1, A0, rtol=1e-9, atol=1e-12)


def test_a_hull_pickles_for_campaign_workers():
    h = scaled({"N_r": 1.1}, net_buoyancy_N=50.0)
    back = pickle.loads(pickle.dumps(h))
    assert back == h and back.mass_matrix == h.mass_matrix
    s = initial_state(PlantParams6Dof(h), depth_m=5.0)
    inp = PlantInputs6Dof(0.1, 150.0, None, 0.02)
    assert step(s, inp, PlantParams6Dof(back), Environment(), 0.02) == step(s, inp, PlantParams6Dof(h), Environment(), 0.02)


def test_environment_water_depth():
    assert Environment().water_depth_m == 100.0 and Environment(water_depth_m=None).water_depth_m is None
    with pytest.raises(ValueError, match="water_depth_m 0.0: the seafloor must lie below the surface"):
        Environment(water_depth_m=0.0)
