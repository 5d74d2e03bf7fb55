"""Fleets in-process, in lockstep: routing on the shared endpoint (to one vehicle, to all, to a
system nobody has), each reply from its own system, vehicles independent (faults, failsafes,
parameters, noise, an internal error), one vehicle of a fleet computing what it computes alone,
geometry of --vehicles, several loop rates on one clock, per-vehicle files, and the two-vehicle
lawnmower survey against the single-vehicle outcome."""

from __future__ import annotations

import math
import socket
import struct

import pytest

from autopilot.geo import LocalFrame
from autopilot.modes import ModeId
from autopilot.scheduler import Task
from bridge.api import Emulator, Fleet
from bridge.files import params as paramfile
from bridge.harness.fixtures import FleetClient
from bridge.harness.runner import mission_report, run_mission
from bridge.files import config
from bridge.mavlink.dialect import mavlink as M
from conftest import MISSIONS, ROOT, FakeWall

FLEETS = ROOT / "config" / "fleets"
SURVEY_LINES = (1, 3, 5, 7)  # the lawnmower's 250 m lines, by item number (tests/harness/test_missions.py)


def fleet(n: int = 3, **kw) -> Fleet:
    kw.setdefault("ground_station", ["udpin:127.0.0.1:0"])
    f = Fleet(vehicles=n, base_port=0, **kw)
    f.step(0.1)
    return f


def guided_and_armed(c: FleetClient, sysid: int) -> None:
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, int(ModeId.GUIDED), sysid=sysid).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, sysid=sysid).result == M.MAV_RESULT_ACCEPTED


# ---- routing on the shared endpoint ------------------------------------------------------------

def test_the_ground_station_hears_every_vehicle_each_as_its_own_system(auvemu_fleet, fleet_client):
    assert fleet_client.systems() == {1, 2, 3}
    for sysid in (1, 2, 3):
        since = len(fleet_client.received)
        fleet_client.mav.param_request_read_send(sysid, 1, b"MAV_SYS_ID", -1)
        pv = fleet_client.wait("PARAM_VALUE", lambda m: m.param_id == "MAV_SYS_ID", since=since)
        as_int = struct.unpack("<i", struct.pack("<f", pv.param_value))[0]  # an INT32, byte-wise
        assert pv.get_srcSystem() == sysid and as_int == sysid
        answers = {m.get_srcSystem() for m in fleet_client.received[since:] if m.get_type() == "PARAM_VALUE"}
        assert answers == {sysid}  # the others were not asked


def test_a_command_to_one_system_reaches_that_vehicle_only(auvemu_fleet, fleet_client):
    since = len(fleet_client.received)
    ack = fleet_client.command(M.MAV_CMD_DO_SET_MODE, 1, int(ModeId.GUIDED), sysid=2)
    assert ack.result == M.MAV_RESULT_ACCEPTED and ack.get_srcSystem() == 2
    assert ack.target_system == 255 and ack.target_component == 190
    fleet_client.step(0.5)
    assert [emu.firmware.mode for emu in auvemu_fleet] == [ModeId.HEADING_HOLD, ModeId.GUIDED, ModeId.HEADING_HOLD]
    acks = [m.get_srcSystem() for m in fleet_client.received[since:] if m.get_type() == "COMMAND_ACK"]
    assert acks == [2]
    assert all(emu.vehicle.counters.not_for_us == 0 for emu in auvemu_fleet)  # nobody else saw it


def test_a_broadcast_reaches_every_vehicle_and_each_answers_with_its_own_identity(auvemu_fleet, fleet_client):
    since = len(fleet_client.received)
    fleet_client.mav.command_long_send(0, 0, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                       0, 0, 0, 0, 0, 0)
    fleet_client.step(0.5)
    versions = {m.get_srcSystem(): m for m in fleet_client.received[since:] if m.get_type() == "AUTOPILOT_VERSION"}
    assert set(versions) == {1, 2, 3}
    assert len({v.uid for v in versions.values()}) == 3  # each its own hardware UID (its own seed file)
    assert len({bytes(v.uid2) for v in versions.values()}) == 3
    acks = sorted(m.get_srcSystem() for m in fleet_client.received[since:] if m.get_type() == "COMMAND_ACK")
    assert acks == [1, 2, 3]


