"""MAVLink FTP over the vehicle's read-only virtual tree, and the component metadata it serves.
In lockstep, through a pymavlink ground station speaking the protocol byte by byte."""

from __future__ import annotations

import json
import struct
import zlib
from dataclasses import dataclass

import pytest

from autopilot.params import PARAMS
from bridge.harness.emulator import Emulator
from bridge.harness.fixtures import MavClient
from bridge.mavlink import ftp as F


@dataclass
class Reply:
    seq: int
    session: int
    opcode: int
    size: int
    req_opcode: int
    burst_complete: int
    offset: int
    data: bytes

    @property
    def error(self) -> int | None:
        return self.data[0] if self.opcode == F.NAK else None


class FtpClient:
    def __init__(self, c: MavClient) -> None:
        self.c = c
        self.seq = 100

    def send(self, opcode: int, session: int = 0, offset: int = 0, data: bytes = b"", size: int | None = None,
             seq: int | None = None) -> int:
        seq = self.seq if seq is None else seq
        self.seq += 1
        payload = F.HEADER.pack(seq, session, opcode, len(data) if size is None else size, 0, 0, 0, offset) + data
        self.c.mav.file_transfer_protocol_send(0, 1, 1, list(payload.ljust(251, b"\0")))
        return seq

    def replies(self) -> list[Reply]:
        out = []
        for m in self.c.messages("FILE_TRANSFER_PROTOCOL"):
            p = bytes(m.payload)
            h = F.HEADER.unpack_from(p)
            out.append(Reply(*h[:6], h[7], p[12:12 + h[3]]))
        return out

    def ask(self, opcode: int, **kw) -> Reply:
        self.c.mark()
        seq = self.send(opcode, **kw)
        self.c.wait("FILE_TRANSFER_PROTOCOL", lambda m: struct.unpack_from("<H", bytes(m.payload))[0] == seq + 1)
        r = [x for x in self.replies() if x.seq == (seq + 1) & 0xFFFF]
        assert r, "no reply"
        return r[0]

    def listing(self, path: str) -> list[str]:
        out, offset = [], 0
        while True:
            r = self.ask(F.LIST, offset=offset, data=path.encode())
            if r.opcode == F.NAK:
                assert r.error == F.EOF, r
                return out
            names = [e.decode() for e in r.data.split(b"\0") if e]
            out += names
            offset += len(names)

    def fetch(self, path: str, burst: bool = False) -> bytes:
        r = self.ask(F.OPEN_RO, data=path.encode())
        assert r.opcode == F.ACK, r
        sid, size = r.session, struct.unpack("<I", r.data)[0]
        data = bytearray()
        while len(data) < size:
            if burst:
                self.c.mark()
                self.send(F.BURST, session=sid, offset=len(data), size=239)
                self.c.step(0.2)
                for x in sorted((x for x in self.replies() if x.req_opcode == F.BURST and x.opcode == F.ACK),
                                key=lambda x: x.offset):
                    if x.offset == len(data):
                        data += x.data
            else:
                r = self.ask(F.READ, session=sid, offset=len(data), size=239)
                assert r.opcode == F.ACK and r.offset == len(data), r
                data += r.data
        assert self.ask(F.TERMINATE, session=sid).opcode == F.ACK
        return bytes(data)


@pytest.fixture
def vehicle(tmp_path):
    logs = tmp_path / "logs"
    for _ in range(2):  # the first run is closed, into run-0001, when the second starts
        with Emulator(mavlink=[], params_file=None, log_dir=logs) as emu:
            emu.step(1.0)
    params = tmp_path / "vehicle.parm"
    params.write_text("# my tuning\nHSM_BETA 1.25\n")
    (tmp_path / "secret.txt").write_text("HOST SECRET\n")
    (logs / "run-0001" / "escape").symlink_to(tmp_path / "secret.txt")
    with Emulator(mavlink=["tcpin:127.0.0.1:0"], params_file=params, log_dir=logs,
                  mission_file=tmp_path / "mission.plan") as emu:
        c = MavClient(emu)
        c.wait("HEARTBEAT")
        yield emu, FtpClient(c), tmp_path
        c.close()


