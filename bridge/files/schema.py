"""JSON Schema (draft 2020-12) of every kind of file users edit, generated from the schema tables.

Nothing here is written by hand: each schema is built from the tables the loader checks files
against — `config.SCHEMA` (with `Leaf`'s types, ranges, units, choices and docs), `ITEM_SCHEMAS`,
`EVENT_SCHEMAS` and the firmware's parameter table (`autopilot.params.PARAMS`, the `autopilot:`
section). A change to a table changes the schema; `tests/files/test_schema.py` fails until the
files in `config/schema/` are regenerated (`auvemu schema all --out config/schema`), and checks
the schemas against the loader in both directions with an independent validator (jsonschema).

The schemas use only keywords that mean the same in draft 7 and in 2020-12 (`type`, `enum`,
`minimum`, `properties`, `patternProperties`, `required`, `additionalProperties`, `items` with one
schema, `oneOf`, `if`/`else`, `$ref` into `$defs`), so that editors implementing draft 7 (the
VS Code YAML extension, yaml-language-server) check them fully.

A kind of file is one entry of `KINDS`. A new kind (the campaign and fleet files, say) registers
with one entry there, whose `build` makes the root schema's body from that file's own table with
the helpers below (`leaf()` for one `Leaf`, `tree()` for a mapping of them, `autopilot_section()`
and `param_defs()` for firmware parameters), for example:

    Kind("campaign", "auvemu campaign file", "Many missions run as one campaign.",
         build=lambda: {"type": "object", **tree(CAMPAIGN_SCHEMA)}, file_match=("campaigns/*.yaml",),
         limits=("...what the loader checks that JSON Schema cannot say...",))

Then `auvemu schema campaign` prints it, `auvemu schema all --out config/schema` writes
`config/schema/campaign.schema.json`, and the tests require every shipped file that `file_match`
finds under `config/` to name that schema in its first line and to pass it.
"""

from __future__ import annotations

import difflib
import fnmatch
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any, Callable

from autopilot.params import PARAMS, ParamDef
from bridge.files.config import (
    EVENT_AT, EVENT_SCHEMAS, ITEM_SCHEMAS, NAV_ONLY_FAULTS, SCHEMA, VEHICLE_EXCLUDED, WAYPOINT_POSITIONS, Leaf,
)
from bridge.files.campaign import MAX_CASES
from bridge.files.mission import LOCAL_MAX_M
from bridge.files.shipped import shipped_dir

DRAFT = "https://json-schema.org/draft/2020-12/schema"
SCHEMA_DIR = shipped_dir() / "schema"
MODELINE = "# yaml-language-server: $schema="


class SchemaKindError(ValueError):
    """An unknown kind of file, as one line."""


# ---- the pieces, from the tables --------------------------------------------------------------

def _default(value: Any) -> Any:
    """A default as an editor shows it: floats to 12 significant digits (20.0, not 19.999999999999996)."""
    return float(f"{value:.12g}") if isinstance(value, float) else value


def leaf(spec: Leaf) -> dict:
    """One `Leaf`: its JSON type, range, choices, default, and a description with the unit."""
    allowed = spec.allowed()
    description = allowed if spec.nullable or not spec.doc else f"{spec.doc} ({allowed})"
    out: dict = {"description": description}
    if spec.kind == "choice":
        out["enum"] = [*spec.choices, *([None] if spec.nullable else [])]
    elif spec.kind == "name":  # a string, or a whole number taken as its digits (mcast's bus number)
        out["type"] = ["string", "integer", "null"] if spec.nullable else ["string", "integer"]
    else:
        t = {"float": "number", "int": "integer", "str": "string", "bool": "boolean"}[spec.kind]
        out["type"] = [t, "null"] if spec.nullable else t
        if spec.pattern:
            out["pattern"] = f"^{spec.pattern}$"
        if spec.kind in ("float", "int"):
            if not math.isinf(spec.lo):
                out["minimum"] = spec.lo
            if not math.isinf(spec.hi):
                out["maximum"] = spec.hi
    if spec.default is not None or (spec.nullable and not spec.needed):
        out["default"] = _default(spec.default)
    return out


