"""The MAVLink mission protocol through pymavlink: upload, download, clear, current item, AUTO,
and every bad transfer leaving the old mission intact (MAVLink developer guide, Mission Protocol)."""

from __future__ import annotations

import math
import struct

import pytest

from autopilot.modes import ModeId
from bridge.api import Emulator
from bridge.mavlink.dialect import mavlink as M
from bridge.harness.fixtures import MavClient

HOME = (36.8030, -121.8800)


def wp(seq: int, north: float, east: float, radius: float = 0.0):
    """A local-frame NAV_WAYPOINT as MISSION_ITEM_INT fields (x, y in metres × 1e4)."""
    return dict(seq=seq, frame=M.MAV_FRAME_LOCAL_NED, command=M.MAV_CMD_NAV_WAYPOINT, current=int(seq == 0),
                autocontinue=1, param1=0, param2=radius, param3=0, param4=0, x=int(north * 1e4), y=int(east * 1e4),
                z=0.0)


def yaw(seq: int, heading: float, hold: float):
    return dict(seq=seq, frame=M.MAV_FRAME_MISSION, command=M.MAV_CMD_CONDITION_YAW, current=int(seq == 0),
                autocontinue=1, param1=heading, param2=0, param3=0, param4=0, x=0, y=0, z=hold)


def send_item(c: MavClient, it: dict, mission_type: int = 0) -> None:
    c.mav.mission_item_int_send(1, 1, it["seq"], it["frame"], it["command"], it["current"], it["autocontinue"],
                                it["param1"], it["param2"], it["param3"], it["param4"], it["x"], it["y"], it["z"],
                                mission_type)


def upload(c: MavClient, items: list[dict]):
    """The GCS side of an upload, answering each MISSION_REQUEST_INT; returns the final MISSION_ACK."""
    since = len(c.received)
    c.mav.mission_count_send(1, 1, len(items), 0)
    answered = set()
    for _ in range(len(items) + 5):
        c.emu.step_until(lambda: any(m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK") and id(m) not in answered
                                     for m in c.received[since:]), 5.0, c.poll)
        new = [m for m in c.received[since:] if id(m) not in answered]
        ack = next((m for m in new if m.get_type() == "MISSION_ACK"), None)
        if ack is not None:
            return ack
        for m in new:
            answered.add(id(m))
            if m.get_type() == "MISSION_REQUEST_INT":
                assert (m.target_system, m.target_component) == (255, 190)  # addressed to the uploader
                send_item(c, items[m.seq])
    return None


def download(c: MavClient) -> list:
    c.mark()
    c.mav.mission_request_list_send(1, 1, 0)
    count = c.wait("MISSION_COUNT")
    got = []
    for seq in range(count.count):
        c.mark()
        c.mav.mission_request_int_send(1, 1, seq, 0)
        got.append(c.wait("MISSION_ITEM_INT", lambda m, s=seq: m.seq == s))
    c.mav.mission_ack_send(1, 1, 0, 0)
    return got


LAWN = [wp(0, 150, 0), wp(1, 150, 60), wp(2, 0, 60)]


@pytest.fixture
def vehicle(tmp_path):
    with Emulator(mavlink=["tcpin:127.0.0.1:0"], params_file=tmp_path / "p.parm",
                  mission_file=tmp_path / "mission.plan") as emu:
        emu.step(0.1)
        c = MavClient(emu)
        c.wait("HEARTBEAT")
        yield emu, c
        c.close()


def items_of(emu):
    ex = emu.firmware.mission_executor
    return None if ex is None else ex.mission.items


def test_upload_then_download_unchanged(vehicle):
    emu, c = vehicle
    ack = upload(c, LAWN)
    assert ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == 0
    assert len(items_of(emu)) == 3
    got = download(c)
    for sent, back in zip(LAWN, got):
        assert (back.command, back.frame, back.x, back.y, back.param2) == (
            sent["command"], sent["frame"], sent["x"], sent["y"], sent["param2"])


