"""The navigation filter (autopilot/estimator.py, autopilot/kalman.py) against independent
references: scipy's matrix exponential and discrete algebraic Riccati solver (test dependencies
only; the firmware carries numpy alone), the full Kalman recursion against the steady-state
shortcut, and the filter's behaviour on measurements it is built to handle: a gyro bias, a yaw
disturbance, a cross current, a heading that wraps at ±180°, solutions that arrive at other
rates or not at all, and a covariance that becomes non-finite."""

from __future__ import annotations

import dataclasses
import math
import random

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot import estimator as E
from autopilot import navfilter as N
from autopilot.control.base import design_model_from
from autopilot.control.design import DesignModel
from autopilot.geo import LocalFrame, wrap_pi, yaw_to_quaternion_xyzw
from autopilot.kalman import FilterDesignError, dare_prior, discretize, expm, joseph_update
from autopilot.messages import GlobalNavigationSolution
from autopilot.params import Params

DT = 0.02
D = math.radians
FRAME = LocalFrame(36.8, -121.9)
NOISE = E.NoiseFigures.from_params(Params())  # the parameter table's defaults: the NPS AUV II's sensors


def continuous(model: DesignModel, noise: E.NoiseFigures):
    m = model
    A = np.zeros((6, 6))
    A[0, :2] = m.a11, m.a12
    A[1, :2] = m.a21, m.a22
    A[1, 4] = 1.0
    A[2, 1] = 1.0
    B = np.array([m.b1, m.b2, 0, 0, 0, 0.0])
    Qc = np.diag([noise.accel ** 2, noise.yaw_accel ** 2, 0.0, noise.gyro_bias_walk ** 2, noise.disturbance_walk ** 2,
                  noise.sway_offset_walk ** 2])
    return A, B, Qc


def test_expm_matches_scipy():
    rng = np.random.default_rng(1)
    for scale in (0.01, 0.5, 3.0, 40.0):
        M = rng.normal(size=(7, 7)) * scale
        assert np.allclose(expm(M), scipy.linalg.expm(M), rtol=1e-11, atol=1e-12 * np.abs(scipy.linalg.expm(M)).max())


@pytest.mark.parametrize("ratio", [1.0, 0.3, 1.7])
def test_discretisation_matches_the_integrals(ratio):
    """F = e^{A dt}, G = ∫ e^{As} ds B and Qd = ∫ e^{As} Qc e^{Aᵀs} ds, by scipy quadrature."""
    model = DesignModel().at_speed(ratio)
    A, B, Qc = continuous(model, NOISE)
    F, G, Qd = discretize(A, B, Qc, DT)
    assert np.allclose(F, scipy.linalg.expm(A * DT), rtol=1e-13, atol=1e-15)
    G_ref, _ = scipy.integrate.quad_vec(lambda s: scipy.linalg.expm(A * s) @ B, 0.0, DT, epsabs=1e-16, epsrel=1e-12)
    Q_ref, _ = scipy.integrate.quad_vec(lambda s: scipy.linalg.expm(A * s) @ Qc @ scipy.linalg.expm(A * s).T, 0.0, DT,
                                        epsabs=1e-20, epsrel=1e-10)
    assert np.allclose(G, G_ref, rtol=1e-9, atol=1e-16)
    assert np.allclose(Qd, Q_ref, rtol=1e-7, atol=1e-22)


@pytest.mark.parametrize("ratio", [1.0, 0.3, 1.7])
@pytest.mark.parametrize("figures", ["vehicle", "ideal"])
def test_steady_state_matches_scipy_solve_discrete_are(ratio, figures):
    """The filter's steady-state prior covariance and gain are scipy's DARE solution, for the NPS
    AUV II's sensors and for an ideal sensor (the parameters' smallest figures), at the design
    speed and at both ends of the speed schedule."""
    noise = NOISE
    if figures == "ideal":
        lo = {p.name: p.min for p in Params().table if p.name in ("EST_HDG_NOISE", "EST_RATE_NOISE", "EST_VEL_NOISE")}
        noise = E.NoiseFigures.from_params(Params(values=lo))
    design = N.filter_design(DesignModel().at_speed(ratio), noise, DT)
    P_ref = scipy.linalg.solve_discrete_are(design.F.T, N.H_ROWS.T, design.Qd, np.diag(design.R))
    assert np.allclose(design.P_prior, P_ref, rtol=1e-7, atol=1e-12 * np.abs(P_ref).max())
    S = N.H_ROWS @ P_ref @ N.H_ROWS.T + np.diag(design.R)
    K_ref = P_ref @ N.H_ROWS.T @ np.linalg.inv(S)
    assert np.allclose(design.K, K_ref, rtol=1e-6, atol=1e-9 * np.abs(K_ref).max())