def test_a_message_for_a_system_nobody_has_gets_nothing_is_counted_and_breaks_nothing(auvemu_fleet, fleet_client):
    before = auvemu_fleet.routing()
    counters = [emu.vehicle.counters.as_dict() for emu in auvemu_fleet]
    since = len(fleet_client.received)
    assert fleet_client.command(M.MAV_CMD_DO_SET_MODE, 1, int(ModeId.GUIDED), sysid=9) is None
    assert not [m for m in fleet_client.received[since:] if m.get_type() in ("COMMAND_ACK", "STATUSTEXT")]
    after = auvemu_fleet.routing()
    assert after["no_such_system"] == before["no_such_system"] + 1  # counted once, at the fleet
    for emu, c in zip(auvemu_fleet, counters):
        now = emu.vehicle.counters.as_dict()
        assert now["not_for_us"] == c["not_for_us"] and now["handler_errors"] == 0
    # a flood of them, and garbage, between real commands
    for i in range(300):
        fleet_client.mav.command_long_send(4 + i % 200, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        fleet_client.mav.param_set_send(250, 1, b"HSM_BETA", 9.0, M.MAV_PARAM_TYPE_REAL32)
        if i % 50 == 49:  # read between bursts: a socket buffer holds a few hundred datagrams
            fleet_client.step(0.02)
    fleet_client.conn.write(b"\xfd\x09\x00\x00garbage that is no MAVLink at all" * 4)
    fleet_client.step(1.0)
    r = auvemu_fleet.routing()
    assert r["no_such_system"] == after["no_such_system"] + 600
    assert r["bad_data"] >= 1
    assert not any(emu.firmware.armed for emu in auvemu_fleet)
    assert all(emu.params["HSM_BETA"] == pytest.approx(1.0) for emu in auvemu_fleet)
    assert fleet_client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, sysid=3).result == M.MAV_RESULT_ACCEPTED
    assert [emu.firmware.armed for emu in auvemu_fleet] == [False, False, True]


def test_a_setpoint_to_vehicle_two_turns_it_alone(auvemu_fleet, fleet_client):
    guided_and_armed(fleet_client, 2)
    assert fleet_client.command(M.MAV_CMD_CONDITION_YAW, 30, 0, 0, 0, sysid=2).result == M.MAV_RESULT_ACCEPTED
    fleet_client.step(90.0)  # from rest (the fixture's vehicles start at rest): the turn waits for speed
    assert abs(fleet_client.heading_deg(sysid=2) - 30) < 0.5
    assert abs(math.degrees(auvemu_fleet[1].plant_state.psi) - 30) < 0.5
    for emu in (auvemu_fleet[0], auvemu_fleet[2]):
        assert not emu.firmware.armed and emu.firmware.status.rudder_cmd_rad == 0.0
        assert abs(math.degrees(emu.plant_state.psi)) < 0.01


def test_manual_control_is_routed_by_its_target_field(auvemu_fleet, fleet_client):
    guided_and_armed(fleet_client, 1)
    guided_and_armed(fleet_client, 3)
    for sysid in (1, 3):
        assert fleet_client.command(M.MAV_CMD_DO_SET_MODE, 1, int(ModeId.MANUAL), sysid=sysid).result == 0
    for _ in range(20):
        fleet_client.mav.manual_control_send(3, 0, 0, 500, 1000, 0)  # `target`, not target_system: vehicle 3
        fleet_client.step(0.05)
    assert auvemu_fleet[2].firmware.status.rudder_cmd_rad != 0.0
    assert auvemu_fleet[0].firmware.status.rudder_cmd_rad == 0.0


def test_signing_is_each_vehicles_own_through_the_router():
    from bridge.mavlink.vehicle import signing_key

    with fleet(2, signing_passphrase="fleet secret") as f:
        c = FleetClient(f)
        c.step(1.0)
        assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, sysid=2) is None  # unsigned: refused by vehicle 2
        assert f[1].vehicle.counters.signature_rejected > 0
        c.conn.setup_signing(signing_key("fleet secret"), sign_outgoing=True)
        assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, sysid=2).result == M.MAV_RESULT_ACCEPTED
        assert [emu.firmware.armed for emu in f] == [False, True]
        c.close()


