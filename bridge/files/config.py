"""Configuration and mission files: YAML in, one validated, typed `SimConfig` out.

Every file is parsed with a safe YAML loader (`StrictLoader`: a key given twice in one mapping is
an error, and `1e3` is a number as in YAML 1.2, not a string) and checked once, at load, against the schema below
(simulation side) and the firmware's parameter table (`autopilot:` section). Any problem is one
`ConfigError` line naming the file, the key path, the value and what is allowed; an unknown key is
an error. Layers, later ones winning: the embedded defaults (the NPS AUV II, `hosmc`, 50 Hz),
a vehicle file, a configuration file, a mission file, and command-line overrides.
"""

from __future__ import annotations

import difflib
import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

import yaml

from autopilot.mission import HeadingLeg, Hold, Mission, SpeedChange
from autopilot.params import BY_NAME, BY_YAML, PARAMS, RETIRED, RETIRED_YAML, WAYPOINT_TURNS
from plant.actuators import PropellerParams, RudderParams
from plant.environment import Environment
from plant.linear import LinearHull
from plant.nps_auv2 import HYDRO_COEFFICIENTS, NpsAuv2Hull, scaled
from plant.vehicle import PlantParams
from bridge.files.text import TextFileError, one_line, read_utf8, show, show_key, show_path
from bridge.files.yamlio import DuplicateKeyError, StrictLoader
from bridge.files.mission import (
    LOCAL_MAX_M, MissionFileError, first_out_of_reach, item_from_yaml, item_to_yaml, kind_of, read_gcs_mission,
)
from bridge.bus.canbus import BusSpec, BusSpecError, parse_bus_spec
from bridge.bus.nodes import REALISTIC_NAV, NavNoise


class ConfigError(ValueError):
    """A configuration problem, as one line: `file: key.path: value ...; expected ...`."""


# ---------------------------------------------------------------------------------------------
# Schema
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Leaf:
    kind: str  # "float", "int", "str", "choice", "bool"; "name": a string, or a whole number taken as its digits
    default: Any
    lo: float = -math.inf
    hi: float = math.inf
    unit: str = ""
    choices: tuple = ()
    nullable: bool = False  # null allowed (meaning stated in doc)
    doc: str = ""
    required: bool = False  # must be given even though null is allowed (a null that must be said)
    pattern: str | None = None  # a "str" must match this whole (doc then says what it allows)

    @property
    def needed(self) -> bool:
        """An item's or event's key that must be given: no default to fall back on (or `required`)."""
        return self.required or (self.default is None and not self.nullable)

    def allowed(self) -> str:
        if self.kind == "choice":
            s = "one of " + ", ".join(str(c) for c in self.choices)
        elif self.kind == "str":
            s = self.doc if self.pattern and self.doc else "a string"
        elif self.kind == "name":
            s = "a string or a whole number"
        elif self.kind == "bool":
            s = "true or false"
        else:
            kind = "an integer" if self.kind == "int" else "a number"
            unit = f" {self.unit}" if self.unit else ""
            if math.isinf(self.lo) and math.isinf(self.hi):
                s = f"{kind}{unit}"
            else:
                b = (lambda x: f"{x:g}" if math.isinf(x) else str(int(x))) if self.kind == "int" else (lambda x: f"{x:g}")
                s = f"{kind} in [{b(self.lo)}, {b(self.hi)}]{unit}"  # an integer bound in full: 4294967295
        if self.nullable:
            s += f", or null ({self.doc})" if self.doc else ", or null"
        return s

    def coerce(self, value: Any) -> Any:
        if value is None:
            if self.nullable:
                return None
            raise ValueError(f"null is not allowed; expected {self.allowed()}")
        if self.kind == "choice":
            if value in self.choices:
                return value
            raise ValueError(f"{_show(value)} is not allowed; expected {self.allowed()}")
        if self.kind == "str":
            if isinstance(value, str) and (self.pattern is None or re.fullmatch(self.pattern, value)):
                return value
            raise ValueError(f"{_show(value)} is not allowed; expected {self.allowed()}")
        if self.kind == "name":
            if isinstance(value, str):
                return value
            if isinstance(value, int) and not isinstance(value, bool):
                return str(value)  # `channel: 0` is bus 0 of mcast
            raise ValueError(f"{_show(value)} is not allowed; expected {self.allowed()}")
        if self.kind == "bool":
            if isinstance(value, bool):
                return value
            raise ValueError(f"{_show(value)} is not allowed; expected {self.allowed()}")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{_show(value)} is not allowed; expected {self.allowed()}")
        try:
            x = float(value)
        except OverflowError:  # an integer beyond any float
            raise ValueError(f"{_show(value)} is out of range; expected {self.allowed()}") from None
        if not math.isfinite(x):
            raise ValueError(f"{_show(value)} is not allowed; expected {self.allowed()}")
        if self.kind == "int":
            if x != math.floor(x):
                raise ValueError(f"{_show(value)} is not allowed; expected {self.allowed()}")
            x = int(x)
        if not (self.lo <= x <= self.hi):
            raise ValueError(f"{_show(value)} is out of range; expected {self.allowed()}")
        return x


def _show(value: Any) -> str:
    """A value for a one-line message: YAML's flow style for small mappings and lists, a
    bounded repr for anything else (a hostile file's values can be huge, deep, or multi-line)."""
    if isinstance(value, str):
        return show(value)
    if isinstance(value, (dict, list)):
        try:
            s = yaml.safe_dump(value, default_flow_style=True, width=10_000).strip() if _small(value) else ""
        except (yaml.YAMLError, RecursionError, ValueError):
            s = ""
        if not s or "\n" in s:
            return show(value)
        return s if len(s) < 60 else s[:57] + "..."
    if value is None:
        return "null"
    return show(value) if isinstance(value, int) and not isinstance(value, bool) else str(value)


