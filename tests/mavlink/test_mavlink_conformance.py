"""A pymavlink conformance suite for every microservice the vehicle offers, refusals and
retransmissions included (MAVLink developer guide, and the traps that break real ground stations:
pymavlink's 255/0 source IDs, a wrong param_count, a missing final MISSION_ACK, a COMMAND_ACK to the
wrong target, REQUEST_MESSAGE unanswered, a failsafe that counts only sysid 255's heartbeats).

The vehicle here has the paper's ideal navigation sensor, so that what the protocol carries can be
compared with the plant's truth to a hundredth of a degree; `test_telemetry_reports_the_estimate_
with_realistic_sensors` checks the vehicle's realistic default, where telemetry is the estimate."""

from __future__ import annotations

import math
import struct

import pytest

from autopilot.modes import ModeId
from bridge.api import Emulator
from bridge.mavlink.dialect import mavlink as M
from bridge.harness.fixtures import MavClient
from conftest import IDEAL_NAV, UNDER_WAY


@pytest.fixture
def auvemu_vehicle(tmp_path):
    """The plugin's vehicle (bridge.harness.fixtures), with ideal navigation."""
    with Emulator(mavlink=["tcpin:127.0.0.1:0"], params_file=tmp_path / "auvemu.parm",
                  overrides={**UNDER_WAY, **{f"sensors.nav.{k}": v for k, v in IDEAL_NAV.items()}}) as emu:
        emu.step(0.1)  # hear the bus nodes
        yield emu


def f2i(x: float) -> int:
    return struct.unpack("<i", struct.pack("<f", x))[0]


def i2f(x: int) -> float:
    return struct.unpack("<f", struct.pack("<i", x))[0]


def guided_armed(c: MavClient) -> None:
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, int(ModeId.GUIDED)).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    c.step(0.1)


def statustexts(c: MavClient) -> list[str]:
    return c.texts()


# ---- identity and heartbeat -------------------------------------------------------------------

def test_heartbeat_identity_and_rate(mav_client):
    c = mav_client
    c.mark()
    c.step(5.0)
    hbs = [m for m in c.messages("HEARTBEAT")]
    assert len(hbs) == 5
    hb = hbs[-1]
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_SUBMARINE, M.MAV_AUTOPILOT_GENERIC)
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == M.MAV_STATE_STANDBY and hb.custom_mode == ModeId.HEADING_HOLD
    assert hb.get_msgbuf()[0] == 0xFD  # MAVLink 2


def test_heartbeat_follows_the_state(mav_client):
    c = mav_client
    guided_armed(c)
    c.mark()
    hb = c.wait("HEARTBEAT")
    assert hb.custom_mode == ModeId.GUIDED
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and hb.base_mode & M.MAV_MODE_FLAG_GUIDED_ENABLED
    assert hb.system_status == M.MAV_STATE_ACTIVE


def test_time_fields_follow_simulated_time(mav_client):
    c = mav_client
    c.step(7.0)
    c.mark()
    att = c.wait("ATTITUDE")
    att_now_ms = c.emu.time_boot_ms  # when it arrived (the streams go out in different ticks)
    st = c.wait("SYSTEM_TIME")
    now_ms = c.emu.time_boot_ms
    assert abs(att.time_boot_ms - att_now_ms) <= 100 and abs(st.time_boot_ms - now_ms) <= 1000
    assert st.time_unix_usec == pytest.approx((c.emu.sim.scheduler.boot_unix_s + st.time_boot_ms / 1000) * 1e6,
                                              abs=2e3)


# ---- parameters ----------------------------------------------------------------------------------

def test_param_list_is_complete_with_exact_count_and_stable_indices(mav_client):
    c = mav_client
    c.mark()
    c.mav.param_request_list_send(1, 1)
    c.step(1.0)
    values = c.messages("PARAM_VALUE")
    n = len(c.emu.params)
    assert len(values) == n
    assert {v.param_count for v in values} == {n}
    assert sorted(v.param_index for v in values) == list(range(n))
    by_name = {v.param_id: v for v in values}
    assert by_name["HSM_BETA"].param_type == M.MAV_PARAM_TYPE_REAL32
    assert by_name["HSM_BETA"].param_value == pytest.approx(1.0)
    assert by_name["LOOP_RATE_HZ"].param_type == M.MAV_PARAM_TYPE_INT32
    assert f2i(by_name["LOOP_RATE_HZ"].param_value) == 50  # byte-wise encoding


def test_param_read_by_name_and_by_index(mav_client):
    c = mav_client
    c.mark()
    c.mav.param_request_read_send(1, 1, b"CTL_TYPE", -1)
    v = c.wait("PARAM_VALUE")
    assert v.param_id == "CTL_TYPE" and f2i(v.param_value) == 2
    idx = v.param_index
    c.mark()
    c.mav.param_request_read_send(1, 1, b"", idx)
    assert c.wait("PARAM_VALUE").param_id == "CTL_TYPE"


def test_param_set_takes_effect_without_a_rudder_jump_and_persists(tmp_path):
    store = tmp_path / "p.parm"
    with Emulator(mavlink=["tcpin:127.0.0.1:0"], params_file=store) as emu:
        emu.step(0.1)
        c = MavClient(emu)
        guided_armed(c)
        c.command(M.MAV_CMD_CONDITION_YAW, 20, 0, 0, 0)
        c.step(3.0)
        before = emu.firmware.status.rudder_cmd_rad
        c.mark()
        c.mav.param_set_send(1, 1, b"HSM_K_SW", 0.5, M.MAV_PARAM_TYPE_REAL32)
        v = c.wait("PARAM_VALUE", lambda m: m.param_id == "HSM_K_SW")
        assert v.param_value == pytest.approx(0.5)
        assert emu.params["HSM_K_SW"] == 0.5
        after = emu.firmware.status.rudder_cmd_rad
        assert abs(after - before) < math.radians(0.5)  # the next tick, continuous
        c.close()
    assert "HSM_K_SW" in store.read_text()
    with Emulator(mavlink=["tcpin:127.0.0.1:0"], params_file=store) as emu:
        assert emu.params["HSM_K_SW"] == 0.5  # survived the restart