# ---- independence --------------------------------------------------------------------------------

def test_a_fault_on_one_vehicle_leaves_the_others_alone(auvemu_fleet, fleet_client):
    for sysid in (1, 2, 3):
        guided_and_armed(fleet_client, sysid)
    fleet_client.step(1.0)
    fleet_client.mark()
    auvemu_fleet[1].inject({"node": {"name": "nav", "silent": True}})
    fleet_client.step(1.0)
    assert [n.role for n in auvemu_fleet[1].firmware.health.failing()] == ["nav"]
    assert auvemu_fleet[0].firmware.health.all_ok and auvemu_fleet[2].firmware.health.all_ok
    lost = [m for m in fleet_client.messages("STATUSTEXT") if "nav node 40 lost" in m.text]
    assert lost and {m.get_srcSystem() for m in lost} == {2}
    hb = {m.get_srcSystem(): m.system_status for m in fleet_client.messages("HEARTBEAT")}
    assert hb == {1: M.MAV_STATE_ACTIVE, 2: M.MAV_STATE_CRITICAL, 3: M.MAV_STATE_ACTIVE}
    assert auvemu_fleet[1].firmware.status.rudder_cmd_rad == 0.0  # vehicle 2's rudder neutral (FS_NODE_ACTION)


def test_a_ground_station_failsafe_on_one_vehicle_leaves_the_others_alone():
    with fleet(2, ground_station=[]) as f:
        c1, c2 = (FleetClient(f, address=emu.mavlink_address) for emu in f)
        both = lambda: (c1.poll(), c2.poll())  # noqa: E731
        f.step_until(lambda: c1.systems() == {1} and c2.systems() == {2}, 3.0, both)
        for c, sysid in ((c1, 1), (c2, 2)):
            guided_and_armed(c, sysid)
        c1.heartbeat = False  # vehicle 1's ground station goes quiet; vehicle 2's keeps talking
        f.step_until(lambda: False, 7.0, both)
        assert f[0].firmware.mode == ModeId.FAILSAFE
        assert f[1].firmware.mode == ModeId.GUIDED and f[1].firmware.armed
        assert not any("ground station" in e.text.lower() for e in f[1].firmware.events)
        c1.heartbeat = True
        f.step_until(lambda: False, 2.0, both)
        assert f[0].firmware.mode == ModeId.GUIDED
        c1.close()
        c2.close()


def test_parameters_set_on_one_vehicle_are_its_own(tmp_path, auvemu_fleet, fleet_client):
    since = len(fleet_client.received)
    fleet_client.mav.param_set_send(2, 1, b"HSM_BETA", 1.25, M.MAV_PARAM_TYPE_REAL32)
    pv = fleet_client.wait("PARAM_VALUE", lambda m: m.param_id == "HSM_BETA", since=since)
    assert pv.get_srcSystem() == 2 and pv.param_value == pytest.approx(1.25)
    fleet_client.step(0.2)
    assert [emu.params["HSM_BETA"] for emu in auvemu_fleet] == pytest.approx([1.0, 1.25, 1.0])
    assert paramfile.read(tmp_path / "auvemu-2.parm") == {"HSM_BETA": pytest.approx(1.25)}
    assert not (tmp_path / "auvemu-1.parm").exists() and not (tmp_path / "auvemu-3.parm").exists()
    assert sorted(p.name for p in tmp_path.glob("*.seed")) == [f"auvemu-{i}.parm.seed" for i in (1, 2, 3)]


def test_each_vehicle_draws_its_own_sensor_noise():
    with fleet(2, ground_station=[], keep_log=True) as f:
        f.step(5.0)
        est = [[row[17] for row in emu.sim.recorder.rows[10:]] for emu in f]  # est_heading_deg
        assert est[0] != est[1]
        assert [v.cfg.seed for v in f.plan.vehicles] == [0, 1]