def _small(value: Any, budget: int = 40, depth: int = 6) -> bool:
    """A mapping or list that safe_dump renders quickly (few nodes, little nesting)."""
    todo = [(value, 0)]
    while todo:
        v, d = todo.pop()
        budget -= 1
        if budget < 0 or d > depth:
            return False
        if isinstance(v, dict):
            todo.extend((x, d + 1) for x in (*v.keys(), *v.values()))
        elif isinstance(v, list):
            todo.extend((x, d + 1) for x in v)
        elif isinstance(v, str) and len(v) > 40:
            return False
    return True


_NPS = NpsAuv2Hull()
_LIN = LinearHull()
_RUD = RudderParams()
_PROP = PropellerParams()
_NAV = REALISTIC_NAV

PLANT_SCHEMA = {
    "model": Leaf("choice", "nps_auv2", choices=("linear", "nps_auv2"),
                  doc="linear: the paper's eq. (19); nps_auv2: the nonlinear truth model"),
    "surge_speed_mps": Leaf("float", 1.8, 0.3, 3.0, "m/s"),
    "substeps": Leaf("int", 1, 1, 100, doc="RK4 steps per loop tick"),
    "rudder": {
        "limit_deg": Leaf("float", math.degrees(_RUD.limit_rad), 1.0, 45.0, "deg"),
        "rate_limit_dps": Leaf("float", math.degrees(_RUD.rate_limit_radps), 0.1, 1000.0, "deg/s",
                               nullable=True, doc="no rate limit"),
        "lag_s": Leaf("float", _RUD.lag_s, 0.0, 5.0, "s", doc="0: no lag"),
    },
    "propeller": {
        "lag_s": Leaf("float", _PROP.lag_s, 0.0, 30.0, "s"),
        "max_speed_radps": Leaf("float", _PROP.max_speed_radps, 1.0, 5000.0, "rad/s"),
    },
    "linear": {k: Leaf("float", getattr(_LIN, k), -10.0, 10.0) for k in ("a11", "a12", "a21", "a22", "b1", "b2")},
    # the nonlinear model's vehicle and its model error (plant/nps_auv2.py): rigid-body mass and yaw
    # inertia, and a factor on each hydrodynamic coefficient and one on all of them (1: Healey & Lienard's)
    "nps_auv2": {
        "mass_kg": Leaf("float", _NPS.mass_kg, 100.0, 1e6, "kg", doc="rigid-body mass"),
        "Iz_kgm2": Leaf("float", _NPS.Iz_kgm2, 10.0, 1e7, "kg·m²", doc="rigid-body yaw inertia"),
        "scale": {
            "all": Leaf("float", 1.0, 0.0, 10.0, doc="factor on every hydrodynamic coefficient"),
            **{c: Leaf("float", 1.0, 0.0, 10.0, doc=f"factor on {c}") for c in HYDRO_COEFFICIENTS},
        },
    },
}

NODE_NAME_DEFAULTS = {"servo": "org.auvemu.servo", "esc": "org.auvemu.esc", "nav": "org.auvemu.nav"}
NODE_NAME_PATTERN = r"[a-z0-9._-]{0,80}"  # uavcan.protocol.GetNodeInfo.name; '' accepts any name

