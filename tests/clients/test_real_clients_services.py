"""The ground-station services beyond flying, with real clients against `auvemu run` on loopback:
MAVSDK-Python's log_files, ftp, component_metadata and info plugins (the C++ MAVSDK library), and
MAVProxy's `log list` / `log download`. The vehicle runs paced, as a separate process, because
these clients keep wall-clock time-outs; each wait is on a callback or a printed line."""

from __future__ import annotations

import io
import re
import socket
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

from bridge.files import params as paramfile
from bridge.mavlink import identity
from realclients import Console, Inbox, Vehicle, free_port

pytestmark = pytest.mark.timeout(240)


def closed_runs(tmp_path: Path, n: int = 2) -> Path:
    """`n` short runs in lockstep with the vehicle's log directory and parameter file, so that the
    next start finds them closed."""
    for _ in range(n):
        subprocess.run([sys.executable, "-m", "bridge.cli", "run", "--lockstep", "--duration", "3", "--quiet",
                        "--log-dir", str(tmp_path / "logs"), "--params", str(tmp_path / "vehicle.parm"),
                        "--mission-store", "none", "--mavlink", "udpout:127.0.0.1:9"],
                       check=True, capture_output=True, cwd=tmp_path, timeout=120)
    return tmp_path / "logs"


def members_match_the_run(data: bytes, run: Path) -> list[str]:
    with tarfile.open(fileobj=io.BytesIO(data)) as tf:
        names = tf.getnames()
        for name in names:
            assert tf.extractfile(name).read() == (run / name).read_bytes(), name
    assert sorted(names) == sorted(p.name for p in run.iterdir())
    return names


def _mavsdk(udp: int):
    from mavsdk import ComponentType, Configuration, Mavsdk

    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    assert sdk.add_any_connection(f"udpin://127.0.0.1:{udp}") == 0
    system = sdk.first_autopilot(15.0)
    assert system is not None
    return sdk, system


def test_mavsdk_lists_and_downloads_logs_lists_and_fetches_files_and_reads_the_metadata(tmp_path):
    from mavsdk.plugins.component_metadata import ComponentMetadata
    from mavsdk.plugins.component_metadata.component_metadata import MetadataType
    from mavsdk.plugins.ftp import Ftp
    from mavsdk.plugins.ftp.ftp import FtpResult
    from mavsdk.plugins.info import Info
    from mavsdk.plugins.log_files import LogFiles
    from mavsdk.plugins.log_files.log_files import LogFilesResult

    logs = closed_runs(tmp_path)
    (tmp_path / "vehicle.parm").write_text("# tuned\nHSM_BETA 1.25\n")
    udp = free_port(socket.SOCK_DGRAM)
    v = Vehicle(tmp_path, "--mavlink", f"udpout:127.0.0.1:{udp}", speedup=2.0, duration=600.0)
    sdk, system = _mavsdk(udp)
    try:
        # info: the real version, the git hash, a hardware UID
        ident = Info(system).get_identification()
        version = Info(system).get_version()
        assert ident.hardware_uid.strip("0") and ident.legacy_uid != 0
        major, minor, patch = (int(x) for x in re.match(r"(\d+)\.(\d+)\.(\d+)", identity.package_version()).groups())
        assert (version.flight_sw_major, version.flight_sw_minor, version.flight_sw_patch) == (major, minor, patch)
        if identity.git_hash():
            assert version.flight_sw_git_hash == identity.mavsdk_git_hash_shown(identity.custom_version(identity.git_hash()))

        # log_files: the closed runs, and one downloaded whole
        lf = LogFiles(system)
        entries = lf.get_entries()
        assert [e.id for e in entries] == [0, 1]
        out = tmp_path / "log2.tar"
        done = Inbox()
        lf.download_log_file_async(entries[1], str(out), lambda r, p, *a: done.append(r))
        done.wait(lambda items: any(r != LogFilesResult.NEXT for r in items), 90, "the log download")
        assert [r for r in done if r != LogFilesResult.NEXT] == [LogFilesResult.SUCCESS]
        assert out.stat().st_size == entries[1].size_bytes
        members_match_the_run(out.read_bytes(), logs / "run-0002")

        # ftp: the tree, the parameter file and a log file, byte for byte and by CRC32
        ftp = Ftp(system)
        assert sorted(e.name for e in ftp.list_directory("/").entries) == ["logs", "metadata", "mission", "params"]
        names = {e.name: e.size_bytes for e in ftp.list_directory("/params").entries}
        assert names["vehicle.parm"] == (tmp_path / "vehicle.parm").stat().st_size
        got = tmp_path / "got"
        got.mkdir()
        for remote, burst in (("/params/vehicle.parm", False), ("/logs/run-0001/can.log", True)):
            res = Inbox()
            ftp.download_async(remote, str(got), burst, lambda r, p, *a: res.append(r))
            res.wait(lambda items: any(r != FtpResult.NEXT for r in items), 90, f"the download of {remote}")
            assert [r for r in res if r != FtpResult.NEXT] == [FtpResult.SUCCESS]
            local = got / Path(remote).name
            host = tmp_path / "vehicle.parm" if "params" in remote else logs / "run-0001" / "can.log"
            assert local.read_bytes() == host.read_bytes()
            assert ftp.are_files_identical(str(local), remote) is True
        (got / "vehicle.parm").write_text("# tuned\nHSM_BETA 1.5\n")
        assert ftp.are_files_identical(str(got / "vehicle.parm"), "/params/vehicle.parm") is False

        # component_metadata: every parameter of `auvemu params list`, units and ranges
        cm = ComponentMetadata(system)
        updates = Inbox()
        cm.subscribe_metadata_available(lambda u, *a: updates.append(u))
        cm.request_autopilot_component()
        updates.wait(lambda items: any(u.type == MetadataType.ALL_COMPLETED for u in items), 60, "the metadata")
        (param_json,) = [u.json_metadata for u in updates if u.type == MetadataType.PARAMETER]
    finally:
        sdk.destroy() if hasattr(sdk, "destroy") else None
        v.stop()
    check_against_params_list(param_json, tmp_path)


