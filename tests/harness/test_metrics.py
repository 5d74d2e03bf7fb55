"""The metric definitions of docs/missions.md ("Control-quality metrics") on signals with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.harness.metrics import hf_power_share, leg_metrics, rudder_before, settling_time

RATE = 100.0
T = np.arange(0, 60, 1 / RATE)


def test_settling_time_of_an_exponential_approach():
    """ψ = Δ(1 − e^{−t}) leaves the 2 % band for good at ln 50 = 3.912 s, the 5 % band at ln 20."""
    psi = 2.0 * (1 - np.exp(-T))
    m = leg_metrics(T, psi, 2.0, np.zeros_like(T), RATE)
    assert m["settling_time_2pct_s"] == pytest.approx(math.log(50), abs=1 / RATE)
    assert m["settling_time_5pct_s"] == pytest.approx(math.log(20), abs=1 / RATE)
    assert m["overshoot_pct"] == 0.0
    assert m["steady_state_error_deg"] == pytest.approx(0.0, abs=1e-12)


def test_the_tight_settling_band_is_half_a_percent_or_five_hundredths_of_a_degree():
    """settling_time_0p5pct_s: the band is max(0.5 % of |Δ|, 0.05°). ψ = Δ(1 − e^{−t}) is inside
    it from ln(|Δ| / band): a 20° step's band is 0.1° (ln 200 = 5.298 s); a 2° step's 0.5 % would
    be 0.01°, so its band is 0.05° (ln 40 = 3.689 s); the conventions are settling_time's."""
    for step, settle in ((20.0, math.log(200)), (2.0, math.log(40)), (-20.0, math.log(200))):
        psi = step * (1 - np.exp(-T))
        m = leg_metrics(T, psi, step, np.zeros_like(T), RATE)
        assert m["settling_time_0p5pct_s"] == pytest.approx(settle, abs=1 / RATE), step
    still_off = np.full_like(T, 19.85)  # 0.15° short of 20° at the end: outside a 0.1° band
    assert leg_metrics(T, still_off, 20.0, np.zeros_like(T), RATE)["settling_time_0p5pct_s"] is None
    within = 20.0 + 0.04 * np.sin(T)  # never more than 0.04° off, inside the 0.1° band all along
    within[0] = 0.0  # ... after a start that makes it a 20° step
    assert leg_metrics(T, within, 20.0, np.zeros_like(T), RATE)["settling_time_0p5pct_s"] == pytest.approx(1 / RATE)
    assert leg_metrics(T, np.zeros_like(T), 0.0, np.zeros_like(T), RATE)["settling_time_0p5pct_s"] is None  # no step


def test_overshoot_and_steady_state_error_of_a_damped_oscillation():
    """ψ = Δ(1 − e^{−ζωt}(cos ω_d t + …)) with ζ = 0.3 overshoots by e^{−πζ/√(1−ζ²)} = 37.2 %."""
    z, w = 0.3, 1.0
    wd = w * math.sqrt(1 - z * z)
    psi = 4.0 * (1 - np.exp(-z * w * T) * (np.cos(wd * T) + z / math.sqrt(1 - z * z) * np.sin(wd * T))) + 0.05
    m = leg_metrics(T, psi, 4.0, np.zeros_like(T), RATE)
    peak = 4.0 * math.exp(-math.pi * z / math.sqrt(1 - z * z)) + 0.05  # e at the first peak
    assert m["overshoot_pct"] == pytest.approx(100 * peak / (4.0 - 0.05), abs=0.01)  # Δ = ψd − ψ(0) = 3.95
    assert m["steady_state_error_deg"] == pytest.approx(0.05, abs=1e-6)


def test_settling_is_infinite_when_still_outside_at_the_end():
    psi = np.full_like(T, 1.8)
    assert leg_metrics(T, psi, 2.0, np.zeros_like(T), RATE)["settling_time_2pct_s"] is None
    assert settling_time(T, np.zeros_like(T), 0.1) == 0.0


def test_steps_are_wrapped():
    """A leg from 359° to 1° is a 2° step, not a −358° one."""
    psi = 359.0 + 2.0 * (1 - np.exp(-T))
    m = leg_metrics(T, psi, 1.0, np.zeros_like(T), RATE)
    assert m["settling_time_2pct_s"] == pytest.approx(math.log(50), abs=1 / RATE)


@pytest.mark.parametrize("direction, target", [(1, 350.0), (-1, 10.0)])
def test_a_turn_the_long_way_is_the_step_it_asked_for(direction, target):
    """350° clockwise from 0° (or 10° counter-clockwise) is a 350° turn: ψ = ±5°/s·t, held at the
    target from 70 s, is a ±350° step without overshoot, inside its 2 % band (7°) from 68.6 s, and
    inside 0.5 % (1.75°) from 69.65 s. Read the shorter way it would be a ∓10° step (with its error
    wrapped to ±180°, 0.1 called the turn an overshoot of 1 799 %)."""
    t = np.arange(0, 120, 1 / RATE)
    psi = direction * np.minimum(5.0 * t, 350.0)
    m = leg_metrics(t, psi, target, np.zeros_like(t), RATE, direction=direction)
    assert m["step_deg"] == pytest.approx(direction * 350.0)
    assert m["overshoot_pct"] == 0.0
    assert m["settling_time_2pct_s"] == pytest.approx(68.6, abs=1 / RATE)
    assert m["settling_time_0p5pct_s"] == pytest.approx(69.65, abs=1 / RATE)
    assert m["steady_state_error_deg"] == pytest.approx(0.0, abs=1e-9)
    shortest = leg_metrics(t, psi, target, np.zeros_like(t), RATE)
    assert shortest["step_deg"] == pytest.approx(-direction * 10.0)