def test_one_vehicle_of_a_fleet_computes_what_it_computes_alone(tmp_yaml):
    mission = tmp_yaml("items:\n  - heading: {heading_deg: 20, hold_s: 30}\n  - heading: {heading_deg: -10, hold_s: 20}\n")
    with Emulator(mission=mission, mavlink=[], keep_log=True, start_mission=True) as alone:
        alone.step(45.0)
        ref = alone.sim.recorder.rows
    with Fleet(vehicles=3, mission=mission, base_port=0, ground_station=["udpin:127.0.0.1:0"],
               start_mission=True) as f:
        f.step(45.0)
        assert f[0].sim.recorder.rows == ref  # bit for bit, the other two vehicles beside it
        assert f[1].sim.recorder.rows != ref


def test_an_internal_error_in_one_vehicle_stops_that_vehicle_only(capsys):
    def broken(now_s):
        if now_s >= 1.0:
            raise ZeroDivisionError("a bug")

    with Fleet(vehicles=3, base_port=0, ground_station=["udpin:127.0.0.1:0"], isolate=True) as f:
        c = FleetClient(f)
        f[1].sim.scheduler.add(Task("bug", 50, broken))
        c.step(3.0)
        assert set(f.failed) == {"auv2"} and "ZeroDivisionError: a bug" in f.failed["auv2"]
        assert "vehicle auv2 stopped at 1.00 s by an internal error" in capsys.readouterr().err
        assert f[0].now_s == pytest.approx(3.0) and f[2].now_s == pytest.approx(3.0)
        c.mark()
        c.step(2.0)
        assert {m.get_srcSystem() for m in c.messages("HEARTBEAT")} == {1, 3}
        before = f.routing()["no_such_system"]
        assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, sysid=2) is None
        assert f.routing()["no_such_system"] == before + 1
        c.close()
    with Fleet(vehicles=2, base_port=0, ground_station=[]) as f:  # the API's default: a bug is raised
        f[1].sim.scheduler.add(Task("bug", 50, broken))
        with pytest.raises(ZeroDivisionError):
            f.step(2.0)


def test_a_vehicle_of_a_fleet_is_stepped_by_the_fleet_only(auvemu_fleet):
    with pytest.raises(RuntimeError, match="step the fleet"):
        auvemu_fleet[0].step(1.0)


# ---- geometry, clocks, files --------------------------------------------------------------------

@pytest.mark.parametrize("heading, abeam", [(0.0, (0.0, 1.0)), (90.0, (-1.0, 0.0))])
def test_copies_start_50_m_apart_abeam(heading, abeam):
    with Fleet(vehicles=4, base_port=0, ground_station=[], overrides={"initial.heading_deg": heading}) as f:
        home = LocalFrame(f[0].cfg.home_lat_deg, f[0].cfg.home_lon_deg)
        for i, emu in enumerate(f):
            n, e = home.to_local(emu.cfg.home_lat_deg, emu.cfg.home_lon_deg)
            assert n == pytest.approx(50.0 * i * abeam[0], abs=0.01) and e == pytest.approx(50.0 * i * abeam[1],
                                                                                           abs=0.01)
            assert emu.vehicle.sysid == i + 1


def test_vehicles_at_several_loop_rates_share_one_clock(tmp_path):
    f = tmp_path / "rates.yaml"
    f.write_text("vehicles:\n  - {name: slow, autopilot: {rate_hz: 50}}\n  - {name: fast, autopilot: {rate_hz: 100}}\n"
                 "  - {name: odd, autopilot: {rate_hz: 20}}\n")
    with Fleet(f, base_port=0, ground_station=[]) as fl:
        assert fl.scheduler.base_rate_hz == 100
        fl.step(2.0)
        assert [emu.now_s for emu in fl] == pytest.approx([2.0, 2.0, 2.0])
        assert [emu.sim.scheduler.tick for emu in fl] == [100, 200, 40]
        assert [emu.sim.rate_hz for emu in fl] == [50, 100, 20]


def test_the_fleets_log_directories_are_named_after_the_vehicles(tmp_path):
    with fleet(2, ground_station=[], log_dir=tmp_path / "logs") as f:
        f.step(1.0)
    for name in ("auv1", "auv2"):
        d = tmp_path / "logs" / name
        assert (d / "run.csv").stat().st_size > 0 and (d / "mavlink.tlog").exists() and (d / "can.log").exists()


