"""Campaign files (`config/campaigns/*.yaml`): a base mission, what to vary, how to sample it, and
what every run and the whole campaign must meet. Loading one validates everything and draws every
case before anything runs; the engine is `bridge.tools.campaign`.

    name: robust_linear
    mission: ../missions/paper_step.yaml    # a path (relative to this file) or a shipped mission's
                                            # name, an inline mission mapping, or a list of them
    set: {autopilot.controller: hosmc}      # fixed overrides of every case
    vary:                                   # mission keys by their path, each with one distribution
      plant.linear.a11: {scale: [0.6, 1.4]}         # a factor on the base value
      environment.yaw_moment_Nm: {uniform: [-400, 400]}
      autopilot.rate_hz: {grid: [50, 100]}          # every value, crossed with the rest
    samples: 200                            # draws of the random distributions (uniform, normal,
    seed: 1                                 #   scale, choice), the same draws at every grid point
    sampling: random                        # or latin_hypercube
    variants:                               # each case flown again with these keys changed (its twin)
      ideal: {sensors.nav.heading_noise_deg: 0, sensors.nav.yaw_rate_noise_dps: 0}
    require:                                # bridge/files/criteria.py
      - settling_time_2pct_s <= 16          # every leg of every run
      - p95(rudder_total_variation_deg) <= 9   # over the campaign
      - p95(rudder_total_variation_deg / ideal.rudder_total_variation_deg) <= 1.5   # paired with the twin

A case is the base mission with its overrides: `Campaign.case_mapping` gives it as one stand-alone
mission mapping (`config.standalone`: every key explicit, no vehicle file), which is what a worker
runs and what a worst case is written as. Its id is a hash of that mission's canonical JSON, of its
overrides, and of the base mission file's content. The draws derive from the seed alone (case s of a
random campaign draws the same values whatever `samples` is, so raising it extends a campaign), so
any number of workers, here or on a cluster, runs the same cases.

A variant's twin of a case is that case (the same draws, its noise seed too: common random
numbers) with the variant's keys applied last; its id hashes the case's overrides and the
variant's, so that its row is resumed as any run is. Variants are not part of the campaign's
identity: adding one to a campaign runs only the twins.

Every problem is one ConfigError line naming the file, the key path, the value and what is allowed.
A value a distribution can draw outside its key's range is refused here; a combination that fails
only once assembled (a controller with no design, a mass matrix that is not physical) is that
case's error when it runs, and the campaign goes on.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import random
import re
from dataclasses import dataclass, field
from pathlib import Path
from statistics import NormalDist
from typing import Any, Iterator, Mapping, Sequence

from autopilot.mission import HeadingLeg, Waypoint, item_number
from autopilot.params import BY_YAML, ParamDef
from bridge.files import config
from bridge.files.config import ITEM_SCHEMAS, EVENT_SCHEMAS, SCHEMA, ConfigError, Leaf, _show, _unknown
from bridge.files.criteria import VARIANT_NAME, Criterion, item_numbers, parse_criteria
from bridge.files.shipped import relative_or_shipped
from bridge.files.text import show_key

MAX_SAMPLES = 1_000_000
MAX_CASES = 1_000_000


@dataclass(frozen=True)
class Special:
    """An entry of CAMPAIGN_SCHEMA that is not a single Leaf: its shape and meaning."""

    shape: str  # "mission", "paths", "distributions", "variants", "criteria"
    doc: str
    required: bool = False


# The campaign file's keys, in one place: scalars as config.Leaf, the structured keys as Special,
# and each distribution's table in DISTRIBUTIONS.
CAMPAIGN_SCHEMA: dict = {
    "name": Leaf("str", "", doc="default: the file's name"),
    "description": Leaf("str", ""),
    "mission": Special("mission", "the base mission: a path relative to this file or a shipped mission's name, an "
                                  "inline mission mapping, or a list of them (each one a grid point, named by its "
                                  "name:)",
                       required=True),
    "set": Special("paths", "mission keys by their path (plant.rudder.limit_deg, autopilot.controller, "
                            "items[0].heading.heading_deg, events[1].at_s), each with the value every case takes"),
    "vary": Special("distributions", "mission keys by their path, each with one distribution of DISTRIBUTIONS"),
    "samples": Leaf("int", None, 1, MAX_SAMPLES, nullable=True,
                    doc="no random draws: the grid alone (required when vary has a random distribution)"),
    "seed": Leaf("int", 0, 0, 2**32 - 1, doc="the draws' seed (the mission's own seed: vary or set `seed`)"),
    "sampling": Leaf("choice", "random", choices=("random", "latin_hypercube"),
                     doc="independent draws, or a Latin hypercube over the samples"),
    "timeout_s": Leaf("float", 600.0, 1.0, 7 * 86400.0, "s",
                      doc="wall-clock time one run may take; past it the run is stopped and recorded as timed out"),
    "worst": Leaf("int", 3, 0, 1000, doc="the worst cases of each criterion written as stand-alone missions"),
    "variants": Special("variants", "named variants (ideal, nominal, ...), each a mapping of mission keys by their "
                                    "path with the value it gives them: every case is flown again as each variant, "
                                    "with the same draws, and a criterion reads the twin's metrics as "
                                    "VARIANT.METRIC"),
    "require": Special("criteria", "pass/fail criteria, each 'METRIC OP NUMBER' (every leg or waypoint of "
                                   "every run) or 'AGG(METRIC) OP NUMBER' over the campaign; METRIC may be "
                                   "abs(METRIC), a difference or a ratio of two metrics of the same leg (a - b, "
                                   "a / b), a variant's metric (ideal.METRIC), and may name one leg or waypoint "
                                   "(leg2.overshoot_pct); OP one of <=, <, >=, >; AGG pNN (a percentile), mean, "
                                   "median, min or max; 'MISSION: CRITERION' (or {MISSION: CRITERION}) judges "
                                   "one base mission's runs"),
}

_NUMBER = Leaf("float", None, doc="")
DISTRIBUTIONS: dict = {
    "uniform": Special("range", "[lo, hi]: uniform (integers: each whole number in it equally likely)"),
    "normal": {
        "mean": Leaf("float", None),
        "sd": Leaf("float", None, 0.0, math.inf),
        "lo": Leaf("float", None, nullable=True, doc="not truncated below"),
        "hi": Leaf("float", None, nullable=True, doc="not truncated above"),
    },
    "scale": Special("range", "[lo, hi]: the base value times a factor uniform in [lo, hi]; or a distribution of "
                              "the factor ({normal: ...}, {grid: [...]}, {choice: [...]}, {uniform: [...]})"),
    "choice": Special("values", "[a, b, ...]: one of them, equally likely"),
    "grid": Special("values", "[a, b, ...]: every one of them, crossed with the other grids and the samples"),
}
RANDOM_KINDS = ("uniform", "normal", "scale", "choice")

_ITEM_PATH = re.compile(r"^(items|events)\[(\d+)\]\.(.+)$")


class _ParamLeaf:
    """A firmware parameter seen as a Leaf (coerce, allowed, kind) for `vary` and `set`."""

    def __init__(self, p: ParamDef) -> None:
        self.p = p
        self.kind = "choice" if p.choices else ("int" if p.integer else "float")
        self.nullable = False
        self.lo, self.hi = p.min, p.max

    def coerce(self, value: Any) -> Any:
        v = self.p.coerce(value)
        return self.p.choices[int(v)] if self.p.choices else v  # a choice as its name, as files give it

    def allowed(self) -> str:
        return self.p.allowed()


@dataclass(frozen=True)
class Axis:
    """One key of `vary`: its path, its distribution, and how to coerce what it draws."""

    path: str
    kind: str  # uniform, normal, scale, choice, grid
    spec: Any  # (lo, hi); {mean, sd, lo, hi}; [values]; for scale: (inner kind, inner spec)
    leaf: Any = field(compare=False, repr=False)

    @property
    def random(self) -> bool:
        return self.kind in RANDOM_KINDS and not (self.kind == "scale" and self.spec[0] == "grid")

    @property
    def points(self) -> int:
        """How many values a grid axis takes."""
        return len(self.spec[1] if self.kind == "scale" else self.spec)

    def grid_values(self, base: "Base") -> list:
        """A grid axis's values in a base mission (a grid of factors multiplies its value)."""
        if self.kind == "scale":
            v = base_value(base, self.path)
            return [self.leaf.coerce(v * f) for f in self.spec[1]]
        return list(self.spec)

    @property
    def column_type(self) -> str:
        """"float", "int", "str" or "bool": the type of its column in the results."""
        return {"float": "float", "int": "int", "bool": "bool"}.get(self.leaf.kind, "str")

    def canonical(self) -> list:
        return [self.path, self.kind, _jsonable(self.spec)]


