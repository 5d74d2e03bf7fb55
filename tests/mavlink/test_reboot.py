"""MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: the autopilot restarts in place, answered as ArduPilot's
GCS_MAVLINK::handle_preflight_reboot answers it. In lockstep, through a pymavlink ground station
that stays connected across the reboot."""

from __future__ import annotations

import pytest

from bridge.harness.emulator import BOOT_TIME_S, Emulator
from bridge.harness.fixtures import MavClient
from bridge.files import params as paramfile
from bridge.mavlink.dialect import mavlink as M


@pytest.fixture
def vehicle(tmp_path):
    with Emulator(mavlink=["tcpin:127.0.0.1:0"], params_file=tmp_path / "v.parm", log_dir=tmp_path / "logs",
                  mission_file=tmp_path / "m.plan") as emu:
        emu.step(0.5)
        c = MavClient(emu)
        c.wait("HEARTBEAT")
        yield emu, c, tmp_path
        c.close()


def test_a_reboot_is_acked_then_the_vehicle_goes_silent_and_comes_back_with_what_it_stored(vehicle):
    """Ground stations send it after changing a parameter that takes effect at the next start:
    after the reboot the loop runs at the new LOOP_RATE_HZ, the other values are kept, time since
    boot starts again, the vehicle is where it was in the water, the client is still connected,
    and the run before the reboot is a closed log."""
    emu, c, tmp = vehicle
    c.mav.param_set_send(1, 1, b"LOOP_RATE_HZ", 40.0, M.MAV_PARAM_TYPE_REAL32)
    c.mav.param_set_send(1, 1, b"FS_MISSED", 7.0, M.MAV_PARAM_TYPE_REAL32)
    c.step(0.5)
    assert emu.sim.rate_hz == 50 and emu.params["LOOP_RATE_HZ"] == 40  # stored, not in effect yet
    before = emu.plant_state
    booted_ms = emu.time_boot_ms
    c.mark()
    c.mav.command_long_send(1, 1, M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0, 1, 0, 0, 0, 0, 0, 0)
    c.step(BOOT_TIME_S + 3.0)
    got = c.messages()
    kinds = [m.get_type() for m in got]
    ack = got[kinds.index("COMMAND_ACK")]
    assert (ack.command, ack.result) == (M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, M.MAV_RESULT_ACCEPTED)
    assert emu.reboots == 1
    after_ack = got[kinds.index("COMMAND_ACK") + 1:]
    back = next(i for i, m in enumerate(after_ack) if m.get_type() == "HEARTBEAT")
    stamped = [getattr(m, "time_boot_ms", None) for m in after_ack]
    # the rest of the tick the ACK went in (the old boot's), then nothing until the new boot's heartbeat
    assert all(t < booted_ms + 100 for t in stamped[:back] if t is not None)
    assert all(t >= BOOT_TIME_S * 1000 for t in stamped[back:] if t is not None)
    assert sum(m.get_type() == "HEARTBEAT" for m in after_ack) == 3  # at 5, 6 and 7 s of the new boot
    texts = [m.text for m in c.messages("STATUSTEXT")]
    assert texts[0] == "Rebooting" and "Rebooted; loop at 40 Hz" in texts
    assert emu.sim.rate_hz == 40 and emu.params["FS_MISSED"] == 7 and not emu.firmware.armed
    assert paramfile.read(tmp / "v.parm")["LOOP_RATE_HZ"] == 40
    assert abs(emu.plant_state.north_m - before.north_m) < 2.0 * (BOOT_TIME_S + 3.5)  # moved on, not reset
    assert (tmp / "logs" / "run-0001" / "mavlink.tlog").stat().st_size > 0  # the boot before, a closed run
    c.mark()
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED  # it flies again


@pytest.mark.parametrize("param1, result", [
    (0.0, M.MAV_RESULT_UNSUPPORTED),  # do nothing
    (2.0, M.MAV_RESULT_UNSUPPORTED),  # shut down
    (3.0, M.MAV_RESULT_UNSUPPORTED),  # stay in the bootloader: there is none
    (float("nan"), M.MAV_RESULT_UNSUPPORTED),
])
def test_other_requests_are_answered_as_ardupilot_answers_them(vehicle, param1, result):
    emu, c, tmp = vehicle
    assert c.command(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, param1).result == result
    c.step(1.0)
    assert emu.reboots == 0


def test_an_armed_vehicle_refuses_to_reboot(vehicle):
    emu, c, tmp = vehicle
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    c.mark()
    assert c.command(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1).result == M.MAV_RESULT_FAILED
    c.step(1.0)
    assert emu.reboots == 0 and emu.firmware.armed
    assert any("refused while armed" in m.text for m in c.messages("STATUSTEXT"))


def test_a_vehicle_of_a_fleet_reboots_only_with_its_fleet():
    from bridge.harness.fleet import Fleet

    with Fleet(vehicles=1, base_port=0, ground_station=[]) as fleet:
        emu = fleet.vehicles[0]
        fleet.step(0.5)
        assert emu.vehicle.reboot is None
        c = MavClient(emu, heartbeat=False)
        since = len(c.received)
        c.mav.command_long_send(1, 1, M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0, 1, 0, 0, 0, 0, 0, 0)
        for _ in range(20):
            fleet.step(0.05)
            c.poll()
        (ack,) = [m for m in c.received[since:] if m.get_type() == "COMMAND_ACK"]
        assert ack.result == M.MAV_RESULT_DENIED
        c.close()


def test_a_reboot_reads_the_mission_files_explicit_values_over_the_stored_ones_again(tmp_path, capsys):
    """A reboot reads the run's files again as the start did: the mission file's explicit
    autopilot: value still wins over the stored one (the warning says so again), a stored value
    the mission does not set is in effect, and the stored file is left as it was."""
    store = tmp_path / "v.parm"
    store.write_text("CTL_TYPE 1\nHSM_BETA 2\n")
    mission = tmp_path / "m.yaml"
    mission.write_text("autopilot: {controller: hosmc}\nitems:\n  - heading: {heading_deg: 10, hold_s: 5}\n")
    with Emulator(mission=mission, mavlink=["tcpin:127.0.0.1:0"], params_file=store,
                  mission_file=tmp_path / "m.plan") as emu:
        assert (emu.params["CTL_TYPE"], emu.params["HSM_BETA"], emu.overruled) == (2, 2.0, {"CTL_TYPE": 1})
        emu.step(0.5)
        c = MavClient(emu)
        c.wait("HEARTBEAT")
        capsys.readouterr()
        assert c.command(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1).result == M.MAV_RESULT_ACCEPTED
        c.step(BOOT_TIME_S + 1.0)
        assert emu.reboots == 1
        assert (emu.params["CTL_TYPE"], emu.params["HSM_BETA"], emu.overruled) == (2, 2.0, {"CTL_TYPE": 1})
        warning = f"auvemu: warning: {store}: CTL_TYPE hosmc_paper is not used: {mission}: autopilot: sets hosmc"
        assert warning in capsys.readouterr().err.splitlines()
        c.close()
    assert store.read_text() == "CTL_TYPE 1\nHSM_BETA 2\n"
