"""The MAVLink mission protocol (MAVLink developer guide, "Mission Protocol").

Upload:   MISSION_COUNT → MISSION_REQUEST_INT for each item in order → the final MISSION_ACK.
          Items may come as MISSION_ITEM_INT or legacy MISSION_ITEM. Each is checked as it arrives
          (bridge/missionfile.from_item); the first bad one ends the transfer with its
          MAV_MISSION_RESULT and a STATUSTEXT naming it. The new mission replaces the old one as a
          whole only when the last item has arrived: an interrupted or refused upload leaves the
          old mission as it was. A request not answered within ITEM_TIMEOUT_S (simulated) is sent
          again, MAX_RETRIES times, then the upload is cancelled.
Download: MISSION_REQUEST_LIST → MISSION_COUNT → an item for each MISSION_REQUEST_INT (a legacy
          MISSION_REQUEST is answered as if it were one). Nobody waits for the ground station's
          final ACK (MAVProxy never sends it).
Also:     MISSION_CLEAR_ALL, MISSION_SET_CURRENT and MAV_CMD_DO_SET_MISSION_CURRENT, MISSION_CURRENT
          at 1 Hz and on every change, and MISSION_ITEM_REACHED.

Every reply copies the request's mission_type; fences and rally points are not offered (a
request for them gets a count of 0 or MAV_MISSION_UNSUPPORTED). The mission's id — `opaque_id` in
MISSION_COUNT and MISSION_ACK, `mission_id` in MISSION_CURRENT — is appended to those messages as
the MAVLink 2 extension fields that pymavlink 2.4.50 does not know yet; receivers with older
definitions ignore them.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from autopilot.mission import Mission
from bridge.mavlink.dialect import mavlink as M
from bridge.mavlink.links import Channel
from bridge.missionfile import FRAME_LOCAL_NED, ItemError, RawItem, from_item, mission_items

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
                   msg.autocontinue)


def item_message(raw: RawItem, seq: int, current: int, target: tuple[int, int], mission_type: int):
    s = _scale(raw.frame)
    x = int(round(raw.x * s)) if math.isfinite(raw.x) else 0
    y = int(round(raw.y * s)) if math.isfinite(raw.y) else 0
    return M.MAVLink_mission_item_int_message(target[0], target[1], seq, raw.frame, raw.command, current,
                                              raw.autocontinue, raw.p1, raw.p2, raw.p3, raw.p4, x, y, raw.z,
                                              mission_type)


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


class MissionService:
    def __init__(self, vehicle, store=None) -> None:
        self.v = vehicle
        self.fw = vehicle.fw
        self.store = store
        self.upload: Upload | None = None
        self._last_index: int | None = None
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
        msg = M.MAVLink_mission_ack_message(peer[0], peer[1], result, mission_type)
        self.v.send(ch, msg, struct.pack("<I", self.mission.mission_id if mission_type == MISSION else 0))

    def current_message(self) -> tuple:
        """MISSION_CURRENT and its mission_id, fence_id, rally_points_id extension."""
        ex = self.fw.mission_executor
        if ex is None:
            msg = M.MAVLink_mission_current_message(0, 0, M.MISSION_STATE_NO_MISSION, 0)
        else:
            total = len(ex.mission.items)
            if ex.finished:
                state = M.MISSION_STATE_COMPLETE
            elif self.fw.mode.name == "AUTO":
                state = M.MISSION_STATE_ACTIVE
            else:
                state = M.MISSION_STATE_PAUSED if ex.started_s else M.MISSION_STATE_NOT_STARTED
            in_mission = 1 if self.fw.mode.name == "AUTO" else 2
            msg = M.MAVLink_mission_current_message(min(ex.index, max(0, total - 1)), total, state, in_mission)
        return msg, struct.pack("<III", self.mission.mission_id, 0, 0)

    def broadcast_current(self) -> None:
        self.v.broadcast(*self.current_message())

    # ---- upload -----------------------------------------------------------------------------
    def _request(self, up: Upload) -> None:
        seq = len(up.items)
        self.v.send(up.channel, M.MAVLink_mission_request_int_message(up.peer[0], up.peer[1], seq, up.mission_type))
        up.asked_s = self.v.now_s

    def _abort(self, up: Upload, result: int, why: str) -> None:
        self.refused += 1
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
        if msg.seq != expected:
            up.strikes += 1
            if up.strikes > MAX_RETRIES:
                self._abort(up, M.MAV_MISSION_INVALID_SEQUENCE, f"item {msg.seq} sent when {expected} was asked for")
            else:
                self._request(up)
            return
        try:
            item = from_item(raw_from_message(msg))
        except ItemError as e:
            self._abort(up, e.result, f"item {msg.seq}: {e}")
            return
        up.items.append(item)
        up.retries = 0
        if len(up.items) == up.count:
            self.upload = None
            self._commit(ch, peer, up.items, now_s)
        else:
            self._request(up)

    def _commit(self, ch: Channel, peer: tuple[int, int], items: list, now_s: float) -> None:
        mission = Mission(tuple(items))
        self.fw.load_mission(mission, now_s)
        self.ack(ch, peer, M.MAV_MISSION_ACCEPTED, MISSION)
        if self.store is not None and not self.store.save(mission):
            self.v.statustext("error", f"Mission not stored: {self.store.error}")
        self.broadcast_current()

    def transmit(self, now_s: float) -> None:
        """Re-ask for an item that did not come; send MISSION_ITEM_REACHED and MISSION_CURRENT."""
        up = self.upload
        if up is not None and now_s - up.asked_s >= ITEM_TIMEOUT_S - 1e-9:
            if up.channel.closed or up.retries >= MAX_RETRIES:
                self.refused += 1
                self.upload = None
                self.v.statustext("warning", f"Mission upload timed out at item {len(up.items)} of {up.count}; "
                                             "the previous mission is kept")
                if not up.channel.closed:
                    self.ack(up.channel, up.peer, M.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)
            else:
                up.retries += 1
                self._request(up)
        ex = self.fw.mission_executor
        if ex is not None:
            while ex.reached:
                self.v.broadcast(M.MAVLink_mission_item_reached_message(ex.reached.pop(0)))
        index = None if ex is None else ex.index
        if index != self._last_index:
            self._last_index = index
            self.broadcast_current()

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
        items = mission_items(self.mission) if msg.mission_type == MISSION else []
        if not 0 <= msg.seq < len(items):
            self.ack(ch, peer, M.MAV_MISSION_INVALID_SEQUENCE, msg.mission_type)
            return
        current = 1 if self.fw.mission_executor is not None and self.fw.mission_executor.index == msg.seq else 0
        self.v.send(ch, item_message(items[msg.seq], msg.seq, current, peer, msg.mission_type))

    def _on_clear_all(self, ch: Channel, msg, now_s: float) -> None:
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.mission_type not in (MISSION, M.MAV_MISSION_TYPE_ALL):
            self.ack(ch, peer, M.MAV_MISSION_UNSUPPORTED, msg.mission_type)
            return
        self.upload = None
        self._commit(ch, peer, [], now_s)

    def set_current(self, seq: int) -> str | None:
        why = self.fw.set_mission_current(seq, self.v.now_s)
        if why is None:
            self._last_index = None  # MISSION_CURRENT goes out at once
        return why

    def _on_set_current(self, ch: Channel, msg, now_s: float) -> None:
        why = self.set_current(msg.seq)
        if why:
            self.v.statustext("warning", f"MISSION_SET_CURRENT {msg.seq} refused: {why}")
        self.transmit(now_s)
