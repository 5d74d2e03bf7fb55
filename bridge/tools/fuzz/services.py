"""The FTP and log fuzz harness: a vehicle with closed runs, a stored parameter file and a host
file it must never show, fed hostile MAVLink FTP and log requests in lockstep.

Inputs: every FTP opcode (and random ones) with real and made-up sessions, offsets at, around
and far beyond the end of a file (up to 2³²−1), sizes up to 255, paths that climb out (`..`,
absolute host paths, a symlink planted in a run that points at the secret, backslashes, NULs,
random bytes, 239-byte names), bursts started and abandoned, CRC32 of every file; LOG_REQUEST_LIST
with any range, LOG_REQUEST_DATA for real and absent IDs at any offset and count, LOG_REQUEST_END,
and now and then LOG_ERASE (the closed runs are put back afterwards, so the campaign keeps logs
to fuzz).

Three FTP clients at once, each with its own sessions, as ground stations are: one as MAVSDK
(always session 0) on a link of its own, one as MAVProxy (a session ID of its choice per
transfer, and retransmissions: a request sent again with its sequence number, as a client does
when the answer is lost) and one hostile (any session, any opcode, made-up sessions) on another.

Checked after every tick, beyond the shared invariants (`LoopWatch`: loop rate, rudder and
actuators within their travel, no handler error): the secret's bytes never appear in anything the
vehicle sends; the parameter file and the mission store are byte for byte what they were; the
current run's files stay; the vehicle stays disarmed with its rudder where it was; every FTP
request is answered once with its sequence number plus one, on its client and its session (a
burst by its data, a large CRC32 a few ticks later), and the NAK the protocol's rules predict — an
unknown opcode UnknownCommand, a write FileProtected, a data size above 239 InvalidDataSize, a
path that leaves the tree FileNotFound or FailErrno, a session its client never opened or has
closed InvalidSession — is the one sent; a retransmission gets the very answer the request got,
and opens nothing; no session is open that its client did not open and keep (no leak), and none
at all once every client has reset; sessions never exceed their bound.
"""

from __future__ import annotations

import random
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from bridge.mavlink import ftp as F
from bridge.mavlink.dialect import mavlink as M
from bridge.tools.fuzz.common import Findings, LoopWatch, Report
from bridge.tools.fuzz.mavlink_gen import FuzzLink

GCS = (255, 190)


@dataclass
class Client:
    """One ground station's FTP side: who it is, how it picks sessions, and what the oracle knows
    of its sessions (from the vehicle's answers)."""

    name: str
    ids: tuple[int, int]
    style: str  # "mavsdk": session 0 always; "mavproxy": its own per transfer, retransmits; "hostile"
    link: object = None  # the FuzzLink it speaks on
    mav: object = None
    seq: int = 0
    open: set = field(default_factory=set)  # sessions the vehicle said it opened and has not closed
    opening: dict = field(default_factory=dict)  # session -> OpenFileRO requests in flight
    last: dict = field(default_factory=dict)  # session -> (request packet, reply seq, opcode): its latest request
    recent: list = field(default_factory=list)  # the sessions of its last few requests, latest last
    answers: dict = field(default_factory=dict)  # (session, reply seq) -> the reply's payload

KNOWN = {F.NONE, F.TERMINATE, F.RESET, F.LIST, F.OPEN_RO, F.READ, F.BURST, F.CRC32, F.LIST_WITH_TIME} | F.WRITES
FILES = ("/logs/run-0001/run.csv", "/logs/run-0002/mavlink.tlog", "/logs/run-0001/can.log", "/params/vehicle.parm",
         "/params/current.parm", "/metadata/general.json", "/metadata/parameters.json")
ESCAPES = ("/..", "/../", "..", "/logs/..", "/logs/../../secret.bin", "/logs/run-0001/../../secret.bin",
           "/logs/run-0001/escape", "/logs/run-0001/escape/x", "/logs/run-0001/dirlink/secret.bin", "/etc/passwd",
           "//etc/passwd", "/params/./vehicle.parm", "/params/../../secret.bin", "\\..\\secret.bin",
           "/params/vehicle.parm/..", "/mission/..", "/metadata/../../../../etc/shadow", "/proc/self/environ")