def tree(spec: dict, *, required: bool = False) -> dict:
    """A mapping of `Leaf`s and sub-mappings: an object of exactly these keys. With `required`
    (mission items, events), the keys that must be given (`Leaf.needed`) are listed."""
    props = {k: tree(v) if isinstance(v, dict) else leaf(v) for k, v in spec.items()}
    out: dict = {"type": "object", "properties": props, "additionalProperties": False}
    need = [k for k, v in spec.items() if isinstance(v, Leaf) and v.needed] if required else []
    if need:
        out["required"] = need
    return out


def param(p: ParamDef) -> dict:
    """One firmware parameter under `autopilot:`: by name or number for the enums (and true/false
    for the on/off ones, as YAML 1.1 reads an unquoted on), else a number or integer in its range."""
    when = "; takes effect at the next start" if p.reboot_required else ""
    out: dict = {"description": f"{p.doc} ({p.allowed()}). Parameter {p.name}{when}."}
    if p.choices:
        names = list(p.choices.values())
        out["enum"] = [*names, *p.choices, *([False, True] if set(names) == {"off", "on"} else [])]
        out["default"] = p.choices[p.default]
    else:
        out["type"] = "integer" if p.integer else "number"
        out["minimum"], out["maximum"] = p.min, p.max
        out["default"] = _default(p.default)
    return out


def _settable() -> list[ParamDef]:
    return [p for p in PARAMS if not p.readonly]  # a read-only parameter in a file is refused


def param_defs() -> dict:
    """Every settable parameter's schema, by name, and every section of their YAML paths, as
    `autopilot.<section>`: the `$defs` that `autopilot_section()` refers to."""
    defs = {p.name: param(p) for p in _settable()}
    sections = sorted({tuple(p.yaml.split(".")[:i]) for p in _settable() for i in range(1, p.yaml.count(".") + 1)},
                      key=lambda s: (len(s), s))
    for s in sections:
        defs[".".join(("autopilot", *s))] = _section(s)
    return defs


def _ref(name: str) -> dict:
    return {"$ref": f"#/$defs/{name}"}


def _section(prefix: tuple[str, ...]) -> dict:
    """The mapping at one section of the parameters' YAML paths. Its keys are the next part of a
    path (a parameter, or a section nested further); the loader also takes a dotted rest of a path
    as one key (`hosmc.beta: 1` beside `hosmc: {beta: 1}`), which `patternProperties` allows
    without offering it for completion."""
    n = len(prefix)
    below = [p for p in _settable() if tuple(p.yaml.split("."))[:n] == prefix]
    props: dict = {}
    patterns: dict = {}
    for p in below:
        rest = p.yaml.split(".")[n:]
        for i in range(1, len(rest) + 1):
            key, target = ".".join(rest[:i]), (_ref(p.name) if i == len(rest)
                                               else _ref(".".join(("autopilot", *prefix, *rest[:i]))))
            if i == 1:
                props.setdefault(key, target)
            else:
                patterns.setdefault("^" + re.escape(key) + "$", target)
    where = ".".join(("autopilot", *prefix))
    names = ", ".join(p.name for p in below)
    out: dict = {"type": "object", "description": f"{where}: parameters {names}", "properties": props}
    if patterns:
        out["patternProperties"] = patterns
    out["additionalProperties"] = False
    return out


def autopilot_section() -> dict:
    out = _section(())
    out["description"] = ("the firmware's parameters, by the YAML keys `auvemu params list` shows (the same "
                          "names, units and ranges as over MAVLink)")
    return out


def _waypoint_position() -> dict:
    """A waypoint gives one pair of WAYPOINT_POSITIONS, both keys (not null), and not the others."""
    def one(pair):
        others = [k for other in WAYPOINT_POSITIONS if other != pair for k in other]
        return {"required": list(pair),
                "properties": {**{k: {"not": {"type": "null"}} for k in pair}, **{k: {"type": "null"} for k in others}}}

    return {"oneOf": [one(pair) for pair in WAYPOINT_POSITIONS]}


def item_def() -> dict:
    kinds = {}
    for kind, spec in ITEM_SCHEMAS.items():
        body = tree(spec, required=True)
        if kind == "waypoint":
            body.update(_waypoint_position())
        kinds[kind] = body
    return {"type": "object", "description": "one mission item: exactly one of " + ", ".join(ITEM_SCHEMAS),
            "properties": kinds, "additionalProperties": False, "minProperties": 1, "maxProperties": 1}