@dataclass(frozen=True)
class Base:
    """A base mission: its name, its stand-alone mapping (with the campaign's `set:`), where it came
    from, and what its report holds: the numbers of its heading legs' and its waypoints' items
    (autopilot.mission.item_number), which name their columns (leg3., wp4.)."""

    name: str
    mapping: dict = field(repr=False)
    source: str
    digest: str  # sha256 of the mission's canonical JSON and of its file's content
    legs: tuple[int, ...]
    waypoints: tuple[int, ...]
    params: Mapping[str, Any] = field(repr=False, compare=False)  # every parameter's value, for scale:


@dataclass(frozen=True)
class Variant:
    """One entry of `variants:`: its name and the key paths it sets, on top of every case."""

    name: str
    overrides: dict


@dataclass(frozen=True)
class Case:
    index: int
    case_id: str
    mission: str  # the base mission's name
    inputs: dict  # {path: value} of every varied key, as a file gives it
    variant: str | None = None  # a twin: the variant it is flown as
    variant_of: str | None = None  # a twin: its case's id


@dataclass
class Campaign:
    source: str
    name: str
    description: str
    bases: list[Base]
    set: dict
    axes: list[Axis]
    samples: int | None
    seed: int
    sampling: str
    timeout_s: float
    worst: int
    criteria: list[Criterion]
    spec: dict = field(repr=False)  # the file's content, validated (kept with the results)
    variants: list[Variant] = field(default_factory=list)
    _draws: list | None = field(default=None, repr=False)

    @property
    def grid_axes(self) -> list[Axis]:
        return [a for a in self.axes if not a.random]

    @property
    def random_axes(self) -> list[Axis]:
        return [a for a in self.axes if a.random]

    @property
    def legs(self) -> tuple[int, ...]:
        """The item numbers that are a heading leg in any base mission (their columns legN.)."""
        return item_numbers(b.legs for b in self.bases)

    @property
    def waypoints(self) -> tuple[int, ...]:
        """The item numbers that are a waypoint in any base mission (their columns wpN.)."""
        return item_numbers(b.waypoints for b in self.bases)

    @property
    def size(self) -> int:
        n = len(self.bases) * (self.samples or 1)
        for a in self.grid_axes:
            n *= a.points
        return n

    @property
    def identity(self) -> str:
        """What decides the cases (the bases, set, vary, the sampling and its seed), as a hash: a
        results file holds the results of one identity. `samples` takes part only in a Latin
        hypercube, where every draw depends on it; `require`, `worst` and `timeout_s` do not."""
        doc = {"bases": [b.digest for b in self.bases], "axes": [a.canonical() for a in self.axes],
               "seed": self.seed if self.random_axes else None,
               "sampling": self.sampling if self.random_axes else None,
               "samples": self.samples if self.sampling == "latin_hypercube" and self.random_axes else None}
        return _digest(doc)[:16]

    def cases(self) -> Iterator[Case]:
        """Every case, in index order: the missions, then each grid axis in file order (the last
        fastest), then the samples."""
        draws = self._all_draws()
        index = 0
        for base in self.bases:
            grids = [[(a.path, v) for v in a.grid_values(base)] for a in self.grid_axes]
            for point in itertools.product(*grids):
                for s in range(self.samples or 1):
                    inputs = dict(point)
                    if draws:  # a factor's product differs between base missions: {mission: value}
                        inputs.update({k: v[base.name] if isinstance(v, dict) else v for k, v in draws[s].items()})
                    ordered = {a.path: inputs[a.path] for a in self.axes}
                    yield Case(index, case_id(base, ordered), base.name, ordered)
                    index += 1

    def runs(self) -> Iterator[Case]:
        """What runs: every case, each followed by its twin as each variant."""
        variants = {v.name: v for v in self.variants}
        bases = {b.name: b for b in self.bases}
        for case in self.cases():
            yield case
            for v in variants.values():
                yield Case(case.index, case_id(bases[case.mission], case.inputs, v.overrides), case.mission,
                           case.inputs, v.name, case.case_id)

    @property
    def run_count(self) -> int:
        return self.size * (1 + len(self.variants))

    def case_mapping(self, case: Case) -> dict:
        """The case (or a twin) as one stand-alone mission mapping (what the worker runs, and
        `auvemu mission` on it as YAML runs the same)."""
        base = next(b for b in self.bases if b.name == case.mission)
        mapping = apply_overrides(base.mapping, case.inputs)
        if case.variant is not None:
            mapping = apply_overrides(mapping, next(v for v in self.variants if v.name == case.variant).overrides)
        return mapping

    def _all_draws(self) -> list[dict] | None:
        if self._draws is None and self.random_axes:
            self._draws = draw(self.random_axes, self.samples or 0, self.seed, self.sampling,
                               {b.name: b for b in self.bases}, self.source)
        return self._draws