SCHEMA: dict = {
    "name": Leaf("str", ""),
    "description": Leaf("str", ""),
    "seed": Leaf("int", 0, 0, 2**32 - 1),
    "vehicle": Leaf("str", "", doc="path of a vehicle file, relative to this file"),
    "plant": PLANT_SCHEMA,
    "environment": {
        "current": {
            "speed_mps": Leaf("float", 0.0, 0.0, 5.0, "m/s"),
            "direction_deg": Leaf("float", 0.0, -360.0, 360.0, "deg", doc="towards, clockwise from north"),
        },
        "yaw_moment_Nm": Leaf("float", 0.0, -1e5, 1e5, "N·m"),
    },
    "home": {
        "lat_deg": Leaf("float", 36.8030, -89.0, 89.0, "deg"),  # Monterey Bay, off Moss Landing
        "lon_deg": Leaf("float", -121.8800, -180.0, 180.0, "deg"),
    },
    "initial": {
        "heading_deg": Leaf("float", 0.0, -360.0, 360.0, "deg"),
        "north_m": Leaf("float", 0.0, -1e6, 1e6, "m"),
        "east_m": Leaf("float", 0.0, -1e6, 1e6, "m"),
        "sway_mps": Leaf("float", 0.0, -3.0, 3.0, "m/s"),
        "yaw_rate_dps": Leaf("float", 0.0, -30.0, 30.0, "deg/s"),
        "rudder_deg": Leaf("float", 0.0, -45.0, 45.0, "deg"),
        "surge_mps": Leaf("float", 0.0, 0.0, 3.0, "m/s",
                          doc="0: at rest, as ArduPilot SITL starts; the linear model has no surge dynamics and "
                              "always moves at plant.surge_speed_mps"),
    },
    "duration_s": Leaf("float", None, 0.01, 1e7, "s", nullable=True,
                       doc="until the mission ends; auvemu run: until Ctrl-C"),
    "max_duration_s": Leaf("float", 3600.0, 1.0, 1e7, "s",
                           doc="a mission without a fixed length stops here if it has not finished"),
    "sensors": {
        "nav": {  # the NPS AUV II's realistic set (config/vehicles/nps_auv2.yaml cites the figures)
            "heading_noise_deg": Leaf("float", _NAV.heading_noise_deg, 0.0, 30.0, "deg", doc="white noise, 1σ"),
            "yaw_rate_noise_dps": Leaf("float", _NAV.yaw_rate_noise_dps, 0.0, 30.0, "deg/s", doc="white noise, 1σ"),
            "velocity_noise_mps": Leaf("float", _NAV.velocity_noise_mps, 0.0, 2.0, "m/s", doc="white noise, 1σ"),
            "position_noise_m": Leaf("float", _NAV.position_noise_m, 0.0, 100.0, "m", doc="white noise per fix, 1σ"),
            "heading_bias_deg": Leaf("float", _NAV.heading_bias_deg, -30.0, 30.0, "deg", doc="constant"),
            "yaw_rate_bias_dps": Leaf("float", _NAV.yaw_rate_bias_dps, -10.0, 10.0, "deg/s", doc="constant"),
            "yaw_rate_bias_walk": Leaf("float", _NAV.yaw_rate_bias_walk, 0.0, 1.0, "deg/s/√s",
                                       doc="random walk of the gyro bias (bias instability)"),
            "heading_resolution_deg": Leaf("float", _NAV.heading_resolution_deg, 0.0, 10.0, "deg",
                                           doc="output quantisation; 0: none"),
            "yaw_rate_resolution_dps": Leaf("float", _NAV.yaw_rate_resolution_dps, 0.0, 10.0, "deg/s",
                                            doc="output quantisation; 0: none"),
            "velocity_resolution_mps": Leaf("float", _NAV.velocity_resolution_mps, 0.0, 1.0, "m/s",
                                            doc="output quantisation; 0: none"),
            "position_resolution_m": Leaf("float", _NAV.position_resolution_m, 0.0, 100.0, "m",
                                          doc="output quantisation; 0: none"),
            "position_fix_rate_hz": Leaf("float", _NAV.position_fix_rate_hz, 0.001, 400.0, "Hz", nullable=True,
                                         doc="a fresh position in every solution"),
        },
        "esc_status_rate_hz": Leaf("float", None, 10.0, 400.0, "Hz", nullable=True,
                                   doc="the loop rate divided by the largest whole number that keeps it ≥ 10 Hz"),
    },
    "bus": {
        "interface": Leaf("str", "loopback", doc="memory, loopback, or a python-can interface: virtual, mcast, "
                                                 "remote, socketcan, ..."),
        "channel": Leaf("name", None, nullable=True,
                        doc="loopback and virtual: a private channel; mcast: bus 0; others need one"),
        "wait_s": Leaf("float", 2.0, 0.01, 600.0, "s",
                       doc="lockstep over an asynchronous bus: longest wall-clock wait for the peer each tick"),
        # the names the firmware expects in GetNodeInfo from the node of each role ("": any name)
        "node_names": {role: Leaf("str", name, pattern=NODE_NAME_PATTERN,
                                  doc="a DroneCAN node name, at most 80 of a-z 0-9 . - _ (a reversed domain name, "
                                      "e.g. org.auvemu.servo), or '' for any")
                       for role, name in NODE_NAME_DEFAULTS.items()},
    },
}

ITEM_SCHEMAS = {
    "heading": {
        "heading_deg": Leaf("float", None, -360.0, 360.0, "deg"),
        "hold_s": Leaf("float", None, 0.01, 1e6, "s", nullable=True, doc="until settled"),
        "rate_dps": Leaf("float", 0.0, 0.0, 30.0, "deg/s", doc="0: the controller's limit"),
        "direction": Leaf("choice", "shortest", choices=("shortest", "cw", "ccw")),
    },
    "waypoint": {
        "lat_deg": Leaf("float", None, -90.0, 90.0, "deg", nullable=True, doc="give north_m/east_m instead"),
        "lon_deg": Leaf("float", None, -180.0, 180.0, "deg", nullable=True, doc="give north_m/east_m instead"),
        "north_m": Leaf("float", None, -LOCAL_MAX_M, LOCAL_MAX_M, "m", nullable=True,
                        doc="give lat_deg/lon_deg instead"),
        "east_m": Leaf("float", None, -LOCAL_MAX_M, LOCAL_MAX_M, "m", nullable=True,
                       doc="give lat_deg/lon_deg instead"),
        "radius_m": Leaf("float", None, 0.5, 500.0, "m", nullable=True, doc="the GUID_WP_RADIUS parameter"),
        "turn": Leaf("choice", None, choices=tuple(WAYPOINT_TURNS.values()), nullable=True,
                     doc="the GUID_WP_TURN parameter"),
        "depth_m": Leaf("float", 0.0, -1e4, 1e4, "m"),
        "altitude_frame": Leaf("choice", "relative", choices=("relative", "amsl")),
    },
    "speed": {"speed_mps": Leaf("float", None, 0.0, 3.0, "m/s", nullable=True, required=True,
                                doc="no change, MAVLink's speed -1")},
    "hold": {
        "hold_s": Leaf("float", None, 0.01, 1e6, "s"),
        "command": Leaf("choice", "loiter_time", choices=("loiter_time", "delay"), doc="the MAVLink command"),
    },
}

# a waypoint gives exactly one of these pairs, both of its keys (null is the same as not given)
WAYPOINT_POSITIONS = (("lat_deg", "lon_deg"), ("north_m", "east_m"))

NODE_NAMES = ("servo", "esc", "nav")
HEALTH_NAMES = ("ok", "warning", "error", "critical")
NAV_ONLY_FAULTS = ("frozen", "heading_offset_deg", "nan")

EVENT_SCHEMAS = {
    "node": {
        "name": Leaf("choice", None, choices=NODE_NAMES),
        "silent": Leaf("bool", None, nullable=True, doc="unchanged"),
        "data_silent": Leaf("bool", None, nullable=True, doc="unchanged"),
        "status_silent": Leaf("bool", None, nullable=True, doc="unchanged"),
        "health": Leaf("choice", None, choices=HEALTH_NAMES, nullable=True, doc="unchanged"),
        "frozen": Leaf("bool", None, nullable=True, doc="unchanged"),
        "heading_offset_deg": Leaf("float", None, -180.0, 180.0, "deg", nullable=True, doc="unchanged"),
        "nan": Leaf("bool", None, nullable=True, doc="unchanged"),
    },
    "current": {
        "speed_mps": Leaf("float", 0.0, 0.0, 5.0, "m/s"),
        "direction_deg": Leaf("float", 0.0, -360.0, 360.0, "deg"),
    },
    "yaw_moment_Nm": Leaf("float", None, -1e5, 1e5, "N·m"),
    "rudder_stuck_deg": Leaf("float", None, -45.0, 45.0, "deg", nullable=True, doc="free the rudder again"),
}
EVENT_AT = Leaf("float", None, 0.0, 1e7, "s", doc="when the event happens, in simulated time")

