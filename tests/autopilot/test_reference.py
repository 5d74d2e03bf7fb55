"""The planned heading reference (autopilot/control/reference.py) against written-down references:
the quintic's boundary-value problem solved by numpy, the limits HSM_REF_TIME, HSM_REF_RATE and
HSM_REF_ACC, the issue's figures for the paper's 2° step on the design model (rudder total
variation ≤ 2.70°, 2 % settling by 11.94 s), and the zero dynamics checked by integrating the
design model itself (scipy.integrate.solve_ivp) with the reference's own rudder."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import scipy.integrate
import scipy.interpolate
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.control.design import DesignError, DesignModel
from autopilot.control.reference import HeadingReference, quintic, quintic_at
from autopilot.params import Params

D = math.radians
DT = 0.01  # the paper's loop period
P = Params()
RATE = D(P["HSM_REF_RATE"])
ACC = D(P["HSM_REF_ACC"])
STEP_S = P["HSM_REF_TIME"]
EPS = 1e-9  # relative: what floating point leaves of a limit met exactly


def reference(model: DesignModel | None = None, dt: float = DT, rate: float = RATE, acc: float = ACC,
              step_s: float = STEP_S) -> HeadingReference:
    ref = HeadingReference(model or DesignModel(), rate, acc, step_s, dt)
    ref.reset(0.0, 0.0, 0.0, 0.0)
    return ref


def fly(ref: HeadingReference, setpoint_deg, seconds: float) -> list:
    """The reference's outputs, one a period; `setpoint_deg` a number or a function of the time."""
    n = int(round(seconds / ref.dt))
    sp = setpoint_deg if callable(setpoint_deg) else (lambda t: setpoint_deg)
    return [ref.update(D(sp(k * ref.dt))) for k in range(n)]


def column(out, name: str) -> np.ndarray:
    return np.array([getattr(o, name) for o in out])


# ---- the quintic ---------------------------------------------------------------------------

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_subnormal=False)


@settings(max_examples=200, deadline=None)
@given(finite, finite, finite, finite, finite, finite, st.floats(0.05, 60.0))
def test_the_quintic_meets_its_six_boundary_conditions(p0, v0, a0, p1, v1, a1, T):
    """At 0 exactly (its first coefficients are the start); at T to rounding, and its coefficients
    are the solution of the 6×6 boundary-value system solved by numpy."""
    c = quintic(p0, v0, a0, p1, v1, a1, T)
    assert quintic_at(c, 0.0)[:3] == (p0, v0, a0)
    M = np.array([[T ** k for k in range(6)],
                  [k * T ** (k - 1) if k else 0.0 for k in range(6)],
                  [k * (k - 1) * T ** (k - 2) if k > 1 else 0.0 for k in range(6)]])
    M0 = np.array([[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, 0, 2, 0, 0, 0]], float)
    oracle = np.linalg.solve(np.vstack([M0, M]), [p0, v0, a0, p1, v1, a1])
    scale = max(1.0, abs(p0), abs(p1), abs(v0) * T, abs(v1) * T, abs(a0) * T * T, abs(a1) * T * T)
    for k, (x, y) in enumerate(zip(c, oracle)):
        assert x == pytest.approx(y, abs=1e-9 * scale / T ** k)
    p, v, a, _ = quintic_at(c, T)
    assert p == pytest.approx(p1, abs=1e-11 * scale)
    assert v == pytest.approx(v1, abs=1e-11 * scale / T)
    assert a == pytest.approx(a1, abs=1e-11 * scale / T ** 2)


def test_the_quintics_rate_acceleration_and_jerk_are_its_derivatives():
    c = quintic(0.3, -0.2, 0.05, 1.7, 0.1, -0.02, 7.0)
    poly = np.polynomial.Polynomial(c)
    for t in np.linspace(0.0, 7.0, 29):
        got = quintic_at(c, t)
        want = (poly(t), poly.deriv(1)(t), poly.deriv(2)(t), poly.deriv(3)(t))
        assert got == pytest.approx(want, rel=1e-12, abs=1e-13)


# ---- a step --------------------------------------------------------------------------------