def check_against_params_list(param_json: str, cwd: Path) -> None:
    import json

    listing = subprocess.run([sys.executable, "-m", "bridge.cli", "params", "list", "--params", "none"],
                             capture_output=True, text=True, check=True, cwd=cwd).stdout
    rows = [re.split(r"\s{2,}", line.strip()) for line in listing.splitlines() if not line.startswith(" ")]
    meta = {p["name"]: p for p in json.loads(param_json)["parameters"]}
    assert [r[0] for r in rows] == list(meta)
    for name, *_, allowed in rows:
        m = meta[name]
        assert ("(reboot)" in allowed) == m["rebootRequired"], name
        ranged = re.search(r"in \[([^,]+), ([^\]]+)\](?: ([^\s(]\S*))?", allowed)
        if ranged:
            lo, hi, unit = ranged.groups()
            assert float(lo) == pytest.approx(m["min"], rel=1e-5) and float(hi) == pytest.approx(m["max"], rel=1e-5)
            assert (unit or "") == m["units"], name
        else:  # "one of NAME (VALUE), ..."
            choices = [(int(v), d) for d, v in re.findall(r"(\S+) \((-?\d+)\)", allowed)]
            assert choices == [(c["value"], c["description"]) for c in m["values"]], name


def test_mavsdk_reports_the_same_hardware_uid_after_a_restart_and_another_for_another_vehicle(tmp_path):
    from mavsdk.plugins.info import Info

    uids = []
    for extra in ((), (), ("--config", str(tmp_path / "other.yaml"))):
        (tmp_path / "other.yaml").write_text("autopilot: {mavlink: {system_id: 2}}\n")
        udp = free_port(socket.SOCK_DGRAM)
        v = Vehicle(tmp_path, "--mavlink", f"udpout:127.0.0.1:{udp}", *extra, speedup=2.0, duration=300.0)
        sdk, system = _mavsdk(udp)
        try:
            uids.append(Info(system).get_identification().hardware_uid)
        finally:
            sdk.destroy() if hasattr(sdk, "destroy") else None
            v.stop()
    assert uids[0] == uids[1] != uids[2]
    assert uids[0].strip("0")


