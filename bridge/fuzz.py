"""Fuzzing the vehicle's untrusted inputs: MAVLink bytes, CAN frames, and the files a user loads.

Three harnesses, each in-process and in simulated time (no sockets, no sleeps), each checking
the same invariants after every input or tick:

* no exception escapes (a handler that fails is counted by the vehicle as `handler_errors`;
  that too is a failure here);
* the control loop keeps its rate: the firmware's status tick count advances by exactly one per
  period of simulated time, and the control task's timestamp is that period's (it neither
  skipped nor ran twice nor ran late in a tick);
* the rudder command is finite and within ±RUD_LIMIT_DEG, and so is what the servo was told;
* no parameter changes except through a PARAM_SET that an independent oracle predicts valid
  (or SET_MESSAGE_INTERVAL, which writes a stream rate);
* every refusal is counted: the vehicle's counters must equal what the oracle counted.

`MavlinkHarness` feeds the vehicle's receive path (`MavlinkVehicle.receive` through an in-memory
link) with random bytes, mutated packets, valid-CRC packets (MAVLink 1 and 2, signed or not) of
every message the vehicle handles with hostile field values, and replayed and reordered packets.
`CanHarness` injects frames on the loopback CAN bus that the firmware's port and the plant
board's port share: random frames, bad transfer CRCs, wrong toggle bits, missing frames, transfer
ID wraps, unknown nodes and spoofed data, at line rate, and drops and duplicates frames of the
real traffic. `FileHarness` writes mutated configuration, mission and parameter files and loads
them the way the CLI does: each must load, or fail with one line naming the file.

`main` is the long campaign (`auvemu fuzz`); it prints one JSON summary. `--engine atheris`
runs a coverage-guided campaign instead, if the optional `atheris` package is installed.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import random
import struct
import sys
import tempfile
import time
import traceback
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

from autopilot.params import BY_NAME, PARAMS, STREAMS, Params
from bridge.mavlink.dialect import mavlink as M
from bridge.mavlink.links import Channel, Link

F32_MAX = 3.4028234663852886e38
F32_TINY = 1.401298464324817e-45
NAN, INF = math.nan, math.inf
INTERESTING_FLOATS = (NAN, INF, -INF, 0.0, -0.0, 1.0, -1.0, 0.5, 2.0, 3.0, 4.0, 9.0, 19.0, 90.0, 180.0, 360.0,
                      -360.0, 400.0, 1e-6, 65504.0, 1e9, -1e9, F32_MAX, -F32_MAX, F32_TINY, -F32_TINY,
                      1.1754943508222875e-38)
INTERESTING_DOUBLES = INTERESTING_FLOATS + (1e308, -1e308, 1.7976931348623157e308, 5e-324)
INT_RANGES = {"B": (0, 0xFF), "b": (-0x80, 0x7F), "H": (0, 0xFFFF), "h": (-0x8000, 0x7FFF),
              "I": (0, 0xFFFFFFFF), "i": (-0x80000000, 0x7FFFFFFF), "Q": (0, 2**64 - 1), "q": (-2**63, 2**63 - 1)}
MAX_VIOLATIONS_KEPT = 20

# ---------------------------------------------------------------------------------------------
# Reports and the invariants every harness shares
# ---------------------------------------------------------------------------------------------


@dataclass
class Report:
    """What a campaign did and found; `ok` when nothing escaped and no invariant broke."""

    target: str
    seed: int
    inputs: int = 0
    refusals: int = 0
    exceptions: int = 0
    violations: int = 0
    wall_time_s: float = 0.0
    sim_time_s: float = 0.0
    counters: dict = field(default_factory=dict)
    findings: list[str] = field(default_factory=list)  # the first few, for a human

    @property
    def ok(self) -> bool:
        return self.exceptions == 0 and self.violations == 0

    def as_dict(self) -> dict:
        return {
            "target": self.target, "seed": self.seed, "inputs": self.inputs, "refusals": self.refusals,
            "exceptions": self.exceptions, "violations": self.violations,
            "wall_time_s": round(self.wall_time_s, 3), "sim_time_s": round(self.sim_time_s, 3),
            "inputs_per_s": round(self.inputs / self.wall_time_s) if self.wall_time_s > 0 else None,
            "counters": self.counters, "findings": self.findings,
        }


class Findings:
    """Collects exceptions and invariant violations (keeping the first few verbatim)."""

    def __init__(self, report: Report) -> None:
        self.report = report

    def _keep(self, text: str) -> None:
        if len(self.report.findings) < MAX_VIOLATIONS_KEPT:
            self.report.findings.append(text)

    def violation(self, text: str) -> None:
        self.report.violations += 1
        self._keep(f"violation: {text}")

    def exception(self, where: str, exc: BaseException, reproducer: str = "") -> None:
        self.report.exceptions += 1
        tb = traceback.extract_tb(exc.__traceback__)
        at = f" at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno}" if tb else ""
        self._keep(f"exception in {where}: {type(exc).__name__}: {exc}{at}{' ' + reproducer if reproducer else ''}")


class LoopWatch:
    """The control loop's invariants, checked after every tick: the tick count advances by one per
    period, the firmware's rudder command is finite and within its limit, and so are the
    commands the plant's servo and ESC act on."""

    def __init__(self, emu, findings: Findings) -> None:
        self.emu = emu
        self.f = findings
        self._ticks = emu.firmware.status.ticks

    def tick(self) -> None:
        """Run one tick of the whole vehicle and check the loop's invariants."""
        sched = self.emu.sim.scheduler
        now = sched.now_s
        try:
            sched.step()
        except Exception as e:  # noqa: BLE001 - this is what we are looking for
            self.f.exception(f"the tick at {now:.2f} s", e)
            sched.tick += 1  # keep time moving so the campaign can go on
        self.check(now)

    def check(self, now_s: float) -> None:
        fw = self.emu.firmware
        st = fw.status
        self._ticks += 1
        if st.ticks != self._ticks:
            self.f.violation(f"t={now_s:.2f} s: firmware ticks {st.ticks}, expected {self._ticks} "
                             "(the loop lost its rate)")
            self._ticks = st.ticks
        if abs(st.t - now_s) > 1e-9:
            self.f.violation(f"t={now_s:.2f} s: the control task last ran at {st.t:.4f} s")
        limit = fw.controller.rudder_limit_rad
        r = st.rudder_cmd_rad
        if not (math.isfinite(r) and abs(r) <= limit * (1 + 1e-9)):
            self.f.violation(f"t={now_s:.2f} s: rudder command {r!r} rad outside ±{limit:.4f} rad")
        board = self.emu.sim.board
        servo = board.servo
        if not (math.isfinite(servo.command_rad) and abs(servo.command_rad) <= servo.limit_rad * (1 + 1e-9)):
            self.f.violation(f"t={now_s:.2f} s: servo command {servo.command_rad!r} rad outside "
                             f"±{servo.limit_rad:.4f}")
        esc = board.esc
        if not (math.isfinite(esc.command_radps) and abs(esc.command_radps) <= esc.max_speed_radps * (1 + 1e-9)):
            self.f.violation(f"t={now_s:.2f} s: ESC command {esc.command_radps!r} rad/s outside "
                             f"±{esc.max_speed_radps}")
        h = self.emu.vehicle.counters.handler_errors
        if h:
            self.f.violation(f"t={now_s:.2f} s: {h} MAVLink handler error(s): {self.emu.vehicle.last_handler_error}")
            self.emu.vehicle.counters.handler_errors = 0


def _emulator(**kw):
    from bridge.api import Emulator

    emu = Emulator(mavlink=[], params_file=None, **kw)
    emu.step(0.1)  # hear the bus nodes
    return emu


# ---------------------------------------------------------------------------------------------
# MAVLink: an in-memory link, a packet builder, and the generators
# ---------------------------------------------------------------------------------------------


class FuzzLink(Link):
    """An in-memory MAVLink endpoint: what `feed` is given arrives at the next `receive`, one
    chunk at a time as a socket would deliver it; what the vehicle writes is counted (and kept
    while `capture` is on)."""

    def __init__(self, sysid: int, compid: int) -> None:
        super().__init__("fuzz:in-process")
        self.inbox: list[bytes] = []
        self.capture = False
        self.sent = bytearray()
        self.channels.append(Channel(self, "fuzz", self._send, sysid, compid))

    @property
    def channel(self) -> Channel:
        return self.channels[0]

    def _send(self, data: bytes) -> None:
        self.counters.bytes_out += len(data)
        if self.capture:
            self.sent += data

    def feed(self, data: bytes) -> None:
        self.inbox.append(bytes(data))

    def poll(self) -> list[tuple[Channel, bytes]]:
        if not self.inbox:
            return []
        ch = self.channels[0]
        out = [(ch, d) for d in self.inbox]
        self.counters.bytes_in += sum(len(d) for d in self.inbox)
        self.inbox = []
        return out


def x25(data: bytes) -> int:
    return M.x25crc(data).crc


@dataclass
class Signer:
    """MAVLink 2 signing of packets we build: a key, a link ID and a timestamp that only grows.
    A `ledger` records, per signing stream (link ID, system, component), the newest timestamp
    the key's holder has used: nobody else can legitimately move a stream further."""

    key: bytes
    link_id: int = 0
    timestamp: int = 0
    ledger: dict | None = None

    def sign(self, packet: bytes, timestamp: int | None = None) -> bytes:
        if timestamp is None:
            self.timestamp += 1
            timestamp = self.timestamp
        if self.ledger is not None:
            stream = (self.link_id, packet[5], packet[6])
            self.ledger[stream] = max(self.ledger.get(stream, 0), timestamp)
        block = bytes([self.link_id]) + struct.pack("<Q", timestamp)[:6]
        digest = hashlib.sha256(self.key + packet + block).digest()[:6]
        return packet + block + digest


def frame_v2(msg_id: int, crc_extra: int, payload: bytes, seq: int, sysid: int, compid: int,
             signer: Signer | None = None, timestamp: int | None = None, trim: bool = True,
             incompat: int = 0) -> bytes:
    """A MAVLink 2 packet with a correct CRC (and signature, given a signer)."""
    payload = payload[:255]
    if trim:
        payload = payload.rstrip(b"\0") or payload[:1]
    flags = incompat | (M.MAVLINK_IFLAG_SIGNED if signer is not None else 0)
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), flags, 0, seq & 0xFF, sysid & 0xFF, compid & 0xFF,
                         msg_id & 0xFFFF, (msg_id >> 16) & 0xFF)
    crc = x25(header[1:] + payload + bytes([crc_extra]))
    packet = header + payload + struct.pack("<H", crc)
    return signer.sign(packet, timestamp) if signer is not None else packet


def frame_v1(msg_id: int, crc_extra: int, payload: bytes, seq: int, sysid: int, compid: int) -> bytes:
    """A MAVLink 1 packet with a correct CRC (message IDs below 256 only)."""
    payload = payload[:255]
    header = struct.pack("<BBBBBB", 0xFE, len(payload), seq & 0xFF, sysid & 0xFF, compid & 0xFF, msg_id & 0xFF)
    crc = x25(header[1:] + payload + bytes([crc_extra]))
    return header + payload + struct.pack("<H", crc)


BY_MSGNAME = {cls.msgname: cls for cls in M.mavlink_map.values()}
PARAM_NAMES = [p.name for p in PARAMS]
STREAM_IDS = [getattr(M, f"MAVLINK_MSG_ID_{name}") for _, name, _ in STREAMS]
REQUESTABLE_IDS = STREAM_IDS + [M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, M.MAVLINK_MSG_ID_HOME_POSITION,
                                M.MAVLINK_MSG_ID_AVAILABLE_MODES, M.MAVLINK_MSG_ID_PARAM_VALUE,
                                M.MAVLINK_MSG_ID_HEARTBEAT, 0, 1, 65535, 16777215]
