"""The navigation filter inside the vehicle: its parameters through every way in (YAML, PARAM_SET,
parameter files) with their refusals, the filter retuned when they change, its reset reported
once without a NaN rudder, an old parameter file with EST_GAIN, and the filter's figures
following the vehicle's sensors."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest

from autopilot.estimator import BlendEstimator
from autopilot.navfilter import KalmanEstimator
from autopilot.modes import ModeId
from bridge.api import Emulator
from bridge.files import config
from bridge.files import params as paramfile
from bridge.harness.fixtures import MavClient
from bridge.mavlink.dialect import mavlink as M
from conftest import IDEAL_NAV, ROOT, UNDER_WAY

NOISE_PARAMS = ("EST_HDG_NOISE", "EST_RATE_NOISE", "EST_VEL_NOISE", "EST_POS_NOISE", "EST_GBIAS_RW",
                "EST_YACC_NOISE", "EST_ACC_NOISE", "EST_DIST_RW", "EST_SWAY_RW")


@pytest.fixture
def vehicle(tmp_path):
    with Emulator(mavlink=["tcpin:127.0.0.1:0"], params_file=tmp_path / "v.parm", overrides=UNDER_WAY) as emu:
        emu.step(0.1)
        c = MavClient(emu)
        try:
            yield c
        finally:
            c.close()


def param_set(c: MavClient, name: str, value: float):
    c.mark()
    c.mav.param_set_send(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
    c.step(0.1)
    return [m for m in c.messages("PARAM_VALUE") if m.param_id == name]


def test_the_filter_figures_follow_the_vehicle_sensors():
    cfg = config.load()
    assert cfg.params["EST_HDG_NOISE"] == pytest.approx(math.hypot(0.3, 0.01 / math.sqrt(12)))
    assert cfg.params["EST_POS_NOISE"] == pytest.approx(math.hypot(0.5, 0.1 / math.sqrt(12)))
    ideal = config.load(overrides={f"sensors.nav.{k}": v for k, v in IDEAL_NAV.items()})
    assert ideal.params["EST_HDG_NOISE"] == 1e-3  # the parameter's minimum: a filter that follows the sensor
    explicit = config.load(overrides={"autopilot.estimator.heading_noise_deg": 1.0})
    assert explicit.params["EST_HDG_NOISE"] == 1.0  # set explicitly: the sensors do not move it


@pytest.mark.parametrize("name", NOISE_PARAMS)
@pytest.mark.parametrize("value", [math.nan, -0.1, 0.0, 1e6])
def test_a_bad_noise_figure_by_param_set_is_refused_and_the_old_value_stays(vehicle, name, value):
    c = vehicle
    before = c.emu.params[name]
    design = c.emu.firmware.estimator.design
    replies = param_set(c, name, value)
    assert replies and replies[-1].param_value == pytest.approx(before, rel=1e-6)  # the old value, sent back
    assert c.emu.params[name] == before
    assert any(f"{name} refused" in t for t in c.texts())
    assert c.emu.firmware.estimator.design is design  # not retuned


def test_a_good_noise_figure_by_param_set_retunes_the_filter(vehicle):
    c = vehicle
    est = c.emu.firmware.estimator
    old_gain = est.design.K[2, 0]
    replies = param_set(c, "EST_HDG_NOISE", 1.0)
    assert replies[-1].param_value == pytest.approx(1.0)
    assert est.design.R[0] == pytest.approx(math.radians(1.0) ** 2)
    assert est.design.K[2, 0] < old_gain  # a worse heading sensor is trusted less
    assert c.emu.firmware.controller.phi > 0.02  # and the boundary layer widened with its noise


@pytest.mark.parametrize("value", ["-0.3", ".nan", "100", "'loud'"])
def test_a_bad_noise_figure_in_yaml_is_one_line_naming_the_key(tmp_path, value):
    f = tmp_path / "m.yaml"
    f.write_text(f"autopilot:\n  estimator: {{heading_noise_deg: {value}}}\n")
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "mission", str(f)], capture_output=True, text=True,
                       cwd=ROOT, timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert "autopilot.estimator.heading_noise_deg" in r.stderr and "expected" in r.stderr


@pytest.mark.parametrize("value", ["-0.3", "nan", "1e9"])
def test_a_bad_noise_figure_in_a_parameter_file_is_one_line_and_the_stored_file_stays(tmp_path, value):
    store = tmp_path / "auvemu.parm"
    store.write_text("EST_HDG_NOISE 0.5\n")
    bad = tmp_path / "bad.parm"
    bad.write_text(f"EST_RATE_NOISE {value}\n")
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "params", "import", str(bad), "--params", str(store)],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "EST_RATE_NOISE" in r.stderr
    assert f"{bad}:1" in r.stderr
    assert store.read_text() == "EST_HDG_NOISE 0.5\n"


def test_an_old_parameter_file_with_est_gain_loads_and_says_once_it_does_nothing(tmp_path):
    store = tmp_path / "old.parm"
    store.write_text("EST_GAIN 0.03\nHSM_BETA 1.2\n")
    with Emulator(mavlink=["tcpin:127.0.0.1:0"], params_file=store) as emu:
        emu.step(5.0)
        assert emu.params["EST_GAIN"] == pytest.approx(0.03) and emu.params["HSM_BETA"] == pytest.approx(1.2)
        notes = [e.text for e in emu.firmware.events if "EST_GAIN" in e.text]
        assert len(notes) == 1 and "no effect with EST_TYPE kalman" in notes[0]
        assert isinstance(emu.firmware.estimator, KalmanEstimator)


def test_est_type_blend_selects_0_1s_estimator_at_the_next_tick(vehicle):
    c = vehicle
    c.mark()
    c.mav.param_set_send(1, 1, b"EST_TYPE", struct_int(0), M.MAV_PARAM_TYPE_INT32)
    c.step(0.2)
    assert isinstance(c.emu.firmware.estimator, BlendEstimator)
    assert c.emu.firmware.status.est.valid  # it started again from the next solution


def struct_int(x: int) -> float:
    import struct

    return struct.unpack("<f", struct.pack("<i", x))[0]


def test_a_filter_reset_is_said_once_and_the_rudder_stays_finite(vehicle):
    c = vehicle
    fw = c.emu.firmware
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, int(ModeId.GUIDED)).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    c.command(M.MAV_CMD_CONDITION_YAW, 30, 0, 0, 0)
    c.step(5.0)
    c.mark()
    fw.estimator.poison()  # a numerical failure inside the filter
    rudders = []
    for _ in range(100):
        c.step(0.02)
        rudders.append(fw.status.rudder_cmd_rad)
    assert all(math.isfinite(r) for r in rudders)
    resets = [e for e in fw.events if e.text.startswith("Navigation filter reset")]
    assert len(resets) == 1 and "covariance is not finite" in resets[0].text
    assert sum("Navigation filter reset" in t for t in c.texts()) == 1
    assert fw.status.est.valid and fw.armed
    c.step(30.0)
    assert c.heading_deg() == pytest.approx(30.0, abs=1.0)  # and it flies on


def test_speed_scheduling_retunes_the_filter():
    from bridge.harness.runner import run_mission

    run = run_mission(config.load(mission=ROOT / "config" / "missions" / "heading_steps.yaml"))
    fw = run.sim.firmware
    assert fw.speed_ratio < 0.95  # the mission slowed to 1.4 m/s
    assert fw.estimator.model.a22 == pytest.approx(-0.569 * fw.speed_ratio, rel=1e-9)


def test_speed_scheduling_lands_on_its_grid_so_a_speed_met_again_reuses_its_design():
    """The design model is scheduled on a grid of SCHEDULE_STEP about DM_SPEED: a speed met again
    gives the same model and the cached filter design. With the measured speed itself every retune
    was a new model, a new design cache entry and a new Riccati solution (a soak's memory grew for
    hours, until the cache's 128 entries were full)."""
    from autopilot.navfilter import filter_design
    from autopilot.firmware import Firmware
    from bridge.harness.runner import run_mission

    seen = []
    real = Firmware._schedule

    def spy(self, est):
        real(self, est)
        seen.append(self.speed_ratio)

    filter_design.cache_clear()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Firmware, "_schedule", spy)
        run_mission(config.load(mission=ROOT / "config" / "missions" / "heading_steps.yaml"))
    ratios = set(seen)
    step = Firmware.SCHEDULE_STEP
    assert len(ratios) > 2  # the mission's speeds moved the model
    assert all(r in (0.3, 1.7) or abs((r - 1.0) / step - round((r - 1.0) / step)) < 1e-6 for r in ratios), ratios
    # one design per grid point the run visited, however often it went back to one, and the two the
    # start-up's checks make (measured: 12 grid points, 14 designs, 6 reused)
    info = filter_design.cache_info()
    assert info.currsize == len(ratios) + 2 and info.hits > 0


def test_paramfile_round_trip_keeps_the_filter_figures(tmp_path):
    f = tmp_path / "x.parm"
    f.write_text(paramfile.render({"EST_HDG_NOISE": 0.45, "EST_TYPE": 1}))
    assert paramfile.read(f) == {"EST_HDG_NOISE": 0.45, "EST_TYPE": 1}