def test_the_recursion_converges_to_the_riccati_solution_from_anywhere():
    """Started far from it (a large initial covariance), the full recursion reaches the DARE."""
    design = N.filter_design(DesignModel(), NOISE, DT)
    P = np.diag([1.0, 0.1, 1.0, 0.01, 0.01, 1.0])
    for _ in range(40_000):
        P = design.F @ P @ design.F.T + design.Qd
        for row, var in zip(N.H_ROWS, design.R):
            _, P = joseph_update(P, row, float(var))
    assert np.allclose(P, design.P_post, rtol=1e-5, atol=1e-12)


def test_riccati_refuses_a_singular_problem():
    F = np.eye(2)
    H = np.array([[1.0, 0.0]])
    with pytest.raises(FilterDesignError):
        dare_prior(F, H, np.zeros((2, 2)), np.array([[1.0]]))  # the second state is neither seen nor driven


# ---- the filter on synthetic measurements -----------------------------------------------------

class Truth:
    """The design model itself as the vehicle (exactly the filter's model), with a rudder that
    swings slowly, so that the filter sees a vehicle that moves."""

    def __init__(self, model: DesignModel, psi0: float = 0.0, bias: float = 0.0, disturbance: float = 0.0,
                 sway_offset: float = 0.0) -> None:
        self.m = model
        self.v, self.r, self.psi = 0.0, 0.0, psi0
        self.bias, self.disturbance, self.sway_offset = bias, disturbance, sway_offset
        self.n, self.e, self.t = 0.0, 0.0, 0.0

    def rudder(self) -> float:
        return D(5.0) * math.sin(0.2 * self.t)

    def step(self) -> None:
        d = self.rudder()
        for _ in range(10):  # Euler substeps of the true dynamics
            h = DT / 10
            vd = self.m.a11 * self.v + self.m.a12 * self.r + self.m.b1 * d
            rd = self.m.a21 * self.v + self.m.a22 * self.r + self.m.b2 * d + self.disturbance
            c, s = math.cos(self.psi), math.sin(self.psi)
            self.n += h * (1.8 * c - (self.v + self.sway_offset) * s)
            self.e += h * (1.8 * s + (self.v + self.sway_offset) * c)
            self.v += h * vd
            self.r += h * rd
            self.psi = wrap_pi(self.psi + h * self.r)
        self.t += DT

    def nav(self, rng: random.Random | None, sd=(0.3, 0.1, 0.02, 0.5)) -> GlobalNavigationSolution:
        g = (lambda s: rng.gauss(0.0, s)) if rng else (lambda s: 0.0)
        lat, lon = FRAME.to_geodetic(self.n + g(sd[3]), self.e + g(sd[3]))
        return GlobalNavigationSolution(
            timestamp=int(self.t * 1e6), longitude=lon, latitude=lat,
            orientation_xyzw=yaw_to_quaternion_xyzw(self.psi + D(g(sd[0]))),
            linear_velocity_body=(1.8 + g(sd[2]), self.v + self.sway_offset + g(sd[2]), 0.0),
            angular_velocity_body=(0.0, 0.0, self.r + self.bias + D(g(sd[1]))),
        )


def fly(est, truth: Truth, seconds: float, rng=None, every: int = 1, sd=(0.3, 0.1, 0.02, 0.5)):
    out = []
    for k in range(int(round(seconds / DT))):
        truth.step()
        est.on_rudder(truth.rudder())
        if k % every == 0:
            est.on_nav(truth.nav(rng, sd))
        out.append((est.step(truth.t), truth.psi, truth.r, truth.v + truth.sway_offset))
    return out


