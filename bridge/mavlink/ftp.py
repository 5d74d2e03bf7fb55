"""MAVLink FTP (the FILE_TRANSFER_PROTOCOL microservice), read-only, over a virtual file system.

    /logs/run-NNNN/     each closed run's files (run.json, mavlink.tlog, run.csv, can.log)
    /params/            the parameter file (under its own name, if it exists) and current.parm,
                        every parameter's value now (MAVProxy format, made when it is opened)
    /mission/           the mission store (under its own name, if it exists)
    /metadata/          general.json and parameters.json, the component metadata (metadata.py)

The tree is the vehicle's, not the host's: a path is split into names, each looked up among the
entries the tree lists (no `..`, no `.`, no absolute host path, nothing a name is not listed
for), and host files are opened with O_NOFOLLOW after checking they are regular files, so no
symbolic link leads out. What a client sends is never joined into a host path.

Operations: ListDirectory (and MAVSDK's ListDirectoryWithTime, 16), OpenFileRO, ReadFile,
BurstReadFile, CalcFileCRC32, TerminateSession, ResetSessions, None (ACKed). Writes (CreateFile,
WriteFile, RemoveFile, CreateDirectory, RemoveDirectory, OpenFileWO, TruncateFile, Rename) get NAK
FileProtected: the tree is read-only. Any other opcode gets NAK UnknownCommand. A session that
does not exist (for this client: sessions are each client's own) gets NAK InvalidSession; an
offset at or beyond the end of the file NAK EOF; a name that is not there NAK FileNotFound; a data
size above 239 NAK InvalidDataSize.

Sessions, as ArduPilot's GCS_FTP.cpp keeps them: the client chooses the session ID (MAVProxy a
random one per transfer, MAVSDK always 0), and a session is the client's (link, system,
component) and that ID, so two clients that both choose 0 never meet. Every reply, NAKs and
CalcFileCRC32's included, carries the request's session ID and its sequence number plus one. The
last reply on each (client, session) is kept: a request repeated with the same sequence number
(the client did not hear the reply) gets that reply again and is not acted on twice, so a resent
OpenFileRO opens nothing more. A session holds one open file: OpenFileRO on a session that has
one gets NAK Fail (ArduPilot's answer; close it with TerminateSession). At most MAX_SESSIONS files
are open at once; when all are, the one idle longest is closed for the newcomer if it has been
idle RECLAIM_IDLE_S, else OpenFileRO gets NAK NoSessionsAvailable (MAVProxy and MAVSDK wait and
retry). One unused for SESSION_TIMEOUT_S of simulated time is closed anyway, so a stalled client
cannot hold one for ever. ResetSessions closes every session of the sender's, and only those.

A burst sends the file from the requested offset in packets of the requested size (at most 239
bytes), BURST_PACKETS at most per burst: the last packet of a burst has burst_complete set, and
a burst at the end of the file gets NAK EOF (QGC ends a download on that; MAVSDK on the last
byte). Bursts share the bulk-data rate with log downloads (logs.BulkBudget). CalcFileCRC32 is
MAVLink's CRC32 (zlib's polynomial, starting at 0 and without the final inversion:
`mavlink_crc32`), computed a slice per tick for a large file so the loop never stalls.
"""

from __future__ import annotations

import errno
import os
import stat
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from bridge.files.runs import RunStore
from bridge.mavlink.dialect import mavlink as M
from bridge.mavlink.links import Channel

# opcodes
NONE, TERMINATE, RESET, LIST, OPEN_RO, READ, CREATE, WRITE, REMOVE, MKDIR, RMDIR, OPEN_WO, TRUNCATE, RENAME, \
    CRC32, BURST, LIST_WITH_TIME = range(17)
