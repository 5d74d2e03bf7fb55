"""A plant that diverges (a destabilising coefficient) is reported as diverged, its meaningless
metrics as null, and the loop survives it; a real vehicle's states stay far inside the bounds."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from bridge.files import config
from bridge.harness.metrics import LEG_KEYS
from bridge.harness.runner import run_mission
from bridge.tools.report import summary_lines
from conftest import ROOT
from plant.linear import LinearHull
from plant.vehicle import DIVERGED_SPEED_MPS, DIVERGED_YAW_RATE_RADPS, PlantState, diverged

NOMINAL_A11 = LinearHull().a11  # -0.209: sway damps itself


def unstable(a11: float, hold_s: float = 60.0, **ov):
    return config.load(overrides={"plant.model": "linear", "plant.linear.a11": a11,
                                  "items": [{"heading": {"heading_deg": 2, "hold_s": hold_s}}], **ov})


def test_the_bounds():
    ok = PlantState(u=1.8, v=0.3, r=math.radians(14), north_m=1e5, east_m=-1e5, psi=50.0, rudder=0.5, prop=150.0)
    assert diverged(ok) is None
    assert diverged(ok._replace(r=math.radians(181))) == ("yaw_rate_radps", math.radians(181), DIVERGED_YAW_RATE_RADPS)
    assert diverged(ok._replace(v=-21.0)) == ("sway_mps", -21.0, DIVERGED_SPEED_MPS)
    name, value, _ = diverged(ok._replace(r=math.nan))
    assert name == "yaw_rate_radps" and math.isnan(value)
    assert diverged(ok._replace(north_m=math.inf)) == ("north_m", math.inf, math.inf)


def test_a_destabilised_sway_is_reported_as_diverged_and_its_metrics_null():
    """A11 five times the nominal, sign flipped (the reviewer's campaign: scale −5): before this the
    report said ss error −7.02° of a vehicle at 1e24 m/s."""
    run = run_mission(unstable(-5 * NOMINAL_A11))
    rep = run.report
    assert rep["diverged"] is True
    div = rep["divergence"]
    assert div["state"] in ("sway_mps", "yaw_rate_radps") and abs(div["value"]) > div["limit"]
    assert 0 < div["t_s"] < 60
    assert rep["sim_time_s"] == pytest.approx(div["t_s"])  # the mission run stopped there
    (leg,) = rep["legs"]
    assert all(leg[k] is None for k in LEG_KEYS if k != "heading_deg") and leg["heading_deg"] == 2.0
    assert leg["cut_short"] is True and rep["mission_completed"] is False
    json.dumps(rep, allow_nan=False)  # valid JSON: no NaN, no inf
    lines = summary_lines(rep)
    assert any(line.startswith(f"warning     the simulation diverged at {div['t_s']:.2f} s: {div['state']} ")
               for line in lines), lines
    # the log holds the plant's states only up to the bound: nothing absurd was integrated on
    cols = run.columns
    assert np.all(np.isfinite(cols["sway_mps"])) and np.max(np.abs(cols["sway_mps"])) <= DIVERGED_SPEED_MPS


def test_the_fastest_divergence_the_loader_allows_does_not_crash_the_loop():
    """A11 = +10 (the loader's bound) overflowed to inf within 2 s and the navigation sensor's
    quantisation raised OverflowError in the loop."""
    run = run_mission(unstable(10.0, hold_s=400.0))
    assert run.report["diverged"] is True and run.report["divergence"]["t_s"] < 5
    json.dumps(run.report, allow_nan=False)


def test_a_diverged_plant_in_auvemu_run_is_held_and_reported(tmp_path):
    """`auvemu run` keeps its vehicle up for the ground station: the plant holds its first
    implausible state to the end of the run; the report says when it diverged."""
    mission = tmp_path / "unstable.yaml"
    mission.write_text("plant: {model: linear, linear: {a11: 10}}\nitems:\n  - heading: {heading_deg: 2, hold_s: 60}\n")
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "run", "--mission", mission, "--start", "--lockstep",
                        "--duration", "30", "--params", "none", "--mission-store", "none",
                        "--mavlink", "udpout:127.0.0.1:9", "--quiet", "--json"],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 1, r.stderr  # EXIT_DIVERGED: the report is printed, and says so
    rep = json.loads(r.stdout)
    assert rep["sim_time_s"] == pytest.approx(30.0) and rep["diverged"] is True
    assert rep["divergence"]["t_s"] < 5 and rep["legs"][0]["steady_state_error_deg"] is None


@pytest.mark.parametrize("json_out", [True, False])
def test_a_diverged_mission_exits_1_with_its_report(tmp_path, json_out):
    """`auvemu mission` of a diverging plant prints its report (JSON or the table with its warning)
    and exits 1, as a campaign counts the run a failure; 0 is for a run whose figures stand."""
    mission = tmp_path / "unstable.yaml"
    mission.write_text("plant: {model: linear, linear: {a11: 10}}\nitems:\n  - heading: {heading_deg: 2, hold_s: 60}\n")
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "mission", mission, "--quiet",
                        *(["--json"] if json_out else [])], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 1 and r.stderr == ""
    if json_out:
        assert json.loads(r.stdout)["diverged"] is True
    else:
        assert "warning     the simulation diverged at " in r.stdout
    ok = subprocess.run([sys.executable, "-m", "bridge.cli", "mission", "paper_step", "--quiet", "--json"],
                        capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert ok.returncode == 0 and json.loads(ok.stdout)["diverged"] is False


def test_a_real_vehicle_stays_far_inside_the_bounds():
    """The NPS AUV II turning 150° at full authority, in a current: a fifth of each bound at most."""
    cfg = config.load(overrides={"environment.current.speed_mps": 0.5, "max_duration_s": 60,
                                 "items": [{"heading": {"heading_deg": 150, "hold_s": 60}}]})
    run = run_mission(cfg)
    cols = run.columns
    assert run.report["diverged"] is False and run.report["divergence"] is None
    assert np.max(np.abs(cols["yaw_rate_dps"])) < math.degrees(DIVERGED_YAW_RATE_RADPS) / 5
    assert np.max(np.abs(cols["sway_mps"])) < DIVERGED_SPEED_MPS / 5
    assert np.max(np.abs(cols["rudder_deg"])) > 15  # it did turn hard


def test_a_vehicle_whose_plant_diverges_stays_up_and_tells_its_ground_station():
    """`auvemu run` with a destabilising coefficient: the plant is held at its last plausible
    state, the firmware and MAVLink go on, and a CRITICAL STATUSTEXT says what happened, once."""
    from bridge.api import Emulator
    from bridge.harness.fixtures import MavClient

    with Emulator(overrides={"plant.model": "linear", "plant.linear.a11": -5 * NOMINAL_A11,
                             "items": [{"heading": {"heading_deg": 2, "hold_s": 60}}]},
                  mavlink=["tcpin:127.0.0.1:0"], params_file=None, start_mission=True) as emu:
        c = MavClient(emu)
        c.wait("HEARTBEAT")
        c.step(60.0)
        d = emu.sim.board.diverged
        assert d is not None and 0 < d["t_s"] < 60
        said = (f"Simulation diverged at {d['t_s']:.2f} s: {d['state']} {d['value']:.4g} (beyond "
                f"±{d['limit']:g}); the plant is held there (check the model's coefficients)")
        assert [e.text for e in emu.firmware.events.since(0) if e.text.startswith("Simulation")] == [said]
        # STATUSTEXT is ASCII: the vehicle spells ± as +/-
        assert [t for t in c.texts() if t.startswith("Simulation diverged")] == [said.replace("±", "+/-")]
        held = emu.sim.board.state
        c.mark()
        c.step(2.0)  # the loop goes on, the vehicle answers; the plant stays where it stopped
        assert emu.sim.board.state == held and emu.now_s == pytest.approx(62.0, abs=0.05)
        assert len(c.messages("HEARTBEAT")) >= 2
