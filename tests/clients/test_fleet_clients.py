"""A fleet of three (`auvemu run --vehicles 3`) against real clients, as the issue's target says:
MAVSDK (the C++ library) on the one shared UDP port discovers three autopilots, and a pymavlink
script on vehicle 2's own TCP port switches it to GUIDED, arms it and turns it 45°; vehicle 2
reaches the heading, vehicles 1 and 3 never move their rudders. The vehicles run paced in their
own process (these clients keep wall-clock time-outs); the outcome is judged on each vehicle's
full-rate log afterwards, in simulated time. Free ports throughout (--base-port 0: each vehicle
any free TCP port, printed at start), never 14550 or 5760."""

from __future__ import annotations

import csv
import os
import re
import socket
import time

import pytest

from realclients import Inbox, Vehicle, free_port

pytestmark = pytest.mark.timeout(240)


def run_log(path) -> dict:
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: [float(r[k]) for r in rows] for k in ("t_s", "heading_deg", "setpoint_deg", "rudder_cmd_deg",
                                                     "rudder_deg")}


def test_mavsdk_sees_three_autopilots_and_a_script_turns_vehicle_two_alone(tmp_path):
    os.environ["MAVLINK20"] = "1"
    from mavsdk import ComponentType, Configuration, Mavsdk
    from pymavlink import mavutil

    udp = free_port(socket.SOCK_DGRAM)
    fleet = Vehicle(tmp_path, "--vehicles", "3", "--base-port", "0", "--mavlink", f"udpout:127.0.0.1:{udp}",
                    speedup=2.0, duration=400.0, ready="auvemu: fleet", params="vehicle-{sysid}.parm",
                    store="mission-{sysid}.plan")
    tcp = {}
    for line in fleet.banner:
        found = re.match(r"auvemu: vehicle (\S+): system (\d+), component 1, on tcpin:127\.0\.0\.1:(\d+), udpout:127\.0\.0\.1:(\d+)", line)
        if found:
            assert int(found.group(4)) == udp  # every vehicle on the one shared endpoint
            tcp[int(found.group(2))] = int(found.group(3))
    assert sorted(tcp) == [1, 2, 3] and len(set(tcp.values())) == 3
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        new = Inbox()
        sdk.subscribe_on_new_system(lambda _: new.append(1))
        assert sdk.add_any_connection(f"udpin://127.0.0.1:{udp}") == 0

        new.wait(lambda items: len(items) >= 3, 30.0, "three systems")
        autopilots = {s.get_system_id() for s in sdk.get_systems() if s.has_autopilot()}
        assert autopilots == {1, 2, 3}

        # the script, on vehicle 2's own port
        v2 = mavutil.mavlink_connection(f"tcp:127.0.0.1:{tcp[2]}", source_system=254, source_component=190,
                                        dialect="all")
        hb = v2.wait_heartbeat(timeout=10)
        assert hb is not None and v2.target_system == 2

        def command(cmd, *p):
            v2.mav.command_long_send(2, 1, cmd, 0, *(list(p) + [0] * (7 - len(p))))
            ack = v2.recv_match(type="COMMAND_ACK", condition=f"COMMAND_ACK.command=={cmd}", blocking=True,
                                timeout=10)
            assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED, ack
            assert ack.get_srcSystem() == 2

        command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 4)  # GUIDED
        command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        command(mavutil.mavlink.MAV_CMD_CONDITION_YAW, 45, 0, 1, 1)  # 45° clockwise, relative
        settled_since = None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            m = v2.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=5)
            assert m is not None and m.get_srcSystem() == 2
            near = abs((m.hdg / 100.0 - 45.0 + 180) % 360 - 180) < 1.0
            settled_since = (settled_since or m.time_boot_ms) if near else None
            # twenty simulated seconds: with the realistic sensors a 45° turn overshoots by about 1 %
            # and comes back slowly while the filter's gyro bias converges after boot (measured in
            # lockstep, seeds 1-6, the worst error in five seconds from 18 s after the command
            # 0.32-0.49°, from 25 s 0.27-0.35°, from 30 s 0.21-0.26°; ten seconds near gave 0.51° in CI)
            if settled_since is not None and m.time_boot_ms - settled_since > 20_000:
                break
        else:
            raise AssertionError("vehicle 2 never held 45°")
        v2.close()
    finally:
        sdk.destroy()
        out = fleet.stop()
    logs = {sysid: run_log(tmp_path / "logs" / f"auv{sysid}" / "run.csv") for sysid in (1, 2, 3)}
    two = logs[2]
    sp = two["setpoint_deg"][-1]  # 45° from the heading it had when the command came (about north)
    assert abs(sp - 45.0) < 1.0
    assert max(abs(h - sp) for h in two["heading_deg"][-250:]) < 0.5  # held, its last five simulated seconds
    assert max(abs(x) for x in two["rudder_cmd_deg"]) > 1.0  # it turned with its rudder
    for sysid in (1, 3):  # never armed: the rudder never moved
        assert max(abs(x) for x in logs[sysid]["rudder_cmd_deg"]) == 0.0
        assert max(abs(x) for x in logs[sysid]["rudder_deg"]) == 0.0
        assert len(logs[sysid]["t_s"]) == pytest.approx(len(two["t_s"]), abs=2)  # one clock for the three
    modes = re.findall(r"^ +[\d.]+ s  (\S+) +INFO +Mode GUIDED$", out, re.M)  # each text carries its vehicle's name
    assert modes == ["auv2"]
    assert sorted(p.name for p in tmp_path.glob("vehicle-*.parm.seed")) == [f"vehicle-{i}.parm.seed" for i in (1, 2, 3)]