def test_the_tree_lists_logs_params_mission_and_metadata(vehicle):
    emu, f, tmp = vehicle
    assert f.listing("/") == ["Dlogs", "Dparams", "Dmission", "Dmetadata"]
    assert f.listing("/logs") == ["Drun-0001", "Drun-0002"]  # the run being written is not there
    run = tmp / "logs" / "run-0001"
    files = sorted(p.name for p in run.iterdir() if not p.is_symlink())
    assert f.listing("/logs/run-0001/") == [f"F{n}\t{(run / n).stat().st_size}" for n in files]  # no symlink
    params = f.listing("/params")
    assert params[0] == f"Fvehicle.parm\t{(tmp / 'vehicle.parm').stat().st_size}"
    assert params[1].startswith("Fcurrent.parm\t")
    assert f.listing("/mission") == []  # no mission stored yet
    assert [e.split("\t")[0] for e in f.listing("/metadata")] == ["Fgeneral.json", "Fparameters.json"]


def test_a_file_reads_whole_by_read_and_by_burst_and_its_crc_matches(vehicle):
    emu, f, tmp = vehicle
    parm = (tmp / "vehicle.parm").read_bytes()
    assert f.fetch("/params/vehicle.parm") == parm
    tlog = tmp / "logs" / "run-0001" / "mavlink.tlog"
    assert f.fetch("/logs/run-0001/mavlink.tlog", burst=True) == tlog.read_bytes()
    for path, data in (("/params/vehicle.parm", parm), ("/logs/run-0001/mavlink.tlog", tlog.read_bytes())):
        r = f.ask(F.CRC32, data=path.encode())
        assert r.opcode == F.ACK and struct.unpack("<I", r.data)[0] == F.mavlink_crc32(data)
    current = f.fetch("/params/current.parm").decode()
    assert "HSM_BETA         1.25" in current and current.count("\n") == len(PARAMS) + 1


