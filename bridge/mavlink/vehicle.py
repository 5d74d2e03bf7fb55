"""The vehicle as ground stations see it: identity, links, dispatch, and the periodic output.

Two scheduler tasks, both in simulated time:

    mavlink_in   at the loop rate, before the firmware's control task: read every link, parse,
                 and act (a setpoint that arrives is steered in the same tick)
    mavlink_out  at the loop rate, after it: HEARTBEAT at 1 Hz, telemetry streams, STATUSTEXT for
                 the firmware's events, replies still owed (parameter lists, mode lists)

Everything that arrives is untrusted: garbage, truncated or wrongly signed packets, unknown IDs,
messages for another system, NaN fields. None of it raises out of `receive`; it is dropped and
counted in `counters`, and a handler that fails is counted too (`handler_errors`), never fatal.

Protocol version (the MAVLink guide's negotiation): a peer is answered in MAVLink 2 unless all it
has sent so far is MAVLink 1; then it is answered in MAVLink 1 until it sends a MAVLink 2 packet,
and in MAVLink 2 from then on. A message with an ID above 255 cannot be framed as MAVLink 1: it
is not sent to such a peer and counted (`v1_dropped`), except PROTOCOL_VERSION, the handshake's
answer, which goes as MAVLink 2 by definition. A `udpin:` endpoint is one peer (channel) for every
address that speaks to it.

The services beyond flying, each in its own module: the log protocol (logs.py) over the runs in
`--log-dir`, MAVLink FTP (ftp.py) over a read-only virtual tree, component metadata
(metadata.py), and the vehicle's identity (identity.py: AUTOPILOT_VERSION, PROTOCOL_VERSION).
"""

from __future__ import annotations

import hashlib
import math
import struct
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Mapping

from autopilot.firmware import Event, EventLog, Firmware
from autopilot.geo import LocalFrame
from autopilot.modes import MODES, ModeId
from autopilot.scheduler import Task
from bridge.mavlink.dialect import mavlink
from bridge.mavlink.links import Channel, Link, open_link

M = mavlink
SEVERITY = {"emergency": 0, "alert": 1, "critical": 2, "error": 3, "warning": 4, "notice": 5, "info": 6, "debug": 7}
STATUSTEXT_CHUNK = 50
REFUSAL_TEXT_INTERVAL_S = 1.0  # one refusal STATUSTEXT per (reason, subject) per second of simulated time
REFUSAL_KEYS_MAX = 1024  # refusal keys remembered at most (a flood of distinct names cannot grow it)
SIGNING_EPOCH_UNIX_S = 1_420_070_400  # MAVLink 2 signing timestamps count 10 µs from 2015-01-01

MODE_NAMES = {
    ModeId.HEADING_HOLD: "HEADING_HOLD", ModeId.AUTO: "AUTO", ModeId.GUIDED: "GUIDED",
    ModeId.FAILSAFE: "FAILSAFE", ModeId.MANUAL: "MANUAL",
}
# the standard mode each mode is (common.xml's MAV_STANDARD_MODE): AUTO runs the mission. FAILSAFE holds
# the heading or puts the rudder neutral (FS_GCS_ACTION), which no standard mode is: SAFE_RECOVERY
# returns to a safe location, CRUISE is for fixed-wing and VTOL vehicles only ("other vehicle types
# must not support this mode"); so it is NON_STANDARD, as HEADING_HOLD, GUIDED and MANUAL are.
STANDARD_MODE = {ModeId.AUTO: M.MAV_STANDARD_MODE_MISSION}


def signing_key(passphrase: str) -> bytes:
    """The 32-byte key MAVProxy's `signing key PASSPHRASE` uses: SHA-256 of the passphrase."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


@dataclass
class MavCounters:
    messages_in: int = 0
    bad_data: int = 0  # CRC errors, garbage, truncated packets
    unknown_ids: int = 0
    unhandled: int = 0  # valid messages we have no use for
    not_for_us: int = 0  # addressed to another system or component
    signature_rejected: int = 0  # unsigned or wrongly signed while signing is on
    handler_errors: int = 0
    messages_out: int = 0
    v1_dropped: int = 0  # messages with IDs above 255 not sent to a peer that speaks only MAVLink 1

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


ASCII = {"°": " deg", "≥": ">=", "≤": "<=", "±": "+/-", "×": "x", "→": "->", "—": "-", "–": "-", "Δ": "delta"}


def ascii_text(text: str) -> str:
    """STATUSTEXT's char[] is read as ASCII by pymavlink and MAVProxy (anything else shows as
    replacement characters): the firmware's messages, in ASCII."""
    if text.isascii():
        return text
    for k, v in ASCII.items():
        text = text.replace(k, v)
    return text.encode("ascii", "replace").decode("ascii")