def case_id(base: Base, inputs: Mapping[str, Any], variant: Mapping[str, Any] | None = None) -> str:
    """A case's id, or with a variant's overrides its twin's."""
    doc = {"base": base.digest, "overrides": inputs}
    if variant is not None:
        doc["variant"] = variant
    return _digest(doc)[:16]


def _digest(doc: Any) -> str:
    return hashlib.sha256(canonical_json(doc).encode()).hexdigest()


def canonical_json(doc: Any) -> str:
    """The canonical JSON of a case (sorted keys, no spaces, floats as their shortest repr)."""
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


def _jsonable(x: Any) -> Any:
    if isinstance(x, tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, list):
        return [_jsonable(v) for v in x]
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    return x


# ---- loading ------------------------------------------------------------------------------------


def load(path: str | Path, metrics: Mapping[str, Sequence[str]], samples: int | None = None) -> Campaign:
    """Read and validate a campaign file and everything it names; `metrics` are the metric names a
    criterion may use, by family ({"leg": LEG_KEYS, "wp": WAYPOINT_KEYS}); `samples` replaces the
    file's (`auvemu campaign --samples N`)."""
    p = Path(path)
    data = config.read_yaml(p)
    return check(data, str(p), p.parent, metrics, samples)


def check(data: dict, source: str, base_dir: Path, metrics: Mapping[str, Sequence[str]],
          samples: int | None = None) -> Campaign:
    for key in data:
        if key not in CAMPAIGN_SCHEMA:
            raise _unknown(source, "", key, CAMPAIGN_SCHEMA)
    values = {}
    for key, spec in CAMPAIGN_SCHEMA.items():
        if isinstance(spec, Leaf):
            values[key] = _coerce(spec, data[key], source, key) if key in data else spec.default
    if samples is not None:
        values["samples"] = _coerce(Leaf("int", None, 1, MAX_SAMPLES), samples, "--samples", "")
    if "mission" not in data:
        raise ConfigError(f"{source}: mission: missing; expected {CAMPAIGN_SCHEMA['mission'].doc}")
    fixed = _check_paths(data.get("set", {}), source, "set")
    name = values["name"] or (Path(source).stem if source.endswith((".yaml", ".yml")) else "campaign")
    bases = _check_bases(data["mission"], source, base_dir, fixed, name)
    axes = _check_vary(data.get("vary", {}), source, bases, fixed)
    variants = _check_variants(data.get("variants", {}), source, bases)
    c = Campaign(source=source, name=name, description=values["description"], bases=bases, set=fixed, axes=axes,
                 samples=values["samples"], seed=values["seed"], sampling=values["sampling"],
                 timeout_s=values["timeout_s"], worst=values["worst"],
                 criteria=parse_criteria(data.get("require", []), source, metrics,
                                         {b.name: (b.legs, b.waypoints) for b in bases}, [v.name for v in variants]),
                 spec={k: v for k, v in data.items() if k != "mission"}, variants=variants)
    where = "--samples" if samples is not None else f"{source}: samples"
    if c.random_axes and c.samples is None:
        raise ConfigError(f"{source}: samples: missing; vary draws {c.random_axes[0].path} at random "
                          f"({c.random_axes[0].kind}), so give the number of samples, an integer in [1, {MAX_SAMPLES}]")
    if not c.random_axes and c.samples is not None:
        raise ConfigError(f"{where}: {c.samples}: vary has no random distribution (only grid), so every sample "
                          "would be the same run; remove samples, or vary a key with uniform, normal, scale or choice")
    if not c.random_axes and c.sampling != "random":
        raise ConfigError(f"{source}: sampling: {c.sampling}: vary has no random distribution to sample")
    if c.size > MAX_CASES:
        raise ConfigError(f"{source}: vary: {c.size} cases (missions × grid × samples); expected at most {MAX_CASES}")
    c._all_draws()  # every draw checked against its key's range now, before anything runs
    return c