def kalman(noise=NOISE, model=None) -> N.KalmanEstimator:
    return N.KalmanEstimator(model or DesignModel(), DT, noise, FRAME)


# without the manoeuvre's process noise (EST_MODEL_ERR 0) the covariance goes back to the steady
# state (STEADY_S after a start from measurement-level covariance) even while the rudder moves, as
# this file's truth's does all along
FIXED = dataclasses.replace(NOISE, model_error=0.0)
STEADY_S = 90.0


def test_the_steady_state_shortcut_equals_the_full_recursion(monkeypatch):
    """With a solution every tick the filter skips the covariance arithmetic; forced to run the
    full recursion (scalar Joseph updates) every tick it gives the same estimates."""
    a, b = kalman(FIXED), kalman(FIXED)
    ta, tb = Truth(DesignModel()), Truth(DesignModel())
    fast = fly(a, ta, STEADY_S + 30.0, random.Random(3))
    monkeypatch.setattr(N, "STEADY_TOL", -1.0)  # never back at the steady state: always the recursion
    full = fly(b, tb, STEADY_S + 30.0, random.Random(3))
    # the start (measurement-level covariance) runs the recursion, then the shortcut takes over
    assert a.steady and 0 < a.full_ticks < STEADY_S / DT and b.full_ticks == len(full) - 1
    for (ea, *_), (eb, *_) in zip(fast, full):  # equal to 1e-6 of the covariance, at the switch
        assert ea.psi == pytest.approx(eb.psi, abs=1e-8)
        assert ea.r == pytest.approx(eb.r, abs=1e-8) and ea.v == pytest.approx(eb.v, abs=1e-8)
        assert ea.gyro_bias == pytest.approx(eb.gyro_bias, abs=1e-8)


def numbers(values) -> list[float]:
    """A tuple's numbers (a flag left out), None as NaN."""
    return [math.nan if x is None else float(x) for x in values if not isinstance(x, bool)]


def reference_steady_tick(self, x, delta, nav):
    """The filter's tick at its steady state, as the matrices say it: predict with F and G, correct
    the three measurements with the steady gain K."""
    F, G, K = self.F, self.G, self.design.K
    xs = [sum(F[i, j] * x[j] for j in range(6)) + G[i] * delta for i in range(6)]
    z = (N.quaternion_xyzw_to_yaw(nav.orientation_xyzw), nav.angular_velocity_body[2], nav.linear_velocity_body[1])
    y = [wrap_pi(z[0] - xs[2]), z[1] - xs[1] - xs[3], z[2] - xs[0] - xs[5]]
    new = [xs[i] + sum(K[i, j] * y[j] for j in range(3)) for i in range(6)]
    new[2] = wrap_pi(new[2])
    self._x = new
    s0, s1, s2 = self._S
    self.innovations = N.Innovations(y[0] ** 2 / s0, y[1] ** 2 / s1, y[2] ** 2 / s2)


def reference_steady_step(self, t, x, delta, nav):
    """The common tick as it reads in its parts (`KalmanEstimator._steady_step` is it in one
    function, with the matrices' zeros left out)."""
    reference_steady_tick(self, x, delta, nav)
    self._fuse_position(nav)
    x = self._x
    if not math.isfinite(x[0] + x[1] + x[2] + x[3] + x[4] + x[5] + self._pos[0] + self._pos[1] + self._u):
        return None
    v, r, psi, b, d, c = x
    m = self.model
    v_dot = m.a11 * v + m.a12 * r + m.b1 * delta
    r_dot = m.a21 * v + m.a22 * r + m.b2 * delta
    return E.Estimate(t, self._u, v + c, r, psi, v_dot, r_dot, delta, self._pos[0], self._pos[1], True, b, d,
                      self._heading_sd_steady)