def test_mavlink_crc32_is_mavsdks_table_crc():
    """MAVSDK's crc32.cpp (and PX4's crc32part): the reflected table CRC, starting at 0, no final XOR."""
    table = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ 0xEDB88320 if c & 1 else c >> 1
        table.append(c)

    def reference(data: bytes, crc: int = 0) -> int:
        for b in data:
            crc = table[(crc ^ b) & 0xFF] ^ (crc >> 8)
        return crc

    import random

    rng = random.Random(5)
    for n in (0, 1, 2, 7, 100, 4096):
        data = rng.randbytes(n)
        assert F.mavlink_crc32(data) == reference(data)
        assert F.mavlink_crc32(data[n // 2:], F.mavlink_crc32(data[:n // 2])) == reference(data)
    assert F.mavlink_crc32(b"123456789") != zlib.crc32(b"123456789")


def test_the_metadata_is_generated_from_the_parameter_table_and_its_crcs_are_right(vehicle):
    emu, f, tmp = vehicle
    general = json.loads(f.fetch("/metadata/general.json"))
    raw = f.fetch("/metadata/parameters.json", burst=True)
    (entry,) = general["metadataTypes"]
    assert entry["type"] == 1 and entry["uri"] == "mftp://[;comp=1]/metadata/parameters.json"
    assert entry["fileCrc"] == F.mavlink_crc32(raw)
    meta = json.loads(raw)
    assert meta["version"] == 1
    by_name = {p["name"]: p for p in meta["parameters"]}
    assert list(by_name) == [p.name for p in PARAMS]
    for p in PARAMS:
        m = by_name[p.name]
        assert (m["units"], m["min"], m["max"], m["default"]) == (p.unit, p.min, p.max, p.default)
        assert m["type"] == ("Int32" if p.integer else "Float")
        assert m["rebootRequired"] == p.reboot_required and m["readOnly"] == p.readonly
        assert p.doc in m["longDesc"] and m["shortDesc"]
        assert m.get("values", []) == [{"value": k, "description": v} for k, v in p.choices.items()]


@pytest.mark.parametrize("path", ["/../secret.txt", "/logs/../../secret.txt", "/logs/run-0001/escape",
                                  "/logs/run-0001/../../secret.txt", "/etc/passwd", "//etc/passwd",
                                  str("/" + "x" * 200), "/params/./vehicle.parm", "/logs/run-0001\\..\\x",
                                  "/params/vehicle.parm/x", "/logs/run-0001/escape/x"])
def test_nothing_outside_the_tree_is_reachable(vehicle, path):
    emu, f, tmp = vehicle
    for op in (F.OPEN_RO, F.CRC32, F.LIST):
        r = f.ask(op, data=path.encode()[:239])
        assert r.opcode == F.NAK and r.error in (F.FILE_NOT_FOUND, F.FAIL_ERRNO), (path, op, r)
    assert not emu.vehicle.ftp.sessions


def test_a_path_ends_at_its_first_nul_as_a_c_string_does(vehicle):
    emu, f, tmp = vehicle
    data = f.fetch("/metadata/general.json\0/../../etc/passwd")
    assert data == emu.vehicle.metadata.files["general.json"]


def test_writes_are_refused_as_protected_and_change_nothing(vehicle):
    emu, f, tmp = vehicle
    before = (tmp / "vehicle.parm").read_bytes()
    for op in sorted(F.WRITES):
        r = f.ask(op, data=b"/params/vehicle.parm")
        assert (r.opcode, r.error, r.req_opcode) == (F.NAK, F.FILE_PROTECTED, op)
    assert (tmp / "vehicle.parm").read_bytes() == before
    assert f.listing("/params")[0].startswith("Fvehicle.parm")


def test_bad_requests_get_the_right_nak(vehicle):
    emu, f, tmp = vehicle
    assert f.ask(42).error == F.UNKNOWN_COMMAND
    assert f.ask(F.READ, session=3, size=10).error == F.INVALID_SESSION
    assert f.ask(F.TERMINATE, session=200).error == F.INVALID_SESSION
    assert f.ask(F.OPEN_RO, data=b"/nope").error == F.FILE_NOT_FOUND
    r = f.ask(F.OPEN_RO, data=b"/logs")
    assert (r.error, r.data[1]) == (F.FAIL_ERRNO, 21)  # EISDIR
    assert f.ask(F.LIST, data=b"/params/vehicle.parm").error == F.FAIL_ERRNO
    assert f.ask(F.LIST, data=b"/", size=250).error == F.INVALID_DATA_SIZE
    assert f.ask(F.LIST, data=b"/", offset=99).error == F.EOF
    r = f.ask(F.OPEN_RO, data=b"/params/vehicle.parm")
    sid, size = r.session, struct.unpack("<I", r.data)[0]
    assert f.ask(F.READ, session=sid, offset=size, size=10).error == F.EOF
    assert f.ask(F.READ, session=sid, offset=2**32 - 1, size=10).error == F.EOF
    assert f.ask(F.BURST, session=sid, offset=size, size=239).error == F.EOF
    assert f.ask(F.NONE).opcode == F.ACK
    assert f.ask(F.RESET).opcode == F.ACK
    assert not emu.vehicle.ftp.sessions


def test_a_session_belongs_to_the_client_that_opened_it(vehicle):
    emu, f, tmp = vehicle
    sid = f.ask(F.OPEN_RO, data=b"/params/vehicle.parm").session
    other = FtpClient(MavClient(emu, sysid=200, compid=1))
    other.c.wait("HEARTBEAT")
    assert other.ask(F.READ, session=sid, size=10).error == F.INVALID_SESSION
    assert other.ask(F.TERMINATE, session=sid).error == F.INVALID_SESSION
    other.ask(F.RESET)
    assert f.ask(F.READ, session=sid, size=10).opcode == F.ACK  # its owner's still
    other.c.close()


def test_sessions_are_bounded_an_idle_one_gives_way_and_a_stalled_one_times_out(vehicle):
    emu, f, tmp = vehicle
    sids = list(range(10, 10 + F.MAX_SESSIONS))  # chosen by the client, as MAVProxy does
    for sid in sids:
        r = f.ask(F.OPEN_RO, session=sid, data=b"/metadata/general.json")
        assert (r.opcode, r.session) == (F.ACK, sid)
    r = f.ask(F.OPEN_RO, session=99, data=b"/metadata/general.json")
    assert (r.opcode, r.error, r.session) == (F.NAK, F.NO_SESSIONS, 99)  # all in use, none idle
    f.c.step(F.RECLAIM_IDLE_S / 2)
    for sid in sids[1:]:  # all but the first in use again
        assert f.ask(F.READ, session=sid, size=10).opcode == F.ACK
    f.c.step(F.RECLAIM_IDLE_S / 2 + 0.2)
    assert f.ask(F.OPEN_RO, session=99, data=b"/metadata/general.json").opcode == F.ACK  # the idle one gave way
    assert f.ask(F.READ, session=sids[0], size=10).error == F.INVALID_SESSION
    assert emu.vehicle.ftp.counters.sessions_reclaimed == 1
    f.c.step(F.SESSION_TIMEOUT_S / 2)
    assert f.ask(F.READ, session=99, size=10).opcode == F.ACK  # in use: kept
    f.c.step(F.SESSION_TIMEOUT_S / 2 + 0.5)
    assert f.ask(F.READ, session=99, size=10).opcode == F.ACK
    assert all(f.ask(F.READ, session=s, size=10).error == F.INVALID_SESSION for s in sids[1:])  # timed out
    assert emu.vehicle.ftp.counters.sessions_expired == F.MAX_SESSIONS - 1
    assert list(emu.vehicle.ftp.sessions) == [(next(iter(emu.vehicle.ftp.sessions))[0], 99)]


def test_a_session_holds_one_file(vehicle):
    emu, f, tmp = vehicle
    assert f.ask(F.OPEN_RO, session=5, data=b"/params/vehicle.parm").opcode == F.ACK
    r = f.ask(F.OPEN_RO, session=5, data=b"/metadata/general.json")  # a new request, not a repeat
    assert (r.opcode, r.error, r.session) == (F.NAK, F.FAIL, 5)  # ArduPilot's answer
    assert f.ask(F.TERMINATE, session=5).opcode == F.ACK
    assert f.ask(F.OPEN_RO, session=5, data=b"/metadata/general.json").opcode == F.ACK
    assert len(emu.vehicle.ftp.sessions) == 1


def test_two_clients_choosing_the_same_session_id_each_read_their_own_file(vehicle):
    """MAVSDK always uses session 0; so may another client: the sessions are each client's own."""
    emu, f, tmp = vehicle
    other = FtpClient(MavClient(emu, sysid=245, compid=190))
    other.c.wait("HEARTBEAT")
    a = f.ask(F.OPEN_RO, session=0, data=b"/params/vehicle.parm")
    b = other.ask(F.OPEN_RO, session=0, data=b"/metadata/general.json")
    assert a.opcode == b.opcode == F.ACK and a.session == b.session == 0
    want_a, want_b = (tmp / "vehicle.parm").read_bytes(), emu.vehicle.metadata.files["general.json"]
    assert struct.unpack("<I", a.data)[0] == len(want_a) and struct.unpack("<I", b.data)[0] == len(want_b)
    got_a, got_b = f.ask(F.READ, session=0, size=239), other.ask(F.READ, session=0, size=239)
    assert got_a.data == want_a[:239] and got_b.data == want_b[:239]
    other.ask(F.RESET)  # the other client's sessions only
    assert other.ask(F.READ, session=0, size=10).error == F.INVALID_SESSION
    assert f.ask(F.READ, session=0, size=10).opcode == F.ACK
    other.c.close()


def test_every_reply_carries_the_requests_session(vehicle):
    """MAVProxy routes replies by their session byte: a NAK, a listing, a CRC32 (of a host file,
    computed over ticks, and of a generated one) all come back on the session asked on."""
    emu, f, tmp = vehicle
    tlog = (tmp / "logs" / "run-0001" / "mavlink.tlog").read_bytes()
    for sid in (0, 98, 255):
        assert f.ask(F.LIST, session=sid, data=b"/").session == sid
        assert f.ask(F.OPEN_RO, session=sid, data=b"/nope").session == sid
        assert f.ask(42, session=sid).session == sid
        assert f.ask(F.CREATE, session=sid, data=b"/x").session == sid
        r = f.ask(F.CRC32, session=sid, data=b"/logs/run-0001/mavlink.tlog")
        assert (r.opcode, r.session, struct.unpack("<I", r.data)[0]) == (F.ACK, sid, F.mavlink_crc32(tlog))
        r = f.ask(F.CRC32, session=sid, data=b"/metadata/general.json")
        assert (r.opcode, r.session) == (F.ACK, sid)
        assert f.ask(F.NONE, session=sid).session == sid
        assert f.ask(F.RESET, session=sid).session == sid


def test_a_repeated_request_is_answered_again_not_acted_on_twice(vehicle):
    emu, f, tmp = vehicle
    r1 = f.ask(F.OPEN_RO, session=42, data=b"/params/vehicle.parm", seq=7)
    for _ in range(3):  # the reply was lost: asked again, with the same sequence number
        r2 = f.ask(F.OPEN_RO, session=42, data=b"/params/vehicle.parm", seq=7)
        assert r1 == r2
    assert len(emu.vehicle.ftp.sessions) == 1 and emu.vehicle.ftp.counters.repeats == 3
    read = f.ask(F.READ, session=42, size=50, seq=8)
    assert f.ask(F.READ, session=42, size=50, seq=8) == read
    r = f.ask(F.CRC32, session=42, data=b"/logs/run-0001/mavlink.tlog", seq=9)
    assert f.ask(F.CRC32, session=42, data=b"/logs/run-0001/mavlink.tlog", seq=9) == r
    assert f.ask(F.TERMINATE, session=42, seq=10).opcode == F.ACK
    assert f.ask(F.TERMINATE, session=42, seq=10).opcode == F.ACK  # the same ACK, not InvalidSession
    assert not emu.vehicle.ftp.sessions


def test_a_burst_ends_with_burst_complete_and_then_eof(vehicle):
    emu, f, tmp = vehicle
    r = f.ask(F.OPEN_RO, session=1, data=b"/metadata/parameters.json")
    sid, size = r.session, struct.unpack("<I", r.data)[0]
    assert sid == 1 and size > F.BURST_PACKETS * 100
    f.c.mark()
    seq = f.send(F.BURST, session=sid, offset=0, size=100)
    f.c.step(1.0)
    got = [x for x in f.replies() if x.req_opcode == F.BURST]
    assert len(got) == F.BURST_PACKETS  # one burst, bounded
    assert [x.seq for x in got] == list(range(seq + 1, seq + 1 + F.BURST_PACKETS))
    assert [x.burst_complete for x in got] == [0] * (F.BURST_PACKETS - 1) + [1]
    assert [x.offset for x in got] == list(range(0, 100 * F.BURST_PACKETS, 100))
    assert {x.session for x in got} == {1}
    data = f.fetch("/metadata/parameters.json", burst=True)
    assert data == emu.vehicle.metadata.files["parameters.json"]