def _coerce(leaf, value: Any, source: str, path: str) -> Any:
    try:
        return leaf.coerce(value)
    except ValueError as e:
        raise ConfigError(f"{source}: {path}: {e}" if path else f"{source} {e}") from None


def _check_bases(data: Any, source: str, base_dir: Path, fixed: dict, campaign: str) -> list[Base]:
    entries = data if isinstance(data, list) else [data]
    if isinstance(data, list) and not data:
        raise ConfigError(f"{source}: mission: [] is empty; expected a mission file, a mapping, or a list of them")
    bases: list[Base] = []
    for i, entry in enumerate(entries):
        where = f"mission[{i}]" if isinstance(data, list) else "mission"
        default_name = None
        if isinstance(entry, str):
            try:  # a path relative to the campaign file, or a shipped mission's name
                mpath = relative_or_shipped(entry, base_dir, "missions", "mission")
            except ValueError as e:
                raise ConfigError(f"{source}: {where}: {e}") from None
            if not mpath.is_file():
                raise ConfigError(f"{source}: {where}: {_show(entry)}: no such mission file ({mpath})")
            layer = config.load_mission_layer(mpath)
            content = mpath.read_bytes()
        elif isinstance(entry, dict):
            layer = config.check_layer(entry, f"{source} ({where})", base_dir)
            content = canonical_json(entry).encode()
            if not layer.tree.get("name"):
                default_name = campaign if len(entries) == 1 else f"{campaign}-{i + 1}"
        else:
            raise ConfigError(f"{source}: {where}: {_show(entry)} is not allowed; expected a mission file's path "
                              "or an inline mission mapping")
        bases.append(_base([layer], content, source, where, fixed, default_name))
    names = [b.name for b in bases]
    for n in names:
        if names.count(n) > 1:
            raise ConfigError(f"{source}: mission: two base missions are named {n!r}; give each a name: of its own")
    return bases