# what a vehicle file may not hold: it is the vehicle, used under a configuration or a mission
VEHICLE_EXCLUDED = ("vehicle", "items", "events")


# ---------------------------------------------------------------------------------------------
# The validated configuration
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SimEvent:
    at_s: float
    kind: str  # a key of EVENT_SCHEMAS
    value: Any


@dataclass(frozen=True)
class InitialState:
    heading_rad: float = 0.0
    north_m: float = 0.0
    east_m: float = 0.0
    sway_mps: float = 0.0
    yaw_rate_radps: float = 0.0
    rudder_rad: float = 0.0
    surge_mps: float = 0.0  # at rest (the linear model: its constant surge, plant.surge_speed_mps)


@dataclass(frozen=True)
class SimConfig:
    name: str
    seed: int
    plant: PlantParams
    environment: Environment
    home_lat_deg: float
    home_lon_deg: float
    initial: InitialState
    params: Mapping[str, float | int]  # every firmware parameter's value (name → value)
    mission: Mission
    events: tuple[SimEvent, ...] = ()
    duration_s: float | None = None
    max_duration_s: float = 3600.0
    substeps: int = 1
    nav_noise: NavNoise = NavNoise()
    esc_status_rate_hz: float | None = None
    bus: BusSpec = BusSpec("loopback")
    bus_wait_s: float = 2.0
    node_names: Mapping[str, str] = field(default_factory=lambda: dict(NODE_NAME_DEFAULTS))  # role: expected
    sources: tuple[str, ...] = field(default=(), compare=False)
    items_source: str = field(default="configuration", compare=False)  # the file the items came from

    @property
    def plant_name(self) -> str:
        return self.plant.hull.name

    @property
    def mission_duration_s(self) -> float | None:
        """The mission's length if every item is timed (heading legs with a hold time, holds,
        speed changes); None if it has waypoints or legs that end when settled."""
        total = 0.0
        for i in self.mission.items:
            if isinstance(i, (HeadingLeg, Hold)):
                if i.hold_s is None:
                    return None
                total += i.hold_s
            elif not isinstance(i, SpeedChange):
                return None
        return total


# ---------------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------------


def read_yaml(path: str | Path) -> dict:
    """Parse one YAML file safely; a ConfigError on an unreadable file or a syntax error."""
    p = Path(path)
    try:
        text = read_utf8(p, "a YAML file")
    except TextFileError as e:
        raise ConfigError(str(e)) from None
    try:
        data = yaml.load(text, Loader=StrictLoader)  # noqa: S506 -- a SafeLoader subclass
    except DuplicateKeyError as e:
        mark = e.problem_mark
        raise ConfigError(f"{p}: line {mark.line + 1}, column {mark.column + 1}: {one_line(e.problem)}") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(e, "problem", None) or (str(e).splitlines() or ["unreadable"])[0]
        raise ConfigError(f"{p}: YAML syntax error{where}: {one_line(problem)}") from None
    except RecursionError:
        raise ConfigError(f"{p}: nested too deeply to read; expected a configuration a few levels deep") from None
    except ValueError as e:  # PyYAML's constructors: an integer of more than 4300 digits, say
        raise ConfigError(f"{p}: a value cannot be read: {one_line(str(e), 120)}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: top level is {_show(data)}; expected a mapping of keys")
    return data


# top-level keys of the other kinds of file, which a mission or configuration is not: what runs them
OTHER_KINDS = {"vehicles": ("a fleet file (it lists vehicles:)", "auvemu run --fleet FILE"),
               "vary": ("a campaign file (it has vary:)", "auvemu campaign FILE"),
               "require": ("a campaign file (it has require:)", "auvemu campaign FILE")}


def _unknown(source: str, path: str, key: Any, known) -> ConfigError:
    if not path and key in OTHER_KINDS:  # not a misspelt key: another kind of file (`auvemu mission FLEETFILE`)
        what, runs = OTHER_KINDS[key]
        return ConfigError(f"{source}: {what}, not a mission or configuration; `{runs}` runs it")
    where = f"{path}.{show_key(key)}" if path else show_key(key)
    retired = RETIRED_YAML.get(where.removeprefix("autopilot."))
    if retired is not None:
        return ConfigError(f"{source}: {where}: this key no longer exists: {RETIRED[retired]}")
    near = difflib.get_close_matches(str(key)[:100], [str(k) for k in known], n=1)
    hint = f" (did you mean '{near[0]}'?)" if near else ""
    allowed = ", ".join(str(k) for k in known)
    return ConfigError(f"{source}: {where}: unknown key{hint}; allowed here: {allowed}")