@pytest.mark.parametrize("name, value, ptype, why", [
    (b"HSM_BETA", 500.0, M.MAV_PARAM_TYPE_REAL32, "out of range"),
    (b"HSM_BETA", float("nan"), M.MAV_PARAM_TYPE_REAL32, "not allowed"),
    (b"CTL_TYPE", i2f(7), M.MAV_PARAM_TYPE_INT32, "not allowed"),
    (b"LOOP_RATE_HZ", 55.5, M.MAV_PARAM_TYPE_REAL32, "not allowed"),
    (b"HSM_BETA", i2f(2), M.MAV_PARAM_TYPE_INT32, "REAL32"),
    (b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32, "no such parameter"),
    (b"SYS_PARAM_VER", i2f(9), M.MAV_PARAM_TYPE_INT32, "read-only"),
])
def test_refused_param_set_answers_the_old_value_and_says_why(mav_client, name, value, ptype, why):
    c = mav_client
    old = dict(c.emu.params.items())
    c.mark()
    c.mav.param_set_send(1, 1, name, value, ptype)
    c.step(0.2)
    assert dict(c.emu.params.items()) == old
    texts = " ".join(statustexts(c))
    assert why in texts
    if name != b"NO_SUCH_PARAM":
        (v,) = [m for m in c.messages("PARAM_VALUE") if m.param_id == name.decode()]
        p = c.emu.params.definition(name.decode())
        # an integer parameter written as REAL32 (MAVProxy's way) is answered with the number (C-cast)
        got = f2i(v.param_value) if p.integer and ptype != M.MAV_PARAM_TYPE_REAL32 else v.param_value
        assert got == pytest.approx(old[name.decode()])


def test_a_nan_or_infinite_param_set_is_said_even_right_after_an_out_of_range_one(mav_client):
    """Within one second (the refusal STATUSTEXT's rate limit) of an out-of-range write, NaN, inf
    and -inf to the same parameter: each its own STATUSTEXT naming the parameter, the value and what
    is allowed, the old value kept and answered; a repeat of one of them is still held back."""
    c = mav_client
    old = c.emu.params["HSM_POLE"]
    allowed = "expected a number in [0.01, 10] rad/s"
    sent = [(50.0, f"PARAM_SET HSM_POLE refused: 50.0 is out of range; {allowed}"),
            (math.nan, f"PARAM_SET HSM_POLE refused: nan is not allowed; {allowed}"),
            (math.inf, f"PARAM_SET HSM_POLE refused: inf is not allowed; {allowed}"),
            (-math.inf, f"PARAM_SET HSM_POLE refused: -inf is not allowed; {allowed}"),
            (math.nan, None)]  # a repeat within the second: PARAM_VALUE only
    for value, text in sent:
        c.mark()
        c.mav.param_set_send(1, 1, b"HSM_POLE", value, M.MAV_PARAM_TYPE_REAL32)
        c.step(0.1)
        assert statustexts(c) == ([text] if text else [])
        (v,) = [m for m in c.messages("PARAM_VALUE") if m.param_id == "HSM_POLE"]
        assert v.param_value == pytest.approx(old) and c.emu.params["HSM_POLE"] == old
    c.step(1.0)
    c.mark()
    c.mav.param_set_send(1, 1, b"HSM_POLE", math.nan, M.MAV_PARAM_TYPE_REAL32)
    c.step(0.1)
    assert statustexts(c) == [f"PARAM_SET HSM_POLE refused: nan is not allowed; {allowed} (and 1 more like it)"]


def test_integer_params_set_by_value_or_bytewise(mav_client):
    """MAVSDK and QGC send INT32 byte-wise; MAVProxy sends REAL32 with the number."""
    c = mav_client
    c.mav.param_set_send(1, 1, b"FS_MISSED", i2f(5), M.MAV_PARAM_TYPE_INT32)
    c.step(0.1)
    assert c.emu.params["FS_MISSED"] == 5
    c.mav.param_set_send(1, 1, b"FS_MISSED", 4.0, M.MAV_PARAM_TYPE_REAL32)
    c.step(0.1)
    assert c.emu.params["FS_MISSED"] == 4


# ---- commands ------------------------------------------------------------------------------------

def test_command_ack_goes_to_the_sender_from_the_vehicle(mav_client):
    ack = mav_client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert (ack.target_system, ack.target_component) == (255, 190)
    assert (ack.get_srcSystem(), ack.get_srcComponent()) == (1, 1)


def test_command_int_is_answered_too(mav_client):
    c = mav_client
    c.mark()
    c.mav.command_int_send(1, 1, 0, M.MAV_CMD_DO_SET_MODE, 0, 0, 1, int(ModeId.GUIDED), 0, 0, 0, 0, 0)
    ack = c.wait("COMMAND_ACK")
    assert ack.command == M.MAV_CMD_DO_SET_MODE and ack.result == M.MAV_RESULT_ACCEPTED


def test_unknown_command_is_unsupported(mav_client):
    assert mav_client.command(31999).result == M.MAV_RESULT_UNSUPPORTED