@pytest.mark.parametrize("step_deg", [2.0, -2.0, 10.0])
def test_a_step_reaches_its_target_at_rest_exactly_at_hsm_ref_time_and_never_passes_it(step_deg):
    ref = reference()
    out = fly(ref, step_deg, STEP_S + 5.0)
    psi = column(out, "psi")
    arrive = int(round(STEP_S / DT)) - 1  # the outputs are at DT, 2 DT, ...: this one at HSM_REF_TIME
    target = D(step_deg)
    assert psi[arrive] == pytest.approx(target, abs=1e-12)
    assert out[arrive].r == pytest.approx(0.0, abs=1e-12) and out[arrive].a == pytest.approx(0.0, abs=1e-12)
    assert np.sign(target) * (target - psi[arrive - 1]) > 0.0  # still on its way a period before
    assert np.all(np.sign(target) * (psi - target) <= 1e-12)  # never past the target
    assert np.all(np.sign(target) * np.diff(psi) >= -1e-15)  # monotonic: no overshoot, no reversal
    held = psi[arrive + 1:]  # then it holds the target (as the heading's wrap rounds it), unchanging
    assert np.all(held == held[0]) and held[0] == pytest.approx(target, abs=1e-15) and ref.holding
    assert max(abs(o.r) for o in out) < RATE and max(abs(o.a) for o in out) < ACC  # a step within the limits


def test_the_papers_2_degree_step_asks_little_rudder_and_settles_by_11_94_s():
    """The issue's figures for the paper's step on its design model (DesignModel's defaults): the
    feedforward rudder's total variation (from 0, the rudder at the start) at most 2.70°, and the
    reference within 2 % of the step by 11.94 s."""
    out = fly(reference(), 2.0, 40.0)
    rudder = np.concatenate([[0.0], column(out, "rudder")])
    tv_deg = math.degrees(np.sum(np.abs(np.diff(rudder))))
    assert tv_deg <= 2.70
    psi = column(out, "psi")
    outside = np.nonzero(np.abs(psi - D(2.0)) > 0.02 * D(2.0))[0]
    settle_s = (outside[-1] + 1) * DT  # the last time outside the band, as the metric reads it
    assert settle_s <= 11.94
    for name in ("rudder", "v"):  # at rest at the end: the sway (and the rudder that holds it) decayed
        assert abs(getattr(out[-1], name)) < 1e-3 * np.max(np.abs(column(out, name)))


# ---- a large step is a turn ----------------------------------------------------------------

@pytest.mark.parametrize("step_deg", [90.0, 170.0, -90.0])
def test_a_large_step_is_a_turn_within_the_rate_and_acceleration_limits(step_deg):
    """Sampled at 1 kHz: |r| ≤ HSM_REF_RATE and |ṙ| ≤ HSM_REF_ACC everywhere, a cruise at the rate
    limit (the turn), and the end on the target at rest without overshoot."""
    dt = 0.001
    ref = reference(dt=dt)
    out = fly(ref, step_deg, 80.0)
    psi, r, a = column(out, "psi"), column(out, "r"), column(out, "a")
    target = D(step_deg)
    assert np.max(np.abs(r)) <= RATE * (1 + EPS) and np.max(np.abs(a)) <= ACC * (1 + EPS)
    cruise = np.abs(np.abs(r) - RATE) <= RATE * EPS
    assert cruise.sum() * dt > 5.0  # turning at HSM_REF_RATE for a while: a turn, not a step
    assert np.all(np.sign(target) * (psi - target) <= 1e-12)
    assert np.all(np.sign(target) * r >= -1e-15)  # never turning back
    assert ref.holding and psi[-1] == pytest.approx(target, abs=1e-12) and r[-1] == 0.0 and a[-1] == 0.0
    # the quickest a rate-and-acceleration limited turn can be: accelerate and brake at ACC, cruise at RATE
    assert np.nonzero(psi != psi[-1])[0][-1] * dt >= abs(target) / RATE + RATE / ACC