class TLog:
    """A .tlog: each packet as an 8-byte big-endian µs timestamp and its raw bytes (mavlogdump.py)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.failed: str | None = None
        try:
            self._f = open(self.path, "wb")
        except OSError as e:  # a read-only directory: keep flying, without the log, and say so
            self.failed = f"cannot open: {e.strerror or e}"

    def write(self, unix_us: int, data: bytes) -> None:
        if self.failed:
            return
        try:
            self._f.write(struct.pack(">Q", unix_us & ~3) + data)
        except (OSError, ValueError) as e:  # a full disk: keep flying, stop logging, say so once
            self.failed = str(e)

    def close(self) -> None:
        if not hasattr(self, "_f"):
            return
        try:
            self._f.close()
        except OSError as e:
            self.failed = self.failed or str(e)


class MavlinkVehicle:
    def __init__(
        self,
        firmware: Firmware,
        frame: LocalFrame,
        urls: list,
        *,
        boot_unix_s: float,
        tlog: str | Path | None = None,
        signing_passphrase: str | None = None,
        param_store=None,
        mission_store=None,
        start_values: Mapping[str, float | int] | None = None,
        log_dir: str | Path | None = None,
    ) -> None:
        from bridge.files.runs import RunStore
        from bridge.mavlink.commands import CommandService
        from bridge.mavlink.ftp import FtpService, Tree
        from bridge.mavlink.identity import Identity
        from bridge.mavlink.logs import BulkBudget, LogService
        from bridge.mavlink.metadata import ComponentMetadata
        from bridge.mavlink.missions import MissionService
        from bridge.mavlink.params import ParamService
        from bridge.mavlink.setpoints import SetpointService
        from bridge.mavlink.telemetry import Telemetry

        self.fw = firmware
        self.frame = frame
        # what the vehicle starts with when no parameter file is stored (the configuration's
        # values): what PREFLIGHT_STORAGE reset returns to. None: the values the firmware has now.
        self.start_values: dict[str, float | int] = dict(firmware.params.items() if start_values is None
                                                         else start_values)
        self.sysid = int(firmware.params["MAV_SYS_ID"])
        self.compid = int(firmware.params["MAV_COMP_ID"])
        self.boot_unix_s = boot_unix_s
        self.counters = MavCounters()
        self.last_handler_error: str | None = None
        self.links: list[Link] = []
        try:
            for url in urls:  # a connection string, or a link already open (bridge/harness/emulator.py opens them first)
                self.links.append(url if isinstance(url, Link) else open_link(url, self.sysid, self.compid))
        except Exception:
            self.close()
            raise
        self.tlog = TLog(tlog) if tlog else None
        self.key = signing_key(signing_passphrase) if signing_passphrase else None
        self._ready: set[int] = set()  # channels set up (signing)
        self.params = ParamService(self, param_store)
        self.commands = CommandService(self)
        self.telemetry = Telemetry(self)
        self.setpoints = SetpointService(self)
        self.missions = MissionService(self, mission_store)
        self.identity = Identity(self.sysid, param_store.ensure_seed() if param_store is not None else bytes(16))
        self.metadata = ComponentMetadata(self.compid, self.identity.version)
        runs = RunStore(Path(log_dir) if log_dir else None)
        self.logs = LogService(self, runs)
        self.ftp = FtpService(self, Tree(
            runs, getattr(param_store, "path", None), getattr(mission_store, "path", None),
            {"params": {"current.parm": self._current_params}, **self.metadata.generated()}))
        self.bulk = BulkBudget(firmware.rate_hz)
        # messages REQUEST_MESSAGE can ask for beyond the telemetry's: id -> (param2 -> messages)
        self.requestable: dict[int, Callable[[float], list]] = {
            M.MAVLINK_MSG_ID_COMPONENT_METADATA: lambda p2: [self.metadata.component_metadata(self._ms())],
            M.MAVLINK_MSG_ID_COMPONENT_INFORMATION: lambda p2: [self.metadata.component_information(self._ms())],
        }
        self._event_cursor = 0
        # the vehicle's own STATUSTEXTs (refusals, protocol notices), for the console of `auvemu run`;
        # the firmware's events are in fw.events
        self.texts = EventLog(keep=200)
        self._statustext_id = 0
        self._refusal_texts: dict[tuple, tuple[float, int]] = {}  # key -> (last sent, repeats held back)
        self._last_mode: tuple[ModeId, bool, ModeId] | None = None
        self.now_s = 0.0
        self.load_source: Callable[[], float] | None = None  # the loop's busy fraction, from its owner
        self.logging_ok: Callable[[], bool] | None = None  # None: no logs; else whether they still write
        # MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, from its owner (bridge/harness/emulator.py): called once the
        # command is accepted, it returns None when the reboot will follow this tick, else why it cannot;
        # None: this vehicle cannot reboot alone (a fleet's)
        self.reboot: Callable[[], str | None] | None = None
        self.booting_until_s = 0.0  # a reboot's firmware is not up yet: nothing is sent, what arrives is lost
        self._handlers: dict[str, Callable[[Channel, object, float], None]] = {
            "HEARTBEAT": self._on_heartbeat,
            "TIMESYNC": self._on_timesync,
            "PING": self._on_ping,
            "SETUP_SIGNING": self._on_setup_signing,
            "REQUEST_DATA_STREAM": lambda ch, m, t: None,  # legacy (MAVProxy); rates are SET_MESSAGE_INTERVAL's
            "RADIO_STATUS": lambda ch, m, t: None,
            **self.params.handlers(),
            **self.commands.handlers(),
            **self.setpoints.handlers(),
            **self.missions.handlers(),
            **self.logs.handlers(),
            **self.ftp.handlers(),
        }

    # ---- plumbing ---------------------------------------------------------------------------
    def tasks(self, rate_hz: int) -> tuple[Task, Task]:
        return Task("mavlink_in", rate_hz, self.receive), Task("mavlink_out", rate_hz, self.transmit)

    @property
    def channels(self) -> list[Channel]:
        return [ch for link in self.links for ch in link.channels]

    def unix_us(self, now_s: float) -> int:
        return int(round((self.boot_unix_s + now_s) * 1e6))

    def _setup(self, ch: Channel) -> None:
        if id(ch) in self._ready:
            return
        self._ready.add(id(ch))
        if self.key:
            self._sign(ch, self.key)

    def _sign(self, ch: Channel, key: bytes | None) -> None:
        s = ch.mav.signing
        if key is None:
            s.secret_key = None
            s.sign_outgoing = False
            s.allow_unsigned_callback = None
            return
        s.secret_key = key
        s.sign_outgoing = True
        s.link_id = len(self._ready) & 0xFF
        s.timestamp = max(s.timestamp, int((self.boot_unix_s + self.now_s - SIGNING_EPOCH_UNIX_S) * 1e5))
        s.allow_unsigned_callback = None  # strict: unsigned and badly signed packets are rejected

    def send(self, ch: Channel, msg, extension: bytes = b"") -> None:
        """Pack and send; `extension` appends MAVLink 2 extension fields newer than pymavlink's
        definition of the message (receivers that do not know them ignore them)."""
        self._setup(ch)
        mav = ch.mav
        if ch.v1_peer and msg.get_msgId() != M.MAVLINK_MSG_ID_PROTOCOL_VERSION:
            # answered in MAVLink 1 until it speaks MAVLink 2; PROTOCOL_VERSION, the handshake's
            # answer, goes as MAVLink 2 whatever the request came in: a peer that can read it knows
            # MAVLink 2 works on the link
            if msg.get_msgId() > 255:
                self.counters.v1_dropped += 1
                return
            try:
                mav.send(msg, force_mavlink1=True)
                buf = msg.get_msgbuf()
            except Exception as e:
                self.counters.handler_errors += 1
                self.last_handler_error = f"sending {msg.get_type()} as MAVLink 1: {e}"
                return
            self.counters.messages_out += 1
            if self.tlog:
                self.tlog.write(self.unix_us(self.now_s), bytes(buf))
            return
        try:
            if extension:
                payload = msg.unpacker.pack(*(getattr(msg, n) for n in msg.ordered_fieldnames)) + extension
                buf = msg._pack(mav, msg.crc_extra, payload)
                ch.write(buf)
                mav.seq = (mav.seq + 1) % 256
            else:
                mav.send(msg)
                buf = msg.get_msgbuf()
        except Exception as e:  # a field out of range for its type: a bug on our side, never fatal
            self.counters.handler_errors += 1
            self.last_handler_error = f"sending {msg.get_type()}: {e}"
            return
        self.counters.messages_out += 1
        if self.tlog:
            self.tlog.write(self.unix_us(self.now_s), bytes(buf))

    def plain_v2(self, ch: Channel) -> bool:
        """Whether packets to `ch` are MAVLink 2 and unsigned (a bulk sender may frame its own)."""
        self._setup(ch)
        return not ch.v1_peer and not ch.mav.signing.sign_outgoing

    def write_raw(self, ch: Channel, frame: bytes) -> None:
        """Send a frame already packed for `ch` (see `plain_v2`), logged and counted like any."""
        ch.write(frame)
        self.counters.messages_out += 1
        if self.tlog:
            self.tlog.write(self.unix_us(self.now_s), frame)

    def broadcast(self, msg, extension: bytes = b"") -> None:
        for ch in self.channels:
            self.send(ch, msg, extension)

    def close(self, keep_links: bool = False) -> None:
        """Close the links (unless `keep_links`: a reboot's next vehicle takes them over) and the tlog."""
        for link in [] if keep_links else self.links:
            link.close()
        if getattr(self, "ftp", None):
            self.ftp.close()
        if getattr(self, "tlog", None):
            self.tlog.close()

    # ---- input ------------------------------------------------------------------------------
    def receive(self, now_s: float) -> None:
        self.now_s = now_s
        booting = now_s < self.booting_until_s - 1e-9
        for link in self.links:
            for ch, data in link.poll():
                if booting:  # not listening yet: as a rebooting autopilot's buffers, lost
                    continue
                self._setup(ch)
                for msg in ch.parse(data):
                    ch.heard(msg)
                    self._dispatch(ch, msg, now_s)

    def _dispatch(self, ch: Channel, msg, now_s: float) -> None:
        c = self.counters
        kind = msg.get_type()
        if kind == "BAD_DATA":
            if "signature" in str(getattr(msg, "reason", "")).lower():
                c.signature_rejected += 1
            else:
                c.bad_data += 1
            return
        if kind.startswith("UNKNOWN_"):
            c.unknown_ids += 1
            return
        c.messages_in += 1
        if self.tlog:
            self.tlog.write(self.unix_us(now_s), msg.get_msgbuf())
        handler = self._handlers.get(kind)
        if handler is None:
            c.unhandled += 1
            return
        ts = getattr(msg, "target_system", None)
        tc = getattr(msg, "target_component", None)
        if (ts not in (None, 0, self.sysid)) or (tc not in (None, 0, self.compid)):
            c.not_for_us += 1
            return
        try:
            handler(ch, msg, now_s)
        except Exception as e:  # noqa: BLE001 - a bad packet must never stop the loop
            c.handler_errors += 1
            if self.last_handler_error is None:
                print(f"auvemu: mavlink: error handling {kind} from {ch.name}: {type(e).__name__}: {e}",
                      file=sys.stderr)
            self.last_handler_error = f"{kind}: {type(e).__name__}: {e}"

    def _on_heartbeat(self, ch: Channel, msg, now_s: float) -> None:
        if msg.type == M.MAV_TYPE_GCS:
            self.fw.gcs_heartbeat(now_s)

    def _on_timesync(self, ch: Channel, msg, now_s: float) -> None:
        if msg.tc1 == 0:  # a request: answer with our time, mirroring theirs, addressed to the sender
            # (target_system and target_component: extension fields pymavlink 2.4.50 does not know;
            # common.xml: a reply to a request carries the requester's IDs, 0 only a broadcast)
            self.send(ch, M.MAVLink_timesync_message(int(round(now_s * 1e9)), msg.ts1),
                      struct.pack("<BB", msg.get_srcSystem(), msg.get_srcComponent()))

    def _on_ping(self, ch: Channel, msg, now_s: float) -> None:
        if msg.target_system == 0:  # a request (MAVSDK pings every 5 s)
            self.send(ch, M.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))

    def _on_setup_signing(self, ch: Channel, msg, now_s: float) -> None:
        """Set (or, all zeros, remove) the signing key. Once a key is set only a signed
        SETUP_SIGNING can change it; this handler only runs for accepted packets."""
        key = bytes(msg.secret_key)
        if self.key is not None and not msg.get_signed():
            self.counters.signature_rejected += 1
            return
        self.key = None if not any(key) else key
        for c in self.channels:
            self._sign(c, self.key)
        self.statustext("notice", "Signing disabled" if self.key is None else "Signing key set")

    def _current_params(self) -> bytes:
        from bridge.files.params import render

        return render(self.fw.params.as_dict()).encode()

    def _ms(self) -> int:
        return int(round(self.now_s * 1000.0))

    # ---- output -----------------------------------------------------------------------------
    def statustext(self, severity: str, text: str, own: bool = True) -> None:
        """Broadcast a STATUSTEXT (in chunks if long); `own`: the vehicle's, not a firmware event's."""
        if own:
            self.texts.append(Event(self.now_s, severity, text))
        data = ascii_text(text).encode("ascii")
        sev = SEVERITY.get(severity, 6)
        if len(data) <= STATUSTEXT_CHUNK:
            self.broadcast(M.MAVLink_statustext_message(sev, data, 0, 0))
            return
        self._statustext_id = self._statustext_id % 65535 + 1
        chunks = [data[i:i + STATUSTEXT_CHUNK] for i in range(0, len(data), STATUSTEXT_CHUNK)]
        for i, chunk in enumerate(chunks):
            self.broadcast(M.MAVLink_statustext_message(sev, chunk, self._statustext_id, i))

    def refusal_text(self, key: tuple, text: str, severity: str = "warning") -> bool:
        """A STATUSTEXT saying why a request was refused, at most one per REFUSAL_TEXT_INTERVAL_S of
        simulated time for the same `key` (reason, subject): a ground station repeating a bad
        request must not flood the link. The repeats held back are counted, and the next text
        that goes says how many. Returns whether this one was sent. (The request itself is still
        answered every time, by its protocol: PARAM_VALUE, COMMAND_ACK.)"""
        now = self.now_s
        last = self._refusal_texts.get(key)
        if last is not None and 0.0 <= now - last[0] < REFUSAL_TEXT_INTERVAL_S:
            self._refusal_texts[key] = (last[0], last[1] + 1)
            return False
        held = last[1] if last is not None else 0
        if len(self._refusal_texts) >= REFUSAL_KEYS_MAX:
            stale = [k for k, (t, _) in self._refusal_texts.items() if now - t >= REFUSAL_TEXT_INTERVAL_S]
            for k in stale or list(self._refusal_texts)[: REFUSAL_KEYS_MAX // 2]:
                del self._refusal_texts[k]
        self._refusal_texts[key] = (now, 0)
        self.statustext(severity, text if not held else f"{text} (and {held} more like it)")
        return True

    def heartbeat_message(self):
        fw = self.fw
        mode = fw.mode
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if fw.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if mode != ModeId.MANUAL:
            base |= M.MAV_MODE_FLAG_STABILIZE_ENABLED
        else:
            base |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if mode in (ModeId.GUIDED, ModeId.AUTO):
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if mode == ModeId.AUTO:
            base |= M.MAV_MODE_FLAG_AUTO_ENABLED
        state = {"standby": M.MAV_STATE_STANDBY, "active": M.MAV_STATE_ACTIVE,
                 "critical": M.MAV_STATE_CRITICAL}[fw.system_state]
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_SUBMARINE, M.MAV_AUTOPILOT_GENERIC, base, int(mode), state, 3)

    def current_mode_message(self):
        mode = self.fw.mode  # intended: the mode after a ground-station failsafe clears, or still to come
        return M.MAVLink_current_mode_message(STANDARD_MODE.get(mode, M.MAV_STANDARD_MODE_NON_STANDARD),
                                              int(mode), int(self.fw.intended_mode))

    def available_modes_messages(self, index: int = 0) -> list:
        modes = sorted(MODES, key=int)
        out = []
        for i, m in enumerate(modes, 1):
            if index and i != index:
                continue
            props = 0 if MODES[m].user_selectable else M.MAV_MODE_PROPERTY_NOT_USER_SELECTABLE
            standard = STANDARD_MODE.get(m, M.MAV_STANDARD_MODE_NON_STANDARD)
            name = b"" if standard else MODE_NAMES[m].encode()  # common.xml: omitted for a standard mode
            out.append(M.MAVLink_available_modes_message(len(modes), i, standard, int(m), props, name))
        return out

    def transmit(self, now_s: float) -> None:
        self.now_s = now_s
        if now_s < self.booting_until_s - 1e-9:  # silent until its firmware is up: the heartbeat stops
            return
        tick = round(now_s * self.fw.rate_hz)
        if tick % self.fw.rate_hz == 0:
            self.broadcast(self.heartbeat_message())
        events = self.fw.events
        if self._event_cursor < events.total:
            for ev in events.since(self._event_cursor):
                self.statustext(ev.severity, ev.text, own=False)
            self._event_cursor = events.total
        state = (self.fw.mode, self.fw.armed, self.fw.intended_mode)
        if state != self._last_mode:  # CURRENT_MODE when the mode or the intended one changes
            if self._last_mode is not None and (state[0], state[2]) != (self._last_mode[0], self._last_mode[2]):
                self.broadcast(self.current_mode_message())
            self._last_mode = state
        self.params.transmit(now_s)
        self.missions.transmit(now_s)
        self.telemetry.transmit(now_s)
        self.bulk.refill()  # log data and FTP bursts share one rate; who goes first alternates
        first, second = (self.logs, self.ftp) if tick % 2 else (self.ftp, self.logs)
        first.transmit(now_s, self.bulk)
        second.transmit(now_s, self.bulk)

    def status(self) -> dict:
        return {
            "links": [{"url": link.url, "address": link.address, "peers": len(link.channels),
                       **asdict(link.counters)} for link in self.links],
            **self.counters.as_dict(),
            "refused": self.refused(),
            "can": self.can_counters(),
            "signing": self.key is not None,
            "tlog": None if self.tlog is None else {"path": str(self.tlog.path), "failed": self.tlog.failed},
        }

    def refused(self) -> dict[str, int]:
        """Requests the services answered with a refusal (each also says why, in a STATUSTEXT)."""
        return {"params": self.params.refused, "commands": self.commands.refused,
                "setpoints": self.setpoints.refused, "missions": self.missions.refused,
                "logs": self.logs.refused, "ftp": self.ftp.refused}

    def mavlink_refusals(self) -> int:
        """Everything that came in and was dropped or refused (SYS_STATUS errors_count1)."""
        c = self.counters
        return (c.bad_data + c.unknown_ids + c.not_for_us + c.signature_rejected + c.handler_errors
                + sum(self.refused().values()))

    def can_counters(self) -> dict[str, int] | None:
        """What the firmware's CAN port dropped, by reason (None on the memory bus)."""
        port = self.fw.port
        counters = getattr(port, "counters", None)
        if counters is None:
            return None
        return {**counters.as_dict(), **port.reassembler.counters.as_dict()}

    def can_refusals(self) -> int:
        """Frames and transfers the firmware's CAN port dropped (SYS_STATUS errors_count2)."""
        c = self.can_counters()
        if c is None:
            return 0
        kept = ("frames_sent", "frames_received", "messages_received", "send_errors", "backlog_deferred")
        return sum(v for k, v in c.items() if k not in kept)


def finite(*xs: float) -> bool:
    return all(isinstance(x, (int, float)) and math.isfinite(x) for x in xs)