def test_a_retransmission_is_answered_again_but_not_acted_on_twice(mav_client):
    c = mav_client
    guided_armed(c)
    est = c.emu.firmware.status.est
    first = c.command(M.MAV_CMD_CONDITION_YAW, 30, 0, 1, 1)  # 30° clockwise, relative
    again = c.command(M.MAV_CMD_CONDITION_YAW, 30, 0, 1, 1, confirmation=1)
    assert first.result == again.result == M.MAV_RESULT_ACCEPTED
    assert math.degrees(c.emu.firmware.setpoint_rad) == pytest.approx(math.degrees(est.psi) + 30, abs=0.5)


def test_a_command_repeated_after_another_one_is_acted_on_again(mav_client):
    """Regression: arm, disarm, arm (confirmation 1) was taken for a retransmission of the first arm:
    ACCEPTED, and the vehicle stayed disarmed. Only a repeat of the latest command is one."""
    c = mav_client
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_ACCEPTED
    assert not c.emu.firmware.armed
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, confirmation=1).result == M.MAV_RESULT_ACCEPTED
    assert c.emu.firmware.armed


def test_a_retransmission_counts_only_within_its_time_window_and_from_its_sender(mav_client):
    c = mav_client
    guided_armed(c)
    psi = math.degrees(c.emu.firmware.setpoint_rad)  # a relative turn adds to the setpoint
    assert c.command(M.MAV_CMD_CONDITION_YAW, 10, 0, 1, 1).result == M.MAV_RESULT_ACCEPTED
    c.step(4.0)  # longer than any client waits for an ACK: a new request, not a retransmission
    assert c.command(M.MAV_CMD_CONDITION_YAW, 10, 0, 1, 1, confirmation=1).result == M.MAV_RESULT_ACCEPTED
    assert math.degrees(c.emu.firmware.setpoint_rad) == pytest.approx(psi + 20, abs=0.5)
    other = MavClient(c.emu, sysid=250)
    try:  # the same command from someone else is theirs: acted on
        assert other.command(M.MAV_CMD_CONDITION_YAW, 10, 0, 1, 1, confirmation=2).result == M.MAV_RESULT_ACCEPTED
        assert math.degrees(c.emu.firmware.setpoint_rad) == pytest.approx(psi + 30, abs=0.5)
        # the first sender's retransmission within the window is still answered, not acted on
        assert c.command(M.MAV_CMD_CONDITION_YAW, 10, 0, 1, 1, confirmation=2).result == M.MAV_RESULT_ACCEPTED
        assert math.degrees(c.emu.firmware.setpoint_rad) == pytest.approx(psi + 30, abs=0.5)
    finally:
        other.close()


def test_a_retransmission_after_other_commands_is_still_not_acted_on_twice(mav_client):
    """Regression: only a sender's latest command was remembered, so QGC's retransmission of a
    relative turn after another command in flight turned the vehicle a second time."""
    c = mav_client
    guided_armed(c)
    psi = math.degrees(c.emu.firmware.setpoint_rad)
    assert c.command(M.MAV_CMD_CONDITION_YAW, 10, 0, 1, 1).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_CONDITION_YAW, 10, 0, 1, 1, confirmation=1).result == M.MAV_RESULT_ACCEPTED
    assert math.degrees(c.emu.firmware.setpoint_rad) == pytest.approx(psi + 10, abs=0.5)
    # two commands in flight, both retransmitted, interleaved: each acted on once
    assert c.command(M.MAV_CMD_CONDITION_YAW, 5, 0, 1, 1).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_DO_CHANGE_SPEED, 0, 1.2).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_CONDITION_YAW, 5, 0, 1, 1, confirmation=1).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_DO_CHANGE_SPEED, 0, 1.2, confirmation=1).result == M.MAV_RESULT_ACCEPTED
    assert math.degrees(c.emu.firmware.setpoint_rad) == pytest.approx(psi + 15, abs=0.5)
    # a different turn is a new command, and so is the first one repeated after it
    assert c.command(M.MAV_CMD_CONDITION_YAW, 5, 0, -1, 1, confirmation=2).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_CONDITION_YAW, 5, 0, 1, 1, confirmation=3).result == M.MAV_RESULT_ACCEPTED
    assert math.degrees(c.emu.firmware.setpoint_rad) == pytest.approx(psi + 15, abs=0.5)


def test_the_retransmission_table_is_bounded(mav_client):
    c = mav_client
    commands = c.emu.vehicle.commands
    for i in range(commands.HISTORY + 40):  # as many command IDs as a fuzzer likes: UNSUPPORTED each
        c.mav.command_long_send(1, 1, 40000 + i, 0, 0, 0, 0, 0, 0, 0, 0)
    c.mark()
    c.step(0.2)
    assert len(commands._latest) == commands.HISTORY
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED  # still answered


def test_mode_arm_and_yaw_back_to_back_in_one_tick(mav_client):
    """A pymavlink script in real time (as the README's was): DO_SET_MODE GUIDED, ARM and CONDITION_YAW sent
    together reach the vehicle in one tick; the mode counts from its ACK, so the yaw is taken."""
    c = mav_client
    since, ticks = len(c.received), c.emu.firmware.status.ticks
    c.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, int(ModeId.GUIDED), 0, 0, 0, 0, 0)
    c.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    c.mav.command_long_send(1, 1, M.MAV_CMD_CONDITION_YAW, 0, 90, 0, 0, 0, 0, 0, 0)

    def acks():
        return [m for m in c.received[since:] if m.get_type() == "COMMAND_ACK"]

    assert c.emu.step_until(lambda: len(acks()) == 3, 1.0, c.poll)
    assert c.emu.firmware.status.ticks == ticks + 1  # all three in the same tick
    assert [(a.command, a.result) for a in acks()] == [
        (M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_ACCEPTED), (M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_RESULT_ACCEPTED),
        (M.MAV_CMD_CONDITION_YAW, M.MAV_RESULT_ACCEPTED)]
    fw = c.emu.firmware
    assert fw.mode == ModeId.GUIDED and fw.armed
    assert math.degrees(fw.setpoint_rad) == pytest.approx(90.0)