def _base(layers: list, content: bytes, source: str, where: str, fixed: dict, name: str | None) -> Base:
    merged = config.merge(layers)
    cfg = config.assemble(layers)  # the base mission must be valid on its own
    config.check_reach(cfg)
    if not cfg.mission.items and cfg.duration_s is None:
        raise ConfigError(f"{source}: {where}: the mission has no items and no duration_s, so there is nothing "
                          "to run; expected at least one heading, waypoint, speed or hold item, or duration_s")
    mapping = config.standalone(layers, name)
    if not any("interface" in (layer.tree.get("bus") or {}) for layer in merged.stack):
        mapping["bus"]["interface"] = "memory"  # a campaign runs on the in-memory bus unless the mission says otherwise
    for path in fixed:
        leaf_of(path, source, "set", mapping)
    mapping = apply_overrides(mapping, fixed)
    try:
        cfg = config.assemble([config.check_layer(mapping, f"{source}: set")])
    except ConfigError as e:
        raise ConfigError(f"{e} (mission {cfg.name!r} with the campaign's set:)") from None
    legs = tuple(item_number(i) for i, item in enumerate(cfg.mission.items) if isinstance(item, HeadingLeg))
    waypoints = tuple(item_number(i) for i, item in enumerate(cfg.mission.items) if isinstance(item, Waypoint))
    digest = _digest({"mission": mapping, "file": hashlib.sha256(content).hexdigest()})
    return Base(mapping["name"], mapping, source, digest, legs, waypoints, dict(cfg.params))