def event_def() -> dict:
    kinds: dict = {"at_s": leaf(EVENT_AT)}
    for kind, spec in EVENT_SCHEMAS.items():
        kinds[kind] = tree(spec, required=True) if isinstance(spec, dict) else leaf(spec)
    kinds["node"]["if"] = {"properties": {"name": {"const": "nav"}}}
    kinds["node"]["else"] = {"properties": {k: {"type": "null"} for k in NAV_ONLY_FAULTS}}  # the nav node's only
    return {"type": "object", "description": "one simulation event: at_s and exactly one of " + ", ".join(EVENT_SCHEMAS),
            "properties": kinds, "required": ["at_s"], "additionalProperties": False,
            "minProperties": 2, "maxProperties": 2}


def _layer(exclude: tuple[str, ...] = ()) -> dict:
    """A configuration, mission or vehicle file: SCHEMA's sections, `autopilot:`, `items:` and
    `events:`, less `exclude`. An empty file (null) is an empty configuration."""
    props = tree(SCHEMA)["properties"]
    props["autopilot"] = autopilot_section()
    props["items"] = {"type": "array", "description": "the mission's items, in order (heading legs, waypoints, "
                      "speed changes, holds)", "items": _ref("item")}
    props["events"] = {"type": "array", "description": "simulation events at given times (faults, currents, "
                       "yaw moments, a stuck rudder)", "items": _ref("event")}
    props = {k: v for k, v in props.items() if k not in exclude}
    defs = param_defs()
    if "items" in props:
        defs["item"] = item_def()
    if "events" in props:
        defs["event"] = event_def()
    return {"type": ["object", "null"], "properties": props, "additionalProperties": False, "$defs": defs}


# ---- the kinds ----------------------------------------------------------------------------------

COMMON_LIMITS = (
    "the firmware parameters together (autopilot:): the node IDs must differ, and the design model and "
    "sliding surfaces must leave a controller design and an estimator that converges",
    "sensors.esc_status_rate_hz must divide the loop rate (autopilot.rate_hz)",
    "bus.interface must be one of python-can's interfaces (they depend on its version), memory or loopback; "
    "memory takes no channel, and every interface but virtual and loopback needs one",
    "NaN (.nan) is refused; JSON has no NaN, so a schema cannot refuse it",
    "YAML itself: syntax, a key given twice, and YAML 1.1's unquoted on/off/yes/no, which auvemu reads as "
    "booleans (quote them where a string is meant)",
)
CONFIG_LIMITS = (
    "vehicle: the file must exist and hold a valid vehicle (see the vehicle schema)",
    "a latitude/longitude waypoint at 0, 0 (to MAVLink's 1e-7°) is refused: it means no position",
    f"a latitude/longitude waypoint more than {LOCAL_MAX_M / 1000:g} km from home is refused when the mission runs",
)


@dataclass(frozen=True)
class Kind:
    """One kind of user file: its schema and where its shipped files are."""

    name: str
    title: str
    description: str
    build: Callable[[], dict]  # the root schema's body, from the kind's tables
    file_match: tuple[str, ...]  # its shipped files: globs relative to config/ (also for an editor's settings)
    aliases: tuple[str, ...] = ()
    limits: tuple[str, ...] = field(default=())  # what the loader checks that the schema cannot

    @property
    def file_name(self) -> str:
        return f"{self.name}.schema.json"

    @property
    def path(self) -> Path:
        return SCHEMA_DIR / self.file_name

    def matches(self, rel: str | PurePosixPath) -> bool:
        """Whether a shipped file (its path relative to config/) is of this kind."""
        rel = str(PurePosixPath(rel))
        return any(fnmatch.fnmatchcase(rel, g) and rel.count("/") == g.count("/") for g in self.file_match)


KINDS: dict[str, Kind] = {}


def register(kind: Kind) -> Kind:
    for name in (kind.name, *kind.aliases):
        if name in KINDS or name == "all":
            raise ValueError(f"schema kind {name!r} is registered twice")
    for name in (kind.name, *kind.aliases):
        KINDS[name] = kind
    return kind