def test_the_common_tick_in_one_function_equals_its_parts():
    """`_steady_step` (the tick of a quiet run, flattened for speed) gives what the steady tick as
    the matrices say it and `_fuse_position` give in turn (to rounding: the sums run in another order): through turns, position fixes held between
    (1 Hz), a current, an outage and the recursion back to the steady state, a retune to another
    speed, and a NaN that resets the filter."""
    import types

    a, b = kalman(FIXED), kalman(FIXED)
    b._steady_step = types.MethodType(reference_steady_step, b)
    truth = Truth(DesignModel(), sway_offset=0.1, bias=D(0.05))
    rng = random.Random(21)
    fix = None
    for k in range(10000):
        truth.step()
        nav = truth.nav(rng)
        if k % 50:  # the fix is held between fixes, as the sensor does
            nav = nav._replace(latitude=fix[0], longitude=fix[1])
        else:
            fix = (nav.latitude, nav.longitude)
        if k == 4500:
            for est in (a, b):
                est.retune(DesignModel().at_speed(0.7), FIXED)
        if k == 5000:  # not finite: the state, and so a reset
            nav = nav._replace(angular_velocity_body=(0.0, 0.0, math.nan))
        arrives = not (4800 <= k < 4830)  # an outage: the full recursion until the steady state is back
        for est in (a, b):
            est.on_rudder(truth.rudder())
            if arrives:
                est.on_nav(nav)
        ea, eb = a.step(truth.t), b.step(truth.t)
        assert ea.valid == eb.valid and np.allclose(numbers(ea), numbers(eb), rtol=1e-12, atol=1e-12), k
        assert np.allclose(numbers(a.innovations), numbers(b.innovations), rtol=1e-9, atol=1e-12, equal_nan=True), k
    assert a.resets == b.resets > 0 and a.full_ticks == b.full_ticks > 30 and a.steady and b.steady
    assert np.allclose([*a._x, *a._pos, a._pos_var, a._u, a._u_var, *a._last_fix],
                       [*b._x, *b._pos, b._pos_var, b._u, b._u_var, *b._last_fix], rtol=1e-12, atol=1e-12)


def test_the_estimate_beats_the_sensor():
    """Heading noise 0.3°, yaw-rate noise 0.1°/s: the filter's heading is better than the sensor's."""
    est = kalman()
    run = fly(est, Truth(DesignModel()), 120.0, random.Random(7))[1000:]
    psi_err = np.array([math.degrees(wrap_pi(e.psi - psi)) for e, psi, _, _ in run])
    r_err = np.array([math.degrees(e.r - r) for e, _, r, _ in run])
    assert np.sqrt(np.mean(psi_err ** 2)) < 0.1  # the sensor: 0.3°
    assert np.sqrt(np.mean(r_err ** 2)) < 0.03  # the gyro: 0.1°/s
    assert est.resets == 0
    sd_deg = math.degrees(run[-1][0].heading_sd)
    assert 0.5 * sd_deg < np.sqrt(np.mean(psi_err ** 2)) < 2.0 * sd_deg  # the filter knows its accuracy


@pytest.mark.parametrize("bias_dps", [0.2, -0.2])
def test_a_gyro_bias_is_learned_and_leaves_the_heading_unbiased(bias_dps):
    est = kalman()
    run = fly(est, Truth(DesignModel(), bias=D(bias_dps)), 150.0, random.Random(1))
    tail = run[-2500:]
    assert math.degrees(np.mean([e.gyro_bias for e, *_ in tail])) == pytest.approx(bias_dps, abs=0.02)
    assert abs(np.mean([math.degrees(wrap_pi(e.psi - psi)) for e, psi, _, _ in tail])) < 0.02
    assert abs(np.mean([math.degrees(e.r - r) for e, _, r, _ in tail])) < 0.005


def test_a_constant_yaw_disturbance_is_estimated_not_mistaken_for_a_bias():
    dist = 0.0053  # rad/s², the paper step's disturbance
    est = kalman()
    run = fly(est, Truth(DesignModel(), disturbance=dist), 200.0, random.Random(2))
    tail = run[-2500:]
    assert np.mean([e.yaw_disturbance for e, *_ in tail]) == pytest.approx(dist, rel=0.1)
    assert abs(math.degrees(np.mean([e.gyro_bias for e, *_ in tail]))) < 0.01
    assert abs(np.mean([math.degrees(wrap_pi(e.psi - psi)) for e, psi, _, _ in tail])) < 0.02