def test_a_leg_without_a_steady_part_has_no_steady_state_error():
    """A leg held until settled ends when it has settled, and one shorter than 10 s is all
    transient: neither has a steady window, so the steady-state error and the hold error are
    None (the tables' '-'), not the mean of its transient; the other metrics stay."""
    psi = 2.0 * (1 - np.exp(-T))
    settled = leg_metrics(T, psi, 2.0, np.zeros_like(T), RATE, until_settled=True)
    assert settled["steady_state_error_deg"] is None and settled["heading_error_rms_deg"] is None
    assert settled["settling_time_2pct_s"] == pytest.approx(math.log(50), abs=1 / RATE)
    short = T < 9.99  # 999 samples: 9.99 s
    m = leg_metrics(T[short], psi[short], 2.0, np.zeros(short.sum()), RATE)
    assert m["steady_state_error_deg"] is None and m["heading_error_rms_deg"] is None
    ten = T < 10.0 - 1e-9  # 1000 samples: 10 s, the window itself
    m = leg_metrics(T[ten], psi[ten], 2.0, np.zeros(ten.sum()), RATE)
    assert m["steady_state_error_deg"] == pytest.approx(float(np.mean(psi[ten] - 2.0)))


def test_rudder_total_variation_counts_the_first_move():
    rudder = np.concatenate(([1.0, 1.0, -0.5], np.zeros(len(T) - 3)))
    m = leg_metrics(T, np.zeros_like(T), 2.0, rudder, RATE, rudder_before_deg=0.0)
    assert m["rudder_total_variation_deg"] == pytest.approx(1.0 + 1.5 + 0.5)
    assert m["rudder_max_deg"] == 1.0
    cols = {"rudder_cmd_deg": np.array([3.0, 4.0]), "rudder_deg": np.array([0.5, 3.0])}
    assert rudder_before(cols, 0) == 0.5  # the actual rudder before any command acted
    assert rudder_before(cols, 1) == 3.0


def test_hf_power_share():
    assert hf_power_share(np.sin(2 * math.pi * 5 * T) + 3.0, RATE) == pytest.approx(1.0, abs=1e-9)
    assert hf_power_share(np.sin(2 * math.pi * 0.2 * T), RATE) == pytest.approx(0.0, abs=1e-9)
    mix = np.sin(2 * math.pi * 0.2 * T) + np.sin(2 * math.pi * 3 * T)
    assert hf_power_share(mix, RATE) == pytest.approx(0.5, abs=1e-6)
    assert hf_power_share(np.full(100, 2.0), RATE) == 0.0


def test_the_yaw_rate_estimates_error_and_its_share_within_three_gyro_sigmas():
    """An estimate off the truth by an error spread evenly over [−0.5, 0.5] °/s: its RMS is
    0.5/√3 = 0.2887 °/s, and with a gyro of σ = 0.1 °/s the band 3σ = 0.3 °/s holds 60 % of the
    samples (the band's edge included). A gyro without noise has no σ: the share is None."""
    truth = 4.0 * np.sin(0.3 * T)
    err = np.linspace(-0.5, 0.5, len(T))
    np.random.default_rng(1).shuffle(err)  # the share does not depend on when the error comes
    zeros = np.zeros_like(T)
    m = leg_metrics(T, zeros, 2.0, zeros, RATE, est_yaw_rate_dps=truth + err, yaw_rate_dps=truth,
                    yaw_rate_noise_dps=0.1)
    assert m["estimate_yaw_rate_error_rms_dps"] == pytest.approx(0.5 / math.sqrt(3), rel=1e-3)
    assert m["estimate_yaw_rate_within_3sigma"] == pytest.approx(0.6, abs=2 / len(T))
    exact = leg_metrics(T[:3], zeros[:3], 2.0, zeros[:3], RATE, est_yaw_rate_dps=np.array([0.3, -0.3, 0.31]),
                        yaw_rate_dps=np.zeros(3), yaw_rate_noise_dps=0.1)
    assert exact["estimate_yaw_rate_within_3sigma"] == pytest.approx(2 / 3)  # |e| = 3σ is within
    ideal = leg_metrics(T, zeros, 2.0, zeros, RATE, est_yaw_rate_dps=truth, yaw_rate_dps=truth, yaw_rate_noise_dps=0.0)
    assert ideal["estimate_yaw_rate_error_rms_dps"] == 0.0 and ideal["estimate_yaw_rate_within_3sigma"] is None
    before = leg_metrics(T, zeros, 2.0, zeros, RATE, est_yaw_rate_dps=np.where(T < 1, np.nan, truth),
                         yaw_rate_dps=truth, yaw_rate_noise_dps=0.1)  # no estimate yet: as the heading's
    assert before["estimate_yaw_rate_error_rms_dps"] is None and before["estimate_yaw_rate_within_3sigma"] is None
    bare = leg_metrics(T, zeros, 2.0, zeros, RATE)
    assert bare["estimate_yaw_rate_error_rms_dps"] is None and bare["estimate_yaw_rate_within_3sigma"] is None