def test_bad_parameters_are_denied_with_a_statustext(mav_client):
    c = mav_client
    guided_armed(c)
    ack = c.command(M.MAV_CMD_CONDITION_YAW, 400, 0, 0, 0)
    assert ack.result == M.MAV_RESULT_DENIED
    c.step(0.1)
    assert any("angle" in t for t in statustexts(c))
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 77).result == M.MAV_RESULT_DENIED
    assert c.command(M.MAV_CMD_DO_CHANGE_SPEED, 0, 9.0).result == M.MAV_RESULT_DENIED
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.5).result == M.MAV_RESULT_DENIED


def test_arming_and_disarming(mav_client):
    c = mav_client
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    c.step(0.5)
    assert c.emu.firmware.armed and c.emu.sim.board.esc.command_radps > 0
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_ACCEPTED
    c.step(0.5)
    assert not c.emu.firmware.armed
    assert c.emu.sim.board.esc.command_radps == 0.0 and c.emu.firmware.status.rudder_cmd_rad == 0.0


def test_arming_is_refused_while_a_node_is_missing(mav_client):
    c = mav_client
    c.emu.sim.board.servo.silent = True
    c.step(0.5)
    c.mark()
    ack = c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == M.MAV_RESULT_DENIED
    c.step(0.1)
    assert any("Arming refused" in t and "rudder node 20" in t for t in statustexts(c))


def test_modes_by_custom_and_standard_mode(mav_client):
    c = mav_client
    for mode in (ModeId.MANUAL, ModeId.HEADING_HOLD, ModeId.GUIDED):
        assert c.command(M.MAV_CMD_DO_SET_MODE, 1, int(mode)).result == M.MAV_RESULT_ACCEPTED
        c.step(0.05)
        assert c.emu.firmware.mode == mode
    # no mission loaded: AUTO is refused, and says so
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, int(ModeId.AUTO)).result == M.MAV_RESULT_DENIED
    assert c.command(M.MAV_CMD_DO_SET_STANDARD_MODE, M.MAV_STANDARD_MODE_ORBIT).result == M.MAV_RESULT_FAILED
    # FAILSAFE is entered by the vehicle, not chosen
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, int(ModeId.FAILSAFE)).result == M.MAV_RESULT_DENIED
    # MAVSDK's PX4-style DO_SET_MODE carries the armed bit in param1: it must not arm
    c.command(M.MAV_CMD_DO_SET_MODE, 1 | 128, int(ModeId.GUIDED))
    assert not c.emu.firmware.armed


def test_available_modes_all_at_once_and_one_at_a_time(mav_client):
    c = mav_client
    c.mark()
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES, 0).result == M.MAV_RESULT_ACCEPTED
    c.step(0.05)
    modes = c.messages("AVAILABLE_MODES")
    assert [m.mode_index for m in modes] == list(range(1, len(modes) + 1))
    # a standard mode carries no name (common.xml: "Should be omitted for standard modes")
    assert {(m.custom_mode, m.standard_mode, m.mode_name) for m in modes} == {
        (0, 0, "HEADING_HOLD"), (3, M.MAV_STANDARD_MODE_MISSION, ""), (4, 0, "GUIDED"), (9, 0, "FAILSAFE"),
        (19, 0, "MANUAL")}  # FAILSAFE holds the heading: no standard mode (SAFE_RECOVERY is a return)
    assert all(m.number_modes == len(modes) for m in modes)
    fs = next(m for m in modes if m.mode_name == "FAILSAFE")
    assert fs.properties & M.MAV_MODE_PROPERTY_NOT_USER_SELECTABLE
    c.mark()
    c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES, 2)
    c.step(0.05)
    assert [m.mode_index for m in c.messages("AVAILABLE_MODES")] == [2]


def test_current_mode_on_change(mav_client):
    c = mav_client
    c.mark()
    c.command(M.MAV_CMD_DO_SET_MODE, 1, int(ModeId.MANUAL))
    m = c.wait("CURRENT_MODE", lambda m: m.custom_mode == ModeId.MANUAL, timeout_s=0.5)
    assert m is not None


@pytest.mark.parametrize("msg_id", [M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, M.MAVLINK_MSG_ID_HOME_POSITION,
                                    M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_CURRENT_MODE])
def test_request_message(mav_client, msg_id):
    c = mav_client
    c.mark()
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, msg_id).result == M.MAV_RESULT_ACCEPTED
    kinds = {M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: "AUTOPILOT_VERSION", M.MAVLINK_MSG_ID_HOME_POSITION: "HOME_POSITION",
             M.MAVLINK_MSG_ID_SYS_STATUS: "SYS_STATUS", M.MAVLINK_MSG_ID_CURRENT_MODE: "CURRENT_MODE"}
    assert c.wait(kinds[msg_id], timeout_s=0.1) is not None


def test_autopilot_version_capabilities(mav_client):
    c = mav_client
    c.mark()
    c.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    av = c.wait("AUTOPILOT_VERSION")
    for bit in ("MISSION_INT", "PARAM_FLOAT", "MAVLINK2", "COMMAND_INT", "SET_ATTITUDE_TARGET",
                "PARAM_ENCODE_BYTEWISE", "FTP"):  # FTP: the read-only tree of bridge/mavlink/ftp.py
        assert av.capabilities & getattr(M, f"MAV_PROTOCOL_CAPABILITY_{bit}"), bit