def test_a_download_gives_back_every_field_as_it_was_uploaded(vehicle):
    """Regression: the vehicle used to send its own normal form back — a waypoint's unused yaw 0 as
    NaN, frame GLOBAL_RELATIVE_ALT_INT (6) as 3, DO_CHANGE_SPEED with its own p1 and p3 — so a
    client comparing what it sent with what it read back saw a different mission."""
    emu, c = vehicle
    lat, lon = int(36.8040 * 1e7), int(-121.8790 * 1e7)
    sent = [
        dict(seq=0, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=M.MAV_CMD_NAV_WAYPOINT, current=1,
             autocontinue=1, param1=0, param2=7, param3=0, param4=0, x=lat, y=lon, z=0.0),
        dict(seq=1, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT, command=M.MAV_CMD_DO_CHANGE_SPEED, current=0,
             autocontinue=1, param1=0, param2=1.5, param3=0, param4=0, x=0, y=0, z=0.0),
        dict(seq=2, frame=M.MAV_FRAME_GLOBAL, command=M.MAV_CMD_NAV_WAYPOINT, current=0,
             autocontinue=1, param1=0, param2=0, param3=0, param4=0, x=lat + 5000, y=lon, z=-3.0),
    ]
    assert upload(c, sent).type == M.MAV_MISSION_ACCEPTED
    fields = ("frame", "command", "autocontinue", "param1", "param2", "param3", "param4", "x", "y", "z")
    for it, back in zip(sent, download(c)):
        assert tuple(getattr(back, f) for f in fields) == tuple(it[f] for f in fields)


def test_opaque_id_is_sent_in_the_extension(vehicle):
    emu, c = vehicle
    ack = upload(c, LAWN)
    buf = ack.get_msgbuf()
    length = buf[1]
    payload = buf[10:10 + length]
    (opaque,) = struct.unpack("<I", payload[4:8].ljust(4, b"\0"))
    assert opaque == emu.firmware.mission_executor.mission.mission_id != 0
    c.mark()
    c.mav.mission_request_list_send(1, 1, 0)
    cnt = c.wait("MISSION_COUNT")
    p = cnt.get_msgbuf()[10:10 + cnt.get_msgbuf()[1]]
    assert struct.unpack("<I", p[5:9].ljust(4, b"\0"))[0] == opaque


def test_legacy_mission_request_is_answered_with_an_int_item(vehicle):
    emu, c = vehicle
    upload(c, LAWN)
    c.mark()
    c.mav.mission_request_send(1, 1, 1, 0)
    item = c.wait("MISSION_ITEM_INT")
    assert item.seq == 1 and item.y == int(60 * 1e4)


def test_legacy_mission_item_upload(vehicle):
    emu, c = vehicle
    since = len(c.received)
    c.mav.mission_count_send(1, 1, 1, 0)
    assert c.wait("MISSION_REQUEST_INT", since=since) is not None
    since = len(c.received)
    c.mav.mission_item_send(1, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT, 1, 1,
                            0, 0, 0, 0, 36.8040, -121.8790, 0, 0)
    ack = c.wait("MISSION_ACK", since=since)
    assert ack.type == M.MAV_MISSION_ACCEPTED
    (item,) = items_of(emu)
    # MISSION_ITEM's x, y are float32: kept as the decimal that was meant, not 36.80400085449219
    assert (item.lat_deg, item.lon_deg) == (36.804, -121.879)