def test_mavproxy_log_list_and_log_download_fetch_a_run(tmp_path):
    logs = closed_runs(tmp_path, 1)
    port = free_port()
    v = Vehicle(tmp_path, "--mavlink", f"tcpin:127.0.0.1:{port}", speedup=2.0, duration=600.0)
    mp = Console(f"tcp:127.0.0.1:{port}", "--no-state", cwd=tmp_path)
    try:
        mp.expect("Detected vehicle 1:1")
        mp.send("log list")
        entry = mp.expect_re(r"Log 0\s+numLogs 1\s+lastLog 0\s+size (\d+)")
        size = int(entry.group(1))
        mp.send("log download 0 run1.tar")
        done = mp.expect_re(r"Finished downloading run1.tar \((\d+) bytes", timeout=120)
        assert int(done.group(1)) == size
    finally:
        mp.close()
        v.stop()
    data = (tmp_path / "run1.tar").read_bytes()
    assert len(data) == size
    assert "mavlink.tlog" in members_match_the_run(data, logs / "run-0001")


def _another_value(p) -> int:
    """An allowed value of integer parameter `p` other than its default (the next choice, or one up)."""
    if p.choices:
        keys = sorted(p.choices)
        return keys[(keys.index(p.default) + 1) % len(keys)]
    return p.default + 1 if p.default + 1 <= p.max else p.default - 1


# a number as MAVProxy prints it; its prompt ("STABILIZE> "), written from another thread, may be
# glued to the line right after it
NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def _mavproxy_value(mp: Console, name: str, want: float, timeout: float = 30.0) -> str:
    """`param fetch NAME` until MAVProxy prints `want` for it (a set goes out from MAVProxy's idle
    loop, so a fetch may overtake it); the line it printed."""
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        mp.send(f"param fetch {name}")
        line = mp.expect_re(rf"\b{name} = ({NUMBER})", timeout=deadline - time.monotonic())
        if float(line.group(1)) == want:
            return line.string
    raise AssertionError(f"MAVProxy never read {name} = {want}")


def test_mavproxy_shows_sets_saves_and_loads_every_integer_parameter_exactly(tmp_path):
    """MAVProxy 1.8.75 reads a PARAM_VALUE's number for any autopilot but PX4 (mavproxy_param.py,
    handle_px4_param_value) and writes every parameter as REAL32: the vehicle answers its channel
    C-cast (bridge/mavlink/params.py). Every integer parameter: `param show` its value, `param set`
    another, `param save` a file holding the new values, back to the defaults, and `param load`
    of the saved file brings the new values back, on the vehicle and in its stored file."""
    from autopilot.params import PARAMS

    ints = [p for p in PARAMS if p.integer]
    assert len(ints) == 18  # GUID_WP_TURN (table version 3) is the 18th
    new = {p.name: _another_value(p) for p in ints if not p.readonly}
    port = free_port()
    v = Vehicle(tmp_path, "--mavlink", f"tcpin:127.0.0.1:{port}", speedup=2.0, duration=900.0)
    mp = Console(f"tcp:127.0.0.1:{port}", "--no-state", cwd=tmp_path)
    saved = tmp_path / "mavproxy.parm"
    try:
        mp.expect("Detected vehicle 1:1")
        mp.expect(f"Received {len(PARAMS)} parameters", timeout=60)
        for p in ints:
            mp.send(f"param show {p.name}")
            shown = mp.expect_re(rf"\b{p.name}\s+({NUMBER})")
            assert float(shown.group(1)) == p.default, shown.string  # not 7.0e-44
        for name, value in new.items():
            mp.send(f"param set {name} {value}")
            _mavproxy_value(mp, name, value)
        mp.send(f"param save {saved}")
        mp.expect(f"Saved {len(PARAMS)} parameters to {saved}")
        lines = dict(line.split() for line in saved.read_text().splitlines() if line.strip())
        assert {n: float(lines[n]) for n in new} == new  # "CTL_TYPE 1.000000", not 0.000000
        assert float(lines["SYS_PARAM_VER"]) == next(p.default for p in ints if p.readonly)
        for p in ints:
            if not p.readonly:
                mp.send(f"param set {p.name} {p.default}")
                _mavproxy_value(mp, p.name, p.default)
        assert all(paramfile.read(v.params)[p.name] == p.default for p in ints if not p.readonly)
        mp.send(f"param load {saved}")
        mp.expect(f"Loaded {len(PARAMS)} parameters from {saved} (changed {len(new)})")
        for name, value in new.items():
            _mavproxy_value(mp, name, value)
    finally:
        mp.close()
        out = v.stop()
    assert not [line for line in mp.printed() if "Failed to set" in line]
    stored = paramfile.read(v.params)
    assert {n: stored[n] for n in new} == new
    assert "takes effect after a restart" in out  # LOOP_RATE_HZ, the node and system IDs


