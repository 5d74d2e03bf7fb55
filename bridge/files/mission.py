"""Missions in every format: YAML, MAVLink mission items, QGroundControl `.plan`, QGC WPL 110.

Everything goes through the firmware's one model (autopilot/mission.py), one item per MAVLink
mission item:

    heading   ⇄  MAV_CMD_CONDITION_YAW (115): p1 heading [deg], p2 turn-rate cap [deg/s, 0 = the
                 vehicle's], p3 direction (−1 ccw, 0 shorter, 1 cw), p4 0 (absolute), and the hold
                 time [s] in param 7 (z), which MAVLink leaves empty for this command; 0 means
                 "until settled"
    waypoint  ⇄  MAV_CMD_NAV_WAYPOINT (16): p2 acceptance radius [m] (0 = GUID_WP_RADIUS), p3 the
                 pass radius: 0, MAVLink's "pass through", is the vehicle's GUID_WP_TURN (fly-over
                 unless set), any other value ("pass by") a wheel-over turn (its size is not used:
                 the turn's geometry sets it; written as 1), so a waypoint's explicit fly_over is
                 written as 0 and read back as GUID_WP_TURN's; in a
                 global frame (latitude/longitude, z = −depth) or MAV_FRAME_LOCAL_NED (north/east
                 metres about home, and z = −depth as well: see "Depth" below; read from any file,
                 but written to .plan and WPL files as latitude/longitude, which every ground
                 station reads right: see `geodetic`)
    speed     ⇄  MAV_CMD_DO_CHANGE_SPEED (178): p2 speed [m/s], or −1 for no change (common.xml;
                 the model's speed None)
    hold      ⇄  MAV_CMD_NAV_LOITER_TIME (19) or MAV_CMD_NAV_DELAY (93): p1 time [s]

Depth: z is −depth (metres, up positive) in every frame, MAV_FRAME_LOCAL_NED included, although
that frame's own z axis points down (common.xml: z down would make depth = +z). auvemu has always
read and written frame-1 z that way — the vehicle's mission store (MissionStore), missions it sent
in downloads and files converted before north/east waypoints were written as latitude/longitude all
hold it — so reading +z as depth now would put every stored frame-1 waypoint above the surface
instead of below it, with nothing in the file to tell which it meant. A client that uploads or
writes frame-1 waypoints must give z = −depth (a waypoint 3 m down: z = −3).

`from_item` validates an item as the mission protocol must: an unknown command is
MAV_MISSION_UNSUPPORTED, a frame it cannot use MAV_MISSION_UNSUPPORTED_FRAME, a bad value the
matching MAV_MISSION_INVALID_PARAMn — each with a one-line reason. YAML files are checked by
bridge/files/config.py with the same rules, and name the file, the key path, the value and what is
allowed.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from autopilot.geo import LocalFrame
from autopilot.mission import HeadingLeg, Hold, Mission, MissionItem, SpeedChange, Waypoint
from bridge.files.text import TextFileError, one_line, read_utf8, show
from bridge.files.yamlio import StrictDumper

# MAVLink numbers (common.xml), so that this module needs no dialect import
CMD_NAV_WAYPOINT, CMD_NAV_LOITER_TIME, CMD_NAV_DELAY, CMD_CONDITION_YAW, CMD_DO_CHANGE_SPEED = 16, 19, 93, 115, 178
FRAME_GLOBAL, FRAME_LOCAL_NED, FRAME_MISSION, FRAME_GLOBAL_RELATIVE_ALT = 0, 1, 2, 3
FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT = 5, 6
GLOBAL_FRAMES = {FRAME_GLOBAL: FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT: FRAME_GLOBAL_RELATIVE_ALT,
                 FRAME_GLOBAL_INT: FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT_INT: FRAME_GLOBAL_RELATIVE_ALT}
COMMAND_FRAMES = (FRAME_MISSION, FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_INT,
                  FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_LOCAL_NED)
MISSION_UNSUPPORTED_FRAME, MISSION_UNSUPPORTED, MISSION_INVALID_PARAM1 = 2, 3, 6  # MAV_MISSION_RESULT
SPEED_RANGE = (0.0, 3.0)  # m/s, SPD_CRUISE's range
NO_CHANGE = -1.0  # MAV_CMD_DO_CHANGE_SPEED's speed for "no change"
PASS_BY = 1.0  # MAV_CMD_NAV_WAYPOINT's pass radius written for a wheel-over waypoint (any non-zero one reads as it)
# A local waypoint's north and east: MISSION_ITEM_INT carries them as metres × 1e4 in an int32
# (±214.7 km), so a mission must stay within that to be downloaded as it was uploaded.
LOCAL_MAX_M = 200_000.0


def reach_problem(item: MissionItem, frame: LocalFrame) -> str | None:
    """Why a latitude/longitude waypoint is out of reach of this home (more than LOCAL_MAX_M
    away, as no north/east one may be), or None: a mission planned about another home."""
    if not isinstance(item, Waypoint) or item.local:
        return None
    far = math.hypot(*frame.to_local(item.lat_deg, item.lon_deg))
    if far <= LOCAL_MAX_M:
        return None
    return (f"{item.lat_deg:g}, {item.lon_deg:g} is {far / 1000:,.0f} km from home "
            f"{frame.home_lat_deg:g}, {frame.home_lon_deg:g}; expected within {LOCAL_MAX_M / 1000:g} km")


def first_out_of_reach(mission: Mission, frame: LocalFrame) -> tuple[int, str] | None:
    """The index of the mission's first waypoint out of reach of this home, and why; or None."""
    for i, item in enumerate(mission.items):
        why = reach_problem(item, frame)
        if why:
            return i, why
    return None
