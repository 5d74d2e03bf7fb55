"""The soak, as CI runs it: one simulated hour of the whole vehicle in lockstep, a mission
looping and a MAVLink client polling parameters on loopback (`auvemu soak --hours 1`; the 24-hour
run is the same command with --hours 24). Limits: resident memory grows ≤ 5 MB after warm-up,
simulated time equals the tick count exactly, time_boot_ms never runs ahead of simulated time nor
lags it by more than the client's polling period."""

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
    assert len(result["rss_mb"]["samples"]) == 6  # every ten simulated minutes
    t = result["time"]
    assert t["sim_minus_ticks_s"] == 0.0 and t["time_boot_ms_ahead"] == 0
    assert 0 <= t["time_boot_ms_max_lag_ms"] <= t["time_boot_ms_limit_lag_ms"]
    assert t["time_boot_ms_checked"] > 100_000
    assert result["mission_loops"] >= 5  # the box takes about ten minutes
    assert result["params_received"] >= 3600 and result["overruns"] == 0
    assert result["mavlink_counters"]["handler_errors"] == 0 and result["mavlink_counters"]["bad_data"] == 0


def test_soak_refuses_a_bad_duration():
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "soak", "--hours", "0"], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr == "auvemu: error: --hours 0: expected a number of simulated hours in (0, 8760]\n"