INT_PARAM_TYPES = (M.MAV_PARAM_TYPE_UINT8, M.MAV_PARAM_TYPE_INT8, M.MAV_PARAM_TYPE_UINT16,
                   M.MAV_PARAM_TYPE_INT16, M.MAV_PARAM_TYPE_UINT32, M.MAV_PARAM_TYPE_INT32)
_INT_FMT = {M.MAV_PARAM_TYPE_UINT8: "<B3x", M.MAV_PARAM_TYPE_INT8: "<b3x", M.MAV_PARAM_TYPE_UINT16: "<H2x",
            M.MAV_PARAM_TYPE_INT16: "<h2x", M.MAV_PARAM_TYPE_UINT32: "<I", M.MAV_PARAM_TYPE_INT32: "<i"}
_INT_LIMITS = {M.MAV_PARAM_TYPE_UINT8: (0, 255), M.MAV_PARAM_TYPE_INT8: (-128, 127),
               M.MAV_PARAM_TYPE_UINT16: (0, 65535), M.MAV_PARAM_TYPE_INT16: (-32768, 32767),
               M.MAV_PARAM_TYPE_UINT32: (0, 2**32 - 1), M.MAV_PARAM_TYPE_INT32: (-2**31, 2**31 - 1)}


def f32(x: float) -> float:
    """x as it arrives in a float32 field (the nearest float32; ±inf beyond the range)."""
    try:
        return struct.unpack("<f", struct.pack("<f", x))[0]
    except OverflowError:
        return math.copysign(INF, x)


def bytewise(value: int, param_type: int) -> float:
    """The float a PARAM_SET carries for an integer sent byte-wise (MAVSDK, QGC)."""
    return struct.unpack("<f", struct.pack(_INT_FMT[param_type], value))[0]


class MavGen:
    """Generators of MAVLink inputs. Field values come from pools that reach the vehicle's
    decisions (its own system ID, every command it handles, every parameter name, in-range and
    boundary values) and from hostile ones (NaN, ±inf, extremes, wrong targets, random bits)."""

    def __init__(self, rng: random.Random, vehicle) -> None:
        self.rng = rng
        self.sysid = vehicle.sysid
        self.compid = vehicle.compid
        self.handled = sorted(k for k in vehicle._handlers if k in BY_MSGNAME)
        self.classes = [BY_MSGNAME[k] for k in self.handled]
        # a new signing key makes the rest of a tick's inputs stale: keep key changes rare
        self.weights = [0.05 if k == "SETUP_SIGNING" else 1.0 for k in self.handled]
        self.commands = sorted(vehicle.commands.table)
        self.all_classes = list(M.mavlink_map.values())
        self.seq = 0
        self.gcs = (255, 190)

    # ---- field values ---------------------------------------------------------------------
    def f32(self) -> float:
        rng = self.rng
        r = rng.random()
        if r < 0.45:
            return rng.choice(INTERESTING_FLOATS)
        if r < 0.85:
            return f32(round(rng.uniform(-400.0, 400.0), rng.randrange(0, 4)))
        return struct.unpack("<f", rng.randbytes(4))[0]

    def f64(self) -> float:
        rng = self.rng
        r = rng.random()
        if r < 0.5:
            return rng.choice(INTERESTING_DOUBLES)
        if r < 0.85:
            return rng.uniform(-1e3, 1e3)
        return struct.unpack("<d", rng.randbytes(8))[0]

    def integer(self, code: str) -> int:
        lo, hi = INT_RANGES[code]
        rng = self.rng
        r = rng.random()
        if r < 0.3:
            return rng.choice((lo, hi, 0, 1, lo + 1, hi - 1, -1 if lo < 0 else 2))
        if r < 0.7:
            return max(lo, min(hi, rng.randrange(-5, 20)))
        return rng.randint(lo, hi)

    def target_system(self) -> int:
        return self.rng.choices((self.sysid, 0, self.sysid + 1, 255, self.rng.randrange(256)),
                                (55, 20, 10, 5, 10))[0]

    def target_component(self) -> int:
        return self.rng.choices((self.compid, 0, 190, self.rng.randrange(256)), (55, 25, 10, 10))[0]

    def param_id(self) -> bytes:
        rng = self.rng
        r = rng.random()
        name = rng.choice(PARAM_NAMES).encode()
        if r < 0.75:
            return name
        if r < 0.82:
            return (name + b"\0" + rng.randbytes(3))[:16]
        if r < 0.87:
            return name.lower()
        if r < 0.9:
            return b" " + name[:14] + b" "
        if r < 0.95:
            return rng.randbytes(rng.randrange(0, 17))
        return rng.choice((b"", b"\0" * 16, b"X" * 16, b"\xff" * 16, b"SYS_PARAM_VER"))

    def value(self, name: str, code: str, count: int):
        """A value for field `name` of struct type `code` (`count` > 0: an array)."""
        rng = self.rng
        if code == "c":  # char[count]
            if name == "param_id":
                return self.param_id()
            return rng.randbytes(rng.randrange(0, count + 1))
        if count:
            if name == "q":
                return self.quaternion()
            if name == "secret_key":
                return [0] * count if rng.random() < 0.3 else list(rng.randbytes(count))
            if name == "payload":
                body = bytearray(rng.randbytes(count))
                if rng.random() < 0.5:
                    body[3] = rng.choice((1, 2, 3, 4, 5, 128, 129, 255))  # an FTP opcode
                return list(body)
            return [self.value(name, code, 0) for _ in range(count)]
        if code == "f":
            return self.f32()
        if code == "d":
            return self.f64()
        lo, hi = INT_RANGES[code]
        x = self._integer_for(name, code)
        return x if lo <= x <= hi else lo + (x - lo) % (hi - lo + 1)

    def _integer_for(self, name: str, code: str) -> int:
        rng = self.rng
        if name in ("target_system", "target"):
            return self.target_system()
        if name == "target_component":
            return self.target_component()
        if name == "command":
            return rng.choice(self.commands) if rng.random() < 0.85 else self.integer(code)
        if name == "confirmation":
            return 0 if rng.random() < 0.7 else rng.randrange(256)
        if name == "mission_type":
            return rng.choices((0, 1, 2, 255, rng.randrange(256)), (80, 5, 5, 5, 5))[0]
        if name in ("seq", "count", "start_index", "end_index"):
            return rng.choices((rng.randrange(0, 4), rng.randrange(0, 20), 1000, 1001, INT_RANGES[code][1]),
                               (60, 20, 5, 5, 10))[0]
        if name == "frame":
            return rng.choice((0, 1, 2, 3, 5, 6, 0, 3, rng.randrange(256)))
        if name == "coordinate_frame":
            return rng.choice((1, 7, 8, 9, 12, 20, 21, rng.randrange(256)))
        if name == "type_mask":
            pos = 0b111111111
            return rng.choice((0, pos | 0x800, pos | 0x400, pos, pos | 0xC00, 0x80, 0x04, 0x84, 0xFF,
                               self.integer(code)))
        if name == "type" and code == "B":
            return M.MAV_TYPE_GCS if rng.random() < 0.7 else rng.randrange(256)
        if name == "r" and code == "h":
            return rng.choice((rng.randint(-1000, 1000), -1000, 1000, 1001, -1001, -32768, 32767, 0))
        if name == "param_type":
            return rng.choice((M.MAV_PARAM_TYPE_REAL32, M.MAV_PARAM_TYPE_INT32, *INT_PARAM_TYPES,
                               M.MAV_PARAM_TYPE_REAL64, 0, 11, 255))
        if name == "param_index":
            return rng.choice((-1, -1, 0, 1, len(PARAM_NAMES) - 1, len(PARAM_NAMES), 32767, -32768))
        if name == "tc1":
            return 0 if rng.random() < 0.6 else self.integer(code)
        return self.integer(code)

    def quaternion(self) -> list[float]:
        rng = self.rng
        r = rng.random()
        if r < 0.5:
            yaw = rng.uniform(-4.0, 4.0)
            return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        if r < 0.7:
            return [0.0, 0.0, 0.0, 0.0]
        return [self.f32() for _ in range(4)]

    # ---- whole messages -------------------------------------------------------------------
    def fields(self, cls) -> dict:
        """Hostile but pointed values for every field of message class `cls`."""
        codes = bytes(cls.native_format)[1:].decode()
        values = {}
        for name, code, count in zip(cls.ordered_fieldnames, codes, cls.array_lengths):
            values[name] = self.value(name, code, count)
        special = getattr(self, f"_fields_{cls.msgname.lower()}", None)
        if special is not None:
            special(values)
        return values

    def _fields_param_set(self, v: dict) -> None:
        """Half of the PARAM_SETs carry a value the parameter could take (in range, boundaries,
        its default), by the type a real ground station would send it with."""
        rng = self.rng
        name = v["param_id"].split(b"\0", 1)[0].decode("ascii", "replace").strip()
        p = BY_NAME.get(name)
        if p is None or rng.random() < 0.4:
            return
        if p.integer:
            if p.choices:
                x = rng.choice(list(p.choices))
            else:
                x = rng.choice((int(p.min), int(p.max), int(p.default), rng.randint(int(p.min), int(min(p.max, 1e6)))))
            ptype = rng.choices((M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_TYPE_REAL32, rng.choice(INT_PARAM_TYPES)),
                                (60, 30, 10))[0]
            if ptype == M.MAV_PARAM_TYPE_REAL32:
                v["param_value"] = float(x)
            else:
                lo, hi = _INT_LIMITS[ptype]
                v["param_value"] = bytewise(max(lo, min(hi, x)), ptype)
            v["param_type"] = ptype
        else:
            x = rng.choice((p.min, p.max, p.default, rng.uniform(p.min, p.max), rng.uniform(p.min, p.max)))
            v["param_value"] = f32(x)
            v["param_type"] = M.MAV_PARAM_TYPE_REAL32

    def _command_params(self, command: int) -> list[float]:
        rng = self.rng
        p = [self.f32() for _ in range(7)]
        c = M
        if rng.random() < 0.3:
            return p
        if command == c.MAV_CMD_COMPONENT_ARM_DISARM:
            p[0] = rng.choice((1.0, 1.0, 0.0, 0.0, 2.0, NAN, -1.0))
            p[1] = rng.choice((0.0, 21196.0, 2989.0, NAN))
        elif command == c.MAV_CMD_DO_SET_MODE:
            p[0] = rng.choice((1.0, 1.0, 129.0, 0.0, NAN, 1e30))
            p[1] = rng.choice((0.0, 3.0, 4.0, 4.0, 19.0, 9.0, 2.0, 4.5, NAN, -1.0))
        elif command == c.MAV_CMD_DO_SET_STANDARD_MODE:
            p[0] = rng.choice((float(c.MAV_STANDARD_MODE_MISSION), 0.0, 1.0, 2.0, NAN, 1e30))
        elif command == c.MAV_CMD_CONDITION_YAW:
            p[0] = rng.choice((rng.uniform(0, 360), rng.uniform(-360, 360), 0.0, 360.0, 361.0, -1.0, NAN, INF))
            p[1] = rng.choice((0.0, 5.0, rng.uniform(0, 40), -1.0, NAN, INF, 1e30, F32_TINY))
            p[2] = rng.choice((-1.0, 0.0, 1.0, 2.0, NAN))
            p[3] = rng.choice((0.0, 1.0, 2.0, NAN))
        elif command == c.MAV_CMD_DO_CHANGE_SPEED:
            p[1] = rng.choice((rng.uniform(0, 3), -1.0, 0.0, 3.0, 5.0, NAN, INF, -2.0))
        elif command in (c.MAV_CMD_SET_MESSAGE_INTERVAL, c.MAV_CMD_GET_MESSAGE_INTERVAL):
            p[0] = float(rng.choice(STREAM_IDS + [0, 1, 65535, 16777215])) if rng.random() < 0.9 else NAN
            p[1] = rng.choice((-1.0, 0.0, 1e5, 1e6, 2e4, 1.0, F32_TINY, F32_MAX, NAN, -5.0, INF, 1e-3))
        elif command == c.MAV_CMD_REQUEST_MESSAGE:
            p[0] = float(rng.choice(REQUESTABLE_IDS)) if rng.random() < 0.9 else rng.choice((NAN, -1.0, 1e30))
            p[1] = rng.choice((0.0, 1.0, 2.0, 5.0, -1.0, 1e9, NAN, float(rng.randrange(70))))
        elif command == c.MAV_CMD_PREFLIGHT_STORAGE:
            p[0] = rng.choice((0.0, 1.0, 2.0, 3.0, NAN))
        elif command in (c.MAV_CMD_DO_SET_MISSION_CURRENT, c.MAV_CMD_MISSION_START):
            p[0] = rng.choice((0.0, 1.0, 2.0, -1.0, 1e9, 2.5, NAN, INF))
        return p

    def _fields_command_long(self, v: dict) -> None:
        for i, x in enumerate(self._command_params(v["command"]), 1):
            v[f"param{i}"] = x

    def _fields_command_int(self, v: dict) -> None:
        p = self._command_params(v["command"])
        for i in range(4):
            v[f"param{i + 1}"] = p[i]
        if self.rng.random() < 0.7:
            v["x"] = int(p[4]) if math.isfinite(p[4]) and abs(p[4]) < 2**31 else 0
            v["y"] = int(p[5]) if math.isfinite(p[5]) and abs(p[5]) < 2**31 else 0
            v["z"] = p[6]

    def _valid_item(self, v: dict) -> None:
        """A mission item the vehicle can fly (most of the time), with random details."""
        rng = self.rng
        kind = rng.randrange(5)
        for k in ("param1", "param2", "param3", "param4"):
            v[k] = 0.0
        v["frame"], v["z"] = 2, 0.0
        if kind == 0:
            v["command"], v["param1"], v["param2"] = 115, rng.uniform(0, 360), rng.choice((0.0, 5.0))
            v["param3"], v["z"] = float(rng.choice((-1, 0, 1))), rng.choice((0.0, rng.uniform(0.5, 30)))
        elif kind == 1:
            v["command"], v["frame"] = 16, rng.choice((0, 3, 5, 6))
            lat, lon = 36.803 + rng.uniform(-0.01, 0.01), -121.88 + rng.uniform(-0.01, 0.01)
            if v.get("_int"):
                v["x"], v["y"] = int(lat * 1e7), int(lon * 1e7)
            else:
                v["x"], v["y"] = lat, lon
            v["param2"], v["z"] = rng.choice((0.0, 5.0, 20.0)), -rng.uniform(0, 50)
        elif kind == 2:
            v["command"], v["frame"] = 16, 1
            n, e = rng.uniform(-500, 500), rng.uniform(-500, 500)
            v["x"], v["y"] = (int(n * 1e4), int(e * 1e4)) if v.get("_int") else (n, e)
        elif kind == 3:
            v["command"], v["param2"] = 178, rng.uniform(0, 3)
        else:
            v["command"], v["param1"] = rng.choice((19, 93)), rng.uniform(0.1, 20)

    def _fields_mission_item_int(self, v: dict) -> None:
        if self.rng.random() < 0.6:
            v["_int"] = True
            self._valid_item(v)
            del v["_int"]

    def _fields_mission_item(self, v: dict) -> None:
        if self.rng.random() < 0.6:
            self._valid_item(v)

    def _fields_mission_count(self, v: dict) -> None:
        if self.rng.random() < 0.7:
            v["count"] = self.rng.randrange(0, 6)

    def payload(self, cls, values: dict | None = None) -> bytes:
        values = self.fields(cls) if values is None else values
        wire = []
        for name, count in zip(cls.ordered_fieldnames, cls.array_lengths):
            x = values[name]
            if count and not isinstance(x, (bytes, bytearray)):
                wire.extend(x)
            else:
                wire.append(x)
        return cls.unpacker.pack(*wire)

    def _next_seq(self) -> int:
        self.seq = (self.seq + 1) & 0xFF
        return self.seq

    def source(self) -> tuple[int, int]:
        rng = self.rng
        if rng.random() < 0.85:
            return self.gcs
        return rng.choice(((245, 190), (1, 1), (self.sysid, 190), (0, 0), (rng.randrange(256), rng.randrange(256))))

    def packet(self, cls, payload: bytes, signer: Signer | None, v1: bool = False, source=None,
               timestamp: int | None = None) -> bytes:
        sysid, compid = source or self.source()
        if v1 and cls.id < 256:
            return frame_v1(cls.id, cls.crc_extra, payload, self._next_seq(), sysid, compid)
        return frame_v2(cls.id, cls.crc_extra, payload, self._next_seq(), sysid, compid, signer, timestamp,
                        trim=self.rng.random() < 0.9)

    def message(self, name: str, signer: Signer | None = None, source=None, timestamp: int | None = None,
                **values) -> bytes:
        """A well-formed packet of message `name` with the given field values (the rest zero)."""
        cls = BY_MSGNAME[name]
        codes = bytes(cls.native_format)[1:].decode()
        full = {}
        for fname, code, count in zip(cls.ordered_fieldnames, codes, cls.array_lengths):
            zero = b"" if code == "c" else (0.0 if code in "fd" else 0)
            full[fname] = values.get(fname, zero if not count or code == "c" else [zero] * count)
        return self.packet(cls, self.payload(cls, full), signer, source=source or self.gcs, timestamp=timestamp)

    def handled_packet(self, signer: Signer | None) -> bytes:
        cls = self.rng.choices(self.classes, self.weights)[0]
        return self.packet(cls, self.payload(cls), signer, v1=self.rng.random() < 0.15)

    def any_packet(self, signer: Signer | None) -> bytes:
        """Random payload bytes of any message the dialect knows, or of an unknown ID, valid CRC."""
        rng = self.rng
        if rng.random() < 0.15:  # an unknown message ID (its CRC cannot be checked by anyone)
            msg_id = rng.choice((rng.randrange(1 << 24), 55555, 16777215))
            while msg_id in M.mavlink_map:
                msg_id = rng.randrange(1 << 24)
            return frame_v2(msg_id, rng.randrange(256), rng.randbytes(rng.randrange(1, 256)), self._next_seq(),
                            *self.source(), signer)
        cls = rng.choices(self.classes, self.weights)[0] if rng.random() < 0.6 else rng.choice(self.all_classes)
        body = rng.randbytes(rng.randrange(1, cls.unpacker.size + 4))
        return self.packet(cls, body, signer, v1=rng.random() < 0.15)

    def garbage(self) -> bytes:
        rng = self.rng
        data = bytearray(rng.randbytes(rng.randrange(1, 300)))
        for _ in range(rng.randrange(0, 4)):  # start markers make the parser try harder
            data[rng.randrange(len(data))] = rng.choice((0xFD, 0xFE))
        return bytes(data)

    def mutate(self, packet: bytes) -> bytes:
        rng = self.rng
        if len(packet) < 12:
            return self.garbage()
        b = bytearray(packet)
        how = rng.randrange(10)
        if how == 0:
            for _ in range(rng.randrange(1, 5)):
                i = rng.randrange(len(b))
                b[i] ^= 1 << rng.randrange(8)
        elif how == 1:
            b[1] = rng.randrange(256)  # the length byte
        elif how == 2:
            del b[rng.randrange(1, len(b)):]  # truncated
        elif how == 3:
            b[-2:] = b"\0\0" if rng.random() < 0.5 else rng.randbytes(2)  # the CRC
        elif how == 4 and b[0] == 0xFD:
            b[2] |= rng.choice((2, 4, 0x80, 0xFE))  # incompat flags nobody knows
        elif how == 5:
            i = rng.randrange(len(b))
            b[i:i] = rng.randbytes(rng.randrange(1, 8))
        elif how == 6:
            i = rng.randrange(len(b))
            del b[i:i + rng.randrange(1, 8)]
        elif how == 7:
            b = bytearray(rng.randbytes(rng.randrange(1, 20))) + b
        elif how == 8 and b[0] == 0xFD and len(b) > 12:
            # a payload byte changed and the CRC recomputed: a valid packet with odd content
            n = b[1]
            if n and len(b) >= 12 + n:
                b[10 + rng.randrange(n)] = rng.randrange(256)
                msg_id = b[7] | (b[8] << 8) | (b[9] << 16)
                cls = M.mavlink_map.get(msg_id)
                if cls is not None and not b[2] & 1:
                    crc = x25(bytes(b[1:10 + n]) + bytes([cls.crc_extra]))
                    b[10 + n:12 + n] = struct.pack("<H", crc)
        else:
            b = b + rng.randbytes(rng.randrange(1, 30))
        return bytes(b)