def test_unsupported_requests(mav_client):
    assert mav_client.command(M.MAV_CMD_REQUEST_MESSAGE, 31000).result == M.MAV_RESULT_UNSUPPORTED
    assert mav_client.command(M.MAV_CMD_REQUEST_MESSAGE, 301).result == M.MAV_RESULT_UNSUPPORTED  # AIS_VESSEL


def test_get_home_position_answers_with_home(mav_client):
    c = mav_client
    c.mark()
    c.command(M.MAV_CMD_GET_HOME_POSITION)
    home = c.wait("HOME_POSITION")
    assert home.latitude == round(c.emu.cfg.home_lat_deg * 1e7)


def test_set_message_interval(mav_client):
    c = mav_client
    assert c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD, 100_000).result == M.MAV_RESULT_ACCEPTED
    c.mark()
    c.step(2.0)
    assert len(c.messages("VFR_HUD")) == pytest.approx(20, abs=1)
    assert c.emu.params["SR_VFR_HUD"] == 10.0  # the same rate as a parameter
    c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD, -1)
    c.mark()
    c.step(2.0)
    assert c.messages("VFR_HUD") == []
    c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD, 0)  # back to the default
    assert c.emu.params["SR_VFR_HUD"] == c.emu.params.definition("SR_VFR_HUD").default
    c.mark()
    ack = c.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert c.wait("MESSAGE_INTERVAL").interval_us == 250_000
    assert c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000).result == M.MAV_RESULT_DENIED


def test_stream_rates_follow_their_parameters(mav_client):
    c = mav_client
    c.mav.param_set_send(1, 1, b"SR_ATTITUDE", 2.0, M.MAV_PARAM_TYPE_REAL32)
    c.step(0.1)
    c.mark()
    c.step(5.0)
    assert len(c.messages("ATTITUDE")) == pytest.approx(10, abs=1)


def test_preflight_storage(mav_client, tmp_path):
    c = mav_client
    c.mav.param_set_send(1, 1, b"HSM_BETA", 1.5, M.MAV_PARAM_TYPE_REAL32)
    c.step(0.1)
    assert c.command(M.MAV_CMD_PREFLIGHT_STORAGE, 1).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_PREFLIGHT_STORAGE, 2).result == M.MAV_RESULT_ACCEPTED  # reset to defaults
    assert c.emu.params["HSM_BETA"] == 1.0
    assert c.command(M.MAV_CMD_PREFLIGHT_STORAGE, 7).result == M.MAV_RESULT_DENIED


# ---- heading setpoints, every standard way ---------------------------------------------------------

def turned_to(c: MavClient, deg: float, seconds: float = 30.0) -> float:
    """Heading error after `seconds` (the default plant is the nonlinear NPS AUV II with its
    20°/s, 0.1 s rudder; a 40° turn at the 5°/s reference rate settles within about 20 s)."""
    c.step(seconds)
    return (math.degrees(c.emu.plant_state.psi) - deg + 180) % 360 - 180


def test_condition_yaw_absolute(mav_client):
    guided_armed(mav_client)
    mav_client.command(M.MAV_CMD_CONDITION_YAW, 40, 0, 0, 0)
    assert abs(turned_to(mav_client, 40)) < 0.05


def test_condition_yaw_direction_and_rate(mav_client):
    """From 0°, an absolute 270° clockwise goes the long way round at no more than the rate asked."""
    c = mav_client
    guided_armed(c)
    c.command(M.MAV_CMD_CONDITION_YAW, 270, 3, 1, 0)
    rates = []
    for _ in range(60):
        c.step(1.0)
        rates.append(math.degrees(c.emu.plant_state.r))
    assert min(rates) > -0.3  # never turned counter-clockwise
    assert max(rates) < 3.0 * 1.1
    assert abs(turned_to(c, 270, 60)) < 0.1


def test_set_attitude_target_yaw_from_the_quaternion(mav_client):
    c = mav_client
    guided_armed(c)
    yaw = math.radians(-35)
    c.mav.set_attitude_target_send(0, 1, 1, M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                                   | M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                                   | M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
                                   | M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE,
                                   [math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)], 0, 0, 0, 0)
    assert abs(turned_to(c, -35)) < 0.05


def test_set_position_target_yaw_only(mav_client):
    from bridge.mavlink.setpoints import POS_IGNORE, YAW_RATE_IGNORE

    c = mav_client
    guided_armed(c)
    c.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, POS_IGNORE | YAW_RATE_IGNORE,
                                             0, 0, 0, 0, 0, 0, 0, 0, 0, math.radians(25), 0)
    assert abs(turned_to(c, 25)) < 0.05


def test_set_position_target_yaw_rate_only(mav_client):
    from bridge.mavlink.setpoints import POS_IGNORE, YAW_IGNORE

    c = mav_client
    guided_armed(c)
    for _ in range(50):  # 5 s of 2°/s, sent at 10 Hz
        c.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, POS_IGNORE | YAW_IGNORE,
                                                 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, math.radians(2))
        c.step(0.1)
    assert math.degrees(c.emu.firmware.setpoint_rad) == pytest.approx(10.0, abs=0.3)


def test_position_targets_are_refused(mav_client):
    c = mav_client
    guided_armed(c)
    c.mark()
    c.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0, 10, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    c.step(0.1)
    assert any("only yaw or yaw_rate" in t for t in statustexts(c))