ACK, NAK = 128, 129
WRITES = frozenset((CREATE, WRITE, REMOVE, MKDIR, RMDIR, OPEN_WO, TRUNCATE, RENAME))
# NAK error codes
FAIL, FAIL_ERRNO, INVALID_DATA_SIZE, INVALID_SESSION, NO_SESSIONS, EOF, UNKNOWN_COMMAND, FILE_EXISTS, \
    FILE_PROTECTED, FILE_NOT_FOUND = range(1, 11)

HEADER = struct.Struct("<HBBBBBBI")  # seq, session, opcode, size, req_opcode, burst_complete, padding, offset
DATA_MAX = 239
PAYLOAD = 251
MAX_SESSIONS = 8  # files open at once, all clients together (MAVProxy alone runs up to 5 transfers)
SESSION_TIMEOUT_S = 10.0
RECLAIM_IDLE_S = 3.0  # a session idle this long gives its slot to a new one (ArduPilot's FTP_SESSION_TIMEOUT)
BURST_PACKETS = 64
CRC_SLICE = 256 * 1024  # bytes of a file hashed per tick
ARDUPILOT_PARAM_FILE = b"@PARAM/param.pck"  # ArduPilot's packed parameters (not in this tree)
REPLAY_KEEP = 64  # (client, session) pairs whose last reply is kept for a repeated request


def mavlink_crc32(data: bytes, crc: int = 0) -> int:
    """MAVLink FTP's CRC32 (PX4's and MAVSDK's crc32: reflected 0xEDB88320, start 0, no final
    XOR), from zlib's: zlib inverts on the way in and out."""
    return zlib.crc32(data, crc ^ 0xFFFFFFFF) ^ 0xFFFFFFFF


# ---- the virtual tree ------------------------------------------------------------------------------

@dataclass(frozen=True)
class Entry:
    name: str
    is_dir: bool
    size: int = 0
    mtime: int = 0
    host: Path | None = None  # a host file (regular, read without following links)
    make: Callable[[], bytes] | None = None  # or generated content


class Handle:
    """An open file: its size fixed at open; a host file read through its descriptor."""

    def __init__(self, entry: Entry) -> None:
        self.entry = entry
        self.fd: int | None = None
        self.data: bytes | None = None
        if entry.host is not None:
            fd = os.open(entry.host, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0))
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode):
                os.close(fd)
                raise IsADirectoryError(errno.EISDIR, "not a regular file")
            self.fd = fd
            self.size = st.st_size
        else:
            self.data = entry.make() if entry.make is not None else b""
            self.size = len(self.data)

    def read(self, offset: int, n: int) -> bytes:
        if offset >= self.size:
            return b""
        n = min(n, self.size - offset)
        if self.data is not None:
            return self.data[offset:offset + n]
        try:
            return os.pread(self.fd, n, offset)
        except OSError:
            return b""

    def close(self) -> None:
        if self.fd is not None:
            try:
                os.close(self.fd)
            except OSError:
                pass
            self.fd = None