def test_the_zero_dynamics_the_design_model_driven_by_the_reference_rudder_flies_the_reference():
    """The reference's rudder δ_r (and its rate, for an interpolation of third order) drives the
    design model, integrated by scipy: it flies ψ_r, r_r and v_r."""
    m = DesignModel()
    for step_deg in (2.0, 90.0, 170.0):
        out = fly(reference(m), step_deg, 60.0)
        t = DT * np.arange(1, len(out) + 1)
        rudder = scipy.interpolate.CubicHermiteSpline(t, column(out, "rudder"), column(out, "rudder_rate"))

        def f(tt, x):
            d = float(rudder(tt))
            return [m.a11 * x[0] + m.a12 * x[1] + m.b1 * d, m.a21 * x[0] + m.a22 * x[1] + m.b2 * d, x[1]]

        first = out[0]
        sol = scipy.integrate.solve_ivp(f, (t[0], t[-1]), [first.v, first.r, first.psi], t_eval=t, method="DOP853",
                                        rtol=1e-11, atol=1e-13)
        v, r, psi = sol.y
        assert np.max(np.abs(psi - column(out, "psi"))) < 2e-6
        assert np.max(np.abs(r - column(out, "r"))) < 1e-6
        assert np.max(np.abs(v - column(out, "v"))) < 1e-6
        assert np.max(np.abs(column(out, "v"))) > 1e-3  # the sway moved: the check has something to check
        # and δ_r is what the design model's yaw equation asks for the reference's acceleration
        for o in out[::97]:
            assert m.a21 * o.v + m.a22 * o.r + m.b2 * o.rudder == pytest.approx(o.a, abs=1e-15)
            assert o.v_dot == pytest.approx(m.a11 * o.v + m.a12 * o.r + m.b1 * o.rudder, abs=1e-15)


# ---- directed turns and new setpoints ------------------------------------------------------

def test_a_directed_turn_goes_the_way_asked_even_the_long_way():
    ref = reference()
    ref.command_turn(1, None)  # clockwise to 270° (−90°): the long way
    out = fly(ref, -90.0, 120.0)
    assert np.all(column(out, "r") >= 0.0) and out[-1].psi == pytest.approx(D(270.0), abs=1e-12) and ref.holding
    ref = reference()
    ref.command_turn(-1, D(2.0))  # anticlockwise to 90° (−270°), no faster than 2°/s
    out = fly(ref, 90.0, 200.0)
    r = column(out, "r")
    assert np.all(r <= 0.0) and np.min(r) >= -D(2.0) * (1 + EPS) and np.min(r) <= -D(2.0) * (1 - EPS)
    assert out[-1].psi == pytest.approx(D(-270.0), abs=1e-12) and ref.holding
    ref = reference()
    ref.command_turn(0, None)  # the shorter way
    assert fly(ref, -90.0, 80.0)[-1].psi == pytest.approx(D(-90.0), abs=1e-12)


def jerk(model: DesignModel, out) -> np.ndarray:
    """The reference's jerk, from its rudder rate: δ̇_r = (j − a21 v̇_r − a22 a_r) / b2."""
    m = model
    return np.array([m.b2 * o.rudder_rate + m.a21 * o.v_dot + m.a22 * o.a for o in out])


def one_tick_bounds(out, dt: float) -> tuple[float, float, float]:
    """The most ψ, r and a can move in one period at the largest rate, acceleration and jerk of the
    run (the mean-value theorem; 1 % more for what the largest of the samples misses between them)."""
    return (max(abs(o.r) for o in out) * dt * 1.01, max(abs(o.a) for o in out) * dt * 1.01,
            float(np.max(np.abs(jerk(DesignModel(), out)))) * dt * 1.01)


@pytest.mark.parametrize("first, second, at_s", [
    (2.0, 5.0, 5.0),  # a step extended mid-step
    (10.0, -5.0, 4.0),  # a step reversed
    (90.0, 0.0, 10.0),  # a turn called back mid-cruise
    (90.0, 120.0, 12.0),  # a turn extended
    (170.0, 10.0, 20.0),
    (2.0, -170.0, 3.0),  # a step that becomes a turn the other way
])
def test_a_new_setpoint_mid_plan_keeps_heading_rate_and_acceleration_continuous(first, second, at_s):
    ref = reference()
    out = fly(ref, lambda t: first if t < at_s else second, 150.0)
    psi, r, a = column(out, "psi"), column(out, "r"), column(out, "a")
    k = int(round(at_s / DT))  # out[k] is the first output planned for the new setpoint
    dpsi, dr, da = one_tick_bounds(out, DT)
    assert abs(psi[k] - psi[k - 1]) <= dpsi and abs(r[k] - r[k - 1]) <= dr and abs(a[k] - a[k - 1]) <= da
    # nowhere a jump
    assert np.max(np.abs(np.diff(psi))) <= dpsi and np.max(np.abs(np.diff(r))) <= dr
    assert np.max(np.abs(np.diff(a))) <= da
    assert ref.holding and psi[-1] == pytest.approx(D(second), abs=1e-12) and r[-1] == 0.0
    assert np.all(np.sign(D(second) - psi[k - 1]) * (psi[k:] - D(second)) <= 1e-12)  # and no overshoot