def _check_tree(data: Any, schema: dict, source: str, path: str) -> dict:
    """Validate a (partial) mapping against a schema tree; returns the coerced values only."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: {path or 'top level'}: {_show(data)} is not allowed; expected a mapping")
    out = {}
    for key, value in data.items():
        if key not in schema:
            raise _unknown(source, path, key, schema)
        spec = schema[key]
        kp = f"{path}.{show_key(key)}" if path else show_key(key)
        if isinstance(spec, dict):
            out[key] = _check_tree(value, spec, source, kp)
        else:
            try:
                out[key] = spec.coerce(value)
            except ValueError as e:
                raise ConfigError(f"{source}: {kp}: {e}") from None
    return out


# every section of the parameters' yaml paths ("hosmc", "mavlink.streams", ...)
_YAML_SECTIONS = {p.yaml.rsplit(".", 1)[0] for p in PARAMS if "." in p.yaml}
_YAML_SECTIONS |= {s.rsplit(".", i)[0] for s in list(_YAML_SECTIONS) for i in range(1, s.count(".") + 1)}


def _flatten(data: Any, source: str, path: str) -> dict[str, Any]:
    """The `autopilot:` section as {dotted key: value}. A mapping is only entered where the
    parameters have a section, so a wrong key stops the walk at once (a file of aliases to
    aliases — small to read, exponential to walk — or a mapping nested a thousand deep)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: {path}: {_show(data)} is not allowed; expected a mapping")
    flat = {}
    for k, v in data.items():
        kp = f"{path}.{show_key(k)}"
        if isinstance(v, dict) and isinstance(k, str) and kp[len("autopilot."):] in _YAML_SECTIONS:
            flat.update(_flatten(v, source, kp))
        else:
            flat[kp] = v
    return flat


def _check_autopilot(data: Any, source: str) -> dict[str, float | int]:
    """`autopilot:` keys are the firmware parameters' yaml paths; returns {PARAM_NAME: value}."""
    out = {}
    for kp, value in _flatten(data, source, "autopilot").items():
        rel = kp[len("autopilot."):]
        p = BY_YAML.get(rel)
        if p is None:
            near = difflib.get_close_matches(rel, list(BY_YAML), n=1)
            hint = f" (did you mean 'autopilot.{near[0]}'?)" if near else ""
            raise ConfigError(f"{source}: {kp}: unknown key{hint}; see `auvemu params list` for the allowed keys")
        if p.readonly:
            raise ConfigError(f"{source}: {kp}: {p.name} is read-only; remove the key")
        if isinstance(value, bool) and p.choices and set(p.choices.values()) == {"off", "on"}:
            value = "on" if value else "off"  # YAML 1.1 reads an unquoted on/off (yes/no) as a boolean
        try:
            out[p.name] = p.coerce(value)
        except ValueError as e:
            raise ConfigError(f"{source}: {kp}: {e}") from None
    return out


def _check_list(data: Any, source: str, key: str) -> list:
    if not isinstance(data, list):
        raise ConfigError(f"{source}: {key}: {_show(data)} is not allowed; expected a list")
    return data


def _single_key(entry: Any, source: str, path: str, kinds: Mapping, extra: tuple = ()) -> tuple[str, Any]:
    if not isinstance(entry, dict):
        raise ConfigError(f"{source}: {path}: {_show(entry)} is not allowed; expected a mapping")
    keys = [k for k in entry if k not in extra]
    for k in keys:
        if k not in kinds:
            raise _unknown(source, path, k, (*extra, *kinds))
    if len(keys) != 1:
        got = ", ".join(map(show_key, keys[:5])) + (", ..." if len(keys) > 5 else "") or "none"
        raise ConfigError(f"{source}: {path}: needs exactly one of {', '.join(kinds)}; got {got}")
    return keys[0], entry[keys[0]]


def _check_items(data: Any, source: str) -> list[tuple[str, dict]]:
    items = []
    for i, entry in enumerate(_check_list(data, source, "items")):
        path = f"items[{i}]"
        kind, body = _single_key(entry, source, path, ITEM_SCHEMAS)
        values = _check_tree(body, ITEM_SCHEMAS[kind], source, f"{path}.{kind}")
        for k, leaf in ITEM_SCHEMAS[kind].items():
            if k not in values:
                if leaf.needed:
                    raise ConfigError(f"{source}: {path}.{kind}.{k}: missing; expected {leaf.allowed()}")
                values[k] = leaf.default
        if kind == "waypoint":
            geo_pair, local_pair = WAYPOINT_POSITIONS
            geo = any(values[k] is not None for k in geo_pair)
            local = any(values[k] is not None for k in local_pair)
            pair = geo_pair if geo else local_pair
            if geo == local:
                raise ConfigError(f"{source}: {path}.waypoint: give either lat_deg and lon_deg, or north_m and east_m")
            missing = [k for k in pair if values[k] is None]
            if missing:
                raise ConfigError(f"{source}: {path}.waypoint.{missing[0]}: missing; a waypoint needs both "
                                  f"{pair[0]} and {pair[1]}")
            if geo and round(values["lat_deg"] * 1e7) == 0 and round(values["lon_deg"] * 1e7) == 0:
                raise ConfigError(f"{source}: {path}.waypoint: latitude {values['lat_deg']:g}, longitude "
                                  f"{values['lon_deg']:g} is 0, 0 to MAVLink's 1e-7°, which means no position; "
                                  "expected the waypoint's position")
        items.append((kind, values))
    return items


def check_events(data: Any, source: str) -> list[SimEvent]:
    events = []
    at_leaf = EVENT_AT
    for i, entry in enumerate(_check_list(data, source, "events")):
        path = f"events[{i}]"
        kind, body = _single_key(entry, source, path, EVENT_SCHEMAS, extra=("at_s",))
        if "at_s" not in entry:
            raise ConfigError(f"{source}: {path}.at_s: missing; expected {at_leaf.allowed()}")
        try:
            at = at_leaf.coerce(entry["at_s"])
        except ValueError as e:
            raise ConfigError(f"{source}: {path}.at_s: {e}") from None
        spec = EVENT_SCHEMAS[kind]
        if isinstance(spec, dict):
            value = {k: leaf.default for k, leaf in spec.items()}
            value.update(_check_tree(body, spec, source, f"{path}.{kind}"))
            for k, leaf in spec.items():
                if value[k] is None and leaf.needed:
                    raise ConfigError(f"{source}: {path}.{kind}.{k}: missing; expected {leaf.allowed()}")
            if kind == "node" and value["name"] != "nav":
                for k in NAV_ONLY_FAULTS:
                    if value[k] is not None:
                        raise ConfigError(f"{source}: {path}.node.{k}: {value[k]!r} is not allowed for the "
                                          f"{value['name']} node; only the nav node has it")
        else:
            try:
                value = spec.coerce(body)
            except ValueError as e:
                raise ConfigError(f"{source}: {path}.{kind}: {e}") from None
        events.append(SimEvent(at, kind, value))
    return events


