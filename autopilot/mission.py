"""The firmware's mission model and its executor.

One internal model; YAML missions, MAVLink mission items and QGroundControl `.plan` / MAVProxy
WPL files all convert to and from it (bridge/files/mission.py), one item for one MAVLink item:

    HeadingLeg   MAV_CMD_CONDITION_YAW: turn to a heading and hold it for hold_s from the start of
                 the item, or (hold_s None) until settled within MIS_SETTLE_DEG for MIS_SETTLE_S
    Waypoint     MAV_CMD_NAV_WAYPOINT: line-of-sight guidance along the line from the previous
                 waypoint (speed changes between them do not count; after a hold or a heading
                 leg, and for the first, from where the vehicle is), until abeam of the waypoint
                 (fly-over), or at the wheel-over point for the next line (wheel-over;
                 autopilot/guidance.py); its acceptance radius judges how close it came
    SpeedChange  MAV_CMD_DO_CHANGE_SPEED: the cruise speed from now on (None: no change, MAVLink's −1)
    Hold         MAV_CMD_NAV_LOITER_TIME or MAV_CMD_NAV_DELAY: hold the heading it had, hold_s seconds

The executor runs the mission from its current item; leaving AUTO pauses the item's clock and
returning resumes it. At the end the vehicle holds its last heading and says so.

Items are numbered for people from 1, as QGroundControl numbers them for a vehicle without a home
item (`item_number`): the report, the plots, campaign columns (`leg3.`, `wp3.`: the leg or
waypoint that is item 3) and STATUSTEXT say "item 3" for the third; MAVLink's messages carry the
0-based seq (MISSION_CURRENT, MISSION_ITEM_REACHED seq 2), which is the index here.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Union

from autopilot.geo import LocalFrame, wrap_pi
from autopilot.guidance import LosState, los_heading, reached, wheel_over_m
from autopilot.params import WAYPOINT_TURNS as TURNS

if TYPE_CHECKING:
    from autopilot.estimator import Estimate
    from autopilot.firmware import Firmware


def item_number(index: int) -> int:
    """The number people see for the item at this index (MAVLink's seq): counted from 1."""
    return index + 1


@dataclass(frozen=True)
class HeadingLeg:
    heading_deg: float  # [0, 360), clockwise from north
    hold_s: float | None = None  # None: until settled
    rate_dps: float = 0.0  # turn-rate cap for this turn (0: the controller's)
    direction: int = 0  # 0 the shorter way, 1 clockwise, −1 counter-clockwise

    @property
    def heading_rad(self) -> float:
        return wrap_pi(math.radians(self.heading_deg))


@dataclass(frozen=True)
class Waypoint:
    """Latitude/longitude, or north/east metres about home: the item keeps the frame it came in."""

    lat_deg: float | None = None
    lon_deg: float | None = None
    north_m: float | None = None
    east_m: float | None = None
    radius_m: float | None = None  # acceptance radius (None: GUID_WP_RADIUS)
    depth_m: float = 0.0  # carried for the ground station; the vehicle runs at constant depth
    altitude_frame: str = "relative"  # global positions: altitude relative to home, or "amsl"
    turn: str | None = None  # "fly_over" or "wheel_over" (None: GUID_WP_TURN)

    @property
    def local(self) -> bool:
        return self.north_m is not None

    def position(self, frame: LocalFrame) -> tuple[float, float]:
        if self.local:
            return self.north_m, self.east_m
        return frame.to_local(self.lat_deg, self.lon_deg)


@dataclass(frozen=True)
class SpeedChange:
    speed_mps: float | None  # None: no change (MAV_CMD_DO_CHANGE_SPEED's speed −1)


@dataclass(frozen=True)
class Hold:
    hold_s: float
    command: str = "loiter_time"  # or "delay": which MAVLink command it came as


MissionItem = Union[HeadingLeg, Waypoint, SpeedChange, Hold]


@dataclass(frozen=True)
class Mission:
    items: tuple[MissionItem, ...] = ()
    name: str = ""

    @property
    def mission_id(self) -> int:
        """A 32-bit id of the items (MAVLink's opaque_id): different missions, different ids; 0 is none."""
        if not self.items:
            return 0
        return zlib.crc32(repr(self.items).encode()) or 1


@dataclass
class _Progress:
    """What the executor knows about the item in progress."""

    started_s: float | None = None
    paused_elapsed_s: float | None = None
    settled_since_s: float | None = None
    hold_heading_rad: float | None = None
    announced_turn: bool = False


class MissionExecutor:
    def __init__(self, mission: Mission, frame: LocalFrame) -> None:
        self.mission = mission
        self.frame = frame
        self.index = 0
        self.finished = not mission.items
        self.last_heading_rad: float | None = None
        self.reached: list[int] = []  # item indices reached since last drained (MISSION_ITEM_REACHED)
        self.paths: dict[int, LosState] = {}  # per waypoint item: its guidance state
        self.started_s: dict[int, float] = {}
        self.reached_s: dict[int, float] = {}
        # per waypoint item: the acceptance radius it was judged by and its turn (fly_over, wheel_over)
        self.acceptance: dict[int, tuple[float, str]] = {}
        self.los: LosState | None = None
        self._p = _Progress()
        self._said_done = False

    # ---- control from the firmware ----------------------------------------------------------
    def set_current(self, index: int) -> None:
        self.index = max(0, index)
        self.finished = self.index >= len(self.mission.items)
        self._p = _Progress()
        self.los = None
        self._said_done = False

    def pause(self, now_s: float) -> None:
        p = self._p
        if p.started_s is not None and p.paused_elapsed_s is None:
            p.paused_elapsed_s = now_s - p.started_s

    def resume(self, now_s: float) -> None:
        p = self._p
        if p.paused_elapsed_s is not None:
            p.started_s = now_s - p.paused_elapsed_s
            p.paused_elapsed_s = None

    # ---- running ----------------------------------------------------------------------------
    def _advance(self, now_s: float, fw: Firmware) -> None:
        self.reached.append(self.index)
        self.reached_s[self.index] = now_s
        item = self.mission.items[self.index]
        fw.event(now_s, "info", f"Reached item {item_number(self.index)} ({type(item).__name__})")
        self.index += 1
        self._p = _Progress()
        self.finished = self.index >= len(self.mission.items)

    def _neighbour_waypoint(self, step: int) -> Waypoint | None:
        """The waypoint before (step −1) or after (+1) the current item, looking past speed
        changes (they do not move the vehicle); None if a hold, a heading leg or either end of the
        mission comes first (the vehicle will not be, or was not, on that line)."""
        i = self.index + step
        items = self.mission.items
        while 0 <= i < len(items) and isinstance(items[i], SpeedChange):
            i += step
        return items[i] if 0 <= i < len(items) and isinstance(items[i], Waypoint) else None

    def _path_start(self, est: Estimate) -> tuple[float, float]:
        prev = self._neighbour_waypoint(-1)
        return prev.position(self.frame) if prev is not None else (est.north_m, est.east_m)

    def step(self, fw: Firmware, est: Estimate, now_s: float) -> float:
        """The heading to steer now, advancing through items that are done."""
        p = fw.params
        for _ in range(len(self.mission.items) + 1):
            if self.finished:
                break
            item = self.mission.items[self.index]
            pr = self._p
            if pr.started_s is None:
                pr.started_s = now_s
                self.started_s.setdefault(self.index, now_s)
            elapsed = now_s - pr.started_s
            if isinstance(item, HeadingLeg):
                if not pr.announced_turn:
                    pr.announced_turn = True
                    fw.command_turn(item.direction, math.radians(item.rate_dps) if item.rate_dps else None,
                                    item.heading_rad)
                self.last_heading_rad = item.heading_rad
                if item.hold_s is not None:
                    if elapsed < item.hold_s - 1e-9:
                        return item.heading_rad
                else:
                    near = abs(wrap_pi(est.psi - item.heading_rad)) <= math.radians(p["MIS_SETTLE_DEG"])
                    if not near:
                        pr.settled_since_s = None
                    elif pr.settled_since_s is None:
                        pr.settled_since_s = now_s
                    settled = near and now_s - pr.settled_since_s >= p["MIS_SETTLE_S"] - 1e-9
                    if not settled and elapsed < p["MIS_SETTLE_MAX"] - 1e-9:
                        return item.heading_rad
                    if not settled:
                        fw.event(now_s, "warning", f"Item {item_number(self.index)}: not settled in "
                                                   f"{p['MIS_SETTLE_MAX']:g} s, "
                                                   "going on")
            elif isinstance(item, Waypoint):
                turn_rate = math.radians(p["GUID_TURN_RATE"]) * min(1.0, fw.speed_ratio)
                if self.los is None or self.paths.get(self.index) is not self.los:
                    self.los = LosState(self._path_start(est), item.position(self.frame))
                    self.paths[self.index] = self.los
                    fw.command_turn(0, turn_rate)
                sp = los_heading(self.los, est.north_m, est.east_m, est.u, est.v, fw.dt, p["GUID_LOOKAHEAD"],
                                 bool(p["GUID_CRAB"]), p["GUID_CRAB_TAU"], p["GUID_KI"])
                turn = item.turn or TURNS[int(p["GUID_WP_TURN"])]
                radius = item.radius_m if item.radius_m else p["GUID_WP_RADIUS"]
                wo = None  # fly-over: switch abeam of the waypoint
                if turn == "wheel_over":
                    nxt = self._neighbour_waypoint(+1)
                    wo = wheel_over_m(self.los, nxt.position(self.frame) if nxt is not None else None,
                                      math.hypot(est.u, est.v), turn_rate)
                    # an explicit radius is never overridden: the turn starts no farther out than it;
                    # the default one widens to the wheel-over distance (the point the turn starts at)
                    wo = min(wo, item.radius_m) if item.radius_m else wo
                    radius = max(radius, wo)
                self.acceptance[self.index] = (radius, turn)
                if not reached(self.los, wo):
                    self.last_heading_rad = sp
                    return sp
                if self.los.distance_m > radius + 1e-9:
                    fw.event(now_s, "warning", f"Item {item_number(self.index)}: passed {self.los.distance_m:.1f} m "
                                               f"from the waypoint, outside its {radius:.3g} m radius")
            elif isinstance(item, SpeedChange) and item.speed_mps is not None:
                why = fw.set_speed(item.speed_mps, now_s)
                if why:
                    fw.event(now_s, "warning", f"Item {item_number(self.index)}: {why}")
            elif isinstance(item, Hold):
                if pr.hold_heading_rad is None:
                    pr.hold_heading_rad = est.psi if self.last_heading_rad is None else self.last_heading_rad
                self.last_heading_rad = pr.hold_heading_rad
                if elapsed < item.hold_s - 1e-9:
                    return pr.hold_heading_rad
            self._advance(now_s, fw)
        if self.last_heading_rad is None:
            self.last_heading_rad = est.psi
        if self.finished and not self._said_done:
            self._said_done = True
            fw.event(now_s, "info", f"Mission complete: holding heading {round(math.degrees(self.last_heading_rad), 1) % 360:.1f}°")
        return self.last_heading_rad


__all__ = ["HeadingLeg", "Hold", "Mission", "MissionExecutor", "MissionItem", "SpeedChange", "Waypoint", "item_number"]
