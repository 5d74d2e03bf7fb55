"""Who the vehicle says it is, and how it speaks: AUTOPILOT_VERSION (version, git hash, hardware
UID), PROTOCOL_VERSION, the three messages pymavlink 2.4.50 lacks, MAVLink 1 peers, MESSAGE_INTERVAL
for every message ID, and SYS_STATUS's battery. In lockstep, through a pymavlink client."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest

from bridge.harness.emulator import Emulator
from bridge.harness.fixtures import MavClient
from bridge.mavlink import identity
from bridge.mavlink.dialect import EXTRA_MESSAGES
from bridge.mavlink.dialect import mavlink as M
from conftest import ROOT

# ---- the messages defined for pymavlink 2.4.50 ---------------------------------------------------

XML = """<?xml version="1.0"?>
<mavlink><version>3</version><dialect>0</dialect><messages>{}</messages></mavlink>"""


def _xml_message(msg_id: int, name: str, fields) -> str:
    body = "".join(f'<field type="{t}{f"[{n}]" if n else ""}" name="{f}">x</field>' for t, f, n in fields)
    return f'<message id="{msg_id}" name="{name}"><description>x</description>{body}</message>'


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """What pymavlink's own generator makes of the common.xml definitions of 300, 395 and 397."""
    import importlib.util

    from pymavlink.generator import mavgen

    d = tmp_path_factory.mktemp("mavgen")
    xml = d / "extra.xml"
    xml.write_text(XML.format("".join(_xml_message(i, n, f) for i, (n, f) in EXTRA_MESSAGES.items())))
    opts = mavgen.Opts(str(d / "extra_py"), wire_protocol="2.0", language="Python3", validate=False)
    mavgen.mavgen(opts, [str(xml)])
    spec = importlib.util.spec_from_file_location("extra_py", d / "extra_py.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("msg_id", sorted(EXTRA_MESSAGES))
def test_extra_messages_equal_what_pymavlinks_generator_makes(generated, msg_id):
    ours, theirs = M.mavlink_map[msg_id], generated.mavlink_map[msg_id]
    for attr in ("crc_extra", "orders", "lengths", "array_lengths", "ordered_fieldnames", "fieldnames"):
        assert getattr(ours, attr) == getattr(theirs, attr), attr
    assert ours.unpacker.format == theirs.unpacker.format
    assert {300: 217, 395: 0, 397: 182}[msg_id] == ours.crc_extra  # the values in MAVLink's C headers
    values = {"uint16_t": 513, "uint32_t": 0xDEADBEEF, "uint8_t": 7, "char": b"mftp://[;comp=1]/x.json"}
    args = [[(i * 37 + 11) % 256 for i in range(n)] if n and t != "char" else values[t]
            for t, _, n in EXTRA_MESSAGES[msg_id][1]]
    a, b = M.MAVLink(None, 1, 1), generated.MAVLink(None, 1, 1)
    packed = ours(*args).pack(a)
    assert packed == theirs(*args).pack(b)
    decoded = M.MAVLink(None).decode(bytearray(packed))
    assert decoded.get_type() == EXTRA_MESSAGES[msg_id][0]


# ---- identity ------------------------------------------------------------------------------------

@pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(), reason="needs a git clone")
def test_git_head_reads_what_git_rev_parse_says():
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    assert identity.git_head(ROOT) == head