# ---------------------------------------------------------------------------------------------
# The MAVLink oracle: what the vehicle should have done with what it parsed
# ---------------------------------------------------------------------------------------------


def predicted_param_value(params: Params, name: str, param_value: float, param_type: int, rate_hz: int):
    """The value a PARAM_SET of (name, value, type) must store, or None if it must be refused.

    The rules are the README's: REAL32 by value, integer types byte-wise, an integer parameter
    by either, a REAL32 parameter only as REAL32; in range; not read-only; and a value that
    leaves the controller buildable. A REAL32 value that is the float32 nearest to the current
    value, the minimum or the maximum means that value (a ground station can send no closer).
    `rate_hz` is the running loop's rate.
    """
    from bridge.sim import design_check

    p = BY_NAME.get(name)
    if p is None or p.readonly:
        return None
    if param_type == M.MAV_PARAM_TYPE_REAL32:
        number = param_value
        if not p.integer and math.isfinite(number):
            for exact in (params[name], p.min, p.max):
                if number == f32(exact):
                    number = exact
                    break
    elif param_type in _INT_FMT and p.integer:
        number = struct.unpack(_INT_FMT[param_type], struct.pack("<f", param_value))[0]
    else:
        return None
    try:
        x = p.coerce(number)
    except ValueError:
        return None
    if x != params[name]:
        trial = params.with_values({name: x})  # keeps the values in effect (RUD_SCALE_DEG at boot)
        if design_check(rate_hz)(trial):
            return None
    return x


@dataclass
class MavExpect:
    bad: int = 0  # BAD_DATA: bad CRC, garbage, truncated, bad signature
    unknown: int = 0
    messages_in: int = 0
    unhandled: int = 0
    not_for_us: int = 0
    param_refused: int = 0
    commands: int = 0  # commands for us: each owes exactly one COMMAND_ACK


