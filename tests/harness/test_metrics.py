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