def test_clear_all(vehicle):
    emu, c = vehicle
    upload(c, LAWN)
    c.mark()
    c.mav.mission_clear_all_send(1, 1, 0)
    assert c.wait("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert items_of(emu) is None
    upload(c, LAWN)
    c.mark()
    c.mav.mission_clear_all_send(1, 1, M.MAV_MISSION_TYPE_ALL)  # the mission, fence and rally points
    ack = c.wait("MISSION_ACK")
    assert (ack.type, ack.mission_type) == (M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_ALL)  # the request's type
    assert items_of(emu) is None


def test_auto_runs_the_mission_with_current_and_reached(vehicle):
    emu, c = vehicle
    upload(c, [yaw(0, 15, 30), yaw(1, 350, 30)])
    c.command(M.MAV_CMD_DO_SET_MODE, 1, int(ModeId.AUTO))
    c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    c.mark()
    c.step(65.0)
    reached = [m.seq for m in c.messages("MISSION_ITEM_REACHED")]
    assert reached == [0, 1]
    # one numbering for people: STATUSTEXT says the item's number, seq + 1 (docs/missions.md, "Item numbers")
    assert [t for t in c.texts() if t.startswith("Reached item")] == ["Reached item 1 (HeadingLeg)",
                                                                      "Reached item 2 (HeadingLeg)"]
    currents = c.messages("MISSION_CURRENT")
    assert len(currents) >= 60  # 1 Hz, plus one on each change
    assert [m.seq for m in currents][0] == 0 and currents[-1].seq == 1
    assert currents[-1].mission_state == M.MISSION_STATE_COMPLETE
    assert any("Mission complete: holding heading 350.0" in t for t in c.texts())
    assert math.degrees(emu.plant_state.psi) == pytest.approx(-10.0, abs=0.2)


def test_set_current(vehicle):
    emu, c = vehicle
    upload(c, LAWN)
    c.mark()
    c.mav.mission_set_current_send(1, 1, 2)
    assert c.wait("MISSION_CURRENT", lambda m: m.seq == 2, timeout_s=0.5) is not None
    assert c.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 1).result == M.MAV_RESULT_ACCEPTED
    assert emu.firmware.mission_executor.index == 1
    assert c.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 9).result == M.MAV_RESULT_DENIED


def test_a_refused_set_current_answers_with_mission_current_unchanged(vehicle):
    """Mission protocol: a MISSION_SET_CURRENT for an item that does not exist is answered with
    MISSION_CURRENT (the current item unchanged) and a STATUSTEXT saying why."""
    emu, c = vehicle
    upload(c, LAWN)
    assert c.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 1).result == M.MAV_RESULT_ACCEPTED
    c.step(0.1)
    c.mark()
    assert c.wait("MISSION_CURRENT", timeout_s=1.5) is not None  # the 1 Hz one: the next is 1 s away
    c.mark()
    c.mav.mission_set_current_send(1, 1, 9)
    answer = c.wait("MISSION_CURRENT", timeout_s=0.2)
    assert answer is not None and (answer.seq, answer.total) == (1, 3)
    assert emu.firmware.mission_executor.index == 1
    assert any("MISSION_SET_CURRENT seq 9 refused: item 10 (seq 9) does not exist; the mission has 3 items" in t
               for t in c.texts())


def test_mission_current_goes_out_when_its_state_changes(vehicle):
    """MISSION_CURRENT goes out on any change, not only of the item: entering AUTO (item 0 still)
    makes the mission ACTIVE at once, leaving it PAUSED."""
    emu, c = vehicle
    upload(c, [yaw(0, 15, 30), yaw(1, 350, 30)])
    c.step(0.1)
    c.mark()
    first = c.wait("MISSION_CURRENT", timeout_s=1.5)  # the 1 Hz one: the next is 1 s away
    assert first.mission_state == M.MISSION_STATE_NOT_STARTED
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    c.mark()
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, int(ModeId.AUTO)).result == M.MAV_RESULT_ACCEPTED
    active = c.wait("MISSION_CURRENT", timeout_s=0.2)
    assert active is not None and (active.seq, active.mission_state, active.mission_mode) == (
        0, M.MISSION_STATE_ACTIVE, 1)
    c.step(1.5)
    c.mark()
    c.wait("MISSION_CURRENT", timeout_s=1.5)
    c.mark()
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, int(ModeId.GUIDED)).result == M.MAV_RESULT_ACCEPTED
    paused = c.wait("MISSION_CURRENT", timeout_s=0.2)
    assert paused is not None and (paused.seq, paused.mission_state, paused.mission_mode) == (
        0, M.MISSION_STATE_PAUSED, 2)
    c.mark()
    c.step(0.5)
    assert c.messages("MISSION_CURRENT") == []  # nothing changed: nothing until the 1 Hz one


