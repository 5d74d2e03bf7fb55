"""The firmware behind a real DroneCAN bus: targets with the bus in the loop, its delay, node faults
(detection time and rudder response), hostile traffic, frame logs read by pydronecan, and the
plant and the autopilot as two processes over python-can-remote."""

from __future__ import annotations

import json
import random
import socket
import subprocess
import sys
import time

import can
import pytest

from bridge.files import config
from bridge.bus.canbus import BusSpec, open_bus, parse_bus_spec
from bridge.harness.runner import run_mission
from bridge.harness.sim import Simulation
from conftest import DEFAULT_RUDDER, PAPER_STEP, ROOT, run

HOSMC = {"autopilot__controller": "hosmc"}


def bus_leg(**ov):
    return run(PAPER_STEP, bus__interface="virtual", **ov).legs[0]


@pytest.mark.parametrize("plant", ["linear", "nps_auv2"])
@pytest.mark.parametrize("rate", [50, 100])
def test_core_targets_hold_with_the_bus_in_the_loop(plant, rate):
    ov = DEFAULT_RUDDER if plant == "nps_auv2" else {}
    ov = {k.replace(".", "__"): v for k, v in ov.items()}
    m = bus_leg(plant__model=plant, autopilot__rate_hz=rate, **HOSMC, **ov)
    if plant == "linear":
        assert m["settling_time_2pct_s"] <= 13.0 and m["overshoot_pct"] <= 2.0
        assert m["rudder_total_variation_deg"] <= 3.6 and m["rudder_hf_power_share"] <= 0.01
    else:
        assert m["settling_time_2pct_s"] <= 14.0
    assert abs(m["steady_state_error_deg"]) <= 0.01


def test_the_papers_laws_behave_the_same_over_the_bus():
    sat = bus_leg(autopilot__controller="hosmc_paper", autopilot__hosmc_paper__switching="sat")
    assert sat["settling_time_2pct_s"] <= 16.0 and sat["rudder_total_variation_deg"] <= 4.0
    sign = bus_leg(autopilot__controller="hosmc_paper", autopilot__hosmc_paper__switching="sign")
    assert sign["steady_state_error_deg"] == pytest.approx(0.17, rel=0.15)


def test_the_bus_adds_no_delay_in_process():
    """A rudder command computed at tick k reaches the servo in tick k: with an ideal rudder the
    plant's rudder over [t_k, t_k+1) is the command of tick k, to float16 resolution. The memory
    bus (no framing) and the CAN bus give the same trajectory."""
    mem = run(PAPER_STEP, bus__interface="memory", **HOSMC)
    can_ = run(PAPER_STEP, bus__interface="virtual", **HOSMC)
    a, b = mem.columns, can_.columns
    cmd, actual = b["rudder_cmd_deg"], b["rudder_deg"]
    # the log holds the state at t_k (before integration), so the rudder applied over tick k shows at k+1
    assert max(abs(x - y) for x, y in zip(cmd[:-1], actual[1:])) < 30 * 2 ** -11  # float16 of a ±1 UNITLESS
    assert max(abs(x - y) for x, y in zip(a["heading_deg"], b["heading_deg"])) < 1e-3


def fault_run(tmp_path, events: str, rate: int = 50, **ov):
    text = PAPER_STEP.read_text() + f"events:\n{events}"
    p = tmp_path / "fault.yaml"
    p.write_text(text)
    ov = {"autopilot.controller": "hosmc", "autopilot.rate_hz": rate, "bus.interface": "virtual",
          **{k.replace("__", "."): v for k, v in ov.items()}}
    cfg = config.load(mission=p, overrides=ov)
    with Simulation(cfg) as sim:
        sim.run_mission()
    return sim


def event_time(sim, text: str, after: float = -1.0) -> float:
    times = [e.t for e in sim.firmware.events if text in e.text and e.t > after]
    assert times, [e.text for e in sim.firmware.events]
    return times[0]


def rudder_between(sim, t0: float, t1: float):
    c = sim.recorder.columns()
    return [r for t, r in zip(c["t_s"], c["rudder_cmd_deg"]) if t0 - 1e-9 <= t < t1 - 1e-9]


