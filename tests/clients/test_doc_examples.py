"""The documentation's client examples, run as a user would copy them, against `auvemu run`: the
README quickstart's pymavlink script and docs/ground-stations.md's MAVSDK snippet. These clients
keep wall-clock time (their own sleeps and time-outs), so the vehicle runs paced as a separate
process, as in test_real_clients.py; every wait here is on a process or a line."""

from __future__ import annotations

import re
import socket
import subprocess
import sys

import pytest

from conftest import IDEAL_SENSORS_YAML, ROOT
from realclients import Console, Vehicle, free_port

pytestmark = pytest.mark.timeout(240)


def python_blocks(doc: str) -> list[str]:
    return [b.split("```", 1)[0] for b in (ROOT / doc).read_text().split("```python\n")[1:]]


def substituted(code: str, old: str, new: str) -> str:
    assert code.count(old) == 1, old
    return code.replace(old, new)


def test_the_readme_quickstart_script_flies_the_vehicle_and_its_heartbeats_arm_the_failsafe(tmp_path):
    (script,) = python_blocks("README.md")
    port = free_port()
    code = substituted(script, "tcp:127.0.0.1:5760", f"tcp:127.0.0.1:{port}")
    code = substituted(code, "range(70)", "range(18)")  # 18 of its seconds are 72 of the vehicle's
    v = Vehicle(tmp_path, "--mavlink", f"tcpin:127.0.0.1:{port}", speedup=4.0, duration=100.0)
    try:
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=120)
        assert r.returncode == 0, r.stderr
        v.proc.wait(timeout=120)  # the vehicle runs on to its --duration, without the script
    finally:
        out = v.stop()
    lines = r.stdout.splitlines()
    assert lines[:3] == ["MAV_CMD_DO_SET_MODE MAV_RESULT_ACCEPTED", "MAV_CMD_COMPONENT_ARM_DISARM MAV_RESULT_ACCEPTED",
                         "MAV_CMD_CONDITION_YAW MAV_RESULT_ACCEPTED"]
    headings = [int(re.fullmatch(r" ?\d+ s  heading (\d+)°", line).group(1)) for line in lines[3:]]
    assert len(headings) == 18
    # from rest (as SITL starts) the turn gathers pace with the speed: on 090° after about 60 s
    assert headings[0] < 45 and 80 <= headings[-1] <= 95
    assert "INFO      Armed" in out and " GUIDED " in out
    # its heartbeats started the ground-station watch: when it went away, the failsafe took over
    assert re.search(r"CRITICAL  Failsafe: ground station lost for 5\.\d s", out), out[-3000:]


def test_the_mavsdk_snippet_waits_for_a_finite_heading(tmp_path):
    """Regression: the README's MAVSDK snippet printed Heading(heading_deg=nan): it read before
    the first GLOBAL_POSITION_INT."""
    pytest.importorskip("mavsdk")
    (snippet,) = python_blocks("docs/ground-stations.md")
    udp = free_port(socket.SOCK_DGRAM)
    code = substituted(snippet, "udpin://127.0.0.1:14550", f"udpin://127.0.0.1:{udp}")
    cfg = tmp_path / "start.yaml"
    cfg.write_text("initial: {heading_deg: 123.4}\n" + IDEAL_SENSORS_YAML)  # the paper's sensor: the exact heading
    v = Vehicle(tmp_path, "--config", str(cfg), "--mavlink", f"udpout:127.0.0.1:{udp}", speedup=2.0, duration=300.0)
    try:
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    finally:
        v.stop()
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[-1] == "heading 123.4°"


@pytest.mark.parametrize("commands, mode_ack, mode", [
    ("mode GUIDED; arm throttle", "DO_SET_MODE: DENIED", "HEADING_HOLD"),  # the trap docs/ground-stations.md names
    ("mode 4; arm throttle", "DO_SET_MODE: ACCEPTED", "GUIDED"),          # the way it gives
])
def test_mavproxy_scripted_with_cmd_behaves_as_documented(tmp_path, commands, mode_ack, mode):
    """MAVProxy runs --cmd before the first HEARTBEAT, and maps a mode name with the table of
    another vehicle type (custom mode 15 for GUIDED); a mode given by number needs no table. The
    arm succeeds either way, as in ArduPilot."""
    doc = " ".join((ROOT / "docs" / "ground-stations.md").read_text().split())
    assert f'--cmd "{commands}"' in doc
    port = free_port()
    v = Vehicle(tmp_path, "--mavlink", f"tcpin:127.0.0.1:{port}", speedup=1.0, duration=60.0)
    mp = Console(f"tcp:127.0.0.1:{port}", "--no-state", "--cmd", commands, cwd=tmp_path)
    try:
        mp.expect(f"Got COMMAND_ACK: {mode_ack}")
        mp.expect("Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED")
        if not any("Detected vehicle 1:1" in line for line in mp.seen):  # before the ACKs or after: either order
            mp.expect("Detected vehicle 1:1")
        v.expect(" ARMED ")  # the console's status line comes on its own period: wait for one armed
    finally:
        mp.close()
        out = v.stop()
    assert "INFO      Armed" in out
    status = [line for line in out.splitlines() if " ARMED " in line]
    assert status and all(line.split()[1] == mode for line in status)
    if mode == "HEADING_HOLD":
        assert "DO_SET_MODE: custom mode 15.0 does not exist; modes: HEADING_HOLD 0, AUTO 3, GUIDED 4, MANUAL 19" in out