def test_git_head_follows_symbolic_and_packed_refs_and_gives_up_on_anything_else(tmp_path):
    h = "0123456789abcdef0123456789abcdef01234567"
    git = tmp_path / "clone" / ".git"
    (git / "refs" / "heads").mkdir(parents=True)
    (git / "HEAD").write_text("ref: refs/heads/main\n")
    (git / "packed-refs").write_text(f"# pack-refs with: peeled\n{h} refs/heads/main\n")
    assert identity.git_head(tmp_path / "clone") == h
    (git / "refs" / "heads" / "main").write_text("f" * 40 + "\n")  # a loose ref wins
    assert identity.git_head(tmp_path / "clone") == "f" * 40
    worktree = tmp_path / "wt"
    worktree.mkdir()
    wtgit = git / "worktrees" / "wt"
    wtgit.mkdir(parents=True)
    (wtgit / "HEAD").write_text(h + "\n")  # detached
    (wtgit / "commondir").write_text("../..\n")
    (worktree / ".git").write_text(f"gitdir: {wtgit}\n")
    assert identity.git_head(worktree) == h
    (worktree / ".git").write_text("garbage\n")
    assert identity.git_head(worktree) is None
    assert identity.git_head(tmp_path / "nothing") is None


def test_an_installed_wheel_carries_the_hash_it_was_built_from(tmp_path):
    """No .git beside an installed wheel: the build writes build_info.json."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("needs a git clone to build from")
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                        str(tmp_path), str(ROOT)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    import json
    import zipfile

    (wheel,) = tmp_path.glob("auvemu-*.whl")
    with zipfile.ZipFile(wheel) as z:
        info = json.loads(z.read("autopilot/build_info.json"))
    assert info["git_hash"] == identity.git_head(ROOT)


def test_firmware_version_encodes_major_minor_patch_and_type():
    assert identity.firmware_version("0.1.0") == (0 << 24) | (1 << 16) | (0 << 8) | M.FIRMWARE_VERSION_TYPE_OFFICIAL
    assert identity.firmware_version("1.2.3.dev4") & 0xFF == M.FIRMWARE_VERSION_TYPE_DEV
    assert identity.firmware_version("2.0.0rc1") == (2 << 24) | M.FIRMWARE_VERSION_TYPE_RC
    assert identity.firmware_version("2.0.0b1") & 0xFF == M.FIRMWARE_VERSION_TYPE_BETA
    assert identity.firmware_version("2.0.0a1") & 0xFF == M.FIRMWARE_VERSION_TYPE_ALPHA


def test_custom_version_is_the_hash_as_qgroundcontrol_reads_it_of_a_generic_autopilot():
    """QGC's InitialConnectStateMachine, for any firmware but PX4: `strncpy(nullStr,
    flight_custom_version, 8)`, the first 8 characters of the hash as ASCII. MAVSDK reads PX4's
    layout (bytes 3..7 reversed, in hex) whatever the autopilot: what it shows follows from that."""
    h = "0123456789abcdef" + "0" * 24
    cv = identity.custom_version(h)
    assert bytes(cv).split(b"\0", 1)[0].decode("ascii") == "01234567"  # QGC's git hash
    assert identity.mavsdk_git_hash_shown(cv) == "373635343"  # the characters '7' '6' '5' '4' '3' in hex
    assert identity.custom_version(None) == [0] * 8


def test_hardware_uid_is_stable_per_seed_and_system_and_differs_otherwise():
    a = identity.hardware_uid(1, b"\x01" * 16)
    assert a == identity.hardware_uid(1, b"\x01" * 16)
    assert a != identity.hardware_uid(2, b"\x01" * 16)
    assert a != identity.hardware_uid(1, b"\x02" * 16)
    assert a[0] != 0 and any(a[1]) and len(a[1]) == 18


def _autopilot_version(emu) -> object:
    c = MavClient(emu)
    c.wait("HEARTBEAT")
    c.mark()
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == M.MAV_RESULT_ACCEPTED
    av = c.wait("AUTOPILOT_VERSION")
    c.close()
    return av


def test_autopilot_version_carries_version_hash_and_a_uid_kept_across_restarts(tmp_path):
    params = tmp_path / "v.parm"
    with Emulator(mavlink=["tcpin:127.0.0.1:0"], params_file=params) as emu:
        first = _autopilot_version(emu)
    seed = (tmp_path / "v.parm.seed").read_text()
    assert not params.exists()  # the seed sits beside the parameters; no parameter file is made
    with Emulator(mavlink=["tcpin:127.0.0.1:0"], params_file=params) as emu:
        again = _autopilot_version(emu)
    assert (tmp_path / "v.parm.seed").read_text() == seed
    assert first.uid == again.uid != 0 and list(first.uid2) == list(again.uid2) and any(first.uid2)
    assert first.flight_sw_version == identity.firmware_version(identity.package_version())
    assert first.flight_custom_version == identity.custom_version(identity.git_hash())
    other = tmp_path / "other"
    other.mkdir()
    with Emulator(mavlink=["tcpin:127.0.0.1:0"], params_file=other / "v.parm") as emu:  # another install
        assert _autopilot_version(emu).uid != first.uid
    with Emulator(mavlink=["tcpin:127.0.0.1:0"], params_file=params, overrides={"autopilot.mavlink.system_id": 7}) \
            as emu:  # another vehicle with the same seed
        assert _autopilot_version(emu).uid != first.uid


def test_protocol_version_is_answered_to_the_command_and_to_request_message(mav_client):
    c = mav_client
    for command, params in ((M.MAV_CMD_REQUEST_PROTOCOL_VERSION, (1,)),
                            (M.MAV_CMD_REQUEST_MESSAGE, (M.MAVLINK_MSG_ID_PROTOCOL_VERSION,))):
        c.mark()
        assert c.command(command, *params).result == M.MAV_RESULT_ACCEPTED
        pv = c.wait("PROTOCOL_VERSION")
        assert (pv.version, pv.min_version, pv.max_version) == (200, 100, 200)
        # common.xml: "the first 8 bytes (not characters printed in hex!) of the git hash"
        head = identity.git_hash()  # this code's commit (test_git_head_reads_what_git_rev_parse_says)
        assert bytes(pv.library_version_hash) == (bytes.fromhex(head)[:8] if head else bytes(8))
        assert list(pv.spec_version_hash) == [0] * 8  # the definitions' commit: pymavlink does not record it


def test_component_metadata_and_component_information_point_to_the_general_file(mav_client):
    from bridge.mavlink.ftp import mavlink_crc32

    c = mav_client
    files = c.emu.vehicle.metadata.files
    for msg_id, kind, crc_field, uri_field in ((397, "COMPONENT_METADATA", "file_crc", "uri"),
                                               (395, "COMPONENT_INFORMATION", "general_metadata_file_crc",
                                                "general_metadata_uri")):
        c.mark()
        assert c.command(M.MAV_CMD_REQUEST_MESSAGE, msg_id).result == M.MAV_RESULT_ACCEPTED
        m = c.wait(kind)
        assert getattr(m, uri_field) == "mftp://[;comp=1]/metadata/general.json"
        assert getattr(m, crc_field) == mavlink_crc32(files["general.json"])


# ---- MAVLink 1 peers -------------------------------------------------------------------------------

def test_a_mavlink1_peer_is_answered_in_mavlink1_until_it_speaks_mavlink2(auvemu_vehicle):
    """The guide's version negotiation: a peer that sends only MAVLink 1 gets MAVLink 1 (and no
    message above ID 255, which cannot be framed so: counted); once it sends MAVLink 2, MAVLink 2."""
    from pymavlink import mavutil

    emu = auvemu_vehicle
    conn = mavutil.mavlink_connection(emu.mavlink_address, source_system=255, source_component=190, dialect="all")
    raw = bytearray()
    conn.mav.srcSystem, conn.mav.srcComponent = 255, 190

    def v1(msg) -> None:
        conn.write(msg.pack(conn.mav, force_mavlink1=True))
        conn.mav.seq = (conn.mav.seq + 1) % 256

    def drain() -> None:
        while True:
            try:
                data = conn.port.recv(65536)
            except BlockingIOError:
                return
            if not data:
                return
            raw.extend(data)

    conn.port.setblocking(False)
    v1(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    emu.step(0.1)
    drain()
    raw.clear()
    before = emu.vehicle.counters.v1_dropped
    v1(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                      0, 0, 0, 0, 0, 0))
    emu.step_until(lambda: False, 2.0, drain)  # AVAILABLE_MODES, CURRENT_MODE (> 255) fall due too
    parser = M.MAVLink(None)
    got = parser.parse_buffer(bytes(raw)) or []
    assert got and all(m.get_msgbuf()[0] == 0xFE for m in got)  # every packet MAVLink 1
    kinds = {m.get_type() for m in got}
    assert {"HEARTBEAT", "COMMAND_ACK", "AUTOPILOT_VERSION", "ATTITUDE"} <= kinds
    assert all(m.get_msgId() <= 255 for m in got)
    assert emu.vehicle.counters.v1_dropped > before  # CURRENT_MODE (436) was due at 0.5 Hz
    raw.clear()  # the handshake: PROTOCOL_VERSION answers in MAVLink 2, the rest stays MAVLink 1
    v1(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_PROTOCOL_VERSION, 0, 1, 0, 0, 0, 0, 0, 0))
    emu.step_until(lambda: False, 0.3, drain)
    got = M.MAVLink(None).parse_buffer(bytes(raw)) or []
    pv = [m for m in got if m.get_type() == "PROTOCOL_VERSION"]
    assert len(pv) == 1 and pv[0].get_msgbuf()[0] == 0xFD
    assert all(m.get_msgbuf()[0] == 0xFE for m in got if m.get_type() != "PROTOCOL_VERSION")
    conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)  # now MAVLink 2
    emu.step(0.1)
    drain()
    raw.clear()
    emu.step_until(lambda: False, 2.5, drain)
    got = M.MAVLink(None).parse_buffer(bytes(raw)) or []
    assert got and all(m.get_msgbuf()[0] == 0xFD for m in got)
    assert any(m.get_msgId() > 255 for m in got)  # CURRENT_MODE goes again
    conn.close()


# ---- MESSAGE_INTERVAL and SYS_STATUS ------------------------------------------------------------

@pytest.mark.parametrize("msg_id, expected", [
    (M.MAVLINK_MSG_ID_HEARTBEAT, 1_000_000),
    (M.MAVLINK_MSG_ID_VFR_HUD, 250_000),  # a stream at 4 Hz
    (M.MAVLINK_MSG_ID_GPS_RAW_INT, 0),  # never sent: "not available"
    (9999, 0),
])
def test_message_interval_answers_every_message_id_to_both_requests(mav_client, msg_id, expected):
    """GET_MESSAGE_INTERVAL(param1 = ID), and what common.xml says supersedes it:
    REQUEST_MESSAGE(MESSAGE_INTERVAL, param2 = ID)."""
    c = mav_client
    for command, params in ((M.MAV_CMD_GET_MESSAGE_INTERVAL, (msg_id,)),
                            (M.MAV_CMD_REQUEST_MESSAGE, (M.MAVLINK_MSG_ID_MESSAGE_INTERVAL, msg_id))):
        c.mark()
        assert c.command(command, *params).result == M.MAV_RESULT_ACCEPTED
        m = c.wait("MESSAGE_INTERVAL")
        assert (m.message_id, m.interval_us) == (msg_id, expected)


def test_get_message_interval_of_a_disabled_stream_is_minus_one_and_of_no_message_id_denied(mav_client):
    c = mav_client
    c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD, -1)
    c.mark()
    assert c.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD).result == M.MAV_RESULT_ACCEPTED
    assert c.wait("MESSAGE_INTERVAL").interval_us == -1
    for bad in (float("nan"), -1.0, 2.5, 70000.0):
        assert c.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, bad).result == M.MAV_RESULT_DENIED
        assert c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_MESSAGE_INTERVAL, bad).result == M.MAV_RESULT_DENIED


def test_sys_status_reports_no_battery(mav_client):
    s = mav_client.wait("SYS_STATUS")
    assert (s.voltage_battery, s.current_battery, s.battery_remaining) == (65535, -1, -1)