COMMAND_NAMES = {CMD_NAV_WAYPOINT: "NAV_WAYPOINT", CMD_NAV_LOITER_TIME: "NAV_LOITER_TIME", CMD_NAV_DELAY: "NAV_DELAY",
                 CMD_CONDITION_YAW: "CONDITION_YAW", CMD_DO_CHANGE_SPEED: "DO_CHANGE_SPEED"}


class MissionFileError(ValueError):
    pass


@dataclass(frozen=True)
class RawItem:
    """A mission item's content, as MISSION_ITEM carries it: x, y are degrees in global frames and
    metres in local ones (the MAVLink bridge scales them to MISSION_ITEM_INT's integers)."""

    command: int
    frame: int
    p1: float = 0.0
    p2: float = 0.0
    p3: float = 0.0
    p4: float = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    autocontinue: int = 1
    # x, y came as float32 (legacy MISSION_ITEM), not as MISSION_ITEM_INT's exact integers
    xy_float32: bool = field(default=False, compare=False)


class ItemError(ValueError):
    """An item the vehicle refuses: `result` is the MAV_MISSION_RESULT to answer with."""

    def __init__(self, result: int, why: str) -> None:
        super().__init__(why)
        self.result = result


def _invalid(n: int, why: str) -> ItemError:
    return ItemError(MISSION_INVALID_PARAM1 + n - 1, why)


def _altitude(wp: Waypoint) -> float:
    """MAVLink's altitude for a depth (0.0, not −0.0, at the surface)."""
    return -wp.depth_m if wp.depth_m else 0.0


