"""Mode changes in the firmware: what a heading-holding mode holds when it takes over from MANUAL."""

from __future__ import annotations

import math

import pytest

from autopilot.geo import wrap_pi
from autopilot.modes import ModeId
from bridge.api import Emulator


@pytest.fixture
def emu():
    with Emulator(mavlink=[], params_file=None) as e:
        e.step(0.1)
        yield e


def turned_in_manual(emu, stale_deg: float) -> float:
    """A heading setpoint of `stale_deg` from GUIDED, then 4 s of full right stick in MANUAL; the
    stick is still fresh (within MAN_TIMEOUT) when this returns the heading reached [rad]."""
    fw = emu.firmware
    assert fw.set_mode(ModeId.GUIDED, emu.now_s) is None
    emu.step(0.02)
    assert fw.set_heading(math.radians(stale_deg)) is None
    assert fw.set_mode(ModeId.MANUAL, emu.now_s) is None
    assert fw.arm(emu.now_s) is None
    for _ in range(40):
        fw.manual_input(1.0, emu.now_s)
        emu.step(0.1)
    fw.manual_input(1.0, emu.now_s)
    psi = fw.status.est.psi
    assert abs(math.degrees(wrap_pi(psi - math.radians(stale_deg)))) > 20  # far from the stale setpoint
    return psi


@pytest.mark.parametrize("mode", [ModeId.HEADING_HOLD, ModeId.GUIDED])
def test_a_heading_mode_after_manual_holds_the_heading_it_has_not_the_old_setpoint(emu, mode):
    fw = emu.firmware
    psi = turned_in_manual(emu, stale_deg=-60.0)
    assert fw.set_mode(mode, emu.now_s) is None
    emu.step(0.02)
    assert fw.mode == mode
    assert math.degrees(wrap_pi(fw.setpoint_rad - psi)) == pytest.approx(0.0, abs=0.5)
    # the stick from MANUAL (younger than MAN_TIMEOUT) does not turn the held heading
    held = fw.setpoint_rad
    emu.step(0.5)
    assert fw.status.setpoint_rad == pytest.approx(held, abs=1e-12)


def test_the_stick_in_heading_hold_after_manual_still_turns_the_heading(emu):
    fw = emu.firmware
    turned_in_manual(emu, stale_deg=-60.0)
    assert fw.set_mode(ModeId.HEADING_HOLD, emu.now_s) is None
    emu.step(0.02)
    start = fw.setpoint_rad
    for _ in range(10):  # 1 s of new full right stick: MAN_YAW_RATE
        fw.manual_input(1.0, emu.now_s)
        emu.step(0.1)
    turned = math.degrees(wrap_pi(fw.setpoint_rad - start))
    assert turned == pytest.approx(fw.params["MAN_YAW_RATE"], rel=0.05)


def test_heading_hold_after_guided_keeps_the_guided_setpoint(emu):
    fw = emu.firmware
    assert fw.set_mode(ModeId.GUIDED, emu.now_s) is None
    emu.step(0.02)
    assert fw.set_heading(math.radians(40.0)) is None
    emu.step(0.1)
    assert fw.set_mode(ModeId.HEADING_HOLD, emu.now_s) is None
    emu.step(0.02)
    assert math.degrees(fw.setpoint_rad) == pytest.approx(40.0)


def test_a_mode_takes_effect_when_accepted(emu):
    fw = emu.firmware
    assert fw.set_mode(ModeId.GUIDED, emu.now_s) is None
    assert fw.mode == ModeId.GUIDED  # no tick needed: a setpoint can follow at once
    assert fw.set_heading(math.radians(25.0)) is None
    assert fw.set_mode(ModeId.AUTO, emu.now_s) == "no mission loaded"
    assert fw.mode == ModeId.GUIDED


def test_the_intended_mode_during_a_ground_station_failsafe_is_the_one_it_returns_to(emu):
    """HEADING_HOLD is 0: it must count as a mode, not as none."""
    fw = emu.firmware
    assert fw.set_mode(ModeId.GUIDED, emu.now_s) is None and fw.arm(emu.now_s) is None
    assert fw.intended_mode == ModeId.GUIDED
    fw.gcs_heartbeat(emu.now_s)
    emu.step(fw.params["FS_GCS_TIMEOUT"] + 0.5)
    assert fw.mode == ModeId.FAILSAFE and fw.intended_mode == ModeId.GUIDED
    assert fw.set_mode(ModeId.HEADING_HOLD, emu.now_s) is None
    assert fw.mode == ModeId.FAILSAFE and fw.intended_mode == ModeId.HEADING_HOLD
    fw.gcs_heartbeat(emu.now_s)
    emu.step(0.1)
    assert fw.mode == fw.intended_mode == ModeId.HEADING_HOLD


def test_a_guided_turn_the_long_way_is_logged_as_that_turn():
    """CONDITION_YAW clockwise to 350° from 0° (Firmware.set_heading direction 1): the status
    says the direction while that setpoint stands, and the log's setpoint is +350° throughout the
    turn, not −10° jumping to 350° when the heading passes 170°; the next setpoint, the shorter
    way, is logged within 180° of the heading again."""
    with Emulator(mavlink=[], params_file=None, keep_log=True, overrides={"initial.surge_mps": 1.8}) as emu:
        fw = emu.firmware
        emu.step(0.1)
        assert fw.set_mode(ModeId.GUIDED, emu.now_s) is None and fw.arm(emu.now_s) is None
        assert fw.set_heading(math.radians(350.0), direction=1) is None
        emu.step(100.0)
        assert fw.status.setpoint_direction == 1
        cols = emu.sim.recorder.columns()
        turning = cols["t_s"] > 0.1
        assert set(cols["setpoint_deg"][turning]) == {350.0}
        assert cols["heading_deg"][-1] == pytest.approx(350.0, abs=1.0)  # turned clockwise all the way
        assert fw.set_heading(math.radians(340.0)) is None
        emu.step(1.0)
        assert fw.status.setpoint_direction == 0
        assert emu.sim.recorder.columns()["setpoint_deg"][-1] == pytest.approx(340.0)