def test_a_stored_system_id_does_not_override_the_fleets(tmp_path, capsys):
    (tmp_path / "auvemu-2.parm").write_text("MAV_SYS_ID 7\nHSM_BETA 1.5\n")
    with fleet(2, ground_station=[], params=str(tmp_path / "auvemu-{sysid}.parm")) as f:
        assert [emu.vehicle.sysid for emu in f] == [1, 2]
        assert f[1].params["HSM_BETA"] == pytest.approx(1.5)  # the rest of the file is loaded
    assert "auvemu-2.parm: MAV_SYS_ID 7 is not used: the fleet gives this vehicle 2" in capsys.readouterr().err


def test_in_process_buses_are_each_vehicles_own():
    from bridge.bus.canbus import parse_bus_spec

    with Emulator(mavlink=[], bus=parse_bus_spec("virtual:alone")) as alone:
        alone.step(2.1)
        frames = alone.vehicle.can_counters()["frames_received"]
    with fleet(2, ground_station=[], bus=parse_bus_spec("virtual:shared")) as f:
        f.step(2.0)
        assert [v.bus.channel for v in f.plan.vehicles] == ["shared-auv1", "shared-auv2"]
        for emu in f:  # each firmware hears its own three nodes, as many frames as alone, and nobody else's
            assert emu.firmware.health.all_ok
            assert emu.vehicle.can_counters()["frames_received"] == frames


# ---- the survey pair -----------------------------------------------------------------------------

@pytest.mark.slow
def test_two_vehicles_on_parallel_lawnmowers_each_meet_the_single_vehicle_outcome():
    """The single-vehicle target (test_missions.test_lawnmower_in_a_cross_current): every waypoint
    reached, cross-track error RMS within 1 m once on each line; here for both vehicles at once,
    in AUTO, side by side, never closer than their 240 m offset allows."""
    single = run_mission(config.load(mission=MISSIONS / "lawnmower.yaml")).report
    with Fleet(FLEETS / "survey_pair.yaml", base_port=0, ground_station=["udpin:127.0.0.1:0"]) as f:
        assert f.run_missions()
        reports = [mission_report(emu.sim, emu.cfg)[0] for emu in f]
        tracks = []
        for emu in f:
            frame = LocalFrame(f[0].cfg.home_lat_deg, f[0].cfg.home_lon_deg)
            home_n, home_e = frame.to_local(emu.cfg.home_lat_deg, emu.cfg.home_lon_deg)
            tracks.append([(r[11] + home_n, r[12] + home_e) for r in emu.sim.recorder.rows])
    for report in (single, *reports):
        wps = {w["item"]: w for w in report["waypoints"]}
        assert all(w["reached"] for w in wps.values())
        for i in SURVEY_LINES:
            assert wps[i]["cross_track_error_rms_on_line_m"] <= 1.0, (report["mission"], i, wps[i])
        assert report["mission"] == "lawnmower" and report["plant"] == "nps_auv2"
    closest = min(math.dist(a, b) for a, b in zip(*tracks))
    assert closest > 200.0


# ---- refusals ------------------------------------------------------------------------------------