def to_item(item: MissionItem) -> RawItem:
    if isinstance(item, HeadingLeg):
        return RawItem(CMD_CONDITION_YAW, FRAME_MISSION, item.heading_deg, item.rate_dps,
                       float(item.direction), 0.0, 0.0, 0.0, 0.0 if item.hold_s is None else item.hold_s)
    if isinstance(item, Waypoint):
        radius = 0.0 if item.radius_m is None else item.radius_m
        pass_radius = PASS_BY if item.turn == "wheel_over" else 0.0
        if item.local:
            return RawItem(CMD_NAV_WAYPOINT, FRAME_LOCAL_NED, 0.0, radius, pass_radius, math.nan, item.north_m,
                           item.east_m, _altitude(item))
        frame = FRAME_GLOBAL if item.altitude_frame == "amsl" else FRAME_GLOBAL_RELATIVE_ALT
        return RawItem(CMD_NAV_WAYPOINT, frame, 0.0, radius, pass_radius, math.nan, item.lat_deg, item.lon_deg,
                       _altitude(item))
    if isinstance(item, SpeedChange):
        speed = NO_CHANGE if item.speed_mps is None else item.speed_mps
        return RawItem(CMD_DO_CHANGE_SPEED, FRAME_MISSION, 1.0, speed, -1.0, 0.0)
    if isinstance(item, Hold):
        if item.command == "delay":
            return RawItem(CMD_NAV_DELAY, FRAME_MISSION, item.hold_s, -1.0, -1.0, -1.0)
        return RawItem(CMD_NAV_LOITER_TIME, FRAME_MISSION, item.hold_s, 0.0, 0.0, 0.0)
    raise TypeError(f"not a mission item: {item!r}")


def shortest_float32(x: float) -> float:
    """A float32 value as the shortest decimal that is the same float32 (1.7999999523162842, the
    float32 nearest 1.8, as 1.8): what a ground station meant when it sent it. Other values (not
    finite, or not a float32) are returned as they are."""
    if not math.isfinite(x) or abs(x) > 3.4028234663852886e38 or float(np.float32(x)) != x:
        return x
    return float(np.format_float_scientific(np.float32(x), unique=True))