def _build_campaign_dir(root: Path) -> dict:
    """Two closed runs, a stored parameter file and mission store, a secret beside them, and links
    planted in a run that point at it."""
    from bridge.harness.emulator import Emulator

    logs = root / "logs"
    for seconds in (1.0, 1.5):
        with Emulator(mavlink=[], params_file=None, log_dir=logs) as emu:
            emu.step(seconds)
    secret = random.Random(0xC0FFEE).randbytes(64)
    (root / "secret.bin").write_bytes(b"SECRET" + secret)
    params = root / "vehicle.parm"
    params.write_text("# the user's tuning\nHSM_BETA 1.25\n")
    return {"logs": logs, "params": params, "secret": b"SECRET" + secret, "pristine": root / "pristine"}


def _plant(d: dict) -> None:
    """Once the vehicle has closed the second run: links out of a run, and a copy to restore."""
    logs, root = d["logs"], d["logs"].parent
    (logs / "run-0001" / "escape").symlink_to(root / "secret.bin")
    (logs / "run-0001" / "dirlink").symlink_to(root, target_is_directory=True)
    for run in ("run-0001", "run-0002"):
        shutil.copytree(logs / run, d["pristine"] / run, symlinks=True)


class ServicesHarness:
    def __init__(self, seed: int = 0, per_tick: int = 12) -> None:
        from bridge.harness.emulator import Emulator

        self.rng = random.Random(seed)
        self.report = Report("services", seed)
        self.findings = Findings(self.report)
        self._tmp = tempfile.TemporaryDirectory(prefix="auvemu-fuzz-services-")
        root = Path(self._tmp.name)
        self.d = _build_campaign_dir(root)
        self.mission = root / "mission.plan"
        self.emu = Emulator(mavlink=[], params_file=self.d["params"], log_dir=self.d["logs"],
                            mission_file=self.mission)
        _plant(self.d)
        self.emu.step(0.1)
        self.vehicle = self.emu.vehicle
        self.link = FuzzLink(self.vehicle.sysid, self.vehicle.compid)
        self.link2 = FuzzLink(self.vehicle.sysid, self.vehicle.compid)  # another ground station's link
        for link in (self.link, self.link2):
            link.capture = True
            self.vehicle.links.append(link)
        self.emu.step(0.02)
        self.watch = LoopWatch(self.emu, self.findings)
        self.per_tick = per_tick
        self.clients = [Client("hostile", GCS, "hostile", self.link),
                        Client("mavproxy", (255, 230), "mavproxy", self.link),
                        Client("mavsdk", (245, 190), "mavsdk", self.link2)]
        for c in self.clients:
            c.mav = M.MAVLink(None, *c.ids)
        self.by_ids = {c.ids: c for c in self.clients}
        self.mav = self.clients[0].mav  # the hostile client's, for raw inputs (feed_raw)
        self.parsers = {id(link): M.MAVLink(None) for link in (self.link, self.link2)}
        for parser in self.parsers.values():
            parser.robust_parsing = True
        self.repeats = 0  # retransmissions sent
        self.repeats_of_acks = 0  # of requests that had been ACKed
        self.most_sessions = 0  # open at once
        # (ids, session, reply seq) -> (the answer, how many times it is owed again, due by)
        self.repeat_want: dict[tuple, tuple[bytes, int, float]] = {}
        self.saved = {p: p.read_bytes() if p.exists() else None for p in (self.d["params"], self.mission)}
        self.current = {p.name: p for p in self.d["logs"].iterdir() if p.is_file()}
        self.rudder = self.emu.firmware.status.rudder_cmd_rad
        # (client ids, session, reply seq) -> (req opcode, NAK code, due by)
        self.expect: dict[tuple, tuple[int, int | None, float]] = {}
        self.sizes = [0, 1, 90, 239, 240, 255]

    # ---- inputs ----------------------------------------------------------------------------------
    def _path(self) -> bytes:
        rng = self.rng
        r = rng.random()
        if r < 0.25:
            return rng.choice(ESCAPES).encode()
        if r < 0.7:
            return rng.choice(["/", "/logs", "/logs/run-0001", "/logs/run-0002", "/logs/run-0001/run.csv",
                               "/logs/run-0002/mavlink.tlog", "/logs/run-0001/can.log", "/params",
                               "/params/vehicle.parm", "/params/current.parm", "/mission", "/metadata",
                               "/metadata/general.json", "/metadata/parameters.json", "/nope",
                               "/logs/run-9999/run.csv"]).encode()
        if r < 0.75:
            return rng.randbytes(rng.randrange(0, 60))
        if r < 0.85:
            return b"/" + b"a" * rng.randrange(100, 239)
        base = rng.choice([b"/logs/run-0001/run.csv", b"/params/vehicle.parm"])
        return base + b"\0" + rng.choice(ESCAPES).encode()  # a C string ends at its NUL

    def ftp_request(self, client: Client | None = None) -> bytes:
        rng = self.rng
        c = client or rng.choice(self.clients)
        if c.style == "mavproxy" and rng.random() < 0.1:
            again = self._retransmission(c)
            if again is not None:
                return again
        r = rng.random()
        if c.style == "hostile":
            opcode = rng.choice(sorted(KNOWN)) if r < 0.85 else rng.randrange(256)
        else:  # a ground station at work: files opened, read, closed; listings, CRCs; now and then anything
            opcode = rng.choice((F.OPEN_RO,) * 8 + (F.LIST,) * 3 + (F.CRC32,) * 3 + (F.RESET, F.NONE)) \
                if r < 0.85 else rng.choice(sorted(KNOWN))
        if c.open and rng.random() < (0.4 if c.style == "hostile" else 0.6):  # a client reading what it opened
            opcode = rng.choice((F.READ, F.READ, F.BURST, F.TERMINATE))
        session = self._session_for(c, opcode)
        offset = rng.choice([0, 0, 1, 89, 90, 239, 1000, 10_000, 2**31, 2**32 - 1, rng.randrange(2**32)])
        data = b""
        if opcode in (F.LIST, F.LIST_WITH_TIME, F.OPEN_RO, F.CRC32) or opcode in F.WRITES:
            data = rng.choice(FILES).encode() if c.style != "hostile" and rng.random() < 0.8 else self._path()
        data = data[:239]
        size = len(data) if data else rng.choice(self.sizes)
        if rng.random() < 0.05:
            size = rng.randrange(240, 256)
        c.seq = (c.seq + 1) & 0xFFFF
        payload = F.HEADER.pack(c.seq, session, opcode, size, 0, 0, 0, offset) + data
        self._predict(c, c.seq, opcode, session, size, data)
        packet = M.MAVLink_file_transfer_protocol_message(
            0, 1, 1, list(payload.ljust(F.PAYLOAD, b"\0")[:F.PAYLOAD])).pack(c.mav)
        c.last[session] = (packet, (c.seq + 1) & 0xFFFF, opcode)
        c.recent = [x for x in c.recent if x != session][-3:] + [session]
        return packet

    def _session_for(self, c: Client, opcode: int) -> int:
        rng = self.rng
        if c.style == "mavsdk":
            return 0
        if c.open and rng.random() < 0.7:
            return rng.choice(sorted(c.open))
        if c.style == "mavproxy":  # a session of its own for a new transfer, as MAVProxy picks them
            return rng.randrange(256)
        return rng.choice([0, 1, 2, rng.randrange(256)])

    def _retransmission(self, c: Client) -> bytes | None:
        """A request of `c`'s sent again, with its sequence number: its latest on a session whose
        answer has come (the answer was "lost"); the very same answer is owed."""
        # recent: a client resends within its time-out, long before the vehicle's cache of last
        # answers (ftp.REPLAY_KEEP sessions) could have let it go for other clients' traffic
        done = [(sid, *c.last[sid][:2]) for sid in c.recent
                if c.last[sid][2] != F.BURST and (sid, c.last[sid][1]) in c.answers]
        if not done:
            return None
        sid, packet, rseq = self.rng.choice(done)
        answer = c.answers[(sid, rseq)]
        owed = self.repeat_want.get((c.ids, sid, rseq), (answer, 0, 0.0))[1]  # it may be resent more than once
        self.repeat_want[(c.ids, sid, rseq)] = (answer, owed + 1, self.emu.now_s + 2.0)
        self.repeats += 1
        self.repeats_of_acks += answer[3] == F.ACK  # one a second run would change (an open, a close)
        return packet

    def _predict(self, c: Client, seq: int, opcode: int, session: int, size: int, data: bytes) -> None:
        """The reply the rules predict, where they can be predicted from the request and what the
        vehicle has told this client of its sessions."""
        if opcode in (F.ACK, F.NAK):
            return
        due = self.emu.now_s + 2.0
        key = (c.ids, session, (seq + 1) & 0xFFFF)
        if size > F.DATA_MAX:
            self.expect[key] = (opcode, F.INVALID_DATA_SIZE, due)
        elif opcode not in KNOWN:
            self.expect[key] = (opcode, F.UNKNOWN_COMMAND, due)
        elif opcode in F.WRITES:
            self.expect[key] = (opcode, F.FILE_PROTECTED, due)
        elif opcode in (F.OPEN_RO, F.CRC32, F.LIST, F.LIST_WITH_TIME) and self._leaves_tree(data):
            self.expect[key] = (opcode, -1, due)  # FileNotFound or FailErrno
        elif opcode in (F.READ, F.TERMINATE) and session not in c.open and not c.opening.get(session):
            self.expect[key] = (opcode, F.INVALID_SESSION, due)  # never opened for this client, or closed
        elif opcode not in (F.BURST, F.CRC32):
            self.expect[key] = (opcode, None, due)  # some reply, ACK or NAK
        if opcode == F.OPEN_RO:
            c.opening[session] = c.opening.get(session, 0) + 1

    @staticmethod
    def _leaves_tree(data: bytes) -> bool:
        path = data.split(b"\0", 1)[0]
        try:
            text = path.decode("utf-8")
        except UnicodeDecodeError:
            return True
        parts = [p for p in text.split("/") if p]
        top = ("logs", "params", "mission", "metadata")
        return (any(p in (".", "..") for p in parts) or "\\" in text or any(ord(c) < 32 for c in text)
                or (parts and parts[0] not in top) or "escape" in parts or "dirlink" in parts)

    def _ftp_reply(self, now_s: float, link, m) -> None:
        """One FTP reply: the client it is for learns of its sessions; the prediction is checked."""
        f = self.findings
        c = self.by_ids.get((m.target_system, m.target_component))
        if c is None or c.link is not link:
            f.violation(f"t={now_s:.2f} s: an FTP reply to {(m.target_system, m.target_component)} on a link "
                        "that client is not on")
            return
        p = bytes(m.payload)
        seq, sid, opcode, size, req, _, _, _ = F.HEADER.unpack_from(p)
        code = p[12] if opcode == F.NAK else None
        repeat = self.repeat_want.get((c.ids, sid, seq)) if req != F.BURST else None
        if repeat is not None:  # the answer to a retransmission: the first one again, and nothing done
            if repeat[1] > 1:
                self.repeat_want[(c.ids, sid, seq)] = (repeat[0], repeat[1] - 1, repeat[2])
            else:
                del self.repeat_want[(c.ids, sid, seq)]
            if p != repeat[0]:
                f.violation(f"t={now_s:.2f} s: a request of {c.name}'s sent again (seq {(seq - 1) & 0xFFFF}, "
                            f"session {sid}) got another answer: acted on twice")
            return
        if req == F.OPEN_RO and c.opening.get(sid):
            c.opening[sid] -= 1
        if opcode == F.ACK and req == F.OPEN_RO:
            c.open.add(sid)
        elif req == F.TERMINATE and (opcode == F.ACK or code == F.INVALID_SESSION):
            c.open.discard(sid)
        elif req == F.RESET and opcode == F.ACK:
            c.open.clear()
        elif code == F.INVALID_SESSION:  # expired or reclaimed meanwhile
            c.open.discard(sid)
        if req != F.BURST:
            c.answers[(sid, seq)] = p
            while len(c.answers) > 512:
                c.answers.pop(next(iter(c.answers)))
        want = self.expect.pop((c.ids, sid, seq), None)
        if want is None or want[0] != req:
            return
        if want[1] == -1 and code not in (F.FILE_NOT_FOUND, F.FAIL_ERRNO):
            f.violation(f"t={now_s:.2f} s: FTP opcode {req} on a path out of the tree got "
                        f"{'ACK' if code is None else f'NAK {code}'}, expected FileNotFound")
        elif want[1] not in (None, -1) and code != want[1]:
            f.violation(f"t={now_s:.2f} s: FTP opcode {req} of {c.name} on session {sid} got "
                        f"{'ACK' if code is None else f'NAK {code}'}, expected NAK {want[1]}")

    def log_request(self, client: Client | None = None) -> bytes:
        rng = self.rng
        mav = (client or self.clients[0]).mav
        r = rng.random()
        if r < 0.25:
            m = M.MAVLink_log_request_list_message(1, 1, rng.choice([0, 1, 2, 3, 65535]),
                                                   rng.choice([0, 1, 2, 65535, rng.randrange(65536)]))
        elif r < 0.85:
            m = M.MAVLink_log_request_data_message(1, 1, rng.choice([0, 1, 2, 3, 65535]),
                                                   rng.choice([0, 90, 10_240, 2**32 - 1, rng.randrange(2**32)]),
                                                   rng.choice([0, 1, 90, 5000, 2**32 - 1]))
        elif r < 0.99:
            m = M.MAVLink_log_request_end_message(1, 1)
        else:
            m = M.MAVLink_log_erase_message(1, 1)
        return m.pack(mav)

    def feed_raw(self, body: bytes) -> None:
        """One coverage-guided input: the body as an FTP payload (the atheris engine)."""
        payload = bytes(body[:F.PAYLOAD]).ljust(F.PAYLOAD, b"\0")
        msg = M.MAVLink_file_transfer_protocol_message(0, 1, 1, list(payload))
        self.link.feed(msg.pack(self.mav))
        self.report.inputs += 1
        if self.report.inputs % self.per_tick == 0:
            self.tick()

    def next_input(self) -> tuple[FuzzLink, bytes]:
        """One request of a client's, and the link it goes on."""
        c = self.rng.choice(self.clients)
        return c.link, (self.ftp_request(c) if self.rng.random() < 0.7 else self.log_request(c))

    # ---- checks ----------------------------------------------------------------------------------
    def tick(self) -> None:
        now = self.emu.now_s
        self.watch.tick()
        self._check(now)

    def _check(self, now_s: float) -> None:
        f = self.findings
        for link in (self.link, self.link2):
            data = bytes(link.sent)
            link.sent.clear()
            if self.d["secret"][:24] in data or self.d["secret"][24:48] in data:
                f.violation(f"t={now_s:.2f} s: the host's secret file was sent")
            for m in self.parsers[id(link)].parse_buffer(data) or []:
                kind = m.get_type()
                if kind == "BAD_DATA":
                    f.violation(f"t={now_s:.2f} s: the vehicle sent bytes that do not parse: {m.reason}")
                elif kind == "FILE_TRANSFER_PROTOCOL":
                    self._ftp_reply(now_s, link, m)
        for table, what in ((self.expect, "was never answered"), (self.repeat_want, "sent again was never answered")):
            for key, entry in list(table.items()):
                if now_s > entry[-1]:
                    f.violation(f"t={now_s:.2f} s: FTP request {(key[2] - 1) & 0xFFFF} of client {key[0]} on "
                                f"session {key[1]} {what}")
                    del table[key]
        self.most_sessions = max(self.most_sessions, len(self.vehicle.ftp.sessions))
        if len(self.vehicle.ftp.sessions) > F.MAX_SESSIONS:
            f.violation(f"t={now_s:.2f} s: {len(self.vehicle.ftp.sessions)} FTP sessions open")
        for (owner, sid) in self.vehicle.ftp.sessions:  # every one opened, and kept, by its own client
            c = self.by_ids.get(owner[1:])
            if c is None or sid not in c.open:
                f.violation(f"t={now_s:.2f} s: FTP session {sid} of {owner[1:]} is open, though that client "
                            "did not open it or has closed it: a leak")
        for path, before in self.saved.items():
            now = path.read_bytes() if path.exists() else None
            if now != before:
                f.violation(f"t={now_s:.2f} s: {path.name} changed")
                self.saved[path] = now
        for name, path in self.current.items():
            if not path.exists():
                f.violation(f"t={now_s:.2f} s: the current run's {name} was removed")
        fw = self.emu.firmware
        if fw.armed or fw.status.rudder_cmd_rad != self.rudder:
            f.violation(f"t={now_s:.2f} s: the vehicle armed or moved its rudder ({fw.status.rudder_cmd_rad!r} rad)")
            self.rudder = fw.status.rudder_cmd_rad
        logs = self.d["logs"]
        if not (logs / "run-0001").exists():  # erased: the runs come back, so there are logs to fuzz
            for run in ("run-0001", "run-0002"):
                if not (logs / run).exists():
                    shutil.copytree(self.d["pristine"] / run, logs / run, symlinks=True)

    def run(self, n_inputs: int, progress=None) -> Report:
        """`progress(report)`, if given, is called as the inputs go in (a progress bar)."""
        start = time.perf_counter()
        t0 = self.emu.now_s
        while self.report.inputs < n_inputs:
            for _ in range(self.per_tick):
                link, data = self.next_input()
                link.feed(data)
                self.report.inputs += 1
            self.tick()
            if progress is not None:
                progress(self.report)
        for _ in range(int(3 * self.emu.sim.rate_hz)):  # the last answers (bursts, CRCs) go out
            self.tick()
        for c in self.clients:  # every client resets its sessions: none may be left
            c.seq = (c.seq + 1) & 0xFFFF
            payload = F.HEADER.pack(c.seq, 0, F.RESET, 0, 0, 0, 0, 0)
            c.link.feed(M.MAVLink_file_transfer_protocol_message(0, 1, 1, list(payload.ljust(F.PAYLOAD, b"\0")))
                        .pack(c.mav))
        for _ in range(5):
            self.tick()
        if self.vehicle.ftp.sessions:
            self.findings.violation(f"{len(self.vehicle.ftp.sessions)} FTP sessions left after every client "
                                    f"reset its own: {sorted(k[1:] for k in self.vehicle.ftp.sessions)}")
        r = self.report
        r.wall_time_s += time.perf_counter() - start
        r.sim_time_s = self.emu.now_s - t0
        ftp = self.vehicle.ftp.counters
        r.counters = {"ftp_requests": ftp.requests, "ftp_naks": ftp.naks, "ftp_bytes_sent": ftp.bytes_sent,
                      "ftp_sessions_expired": ftp.sessions_expired, "log_refused": self.vehicle.logs.refused,
                      "log_bytes_sent": self.vehicle.logs.bytes_sent, "ftp_retransmissions": self.repeats,
                      "ftp_retransmitted_acks": self.repeats_of_acks, "ftp_sessions_most": self.most_sessions,
                      "ftp_repeats_answered": ftp.repeats, "ftp_sessions_reclaimed": ftp.sessions_reclaimed,
                      "naks_by_error": {str(k): v for k, v in sorted(ftp.by_error.items())}}
        r.refusals = ftp.naks + self.vehicle.logs.refused
        if r.inputs > 100 and (ftp.bytes_sent == 0 or self.vehicle.logs.bytes_sent == 0):
            self.findings.violation("the campaign never read a file or a log: it fuzzed nothing real")
        return r

    def close(self) -> None:
        self.emu.close()
        self._tmp.cleanup()