@pytest.mark.parametrize("node, node_id, period_s", [("servo", 20, 0.02), ("nav", 40, 0.02), ("esc", 30, 0.1)])
def test_a_silent_node_is_detected_the_rudder_goes_neutral_and_recovers(tmp_path, node, node_id, period_s):
    sim = fault_run(tmp_path, f"  - {{at_s: 20, node: {{name: {node}, silent: true}}}}\n"
                              f"  - {{at_s: 21, node: {{name: {node}, silent: false}}}}\n")
    role = {"servo": "rudder", "nav": "nav", "esc": "esc"}[node]
    lost = event_time(sim, f"{role} node {node_id} lost")
    # last heard one period before 20 s; lost at the first tick more than FS_MISSED = 3 periods later
    assert lost == pytest.approx(20.0 - period_s + 3 * period_s + 0.02, abs=1e-9)
    assert set(rudder_between(sim, lost, 21.0)) == {0.0}  # neutral while lost
    assert event_time(sim, f"{role} node {node_id} OK", after=lost) == pytest.approx(21.0, abs=1e-9)
    assert not sim.firmware.status.node_failsafe  # cleared after recovery
    assert sim.recorder.columns()["heading_deg"][-1] == pytest.approx(2.0, abs=0.05)


def test_detection_time_is_three_missed_periods(tmp_path):
    """At 50 Hz the servo's Status is due every 20 ms: silent from 20.00 s, last seen at 19.98 s,
    it is declared lost at the tick where more than 3 × 20 ms have passed: 20.06 s."""
    sim = fault_run(tmp_path, "  - {at_s: 20, node: {name: servo, data_silent: true}}\n")
    assert event_time(sim, "rudder node 20 lost") == pytest.approx(20.06, abs=1e-9)
    sim100 = fault_run(tmp_path, "  - {at_s: 20, node: {name: servo, data_silent: true}}\n", rate=100)
    assert event_time(sim100, "rudder node 20 lost") == pytest.approx(20.03, abs=1e-9)


def test_hold_action_keeps_the_last_rudder(tmp_path):
    sim = fault_run(tmp_path, "  - {at_s: 2, node: {name: nav, data_silent: true}}\n",
                    autopilot__failsafe__node_loss_action="hold")
    lost = event_time(sim, "nav node 40 lost")
    held = rudder_between(sim, lost, lost + 5)
    assert len(set(held)) == 1 and held[0] != 0.0
    c = sim.recorder.columns()
    before = [r for t, r in zip(c["t_s"], c["rudder_cmd_deg"]) if t < lost - 1e-9][-1]
    assert held[0] == before


def test_node_status_error_is_a_failure(tmp_path):
    sim = fault_run(tmp_path, "  - {at_s: 20.5, node: {name: servo, health: error}}\n"
                              "  - {at_s: 25.5, node: {name: servo, health: ok}}\n")
    lost = event_time(sim, "rudder node 20 lost: reports health ERROR")
    assert 20.5 <= lost <= 21.0 + 1e-9  # the next NodeStatus (1 Hz) carries it
    assert set(rudder_between(sim, lost, 25.5)) == {0.0}
    assert 25.5 <= event_time(sim, "rudder node 20 OK", after=lost) <= 26.0 + 1e-9


def test_node_status_silence_is_detected_after_its_timeout(tmp_path):
    """Data keeps flowing, NodeStatus stops: lost FS_NODE_TIMEOUT (3 s) after the last one."""
    sim = fault_run(tmp_path, "  - {at_s: 10.5, node: {name: esc, status_silent: true}}\n")
    lost = event_time(sim, "esc node 30 lost: no NodeStatus for 3 s")
    assert lost == pytest.approx(13.02, abs=1e-9)  # last NodeStatus at 10 s


def test_arming_is_refused_while_a_node_is_missing(tmp_path):
    sim = fault_run(tmp_path, "  - {at_s: 0, node: {name: servo, silent: true}}\n")
    assert not sim.firmware.armed
    assert set(sim.recorder.columns()["rudder_cmd_deg"]) == {0.0}