def test_a_cross_current_is_the_sway_offset_and_the_sway_over_ground_stays_right():
    est = kalman()
    run = fly(est, Truth(DesignModel(), sway_offset=0.2), 150.0, random.Random(4))
    tail = run[-2500:]
    assert np.mean([e.v - vg for e, _, _, vg in tail]) == pytest.approx(0.0, abs=0.005)  # v is over ground


@pytest.mark.parametrize("model_error", [-0.3, 0.3])
def test_a_30pct_model_error_does_not_bias_the_estimate(model_error):
    """The vehicle's A and B are 30 % off the filter's design model; the disturbance state takes
    up what the model gets wrong."""
    m = DesignModel()
    k = 1.0 + model_error
    truth = Truth(DesignModel(m.a11 * k, m.a12 * k, m.a21 * k, m.a22 * k, m.b1 * k, m.b2 * k))
    run = fly(kalman(), truth, 150.0, random.Random(5))[2500:]
    assert abs(np.mean([math.degrees(wrap_pi(e.psi - psi)) for e, psi, _, _ in run])) < 0.03
    assert np.sqrt(np.mean([math.degrees(wrap_pi(e.psi - psi)) ** 2 for e, psi, _, _ in run])) < 0.15


def test_the_heading_residual_wraps_at_180():
    """Turning through ±180°: the estimate follows across the wrap, never 360° off."""
    truth = Truth(DesignModel(), psi0=D(-179.0))  # the rudder's first swing turns it to port, across -180°
    est = kalman()
    run = fly(est, truth, 60.0, random.Random(6))
    crossed = {round(math.copysign(1, psi)) for _, psi, _, _ in run}
    assert crossed == {-1, 1}
    assert max(abs(math.degrees(wrap_pi(e.psi - psi))) for e, psi, _, _ in run) < 0.5
    assert all(-math.pi <= e.psi < math.pi for e, *_ in run)


@pytest.mark.parametrize("every", [2, 5])
def test_solutions_at_a_lower_rate_are_fused_when_they_arrive(every):
    """A solution every 2nd or 5th tick: the filter predicts in between (the full recursion) and
    still beats the sensor."""
    est = kalman()
    run = fly(est, Truth(DesignModel()), 90.0, random.Random(8), every=every)[1000:]
    psi_err = np.array([math.degrees(wrap_pi(e.psi - psi)) for e, psi, _, _ in run])
    assert np.sqrt(np.mean(psi_err ** 2)) < 0.15
    assert est.full_ticks > 0 and not est.steady


def test_after_an_outage_the_covariance_returns_to_its_steady_state():
    est = kalman(FIXED)
    truth = Truth(DesignModel())
    fly(est, truth, STEADY_S, random.Random(9))
    assert est.steady
    for _ in range(25):  # half a second without navigation
        truth.step()
        est.on_rudder(truth.rudder())
        est.step(truth.t)
    grown = est.covariance
    assert grown[2, 2] > est.P_post[2, 2] * 1.1 and grown[1, 1] > est.P_post[1, 1]  # less certain
    assert np.all(np.linalg.eigvalsh(grown) > 0) and np.allclose(grown, grown.T)
    fly(est, truth, 120.0, random.Random(10))
    assert est.steady  # and back to the shortcut


@settings(max_examples=25, deadline=None)
@given(st.lists(st.booleans(), min_size=50, max_size=400), st.integers(0, 2**31))
def test_the_covariance_stays_symmetric_and_positive_whatever_arrives(pattern, seed):
    est = kalman()
    truth = Truth(DesignModel())
    rng = random.Random(seed)
    est.on_nav(truth.nav(rng))
    est.step(0.0)
    for arrives in pattern:
        truth.step()
        est.on_rudder(truth.rudder())
        if arrives:
            est.on_nav(truth.nav(rng))
        e = est.step(truth.t)
        assert e.valid and math.isfinite(e.psi + e.r + e.v)
        P = est.covariance
        assert np.allclose(P, P.T, rtol=0, atol=1e-15 * np.abs(P).max())
        assert np.min(np.linalg.eigvalsh(P)) > 0