TOP_KEYS = (*SCHEMA, "autopilot", "items", "events")


@dataclass
class Layer:
    """One validated file (or override set): schema values, parameter values, items, events."""

    source: str
    tree: dict = field(default_factory=dict)
    params: dict = field(default_factory=dict)
    items: list | None = None
    events: list | None = None
    base_dir: Path | None = None


def check_layer(data: dict, source: str, base_dir: Path | None = None) -> Layer:
    layer = Layer(source, base_dir=base_dir)
    rest = {}
    other = next((k for k in data if k in OTHER_KINDS), None)
    if other is not None:  # another kind of file altogether, whatever else it holds
        raise _unknown(source, "", other, TOP_KEYS)
    for key, value in data.items():
        if key == "autopilot":
            layer.params = _check_autopilot(value, source)
        elif key == "items":
            layer.items = _check_items(value, source)
        elif key == "events":
            layer.events = check_events(value, source)
        elif key in SCHEMA:
            rest[key] = value
        else:
            raise _unknown(source, "", key, TOP_KEYS)
    layer.tree = _check_tree(rest, SCHEMA, source, "")
    return layer


def load_layer(path: str | Path) -> Layer:
    p = Path(path)
    return check_layer(read_yaml(p), str(p), p.parent)


def load_mission_layer(path: str | Path) -> Layer:
    """A mission file: YAML as any layer; a QGroundControl .plan or a WPL 110 file (what a ground
    station saves) as its items, and the .plan's home point."""
    p = Path(path)
    try:
        if kind_of(p) == "yaml":
            return load_layer(p)
        mission, home = read_gcs_mission(p)
    except MissionFileError as e:
        raise ConfigError(str(e)) from None
    tree = {"home": {"lat_deg": home[0], "lon_deg": home[1]}} if home else {}
    layer = check_layer({**tree, "items": [item_to_yaml(i) for i in mission.items]}, str(p), p.parent)
    return layer


def read_mission(path: str | Path) -> tuple[Mission, tuple[float, float] | None]:
    """A mission file of any format, and its home point if the file has one: YAML's home (or the
    default configuration's), a .plan's plannedHomePosition, a WPL file's home row (None if it has
    none: `bridge.files.mission.from_wpl`). MissionFileError for a ground-station file that cannot
    be read, ConfigError for a YAML one."""
    if kind_of(path) == "yaml":
        cfg = load(mission=path)
        return cfg.mission, (cfg.home_lat_deg, cfg.home_lon_deg)
    return read_gcs_mission(path)


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _defaults(schema: dict) -> dict:
    return {k: _defaults(v) if isinstance(v, dict) else v.default for k, v in schema.items()}


@dataclass
class Merged:
    """Validated layers merged (later wins) over the embedded defaults, before they are built: the
    whole schema tree, the parameters the layers set, the items and the events."""

    stack: list[Layer]  # the layers, a vehicle file named by any of them first
    tree: dict
    params: dict  # {PARAM_NAME: value}: only those set by a layer (the rest are defaults or follow the vehicle)
    items: list
    items_source: str
    events: list


def _vehicle_path(layer: Layer, name: str) -> Path:
    """The vehicle file a layer's `vehicle:` names (relative to the layer's file). One that cannot
    be opened is that layer's error, naming its file, the key and the value: the file named is not
    at fault, and may not exist."""
    vpath = (layer.base_dir or Path.cwd()) / name
    at = f"{layer.source}: vehicle: {show_path(name)}"
    where = "" if str(vpath) == name else f" ({show_path(vpath)})"  # where a relative name was looked for
    try:
        with open(vpath, "rb"):
            pass
    except FileNotFoundError:
        raise ConfigError(f"{at}: no such file{where}") from None
    except IsADirectoryError:
        raise ConfigError(f"{at}: is a directory{where}; expected a vehicle file (YAML)") from None
    except OSError as e:
        raise ConfigError(f"{at}: cannot read{where}: {e.strerror or e}") from None
    except ValueError:  # a name with a NUL byte in it
        raise ConfigError(f"{at}: a file name cannot hold a NUL byte") from None
    return vpath


def merge(layers: list[Layer]) -> Merged:
    # a vehicle file named by any layer is inserted just above the defaults
    vehicle_layers = []
    for layer in layers:
        name = layer.tree.get("vehicle")
        if name:
            vpath = _vehicle_path(layer, name)
            vl = load_layer(vpath)
            given = {"vehicle": "vehicle" in vl.tree, "items": vl.items is not None, "events": vl.events is not None}
            for key in VEHICLE_EXCLUDED:
                if given[key]:
                    raise ConfigError(f"{vpath}: {key}: not allowed in a vehicle file, which sets the vehicle "
                                      f"(plant, autopilot, sensors, ...); give {key} in the configuration or "
                                      "mission that names it")
            vehicle_layers = [vl]
    stack = vehicle_layers + layers
    tree = _defaults(SCHEMA)
    params: dict = {}
    items: list = []
    items_source = "configuration"
    events: list = []
    for layer in stack:
        tree = _merge(tree, layer.tree)
        params.update(layer.params)
        if layer.items is not None:
            items = layer.items
            items_source = layer.source
        if layer.events is not None:
            events = layer.events
    return Merged(stack, tree, params, items, items_source, events)


