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


def _mavproxy_value(mp: Console, name: str, want: float, timeout: float = 30.0) -> str:
    """`param fetch NAME` until MAVProxy prints `want` for it (a set goes out from MAVProxy's idle
    loop, so a fetch may overtake it); the line it printed."""
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        mp.send(f"param fetch {name}")
        line = mp.expect_re(rf"\b{name} = (\S+)", timeout=deadline - time.monotonic())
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
    assert len(ints) == 17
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
            shown = mp.expect_re(rf"\b{p.name}\s+(\S+)$")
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
    finally:
        if sdk is not None:
            sdk.destroy()
        out = v.stop()
    assert "Rebooting" in out and "Rebooted; loop at 40 Hz" in out  # the console of auvemu run says so too