def test_a_new_setpoint_mid_plan_is_reached_the_shorter_way_from_where_the_reference_is():
    ref = reference()
    out = fly(ref, lambda t: 170.0 if t < 1.0 else -30.0, 150.0)
    k = int(round(1.0 / DT))
    assert abs(math.degrees(out[k - 1].r)) < 1.0  # barely turning yet
    assert abs(math.degrees(out[-1].psi - out[k - 1].psi)) < 180.0
    assert math.degrees(out[-1].psi) == pytest.approx(-30.0, abs=1e-9)


@pytest.mark.xfail(strict=True, reason="a turn planned from a state that is already accelerating the other way "
                   "(HeadingReference._plan, case 2: the change of rate is one quintic over 1.5 |U − u0| / "
                   "HSM_REF_ACC, which does not allow for the initial acceleration) asks up to 1.24 × HSM_REF_ACC; "
                   "a setpoint behind a reference 3 s into a 45° turn")
def test_a_turn_back_mid_plan_keeps_within_the_acceleration_limit():
    ref = reference(dt=0.001)
    out = fly(ref, lambda t: 45.0 if t < 3.0 else -5.0, 60.0)
    assert ref.holding and out[-1].psi == pytest.approx(D(-5.0), abs=1e-12)
    assert max(abs(o.a) for o in out) <= ACC * (1 + EPS)