def _check_variants(data: Any, source: str, bases: list[Base]) -> list[Variant]:
    """`variants:`: names, each with the key paths it sets; every base mission with each variant's
    keys must be a valid mission, and no two variants may fly the same twin."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: variants: {_show(data)} is not allowed; expected a mapping of variant names to "
                          "the mission keys each one sets, e.g. {ideal: {sensors.nav.heading_noise_deg: 0}}")
    out: list[Variant] = []
    for name, body in data.items():
        where = f"variants.{show_key(name)}"
        if not isinstance(name, str) or not VARIANT_NAME.match(name):
            raise ConfigError(f"{source}: {where}: not a variant's name; expected a name of letters, digits and _ "
                              "that does not begin with a digit and is not legN or wpN (ideal, nominal)")
        if not isinstance(body, dict) or not body:
            raise ConfigError(f"{source}: {where}: {_show(body)} is not allowed; expected a mapping of one or more "
                              "mission key paths to the values the variant gives them")
        overrides = _check_paths(body, source, where)
        for b in bases:
            for path in overrides:
                leaf_of(path, source, where, b.mapping)
            try:
                config.assemble([config.check_layer(apply_overrides(b.mapping, overrides), f"{source}: {where}")])
            except ConfigError as e:
                raise ConfigError(f"{e} (mission {b.name!r} as the variant {name})") from None
        same = next((v.name for v in out if v.overrides == overrides), None)
        if same is not None:
            raise ConfigError(f"{source}: {where}: sets what variants.{same} sets; expected each variant to differ")
        out.append(Variant(name, overrides))
    return out


# ---- key paths ----------------------------------------------------------------------------------


def leaf_of(path: str, source: str, where: str, mapping: dict | None = None):
    """The Leaf (or parameter) a mission key path names; ConfigError if it names none. With a base
    mission's mapping, an item or event path must name an item or event it has, of that kind."""
    m = _ITEM_PATH.match(path)
    if m:
        section, index, rest = m.group(1), int(m.group(2)), m.group(3)
        schemas = ITEM_SCHEMAS if section == "items" else EVENT_SCHEMAS
        kind, _, key = rest.partition(".")
        if section == "events" and rest == "at_s":
            leaf = Leaf("float", None, 0.0, 1e7, "s")
            kind = None
        elif kind not in schemas:
            raise _unknown(source, f"{where}.{section}[{index}]", kind, (*(("at_s",) if section == "events" else ()),
                                                                        *schemas))
        else:
            spec = schemas[kind]
            if isinstance(spec, dict):
                if key not in spec:
                    raise _unknown(source, f"{where}.{section}[{index}].{kind}", key, spec)
                leaf = spec[key]
            elif key:
                raise ConfigError(f"{source}: {where}.{path}: {kind} takes one value; expected "
                                  f"{section}[{index}].{kind}")
            else:
                leaf = spec
        if mapping is not None:
            entries = mapping.get(section) or []
            if index >= len(entries):
                raise ConfigError(f"{source}: {where}.{path}: the mission {mapping.get('name')!r} has "
                                  f"{len(entries)} {section}; expected an index below {len(entries)}")
            if kind is not None and kind not in entries[index]:
                have = next(k for k in entries[index] if k != "at_s")
                raise ConfigError(f"{source}: {where}.{path}: {section}[{index}] of the mission "
                                  f"{mapping.get('name')!r} is a {have}, not a {kind}")
        return leaf
    if path.startswith("autopilot."):
        rel = path[len("autopilot."):]
        p = BY_YAML.get(rel)
        if p is None:
            import difflib

            near = difflib.get_close_matches(rel, list(BY_YAML), n=1)
            hint = f" (did you mean 'autopilot.{near[0]}'?)" if near else ""
            raise ConfigError(f"{source}: {where}.{show_key(path)}: unknown key{hint}; see `auvemu params list` for "
                              "the allowed keys")
        if p.readonly:
            raise ConfigError(f"{source}: {where}.{path}: {p.name} is read-only")
        return _ParamLeaf(p)
    node: Any = SCHEMA
    done = where
    for part in path.split("."):
        if not isinstance(node, dict) or part not in node:
            if isinstance(node, dict):
                raise _unknown(source, done, part, (*node, *(("autopilot", "items[N]", "events[N]")
                                                             if node is SCHEMA else ())))
            raise ConfigError(f"{source}: {done}: {node.allowed()} has no key {show_key(part)}")
        node = node[part]
        done = f"{done}.{part}"
    if isinstance(node, dict):
        raise ConfigError(f"{source}: {where}.{path}: a section, not a key; expected one of its keys: "
                          + ", ".join(f"{path}.{k}" for k in node))
    if path in ("name", "description", "vehicle"):
        raise ConfigError(f"{source}: {where}.{path}: cannot be varied or set"
                          + ("; the vehicle file is read into every case: vary its keys (plant..., sensors...)"
                             if path == "vehicle" else ""))
    return node


def _check_paths(data: Any, source: str, where: str) -> dict:
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: {where}: {_show(data)} is not allowed; expected a mapping of mission key paths")
    out = {}
    for path, value in data.items():
        if not isinstance(path, str):
            raise ConfigError(f"{source}: {where}.{show_key(path)}: not a key path; expected e.g. plant.rudder.limit_deg")
        leaf = leaf_of(path, source, where)
        out[path] = _coerce(leaf, value, source, f"{where}.{path}")
    return out


def apply_overrides(mapping: dict, overrides: Mapping[str, Any]) -> dict:
    """A copy of a stand-alone mission mapping with each key path set."""
    out = copy.deepcopy(mapping)
    for path, value in overrides.items():
        m = _ITEM_PATH.match(path)
        if m:
            entry = out[m.group(1)][int(m.group(2))]
            kind, _, key = m.group(3).partition(".")
            if key:
                entry[kind][key] = value
            else:
                entry[kind] = value
        elif path.startswith("autopilot."):
            out.setdefault("autopilot", {})[path[len("autopilot."):]] = value
        else:
            node = out
            *head, last = path.split(".")
            for k in head:
                node = node[k]
            node[last] = value
    return out


def base_value(base: Base, path: str) -> Any:
    """The value a key path has in a base mission (a parameter's as the firmware gets it)."""
    if path.startswith("autopilot."):
        p = BY_YAML[path[len("autopilot."):]]
        given = (base.mapping.get("autopilot") or {}).get(p.yaml)
        return given if given is not None else base.params[p.name]
    m = _ITEM_PATH.match(path)
    if m:
        entry = base.mapping[m.group(1)][int(m.group(2))]
        kind, _, key = m.group(3).partition(".")
        if kind == "at_s":
            return entry["at_s"]
        return entry[kind].get(key) if key else entry[kind]
    node: Any = base.mapping
    for k in path.split("."):
        node = node[k]
    return node


# ---- vary ---------------------------------------------------------------------------------------