def write(tmp_path, text: str, name: str = "f.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


CLASHES = [
    ("vehicles:\n  - {name: a, sysid: 3}\n  - {name: b, sysid: 3}\n", {},
     "vehicles a (sysid 3) and b (sysid 3): both have system ID 3; every vehicle needs its own system ID"),
    ("vehicles:\n  - {name: a}\n  - {name: a, sysid: 2}\n", {}, "both have name a"),
    ("vehicles:\n  - {name: a, tcp_port: 6000}\n  - {name: b, tcp_port: 6000}\n", {}, "both have TCP port 6000"),
    ("base_port: 6000\nvehicles:\n  - {name: a}\n  - {name: b, tcp_port: 6000}\n", {}, "both have TCP port 6000"),
    ("vehicles:\n  - {name: a, params: x.parm}\n  - {name: b, params: x.parm}\n", {},
     "vehicles a (sysid 1) and b (sysid 2): both have parameter file"),
    ("vehicles:\n  - {name: a}\n  - {name: b}\n", {"params": "same.parm"}, "both have parameter file same.parm"),
    ("vehicles:\n  - {name: a, mission_store: m.plan}\n  - {name: b, mission_store: m.plan}\n", {},
     "both have mission store"),
    ("vehicles:\n  - {name: a, bus: {interface: mcast, channel: 3}}\n  - {name: b, bus: {interface: mcast, "
     "channel: '239.65.82.3'}}\n", {}, "both have CAN channel mcast:"),
    ("vehicles:\n  - {name: a}\n  - {name: b}\n", {"can_log": "can.log"}, "both have CAN log"),
]


@pytest.mark.parametrize("text, kw, message", CLASHES)
def test_a_clash_is_refused_in_one_line_before_anything_opens(tmp_path, monkeypatch, text, kw, message):
    monkeypatch.chdir(tmp_path)
    f = write(tmp_path, text)
    with pytest.raises(config.ConfigError) as e:
        Fleet(f, log_dir=tmp_path / "logs", **kw)
    line = str(e.value)
    assert "\n" not in line and line.startswith(f"{f}: vehicles ") and message in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.yaml"]  # no log, parameter or seed file


def test_the_same_can_channel_on_in_process_buses_is_no_clash(tmp_path):
    f = write(tmp_path, "vehicles:\n  - {name: a, bus: {interface: loopback, channel: x}}\n"
                        "  - {name: b, bus: {interface: loopback, channel: x}}\n")
    with Fleet(f, base_port=0, ground_station=[]) as fl:
        fl.step(1.0)
        assert all(emu.firmware.health.all_ok for emu in fl)


@pytest.mark.parametrize("n", [0, 251, -1])
def test_a_fleet_of_no_vehicles_or_of_more_than_250_is_refused(n):
    with pytest.raises(config.ConfigError, match=rf"^--vehicles {n}: expected a whole number of vehicles from 1 "
                                                 r"to 250$"):
        Fleet(vehicles=n)


@pytest.mark.parametrize("text, message", [
    ("vehicles: []\n", "vehicles: 0 vehicles; expected a list of 1 to 250 vehicles"),
    ("name: x\n", "vehicles: missing; expected a list of 1 to 250 vehicles"),
    ("vehicles: {name: a}\n", "vehicles: {name: a}; expected a list of 1 to 250 vehicles"),
    ("vehicles:\n  - 3\n", "vehicles[0]: 3 is not allowed; expected a mapping"),
    ("vehicles:\n  - {name: a, sysidd: 2}\n", "vehicles[0].sysidd: unknown key (did you mean 'sysid'?)"),
    ("vehicles:\n  - {name: a, sysid: 0}\n", "vehicles[0].sysid: 0 is out of range; expected an integer in [1, 254]"),
    ("vehicles:\n  - {name: 'a b'}\n", "vehicles[0].name: 'a b' is not allowed"),
    ("vehicles:\n  - {name: ../up}\n", "vehicles[0].name: '../up' is not allowed"),
    ("vehicles:\n  - {name: a, plant: {model: boat}}\n", "vehicles[0]: plant.model: 'boat' is not allowed"),
    ("vehicles:\n  - {name: a, autopilot: {mavlink: {system_id: 4}}}\n",
     "vehicles[0]: autopilot.mavlink.system_id 4 differs from the vehicle's sysid 1"),
    ("vehicles:\n  - {name: a, mission: m.yaml, items: []}\n", "vehicles[0]: mission and items"),
    ("base_port: 65000\nvehicles:\n  - {name: a}\n", "base_port: 65000 is out of range"),
    ("colour: red\nvehicles:\n  - {name: a}\n", "colour: unknown key"),
    ("vehicles:\n  - {name: a, mission: nowhere.yaml}\n", "vehicles[0].mission: nowhere.yaml: cannot read"),
    ("vehicles:\n  - {name: a, mission: paper_stp}\n", "vehicles[0].mission: paper_stp: no such mission file, nor a "
                                                       "shipped mission; did you mean 'paper_step'?"),
])
def test_a_bad_fleet_file_is_one_line_naming_the_file(tmp_path, text, message):
    f = write(tmp_path, text)
    with pytest.raises(config.ConfigError) as e:
        Fleet(f)
    assert "\n" not in str(e.value) and str(e.value).startswith(str(f)) and message in str(e.value), str(e.value)


def test_a_fleet_file_names_a_shipped_mission_by_its_name(tmp_path):
    """As the command line does (`auvemu mission paper_step`), wherever the fleet file is."""
    from bridge.files import fleet as fleetfile
    from bridge.files.shipped import shipped

    (v,) = fleetfile.plan(write(tmp_path, "vehicles:\n  - {name: a, mission: paper_step}\n")).vehicles
    assert v.mission == str(shipped("missions", "paper_step.yaml")) and v.cfg.name == "paper_step"


def test_a_fleet_file_with_a_mission_given_as_well_is_refused():
    with pytest.raises(config.ConfigError, match="a fleet file gives each vehicle its mission"):
        Fleet(FLEETS / "survey_pair.yaml", mission=MISSIONS / "lawnmower.yaml")


def test_a_port_in_use_refuses_the_fleet_and_frees_what_it_opened(tmp_path):
    from bridge.mavlink.links import LinkError

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        busy = s.getsockname()[1]
        f = write(tmp_path, f"vehicles:\n  - {{name: a, tcp_port: 0}}\n  - {{name: b, tcp_port: {busy}}}\n")
        with pytest.raises(LinkError) as info:  # the vehicle's port, not a --mavlink nobody gave
            Fleet(f, log_dir=tmp_path / "logs", ground_station=["udpin:127.0.0.1:0"])
        assert str(info.value) == (f"{f}: vehicle b (sysid 2): tcpin:127.0.0.1:{busy}: cannot listen on "
                                   f"127.0.0.1:{busy}: Address already in use")
    assert not (tmp_path / "logs").exists()


def test_a_bad_ground_station_in_the_fleet_file_is_blamed_on_its_key(tmp_path):
    """The file's `ground_station:` named as the file's key (not as a --mavlink nobody gave); a
    --mavlink given on the command line replaces it and is named as itself. One line, exit 2."""
    import subprocess
    import sys

    from bridge.files import fleet as fleetfile
    from bridge.mavlink.links import FORMS, LinkError

    text = (FLEETS / "trio.yaml").read_text().replace("ground_station: udpout:127.0.0.1:14550",
                                                      "ground_station: nowhere")
    assert "ground_station: nowhere" in text
    f = write(tmp_path, text.replace("base_port: 5760", "base_port: 0"), "F.yaml")
    expected = f"{f}: ground_station: 'nowhere': expected a pymavlink connection string: {FORMS}"
    with pytest.raises(LinkError) as info:
        Fleet(plan=fleetfile.plan(f), log_dir=tmp_path / "logs")
    assert str(info.value) == expected
    assert not (tmp_path / "logs").exists()

    def run(*more):
        return subprocess.run([sys.executable, "-m", "bridge.cli", "run", "--fleet", str(f), "--duration", "1",
                               "--lockstep", "--params", "none", "--mission-store", "none", *more],
                              capture_output=True, text=True, cwd=tmp_path, timeout=120)

    r = run()
    assert (r.returncode, r.stderr) == (2, f"auvemu: error: {expected}\n")
    r = run("--mavlink", "udpout:127.0.0.1")
    assert (r.returncode, r.stderr) == (2, "auvemu: error: --mavlink udpout:127.0.0.1: expected HOST:PORT after "
                                           "udpout:, PORT 0 to 65535, e.g. udpout:127.0.0.1:14550\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["F.yaml"]  # nothing written


def test_the_shipped_fleet_files_load():
    from bridge.files import fleet as fleetfile

    names = {}
    for path in sorted(FLEETS.glob("*.yaml")):
        plan = fleetfile.plan(path)
        names[path.stem] = [(v.name, v.sysid, v.tcp_port) for v in plan.vehicles]
    assert names["trio"] == [("auv1", 1, 5760), ("auv2", 2, 5770), ("auv3", 3, 5780)]
    assert names["survey_pair"] == [("alpha", 1, 5760), ("bravo", 2, 5770)]


# ---- the router under hostile input ---------------------------------------------------------------

def test_the_router_routes_hostile_input_as_an_independent_reading_says_and_never_fails():
    """Valid, mutated, random-payload and garbage packets (the MAVLink fuzzer's generators), with
    targets among the fleet's systems, 0, and systems nobody has, fed to the shared endpoint of
    three vehicles: the router's counts equal those of an independent reading of the same bytes
    (a parser of its own, and the routing rule as the docs state it), each vehicle is handed
    exactly the packets for it, and no vehicle's loop fails."""
    import random

    from bridge.mavlink.links import _MAVLink
    from bridge.tools.fuzz.mavlink_gen import FuzzLink, MavGen

    wire = FuzzLink(0, 0)
    with Fleet(vehicles=3, base_port=0, ground_station=[wire]) as f:
        f.step(0.1)
        handed = {emu.vehicle.sysid: 0 for emu in f}
        for view in f.shared[0].views.values():
            def counted(view=view, poll=view.poll):
                got = poll()
                handed[view._ids[0]] += len(got)
                return got
            view.poll = counted
        gen = MavGen(random.Random(14), f[1].vehicle)  # targets about system 2: 2, 0, 3, 255, any
        oracle = _MAVLink(None, srcSystem=0, srcComponent=0)
        oracle.robust_parsing = True
        expect = {"to_one": 0, "to_all": 0, "no_such_system": 0}
        per = {1: 0, 2: 0, 3: 0}
        for i in range(3000):
            r = gen.rng.random()
            data = (gen.handled_packet(None) if r < 0.6 else gen.any_packet(None) if r < 0.8 else
                    gen.mutate(gen.handled_packet(None)) if r < 0.95 else gen.garbage())
            wire.feed(data)
            for msg in oracle.parse_buffer(data) or []:
                kind = msg.get_type()
                if kind == "BAD_DATA" or kind.startswith("UNKNOWN_"):
                    continue
                target = getattr(msg, "target_system", None)
                if target is None and kind == "MANUAL_CONTROL":
                    target = msg.target
                if not target:
                    expect["to_all"] += 1
                    for k in per:
                        per[k] += 1
                elif target in per:
                    expect["to_one"] += 1
                    per[target] += 1
                else:
                    expect["no_such_system"] += 1
            if i % 20 == 19:
                f.step(0.02)
        f.step(0.1)
        r = f.routing()
        assert {k: r[k] for k in expect} == expect
        assert expect["to_one"] > 500 and expect["to_all"] > 100 and expect["no_such_system"] > 100
        assert r["packets"] == r["to_one"] + r["to_all"] + r["no_such_system"] + r["bad_data"] + r["unknown_ids"]
        assert handed == per
        for emu in f:
            assert emu.vehicle.counters.handler_errors == 0
            assert math.isfinite(emu.firmware.status.rudder_cmd_rad)
            assert emu.now_s == pytest.approx(f.now_s)


def test_a_vehicles_task_over_budget_is_the_fleets_overrun_on_its_status_line_and_record():
    """Regression: a vehicle's console said `Loop behind real time: 1 task overrun` while the fleet's
    line still said `loop 50 Hz ok` (it counted only the fleet clock's own late ticks)."""
    from autopilot.scheduler import WallClock
    from bridge.cli import console

    wall = FakeWall()  # advanced only by the loop's sleeps and the slow task
    with Fleet(vehicles=2, base_port=0, ground_station=["udpin:127.0.0.1:0"], speedup=1.0) as f:
        f.scheduler.clock = WallClock(1.0, sleep=wall.sleep, now=wall.now)
        for emu in f.vehicles:
            emu.sim.scheduler.clock.now = wall.now
        slow_tick = [75]

        def slow(now_s: float) -> None:
            if round(now_s * 50) == slow_tick[0]:
                wall.t += 0.008  # within the 20 ms period, over the 5 ms budget: not a late tick

        f.vehicles[1].add_task(Task("slow", 50, slow, budget_s=0.005))
        f.step(1.0)
        assert f.overruns == 0 and "loop 50 Hz ok" in console._fleet_line(f)
        f.step(1.0)
        assert f.scheduler.late_ticks == 0 and f.task_overruns == 1 and f.overruns == 1
        assert "loop 50 Hz 1 overrun " in console._fleet_line(f) and f.status()["overruns"] == 1
        record = f.realtime_summary()
        assert (record["overruns"], record["task_overruns"], record["late_ticks"]) == (1, 1, 0)
        assert record["budgets"]["slow"] == {"max_ms": 8.0, "budget_ms": 5.0, "overruns": 1, "vehicle": "auv2"}
        assert console._loop_summary(record).startswith("loop 100 ticks, 1 overrun (0 late ticks, 1 task over budget)")