class MavOracle:
    """Watches every message the vehicle parses (wrapping its dispatch) and predicts, independently
    of the handlers, what must be counted and which parameter values may change."""

    def __init__(self, vehicle, findings: Findings) -> None:
        self.v = vehicle
        self.f = findings
        self.params = vehicle.fw.params
        self.expected = dict(self.params.items())
        # what a reboot-required parameter is in effect until the next start: its value now
        self.boot = {d.name: self.expected[d.name] for d in self.params.table if d.reboot_required}
        self.free: set[str] = set()  # stream rates written by SET_MESSAGE_INTERVAL
        self.e = MavExpect()
        self.acks = 0
        self.acks_refused = 0
        self.mission_acks_refused = 0
        self.seen_signed: set[tuple] = set()
        self._dispatch = vehicle._dispatch
        self._send = vehicle.send
        vehicle._dispatch = self.dispatch
        vehicle.send = self.send

    def send(self, ch, msg, extension: bytes = b"") -> None:
        kind = msg.get_type()
        if kind == "COMMAND_ACK":
            self.acks += 1
            if msg.result != M.MAV_RESULT_ACCEPTED:
                self.acks_refused += 1
        elif kind == "MISSION_ACK" and msg.type != M.MAV_MISSION_ACCEPTED:
            self.mission_acks_refused += 1
        self._send(ch, msg, extension)

    def _for_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", None)
        tc = getattr(msg, "target_component", None)
        return ts in (None, 0, self.v.sysid) and tc in (None, 0, self.v.compid)

    def dispatch(self, ch, msg, now_s: float) -> None:
        e = self.e
        kind = msg.get_type()
        key_before = self.v.key
        if kind == "BAD_DATA":
            e.bad += 1
        elif kind.startswith("UNKNOWN_"):
            e.unknown += 1
        else:
            e.messages_in += 1
            self._check_signature(msg, key_before)
            if kind not in self.v._handlers:
                e.unhandled += 1
            elif not self._for_us(msg) or (kind == "MANUAL_CONTROL" and msg.target not in (0, self.v.sysid)):
                e.not_for_us += 1
            elif kind == "PARAM_SET":
                name = str(msg.param_id).split("\0", 1)[0].strip()
                x = predicted_param_value(_Snapshot(self.expected, self.boot), name, msg.param_value,
                                          msg.param_type, self.v.fw.rate_hz)
                if x is None:
                    e.param_refused += 1
                else:
                    self.expected[name] = x
            elif kind in ("COMMAND_LONG", "COMMAND_INT"):
                e.commands += 1
                if msg.command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
                    self.free.update(p for p, _, _ in STREAMS)
        self._dispatch(ch, msg, now_s)
        if kind == "SETUP_SIGNING" and self._for_us(msg):
            if key_before is not None and not msg.get_signed():
                want = key_before
            else:
                key = bytes(msg.secret_key)
                want = key if any(key) else None
            if self.v.key != want:
                self.f.violation(f"SETUP_SIGNING left the key {self.v.key!r}, expected {want!r}")

    def _check_signature(self, msg, key) -> None:
        if key is None:
            return
        if not msg.get_signed():
            self.f.violation(f"{msg.get_type()} accepted unsigned while signing is on")
            return
        buf = msg.get_msgbuf()
        stamp = (buf[-13], msg.get_srcSystem(), msg.get_srcComponent(), bytes(buf[-12:-6]))
        if stamp in self.seen_signed:
            self.f.violation(f"{msg.get_type()}: a replayed signed packet was accepted ({stamp})")
        self.seen_signed.add(stamp)

    def check(self, now_s: float) -> None:
        """Counters equal the oracle's counts; parameters equal the predicted values."""
        c = self.v.counters
        e = self.e
        got = {"bad_data+signature_rejected": c.bad_data + c.signature_rejected, "unknown_ids": c.unknown_ids,
               "messages_in": c.messages_in, "unhandled": c.unhandled, "not_for_us": c.not_for_us,
               "params.refused": self.v.params.refused, "COMMAND_ACKs": self.acks,
               "commands.refused": self.v.commands.refused}
        want = {"bad_data+signature_rejected": e.bad, "unknown_ids": e.unknown, "messages_in": e.messages_in,
                "unhandled": e.unhandled, "not_for_us": e.not_for_us, "params.refused": e.param_refused,
                "COMMAND_ACKs": e.commands, "commands.refused": self.acks_refused}
        for k, w in want.items():
            if got[k] != w:
                self.f.violation(f"t={now_s:.2f} s: counter {k} is {got[k]}, expected {w}")
                self._resync()
                break
        if self.v.missions.refused < self.mission_acks_refused:
            self.f.violation(f"t={now_s:.2f} s: {self.mission_acks_refused} refusing MISSION_ACKs but "
                             f"missions.refused is {self.v.missions.refused}")
            self.mission_acks_refused = self.v.missions.refused
        actual = self.params
        for name, want_value in self.expected.items():
            have = actual[name]
            if have == want_value:
                continue
            if name in self.free:
                try:
                    BY_NAME[name].coerce(have)
                except ValueError:
                    self.f.violation(f"t={now_s:.2f} s: {name} = {have!r} is not a valid value")
                self.expected[name] = have
                continue
            self.f.violation(f"t={now_s:.2f} s: parameter {name} is {have!r}, expected {want_value!r} "
                             "(changed without a valid PARAM_SET, or a valid one was refused)")
            self.expected[name] = have

    def _resync(self) -> None:
        c = self.v.counters
        e = self.e
        e.bad, e.unknown, e.messages_in = c.bad_data + c.signature_rejected, c.unknown_ids, c.messages_in
        e.unhandled, e.not_for_us, e.param_refused = c.unhandled, c.not_for_us, self.v.params.refused
        e.commands, self.acks_refused = self.acks, self.v.commands.refused

    def refusals(self) -> dict:
        c = self.v.counters
        return {"bad_data": c.bad_data, "signature_rejected": c.signature_rejected, "unknown_ids": c.unknown_ids,
                "unhandled": c.unhandled, "not_for_us": c.not_for_us, "params_refused": self.v.params.refused,
                "commands_refused": self.v.commands.refused, "setpoints_refused": self.v.setpoints.refused,
                "missions_refused": self.v.missions.refused}


class _Snapshot:
    """The oracle's view of the parameters (its expected values) with a Params' interface."""

    def __init__(self, values: dict, boot: dict) -> None:
        self._values = values
        self._boot = boot

    def __getitem__(self, name):
        return self._values[name]

    def as_dict(self) -> dict:
        return dict(self._values)

    def with_values(self, values: dict) -> Params:
        """A trial set: the expected values with `values`, the boot values in effect."""
        return Params(values={**self._values, **values}, boot=self._boot)


# ---------------------------------------------------------------------------------------------
# The MAVLink harness
# ---------------------------------------------------------------------------------------------


class MavlinkHarness:
    """A vehicle in lockstep with an in-memory link, fed by `MavGen`, watched by `MavOracle` and
    `LoopWatch`. `signing` starts the vehicle with a signing passphrase (and signs most of what
    we send with its key)."""

    def __init__(self, seed: int = 0, signing: bool = False, per_tick: int = 50,
                 check_output_every: int = 8) -> None:
        self.rng = random.Random(seed)
        self.report = Report("mavlink-signed" if signing else "mavlink", seed)
        self.findings = Findings(self.report)
        passphrase = "fuzz" if signing else None
        self.emu = _emulator(signing_passphrase=passphrase)
        self.vehicle = self.emu.vehicle
        self.link = FuzzLink(self.vehicle.sysid, self.vehicle.compid)
        self.vehicle.links.append(self.link)
        self.gen = MavGen(self.rng, self.vehicle)
        self.oracle = MavOracle(self.vehicle, self.findings)
        self.per_tick = per_tick
        self.check_output_every = check_output_every
        self.signer: Signer | None = None
        self.ledger: dict = {}  # per signing stream, the newest timestamp a key holder sent
        if signing:
            from bridge.mavlink.vehicle import signing_key

            self.signer = Signer(signing_key(passphrase), ledger=self.ledger)
        self.history: deque[bytes] = deque(maxlen=256)
        self._pending: list[bytes] = []
        self._ticks = 0
        self._out_parser = M.MAVLink(None)
        self._out_parser.robust_parsing = True
        self.emu.step(0.02)  # the link's channel is set up (and signing armed) on its first tick
        self.watch = LoopWatch(self.emu, self.findings)

    # ---- signing as a ground station that has (mostly) the right key ------------------------
    def _sign_with(self) -> Signer | None:
        key = self.vehicle.key
        if key is None:
            return None
        rng = self.rng
        ch_ts = self.link.channel.mav.signing.timestamp
        if self.signer is None or self.signer.key != key:
            self.signer = Signer(key, ledger=self.ledger)
        self.signer.timestamp = max(self.signer.timestamp, ch_ts)
        r = rng.random()
        if r < 0.85:
            return self.signer
        if r < 0.93:
            return Signer(rng.randbytes(32), 0, ch_ts + rng.choice((1, 10**6, 2**48 - 1)))  # forged
        return None  # unsigned

    # ---- inputs -------------------------------------------------------------------------------
    def next_inputs(self) -> list[bytes]:
        """One input, or a few (a session, a reordered burst)."""
        rng = self.rng
        gen = self.gen
        r = rng.random()
        if r < 0.08:
            return [gen.garbage()]
        if r < 0.22 and self.history:
            return [gen.mutate(rng.choice(self.history))]
        if r < 0.30 and self.history:
            return [rng.choice(self.history)]  # a replay
        if r < 0.36:
            burst = [gen.handled_packet(self._sign_with()) for _ in range(rng.randrange(2, 7))]
            rng.shuffle(burst)  # reordered
            return burst
        if r < 0.44:
            return [gen.any_packet(self._sign_with())]
        if r < 0.52:
            return self.session()
        return [gen.handled_packet(self._sign_with())]

    def session(self) -> list[bytes]:
        """What a ground station does in a few packets: heartbeat, arm, modes, a mission upload,
        a turn, so that the random traffic meets an armed vehicle in every mode."""
        rng = self.rng
        g = self.gen
        s = self._sign_with
        k = rng.randrange(5)
        if k == 0:
            return [g.message("HEARTBEAT", s(), type=M.MAV_TYPE_GCS, autopilot=M.MAV_AUTOPILOT_INVALID)]
        if k == 1:
            return [g.message("COMMAND_LONG", s(), target_system=1, target_component=1,
                              command=M.MAV_CMD_COMPONENT_ARM_DISARM, param1=1.0)]
        if k == 2:
            mode = rng.choice((0, 3, 4, 4, 19))
            return [g.message("COMMAND_LONG", s(), target_system=1, target_component=1,
                              command=M.MAV_CMD_DO_SET_MODE, param1=1.0, param2=float(mode))]
        if k == 3:
            n = rng.randrange(1, 5)
            out = [g.message("MISSION_COUNT", s(), target_system=1, target_component=1, count=n)]
            for i in range(n):
                v = {"target_system": 1, "target_component": 1, "seq": i, "autocontinue": 1, "_int": True}
                g._valid_item(v)
                del v["_int"]
                out.append(g.message("MISSION_ITEM_INT", s(), **v))
            return out
        return [g.message("COMMAND_LONG", s(), target_system=1, target_component=1,
                          command=M.MAV_CMD_CONDITION_YAW, param1=rng.uniform(0, 360))]

    def feed(self, data: bytes) -> None:
        self.link.feed(data)
        self.report.inputs += 1
        if data[:1] in (b"\xfd", b"\xfe"):
            self.history.append(data)

    def tick(self) -> None:
        capture = self.check_output_every and self._ticks % self.check_output_every == 0
        self.link.capture = bool(capture)
        now = self.emu.now_s
        self.watch.tick()
        self.oracle.check(now)
        self._check_streams(now)
        if capture:
            self._check_output(now)
        self._ticks += 1

    def _check_streams(self, now_s: float) -> None:
        """Only the key's holder moves a signing stream on: a packet that failed its signature
        must leave the stream's timestamp where it was (else the genuine sender is locked out)."""
        streams = self.link.channel.mav.signing.stream_timestamps
        for stream, ts in list(streams.items()):
            if ts > self.ledger.get(stream, -1):
                self.findings.violation(f"t={now_s:.2f} s: signing stream {stream} moved to timestamp {ts} by a "
                                        "packet nobody with the key sent; its genuine sender is now refused")
                if stream in self.ledger:
                    streams[stream] = self.ledger[stream]
                else:
                    del streams[stream]

    def _check_output(self, now_s: float) -> None:
        """What the vehicle sent in this tick parses as MAVLink, packet by packet."""
        data = bytes(self.link.sent)
        self.link.sent.clear()
        if not data:
            return
        parser = self._out_parser
        for m in parser.parse_buffer(data) or []:
            if m.get_type() == "BAD_DATA":
                self.findings.violation(f"t={now_s:.2f} s: the vehicle sent bytes that do not parse: {m.reason}")
                break

    def run(self, n_inputs: int) -> Report:
        start = time.perf_counter()
        t0 = self.emu.now_s
        fed_this_tick = 0
        while self.report.inputs < n_inputs:
            for data in self.next_inputs():
                self.feed(data)
                fed_this_tick += 1
            if fed_this_tick >= self.per_tick:
                self.tick()
                fed_this_tick = 0
        self.tick()
        self.finish(start, t0)
        return self.report

    def finish(self, start: float, t0: float) -> None:
        r = self.report
        r.wall_time_s += time.perf_counter() - start
        r.sim_time_s = self.emu.now_s - t0
        self.fill()
        if r.refusals == 0 and r.inputs > 100:
            self.findings.violation("no refusal was counted at all")

    def fill(self) -> None:
        """The report's counters, as they are now."""
        r = self.report
        r.counters = self.oracle.refusals()
        r.refusals = sum(r.counters.values()) - r.counters["unhandled"]

    def close(self) -> None:
        self.emu.close()