def test_manual_control_in_manual_and_heading_hold(mav_client):
    c = mav_client
    c.command(M.MAV_CMD_DO_SET_MODE, 1, int(ModeId.MANUAL))
    c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    for _ in range(10):
        c.mav.manual_control_send(1, 0, 0, 500, 500, 0)  # half right yaw stick
        c.step(0.1)
    limit = c.emu.params["RUD_LIMIT_DEG"]
    assert math.degrees(c.emu.firmware.status.rudder_cmd_rad) == pytest.approx(-0.5 * limit)
    c.command(M.MAV_CMD_DO_SET_MODE, 1, int(ModeId.HEADING_HOLD))
    c.step(0.1)
    start = c.emu.firmware.setpoint_rad
    for _ in range(20):  # 2 s of full right stick at MAN_YAW_RATE
        c.mav.manual_control_send(1, 0, 0, 500, 1000, 0)
        c.step(0.1)
    turned = math.degrees(c.emu.firmware.setpoint_rad - start)
    assert turned == pytest.approx(2.0 * c.emu.params["MAN_YAW_RATE"], rel=0.1)


def test_setpoints_in_the_wrong_mode_are_refused(mav_client):
    c = mav_client
    c.command(M.MAV_CMD_DO_SET_MODE, 1, int(ModeId.MANUAL))
    ack = c.command(M.MAV_CMD_CONDITION_YAW, 90, 0, 0, 0)
    assert ack.result == M.MAV_RESULT_DENIED
    c.mark()
    c.mav.set_attitude_target_send(0, 1, 1, 7 | 64, [1, 0, 0, 0], 0, 0, 0, 0)
    c.step(0.1)
    assert any("switch to GUIDED" in t for t in statustexts(c))
    c.command(M.MAV_CMD_DO_SET_MODE, 1, int(ModeId.GUIDED))
    c.mark()
    c.mav.manual_control_send(1, 0, 0, 500, 300, 0)
    c.step(0.1)
    assert any("MANUAL_CONTROL refused" in t for t in statustexts(c))


# ---- telemetry ------------------------------------------------------------------------------------

def test_telemetry_matches_the_vehicle(mav_client):
    c = mav_client
    guided_armed(c)
    c.command(M.MAV_CMD_CONDITION_YAW, 60, 0, 0, 0)
    c.step(30.0)
    c.mark()
    gpi = c.wait("GLOBAL_POSITION_INT")
    att = c.wait("ATTITUDE")
    s = c.emu.plant_state
    assert gpi.hdg / 100 == pytest.approx(60.0, abs=0.1)
    assert math.degrees(att.yaw) == pytest.approx(60.0, abs=0.1)
    lat, lon = c.emu.sim.frame.to_geodetic(s.north_m, s.east_m)
    assert gpi.lat / 1e7 == pytest.approx(lat, abs=2e-6) and gpi.lon / 1e7 == pytest.approx(lon, abs=2e-6)
    lpn = c.wait("LOCAL_POSITION_NED")
    assert lpn.x == pytest.approx(s.north_m, abs=0.5) and lpn.y == pytest.approx(s.east_m, abs=0.5)
    vfr = c.wait("VFR_HUD")
    ground = math.hypot(*s.ground_velocity_body(c.emu.sim.board.env))
    assert vfr.heading == 60 and vfr.groundspeed == pytest.approx(ground, abs=0.02)  # slowed by the turn
    names = {m.name for m in c.messages("NAMED_VALUE_FLOAT")}
    assert names >= {"s", "s_c", "rudder_deg", "hdg_err"}
    assert c.wait("SERVO_OUTPUT_RAW").servo1_raw == pytest.approx(1500, abs=30)
    assert c.wait("NAV_CONTROLLER_OUTPUT").nav_bearing == 60


def test_telemetry_reports_the_estimate_with_realistic_sensors(tmp_path):
    """With the vehicle's realistic sensors (its default) the ground station reads the firmware's
    navigation filter, not the sensor: heading, yaw rate and position are the estimate's, which is
    closer to the truth than the raw sensor (0.3° heading noise, 0.5 m fixes)."""
    with Emulator(mavlink=["tcpin:127.0.0.1:0"], params_file=tmp_path / "auvemu.parm") as emu:
        emu.step(0.1)
        c = MavClient(emu)
        try:
            c.wait("HEARTBEAT")
            guided_armed(c)
            c.command(M.MAV_CMD_CONDITION_YAW, 60, 0, 0, 0)
            c.step(60.0)
            errors = []
            for _ in range(20):
                c.mark()
                gpi = c.wait("GLOBAL_POSITION_INT")
                est = emu.firmware.status.est
                assert gpi.hdg / 100 == pytest.approx(math.degrees(est.psi) % 360, abs=0.01)
                errors.append((math.degrees(emu.plant_state.psi) - gpi.hdg / 100 + 180) % 360 - 180)
                c.step(0.2)
            assert max(abs(e) for e in errors) < 0.15  # the estimate; the sensor's own noise is 0.3° (1σ)
        finally:
            c.close()


def test_servo_output_raw_scales_by_the_full_scale_in_effect_not_the_pending_one(mav_client):
    """Regression: SERVO_OUTPUT_RAW divided by a RUD_SCALE_DEG written for the next start, while
    the servo still reads the firmware's ±1 with the full scale it started with."""
    c = mav_client
    c.mav.param_set_send(1, 1, b"RUD_SCALE_DEG", 40.0, M.MAV_PARAM_TYPE_REAL32)
    guided_armed(c)
    assert c.emu.params["RUD_SCALE_DEG"] == 40.0 and c.emu.params.active("RUD_SCALE_DEG") == 20.0
    c.command(M.MAV_CMD_CONDITION_YAW, 90, 0, 1, 1)
    c.step(1.0)
    c.mark()
    raw = c.wait("SERVO_OUTPUT_RAW").servo1_raw
    rudder_deg = math.degrees(c.emu.firmware.status.rudder_cmd_rad)
    assert abs(rudder_deg) > 5  # turning
    assert raw == pytest.approx(1500 + 500 * rudder_deg / 20.0, abs=5)


