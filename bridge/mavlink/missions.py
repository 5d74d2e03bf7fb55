"""The MAVLink mission protocol (MAVLink developer guide, "Mission Protocol").

Upload:   MISSION_COUNT → MISSION_REQUEST_INT for each item in order → the final MISSION_ACK.
          Items may come as MISSION_ITEM_INT or legacy MISSION_ITEM. Each is checked as it arrives
          (bridge/missionfile.from_item); the first bad one ends the transfer with its
          MAV_MISSION_RESULT and a STATUSTEXT naming it. The new mission replaces the old one as a
          whole only when the last item has arrived: an interrupted or refused upload leaves the
          old mission as it was. A request not answered within ITEM_TIMEOUT_S (simulated) is sent
          again, MAX_RETRIES times, then the upload is cancelled. An item already received (a
          late answer to a repeated request) is ignored; one from further on is asked for again,
          and refused after MAX_RETRIES such items.
Download: MISSION_REQUEST_LIST → MISSION_COUNT → an item for each MISSION_REQUEST_INT (a legacy
          MISSION_REQUEST is answered as if it were one). Nobody waits for the ground station's
          final ACK (MAVProxy never sends it).
Also:     MISSION_CLEAR_ALL, MISSION_SET_CURRENT and MAV_CMD_DO_SET_MISSION_CURRENT, MISSION_CURRENT
          at 1 Hz and whenever any of its fields changes (item, total, state, mode, mission id),
          and MISSION_ITEM_REACHED. A refused MISSION_SET_CURRENT is answered with MISSION_CURRENT
          (the current item unchanged) and a STATUSTEXT saying why.

Every reply copies the request's mission_type; fences and rally points are not offered (a
request for them gets a count of 0 or MAV_MISSION_UNSUPPORTED). The mission's id — `opaque_id` in
MISSION_COUNT and MISSION_ACK, `mission_id` in MISSION_CURRENT — is appended to those messages as
the MAVLink 2 extension fields that pymavlink 2.4.50 does not know yet; receivers with older
definitions ignore them.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

from autopilot.mission import Mission, item_number
from bridge.mavlink.dialect import mavlink as M
from bridge.mavlink.links import Channel
from bridge.files.mission import FRAME_LOCAL_NED, ItemError, RawItem, from_item, mission_items, reach_problem

ITEM_TIMEOUT_S = 1.5  # the developer guide's default protocol time-out
MAX_RETRIES = 5
MAX_ITEMS = 1000
MISSION = M.MAV_MISSION_TYPE_MISSION


def _scale(frame: int) -> float:
    return 1e4 if frame == FRAME_LOCAL_NED else 1e7


def raw_from_message(msg) -> RawItem:
    """A MISSION_ITEM_INT or MISSION_ITEM as the model's raw item (positions in degrees or metres)."""
    if msg.get_type() == "MISSION_ITEM_INT":
        s = _scale(msg.frame)
        x, y = msg.x / s, msg.y / s
    else:
        x, y = float(msg.x), float(msg.y)
    return RawItem(msg.command, msg.frame, msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z,
                   msg.autocontinue, xy_float32=msg.get_type() != "MISSION_ITEM_INT")  # legacy: float32 x, y


def _int32(x: float) -> int:
    """A scaled position for MISSION_ITEM_INT's int32 x, y: 0 if not finite, else saturated (an
    item may carry what its command ignores, as it was uploaded, and must still go out)."""
    if not math.isfinite(x):
        return 0
    return max(-2**31, min(2**31 - 1, int(round(x))))


def _real32(x: float) -> float:
    return x if not math.isfinite(x) or abs(x) <= 3.4028234663852886e38 else math.copysign(3.4028234663852886e38, x)


def item_message(raw: RawItem, seq: int, current: int, target: tuple[int, int], mission_type: int):
    s = _scale(raw.frame)
    return M.MAVLink_mission_item_int_message(target[0], target[1], seq, raw.frame, raw.command, current,
                                              raw.autocontinue & 0xFF, _real32(raw.p1), _real32(raw.p2),
                                              _real32(raw.p3), _real32(raw.p4), _int32(raw.x * s), _int32(raw.y * s),
                                              _real32(raw.z), mission_type)


@dataclass
class Upload:
    peer: tuple[int, int]
    channel: Channel
    count: int
    mission_type: int
    items: list
    asked_s: float
    retries: int = 0
    strikes: int = 0  # items that came out of order
    raws: list = field(default_factory=list)  # the items as they came, for the download