# ---------------------------------------------------------------------------------------------
# DroneCAN: frames injected on the shared loopback bus, faults on the real traffic, a truth model
# ---------------------------------------------------------------------------------------------

F16_POOL = (NAN, INF, -INF, 0.0, -0.0, 1.0, -1.0, 0.5, 65504.0, -65504.0, 6e-8, 1e-4, 0.35, -0.35, 2.0)


class _Tap:
    """Stands in for a sender's bus: shows every frame to the truth model as it was meant, then
    puts it on the wire after a bus fault now and then (lost, sent twice, an error frame after)."""

    def __init__(self, bus, harness: "CanHarness", peer: int) -> None:
        self._bus = bus
        self._h = harness
        self._peer = peer  # index of the port that hears this sender

    def send(self, frame, timeout=None) -> None:
        h = self._h
        h.truth_clean.see(frame)
        if h.faults and h.rng.random() < h.fault_rate:
            h.report.inputs += 1
            kind = h.rng.randrange(3)
            if kind == 0:
                return  # lost on the wire
            self._bus.send(frame)
            if kind == 1:
                self._bus.send(frame)  # sent twice (a lost ACK: the controller retransmits)
            else:
                import can

                self._bus.send(can.Message(is_error_frame=True, timestamp=frame.timestamp))
                h.expect_bus_errors[self._peer] += 1
            return
        self._bus.send(frame)

    def __getattr__(self, name):
        return getattr(self._bus, name)


class _Truth:
    """What the frames put on the wire amount to: a reassembler with nothing in the way."""

    def __init__(self, legit: set) -> None:
        from bridge.dronecan.port import SIGNATURES
        from bridge.dronecan.transport import Reassembler

        self.r = Reassembler(SIGNATURES)
        self.legit = legit
        self.transfers: list = []

    def see(self, frame) -> None:
        if frame.is_error_frame or frame.is_remote_frame or not frame.is_extended_id:
            return
        t = self.r.feed(frame.arbitration_id, bytes(frame.data), frame.timestamp)
        if t is not None:
            self.legit.add((t.dtid, t.source_node_id, t.payload))
            self.transfers.append(t)


class _CheckedReassembler:
    """A port's reassembler, watched: every transfer it completes must be one that was sent (a
    corrupted or spliced transfer must never come out)."""

    def __init__(self, inner, harness: "CanHarness", name: str) -> None:
        self._inner = inner
        self._h = harness
        self._name = name

    def feed(self, can_id, data, timestamp_s):
        t = self._inner.feed(can_id, data, timestamp_s)
        if t is not None and (t.dtid, t.source_node_id, t.payload) not in self._h.legit:
            self._h.findings.violation(
                f"t={timestamp_s:.2f} s: the {self._name} port accepted a transfer nobody sent: DTID {t.dtid} from "
                f"node {t.source_node_id}, payload {t.payload.hex()}")
        return t

    def __getattr__(self, name):
        return getattr(self._inner, name)


class CanGen:
    """Frames and transfers: random, valid with hostile field values, and damaged on purpose."""

    def __init__(self, rng: random.Random, known: Iterable[int], accepted: Iterable[int]) -> None:
        from bridge.dronecan.dsdl import BY_DTID

        self.rng = rng
        self.known = sorted(set(known))
        self.unknown = [i for i in range(1, 128) if i not in self.known]
        self.dtids = sorted(set(accepted))
        self.codecs = BY_DTID
        self.tid: dict[tuple[int, int], int] = {}

    def next_tid(self, dtid: int, src: int) -> int:
        t = self.tid.get((dtid, src), self.rng.randrange(32))
        self.tid[(dtid, src)] = (t + 1) & 31
        return t

    def source(self, spoof: bool) -> int:
        if spoof and self.rng.random() < 0.5:
            return self.rng.choice(self.known)
        return self.rng.choice(self.unknown)

    # ---- values ---------------------------------------------------------------------------
    def f16(self) -> float:
        rng = self.rng
        return rng.choice(F16_POOL) if rng.random() < 0.6 else rng.uniform(-2.0, 2.0)

    def f32(self) -> float:
        rng = self.rng
        r = rng.random()
        if r < 0.4:
            return rng.choice(INTERESTING_FLOATS)
        if r < 0.8:
            return rng.uniform(-3.0, 3.0)
        return struct.unpack("<f", rng.randbytes(4))[0]

    def message(self, dtid: int):
        """A message of type `dtid` with hostile field values (the codec saturates what the wire
        cannot carry, as pydronecan does)."""
        from autopilot import messages as m

        rng = self.rng
        if dtid == 1010:
            return m.ArrayCommand(tuple(
                m.Command(rng.choice((1, 1, 1, 0, 2, 255)), rng.choice((0, 0, 0, 1, 3, 4, 255)), self.f16())
                for _ in range(rng.randrange(0, 16))))
        if dtid == 1011:
            return m.ActuatorStatus(rng.choice((1, 1, 0, 2, 255)), self.f16(), self.f16(), self.f16(),
                                    rng.randrange(128))
        if dtid == 1030:
            return m.RawCommand(tuple(rng.choice((0, 8191, -8191, 8192, -8192, rng.randint(-8191, 8191)))
                                      for _ in range(rng.randrange(0, 21))))
        if dtid == 1034:
            return m.EscStatus(rng.randrange(2**32), self.f16(), self.f16(), self.f16(),
                               rng.choice((0, 131071, -131072, rng.randint(-5000, 5000))), rng.randrange(128),
                               rng.choice((0, 0, 1, 31)))
        if dtid == 2000:
            lat = rng.choice((36.803 + rng.uniform(-0.01, 0.01), 90.0, -90.0, 91.0, 1e308, -1e308, NAN, INF,
                              0.0, 36.803))
            lon = rng.choice((-121.88 + rng.uniform(-0.01, 0.01), 180.0, -180.0, 181.0, 1e308, NAN, INF, 0.0))
            yaw = rng.uniform(-4.0, 4.0)
            q = rng.choice(((0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)), (0.0, 0.0, 0.0, 0.0),
                            tuple(self.f32() for _ in range(4))))
            return m.GlobalNavigationSolution(
                rng.randrange(2**56), lon, lat, self.f32(), self.f32(), self.f32(), self.f32(), self.f16(), q,
                tuple(self.f16() for _ in range(rng.choice((0, 0, 6, 36)))),
                tuple(self.f32() if rng.random() < 0.3 else rng.uniform(-2, 2) for _ in range(3)),
                tuple(self.f32() if rng.random() < 0.3 else rng.uniform(-0.2, 0.2) for _ in range(3)),
                tuple(self.f16() for _ in range(3)),
                tuple(self.f16() for _ in range(rng.choice((0, 0, 9, 36)))))
        return m.NodeStatus(rng.randrange(2**32), rng.randrange(4), rng.randrange(8), rng.randrange(8),
                            rng.randrange(65536))

    def payload(self, dtid: int) -> bytes:
        rng = self.rng
        if rng.random() < 0.25:  # bytes of any length: the decoder meets every bit pattern
            return rng.randbytes(rng.choice((0, 1, 2, 6, 7, 8, 13, rng.randrange(0, 120))))
        codec = self.codecs.get(dtid)
        if codec is None:
            return rng.randbytes(rng.randrange(0, 40))
        return codec.encode(self.message(dtid))

    # ---- frames ---------------------------------------------------------------------------
    def transfer(self, dtid: int, src: int, payload: bytes, tid: int | None = None,
                 priority: int | None = None) -> list[tuple[int, bytes]]:
        from bridge.dronecan.transport import encode_transfer

        codec = self.codecs.get(dtid)
        sig = codec.signature if codec is not None else self.rng.getrandbits(64)
        tid = self.next_tid(dtid, src) if tid is None else tid
        prio = self.rng.randrange(32) if priority is None else priority
        return encode_transfer(dtid, sig, payload, src, tid, prio)

    def random_frame(self, spoof: bool) -> tuple[int, bytes]:
        rng = self.rng
        if rng.random() < 0.4:
            can_id = rng.getrandbits(29)
        else:
            dtid = rng.choice(self.dtids) if rng.random() < 0.8 else rng.randrange(65536)
            can_id = (rng.randrange(32) << 24) | (dtid << 8) | self.source(spoof)
            if rng.random() < 0.05:
                can_id |= 0x80  # a service frame
            if rng.random() < 0.05:
                can_id &= ~0x7F  # anonymous
        if not spoof and (can_id & 0x7F) in self.known:
            can_id = (can_id & ~0x7F) | self.rng.choice(self.unknown)
        data = bytearray(rng.randbytes(rng.randrange(0, 9)))
        if data and rng.random() < 0.6:
            data[-1] = (rng.choice((0x80, 0x40, 0xC0, 0x00, 0x20, 0xA0, 0x60, 0xE0)) | rng.randrange(32))
        return can_id, bytes(data)