def _check_vary(data: Any, source: str, bases: list[Base], fixed: dict) -> list[Axis]:
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: vary: {_show(data)} is not allowed; expected a mapping of mission key paths "
                          "to distributions")
    axes = []
    for path, dist in data.items():
        if not isinstance(path, str):
            raise ConfigError(f"{source}: vary.{show_key(path)}: not a key path; expected e.g. plant.rudder.limit_deg")
        where = f"vary.{path}"
        leaf = leaf_of(path, source, "vary")
        if path in fixed:
            raise ConfigError(f"{source}: {where}: also in set:; a key is either set or varied")
        for b in bases:
            leaf_of(path, source, "vary", b.mapping)
        if not isinstance(dist, dict) or len(dist) != 1:
            got = ", ".join(map(show_key, list(dist)[:5])) if isinstance(dist, dict) else _show(dist)
            raise ConfigError(f"{source}: {where}: {got or '{}'} is not a distribution; expected exactly one of "
                              + ", ".join(DISTRIBUTIONS))
        (kind, body), = dist.items()
        if kind not in DISTRIBUTIONS:
            raise _unknown(source, where, kind, DISTRIBUTIONS)
        spec = _check_distribution(kind, body, leaf, source, f"{where}.{kind}", bases, path)
        axes.append(Axis(path, kind, spec, leaf))
    return axes


def _numeric(leaf, source: str, where: str, kind: str) -> None:
    if leaf.kind not in ("float", "int"):
        raise ConfigError(f"{source}: {where}: {kind} draws numbers, and this key takes {leaf.allowed()}; "
                          "use choice or grid")


def _range(body: Any, source: str, where: str) -> tuple[float, float]:
    if (not isinstance(body, list) or len(body) != 2
            or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) for x in body)):
        raise ConfigError(f"{source}: {where}: {_show(body)} is not allowed; expected [lo, hi], two numbers")
    lo, hi = float(body[0]), float(body[1])
    if lo > hi:
        raise ConfigError(f"{source}: {where}: [{body[0]}, {body[1]}]: lo {body[0]} is above hi {body[1]}; expected "
                          "[lo, hi] with lo ≤ hi")
    return lo, hi


def _values(body: Any, leaf, source: str, where: str) -> list:
    if not isinstance(body, list) or not body:
        raise ConfigError(f"{source}: {where}: {_show(body)} is not allowed; expected a list of one or more values")
    out = [_coerce(leaf, v, source, f"{where}[{i}]") for i, v in enumerate(body)]
    seen = [canonical_json(v) for v in out]
    for i, v in enumerate(seen):
        if v in seen[:i]:
            raise ConfigError(f"{source}: {where}[{i}]: {_show(body[i])} is listed twice; expected each value once")
    return out


def _check_distribution(kind: str, body: Any, leaf, source: str, where: str, bases: list[Base], path: str):
    if kind == "uniform":
        _numeric(leaf, source, where, kind)
        lo, hi = _range(body, source, where)
        ends = (math.ceil(lo), math.floor(hi)) if leaf.kind == "int" else (lo, hi)
        if ends[0] > ends[1]:
            raise ConfigError(f"{source}: {where}: [{body[0]}, {body[1]}] holds no whole number; the key takes "
                              f"{leaf.allowed()}")
        for name, x in zip(("lo", "hi"), ends):
            _coerce(leaf, x, source, f"{where}: {name}")
        return (lo, hi)
    if kind == "normal":
        if leaf.kind != "float":
            raise ConfigError(f"{source}: {where}: normal draws real numbers, and this key takes {leaf.allowed()}; "
                              "use uniform, choice or grid")
        values = config._check_tree(body, DISTRIBUTIONS["normal"], source, where)
        for k in ("mean", "sd"):
            if values.get(k) is None:
                raise ConfigError(f"{source}: {where}.{k}: missing; expected {DISTRIBUTIONS['normal'][k].allowed()}")
        spec = {"mean": values["mean"], "sd": values["sd"], "lo": values.get("lo"), "hi": values.get("hi")}
        if spec["lo"] is not None and spec["hi"] is not None and spec["lo"] >= spec["hi"]:
            raise ConfigError(f"{source}: {where}: lo {spec['lo']:g} is not below hi {spec['hi']:g}; expected lo < hi")
        for k in ("lo", "hi"):
            if spec[k] is not None:
                _coerce(leaf, spec[k], source, f"{where}.{k}")
        if spec["sd"] == 0.0:
            _coerce(leaf, spec["mean"], source, f"{where}.mean")
        return spec
    if kind == "scale":
        if leaf.kind != "float":
            raise ConfigError(f"{source}: {where}: scale multiplies a real number, and this key takes "
                              f"{leaf.allowed()}; use uniform, choice or grid")
        for b in bases:
            v = base_value(b, path)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"{source}: {where}: the mission {b.name!r} has {path}: {_show(v)}, which no "
                                  "factor multiplies; use uniform or grid")
        factor = _NUMBER
        if isinstance(body, list):
            inner_kind, inner = "uniform", _range(body, source, where)
        elif isinstance(body, dict) and len(body) == 1 and next(iter(body)) in ("uniform", "normal", "choice", "grid"):
            (inner_kind, inner_body), = body.items()
            inner = _check_distribution(inner_kind, inner_body, factor, source, f"{where}.{inner_kind}", bases, path)
        else:
            raise ConfigError(f"{source}: {where}: {_show(body)} is not allowed; expected [lo, hi], a factor's "
                              "range, or one of {uniform: [lo, hi]}, {normal: {mean, sd}}, {choice: [...]}, "
                              "{grid: [...]} for the factor")
        if inner_kind != "normal":  # the ends of a range, or every factor listed (a normal's draws are checked)
            for b in bases:
                v = base_value(b, path)
                for f in inner:
                    try:
                        leaf.coerce(v * f)
                    except ValueError:
                        raise ConfigError(f"{source}: {where}: the factor {f:g} makes {v:g} × {f:g} = {v * f:g} in the "
                                          f"mission {b.name!r}; expected {leaf.allowed()}") from None
        return (inner_kind, inner)
    # choice, grid
    return _values(body, leaf, source, where)