def test_sys_status_reflects_bus_health(mav_client):
    from bridge.mavlink.telemetry import NODE_SENSOR_BITS

    c = mav_client
    c.mark()
    ok = c.wait("SYS_STATUS")
    assert ok.onboard_control_sensors_health & NODE_SENSOR_BITS["rudder"]
    c.emu.sim.board.servo.silent = True
    c.step(0.5)
    c.mark()
    lost = c.wait("SYS_STATUS")
    assert lost.onboard_control_sensors_present & NODE_SENSOR_BITS["rudder"]
    assert not lost.onboard_control_sensors_health & NODE_SENSOR_BITS["rudder"]
    assert lost.onboard_control_sensors_health & NODE_SENSOR_BITS["nav"]


def test_statustext_for_events(mav_client):
    c = mav_client
    c.mark()
    guided_armed(c)
    texts = statustexts(c)
    assert "Mode GUIDED" in texts and "Armed" in texts


def test_timesync_and_ping(mav_client):
    c = mav_client
    c.mark()
    c.mav.timesync_send(0, 123456789)
    ts = c.wait("TIMESYNC")
    assert ts.ts1 == 123456789 and ts.tc1 == pytest.approx(c.emu.now_s * 1e9, abs=0.1e9)
    # addressed to the requester: common.xml's target_system, target_component (extension fields
    # after tc1 and ts1, which pymavlink 2.4.50 does not decode: read from the payload)
    payload = ts.get_msgbuf()[10:-2]
    assert len(payload) == 18 and tuple(payload[16:18]) == (255, 190)
    c.mark()
    c.mav.ping_send(42, 7, 0, 0)
    p = c.wait("PING")
    assert (p.time_usec, p.seq, p.target_system, p.target_component) == (42, 7, 255, 190)


# ---- safety ---------------------------------------------------------------------------------------

def test_gcs_failsafe_on_heartbeat_loss_and_recovery(mav_client):
    c = mav_client
    guided_armed(c)
    c.heartbeat = False
    c.mark()
    c.step(c.emu.params["FS_GCS_TIMEOUT"] + 1.5)
    assert c.emu.firmware.mode == ModeId.FAILSAFE and c.emu.firmware.gcs_failsafe
    assert any("Failsafe: ground station lost" in t for t in statustexts(c))
    c.mark()
    hb = c.wait("HEARTBEAT")
    assert hb.system_status == M.MAV_STATE_CRITICAL
    c.heartbeat = True
    c.step(1.5)
    assert c.emu.firmware.mode == ModeId.GUIDED and not c.emu.firmware.gcs_failsafe
    assert any("Failsafe cleared" in t for t in statustexts(c))


def test_current_mode_during_a_failsafe_intends_the_mode_it_returns_to(mav_client):
    """Regression: a mode accepted during a ground-station failsafe (the one to return to) was
    reported as intended FAILSAFE; HEADING_HOLD (custom mode 0) must count too."""
    c = mav_client
    guided_armed(c)
    c.heartbeat = False
    c.step(c.emu.params["FS_GCS_TIMEOUT"] + 1.5)
    assert c.emu.firmware.mode == ModeId.FAILSAFE
    c.mark()
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_CURRENT_MODE).result == M.MAV_RESULT_ACCEPTED
    m = c.wait("CURRENT_MODE", timeout_s=0.1)
    assert (m.custom_mode, m.intended_custom_mode) == (ModeId.FAILSAFE, ModeId.GUIDED)
    for mode in (ModeId.HEADING_HOLD, ModeId.GUIDED, ModeId.HEADING_HOLD):
        c.mark()
        assert c.command(M.MAV_CMD_DO_SET_MODE, 1, int(mode)).result == M.MAV_RESULT_ACCEPTED
        m = c.wait("CURRENT_MODE", timeout_s=0.5)  # sent when the intended mode changes
        assert (m.custom_mode, m.intended_custom_mode) == (ModeId.FAILSAFE, mode)
    c.heartbeat = True
    c.mark()
    c.step(1.5)
    assert c.emu.firmware.mode == ModeId.HEADING_HOLD
    m = c.messages("CURRENT_MODE")[-1]
    assert (m.custom_mode, m.intended_custom_mode) == (ModeId.HEADING_HOLD, ModeId.HEADING_HOLD)


@pytest.mark.parametrize("action, expect", [("neutral", "neutral"), ("disarm", "disarm")])
def test_gcs_failsafe_actions(mav_client, action, expect):
    c = mav_client
    value = {"neutral": 2, "disarm": 3}[action]
    c.mav.param_set_send(1, 1, b"FS_GCS_ACTION", i2f(value), M.MAV_PARAM_TYPE_INT32)
    guided_armed(c)
    c.command(M.MAV_CMD_CONDITION_YAW, 60, 0, 0, 0)
    c.step(2.0)
    c.heartbeat = False
    timeout = c.emu.params["FS_GCS_TIMEOUT"]
    c.step(timeout + 0.5)
    fw = c.emu.firmware
    assert fw.gcs_last_heartbeat_s is not None
    lost_at = [e.t for e in fw.events if "Failsafe: ground station lost" in e.text][0]
    assert lost_at - fw.gcs_last_heartbeat_s == pytest.approx(timeout, abs=0.03)  # detected in simulated time
    if expect == "neutral":
        assert fw.mode == ModeId.FAILSAFE and fw.status.rudder_cmd_rad == 0.0 and fw.armed
    else:
        assert not fw.armed and c.emu.sim.board.esc.command_radps == 0.0