def drive_with_injection(inject, ticks=1500):
    cfg = config.load(mission=PAPER_STEP, overrides={"autopilot.controller": "hosmc", "autopilot.rate_hz": 50,
                                                      "bus.interface": "virtual"})
    with Simulation(cfg) as sim:
        rogue = open_bus(BusSpec("virtual"), sim.can_channel)
        sim.start_mission()
        for k in range(ticks):
            inject(rogue, k)
            sim.scheduler.step()
        rogue.shutdown()
        return sim.recorder.columns()["rudder_cmd_deg"], sim.firmware.port.counters, sim.scheduler.tick


def test_corrupt_frames_foreign_traffic_and_a_flood_do_not_change_the_rudder():
    clean, _, _ = drive_with_injection(lambda bus, k: None)
    rng = random.Random(3)

    def hostile(bus, k):
        # ~ line rate at 50 Hz: 154 frames per tick of garbage, foreign nodes and foreign types
        for _ in range(50):
            bus.send(can.Message(arbitration_id=rng.getrandbits(29), data=rng.randbytes(rng.randrange(9))))
        for _ in range(52):  # actuator Status and nav frames from node 99, CRC-broken nav from node 40
            bus.send(can.Message(arbitration_id=(16 << 24) | (1011 << 8) | 99, data=rng.randbytes(8)))
            bus.send(can.Message(arbitration_id=(16 << 24) | (2000 << 8) | 40, data=rng.randbytes(7) + b"\x80"))

    dirty, counters, ticks = drive_with_injection(hostile)
    assert ticks == 1500
    assert list(dirty) == list(clean)
    assert counters.frames_received > 1500 * 150


def read_log_with_pydronecan(path):
    """Reassemble the log's transfers by their tail bytes and let pydronecan decode them."""
    from dronecan.transport import Frame as PyFrame
    from dronecan.transport import Transfer as PyTransfer

    partial: dict[int, list] = {}
    seen = []
    for msg in can.LogReader(str(path)):
        tail = msg.data[-1]
        frames = partial.setdefault(msg.arbitration_id, [])
        if tail & 0x80:
            frames.clear()
        frames.append(PyFrame(message_id=msg.arbitration_id, data=bytes(msg.data)))
        if tail & 0x40:
            t = PyTransfer()
            t.from_frames(frames)
            seen.append((msg.arbitration_id & 0x7F, t.payload._type.full_name, t.payload))
            partial.pop(msg.arbitration_id)
    return seen


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf", ".csv"])
def test_can_log_is_readable_by_python_can_and_pydronecan(tmp_path, suffix):
    path = tmp_path / f"frames{suffix}"
    cfg = config.load(mission=PAPER_STEP, overrides={"autopilot.controller": "hosmc", "duration_s": 2.0,
                                                      "autopilot.rate_hz": 50})
    run_mission(cfg, can_log=str(path), bus=parse_bus_spec("virtual"))
    frames = list(can.LogReader(str(path)))
    assert frames[0].timestamp == 0.0 and frames[-1].timestamp == pytest.approx(1.98, abs=1e-9)
    if suffix != ".log":
        return
    seen = read_log_with_pydronecan(path)
    cmds = [p for src, name, p in seen if name == "uavcan.equipment.actuator.ArrayCommand" and src == 10]
    status = [p for src, name, p in seen if name == "uavcan.equipment.actuator.Status" and src == 20]
    navs = [p for src, name, p in seen if name == "uavcan.navigation.GlobalNavigationSolution" and src == 40]
    assert len(cmds) == len(status) == len(navs) == 100
    assert all(c.commands[0].actuator_id == 1 and c.commands[0].command_type == 0 for c in cmds)
    assert any(abs(c.commands[0].command_value) > 0.01 for c in cmds)