class Tree:
    """The vehicle's virtual file system (see the module docstring)."""

    def __init__(self, runs: RunStore | None, param_file: Path | None, mission_file: Path | None,
                 generated: dict[str, dict[str, Callable[[], bytes]]]) -> None:
        self.runs = runs
        self.param_file = param_file
        self.mission_file = mission_file
        self.generated = generated  # directory -> name -> content

    def _host_file(self, path: Path | None) -> Entry | None:
        if path is None:
            return None
        try:
            st = os.lstat(path)
        except OSError:
            return None
        if not stat.S_ISREG(st.st_mode):
            return None
        return Entry(path.name, False, st.st_size, int(st.st_mtime), host=path)

    def children(self, parts: tuple[str, ...]) -> list[Entry] | None:
        """The entries of a directory, or None if `parts` names no directory."""
        if not parts:
            fixed = ("logs", "params", "mission")
            return [Entry(n, True) for n in (*fixed, *(g for g in self.generated if g not in fixed))]
        top, rest = parts[0], parts[1:]
        if top == "logs":
            runs = self.runs.closed_runs() if self.runs is not None else []
            if not rest:
                return [Entry(p.name, True, mtime=_mtime(p)) for _, p in runs]
            if len(rest) == 1:
                run = next((p for _, p in runs if p.name == rest[0]), None)
                if run is None:
                    return None
                out = []
                try:
                    with os.scandir(run) as it:
                        for e in it:
                            st = e.stat(follow_symlinks=False)
                            if stat.S_ISREG(st.st_mode):
                                out.append(Entry(e.name, False, st.st_size, int(st.st_mtime), host=Path(e.path)))
                except OSError:
                    return []
                return sorted(out, key=lambda x: x.name)
            return None
        if rest:
            return None
        if top == "params":
            out = [e for e in (self._host_file(self.param_file),) if e is not None]
            gen = self.generated.get("params", {})
            return out + [Entry(n, False, size=-1, make=f) for n, f in gen.items()]
        if top == "mission":
            return [e for e in (self._host_file(self.mission_file),) if e is not None]
        if top in self.generated:
            return [Entry(n, False, size=-1, make=f) for n, f in self.generated[top].items()]
        return None

    def lookup(self, path: str) -> Entry | None:
        """The entry a client's path names; None for anything the tree does not list."""
        parts = split(path)
        if parts is None:
            return None
        if not parts:
            return Entry("", True)
        entries = self.children(parts[:-1])
        if entries is None:
            return None
        return next((e for e in entries if e.name == parts[-1]), None)


def split(path: str) -> tuple[str, ...] | None:
    """A client's path as names; None if it has `.`, `..`, a backslash or a control character."""
    if any(c in path for c in "\\\0") or any(ord(c) < 32 for c in path):
        return None
    parts = tuple(p for p in path.split("/") if p)
    if any(p in (".", "..") for p in parts):
        return None
    return parts


def _mtime(p: Path) -> int:
    try:
        return int(p.stat().st_mtime)
    except OSError:
        return 0


# ---- the protocol ----------------------------------------------------------------------------------

Client = tuple  # (channel id, system ID, component ID): one ground station on one link


@dataclass
class Session:
    client: Client
    sid: int  # the session ID the client chose
    ch: Channel
    handle: Handle
    used_s: float
    burst: "Burst | None" = None

    @property
    def key(self) -> tuple:
        return self.client, self.sid


@dataclass
class Burst:
    seq: int  # of the next burst packet
    offset: int
    chunk: int
    left: int  # packets this burst may still send


@dataclass
class CrcJob:
    ch: Channel
    client: Client
    sid: int
    request: bytes
    seq: int
    handle: Handle
    at: int = 0
    crc: int = 0


@dataclass
class FtpCounters:
    requests: int = 0
    naks: int = 0
    bytes_sent: int = 0
    sessions_expired: int = 0
    sessions_reclaimed: int = 0  # idle ones closed for another client's OpenFileRO (ArduPilot's reuse)
    repeats: int = 0  # requests answered again from the reply cache
    by_error: dict = field(default_factory=dict)