class CanHarness:
    """The vehicle on the loopback bus, with an injector on the same wire.

    spoof:  valid transfers from the known nodes (servo, ESC, nav, autopilot) with hostile values
    faults: the real traffic loses frames, repeats frames, and gets error frames in between
    With neither, everything injected is foreign, and the firmware must fly exactly as a twin
    vehicle without the injector does (`twin`).
    """

    def __init__(self, seed: int = 0, *, spoof: bool = True, faults: bool = True, flood_fps: float = 8500.0,
                 fault_rate: float = 0.004, twin: bool = False) -> None:
        from bridge.loopback import LoopbackBus
        from bridge.sim import BOARD_RX, FIRMWARE_RX
        from bridge.dronecan.dsdl import BY_TYPE

        self.rng = random.Random(seed)
        mode = "+".join(k for k, on in (("spoof", spoof), ("faults", faults)) if on) or "foreign"
        self.report = Report(f"can-{mode}", seed)
        self.findings = Findings(self.report)
        self.spoof, self.faults, self.fault_rate = spoof, faults, fault_rate
        self.emu = _emulator()
        sim = self.emu.sim
        if not sim._ports:
            raise ValueError("the CAN harness needs a CAN bus (the configuration's bus is the memory bus)")
        self.link = FuzzLink(self.emu.vehicle.sysid, self.emu.vehicle.compid)
        self.emu.vehicle.links.append(self.link)  # telemetry of what the firmware makes of it all
        self.ports = sim._ports  # [firmware's, board's]
        self.names = ("firmware", "board")
        self.legit: set = set()
        self.truth_clean = _Truth(self.legit)
        self.truth_inject = _Truth(self.legit)
        self.expect_bus_errors = [0, 0]
        self.expect_refused = [0, 0]  # damaged transfers sent: each must be counted at least once
        for i, port in enumerate(self.ports):
            port.bus = _Tap(port.bus, self, 1 - i)
            port.reassembler = _CheckedReassembler(port.reassembler, self, self.names[i])
        self.accepted = [{BY_TYPE[t].dtid for t in FIRMWARE_RX}, {BY_TYPE[t].dtid for t in BOARD_RX}]
        self.known = [set(p.known_sources or ()) for p in self.ports]
        known = self.known[0] | self.known[1]
        self.gen = CanGen(self.rng, known, self.accepted[0] | self.accepted[1])
        self.injector = LoopbackBus(sim.can_channel)
        self.injector._queue = deque(maxlen=0)  # it only talks: what it would hear is dropped
        self.per_tick = flood_fps / sim.rate_hz
        self._budget = 0.0
        self._wire: deque = deque()  # frames waiting for the wire
        from autopilot.scheduler import Task

        sim.scheduler.insert_before("control", Task("fuzz_can", sim.rate_hz, self._inject))
        fw = self.emu.firmware
        from autopilot.modes import ModeId

        fw.set_mode(ModeId.GUIDED, self.emu.now_s)
        fw.arm(self.emu.now_s)
        self.emu.step(0.04)
        self.watch = LoopWatch(self.emu, self.findings)
        self.twin = _emulator() if twin else None
        if self.twin is not None:
            self.twin.firmware.set_mode(ModeId.GUIDED, self.twin.now_s)
            self.twin.firmware.arm(self.twin.now_s)
            self.twin.step(0.04)
        self._start_counters = [self._counter_sum(p) for p in self.ports]

    # ---- injection --------------------------------------------------------------------------
    def _put(self, can_id: int, data: bytes, now_s: float) -> None:
        self._wire.append((can_id, data, None))

    def _send_queued(self, now_s: float, n: int) -> None:
        """Put at most `n` queued frames on the wire (the bus carries no more at line rate)."""
        from bridge.dronecan.port import Frame

        q = self._wire
        for _ in range(min(n, len(q))):
            can_id, data, special = q.popleft()
            if special is not None:
                special.timestamp = now_s
                self.injector.send(special)
                self.expect_bus_errors[0] += 1
                self.expect_bus_errors[1] += 1
            else:
                frame = Frame.data_frame(now_s, can_id, data)
                self.truth_inject.see(frame)
                self.injector.send(frame)
            self.report.inputs += 1

    def _put_special(self, now_s: float) -> None:
        import can

        rng = self.rng
        kind = rng.randrange(3)
        if kind == 0:
            frame = can.Message(is_error_frame=True, timestamp=now_s)
        elif kind == 1:
            frame = can.Message(arbitration_id=rng.getrandbits(29), is_extended_id=True, is_remote_frame=True,
                                timestamp=now_s, dlc=rng.randrange(9))
        else:
            frame = can.Message(arbitration_id=rng.getrandbits(11), is_extended_id=False,
                                data=rng.randbytes(rng.randrange(9)), timestamp=now_s)
        self._wire.append((None, None, frame))

    def _damaged(self, now_s: float) -> None:
        """A multi-frame transfer, damaged one way: every port that takes its DTID must count it."""
        rng = self.rng
        g = self.gen
        dtid = rng.choice((2000, 2000, 1010, 1011, 1034))
        src = g.source(self.spoof)
        payload = g.codecs[dtid].encode(g.message(dtid))
        frames = [list(f) for f in g.transfer(dtid, src, payload)]
        if len(frames) < 3:
            return
        how = rng.randrange(6)
        if how == 0:  # the transfer CRC
            d = bytearray(frames[0][1])
            d[rng.randrange(2)] ^= 1 << rng.randrange(8)
            frames[0][1] = bytes(d)
        elif how == 1:  # a payload byte (the CRC no longer matches)
            i = rng.randrange(len(frames))
            d = bytearray(frames[i][1])
            if len(d) < 2:
                return
            d[rng.randrange(len(d) - 1)] ^= 1 << rng.randrange(8)
            frames[i][1] = bytes(d)
        elif how == 2:  # the toggle bit of a later frame
            i = rng.randrange(1, len(frames))
            d = bytearray(frames[i][1])
            d[-1] ^= 0x20
            frames[i][1] = bytes(d)
        elif how == 3:  # a middle frame missing
            del frames[rng.randrange(1, len(frames) - 1)]
        elif how == 4:  # the first frame missing
            del frames[0]
        else:  # the last frame missing: the partial transfer must expire or be abandoned
            del frames[-1]
        for can_id, data in frames:
            self._put(can_id, data, now_s)
        for i in (0, 1):
            if dtid in self.accepted[i]:
                self.expect_refused[i] += 1

    def _inject(self, now_s: float) -> None:
        rng = self.rng
        g = self.gen
        self._budget += self.per_tick
        n = int(self._budget)
        self._budget -= n
        while len(self._wire) < n:
            r = rng.random()
            if r < 0.35:
                self._put(*g.random_frame(self.spoof), now_s)
            elif r < 0.40:
                self._put_special(now_s)
            elif r < 0.70:
                dtid = rng.choice(g.dtids) if rng.random() < 0.9 else rng.randrange(65536)
                for can_id, data in g.transfer(dtid, g.source(self.spoof), g.payload(dtid)):
                    self._put(can_id, data, now_s)
            elif r < 0.90:
                self._damaged(now_s)
            elif r < 0.95:  # interleaved transfers from two sources
                dtid = rng.choice((2000, 1010, 1034))
                a = g.transfer(dtid, g.source(self.spoof), g.payload(dtid))
                b = g.transfer(dtid, g.source(self.spoof), g.payload(dtid))
                for x, y in zip(a, b):
                    self._put(*x, now_s)
                    self._put(*y, now_s)
                for f in a[len(b):] + b[len(a):]:
                    self._put(*f, now_s)
            else:  # a burst through a transfer-ID wrap: all of it must arrive
                dtid = rng.choice(g.dtids)
                src = g.source(self.spoof)
                for _ in range(rng.randrange(33, 40)):
                    for f in g.transfer(dtid, src, g.payload(dtid)):
                        self._put(*f, now_s)
        self._send_queued(now_s, n)

    # ---- checks -----------------------------------------------------------------------------
    @staticmethod
    def _counter_sum(port) -> int:
        c = port.counters
        r = port.reassembler.counters
        return (c.decode_errors + c.bus_errors + c.unknown_sources + r.crc_errors + r.toggle_errors
                + r.out_of_order + r.abandoned + r.expired + r.malformed + r.unknown_dtid)

    def tick(self) -> None:
        now = self.emu.now_s
        if self.rng.random() < 0.01:  # the ground station turns the vehicle now and then
            hdg = self.rng.uniform(-math.pi, math.pi)
            self.emu.firmware.set_heading(hdg)
            if self.twin is not None:
                self.twin.firmware.set_heading(hdg)
        self.watch.tick()
        for i, port in enumerate(self.ports):
            if port.counters.bus_errors != self.expect_bus_errors[i]:
                self.findings.violation(f"t={now:.2f} s: {self.names[i]} port counted {port.counters.bus_errors} "
                                        f"bad frames, expected {self.expect_bus_errors[i]}")
                self.expect_bus_errors[i] = port.counters.bus_errors
        if self.twin is not None:
            self.twin.sim.scheduler.step()
            a, b = self.emu.firmware.status, self.twin.firmware.status
            if a.rudder_cmd_rad != b.rudder_cmd_rad or self.emu.plant_state != self.twin.plant_state:
                self.findings.violation(f"t={now:.2f} s: foreign traffic changed what the vehicle did (rudder "
                                        f"{a.rudder_cmd_rad!r} against {b.rudder_cmd_rad!r} without it, heading "
                                        f"{self.emu.plant_state.psi!r} against {self.twin.plant_state.psi!r})")
                self.twin = None
            elif not self.emu.firmware.health.all_ok:
                self.findings.violation(f"t={now:.2f} s: foreign traffic made a node look lost: "
                                        f"{[n.reason for n in self.emu.firmware.health.failing()]}")

    def run(self, n_inputs: int) -> Report:
        start = time.perf_counter()
        t0 = self.emu.now_s
        while self.report.inputs < n_inputs:
            self.tick()
        self.finish(start, t0)
        return self.report

    def finish(self, start: float, t0: float) -> None:
        r = self.report
        now = self.emu.now_s
        line_rate = max(1, int(self.per_tick)) if self.per_tick else len(self._wire)
        self.per_tick = 0.0  # no more new traffic; what is queued goes out at line rate, and is read
        while self._wire:
            self._send_queued(self.emu.now_s, line_rate)
            self.watch.tick()
        for _ in range(3):
            self.watch.tick()
        for i, port in enumerate(self.ports):
            port.reassembler.expire_stale(self.emu.now_s + 10.0)  # partial transfers left over: expired, counted
            got = self._counter_sum(port) - self._start_counters[i]
            if got < self.expect_refused[i]:
                self.findings.violation(f"{self.names[i]} port: {self.expect_refused[i]} damaged transfers sent, "
                                        f"only {got} refusals counted")
            want = sum(1 for t in self.truth_inject.transfers
                       if t.dtid in self.accepted[i] and t.source_node_id not in self.known[i])
            if port.counters.unknown_sources != want:
                self.findings.violation(f"{self.names[i]} port: unknown_sources is {port.counters.unknown_sources}, "
                                        f"expected {want} (whole transfers from nodes it does not listen to)")
        r.wall_time_s += time.perf_counter() - start
        r.sim_time_s = now - t0
        self.fill()

    def fill(self) -> None:
        """The report's counters, as they are now."""
        r = self.report
        counters = {}
        for name, port in zip(self.names, self.ports):
            c = {**port.counters.as_dict(), **port.reassembler.counters.as_dict()}
            counters[name] = {k: v for k, v in c.items() if k not in ("frames_sent", "messages_received")}
        r.counters = counters
        r.refusals = sum(self._counter_sum(p) for p in self.ports)

    def close(self) -> None:
        self.injector.shutdown()
        self.emu.close()
        if self.twin is not None:
            self.twin.close()


# ---------------------------------------------------------------------------------------------
# Files: configuration and mission YAML, parameter files, .plan and WPL missions
# ---------------------------------------------------------------------------------------------

CONFIG_DIR = Path(__file__).resolve().parents[1] / "config"
JUNK = (b"\xff", b"\xfe\xff", b"\xc3\x28", b"\x00", b"\t", b"\r", b"\x1b[31m", b"\xe2\x80\xa8", b"\xef\xbb\xbf",
        b"#", b":", b"- ", b"{", b"[", b"]", b"}", b"'", b'"', b"&a ", b"*a ", b"!!python/object/apply:os.system",
        b"!!binary ", b"\n", b"  ", b"%YAML 1.1\n", b"---\n", b"...\n", b"NaN", b"Infinity", b"-Infinity", b"1e999",
        b",", b"\t9", b"? ", b"|", b">", b"@", b"\\", b"\xf0\x9f\x9a\x80", b"\x7f", b"0x1F", b"1_000", b"-0")
HOSTILE_NUMBERS = (b"nan", b".nan", b"inf", b"-.inf", b"1e999", b"-1e999", b"0x10", b"1_0", b"99999999999999999999",
                   b"-0", b"1e-400", b"true", b"null", b"[]", b"{}", b"''", b"1.5.2", b"+5", b"2e308", b"NaN", b"1,5",
                   b"1" + b"0" * 400, b"9" * 5000)
# loading one file must never take long (alias bombs). PyYAML's scanner is quadratic in the depth of
# flow collections, but its parser's recursion limit stops it at about a thousand levels: ~1 s.
MAX_SECONDS_PER_FILE = 5.0


def _hostile_value(rng: random.Random, json_only: bool):
    import datetime

    choices = [None, True, False, 0, -1, 1e400, -1e400, math.nan, 10**30, -(10**30), 2**64, 10**400, 1.5, "", "x",
               "nan", "1e5", "sMc", "A" * rng.choice((100, 5000, 200_000)), [], {}, [1, 2, 3], {"x": 1}, {"a\nb": 1},
               {"": None}, [[[[[[[[[[1]]]]]]]]]], [0] * rng.choice((10, 10_000)), "é\u2028\x00", -0.0, 5e-324]
    if not json_only:
        choices += [datetime.date(2020, 1, 1), b"\x00\xff", {1: 2}, {None: 1}, {3.5: "x"}, {True: 1}]
    x = rng.choice(choices)
    return x