def test_the_rate_limit_holds_whatever_setpoints_come_mid_plan():
    """A grid of new setpoints at several times into steps and turns: the reference never turns
    faster than HSM_REF_RATE, always ends on the last setpoint at rest (modulo 360°), and never
    passes it."""
    for first, second, at_s in itertools.product([2.0, 45.0, 170.0], [-90.0, -5.0, 20.0, 120.0], [1.0, 6.0, 15.0]):
        ref = reference()
        out = fly(ref, lambda t: first if t < at_s else second, 120.0)
        k = int(round(at_s / DT))
        psi = column(out, "psi")
        assert max(abs(o.r) for o in out) <= RATE * (1 + EPS), (first, second, at_s)
        assert ref.holding and out[-1].r == 0.0 and out[-1].a == 0.0
        end = psi[-1]
        assert math.remainder(end - D(second), 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
        assert np.all(np.sign(end - psi[k - 1]) * (psi[k:] - end) <= 1e-12), (first, second, at_s)


# ---- governed by the vehicle ---------------------------------------------------------------

def steady_sway(model: DesignModel, r: float) -> float:
    """The design model's sway in a steady turn at r (v̇ = ṙ = 0)."""
    m = model
    # a11 v + a12 r + b1 δ = 0, a21 v + a22 r + b2 δ = 0
    return float(np.linalg.solve([[m.a11, m.b1], [m.a21, m.b2]], [-m.a12 * r, -m.a22 * r])[0])


@pytest.mark.parametrize("step_deg, at_s, vehicle_dps, lag_deg", [
    (90.0, 10.0, 3.0, 2.0),  # the case: the reference at 4.3°/s, a hull 25 % weak at 3°/s
    (170.0, 8.0, 3.0, 3.0),
    (45.0, 5.0, 2.0, 1.0),
    (90.0, 15.0, 1.0, 1.0),
])
def test_track_replans_a_turn_no_faster_than_the_vehicle_that_ends_on_the_target(step_deg, at_s, vehicle_dps,
                                                                                   lag_deg):
    m = DesignModel()
    ref = reference(m)
    before = fly(ref, step_deg, at_s)[-1]
    assert math.degrees(before.r) == pytest.approx(P["HSM_REF_RATE"])  # cruising at the limit
    vehicle = (before.psi - D(lag_deg), D(vehicle_dps), 0.0, steady_sway(m, D(vehicle_dps)))
    ref.track(*vehicle)
    out = fly(ref, step_deg, 120.0)
    psi, r, a = column(out, "psi"), column(out, "r"), column(out, "a")
    assert abs(psi[0] - vehicle[0]) <= D(vehicle_dps) * DT * (1 + EPS)  # planned from the vehicle's heading
    assert np.max(np.abs(r)) <= D(vehicle_dps) * (1 + EPS)  # no faster than the vehicle turns
    assert np.max(np.abs(a)) <= ACC * (1 + EPS)
    assert np.all(r >= -1e-15) and np.all(psi <= D(step_deg) + 1e-12)  # on to the target, never past it
    assert ref.holding and psi[-1] == pytest.approx(D(step_deg), abs=1e-12) and r[-1] == 0.0 and a[-1] == 0.0
    # the setpoint is still the same: a new one plans freely again (the governed cap is gone)
    out = fly(ref, step_deg + 90.0, 80.0)
    assert max(abs(o.r) for o in out) == pytest.approx(RATE, rel=EPS)


def test_track_without_a_setpoint_does_nothing():
    ref = reference()
    ref.track(D(5.0), D(1.0), 0.0, 0.0)
    assert fly(ref, 0.0, 1.0)[-1].psi == 0.0


# ---- retuning and the design model ---------------------------------------------------------

def test_retune_keeps_the_plan_in_flight():
    """Speed scheduling retunes mid-turn: the planned heading, rate and acceleration go on as
    planned, bit for bit; only the inversion (sway, rudder) follows the new model."""
    a, b = reference(), reference()
    fly(a, 90.0, 8.0)
    fly(b, 90.0, 8.0)
    slower = DesignModel().at_speed(0.8)
    b.retune(slower, RATE, ACC, STEP_S)
    oa, ob = fly(a, 90.0, 60.0), fly(b, 90.0, 60.0)
    for name in ("psi", "r", "a"):
        assert np.array_equal(column(oa, name), column(ob, name))
    assert not np.allclose(column(oa, "rudder"), column(ob, "rudder"))  # the new model's rudder
    for o in ob[::50]:  # ... which is the new model's inversion
        assert slower.a21 * o.v + slower.a22 * o.r + slower.b2 * o.rudder == pytest.approx(o.a, abs=1e-15)
    assert b.holding and ob[-1].psi == pytest.approx(D(90.0), abs=1e-12)


def unstable_zero_dynamics() -> DesignModel:
    m = DesignModel(a11=0.1)  # a11 − b1 a21 / b2 = 0.1 − 0.0515 > 0
    assert m.zero_dynamics_pole() > 0.0
    return m


def test_an_unstable_zero_dynamics_model_is_refused():
    with pytest.raises(DesignError, match="unstable sway zero dynamics"):
        HeadingReference(unstable_zero_dynamics(), RATE, ACC, STEP_S, DT)
    ref = reference()
    fly(ref, 20.0, 3.0)
    with pytest.raises(DesignError, match="unstable sway zero dynamics"):
        ref.retune(unstable_zero_dynamics(), RATE, ACC, STEP_S)
    assert ref.model == DesignModel()  # refused: the old model stays


def test_a_setpoint_that_moves_every_tick_is_followed_closely_within_the_limits():
    """A guidance law's setpoint moves a little every tick. Each new one keeps the running plan's
    end (at least MIN_PLAN_S on), so the reference follows a ramp of 1°/s 0.50° behind (measured);
    planned as a fresh HSM_REF_TIME step every tick it stayed 8.2° behind (the lawnmower's on-line
    cross-track error in a cross current grew past its 1 m)."""
    out = fly(reference(), lambda t: 1.0 * t, 60.0)
    psi, r, a = (column(out, k) for k in ("psi", "r", "a"))
    t = np.arange(len(out)) * DT + DT
    lag = np.degrees(D(1.0) * t - psi)[t >= 30.0]
    assert np.min(lag) == pytest.approx(0.5, abs=0.01) and np.max(lag) == pytest.approx(0.5, abs=0.01)
    assert np.all(np.abs(r) <= RATE * (1 + EPS)) and np.all(np.abs(a) <= ACC * (1 + EPS))
    assert np.degrees(r[t >= 30.0]) == pytest.approx(1.0, abs=0.05)
