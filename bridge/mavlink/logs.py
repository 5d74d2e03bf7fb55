"""The MAVLink log protocol over the vehicle's closed runs (`bridge/files/runs.py`).

* LOG_REQUEST_LIST: a LOG_ENTRY for every closed run with an ID in [start, end] (end 0xFFFF:
  the last), IDs 0..N-1 in run order, with the size of its archive and the UTC time its run
  started. The IDs are 0-based because the HEARTBEAT says MAV_AUTOPILOT_GENERIC: QGroundControl's
  LogDownloadController takes a vehicle's log IDs as 0..num_logs-1 unless it is ArduPilot (then
  1..num_logs), and gives up on a list it cannot fill; PX4 numbers them so; MAVSDK and MAVProxy
  take either; with no log at all, the one LOG_ENTRY the guide asks for (id 0,
  num_logs 0). Entries go out a few per tick.
* LOG_REQUEST_DATA (id, ofs, count): LOG_DATA of 90 bytes from `ofs` on, the last one shorter,
  until `count` bytes or the end of the log; a request at or beyond the end, or for an ID that
  is not there, gets one LOG_DATA with count 0 (and the unknown ID a STATUSTEXT). A new request
  replaces the one in progress for that ground station (the guide's retries ask again for what
  is missing); LOG_REQUEST_END stops it.
* LOG_ERASE removes every closed run, never the one being written (then LOG_REQUEST_LIST lists
  none); it says so in a STATUSTEXT.

The data is rate-limited in simulated time, `RATE_BYTES_PER_S` shared by all transfers (FTP
bursts too: `BulkBudget`), so a download costs the control loop a bounded slice of each tick
whatever the client asks for; measured, the loop keeps real time while a log downloads
(docs/ground-station-services.md).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from bridge.files.runs import LogEntry, RunArchive, RunStore
from bridge.mavlink.dialect import mavlink as M
from bridge.mavlink.links import Channel

CHUNK = 90  # LOG_DATA's data field
ENTRIES_PER_TICK = 10
RATE_BYTES_PER_S = 200_000  # bulk data (LOG_DATA, FTP bursts) in simulated time, all links together


_LOG_DATA_HEAD = struct.Struct("<IHB")  # ofs, id, count: LOG_DATA's wire order, then data[90]
_V2_HEADER = struct.Struct("<BBBBBBBHB")
_LOG_DATA_CRC_EXTRA = bytes([M.MAVLink_log_data_message.crc_extra])


def pack_log_data(mav, log_id: int, ofs: int, data: bytes) -> bytes:
    """A LOG_DATA frame, MAVLink 2 unsigned, as pymavlink packs it (`MAVLink_log_data_message`
    through `mav.send`), at a quarter of its cost: the bulk of a log download is this one message,
    and its cost is what the loop pays per tick. Advances `mav.seq` as sending does.
    (`tests/mavlink/test_logs.py` checks it byte for byte against pymavlink.)"""
    payload = (_LOG_DATA_HEAD.pack(ofs, log_id, len(data)) + data.ljust(CHUNK, b"\0")).rstrip(b"\0") or b"\0"
    header = _V2_HEADER.pack(0xFD, len(payload), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                             M.MAVLINK_MSG_ID_LOG_DATA, 0)
    crc = M.x25crc(header[1:] + payload + _LOG_DATA_CRC_EXTRA).crc
    mav.seq = (mav.seq + 1) % 256
    return header + payload + struct.pack("<H", crc)


class BulkBudget:
    """Bytes the bulk transfers may send this tick: RATE_BYTES_PER_S of simulated time, credited
    per tick and capped at two ticks' worth (an idle link does not save up a burst)."""

    def __init__(self, rate_hz: int, bytes_per_s: float = RATE_BYTES_PER_S) -> None:
        self.per_tick = bytes_per_s / rate_hz
        self.credit = 0.0
        self.sent = 0

    def refill(self) -> None:
        self.credit = min(2 * self.per_tick, self.credit + self.per_tick)

    def take(self, n: int) -> bool:
        if self.credit < n:
            return False
        self.credit -= n
        self.sent += n
        return True


@dataclass
class Transfer:
    ch: Channel
    sysid: int
    compid: int
    entry: LogEntry
    archive: RunArchive
    ofs: int
    end: int  # exclusive