def standalone(layers: list[Layer], name: str | None = None) -> dict:
    """One mission mapping, needing no other file, that configures what `layers` do: every key of
    the schema tree explicit (so that the embedded defaults may change under it), the parameters
    the layers set (the others still follow the vehicle's settings, as in any file), the items and
    the events. `check_layer` of it, assembled alone, builds the SimConfig `assemble(layers)` builds
    (tests/files/test_config.py checks it on every shipped mission). Used to write a campaign's cases."""
    m = merge(layers)
    tree = _merge(m.tree, {"vehicle": ""})
    if name is not None:
        tree["name"] = name
    elif not tree["name"]:
        tree["name"] = assemble(layers).name
    out = dict(tree)
    if m.params:
        out["autopilot"] = {BY_NAME[k].yaml: _param_yaml(k, v) for k, v in m.params.items()}
    out["items"] = [{kind: _sparse(values, ITEM_SCHEMAS[kind])} for kind, values in m.items]
    out["events"] = [{"at_s": e.at_s, e.kind: _sparse(e.value, EVENT_SCHEMAS[e.kind])
                      if isinstance(EVENT_SCHEMAS[e.kind], dict) else e.value} for e in m.events]
    return out


def _param_yaml(name: str, value: float | int):
    """A parameter's value as a file gives it: a choice by its name, a number as it is."""
    p = BY_NAME[name]
    return p.choices[int(value)] if p.choices else value


def _sparse(values: dict, schema: dict) -> dict:
    """A validated item's or event's values without the keys left at a default of null."""
    return {k: v for k, v in values.items() if not (v is None and schema[k].default is None and not schema[k].required)}


def assemble(layers: list[Layer]) -> SimConfig:
    """Merge validated layers (later wins) over the embedded defaults into a SimConfig."""
    m = merge(layers)
    stack, tree, params, items, items_source, events = m.stack, m.tree, m.params, m.items, m.items_source, m.events
    sources = tuple(layer.source for layer in stack)
    cfg = _build(tree, params, items, events, sources, [(layer.source, layer.tree) for layer in stack])
    cfg = replace(cfg, items_source=items_source)
    why = params_problem(cfg.params)
    if why:
        last = sources[-1] if sources else "configuration"
        src = next((layer.source for layer in reversed(stack) if layer.params), last)
        raise ConfigError(f"{src}: autopilot: the parameters do not work together: {why}")
    return cfg


def params_problem(values: Mapping[str, float | int]) -> str | None:
    """Why these parameter values (each valid on its own) give the firmware no controller, or an
    estimator that diverges; None if they work (autopilot.control.selection.design_problem)."""
    from autopilot.control.selection import design_problem
    from autopilot.params import Params

    params = Params(values=values)
    return design_problem(params, 1.0 / int(params["LOOP_RATE_HZ"]))


def _build(tree: dict, params: dict, items: list, events: list, sources: tuple,
           layers_meta: list[tuple[str, dict]]) -> SimConfig:
    pl = tree["plant"]
    rud = pl["rudder"]
    rudder = RudderParams(
        limit_rad=math.radians(rud["limit_deg"]),
        rate_limit_radps=math.inf if rud["rate_limit_dps"] is None else math.radians(rud["rate_limit_dps"]),
        lag_s=rud["lag_s"],
    )
    prop = PropellerParams(lag_s=pl["propeller"]["lag_s"], max_speed_radps=pl["propeller"]["max_speed_radps"])
    if pl["model"] == "linear":
        hull = LinearHull(**pl["linear"], surge_speed_mps=pl["surge_speed_mps"])
    else:
        nps = pl["nps_auv2"]
        factors = {c: f for c, f in nps["scale"].items() if c != "all"}
        try:
            hull = scaled(factors, nps["scale"]["all"], mass_kg=nps["mass_kg"], Iz_kgm2=nps["Iz_kgm2"],
                          surge_speed_mps=pl["surge_speed_mps"])
        except ValueError as e:
            src = _source_of(layers_meta, "plant.nps_auv2")
            raise ConfigError(f"{src}: plant.nps_auv2: {e}") from None
    env = tree["environment"]
    environment = Environment(
        env["current"]["speed_mps"], math.radians(env["current"]["direction_deg"]), env["yaw_moment_Nm"]
    )
    ini = tree["initial"]
    initial = InitialState(
        math.radians(ini["heading_deg"]), ini["north_m"], ini["east_m"], ini["sway_mps"],
        math.radians(ini["yaw_rate_dps"]), math.radians(ini["rudder_deg"]),
        pl["surge_speed_mps"] if pl["model"] == "linear" else ini["surge_mps"],
    )
    # Every parameter's value: the table's defaults, except that the firmware's rudder travel and
    # servo full scale, cruise speed and ESC full scale, and its navigation filter's measurement
    # figures, follow the vehicle unless set explicitly.
    vehicle_derived = {
        "RUD_LIMIT_DEG": min(45.0, rud["limit_deg"]),
        "RUD_SCALE_DEG": min(90.0, rud["limit_deg"]),  # the emulated servo's ±1 is its travel
        "ESC_MAX_RADS": prop.max_speed_radps,
        "SPD_CRUISE": pl["surge_speed_mps"],
    }
    vehicle_derived.update(filter_figures(NavNoise(**tree["sensors"]["nav"])))
    params = {**{p.name: p.default for p in PARAMS}, **vehicle_derived, **params}
    mission_items = tuple(item_from_yaml(kind, v) for kind, v in items)
    sens = tree["sensors"]
    rate = int(params["LOOP_RATE_HZ"])
    esc_rate = sens["esc_status_rate_hz"]
    if esc_rate is not None and not _divides(esc_rate, rate):
        src = _source_of(layers_meta, "sensors.esc_status_rate_hz")
        hint = ", ".join(f"{rate / d:g}" for d in range(1, rate + 1) if rate % d == 0 and rate / d >= 10)
        raise ConfigError(
            f"{src}: sensors.esc_status_rate_hz: {esc_rate:g} does not divide the loop rate of {rate} Hz; "
            f"allowed: {hint} Hz"
        )
    files = [src for src in sources if src.endswith((".yaml", ".yml"))]  # not the command line's overrides
    name = tree["name"] or (Path(files[-1]).stem if files else "default")
    return SimConfig(
        name=name,
        seed=tree["seed"],
        plant=PlantParams(hull=hull, rudder=rudder, propeller=prop),
        environment=environment,
        home_lat_deg=tree["home"]["lat_deg"],
        home_lon_deg=tree["home"]["lon_deg"],
        initial=initial,
        params=params,
        mission=Mission(mission_items, name),
        events=tuple(sorted(events, key=lambda e: e.at_s)),
        duration_s=tree["duration_s"],
        max_duration_s=tree["max_duration_s"],
        substeps=pl["substeps"],
        nav_noise=NavNoise(**sens["nav"]),
        esc_status_rate_hz=esc_rate,
        bus=_bus_spec(tree["bus"], layers_meta),
        bus_wait_s=tree["bus"]["wait_s"],
        node_names=dict(tree["bus"]["node_names"]),
        sources=sources,
    )