def from_item(raw: RawItem, *, float32: bool = False) -> MissionItem:
    """The model's item for a MAVLink one, or ItemError with the result code and why.

    float32: the item came over MAVLink, whose param1..4 and z are float32 — each is read as the
    shortest decimal that is the same float32 (DO_CHANGE_SPEED 1.8, not 1.7999999523162842).
    MISSION_ITEM_INT's x and y are integers (degrees × 1e7, metres × 1e4), exact as they are; a
    legacy MISSION_ITEM's x and y are float32 too (raw.xy_float32), and are read the same way
    (latitude 36.803, not 36.803001403808594)."""
    if float32:
        raw = replace(raw, p1=shortest_float32(raw.p1), p2=shortest_float32(raw.p2), p3=shortest_float32(raw.p3),
                      p4=shortest_float32(raw.p4), z=shortest_float32(raw.z))
        if raw.xy_float32:
            raw = replace(raw, x=shortest_float32(raw.x), y=shortest_float32(raw.y))
    c = raw.command
    name = COMMAND_NAMES.get(c, f"command {c}")
    if c not in COMMAND_NAMES:
        raise ItemError(MISSION_UNSUPPORTED, f"{name} is not supported (supported: {', '.join(COMMAND_NAMES.values())})")
    if raw.frame not in COMMAND_FRAMES:
        raise ItemError(MISSION_UNSUPPORTED_FRAME, f"{name}: frame {raw.frame} is not supported")
    if c == CMD_NAV_WAYPOINT:
        if raw.frame == FRAME_MISSION:
            raise ItemError(MISSION_UNSUPPORTED_FRAME, f"{name}: frame {raw.frame} has no position")
        if not (math.isfinite(raw.p1) and raw.p1 == 0.0):
            raise _invalid(1, f"{name}: hold time {raw.p1!r} s: expected 0 (an AUV cannot stop at a waypoint)")
        if not (math.isfinite(raw.p2) and 0.0 <= raw.p2 <= 500.0):
            raise _invalid(2, f"{name}: acceptance radius {raw.p2!r} m: expected 0 (default) to 500")
        if not math.isfinite(raw.z):
            raise _invalid(7, f"{name}: altitude {raw.z!r}: expected a number")
        radius = raw.p2 or None
        turn = "wheel_over" if math.isfinite(raw.p3) and raw.p3 != 0.0 else None  # pass by; 0: pass through
        if raw.frame == FRAME_LOCAL_NED:
            if not (math.isfinite(raw.x) and abs(raw.x) <= LOCAL_MAX_M):
                raise _invalid(5, f"{name}: north {raw.x!r} m: expected within {LOCAL_MAX_M / 1e3:g} km of home")
            if not (math.isfinite(raw.y) and abs(raw.y) <= LOCAL_MAX_M):
                raise _invalid(6, f"{name}: east {raw.y!r} m: expected within {LOCAL_MAX_M / 1e3:g} km of home")
            return Waypoint(north_m=raw.x, east_m=raw.y, radius_m=radius, depth_m=-raw.z if raw.z else 0.0, turn=turn)
        # (0, 0) means "no position"; so does anything MISSION_ITEM_INT's degrees × 1e7 rounds to it
        if not (math.isfinite(raw.x) and -90.0 <= raw.x <= 90.0) or (
                math.isfinite(raw.y) and round(raw.x * 1e7) == 0 and round(raw.y * 1e7) == 0):
            raise _invalid(5, f"{name}: latitude {raw.x!r}: expected -90..90 (and not 0, 0)")
        if not (math.isfinite(raw.y) and -180.0 <= raw.y <= 180.0):
            raise _invalid(6, f"{name}: longitude {raw.y!r}: expected -180..180")
        amsl = GLOBAL_FRAMES[raw.frame] == FRAME_GLOBAL
        return Waypoint(lat_deg=raw.x, lon_deg=raw.y, radius_m=radius, depth_m=-raw.z if raw.z else 0.0,
                        altitude_frame="amsl" if amsl else "relative", turn=turn)
    if c == CMD_CONDITION_YAW:
        if not (math.isfinite(raw.p1) and 0.0 <= raw.p1 <= 360.0):
            raise _invalid(1, f"{name}: heading {raw.p1!r} deg: expected 0..360")
        if not (math.isfinite(raw.p2) and 0.0 <= raw.p2 <= 30.0):
            raise _invalid(2, f"{name}: rate {raw.p2!r} deg/s: expected 0 (default) to 30")
        if raw.p3 not in (-1.0, 0.0, 1.0):
            raise _invalid(3, f"{name}: direction {raw.p3!r}: expected -1, 0 or 1")
        if raw.p4 != 0.0:
            raise _invalid(4, f"{name}: relative headings ({raw.p4!r}) are not supported in missions; use 0")
        if not (math.isfinite(raw.z) and 0.0 <= raw.z <= 1e6):
            raise _invalid(7, f"{name}: hold time {raw.z!r} s (param 7): expected 0 (until settled) or more")
        return HeadingLeg(raw.p1 % 360.0, raw.z or None, raw.p2, int(raw.p3))
    if c == CMD_DO_CHANGE_SPEED:
        lo, hi = SPEED_RANGE
        if raw.p2 == NO_CHANGE:
            return SpeedChange(None)
        if not (math.isfinite(raw.p2) and lo <= raw.p2 <= hi):
            raise _invalid(2, f"{name}: speed {raw.p2!r} m/s: expected {lo:g}..{hi:g}, or -1 (no change)")
        return SpeedChange(raw.p2)
    if not (math.isfinite(raw.p1) and 0.0 < raw.p1 <= 1e6):
        raise _invalid(1, f"{name}: time {raw.p1!r} s: expected more than 0")
    return Hold(raw.p1, "delay" if c == CMD_NAV_DELAY else "loiter_time")


def item_from_yaml(kind: str, v: dict) -> MissionItem:
    """A validated YAML item (bridge/files/config.py's ITEM_SCHEMAS) as the model's item."""
    if kind == "heading":
        direction = {"shortest": 0, "cw": 1, "ccw": -1}[v["direction"]]
        return HeadingLeg(v["heading_deg"] % 360.0, v["hold_s"], v["rate_dps"], direction)
    if kind == "waypoint":
        common = {"radius_m": v["radius_m"], "depth_m": v["depth_m"], "altitude_frame": v["altitude_frame"],
                  "turn": v["turn"]}
        if v["north_m"] is not None:
            return Waypoint(north_m=v["north_m"], east_m=v["east_m"], **common)
        return Waypoint(lat_deg=v["lat_deg"], lon_deg=v["lon_deg"], **common)
    if kind == "speed":
        return SpeedChange(v["speed_mps"])
    return Hold(v["hold_s"], v["command"])