class FtpService:
    def __init__(self, vehicle, tree: Tree) -> None:
        self.v = vehicle
        self.tree = tree
        self.sessions: dict[tuple, Session] = {}  # (client, session ID) -> the file it has open
        self.crc_jobs: dict[tuple, CrcJob] = {}  # (client, session ID) -> a CRC32 of a large file under way
        self.counters = FtpCounters()
        # (client, session ID) -> (request, reply): the last answer on that session, sent again for a
        # repeated request; least recently used first
        self._replies: dict[tuple, tuple[bytes, bytes]] = {}

    def handlers(self) -> dict:
        return {"FILE_TRANSFER_PROTOCOL": self._on_ftp}

    @property
    def refused(self) -> int:
        """Requests answered with a NAK other than EOF (the normal end of a list or a read)."""
        return self.counters.naks - self.counters.by_error.get(EOF, 0)

    # ---- replies -------------------------------------------------------------------------------
    def _send(self, ch: Channel, client: Client, payload: bytes) -> None:
        self.v.send(ch, M.MAVLink_file_transfer_protocol_message(0, client[1], client[2],
                                                                 list(payload.ljust(PAYLOAD, b"\0"))))

    @staticmethod
    def _pack(seq: int, session: int, opcode: int, req: int, offset: int = 0, data: bytes = b"",
              burst_complete: int = 0) -> bytes:
        return HEADER.pack(seq & 0xFFFF, session, opcode, len(data), req, burst_complete, 0, offset) + data

    def _reply(self, ch, client: Client, sid: int, request: bytes, payload: bytes) -> None:
        self._remember((client, sid), request, payload)
        self._send(ch, client, payload)

    def _remember(self, key: tuple, request: bytes, payload: bytes | None) -> None:
        """The last answer on (client, session), for a repeat of its request (None: still to come)."""
        self._replies.pop(key, None)
        self._replies[key] = (request, payload)
        while len(self._replies) > REPLAY_KEEP:
            self._replies.pop(next(iter(self._replies)))

    def _nak(self, seq: int, session: int, req: int, code: int, err: int | None = None) -> bytes:
        self.counters.naks += 1
        self.counters.by_error[code] = self.counters.by_error.get(code, 0) + 1
        return self._pack(seq + 1, session, NAK, req, data=bytes([code] if err is None else [code, err]))

    # ---- requests ------------------------------------------------------------------------------
    def _on_ftp(self, ch: Channel, msg, now_s: float) -> None:
        payload = bytes(msg.payload)
        if len(payload) < HEADER.size:
            payload = payload.ljust(HEADER.size, b"\0")
        seq, sid, opcode, size, _req, _bc, _pad, offset = HEADER.unpack_from(payload)
        if opcode in (ACK, NAK):  # a reply, not a request
            return
        client = (id(ch), msg.get_srcSystem(), msg.get_srcComponent())
        self.counters.requests += 1
        self._expire(now_s)
        request = payload[:HEADER.size + min(size, DATA_MAX)]
        key = (client, sid)
        last = self._replies.get(key)
        if last is not None and last[0] == request and opcode != BURST:  # repeated: the same answer
            self.counters.repeats += 1
            if last[1] is not None:  # (None: a CRC32 still being computed; its answer is on its way)
                self._send(ch, client, last[1])
            return
        if size > DATA_MAX:
            self._reply(ch, client, sid, request, self._nak(seq, sid, opcode, INVALID_DATA_SIZE))
            return
        data = payload[HEADER.size:HEADER.size + size]
        reply = self._handle(ch, client, seq, sid, opcode, size, offset, data, request, now_s)
        if reply is not None:
            self._reply(ch, client, sid, request, reply)

    def _path(self, data: bytes) -> str | None:
        raw = data.split(b"\0", 1)[0]
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            return None

    def _session(self, client: Client, sid: int, now_s: float) -> Session | None:
        s = self.sessions.get((client, sid))
        if s is not None:
            s.used_s = now_s
        return s

    def _handle(self, ch, client, seq, sid, opcode, size, offset, data, request, now_s) -> bytes | None:
        if opcode == NONE:
            return self._pack(seq + 1, sid, ACK, opcode)
        if opcode in WRITES:
            return self._nak(seq, sid, opcode, FILE_PROTECTED)
        if opcode == TERMINATE:
            if self._session(client, sid, now_s) is None:
                return self._nak(seq, sid, opcode, INVALID_SESSION)
            self._close((client, sid))
            return self._pack(seq + 1, sid, ACK, opcode)
        if opcode == RESET:  # the sender's own sessions, every one (ArduPilot's rule)
            for key in [k for k in self.sessions if k[0] == client]:
                self._close(key)
            for key in [k for k in self.crc_jobs if k[0] == client]:
                self.crc_jobs.pop(key).handle.close()
            return self._pack(seq + 1, sid, ACK, opcode)
        if opcode in (LIST, LIST_WITH_TIME):
            return self._list(seq, sid, opcode, offset, data)
        if opcode == OPEN_RO:
            return self._open(ch, client, seq, sid, data, now_s)
        if opcode == READ:
            s = self._session(client, sid, now_s)
            if s is None:
                return self._nak(seq, sid, opcode, INVALID_SESSION)
            s.burst = None
            if offset >= s.handle.size:
                return self._nak(seq, sid, opcode, EOF)
            chunk = s.handle.read(offset, min(size or DATA_MAX, DATA_MAX))
            self.counters.bytes_sent += len(chunk)
            return self._pack(seq + 1, sid, ACK, opcode, offset, chunk)
        if opcode == BURST:
            s = self._session(client, sid, now_s)
            if s is None:
                return self._nak(seq, sid, opcode, INVALID_SESSION)
            if offset >= s.handle.size:
                s.burst = None
                return self._nak(seq, sid, opcode, EOF)
            s.burst = Burst(seq + 1, offset, min(size or DATA_MAX, DATA_MAX), BURST_PACKETS)
            return None  # the data is the answer, from transmit
        if opcode == CRC32:
            return self._crc(ch, client, seq, sid, data, request)
        return self._nak(seq, sid, opcode, UNKNOWN_COMMAND)

    def _list(self, seq, sid, opcode, offset, data) -> bytes:
        path = self._path(data)
        parts = split(path) if path is not None else None
        entries = self.tree.children(parts) if parts is not None else None
        if entries is None:
            found = self.tree.lookup(path) if path is not None else None
            if found is not None and not found.is_dir:
                return self._nak(seq, sid, opcode, FAIL_ERRNO, errno.ENOTDIR)
            return self._nak(seq, sid, opcode, FILE_NOT_FOUND)
        if offset >= len(entries):
            return self._nak(seq, sid, opcode, EOF)
        out = b""
        for e in entries[offset:]:
            if e.is_dir:
                text = f"D{e.name}" + (f"\t0\t{e.mtime}" if opcode == LIST_WITH_TIME else "")
            else:
                size = e.size if e.size >= 0 else len(e.make()) if e.make is not None else 0
                text = f"F{e.name}\t{size}" + (f"\t{e.mtime}" if opcode == LIST_WITH_TIME else "")
            item = text.encode("utf-8", "replace") + b"\0"
            if len(out) + len(item) > DATA_MAX:
                break
            out += item
        if not out:  # one name too long for a packet: skip it, as the spec's 'S' entries do
            out = b"S\0"
        return self._pack(seq + 1, sid, ACK, opcode, offset, out)

    def _entry_for(self, data: bytes) -> tuple[Entry | None, int]:
        path = self._path(data)
        entry = self.tree.lookup(path) if path is not None else None
        if entry is None:
            return None, FILE_NOT_FOUND
        if entry.is_dir:
            return None, FAIL_ERRNO
        return entry, 0

    def _open(self, ch, client, seq, sid, data, now_s) -> bytes:
        if data.startswith(ARDUPILOT_PARAM_FILE):  # only a client of ArduPilot's conventions asks for it
            self.v.params.speaks(ch, c_cast=True)  # (MAVProxy, before it lists the parameters): params.py
        entry, code = self._entry_for(data)
        if entry is None:
            return self._nak(seq, sid, OPEN_RO, code, errno.EISDIR if code == FAIL_ERRNO else None)
        if (client, sid) in self.sessions:  # one file per session: close it first (ArduPilot's Fail)
            return self._nak(seq, sid, OPEN_RO, FAIL)
        if len(self.sessions) >= MAX_SESSIONS and not self._reclaim(now_s):
            return self._nak(seq, sid, OPEN_RO, NO_SESSIONS)
        try:
            handle = Handle(entry)
        except OSError:
            return self._nak(seq, sid, OPEN_RO, FILE_NOT_FOUND)
        self.sessions[(client, sid)] = Session(client, sid, ch, handle, now_s)
        return self._pack(seq + 1, sid, ACK, OPEN_RO, 0, struct.pack("<I", handle.size & 0xFFFFFFFF))

    def _reclaim(self, now_s: float) -> bool:
        """Close the session idle longest if it has been idle RECLAIM_IDLE_S (ArduPilot reuses such a
        slot for a new client); whether one was."""
        oldest = min(self.sessions.values(), key=lambda s: s.used_s)
        if now_s - oldest.used_s < RECLAIM_IDLE_S:
            return False
        self.counters.sessions_reclaimed += 1
        self._close(oldest.key)
        return True

    def _crc(self, ch, client, seq, sid, data, request) -> bytes | None:
        entry, code = self._entry_for(data)
        if entry is None:
            return self._nak(seq, sid, CRC32, code, errno.EISDIR if code == FAIL_ERRNO else None)
        try:
            handle = Handle(entry)
        except OSError:
            return self._nak(seq, sid, CRC32, FILE_NOT_FOUND)
        if handle.data is not None:
            handle.close()
            return self._pack(seq + 1, sid, ACK, CRC32, 0, struct.pack("<I", mavlink_crc32(handle.data)))
        key = (client, sid)
        old = self.crc_jobs.pop(key, None)  # one per session: a new request replaces it
        if old is not None:
            old.handle.close()
        while len(self.crc_jobs) >= MAX_SESSIONS:  # bounded: the oldest gives way
            self.crc_jobs.pop(next(iter(self.crc_jobs))).handle.close()
        self.crc_jobs[key] = CrcJob(ch, client, sid, request, seq, handle)
        self._remember(key, request, None)  # answered later: a repeat meanwhile waits for that answer
        return None

    def _close(self, key: tuple) -> None:
        s = self.sessions.pop(key, None)
        if s is not None:
            s.handle.close()

    def close(self) -> None:
        """Close every file open (the vehicle stops, or reboots)."""
        for key in list(self.sessions):
            self._close(key)
        for job in self.crc_jobs.values():
            job.handle.close()
        self.crc_jobs.clear()

    def _expire(self, now_s: float) -> None:
        for s in list(self.sessions.values()):
            if now_s - s.used_s > SESSION_TIMEOUT_S or s.ch.closed:
                self.counters.sessions_expired += 1
                self._close(s.key)

    # ---- output --------------------------------------------------------------------------------
    def transmit(self, now_s: float, budget) -> None:
        if not self.sessions and not self.crc_jobs:
            return
        self._expire(now_s)
        for key, job in list(self.crc_jobs.items()):
            piece = job.handle.read(job.at, CRC_SLICE)
            job.crc = mavlink_crc32(piece, job.crc)
            job.at += len(piece)
            if job.at >= job.handle.size or not piece:
                del self.crc_jobs[key]
                job.handle.close()
                if not job.ch.closed:
                    payload = self._pack(job.seq + 1, job.sid, ACK, CRC32, 0, struct.pack("<I", job.crc))
                    if self._replies.get(key, (None,))[0] == job.request:  # no later request on the session
                        self._remember(key, job.request, payload)
                    self._send(job.ch, job.client, payload)
        for s in list(self.sessions.values()):
            b = s.burst
            while b is not None and b.left > 0 and budget.take(b.chunk + 32):
                chunk = s.handle.read(b.offset, b.chunk)
                at_end = b.offset + len(chunk) >= s.handle.size or not chunk
                b.left -= 1
                last = at_end or b.left == 0
                self._send(s.ch, s.client, self._pack(b.seq, s.sid, ACK, BURST, b.offset, chunk, int(last)))
                self.counters.bytes_sent += len(chunk)
                b.seq += 1
                b.offset += len(chunk)
                s.used_s = now_s
                if last:
                    s.burst = None
                    b = None