def _paths(tree, prefix=()):
    """Every (path, value) in a parsed document, depth first."""
    yield prefix, tree
    if isinstance(tree, dict):
        for k, v in list(tree.items())[:50]:
            yield from _paths(v, prefix + (k,))
    elif isinstance(tree, list):
        for i, v in enumerate(tree[:50]):
            yield from _paths(v, prefix + (i,))


def _mutate_tree(rng: random.Random, tree, json_only: bool):
    """One structural change: a value replaced, a key added (often a bad one), a key removed."""
    import copy

    tree = copy.deepcopy(tree)
    if not isinstance(tree, (dict, list)) or rng.random() < 0.03:
        return _hostile_value(rng, json_only)
    paths = [p for p, _ in _paths(tree) if p]
    if not paths:
        return tree
    path = rng.choice(paths)
    parent = tree
    for k in path[:-1]:
        parent = parent[k]
    last = path[-1]
    how = rng.randrange(6)
    if how <= 2:
        parent[last] = _hostile_value(rng, json_only)
    elif how == 3 and isinstance(parent, dict):
        key = rng.choice(("x", "", "a\nb", "autopilot", "items", "plant", "limit_deg", "é", "key with space",
                          "heading_deg", "hold_s", "SMC_H_V", "A" * 300) + (() if json_only else (1, 3.5, None)))
        if json_only and not isinstance(key, str):
            key = str(key)
        parent[key] = _hostile_value(rng, json_only) if rng.random() < 0.5 else parent[last]
    elif how == 4:
        del parent[last]
    else:
        parent[last] = [parent[last]] if rng.random() < 0.5 else {"wrapped": parent[last]}
    return tree


def _mutate_bytes(rng: random.Random, data: bytes) -> bytes:
    b = bytearray(data)
    for _ in range(rng.choice((1, 1, 1, 2, 3))):
        n = len(b)
        how = rng.randrange(7)
        if how == 0 and n:
            del b[rng.randrange(n + 1):]  # truncated
        elif how == 1 and n:
            i = rng.randrange(n)
            del b[i:i + rng.randrange(1, 40)]
        elif how == 2:
            i = rng.randrange(n + 1)
            b[i:i] = rng.choice(JUNK)
        elif how == 3 and n:
            i = rng.randrange(n)
            b[i:i] = b[i:i + rng.randrange(1, 80)]
        elif how == 4:
            import re

            numbers = [m.span() for m in re.finditer(rb"-?\d+(\.\d+)?", bytes(b))]
            if numbers:
                lo, hi = rng.choice(numbers)
                b[lo:hi] = rng.choice(HOSTILE_NUMBERS)
        elif how == 5 and n:
            i = rng.randrange(n)
            b[i] = rng.randrange(256)
        else:
            lines = bytes(b).split(b"\n")
            if len(lines) > 2:
                i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
                lines[i], lines[j] = lines[j], lines[i]
                b = bytearray(b"\n".join(lines))
    return bytes(b)


class FileHarness:
    """Writes hostile files and loads them the way `auvemu` does. A file either loads, and then is
    usable (the configuration builds, a mission survives saving and loading again), or is
    refused with the right kind of error in one line that starts with the file's name."""

    KINDS = ("config", "mission_yaml", "parm", "params", "plan", "wpl")

    def __init__(self, seed: int = 0, simulate_every: int = 20) -> None:
        self.rng = random.Random(seed)
        self.report = Report("files", seed)
        self.findings = Findings(self.report)
        self._tmp = tempfile.TemporaryDirectory(prefix="auvemu-fuzz-")
        self.dir = Path(self._tmp.name)
        self.simulate_every = simulate_every
        self.loaded = 0
        self.refused = 0
        self.saved: dict[str, bytes] = {}  # the first input behind each kind of finding
        self.seeds = {k: self._seed_documents(k) for k in self.KINDS}

    # ---- documents to start from --------------------------------------------------------------
    def random_mission(self):
        from autopilot.mission import HeadingLeg, Hold, Mission, SpeedChange, Waypoint

        rng = self.rng
        items = []
        for _ in range(rng.randrange(1, 7)):
            k = rng.randrange(5)
            if k == 0:
                items.append(HeadingLeg(round(rng.uniform(0, 359), 2), rng.choice((None, round(rng.uniform(1, 60), 1))),
                                        rng.choice((0.0, 5.0)), rng.choice((-1, 0, 1))))
            elif k == 1:
                items.append(Waypoint(lat_deg=36.803 + rng.uniform(-0.01, 0.01),
                                      lon_deg=-121.88 + rng.uniform(-0.01, 0.01),
                                      radius_m=rng.choice((None, 5.0)), depth_m=rng.choice((0.0, 10.0))))
            elif k == 2:
                items.append(Waypoint(north_m=round(rng.uniform(-500, 500), 1),
                                      east_m=round(rng.uniform(-500, 500), 1)))
            elif k == 3:
                items.append(SpeedChange(round(rng.uniform(0.5, 3.0), 2)))
            else:
                items.append(Hold(round(rng.uniform(1, 30), 1), rng.choice(("loiter_time", "delay"))))
        return Mission(tuple(items), rng.choice(("", "fuzz")))

    def _seed_documents(self, kind: str) -> list[bytes]:
        from bridge import missionfile, paramfile

        home = (36.803, -121.88)
        docs: list[bytes] = []
        if kind == "config":
            for p in [CONFIG_DIR / "default.yaml", *sorted((CONFIG_DIR / "vehicles").glob("*.yaml"))]:
                if p.exists():
                    docs.append(p.read_bytes())
            docs.append(b"autopilot:\n  controller: smc_paper\n  design_model: {a11: -0.3, b2: -0.2}\n"
                        b"plant: {model: linear, rudder: {limit_deg: 25}}\nseed: 7\n")
        elif kind == "mission_yaml":
            for p in sorted((CONFIG_DIR / "missions").glob("*.yaml")):
                docs.append(p.read_bytes())
            for _ in range(3):
                docs.append(missionfile.to_yaml(self.random_mission(), home).encode())
        elif kind in ("parm", "params"):
            names = [p.name for p in PARAMS if not p.readonly]
            for _ in range(4):
                values = {n: Params()[n] for n in self.rng.sample(names, self.rng.randrange(1, len(names)))}
                docs.append(paramfile.render(values, "qgc" if kind == "params" else "mavproxy").encode())
        elif kind == "plan":
            for _ in range(4):
                docs.append(missionfile.to_plan(self.random_mission(), home).encode())
        else:
            for _ in range(4):
                docs.append(missionfile.to_wpl(self.random_mission()).encode())
        return docs

    def document(self, kind: str) -> bytes:
        """A hostile document of `kind`: a seed mutated as a tree, as bytes, or a special one."""
        import yaml

        rng = self.rng
        seed = rng.choice(self.seeds[kind])
        r = rng.random()
        structured = kind in ("config", "mission_yaml", "plan")
        if r < 0.02:
            depth = rng.choice((200, 2000, 20000))
            opener, closer = (b"[", b"]") if rng.random() < 0.5 else (b"{a: ", b"}")
            if kind == "plan":
                opener, closer = (b"[", b"]") if rng.random() < 0.5 else (b'{"a": ', b"}")
            inner = opener * depth + b"1" + closer * depth
            return b'{"fileType": "Plan", "mission": ' + inner + b"}" if kind == "plan" else b"autopilot: " + inner
        if r < 0.06 and kind in ("config", "mission_yaml"):
            return self._alias_bomb()
        if r < 0.08:
            return rng.choice((b"", b"\n", b"# only a comment\n", b"\xef\xbb\xbf", b"\x00" * 10, b"---\n...\n",
                               seed[: rng.randrange(len(seed) + 1)], seed + b"\n" + seed, rng.randbytes(200)))
        if structured and r < 0.6:
            try:
                tree = json.loads(seed) if kind == "plan" else yaml.safe_load(seed)
            except Exception:  # noqa: BLE001 - a seed that does not parse: mutate its bytes instead
                return _mutate_bytes(rng, seed)
            for _ in range(rng.choice((1, 1, 2, 3))):
                tree = _mutate_tree(rng, tree, json_only=kind == "plan")
            try:
                if kind == "plan":
                    return json.dumps(tree).encode()
                return yaml.safe_dump(tree, allow_unicode=rng.random() < 0.5,
                                      default_flow_style=rng.choice((None, False, True))).encode("utf-8")
            except (ValueError, TypeError, RecursionError, yaml.YAMLError):
                return _mutate_bytes(rng, seed)
        return _mutate_bytes(rng, seed)

    def _alias_bomb(self) -> bytes:
        """Mappings of aliases of mappings ("billion laughs"): small to parse, huge to walk."""
        levels = self.rng.choice((5, 6))
        lines = ["anchors:", "  l0: &l0 {a: 1, b: 1, c: 1, d: 1, e: 1, f: 1, g: 1, h: 1, i: 1, j: 1}"]
        for i in range(1, levels):
            refs = ", ".join(f"{k}: *l{i - 1}" for k in "abcdefghij")
            lines.append(f"  l{i}: &l{i} {{{refs}}}")
        where = self.rng.choice(("autopilot", "plant", "items", "events"))
        if where == "items":
            lines.append(f"items: [*l{levels - 1}]")
        elif where == "events":
            lines.append(f"events: [{{at_s: 1, node: *l{levels - 1}}}]")
        else:
            lines.append(f"{where}: *l{levels - 1}")
        return ("\n".join(lines) + "\n").encode()

    # ---- loading ------------------------------------------------------------------------------
    def one(self, kind: str | None = None, data: bytes | None = None) -> str | None:
        """Load one document (`data`, or a hostile one of `kind`); the error it was refused with."""
        from bridge import config as cfgmod
        from bridge import missionfile, paramfile

        kind = kind or self.rng.choice(self.KINDS)
        data = self.document(kind) if data is None else data
        ext = {"config": "yaml", "mission_yaml": "yaml", "parm": "parm", "params": "params", "plan": "plan",
               "wpl": "waypoints"}[kind]
        path = self.dir / f"fuzz-{kind}.{ext}"
        path.write_bytes(data)
        self.report.inputs += 1
        expected = {"config": (cfgmod.ConfigError,), "mission_yaml": (cfgmod.ConfigError,),
                    "parm": (paramfile.ParamFileError,), "params": (paramfile.ParamFileError,),
                    "plan": (missionfile.MissionFileError,), "wpl": (missionfile.MissionFileError,)}[kind]
        t0 = time.perf_counter()
        message = None
        try:
            if kind == "config":
                result = cfgmod.load(config=path)
            elif kind == "mission_yaml":
                result = cfgmod.load(mission=path)
            elif kind in ("parm", "params"):
                result = paramfile.read(path)
            else:
                result = missionfile.read_mission(path)
        except expected as e:
            self.refused += 1
            message = str(e)
            self._check_message(kind, path, message, data)
        except RecursionError as e:
            self._save(kind, "RecursionError", data)
            self.findings.exception(f"loading a {kind} file", e, f"({len(data)} bytes)")
        except Exception as e:  # noqa: BLE001 - a traceback for the user: a bug
            self._save(kind, type(e).__name__, data)
            self.findings.exception(f"loading a {kind} file", e, f"input {data[:120]!r}")
        else:
            self.loaded += 1
            self._check_loaded(kind, path, result, data)
        took = time.perf_counter() - t0
        if took > MAX_SECONDS_PER_FILE:
            self._save(kind, "slow", data)
            self.findings.violation(f"a {kind} file of {len(data)} bytes took {took:.1f} s to load or refuse")
        return message

    def _save(self, kind: str, what: str, data: bytes) -> None:
        self.saved.setdefault(f"{kind}-{what}", data)

    def _check_message(self, kind: str, path: Path, msg: str, data: bytes) -> None:
        problem = None
        if "\n" in msg or "\r" in msg:
            problem = "is more than one line"
        elif not (msg.startswith(str(self.dir)) or msg.startswith("'" + str(self.dir))):
            problem = "does not start with the file's name"
        elif len(msg) > 600:
            problem = f"is {len(msg)} characters long"
        if problem:
            self._save(kind, "message", data)
            self.findings.violation(f"refusing a {kind} file, the error {problem}: {msg[:300]!r}")

    def _check_loaded(self, kind: str, path: Path, result, data: bytes) -> None:
        from autopilot import control
        from bridge import config as cfgmod
        from bridge import paramfile

        try:
            if kind in ("config", "mission_yaml"):
                cfg = result
                params = Params(values=cfg.params)
                why = control.design_problem(params, 1.0 / int(params["LOOP_RATE_HZ"]))
                if why:
                    self._save(kind, "accepted-undesignable", data)
                    self.findings.violation(f"a {kind} file was accepted but its controller cannot run: {why}")
                    return
                self._round_trip(cfg.mission, (cfg.home_lat_deg, cfg.home_lon_deg), kind, data)
                if self.simulate_every and self.loaded % self.simulate_every == 0:
                    from bridge.canbus import BusSpec
                    from bridge.config import check_reach
                    from bridge.sim import Simulation

                    try:
                        check_reach(cfg)  # a mission planned about another home loads, but does not run
                    except cfgmod.ConfigError as e:
                        self._check_message(kind, path, str(e), data)
                        return
                    with Simulation(cfg, record=False, bus=BusSpec("loopback")) as sim:
                        sim.scheduler.run(ticks=5)
            elif kind in ("parm", "params"):
                Params(values=result)
                again = paramfile.parse(paramfile.render(result), "round trip")
                if again != result:
                    self.findings.violation(f"a {kind} file does not survive saving: {result} became {again}")
            else:
                mission, home = result
                if home is not None and not (all(math.isfinite(x) for x in home) and abs(home[0]) <= 90
                                             and abs(home[1]) <= 180):
                    self._save(kind, "accepted-bad-home", data)
                    self.findings.violation(f"a {kind} file was accepted with home {home}")
                    return
                self._round_trip(mission, home or (36.803, -121.88), kind, data)
        except Exception as e:  # noqa: BLE001
            self._save(kind, f"after-load-{type(e).__name__}", data)
            self.findings.exception(f"using a {kind} file that loaded", e, f"input {data[:120]!r}")

    def _round_trip(self, mission, home, kind: str, data: bytes) -> None:
        """An accepted mission is stored as .plan and uploaded as MAVLink items: both must give
        it back as it was."""
        from bridge import missionfile

        items = mission.items
        back = [missionfile.from_item(missionfile.to_item(i)) for i in items]
        if tuple(back) != tuple(items):
            self._save(kind, "mission-items", data)
            self.findings.violation(f"a {kind} mission's items change as MAVLink items: {items} became {back}")
            return
        plan, _ = missionfile.from_plan(missionfile.to_plan(mission, home), "round trip")
        if plan.items != items:
            self._save(kind, "mission-plan", data)
            self.findings.violation(f"a {kind} mission changes when stored as .plan: {items} became {plan.items}")

    def run(self, n_inputs: int) -> Report:
        start = time.perf_counter()
        while self.report.inputs < n_inputs:
            self.one()
        self.report.wall_time_s += time.perf_counter() - start
        self.fill()
        return self.report

    def fill(self) -> None:
        """The report's counters, as they are now."""
        self.report.refusals = self.refused
        self.report.counters = {"loaded": self.loaded, "refused": self.refused}

    def close(self) -> None:
        self._tmp.cleanup()