class MissionService:
    def __init__(self, vehicle, store=None) -> None:
        self.v = vehicle
        self.fw = vehicle.fw
        self._uploaded: tuple[int, tuple[RawItem, ...]] | None = None  # (mission_id, items as uploaded)
        self.store = store
        self.upload: Upload | None = None
        self._last_current: tuple | None = None  # MISSION_CURRENT's fields as last broadcast
        self.refused = 0

    def handlers(self) -> dict:
        return {
            "MISSION_COUNT": self._on_count,
            "MISSION_ITEM_INT": self._on_item,
            "MISSION_ITEM": self._on_item,
            "MISSION_REQUEST_LIST": self._on_request_list,
            "MISSION_REQUEST_INT": self._on_request,
            "MISSION_REQUEST": self._on_request,
            "MISSION_CLEAR_ALL": self._on_clear_all,
            "MISSION_SET_CURRENT": self._on_set_current,
            "MISSION_ACK": lambda ch, m, t: None,  # the end of a download: nothing owed
        }

    @property
    def mission(self) -> Mission:
        ex = self.fw.mission_executor
        return ex.mission if ex is not None else Mission()

    def ack(self, ch: Channel, peer: tuple[int, int], result: int, mission_type: int) -> None:
        if result != M.MAV_MISSION_ACCEPTED:
            self.refused += 1  # every refusal is answered with a MISSION_ACK, and counted here
        msg = M.MAVLink_mission_ack_message(peer[0], peer[1], result, mission_type)
        self.v.send(ch, msg, struct.pack("<I", self.mission.mission_id if mission_type == MISSION else 0))

    def current_fields(self) -> tuple[int, int, int, int, int]:
        """MISSION_CURRENT's seq, total, mission_state, mission_mode and mission_id, as they are now
        (cheap: compared every tick, the message built only when they change or at 1 Hz)."""
        ex = self.fw.mission_executor
        if ex is None:
            return 0, 0, M.MISSION_STATE_NO_MISSION, 0, self.mission.mission_id
        total = len(ex.mission.items)
        auto = self.fw.mode.name == "AUTO"
        if ex.finished:
            state = M.MISSION_STATE_COMPLETE
        elif auto:
            state = M.MISSION_STATE_ACTIVE
        else:
            state = M.MISSION_STATE_PAUSED if ex.started_s else M.MISSION_STATE_NOT_STARTED
        return min(ex.index, max(0, total - 1)), total, state, 1 if auto else 2, ex.mission.mission_id

    def current_message(self, fields: tuple | None = None) -> tuple:
        """MISSION_CURRENT and its mission_id, fence_id, rally_points_id extension."""
        seq, total, state, mode, mission_id = self.current_fields() if fields is None else fields
        return M.MAVLink_mission_current_message(seq, total, state, mode), struct.pack("<III", mission_id, 0, 0)

    def broadcast_current(self, fields: tuple | None = None) -> None:
        self._last_current = self.current_fields() if fields is None else fields
        self.v.broadcast(*self.current_message(self._last_current))

    # ---- upload -----------------------------------------------------------------------------
    def _request(self, up: Upload) -> None:
        seq = len(up.items)
        self.v.send(up.channel, M.MAVLink_mission_request_int_message(up.peer[0], up.peer[1], seq, up.mission_type))
        up.asked_s = self.v.now_s

    def _abort(self, up: Upload, result: int, why: str) -> None:
        self.upload = None
        self.ack(up.channel, up.peer, result, up.mission_type)
        self.v.statustext("warning", f"Mission upload refused: {why}; the previous mission is kept")

    def _on_count(self, ch: Channel, msg, now_s: float) -> None:
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.mission_type != MISSION:
            self.ack(ch, peer, M.MAV_MISSION_UNSUPPORTED, msg.mission_type)
            return
        up = self.upload
        if up is not None and up.peer != peer and not up.channel.closed:
            self.ack(ch, peer, M.MAV_MISSION_DENIED, msg.mission_type)
            self.v.statustext("warning", f"Mission upload from {peer[0]} refused: another one is in progress")
            return
        if msg.count == 0:
            self.upload = None
            self._commit(ch, peer, [], now_s)
            return
        if msg.count > MAX_ITEMS:
            self.ack(ch, peer, M.MAV_MISSION_NO_SPACE, msg.mission_type)
            self.v.statustext("warning", f"Mission of {msg.count} items refused: at most {MAX_ITEMS}")
            return
        self.upload = Upload(peer, ch, msg.count, msg.mission_type, [], now_s)
        self._request(self.upload)

    def _on_item(self, ch: Channel, msg, now_s: float) -> None:
        up = self.upload
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if up is None or up.peer != peer or msg.mission_type != up.mission_type:
            return  # not part of an upload we are running (a late duplicate)
        expected = len(up.items)
        if msg.seq < expected:
            # an item we already have: a slow client answering a request we repeated. MAVProxy
            # and MAVSDK answer every request, so a strike and a new request here would double
            # every later request and refuse the upload a few items on; the request for
            # `expected` is out already (and repeated on its time-out).
            return
        if msg.seq != expected:
            up.strikes += 1
            if up.strikes > MAX_RETRIES:
                self._abort(up, M.MAV_MISSION_INVALID_SEQUENCE, f"seq {msg.seq} sent when seq {expected} was asked "
                                                                 "for")
            else:
                self._request(up)
            return
        raw = raw_from_message(msg)
        try:
            item = from_item(raw, float32=True)  # params were float32 on the wire
        except ItemError as e:
            self._abort(up, e.result, f"item {item_number(msg.seq)}: {e}")
            return
        far = reach_problem(item, self.v.frame)  # planned about another home: thousands of km away
        if far:
            self._abort(up, M.MAV_MISSION_INVALID_PARAM5_X, f"item {item_number(msg.seq)}: waypoint {far}")
            return
        up.items.append(item)
        up.raws.append(raw)
        up.retries = 0
        if len(up.items) == up.count:
            self.upload = None
            self._commit(ch, peer, up.items, now_s, up.raws)
        else:
            self._request(up)

    def _commit(self, ch: Channel, peer: tuple[int, int], items: list, now_s: float, raws: list | None = None,
                mission_type: int = MISSION) -> None:
        """Load `items` as the mission and ACK with `mission_type` (the request's: a clear of
        MAV_MISSION_TYPE_ALL is ACKed as ALL)."""
        mission = Mission(tuple(items))
        self.fw.load_mission(mission, now_s)
        self._uploaded = (mission.mission_id, tuple(raws)) if raws else None
        self.ack(ch, peer, M.MAV_MISSION_ACCEPTED, mission_type)
        if self.store is not None and not self.store.save(mission):
            self.v.statustext("error", f"Mission not stored: {self.store.error}")
        self.broadcast_current()

    def transmit(self, now_s: float) -> None:
        """Re-ask for an item that did not come; send MISSION_ITEM_REACHED and MISSION_CURRENT."""
        up = self.upload
        if up is not None and now_s - up.asked_s >= ITEM_TIMEOUT_S - 1e-9:
            if up.channel.closed or up.retries >= MAX_RETRIES:
                self.upload = None
                self.v.statustext("warning", f"Mission upload timed out at item {item_number(len(up.items))} of {up.count}; "
                                             "the previous mission is kept")
                if not up.channel.closed:
                    self.ack(up.channel, up.peer, M.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)
                else:
                    self.refused += 1  # nobody left to ACK
            else:
                up.retries += 1
                self._request(up)
        ex = self.fw.mission_executor
        if ex is not None:
            while ex.reached:
                self.v.broadcast(M.MAVLink_mission_item_reached_message(ex.reached.pop(0)))
        fields = self.current_fields()
        if fields != self._last_current:
            self.broadcast_current(fields)

    # ---- download and the rest ----------------------------------------------------------------
    def _on_request_list(self, ch: Channel, msg, now_s: float) -> None:
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        count = len(self.mission.items) if msg.mission_type == MISSION else 0
        ident = self.mission.mission_id if msg.mission_type == MISSION else 0
        reply = M.MAVLink_mission_count_message(peer[0], peer[1], count, msg.mission_type)
        self.v.send(ch, reply, struct.pack("<I", ident))

    def _on_request(self, ch: Channel, msg, now_s: float) -> None:
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.upload is not None and self.upload.peer == peer:
            return  # during our own upload a request means nothing
        items = self.download_items() if msg.mission_type == MISSION else []
        if not 0 <= msg.seq < len(items):
            self.ack(ch, peer, M.MAV_MISSION_INVALID_SEQUENCE, msg.mission_type)
            return
        current = 1 if self.fw.mission_executor is not None and self.fw.mission_executor.index == msg.seq else 0
        self.v.send(ch, item_message(items[msg.seq], msg.seq, current, peer, msg.mission_type))

    def download_items(self) -> list[RawItem] | tuple[RawItem, ...]:
        """The mission's items as a client downloads them: as they were uploaded, if the mission is
        the one uploaded (a waypoint's unused yaw 0 stays 0, a frame stays the frame it came in),
        else in the model's own form (a mission from a file or YAML)."""
        up = self._uploaded
        if up is not None and up[0] == self.mission.mission_id and len(up[1]) == len(self.mission.items):
            return up[1]
        return mission_items(self.mission)

    def _on_clear_all(self, ch: Channel, msg, now_s: float) -> None:
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.mission_type not in (MISSION, M.MAV_MISSION_TYPE_ALL):
            self.ack(ch, peer, M.MAV_MISSION_UNSUPPORTED, msg.mission_type)
            return
        self.upload = None
        self._commit(ch, peer, [], now_s, mission_type=msg.mission_type)

    def set_current(self, seq: int) -> str | None:
        why = self.fw.set_mission_current(seq, self.v.now_s)
        if why is None:
            self._last_current = None  # MISSION_CURRENT goes out at once, even if nothing changed
        return why

    def _on_set_current(self, ch: Channel, msg, now_s: float) -> None:
        why = self.set_current(msg.seq)
        if why:
            self.refused += 1
            self.v.statustext("warning", f"MISSION_SET_CURRENT seq {msg.seq} refused: {why}")
            self._last_current = None  # the answer: MISSION_CURRENT, the current item unchanged
        self.transmit(now_s)
