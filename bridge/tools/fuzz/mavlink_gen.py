"""MAVLink inputs for the fuzzer: an in-memory link, a packet builder (MAVLink 1 and 2, signed
or not) and the generators of random, mutated and valid-CRC packets with hostile fields."""

from __future__ import annotations

import hashlib
import math
import random
import struct
from dataclasses import dataclass

from autopilot.params import BY_NAME, PARAMS, STREAMS
from bridge.mavlink.dialect import mavlink as M
from bridge.mavlink.links import Channel, Link
from bridge.tools.fuzz.common import INF, NAN, F32_MAX, F32_TINY, INTERESTING_DOUBLES, INTERESTING_FLOATS, INT_RANGES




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
        elif command == c.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            p[0] = rng.choice((0.0, 1.0, 1.0, 2.0, 3.0, NAN))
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