def mission_items(mission: Mission) -> list[RawItem]:
    return [to_item(i) for i in mission.items]


# ---- YAML ---------------------------------------------------------------------------------------

def item_to_yaml(item: MissionItem) -> dict:
    if isinstance(item, HeadingLeg):
        body = {"heading_deg": item.heading_deg}
        if item.hold_s is not None:
            body["hold_s"] = item.hold_s
        if item.rate_dps:
            body["rate_dps"] = item.rate_dps
        if item.direction:
            body["direction"] = {1: "cw", -1: "ccw"}[item.direction]
        return {"heading": body}
    if isinstance(item, Waypoint):
        body = {"north_m": item.north_m, "east_m": item.east_m} if item.local else {
            "lat_deg": item.lat_deg, "lon_deg": item.lon_deg}
        if item.radius_m is not None:
            body["radius_m"] = item.radius_m
        if item.turn is not None:
            body["turn"] = item.turn
        if item.depth_m:
            body["depth_m"] = item.depth_m
        if not item.local and item.altitude_frame == "amsl":
            body["altitude_frame"] = "amsl"
        return {"waypoint": body}
    if isinstance(item, SpeedChange):
        return {"speed": {"speed_mps": item.speed_mps}}
    body = {"hold_s": item.hold_s}
    if item.command != "loiter_time":
        body["command"] = item.command
    return {"hold": body}


def to_yaml(mission: Mission, home: tuple[float, float] | None = None) -> str:
    import yaml

    doc: dict = {"name": mission.name} if mission.name else {}
    if home is not None:
        doc["home"] = {"lat_deg": home[0], "lon_deg": home[1]}
    doc["items"] = [item_to_yaml(i) for i in mission.items]
    return yaml.dump(doc, Dumper=StrictDumper, sort_keys=False, allow_unicode=True)


# ---- QGroundControl .plan -------------------------------------------------------------------------

def _raw_to_params(raw: RawItem) -> list:
    return [raw.p1, raw.p2, raw.p3, raw.p4, raw.x, raw.y, raw.z]


def _json_number(x: float):
    return None if isinstance(x, float) and math.isnan(x) else x