# ---------------------------------------------------------------------------------------------
# Campaigns
# ---------------------------------------------------------------------------------------------

TARGETS = ("mavlink", "can", "files")
DEFAULT_INPUTS = {"mavlink": 100_000, "can": 100_000, "files": 2_000}


def fuzz_mavlink(n_inputs: int, seed: int = 0) -> list[Report]:
    """MAVLink: three fifths without signing, two fifths with (a vehicle started with a key)."""
    out = []
    for signing, n in ((False, n_inputs - 2 * n_inputs // 5), (True, 2 * n_inputs // 5)):
        if n <= 0:
            continue
        h = MavlinkHarness(seed + int(signing), signing=signing)
        try:
            out.append(h.run(n))
        finally:
            h.close()
    return out


def fuzz_can(n_inputs: int, seed: int = 0) -> list[Report]:
    """DroneCAN: half with spoofed nodes and bus faults, a quarter spoofing only, and a quarter of
    foreign traffic only, checked against a twin vehicle that hears none of it."""
    out = []
    parts = ((dict(spoof=True, faults=True), n_inputs - 2 * (n_inputs // 4)),
             (dict(spoof=True, faults=False), n_inputs // 4),
             (dict(spoof=False, faults=False, twin=True), n_inputs // 4))
    for i, (kw, n) in enumerate(parts):
        if n <= 0:
            continue
        h = CanHarness(seed + i, **kw)
        try:
            out.append(h.run(n))
        finally:
            h.close()
    return out


def fuzz_files(n_inputs: int, seed: int = 0, save: Path | None = None) -> list[Report]:
    h = FileHarness(seed)
    try:
        report = h.run(n_inputs)
        if save is not None and h.saved:
            save.mkdir(parents=True, exist_ok=True)
            for name, data in h.saved.items():
                (save / name).write_bytes(data)
        return [report]
    finally:
        h.close()


def summary(reports: list[Report], wall_time_s: float) -> dict:
    return {
        "ok": all(r.ok for r in reports),
        "inputs": sum(r.inputs for r in reports),
        "refusals": sum(r.refusals for r in reports),
        "exceptions": sum(r.exceptions for r in reports),
        "violations": sum(r.violations for r in reports),
        "wall_time_s": round(wall_time_s, 3),
        "inputs_per_s": round(sum(r.inputs for r in reports) / wall_time_s) if wall_time_s > 0 else None,
        "targets": [r.as_dict() for r in reports],
    }


class _AtherisCampaign:
    """One persistent vehicle per target; each libFuzzer input is decoded into one of them. The
    first byte picks the target (and the form: raw MAVLink bytes, or a valid-CRC packet of a
    message the vehicle handles built around the rest, so that coverage reaches the handlers)."""

    def __init__(self, targets: tuple[str, ...], seed: int, n_inputs: int) -> None:
        self.targets = targets
        self.n = n_inputs
        self.done = 0
        self.start = time.perf_counter()
        self.mav = MavlinkHarness(seed, per_tick=16) if "mavlink" in targets else None
        self.can = CanHarness(seed, spoof=True, faults=False, flood_fps=0.0) if "can" in targets else None
        self.files = FileHarness(seed, simulate_every=0) if "files" in targets else None
        self._fed = 0

    def reports(self) -> list[Report]:
        return [h.report for h in (self.mav, self.can, self.files) if h is not None]

    def _summary(self) -> dict:
        for h in (self.mav, self.can, self.files):
            if h is not None:
                h.fill()
                h.report.wall_time_s = time.perf_counter() - self.start
                if getattr(h, "emu", None) is not None:  # the vehicle ran from time 0
                    h.report.sim_time_s = h.emu.now_s
        return summary(self.reports(), time.perf_counter() - self.start)

    def one(self, data: bytes) -> None:
        if not data:
            return
        before = sum(r.exceptions + r.violations for r in self.reports())
        target = self.targets[data[0] % len(self.targets)]
        body = data[1:]
        if target == "mavlink":
            self._mavlink(data[0] // len(self.targets), body)
        elif target == "can":
            self._can(body)
        else:
            self.files.one(FileHarness.KINDS[(data[0] // len(self.targets)) % len(FileHarness.KINDS)], body)
        self.done += 1
        after = sum(r.exceptions + r.violations for r in self.reports())
        if after > before or self.done >= self.n:
            print(json.dumps(self._summary(), allow_nan=False), flush=True)
            if after > before:
                raise AssertionError(next(f for r in reversed(self.reports()) for f in reversed(r.findings)))
            import os

            os._exit(0)

    def _mavlink(self, mode: int, body: bytes) -> None:
        h = self.mav
        if mode % 3 == 0 or len(body) < 2:
            h.feed(body)
        else:
            cls = h.gen.classes[body[0] % len(h.gen.classes)]
            signer = h._sign_with() if mode % 3 == 2 else None
            h.feed(h.gen.packet(cls, body[1:], signer, source=h.gen.gcs))
        self._fed += 1
        if self._fed % h.per_tick == 0:
            h.tick()

    def _can(self, body: bytes) -> None:
        h = self.can
        i = 0
        frames = 0
        while i + 5 <= len(body) and frames < 64:
            can_id = int.from_bytes(body[i:i + 4], "little") & 0x1FFFFFFF
            n = body[i + 4] % 9
            h._put(can_id, bytes(body[i + 5:i + 5 + n]), h.emu.now_s)
            i += 5 + n
            frames += 1
        h._send_queued(h.emu.now_s, len(h._wire))
        h.report.inputs -= frames - 1  # one libFuzzer input, however many frames
        h.tick()


def _atheris(targets: tuple[str, ...], n_inputs: int, seed: int, corpus: str | None) -> int:
    try:
        import atheris
    except ImportError:
        print("auvemu fuzz: error: --engine atheris needs the atheris package (pip install atheris)", file=sys.stderr)
        return 2
    campaign = _AtherisCampaign(targets, seed, n_inputs)
    atheris.instrument_all()
    args = [sys.argv[0], f"-runs={n_inputs + 1}", f"-seed={seed or 1}", "-rss_limit_mb=4096"]
    if corpus:
        Path(corpus).mkdir(parents=True, exist_ok=True)
        args.append(corpus)
    atheris.Setup(args, campaign.one)
    atheris.Fuzz()
    return 0


def main(argv: list[str] | None = None) -> int:
    """`auvemu fuzz`: a long campaign; prints one JSON summary; exit status 0 if nothing was
    found, 1 if something was, 2 for a usage error."""
    ap = argparse.ArgumentParser(
        prog="auvemu fuzz",
        description="Fuzz the vehicle's inputs in-process, in simulated time: MAVLink bytes, CAN frames, and "
                    "configuration, mission and parameter files. Prints a JSON summary.")
    ap.add_argument("--target", choices=(*TARGETS, "all"), default="all")
    ap.add_argument("--inputs", type=int, default=None, metavar="N",
                    help="inputs per target (default: mavlink 100000, can 100000 frames, files 2000)")
    ap.add_argument("--seed", type=int, default=0, metavar="S", help="the campaign's seed (default 0)")
    ap.add_argument("--json", action="store_true", help="the summary on one line (default: indented)")
    ap.add_argument("--engine", choices=("random", "atheris"), default="random",
                    help="atheris: coverage-guided (needs the optional atheris package)")
    ap.add_argument("--corpus", metavar="DIR", help="atheris: keep the corpus here")
    ap.add_argument("--save", metavar="DIR", help="files: write the inputs behind each finding here")
    args = ap.parse_args(argv)
    if args.inputs is not None and args.inputs <= 0:
        ap.error(f"--inputs {args.inputs}: expected a positive number of inputs")
    targets = TARGETS if args.target == "all" else (args.target,)
    if args.engine == "atheris":
        return _atheris(targets, args.inputs or 100_000, args.seed, args.corpus)
    start = time.perf_counter()
    reports: list[Report] = []
    for t in targets:
        n = args.inputs or DEFAULT_INPUTS[t]
        if t == "mavlink":
            reports += fuzz_mavlink(n, args.seed)
        elif t == "can":
            reports += fuzz_can(n, args.seed)
        else:
            reports += fuzz_files(n, args.seed, Path(args.save) if args.save else None)
    rep = summary(reports, time.perf_counter() - start)
    print(json.dumps(rep, allow_nan=False, indent=None if args.json else 2))
    return 0 if rep["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