def test_a_speed_change_item_with_no_change_is_accepted(vehicle):
    """MAV_CMD_DO_CHANGE_SPEED param2 -1 means "no change" (common.xml): accepted, and run as such:
    the speed set by the item before it stays, and nothing is refused (a -1 that reached the
    firmware's set_speed would be refused there, with a warning, and leave the speed as it was too)."""
    emu, c = vehicle
    speed = dict(seq=1, frame=M.MAV_FRAME_MISSION, command=M.MAV_CMD_DO_CHANGE_SPEED, current=0, autocontinue=1,
                 param1=1, param2=1.25, param3=-1, param4=0, x=0, y=0, z=0.0)
    keep = {**speed, "seq": 2, "param2": -1}
    assert upload(c, [yaw(0, 10, 2), speed, keep, yaw(3, 20, 2)]).type == M.MAV_MISSION_ACCEPTED
    back = download(c)[2]
    assert (back.command, back.param1, back.param2, back.param3) == (M.MAV_CMD_DO_CHANGE_SPEED, 1, -1, -1)
    assert emu.firmware.speed_mps != 1.25
    c.command(M.MAV_CMD_DO_SET_MODE, 1, int(ModeId.AUTO))
    c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    c.mark()
    c.step(6.0)
    assert [m.seq for m in c.messages("MISSION_ITEM_REACHED")] == [0, 1, 2, 3]
    assert emu.firmware.speed_mps == 1.25  # item 1's, kept by item 2
    texts = [(m.severity, m.text) for m in c.messages("STATUSTEXT")]
    assert [t for t in texts if t[0] <= M.MAV_SEVERITY_WARNING] == [], texts  # nothing refused
    assert [t for _, t in texts if t.startswith("Speed ")] == ["Speed 1.25 m/s"], texts  # item 1's only


def test_mission_start_command(vehicle):
    emu, c = vehicle
    upload(c, LAWN)
    c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert c.command(M.MAV_CMD_MISSION_START, 1).result == M.MAV_RESULT_ACCEPTED
    c.step(0.1)
    assert emu.firmware.mode == ModeId.AUTO and emu.firmware.mission_executor.index == 1


# ---- bad input: the old mission survives --------------------------------------------------------

def start_with_lawn(c):
    assert upload(c, LAWN).type == M.MAV_MISSION_ACCEPTED


def test_unknown_command_is_unsupported_and_named(vehicle):
    emu, c = vehicle
    start_with_lawn(c)
    old = items_of(emu)
    bad = dict(wp(0, 10, 10), command=M.MAV_CMD_NAV_LAND)
    c.mark()
    ack = upload(c, [bad])
    assert ack.type == M.MAV_MISSION_UNSUPPORTED
    assert any("command 21 is not supported" in t for t in c.texts())
    assert items_of(emu) == old


def test_unsupported_frame(vehicle):
    emu, c = vehicle
    start_with_lawn(c)
    old = items_of(emu)
    assert upload(c, [dict(wp(0, 10, 10), frame=M.MAV_FRAME_BODY_FRD)]).type == M.MAV_MISSION_UNSUPPORTED_FRAME
    assert items_of(emu) == old


def test_nan_coordinates_are_invalid(vehicle):
    emu, c = vehicle
    start_with_lawn(c)
    old = items_of(emu)
    since = len(c.received)
    c.mav.mission_count_send(1, 1, 1, 0)
    c.wait("MISSION_REQUEST_INT", since=since)
    since = len(c.received)
    c.mav.mission_item_send(1, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT, 1, 1, 0, 0, 0, 0,
                            float("nan"), -121.88, 0, 0)
    ack = c.wait("MISSION_ACK", since=since)
    assert ack.type == M.MAV_MISSION_INVALID_PARAM5_X
    assert items_of(emu) == old