def test_mavsdk_reads_and_sets_every_integer_parameter_exactly_while_mavproxy_is_connected(tmp_path):
    """MAVSDK decodes a generic autopilot's integers byte-wise (mavlink_parameter_client.cpp:
    Conversion::Cast only for ArduPilot); MAVProxy, on its own link at the same time, the number.
    Both read every integer parameter exactly, MAVSDK's writes included."""
    from autopilot.params import PARAMS
    from mavsdk.plugins.param import Param

    ints = [p for p in PARAMS if p.integer]
    udp, tcp = free_port(socket.SOCK_DGRAM), free_port()
    v = Vehicle(tmp_path, "--mavlink", f"udpout:127.0.0.1:{udp}", "--mavlink", f"tcpin:127.0.0.1:{tcp}",
                speedup=2.0, duration=900.0)
    mp = Console(f"tcp:127.0.0.1:{tcp}", "--no-state", cwd=tmp_path)
    sdk = None
    try:
        mp.expect("Detected vehicle 1:1")
        mp.expect(f"Received {len(PARAMS)} parameters", timeout=60)  # its channel is C-cast from now on
        sdk, system = _mavsdk(udp)
        param = Param(system)
        for p in ints:
            assert param.get_param_int(p.name) == p.default, p.name
        changed = {p.name: _another_value(p) for p in ints if not p.readonly}
        for name, value in changed.items():
            param.set_param_int(name, value)  # raises ParamError unless the vehicle's answer matches
            assert param.get_param_int(name) == value
        for name, value in changed.items():
            _mavproxy_value(mp, name, value)  # and MAVProxy reads MAVSDK's writes exactly
    finally:
        if sdk is not None:
            sdk.destroy()
        mp.close()
        v.stop()
    assert {n: paramfile.read(v.params)[n] for n in changed} == changed


def test_mavsdk_reboots_the_vehicle_sees_it_go_and_come_back_and_the_new_loop_rate_is_in_effect(tmp_path):
    """MAVSDK's Action.reboot (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, param1 1) after a parameter that
    takes effect at the next start: the command is ACKed, the heartbeat stops for longer than
    MAVSDK's time-out and returns, and the stored value is the one the vehicle then runs with.
    In real time: MAVSDK's time-out is wall-clock, the vehicle's silence simulated."""
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.param import Param

    udp = free_port(socket.SOCK_DGRAM)
    v = Vehicle(tmp_path, "--mavlink", f"udpout:127.0.0.1:{udp}", speedup=1.0, duration=600.0)
    sdk = None
    try:
        sdk, system = _mavsdk(udp)
        param = Param(system)
        param.set_param_int("LOOP_RATE_HZ", 40)
        states = Inbox()
        system.subscribe_is_connected(lambda connected, *a: states.append(connected))
        Action(system).reboot()  # raises ActionError unless the vehicle ACKs ACCEPTED
        states.wait(lambda items: False in items, 30, "MAVSDK to see the vehicle go")
        states.wait(lambda items: items[items.index(False):].count(True) > 0, 30, "MAVSDK to see it come back")
        assert param.get_param_int("LOOP_RATE_HZ") == 40
        v.expect("Rebooted; loop at 40 Hz", timeout=10)  # the console of auvemu run says so too
    finally:
        if sdk is not None:
            sdk.destroy()
        out = v.stop()
    assert "Rebooting" in out and "Rebooted; loop at 40 Hz" in out, out[-3000:]