def test_every_transfer_goes_at_the_priority_ardupilot_gives_it(tmp_path):
    """The priorities on the wire (the CAN ID's top five bits), per sender and transfer, against
    ArduPilot's: AP_DroneCAN::init (act_out_array HIGH = 8, esc_raw HIGH - 1, node_status LOWEST
    = 31), its GetNodeInfo client's libcanard default (MEDIUM = 16, canard/publisher.h), a
    response at its request's priority (canard/service_server.h), and AP_Periph's peripherals
    (node_status_pub and their Status messages LOW = 24)."""
    path = tmp_path / "frames.log"
    cfg = config.load(mission=PAPER_STEP, overrides={"duration_s": 3.0, "autopilot.rate_hz": 50})
    run_mission(cfg, can_log=str(path), bus=parse_bus_spec("virtual"))
    seen: dict[tuple, set[int]] = {}
    for f in can.LogReader(str(path)):
        cid = f.arbitration_id
        if (cid >> 7) & 1:  # a service transfer: (source, service ID, request?)
            key = (cid & 0x7F, "service", (cid >> 16) & 0xFF, bool((cid >> 15) & 1))
        else:
            key = (cid & 0x7F, "message", (cid >> 8) & 0xFFFF)
        seen.setdefault(key, set()).add(cid >> 24)
    want = {
        (10, "message", 341): {31}, (10, "message", 1010): {8}, (10, "message", 1030): {7},  # the autopilot
        (10, "service", 1, True): {16},  # its GetNodeInfo requests
        (20, "message", 341): {24}, (30, "message", 341): {24}, (40, "message", 341): {24},  # AP_Periph nodes
        (20, "message", 1011): {24}, (30, "message", 1034): {24}, (40, "message", 2000): {16},
        (20, "service", 1, False): {16}, (30, "service", 1, False): {16}, (40, "service", 1, False): {16},
    }
    assert seen == want


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.timeout(240)
def test_plant_and_autopilot_as_two_processes_over_python_can_remote(tmp_path):
    port = free_port()
    server = subprocess.Popen([sys.executable, "-m", "can_remote", "-i", "virtual", "-c", "hil", "-H", "127.0.0.1",
                               "-p", str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        # wait for the server's socket by connecting, not by sleeping
        for _ in range(200):
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.1).close()
                break
            except OSError:
                server.poll()
                assert server.returncode is None, server.stderr.read()
                time.sleep(0.05)  # noqa: the server process needs wall time to start; no simulated clock here
        url = f"remote:ws://127.0.0.1:{port}/"
        common = ["--mission", str(PAPER_STEP), "--controller", "hosmc", "--rate", "50", "--can", url, "--lockstep",
                  "--json"]
        ap = subprocess.Popen([sys.executable, "-m", "bridge.cli", "autopilot", *common], cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        plant = subprocess.run([sys.executable, "-m", "bridge.cli", "plant", *common, "--can-log",
                                str(tmp_path / "hil.log")], cwd=ROOT, capture_output=True, text=True, timeout=200)
        ap_out, ap_err = ap.communicate(timeout=60)
        assert plant.returncode == 0, plant.stderr
        assert ap.returncode == 0, ap_err
    finally:
        server.kill()
        server.wait()
    split = json.loads(plant.stdout)
    auto = json.loads(ap_out)
    assert auto["armed"] and auto["mode"] == "AUTO"
    assert split["bus"]["lockstep_waits_timed_out"] == 0
    in_process = run(PAPER_STEP, autopilot__controller="hosmc", autopilot__rate_hz=50, bus__interface="virtual").legs[0]
    (leg,) = split["legs"]
    assert leg["settling_time_2pct_s"] == pytest.approx(in_process["settling_time_2pct_s"], abs=0.021)
    assert leg["rudder_total_variation_deg"] == pytest.approx(in_process["rudder_total_variation_deg"], rel=0.01)
    assert abs(leg["steady_state_error_deg"]) <= 0.01
    logged = list(can.LogReader(str(tmp_path / "hil.log")))
    assert len(logged) > 2500 * 17
    # every frame is logged at simulated time, the received ones too (python-can-remote stamps them
    # with the host's epoch time): 0 … 60 s of the mission, on the 50 Hz tick grid, in order
    stamps = [m.timestamp for m in logged]
    received = [m.timestamp for m in logged if m.arbitration_id & 0x7F == 10]  # from the autopilot
    assert len(received) > 3000 and max(stamps) <= 60.0 + 1e-9 and stamps == sorted(stamps)
    assert all(abs(t * 50 - round(t * 50)) < 1e-6 for t in received)