def nav_overrides(kind: str) -> dict[str, Any]:
    """Dotted-key overrides that give a run the `ideal` navigation sensor (the paper's) or the
    NPS AUV II's `realistic` set, whatever the files say."""
    nav = {"ideal": NavNoise(), "realistic": REALISTIC_NAV}[kind]
    return {f"sensors.nav.{k}": getattr(nav, k) for k in SCHEMA["sensors"]["nav"]}


def filter_figures(nav: NavNoise) -> dict[str, float]:
    """The navigation filter's measurement parameters for a sensor: each output's white noise and
    its quantisation (a uniform error of variance step²/12), at least the parameter's minimum (an
    ideal sensor gets a filter that follows it, not a singular one)."""
    def figure(name: str, sd: float, step: float) -> float:
        p = BY_NAME[name]
        return float(min(p.max, max(p.min, math.sqrt(sd * sd + step * step / 12.0))))

    return {
        "EST_HDG_NOISE": figure("EST_HDG_NOISE", nav.heading_noise_deg, nav.heading_resolution_deg),
        "EST_RATE_NOISE": figure("EST_RATE_NOISE", nav.yaw_rate_noise_dps, nav.yaw_rate_resolution_dps),
        "EST_VEL_NOISE": figure("EST_VEL_NOISE", nav.velocity_noise_mps, nav.velocity_resolution_mps),
        "EST_POS_NOISE": figure("EST_POS_NOISE", nav.position_noise_m, nav.position_resolution_m),
        "EST_GBIAS_INIT": figure("EST_GBIAS_INIT", abs(nav.yaw_rate_bias_dps), 0.0),
    }


def check_reach(cfg: "SimConfig") -> None:
    """Before a mission runs: a latitude/longitude waypoint must lie within LOCAL_MAX_M of home, as
    a north/east one must. A mission planned elsewhere (a WPL file holds no home, so it runs on the
    configuration's) would otherwise send the vehicle thousands of kilometres and never finish.
    (Converting such a file is fine: only running it is refused.)"""
    from autopilot.geo import LocalFrame

    far = first_out_of_reach(cfg.mission, LocalFrame(cfg.home_lat_deg, cfg.home_lon_deg))
    if far:
        raise ConfigError(f"{cfg.items_source}: items[{far[0]}].waypoint: {far[1]} (set home: to the mission's area)")


def _bus_spec(bus: dict, layers_meta) -> BusSpec:
    text = bus["interface"] if bus["channel"] is None else f"{bus['interface']}:{bus['channel']}"
    try:
        return parse_bus_spec(text)
    except BusSpecError as e:
        src = _source_of(layers_meta, "bus.interface")
        raise ConfigError(f"{src}: bus: {str(e).removeprefix('--can ')}") from None


def _divides(task_rate_hz: float, base_rate_hz: int) -> bool:
    d = base_rate_hz / task_rate_hz
    return abs(d - round(d)) < 1e-9 and round(d) >= 1


def _source_of(layers_meta: list[tuple[str, dict]], dotted: str) -> str:
    """The last layer that set a dotted key (for error messages about merged values)."""
    found = "configuration"
    for source, tree in layers_meta:
        node = tree
        for k in dotted.split("."):
            if not isinstance(node, dict) or k not in node:
                break
            node = node[k]
        else:
            found = source
    return found


def override_layer(overrides: Mapping[str, Any]) -> Layer:
    """Dotted-key overrides ({"autopilot.controller": "hosmc"}) as the layer "command line"."""
    nested: dict = {}
    for dotted, value in overrides.items():
        node = nested
        *head, last = dotted.split(".")
        for k in head:
            node = node.setdefault(k, {})
        node[last] = value
    return check_layer(nested, "command line")


def override_params(overrides: Mapping[str, Any] | None) -> dict[str, float | int]:
    """The firmware parameters that dotted-key overrides set ({PARAM_NAME: value})."""
    return override_layer(overrides).params if overrides else {}


def load(
    config: str | Path | None = None,
    mission: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> SimConfig:
    """The configuration from optional config and mission files plus dotted-key overrides.

    Overrides use the files' key paths, e.g. {"autopilot.controller": "smc_paper",
    "plant.model": "linear", "autopilot.rate_hz": 100}.
    """
    layers = []
    if config is not None:
        layers.append(load_layer(config))
    if mission is not None:
        layers.append(load_mission_layer(mission))
    if overrides:
        layers.append(override_layer(overrides))
    return assemble(layers)


def param_keys() -> list[str]:
    return [f"autopilot.{p.yaml}" for p in PARAMS]