register(Kind(
    "config", "auvemu configuration or mission file",
    "A configuration or mission file of auvemu (one schema: the loader treats them alike). Every key is "
    "optional and overrides the embedded defaults; a key that is not here is an error.",
    build=_layer, file_match=("default.yaml", "missions/*.yaml"), aliases=("configuration", "mission"),
    limits=COMMON_LIMITS + CONFIG_LIMITS,
))
register(Kind(
    "vehicle", "auvemu vehicle file",
    "A vehicle file of auvemu, named by a configuration's or mission's `vehicle:`: the vehicle's plant, "
    "autopilot parameters and sensors (any configuration key but " + ", ".join(VEHICLE_EXCLUDED) + ").",
    build=lambda: _layer(exclude=VEHICLE_EXCLUDED), file_match=("vehicles/*.yaml",), limits=COMMON_LIMITS,
))


def _fleet() -> dict:
    """A fleet file (bridge/files/fleet.py): FLEET_SCHEMA's keys, and `vehicles`, a list of entries
    that each take VEHICLE_KEYS and, as overrides, everything a configuration file takes."""
    from bridge.files.fleet import FLEET_SCHEMA, MAX_VEHICLES, VEHICLE_KEYS

    layer = _layer()
    entry = {"type": "object", "properties": {**layer["properties"], **tree(VEHICLE_KEYS)["properties"]},
             "additionalProperties": False}
    props = tree({k: v for k, v in FLEET_SCHEMA.items() if k != "vehicles"})["properties"]
    props["vehicles"] = {"type": "array", "minItems": 1, "maxItems": MAX_VEHICLES, "items": entry,
                         "description": f"the vehicles, 1 to {MAX_VEHICLES}: each its own firmware, plant, bus, "
                                        "parameter file and logs"}
    return {"type": "object", "properties": props, "required": ["vehicles"], "additionalProperties": False,
            "$defs": layer["$defs"]}


register(Kind(
    "fleet", "auvemu fleet file",
    "A fleet file of auvemu (auvemu run --fleet FILE): several vehicles on one clock for one ground station.",
    build=_fleet, file_match=("fleets/*.yaml",),
    limits=COMMON_LIMITS + ("two vehicles may not share a system ID, a name, a TCP port, a parameter file, a "
                            "mission store, a CAN log, or a CAN channel on a bus that is not in-process",
                            "a vehicle's mission and config files must exist and load"),
))


def _campaign() -> dict:
    """A campaign file (bridge/files/campaign.py): CAMPAIGN_SCHEMA's scalars as they are, its
    structured keys (mission, set, vary, require) by their shapes, each distribution of
    DISTRIBUTIONS by its own."""
    from bridge.files.campaign import CAMPAIGN_SCHEMA, DISTRIBUTIONS, Special
    from bridge.files.criteria import VARIANT_NAME

    layer = _layer()
    mission_obj = {k: v for k, v in layer.items() if k != "$defs"}
    by_name = {"type": "string", "description": "a mission file relative to this file, or a shipped mission's name "
                                                "(paper_step)"}
    one_mission = {"oneOf": [by_name, {**mission_obj, "type": "object"}]}
    pair = {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}
    values = {"type": "array", "minItems": 1}
    dists: dict = {}
    for name, spec in DISTRIBUTIONS.items():
        if isinstance(spec, dict):
            body = tree(spec)
            body["required"] = [k for k in ("mean", "sd") if k in spec]
        elif spec.shape == "range":
            body = dict(pair)
        else:
            body = dict(values)
        body["description"] = spec.doc if isinstance(spec, Special) else f"{name}: a truncatable normal distribution"
        dists[name] = body
    factor = {"type": "object", "properties": {k: v for k, v in dists.items() if k != "scale"},
              "additionalProperties": False, "minProperties": 1, "maxProperties": 1}
    dists["scale"] = {"description": dists["scale"]["description"], "oneOf": [pair, factor]}
    distribution = {"type": "object", "description": "exactly one distribution: " + ", ".join(DISTRIBUTIONS),
                    "properties": dists, "additionalProperties": False, "minProperties": 1, "maxProperties": 1}
    props: dict = {}
    for key, spec in CAMPAIGN_SCHEMA.items():
        if isinstance(spec, Leaf):
            props[key] = leaf(spec)
        elif spec.shape == "mission":
            props[key] = {"description": spec.doc, "oneOf": [*one_mission["oneOf"],
                                                             {"type": "array", "minItems": 1, "items": one_mission}]}
        elif spec.shape == "paths":
            props[key] = {"type": "object", "description": spec.doc}
        elif spec.shape == "distributions":
            props[key] = {"type": "object", "description": spec.doc, "additionalProperties": distribution}
        elif spec.shape == "variants":
            props[key] = {"type": "object", "description": spec.doc, "additionalProperties": False,
                          "patternProperties": {VARIANT_NAME.pattern: {
                              "type": "object", "minProperties": 1,
                              "description": "mission keys by their path, each with the value this variant gives it"}}}
        else:  # criteria
            one_mission = {"type": "object", "minProperties": 1, "maxProperties": 1,
                           "additionalProperties": {"type": "string"},
                           "description": "one base mission's criterion: {MISSION: CRITERION}"}
            props[key] = {"type": "array", "description": spec.doc,
                          "items": {"oneOf": [{"type": "string"}, one_mission]}}
    return {"type": "object", "properties": props, "additionalProperties": False,
            "required": [k for k, v in CAMPAIGN_SCHEMA.items() if isinstance(v, Special) and v.required],
            "$defs": layer["$defs"]}