def test_mavproxy_ftp_gets_and_crcs_the_parameter_file_and_a_log_file(tmp_path):
    """MAVProxy chooses a session ID of its own per transfer and routes every reply by it: `ftp
    get` completes and `ftp crc` (a host file's CRC32, computed over ticks) comes back, equal to
    the file's, for the parameter file and for a closed run's file."""
    from bridge.mavlink.ftp import mavlink_crc32

    logs = closed_runs(tmp_path, 1)
    (tmp_path / "vehicle.parm").write_text("# tuned\nHSM_BETA 1.25\n")
    port = free_port()
    v = Vehicle(tmp_path, "--mavlink", f"tcpin:127.0.0.1:{port}", speedup=2.0, duration=600.0)
    mp = Console(f"tcp:127.0.0.1:{port}", "--no-state", cwd=tmp_path)
    files = {"/params/vehicle.parm": tmp_path / "vehicle.parm", "/logs/run-0001/run.csv": logs / "run-0001" / "run.csv"}
    try:
        mp.expect("Detected vehicle 1:1")
        for remote, host in files.items():
            local = tmp_path / ("got-" + host.name)
            mp.send(f"ftp get {remote} {local}")
            done = mp.expect_re(rf"Wrote (\d+) bytes to {local}", timeout=60)
            assert int(done.group(1)) == host.stat().st_size
            mp.send(f"ftp crc {remote}")
            crc = mp.expect_re(rf"crc: {remote} 0x([0-9a-f]{{8}})", timeout=60)
            assert int(crc.group(1), 16) == mavlink_crc32(host.read_bytes())
    finally:
        mp.close()
        v.stop()
    for host in files.values():  # read once MAVProxy has closed them: it prints "Wrote" before it does
        assert (tmp_path / ("got-" + host.name)).read_bytes() == host.read_bytes()
    assert not [line for line in mp.printed() if "timed out" in line or "no sessions" in line]


def test_mavsdk_downloads_a_file_while_a_pymavlink_client_holds_a_session_with_the_same_id(tmp_path):
    """MAVSDK always uses session 0; a pymavlink client has already opened a file on its session 0
    and keeps it open: each reads its own file (the sessions are each client's, as ArduPilot keys
    them), and the pymavlink client's session is still there afterwards."""
    from mavsdk.plugins.ftp import Ftp
    from mavsdk.plugins.ftp.ftp import FtpResult
    from pymavlink import mavutil

    from bridge.mavlink import ftp as F

    logs = closed_runs(tmp_path, 1)
    (tmp_path / "vehicle.parm").write_text("# tuned\nHSM_BETA 1.25\n")
    udp, tcp = free_port(socket.SOCK_DGRAM), free_port()
    v = Vehicle(tmp_path, "--mavlink", f"udpout:127.0.0.1:{udp}", "--mavlink", f"tcpin:127.0.0.1:{tcp}",
                speedup=2.0, duration=600.0)
    gcs = mavutil.mavlink_connection(f"tcp:127.0.0.1:{tcp}", source_system=200, source_component=190,
                                     dialect="all")
    sdk = None

    def ask(seq: int, opcode: int, data: bytes = b"", size: int | None = None, offset: int = 0):
        payload = F.HEADER.pack(seq, 0, opcode, len(data) if size is None else size, 0, 0, 0, offset) + data
        gcs.mav.file_transfer_protocol_send(0, 1, 1, list(payload.ljust(251, b"\0")))
        while True:
            m = gcs.recv_match(type="FILE_TRANSFER_PROTOCOL", blocking=True, timeout=10)
            assert m is not None, f"no reply to opcode {opcode}"
            p = bytes(m.payload)
            if F.HEADER.unpack_from(p)[0] == seq + 1:
                return p

    try:
        gcs.wait_heartbeat(timeout=10)
        opened = ask(10, F.OPEN_RO, b"/params/vehicle.parm")
        assert (opened[2], opened[3]) == (0, F.ACK)  # session 0, ACK
        sdk, system = _mavsdk(udp)
        got = tmp_path / "got"
        got.mkdir()
        res = Inbox()
        Ftp(system).download_async("/logs/run-0001/can.log", str(got), True, lambda r, p, *a: res.append(r))
        res.wait(lambda items: any(r != FtpResult.NEXT for r in items), 90, "MAVSDK's download")
        assert [r for r in res if r != FtpResult.NEXT] == [FtpResult.SUCCESS]
        assert (got / "can.log").read_bytes() == (logs / "run-0001" / "can.log").read_bytes()
        read = ask(11, F.READ, size=239)  # the pymavlink client's session 0 is its own still
        assert read[3] == F.ACK and read[12:12 + read[4]] == (tmp_path / "vehicle.parm").read_bytes()
        assert ask(12, F.TERMINATE)[3] == F.ACK
    finally:
        if sdk is not None:
            sdk.destroy()
        gcs.close()
        v.stop()