def test_a_non_finite_covariance_resets_the_filter_and_never_gives_a_nan():
    est = kalman()
    truth = Truth(DesignModel())
    fly(est, truth, 2.0, random.Random(11))
    est.poison()
    truth.step()
    est.on_rudder(truth.rudder())
    est.on_nav(truth.nav(random.Random(12)))
    e = est.step(truth.t)
    assert est.reset_reason == "the covariance is not finite" and est.resets == 1
    assert e.valid and all(math.isfinite(x) for x in e)
    P = est.covariance  # restarted as at a start: each state within its sensor's noise
    assert not est.steady and np.all(np.isfinite(P)) and P[2, 2] == pytest.approx(D(0.3) ** 2, rel=0.2)
    assert abs(math.degrees(wrap_pi(e.psi - truth.psi))) < 2.0  # restarted from the solution


def test_a_solution_far_out_of_range_resets_the_filter_and_never_raises():
    """The CAN fuzz campaign found it: a solution whose sway is float32's largest (finite, so
    fused) made the next tick's yaw acceleration, and with it the manoeuvre's process noise,
    infinite; the innovation covariance was singular, the tick raised LinAlgError and the loop
    lost its rate. Now the filter resets, as for any non-finite covariance, and starts again from
    the next sane solution."""
    est = kalman()
    truth = Truth(DesignModel())
    fly(est, truth, 2.0, random.Random(16))
    for _ in range(3):
        truth.step()
        est.on_rudder(truth.rudder())
        est.on_nav(truth.nav(random.Random(17))._replace(linear_velocity_body=(1.8, 3.4e38, 0.0)))
        e = est.step(truth.t)
        assert all(math.isfinite(x) for x in numbers(e))
    assert est.resets >= 1 and est.reset_reason is not None
    for _ in range(10):
        truth.step()
        est.on_rudder(truth.rudder())
        est.on_nav(truth.nav(random.Random(18)))
        e = est.step(truth.t)
    assert e.valid and all(math.isfinite(x) for x in numbers(e))
    assert abs(math.degrees(wrap_pi(e.psi - truth.psi))) < 2.0


def test_the_filter_is_retuned_when_its_figures_or_the_model_change():
    est = kalman()
    fly(est, Truth(DesignModel()), 2.0, random.Random(13))
    before = est.design
    p = Params()
    p.set("EST_HDG_NOISE", 1.0)
    est.retune(DesignModel(), p)
    assert est.design is not before and est.design.R[0] == pytest.approx(D(1.0) ** 2)
    est.retune(DesignModel().at_speed(0.5), p)
    assert est.design.F[0, 0] == pytest.approx(math.exp(DesignModel().a11 * 0.5 * DT), rel=1e-3)


def test_the_blend_estimator_of_0_1_is_still_selectable():
    p = Params()
    p.set("EST_TYPE", 0)
    p.set("EST_GAIN", 0.5)
    est = E.build_estimator(p, design_model_from(p), DT, FRAME)
    assert isinstance(est, E.BlendEstimator) and est.gain == 0.5
    run = fly(est, Truth(DesignModel()), 5.0, None)
    assert abs(math.degrees(wrap_pi(run[-1][0].psi - run[-1][1]))) < 0.05


def test_a_solution_that_is_not_finite_starts_nothing_and_the_next_finite_one_does():
    """At a start or a restart, a NaN in the solution would become the state: no estimate instead
    (valid False, every number finite), until a finite solution comes."""
    est = kalman()
    truth = Truth(DesignModel())
    truth.step()
    bad = truth.nav(random.Random(14))._replace(angular_velocity_body=(0.0, 0.0, math.nan))
    est.on_nav(bad)
    e = est.step(truth.t)
    assert not e.valid and all(math.isfinite(x) for x in numbers(e))
    truth.step()
    est.on_nav(truth.nav(random.Random(15)))
    e = est.step(truth.t)
    assert e.valid and all(math.isfinite(x) for x in numbers(e))
    assert abs(math.degrees(wrap_pi(e.psi - truth.psi))) < 2.0
