"""The soak, as CI runs it: one simulated hour of the whole vehicle in lockstep, a mission
looping and a MAVLink client polling parameters on loopback (`auvemu soak --hours 1`; the 24-hour
run is the same command with --hours 24). Limits: resident memory grows ≤ 5 MB after warm-up,
and ≤ 0.1 MB per simulated hour over the second half;
the control task runs once per tick; time_boot_ms never runs ahead of simulated time, never goes
back, nor lags it by more than the client's polling period; SYSTEM_TIME's date keeps its offset
from time_boot_ms."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_one_simulated_hour_does_not_grow_or_drift(tmp_path):
    out = tmp_path / "soak.json"
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "soak", "--hours", "1", "--out", str(out)],
                       capture_output=True, text=True, timeout=880)
    result = json.loads(r.stdout)
    assert r.returncode == 0, (r.stderr, result["failures"])
    assert json.loads(out.read_text()) == result
    assert result["simulated_h"] == 1.0 and result["ticks"] == 3600 * 50
    assert result["rss_mb"]["growth"] <= 5.0
    # the slope over the second half (a sample a simulated minute after a full collection, least
    # squares): the steady growth of issue 22 (0.376 MB/h in this run before its fixes) passed the
    # total above and does not pass this; measured after them: 0.064 MB/h
    assert result["rss_mb"]["slope_from_h"] == 0.5 and result["rss_mb"]["limit_slope_mb_per_h"] == 0.1
    assert result["rss_mb"]["slope_mb_per_h"] <= 0.1
    assert len(result["rss_mb"]["samples"]) == 6  # every ten simulated minutes
    t = result["time"]
    assert t["control_ticks_minus_scheduler_ticks"] == 0
    assert t["time_boot_ms_ahead"] == 0 and t["time_boot_ms_backwards"] == 0
    assert 0 <= t["time_boot_ms_max_lag_ms"] <= t["time_boot_ms_limit_lag_ms"]
    assert t["time_boot_ms_checked"] > 100_000 and t["system_time_checked"] >= 3500
    assert 0 <= t["system_time_unix_minus_boot_spread_us"] <= 1000
    assert result["mission_loops"] >= 5  # the box takes about ten minutes
    assert result["params_received"] >= 3600
    assert result["mavlink_counters"]["handler_errors"] == 0 and result["mavlink_counters"]["bad_data"] == 0


@pytest.mark.parametrize("args, message", [
    (["--hours", "0.1"], "--hours 0.1: expected simulated hours in [0.5, 8760] (a ten-minute warm-up, then "
                         "memory every ten minutes)"),
    (["--max-rss-growth-mb", "nan"], "--max-rss-growth-mb nan: expected a finite number of MB ≥ 0"),
    (["--max-rss-growth-mb", "-1"], "--max-rss-growth-mb -1: expected a finite number of MB ≥ 0"),
    (["--max-rss-slope-mb-h", "inf"], "--max-rss-slope-mb-h inf: expected a finite number of MB per hour ≥ 0"),
])
def test_soak_refuses_bad_arguments_in_one_line(args, message):
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "soak", *args], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr == f"auvemu: error: {message}\n"


def test_the_slope_is_the_least_squares_fit_from_its_start():
    from bridge.tools.soak import rss_slope

    line = [(t, 60.0 + 0.25 * t / 3600) for t in range(0, 7201, 60)]  # 0.25 MB/h throughout
    assert rss_slope(line, 3600) == pytest.approx(0.25, abs=1e-9)
    step = [(t, 60.0 if t < 1800 else 61.0) for t in range(0, 3601, 60)]  # a warm-up step, flat after it
    assert rss_slope(step, 1800) == pytest.approx(0.0, abs=1e-9) and rss_slope(step, 0) > 1.0
    assert rss_slope(line[:2], 0) is None  # fewer than three samples: no slope