def test_a_wrong_item_count_times_out_and_keeps_the_old_mission(vehicle):
    """The GCS announces 5 items and sends 3: the vehicle asks again for the fourth, gives up,
    cancels, and keeps what it had."""
    emu, c = vehicle
    start_with_lawn(c)
    old = items_of(emu)
    since = len(c.received)
    c.mav.mission_count_send(1, 1, 5, 0)
    for seq in range(3):
        c.wait("MISSION_REQUEST_INT", lambda m, s=seq: m.seq == s, since=since)
        send_item(c, wp(seq, 10 * seq + 10, 0))
    ack = c.wait("MISSION_ACK", timeout_s=15.0, since=since)
    asked = [m.seq for m in c.received[since:] if m.get_type() == "MISSION_REQUEST_INT"]
    assert asked.count(3) == 1 + 5  # the first request and MAX_RETRIES re-requests, 1.5 s apart
    assert ack.type == M.MAV_MISSION_OPERATION_CANCELLED
    assert items_of(emu) == old
    assert any("timed out at item 4 of 5" in t for t in c.texts())  # seq 3 is item 4


def test_out_of_order_items_are_asked_for_again_then_refused(vehicle):
    emu, c = vehicle
    start_with_lawn(c)
    old = items_of(emu)
    since = len(c.received)
    c.mav.mission_count_send(1, 1, 2, 0)
    c.wait("MISSION_REQUEST_INT", since=since)
    for _ in range(7):
        send_item(c, wp(1, 5, 5))  # seq 1 while 0 is wanted
        c.step(0.05)
    ack = c.wait("MISSION_ACK", since=since)
    assert ack.type == M.MAV_MISSION_INVALID_SEQUENCE
    assert items_of(emu) == old


def test_a_late_answer_to_a_repeated_request_does_not_refuse_the_upload(vehicle):
    """A slow ground station answers the request for item 0 only after the vehicle has asked
    again, and then answers both requests, as MAVProxy and MAVSDK do (one item per request). The
    second copy of item 0 is ignored: the vehicle does not ask for item 1 twice, so the rest of the
    transfer is not doubled, and a mission longer than MAX_RETRIES items is accepted."""
    from bridge.mavlink.missions import ITEM_TIMEOUT_S, MAX_RETRIES

    emu, c = vehicle
    items = [wp(seq, 10.0 * seq + 10.0, 0.0) for seq in range(MAX_RETRIES + 5)]
    since = len(c.received)
    c.mav.mission_count_send(1, 1, len(items), 0)
    first = c.wait("MISSION_REQUEST_INT", lambda m: m.seq == 0, since=since)
    again = c.wait("MISSION_REQUEST_INT", lambda m: m is not first and m.seq == 0, since=since,
                   timeout_s=ITEM_TIMEOUT_S + 0.5)
    assert again is not None  # the vehicle asked again
    answered = len(c.received)
    send_item(c, items[0])
    send_item(c, items[0])  # the answer to the repeated request
    ack = None
    for _ in range(3 * len(items)):
        c.emu.step_until(lambda: any(m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK")
                                     for m in c.received[answered:]), 5.0, c.poll)
        new, answered = c.received[answered:], len(c.received)
        ack = next((m for m in new if m.get_type() == "MISSION_ACK"), None)
        if ack is not None:
            break
        for m in new:
            if m.get_type() == "MISSION_REQUEST_INT":
                send_item(c, items[m.seq])
    assert ack is not None and ack.type == M.MAV_MISSION_ACCEPTED
    asked = [m.seq for m in c.received[since:] if m.get_type() == "MISSION_REQUEST_INT"]
    assert asked == [0] + list(range(len(items)))  # item 0 twice (the time-out), every other once
    assert len(items_of(emu)) == len(items)