def to_plan(mission: Mission, home: tuple[float, float], cruise_speed: float = 1.8) -> str:
    items = []
    for i, raw in enumerate(mission_items(mission), 1):
        params = _raw_to_params(raw)
        items.append({
            "autoContinue": bool(raw.autocontinue), "command": raw.command, "doJumpId": i, "frame": raw.frame,
            "params": [_json_number(p) for p in params], "type": "SimpleItem",
        })
    plan = {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "auvemu",
        "mission": {
            "cruiseSpeed": cruise_speed, "firmwareType": 0, "hoverSpeed": cruise_speed, "items": items,
            "plannedHomePosition": [home[0], home[1], 0], "vehicleType": 12, "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }
    if mission.name:
        plan["auvemu"] = {"name": mission.name}
    return json.dumps(plan, indent=4) + "\n"


def _raw_from_params(command: int, frame: int, params: list, autocontinue, where: str) -> RawItem:
    if not (0 <= command <= 0xFFFF and 0 <= frame <= 0xFF):
        raise MissionFileError(f"{where}: command {show(command)}, frame {show(frame)}: expected MAVLink's "
                               "command 0..65535 and frame 0..255")
    if isinstance(autocontinue, bool) or autocontinue in (0, 1):
        autocontinue = int(autocontinue)
    else:
        raise MissionFileError(f"{where}: autoContinue: {show(autocontinue)} is not allowed; expected true or false")
    if not isinstance(params, list) or len(params) != 7:
        raise MissionFileError(f"{where}: params: {show(params)} is not allowed; expected a list of 7 numbers")
    p = []
    for k, v in enumerate(params):
        if v is None:
            v = math.nan
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise MissionFileError(f"{where}: params[{k}]: {show(v)} is not a number")
        try:
            p.append(float(v))
        except OverflowError:  # an integer beyond any float
            raise MissionFileError(f"{where}: params[{k}]: {show(v)} is out of range") from None
    return RawItem(command, frame, p[0], p[1], p[2], p[3], p[4], p[5], p[6], autocontinue)


def _items_from_raw(raws: list[tuple[str, RawItem]]) -> tuple[MissionItem, ...]:
    out = []
    for where, raw in raws:
        try:
            out.append(from_item(raw))
        except ItemError as e:
            raise MissionFileError(f"{where}: {e}") from None
    return tuple(out)


def from_plan(text: str, source: str) -> tuple[Mission, tuple[float, float] | None]:
    try:
        plan = json.loads(text)
    except json.JSONDecodeError as e:
        raise MissionFileError(f"{source}: not JSON (line {e.lineno}, column {e.colno}): {e.msg}") from None
    except RecursionError:
        raise MissionFileError(f"{source}: nested too deeply to read; expected a QGroundControl plan") from None
    except ValueError as e:  # json's int(): a number of more than 4300 digits
        raise MissionFileError(f"{source}: a value cannot be read: {one_line(str(e), 120)}") from None
    if not isinstance(plan, dict) or plan.get("fileType") != "Plan" or not isinstance(plan.get("mission"), dict):
        raise MissionFileError(f"{source}: not a QGroundControl plan (fileType 'Plan' with a 'mission')")
    m = plan["mission"]
    items = m.get("items", [])
    if not isinstance(items, list):
        raise MissionFileError(f"{source}: mission.items: {show(items)} is not allowed; expected a list of items")
    raws = []
    for i, it in enumerate(items):
        where = f"{source}: mission.items[{i}]"
        if not isinstance(it, dict) or it.get("type") != "SimpleItem":
            kind = it.get("type") if isinstance(it, dict) else it
            raise MissionFileError(f"{where}: type {show(kind)} is not supported; expected SimpleItem "
                                   "(complex items such as surveys: convert them to waypoints in QGC first)")
        cmd, frame = it.get("command"), it.get("frame")
        if isinstance(cmd, bool) or isinstance(frame, bool) or not isinstance(cmd, int) or not isinstance(frame, int):
            raise MissionFileError(f"{where}: command {show(cmd)} and frame {show(frame)}: expected integers")
        raws.append((where, _raw_from_params(cmd, frame, it.get("params"), it.get("autoContinue", True), where)))
    home_pt = _home_point(m.get("plannedHomePosition"), source)
    meta = plan.get("auvemu")
    name = meta.get("name", "") if isinstance(meta, dict) else ""
    if not isinstance(name, str):
        raise MissionFileError(f"{source}: auvemu.name: {show(name)} is not allowed; expected a string")
    return Mission(_items_from_raw(raws), name), home_pt


def _home_point(home, source: str) -> tuple[float, float] | None:
    """plannedHomePosition [lat, lon, alt] as (lat, lon); None if the plan has none."""
    if home is None:
        return None
    ok = isinstance(home, list) and len(home) >= 2 and all(
        isinstance(x, (int, float)) and not isinstance(x, bool) for x in home[:2])
    if ok:
        try:
            lat, lon = float(home[0]), float(home[1])
        except OverflowError:
            ok = False
        else:
            ok = math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90.0 and abs(lon) <= 180.0
    if not ok:
        raise MissionFileError(f"{source}: mission.plannedHomePosition: {show(home)} is not allowed; "
                               "expected [latitude -90..90, longitude -180..180, altitude]")
    return lat, lon


# ---- QGC WPL 110 (MAVProxy's wp load / wp save) ----------------------------------------------------

def to_wpl(mission: Mission) -> str:
    """QGC WPL 110 with the mission's first item on line 0, not a home position: MAVProxy's wp load
    (1.8.75, pymavlink mavwp) uploads every line, line 0 as seq 0, and this vehicle flies seq 0
    (ArduPilot would overwrite it with home; auvemu does not), so a home line would be flown as an
    extra first waypoint. A file written here therefore has no home row, and its latitude/longitude
    waypoints are absolute (see `geodetic`). QGroundControl reads line 0 of a WPL 110 file as its
    planned home, not as an item: use .plan files with QGC."""
    lines = ["QGC WPL 110"]
    for i, raw in enumerate(mission_items(mission)):
        params = _raw_to_params(raw)
        cells = [str(i), "1" if i == 0 else "0", str(raw.frame), str(raw.command)]
        cells += [repr(float(v)) for v in params] + [str(raw.autocontinue)]
        lines.append("\t".join(cells))
    return "\n".join(lines) + "\n"


def is_home_row(raw: RawItem) -> bool:
    """Line 0 of a WPL file as ArduPilot (its mission's seq 0) and QGroundControl write their home:
    a NAV_WAYPOINT in MAV_FRAME_GLOBAL (absolute altitude) with params 1 to 4 all 0. A waypoint this
    vehicle sends or writes has param 4 (yaw) NaN, and its other items are no NAV_WAYPOINT."""
    return (raw.command == CMD_NAV_WAYPOINT and raw.frame == FRAME_GLOBAL
            and (raw.p1, raw.p2, raw.p3, raw.p4) == (0.0, 0.0, 0.0, 0.0))


def from_wpl(text: str, source: str) -> tuple[Mission, tuple[float, float] | None]:
    """The items and the home point: line 0 is home when it is a home row (`is_home_row`: files
    from ArduPilot, Mission Planner, QGroundControl), else an item like every other line (as
    MAVProxy uploads it and `wp save` writes what this vehicle sent; see `to_wpl`), and the file
    has no home (None)."""
    lines = text.splitlines()
    if not lines or not lines[0].strip().startswith("QGC WPL 110"):
        raise MissionFileError(f"{source}:1: expected the header 'QGC WPL 110'")
    raws = []
    for n, line in enumerate(lines[1:], 2):
        if not line.strip():
            continue
        cells = line.split()
        where = f"{source}:{n}"
        if len(cells) != 12:
            raise MissionFileError(f"{where}: expected 12 fields (seq current frame command p1..p4 x y z "
                                   f"autocontinue), got {len(cells)}")
        try:
            frame, command = int(cells[2]), int(cells[3])
            params = [float(v) for v in cells[4:11]]
            autocontinue = int(cells[11])
        except ValueError:
            raise MissionFileError(f"{where}: {show(line.strip())}: fields must be numbers") from None
        raws.append((where, _raw_from_params(command, frame, params, bool(autocontinue), where)))
    home = None
    if raws and is_home_row(raws[0][1]):
        where, row = raws.pop(0)
        if not (-90.0 <= row.x <= 90.0 and -180.0 <= row.y <= 180.0 and math.isfinite(row.x + row.y)):
            raise MissionFileError(f"{where}: home {show(row.x)}, {show(row.y)}: expected latitude -90..90 and "
                                   "longitude -180..180")
        home = (row.x, row.y)
    return Mission(_items_from_raw(raws)), home


# ---- files ---------------------------------------------------------------------------------------

def kind_of(path: str | Path) -> str:
    suffix = Path(path).suffix.lower()
    if suffix in (".yaml", ".yml"):
        return "yaml"
    if suffix == ".plan":
        return "plan"
    if suffix in (".waypoints", ".txt", ".wpl"):
        return "wpl"
    raise MissionFileError(f"{path}: unknown mission format {suffix or '(none)'!r}; use .yaml, .plan (QGroundControl) "
                           "or .waypoints/.txt (QGC WPL 110)")


def read_gcs_mission(path: str | Path) -> tuple[Mission, tuple[float, float] | None]:
    """A ground station's mission file (.plan or WPL) and its home point if it has one: a .plan's
    plannedHomePosition, a WPL file's home row (`from_wpl`); None if it has none. A YAML mission
    is a configuration layer: `bridge.files.config.read_mission` reads every format."""
    kind = kind_of(path)
    if kind == "yaml":
        raise MissionFileError(f"{path}: a YAML mission is read with its configuration (config.read_mission)")
    try:
        text = read_utf8(path, "a mission file")
    except TextFileError as e:
        raise MissionFileError(str(e)) from None
    if kind == "plan":
        return from_plan(text, str(path))
    return from_wpl(text, str(path))


STORE_SUFFIX = ".plan"


def check_store_suffix(path: str | Path) -> None:
    """A mission store must be named for what it writes: a QGroundControl .plan. Any other name (a
    YAML mission given as the store) would be overwritten with a .plan's JSON at the first upload,
    and then refused at the next start."""
    suffix = Path(path).suffix.lower()
    if suffix != STORE_SUFFIX:
        raise MissionFileError(f"{path}: a mission store is written as a QGroundControl .plan file; expected a "
                               f"name ending in .plan, not {suffix or '(none)'!r} (a mission to fly is --mission "
                               "FILE; the store keeps the uploads)")


class MissionStore:
    """The vehicle's stored mission (a .plan file), written atomically on every accepted upload,
    so that a restart finds the previous or the new mission whole, never a mix."""

    def __init__(self, path: str | Path | None, home: tuple[float, float]) -> None:
        self.path = Path(path) if path else None
        self.home = home
        self.error: str | None = None

    def load(self) -> Mission | None:
        if self.path is None or not self.path.exists():
            return None
        mission, _ = read_gcs_mission(self.path)
        return mission

    def save(self, mission: Mission) -> bool:
        if self.path is None:
            return True
        from bridge.files.atomic import atomic_write

        try:
            atomic_write(self.path, to_plan(mission, self.home))
            self.error = None
            return True
        except OSError as e:
            self.error = f"{self.path}: {e.strerror or e}"
            return False


def geodetic(mission: Mission, home: tuple[float, float]) -> Mission:
    """The mission with its north/east waypoints as latitude/longitude about `home` (altitude
    relative to home, as MAV_FRAME_LOCAL_NED's z is).

    MAVProxy's wp load (1.8.75; other ground stations may do the same) puts a file's x/y into MISSION_ITEM_INT
    as degrees × 1e7 whatever the frame, while MAV_FRAME_LOCAL_NED carries metres × 1e4: a
    frame-1 waypoint of 250 m went out as 2.5e9 (beyond int32: the upload stalled) and 100 m
    arrived as 100 km. In latitude/longitude every ground station reads a waypoint right.

    Every item of the result is checked as `from_item` checks what it reads, so that a file written
    is a file read back: an item it would refuse (a waypoint that lands on latitude 0, longitude 0,
    which MAVLink readers take for "no position") is a MissionFileError naming the item."""
    frame = LocalFrame(*home)
    items = []
    for n, item in enumerate(mission.items):
        what = ""
        if isinstance(item, Waypoint) and item.local:
            lat, lon = frame.to_geodetic(item.north_m, item.east_m)  # longitude in -180..180
            what = f"waypoint north {item.north_m!r} m, east {item.east_m!r} m"
            if not -90.0 <= lat <= 90.0:
                raise MissionFileError(f"items[{n}]: {what}: beyond a pole from home {home[0]:g}, {home[1]:g}; "
                                       "expected a latitude in -90..90")
            item = Waypoint(lat_deg=lat, lon_deg=lon, radius_m=item.radius_m, depth_m=item.depth_m, turn=item.turn)
            what = f"{what} from home {home[0]:g}, {home[1]:g} is latitude {lat!r}, longitude {lon!r}: "
        try:
            from_item(to_item(item))
        except ItemError as e:
            raise MissionFileError(f"items[{n}]: {what}{e}") from None
        items.append(item)
    return Mission(tuple(items), mission.name)


def render(mission: Mission, kind: str, home: tuple[float, float]) -> str:
    """A mission file's text. YAML keeps north/east waypoints as they are; the ground-station
    formats (.plan, WPL) get them as latitude/longitude about `home` (see `geodetic`). The
    vehicle's own store (MissionStore) keeps every item in the frame it was uploaded in."""
    if kind == "yaml":
        return to_yaml(mission, home)
    if kind == "plan":
        return to_plan(geodetic(mission, home), home)
    return to_wpl(geodetic(mission, home))