# ---- drawing ------------------------------------------------------------------------------------


def _u(seed: int, *key) -> float:
    """A uniform number in [0, 1) that depends on the seed and the key alone (random.Random's string
    seeding hashes with SHA-512, the same on every platform and Python version)."""
    return random.Random("/".join(map(str, (seed, *key)))).random()


def draw(axes: list[Axis], samples: int, seed: int, sampling: str, bases: Mapping[str, Base], source: str) -> list[dict]:
    """The random axes' values of each sample, {path: value}, each checked against its key's range."""
    if sampling == "latin_hypercube":
        strata = {}
        for a in axes:
            perm = list(range(samples))
            random.Random(f"{seed}/lhs/{a.path}").shuffle(perm)
            strata[a.path] = perm
        us = [{a.path: (strata[a.path][s] + _u(seed, s, a.path)) / samples for a in axes} for s in range(samples)]
    else:
        us = [{a.path: _u(seed, s, a.path) for a in axes} for s in range(samples)]
    out = []
    for s, row in enumerate(us):
        values = {}
        for a in axes:
            values[a.path] = _checked(a, _inverse(a, row[a.path], bases), source, s)
        out.append(values)
    return out


def _checked(a: Axis, v: Any, source: str, s: int) -> Any:
    if isinstance(v, dict):  # scale: one value per base mission
        return {k: _checked(a, x, source, s) for k, x in v.items()}
    try:
        return a.leaf.coerce(v)
    except ValueError as e:
        hint = "; truncate it with lo and hi" if a.kind == "normal" else ""
        raise ConfigError(f"{source}: vary.{a.path}.{a.kind}: sample {s} draws {v!r}, which the key refuses: "
                          f"{e}{hint}") from None


def _inverse(a: Axis, u: float, bases: Mapping[str, Base]) -> Any:
    kind, spec = a.kind, a.spec
    if kind == "scale":
        inner_kind, inner = spec
        f = _inverse(Axis(a.path, inner_kind, inner, _NUMBER), u, bases)
        values = {name: base_value(b, a.path) * f for name, b in bases.items()}
        first = next(iter(values.values()))
        return first if all(v == first for v in values.values()) else values
    return _inverse_of(kind, spec, u, a.leaf.kind == "int")


def _inverse_of(kind: str, spec: Any, u: float, integer: bool = False) -> Any:
    if kind == "uniform":
        lo, hi = spec
        if integer:
            a, b = math.ceil(lo), math.floor(hi)
            return min(b, a + math.floor(u * (b - a + 1)))
        return lo + u * (hi - lo)
    if kind == "normal":
        if spec["sd"] == 0.0:
            return spec["mean"]
        d = NormalDist(spec["mean"], spec["sd"])
        p_lo = 0.0 if spec["lo"] is None else d.cdf(spec["lo"])
        p_hi = 1.0 if spec["hi"] is None else d.cdf(spec["hi"])
        p = p_lo + u * (p_hi - p_lo)
        p = min(max(p, 1e-300), 1.0 - 2.0**-53)
        x = d.inv_cdf(p)
        if spec["lo"] is not None:
            x = max(x, spec["lo"])
        if spec["hi"] is not None:
            x = min(x, spec["hi"])
        return x
    # choice
    return spec[min(len(spec) - 1, math.floor(u * len(spec)))]