register(Kind(
    "campaign", "auvemu campaign file",
    "A campaign file of auvemu (auvemu campaign FILE): a base mission, the mission keys to vary and how, "
    "how many samples, and the criteria every run and the whole campaign must meet.",
    build=_campaign, file_match=("campaigns/*.yaml",),
    limits=COMMON_LIMITS + (
        "set: and vary: keys are mission keys by their path (plant.rudder.limit_deg, items[0].heading.heading_deg): "
        "each must exist in the mission, and every value a distribution can draw must be in that key's range",
        "require: each criterion must follow its grammar (docs/campaigns.md), its metrics must be metrics of a leg "
        "or a waypoint, a leg or waypoint it names must exist in the mission, a mission it is scoped to must be "
        "one of the campaign's by its name, a variant it reads must be one of variants:, and a difference must be "
        "of two metrics of one unit",
        "variants: each variant's keys are mission keys by their path, each base mission with them must load, and "
        "no two variants may set the same",
        "samples is required when vary: has a random distribution (uniform, normal, scale, choice), and "
        "sampling: latin_hypercube needs one; the missions times the grid times the samples may not exceed "
        f"{MAX_CASES} cases",
        "the mission, a file or inline, must load as a mission does (see the config schema)",
    ),
))


def kinds() -> list[Kind]:
    """Every kind once, in registration order."""
    return list(dict.fromkeys(KINDS.values()))


def kind(name: str) -> Kind:
    try:
        return KINDS[name]
    except KeyError:
        near = difflib.get_close_matches(name, [*KINDS, "all"], n=1)
        hint = f" (did you mean '{near[0]}'?)" if near else ""
        names = ", ".join(k.name + (f" ({', '.join(k.aliases)})" if k.aliases else "") for k in kinds())
        raise SchemaKindError(f"schema: unknown kind {name[:60]!r}{hint}; expected one of {names}, or all") from None


def generate(k: Kind) -> dict:
    comment = ("Generated by `auvemu schema " + k.name + "` from auvemu's schema tables; do not edit. Checked "
               "when auvemu loads the file, not here: " + "; ".join(k.limits) + ".")
    return {"$schema": DRAFT, "title": k.title, "description": k.description, "$comment": comment, **k.build()}


def render(k: Kind) -> str:
    """The schema as the text of its file."""
    return json.dumps(generate(k), indent=2, ensure_ascii=False, allow_nan=False) + "\n"


def of_shipped(path: str | Path) -> Kind | None:
    """The kind of a shipped YAML file under config/, or None."""
    try:
        rel = PurePosixPath(Path(path).resolve().relative_to(shipped_dir()).as_posix())
    except ValueError:  # not under config/
        return None
    return next((k for k in kinds() if k.matches(rel)), None)


def modeline(k: Kind, yaml_file: str | Path) -> str:
    """The first line that names the schema for yaml-language-server, relative to the file."""
    rel = os.path.relpath(k.path, Path(yaml_file).resolve().parent)
    return MODELINE + PurePosixPath(Path(rel)).as_posix()