class LogService:
    def __init__(self, vehicle, store: RunStore) -> None:
        self.v = vehicle
        self.store = store
        self._entries: list[tuple[Channel, object]] = []  # LOG_ENTRY messages owed
        self._transfers: dict[tuple, Transfer] = {}  # (channel id, sysid, compid) -> transfer
        self.refused = 0  # requests for logs that are not there
        self.bytes_sent = 0

    def handlers(self) -> dict:
        return {"LOG_REQUEST_LIST": self._on_list, "LOG_REQUEST_DATA": self._on_data,
                "LOG_REQUEST_END": self._on_end, "LOG_ERASE": self._on_erase}

    # ---- requests ------------------------------------------------------------------------------
    def _on_list(self, ch: Channel, msg, now_s: float) -> None:
        entries = self.store.entries()
        self._entries = [(c, m) for c, m in self._entries if c is not ch]
        if not entries:
            self._entries.append((ch, M.MAVLink_log_entry_message(0, 0, 0, 0, 0)))
            return
        n = len(entries)
        for e in entries:
            if msg.start <= e.log_id <= msg.end:
                self._entries.append((ch, M.MAVLink_log_entry_message(e.log_id, n, n - 1, e.time_utc, e.size)))

    def _find(self, log_id: int) -> LogEntry | None:
        return next((e for e in self.store.entries() if e.log_id == log_id), None)

    def _on_data(self, ch: Channel, msg, now_s: float) -> None:
        key = (id(ch), msg.get_srcSystem(), msg.get_srcComponent())
        self._transfers.pop(key, None)
        entry = self._find(msg.id)
        if entry is None:
            self.refused += 1
            have = len(self.store.closed_runs())
            self.v.refusal_text(("LOG_REQUEST_DATA", "id"), f"LOG_REQUEST_DATA: no log {msg.id}; "
                                f"{'logs are 0..' + str(have - 1) if have else 'there are no logs'}")
            self.v.send(ch, M.MAVLink_log_data_message(msg.id, msg.ofs, 0, [0] * CHUNK))
            return
        archive = self.store.archive(entry.path)
        end = min(archive.size, msg.ofs + msg.count)
        if msg.ofs >= archive.size or msg.count == 0:
            self.v.send(ch, M.MAVLink_log_data_message(msg.id, msg.ofs, 0, [0] * CHUNK))
            return
        self._transfers[key] = Transfer(ch, msg.get_srcSystem(), msg.get_srcComponent(), entry, archive,
                                        msg.ofs, end)

    def _on_end(self, ch: Channel, msg, now_s: float) -> None:
        self._transfers.pop((id(ch), msg.get_srcSystem(), msg.get_srcComponent()), None)

    def _on_erase(self, ch: Channel, msg, now_s: float) -> None:
        self._transfers.clear()
        removed, failed = self.store.erase()
        text = f"Logs erased: {removed} run{'s' if removed != 1 else ''} (the one being written is kept)"
        if failed:
            text += f"; not removed: {', '.join(failed[:3])}"
        self.v.statustext("warning" if failed else "info", text)

    # ---- output --------------------------------------------------------------------------------
    def transmit(self, now_s: float, budget: BulkBudget) -> None:
        for _ in range(min(ENTRIES_PER_TICK, len(self._entries))):
            ch, m = self._entries.pop(0)
            if not ch.closed:
                self.v.send(ch, m)
        for key, t in list(self._transfers.items()):
            if t.ch.closed:
                del self._transfers[key]
                continue
            n_chunks = min(math.ceil((t.end - t.ofs) / CHUNK), int(budget.credit // (CHUNK + 20)))
            if n_chunks <= 0:
                continue
            data = t.archive.read(t.ofs, min(t.end - t.ofs, n_chunks * CHUNK))
            fast = self.v.plain_v2(t.ch)
            for i in range(0, len(data), CHUNK):
                piece = data[i:i + CHUNK]
                budget.take(len(piece) + 20)  # the packet's framing too
                if fast:
                    self.v.write_raw(t.ch, pack_log_data(t.ch.mav, t.entry.log_id, t.ofs + i, piece))
                else:  # signed, or a MAVLink 1 peer: pymavlink frames it
                    self.v.send(t.ch, M.MAVLink_log_data_message(t.entry.log_id, t.ofs + i, len(piece),
                                                                 list(piece.ljust(CHUNK, b"\0"))))
            self.bytes_sent += len(data)
            t.ofs += len(data)
            if t.ofs >= t.end or not data:
                del self._transfers[key]

    @property
    def busy(self) -> bool:
        return bool(self._transfers)