def test_a_pymavlink_client_gets_a_resent_open_answered_once_message_interval_and_addressed_timesync(tmp_path):
    """Against `auvemu run`: an OpenFileRO sent again with its sequence number gets the same
    answer and opens nothing more (a second file on that session would be refused, and a
    TerminateSession closes the one there is); REQUEST_MESSAGE(MESSAGE_INTERVAL, param2 = ID);
    TIMESYNC answered to the requester."""
    from pymavlink import mavutil

    from bridge.mavlink import ftp as F

    tcp = free_port()
    v = Vehicle(tmp_path, "--mavlink", f"tcpin:127.0.0.1:{tcp}", speedup=2.0, duration=600.0)
    gcs = mavutil.mavlink_connection(f"tcp:127.0.0.1:{tcp}", source_system=255, source_component=190,
                                     dialect="all")
    M = mavutil.mavlink
    try:
        gcs.wait_heartbeat(timeout=10)
        path = b"/metadata/general.json"

        def request(seq: int, session: int, opcode: int, data: bytes = b"") -> bytes:
            payload = F.HEADER.pack(seq, session, opcode, len(data), 0, 0, 0, 0) + data
            gcs.mav.file_transfer_protocol_send(0, 1, 1, list(payload.ljust(251, b"\0")))
            while True:
                p = bytes(gcs.recv_match(type="FILE_TRANSFER_PROTOCOL", blocking=True, timeout=10).payload)
                if p[2] == session:
                    return p

        replies = [request(40, 7, F.OPEN_RO, path)]
        for _ in range(2):  # the first answer "lost": sent again with its sequence number, after a
            request(0, 8, F.LIST, b"/")  # request of another transfer of the same client came in between
            replies.append(request(40, 7, F.OPEN_RO, path))
        assert replies[0] == replies[1] == replies[2] and replies[0][3] == F.ACK and replies[0][2] == 7
        payload = F.HEADER.pack(41, 7, F.TERMINATE, 0, 0, 0, 0, 0)
        gcs.mav.file_transfer_protocol_send(0, 1, 1, list(payload.ljust(251, b"\0")))
        assert bytes(gcs.recv_match(type="FILE_TRANSFER_PROTOCOL", blocking=True, timeout=10).payload)[3] == F.ACK
        payload = F.HEADER.pack(42, 7, F.READ, 10, 0, 0, 0, 0)  # one session was opened, and it is closed
        gcs.mav.file_transfer_protocol_send(0, 1, 1, list(payload.ljust(251, b"\0")))
        nak = bytes(gcs.recv_match(type="FILE_TRANSFER_PROTOCOL", blocking=True, timeout=10).payload)
        assert (nak[3], nak[12]) == (F.NAK, F.INVALID_SESSION)

        gcs.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_MESSAGE_INTERVAL,
                                  M.MAVLINK_MSG_ID_HEARTBEAT, 0, 0, 0, 0, 0)
        ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=10)
        interval = gcs.recv_match(type="MESSAGE_INTERVAL", blocking=True, timeout=10)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert (interval.message_id, interval.interval_us) == (M.MAVLINK_MSG_ID_HEARTBEAT, 1_000_000)

        gcs.mav.timesync_send(0, 987654321)
        ts = gcs.recv_match(type="TIMESYNC", blocking=True, timeout=10)
        assert ts.ts1 == 987654321 and ts.tc1 > 0
        assert tuple(ts.get_msgbuf()[10:-2][16:18]) == (255, 190)  # target_system, target_component
    finally:
        gcs.close()
        v.stop()