def test_an_interrupted_upload_keeps_the_old_mission(vehicle):
    emu, c = vehicle
    start_with_lawn(c)
    old = items_of(emu)
    since = len(c.received)
    c.mav.mission_count_send(1, 1, 3, 0)
    c.wait("MISSION_REQUEST_INT", since=since)
    send_item(c, wp(0, 99, 99))
    c.close()  # the ground station goes away mid-transfer
    emu.step(12.0)
    assert items_of(emu) == old
    assert emu.vehicle.missions.upload is None


def test_fence_and_rally_are_not_offered(vehicle):
    emu, c = vehicle
    c.mark()
    c.mav.mission_count_send(1, 1, 2, M.MAV_MISSION_TYPE_FENCE)
    ack = c.wait("MISSION_ACK")
    assert ack.type == M.MAV_MISSION_UNSUPPORTED and ack.mission_type == M.MAV_MISSION_TYPE_FENCE
    c.mark()
    c.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_RALLY)
    cnt = c.wait("MISSION_COUNT")
    assert cnt.count == 0 and cnt.mission_type == M.MAV_MISSION_TYPE_RALLY


def test_an_uploaded_mission_survives_a_restart(tmp_path):
    kw = dict(mavlink=["tcpin:127.0.0.1:0"], params_file=tmp_path / "p.parm", mission_file=tmp_path / "m.plan")
    with Emulator(**kw) as emu:
        emu.step(0.1)
        c = MavClient(emu)
        assert upload(c, LAWN).type == M.MAV_MISSION_ACCEPTED
        c.close()
        first = items_of(emu)
    with Emulator(**kw) as emu:
        assert items_of(emu) == first


def test_a_waypoint_planned_about_another_home_is_refused_and_the_old_mission_kept(vehicle):
    """A waypoint 13 000 km from the vehicle's home is a mission planned elsewhere: refused with
    MAV_MISSION_INVALID_PARAM5 (its latitude) and a STATUSTEXT saying how far, not flown towards."""
    emu, c = vehicle
    assert upload(c, LAWN).type == M.MAV_MISSION_ACCEPTED
    before = items_of(emu)
    far = dict(seq=0, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=M.MAV_CMD_NAV_WAYPOINT, current=1,
               autocontinue=1, param1=0, param2=0, param3=0, param4=0, x=int(10.0009 * 1e7), y=int(20.0 * 1e7), z=0.0)
    c.mark()
    ack = upload(c, [far])
    assert ack.type == M.MAV_MISSION_INVALID_PARAM5_X
    assert items_of(emu) == before
    (text,) = [t for t in c.texts() if t.startswith("Mission upload refused")]
    assert "item 1: waypoint 10.0009, 20 is 13,006 km from home 36.803, -121.88; expected within 200 km" in text
    near = dict(far, x=int(36.81 * 1e7), y=int(-121.87 * 1e7))
    assert upload(c, [near]).type == M.MAV_MISSION_ACCEPTED


def test_a_speed_uploaded_over_mavlink_is_stored_as_sent(tmp_path):
    """End to end: DO_CHANGE_SPEED 1.8 uploaded as MISSION_ITEM_INT is kept (model, .plan store)
    as 1.8, not 1.7999999523162842."""
    from autopilot.mission import SpeedChange
    from bridge.files import config

    store = tmp_path / "mission.plan"
    with Emulator(mavlink=["tcpin:127.0.0.1:0"], params_file=tmp_path / "p.parm", mission_file=store) as emu:
        emu.step(0.1)
        c = MavClient(emu)
        c.wait("HEARTBEAT")
        item = dict(seq=0, frame=M.MAV_FRAME_MISSION, command=M.MAV_CMD_DO_CHANGE_SPEED, current=1, autocontinue=1,
                    param1=1, param2=1.8, param3=-1, param4=0, x=0, y=0, z=0.0)
        assert upload(c, [item]).type == M.MAV_MISSION_ACCEPTED
        assert emu.firmware.mission.items == (SpeedChange(1.8),)
    assert config.read_mission(store)[0].items == (SpeedChange(1.8),)
