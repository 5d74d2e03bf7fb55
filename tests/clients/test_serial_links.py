"""Serial links as a HIL bench has them, on pseudo-terminals joined as a wire (realclients.PtyWire):
`auvemu run --mavlink serial:DEVICE:BAUD` (and pymavlink's `DEVICE:BAUD`) flown by pymavlink over
its own serial port; `auvemu plant` and `auvemu autopilot --can slcan:DEVICE` on python-can's slcan
at both ends, pydronecan on the same bus seeing every node. Paced runs (the wall-clock wait of
these clients is what realclients.py allows)."""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import time

import pytest

pytest.importorskip("serial")

from realclients import PtyWire, Vehicle  # noqa: E402

pytestmark = [pytest.mark.timeout(240),
              pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs pseudo-terminals")]


@pytest.mark.parametrize("form", ["serial:{path}:57600", "{path}:57600"])
def test_pymavlink_flies_the_vehicle_and_reads_a_parameter_over_a_serial_port(tmp_path, form):
    from pymavlink import mavutil

    M = mavutil.mavlink
    wire = PtyWire(2)
    v = Vehicle(tmp_path, "--mavlink", form.format(path=wire.paths[0]), speedup=4.0, duration=600.0)
    gcs = mavutil.mavlink_connection(wire.paths[1], baud=57600, source_system=255, source_component=190,
                                     dialect="all")
    try:
        hb = gcs.wait_heartbeat(timeout=15)
        assert hb is not None and (hb.get_srcSystem(), hb.autopilot) == (1, M.MAV_AUTOPILOT_GENERIC)
        gcs.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        for command, params in ((M.MAV_CMD_DO_SET_MODE, (1, 4)), (M.MAV_CMD_COMPONENT_ARM_DISARM, (1,)),
                                (M.MAV_CMD_CONDITION_YAW, (90, 10))):
            gcs.mav.command_long_send(1, 1, command, 0, *params, *[0] * (7 - len(params)))
            ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=10)
            assert (ack.command, ack.result) == (command, M.MAV_RESULT_ACCEPTED)
        deadline = time.monotonic() + 60
        heading = None
        while time.monotonic() < deadline:
            gcs.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            m = gcs.recv_match(type="VFR_HUD", blocking=True, timeout=2)
            heading = m.heading if m is not None else heading
            if heading is not None and abs(heading - 90) <= 2:
                break
        assert heading is not None and abs(heading - 90) <= 2, f"the vehicle never turned to 090 (at {heading})"
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
        assert hb.custom_mode == 4 and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        gcs.mav.param_request_read_send(1, 1, b"LOOP_RATE_HZ", -1)
        pv = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=10)
        assert pv.param_id == "LOOP_RATE_HZ" and struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 50
    finally:
        gcs.close()
        v.stop()
        wire.close()
    assert wire.carried[0] > 0 and wire.carried[1] > 0


@pytest.mark.parametrize("url", ["serial:/dev/auvemu-no-such-port:57600", "/dev/auvemu-no-such-port:57600",
                                 "serial:/dev/ttyS0:fast"])
def test_a_serial_port_that_cannot_be_opened_is_refused_in_one_line(tmp_path, url):
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "run", "--lockstep", "--duration", "1", "--params",
                        "none", "--mission-store", "none", "--mavlink", url], capture_output=True, text=True,
                       cwd=tmp_path, timeout=60)
    assert r.returncode == 2
    (line,) = r.stderr.splitlines()
    assert line.startswith(f"auvemu: error: --mavlink {url}: ") and ("cannot open" in line or "baud rate" in line), line


def test_plant_and_autopilot_on_slcan_adapters_fly_and_pydronecan_on_the_bus_sees_every_node(tmp_path):
    """Three slcan adapters on one CAN bus (PtyWire: the frames each is told to send reach the
    others): `auvemu autopilot` on one, `auvemu plant` on another, both through python-can's slcan,
    and pydronecan on the third through its own SLCAN driver (the DroneCAN GUI tool's; its
    python-can driver cannot run on python-can's slcan, which has no flush_tx_buffer): its
    NodeMonitor finds the four nodes with their GetNodeInfo, and the autopilot's ArrayCommand
    and the nodes' data cross the bus."""
    import random

    import dronecan
    from dronecan.app.node_monitor import NodeMonitor
    from dronecan.driver.slcan import SLCAN

    wire = PtyWire(3, slcan=True)
    procs = [subprocess.Popen([sys.executable, "-m", "bridge.cli", side, "--can", f"slcan:{path}", "--speedup", "1",
                               "--duration", "20", "--mission", "paper_step", "--rate", "50"], cwd=tmp_path,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for side, path in (("autopilot", wire.paths[0]), ("plant", wire.paths[1]))]
    node = dronecan.node.Node(SLCAN(wire.paths[2], bitrate=1_000_000), node_id=random.randrange(100, 126))
    monitor = NodeMonitor(node)
    names = {10: "org.auvemu.autopilot", 20: "org.auvemu.servo", 30: "org.auvemu.esc", 40: "org.auvemu.nav"}
    seen: dict[str, int] = {}

    def count(event) -> None:
        seen[event.transfer.source_node_id, type(event.message).__name__] = \
            seen.get((event.transfer.source_node_id, type(event.message).__name__), 0) + 1

    for kind in (dronecan.uavcan.equipment.actuator.ArrayCommand, dronecan.uavcan.equipment.actuator.Status,
                 dronecan.uavcan.navigation.GlobalNavigationSolution):
        node.add_handler(kind, count)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (all(monitor.exists(i) and monitor.get(i).info is not None
                                                       for i in names) and len(seen) >= 3):
            node.spin(0.05)
        for i, name in names.items():
            assert monitor.exists(i) and monitor.get(i).info is not None, f"pydronecan never saw node {i}"
            assert monitor.get(i).info.name.decode() == name
        assert {key[0] for key in seen} == {10, 20, 40}
    finally:
        node.close()
        outs = []
        for p in procs:
            try:
                outs.append(p.communicate(timeout=90)[0])
            finally:
                if p.poll() is None:
                    p.kill()
        wire.close()
    for p, out in zip(procs, outs):
        assert p.returncode == 0, out[-3000:]
    autopilot = json.loads(outs[0][outs[0].index("{"):])
    assert autopilot["armed"] and autopilot["mode"] == "AUTO"  # the paper's 2° step, flown over the adapters
    assert abs(autopilot["heading_deg"] - 2.0) < 0.5, autopilot["heading_deg"]
    assert wire.carried[0] > 0 and wire.carried[1] > 0 and wire.carried[2] > 0


@pytest.mark.parametrize("command, why", [
    ("plant", "cannot open the bus: No such file or directory"),
    ("autopilot", "cannot open the bus: No such file or directory"),
    ("run", "one serial adapter cannot carry both halves of a vehicle in one process"),
])
def test_an_slcan_port_that_cannot_serve_is_refused_in_one_line(tmp_path, command, why):
    extra = ["--params", "none", "--mission-store", "none"] if command == "run" else []
    r = subprocess.run([sys.executable, "-m", "bridge.cli", command, "--lockstep", "--duration", "1",
                        "--can", "slcan:/dev/auvemu-no-such-port", *extra], capture_output=True, text=True,
                       cwd=tmp_path, timeout=60)
    assert r.returncode == 2
    (line,) = r.stderr.splitlines()
    assert line.startswith("auvemu: error: --can slcan:/dev/auvemu-no-such-port: ") and why in line, line
    assert not list(tmp_path.iterdir())  # nothing written