def test_gcs_failsafe_counts_any_system_id(auvemu_vehicle):
    """MAVSDK is 245, QGC 255, scripts anything: a heartbeat from any GCS keeps the link alive."""
    c = MavClient(auvemu_vehicle, sysid=245, compid=190)
    guided_armed(c)
    c.step(20.0)
    assert not auvemu_vehicle.firmware.gcs_failsafe
    c.close()


def test_messages_for_another_system_are_ignored(mav_client):
    c = mav_client
    c.mav.command_long_send(7, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    c.mav.param_set_send(1, 42, b"HSM_BETA", 2.0, M.MAV_PARAM_TYPE_REAL32)
    c.step(0.2)
    assert not c.emu.firmware.armed and c.emu.params["HSM_BETA"] == 1.0
    assert c.emu.vehicle.counters.not_for_us == 2


def test_garbage_and_bad_crc_do_not_change_anything(mav_client):
    c = mav_client
    guided_armed(c)
    c.command(M.MAV_CMD_CONDITION_YAW, 10, 0, 0, 0)
    good = c.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0).pack(c.mav)
    bad_crc = good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]])
    c.conn.write(bytes(range(256)) * 4 + bad_crc + good[:7] + b"\xfd\xff\xff")
    c.step(1.0)
    assert c.emu.firmware.armed and c.emu.firmware.mode == ModeId.GUIDED
    assert c.emu.vehicle.counters.bad_data > 0 and c.emu.vehicle.counters.handler_errors == 0


def test_several_links_at_once(tmp_path):
    with Emulator(mavlink=["tcpin:127.0.0.1:0", "udpin:127.0.0.1:0"], params_file=tmp_path / "p") as emu:
        emu.step(0.1)
        tcp = MavClient(emu, emu.addresses()[0])
        udp = MavClient(emu, emu.addresses()[1], sysid=250)
        udp.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)  # udpin learns its peer
        emu.step(0.1)
        udp.poll()
        tcp2 = MavClient(emu, emu.addresses()[0], sysid=251)
        for c in (tcp, udp, tcp2):
            c.mark()
        emu.step_until(lambda: False, 2.0, lambda: [c.poll() for c in (tcp, udp, tcp2)])
        for c in (tcp, udp, tcp2):
            assert len(c.messages("HEARTBEAT")) == 2
        ack = udp.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == M.MAV_RESULT_ACCEPTED and ack.target_system == 250
        assert tcp.messages("COMMAND_ACK") == []  # the ACK went to the sender only
        for c in (tcp, udp, tcp2):
            c.close()


def test_signing(tmp_path):
    from bridge.mavlink.vehicle import signing_key

    with Emulator(mavlink=["tcpin:127.0.0.1:0"], params_file=tmp_path / "p", signing_passphrase="swordfish") as emu:
        emu.step(0.1)
        unsigned = MavClient(emu)
        assert unsigned.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) is None  # dropped, not answered
        assert not emu.firmware.armed and emu.vehicle.counters.signature_rejected >= 1
        signed = MavClient(emu, sysid=254)
        signed.conn.setup_signing(signing_key("swordfish"), sign_outgoing=True)
        ack = signed.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED and ack.get_signed()
        assert emu.firmware.armed
        wrong = MavClient(emu, sysid=253)
        wrong.conn.setup_signing(signing_key("not it"), sign_outgoing=True)
        rejected = emu.vehicle.counters.signature_rejected
        assert wrong.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0) is None
        assert emu.firmware.armed and emu.vehicle.counters.signature_rejected > rejected
        for c in (unsigned, signed, wrong):
            c.close()


def test_tlog_is_readable_by_mavlogdump(tmp_path):
    import subprocess
    import sys

    with Emulator(mavlink=["tcpin:127.0.0.1:0"], params_file=tmp_path / "p", log_dir=tmp_path / "logs") as emu:
        emu.step(0.1)
        c = MavClient(emu)
        guided_armed(c)
        c.step(2.0)
        c.close()
    tlog = tmp_path / "logs" / "mavlink.tlog"
    out = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--dialect", "all",
                          "--types", "HEARTBEAT,COMMAND_ACK", str(tlog)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.count("HEARTBEAT") >= 3 and "COMMAND_ACK" in out.stdout
    assert (tmp_path / "logs" / "run.csv").stat().st_size > 0 and (tmp_path / "logs" / "can.log").stat().st_size > 0


def test_px4_encoded_set_mode_from_mavsdk(mav_client):
    """MAVSDK sends DO_SET_MODE in PX4's (main, sub) encoding to a generic autopilot:
    AUTO/MISSION is AUTO, AUTO/LOITER holds heading, anything else with a sub mode is refused."""
    from autopilot.mission import HeadingLeg, Mission

    c = mav_client
    c.emu.firmware.load_mission(Mission((HeadingLeg(30.0, 10.0),)), c.emu.now_s)
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 4).result == M.MAV_RESULT_ACCEPTED
    c.step(0.1)
    assert c.emu.firmware.mode == ModeId.AUTO
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 3).result == M.MAV_RESULT_ACCEPTED
    c.step(0.1)
    assert c.emu.firmware.mode == ModeId.HEADING_HOLD
    c.mark()
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 6).result == M.MAV_RESULT_DENIED  # AUTO/LAND
    assert any("PX4 mode (main 4.0, sub 6.0) has no counterpart" in t for t in c.texts())
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 0).result == M.MAV_RESULT_ACCEPTED  # ArduSub's 4: GUIDED
    c.step(0.1)
    assert c.emu.firmware.mode == ModeId.GUIDED
