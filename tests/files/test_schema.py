"""The JSON Schemas of the user files (`auvemu schema`, bridge/files/schema.py, docs/schema.md):
fresh in config/schema/, named by every shipped YAML file's first line, valid draft 2020-12, and
checked by an independent validator (jsonschema) against the loader in both directions on a corpus
of bad and good files — built from the schema tables, from the file fuzzer's mutations and by
hypothesis: every file the loader refuses, the schema refuses, except for the documented rules
JSON Schema cannot express; every file the schema refuses, the loader refuses, with no exception."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import jsonschema
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from autopilot.params import PARAMS
from bridge.files import config, schema
from bridge.files.config import EVENT_SCHEMAS, ITEM_SCHEMAS, SCHEMA, VEHICLE_EXCLUDED, ConfigError, Leaf
from bridge.files.shipped import shipped_dir
from bridge.files.yamlio import StrictDumper, StrictLoader
from conftest import ROOT

CONFIG_DIR = shipped_dir()

VALIDATORS = {k.name: jsonschema.Draft202012Validator(schema.generate(k)) for k in schema.kinds()}

# The loader's refusals that the schema cannot express (schema.COMMON_LIMITS, CONFIG_LIMITS, and
# docs/schema.md), by the loader's message. Only in the direction "loader refuses, schema accepts".
EXCEPTIONS = {
    "parameters together": re.compile(r": autopilot: the parameters do not work together: "),
    "ESC rate divides the loop rate": re.compile(r": sensors\.esc_status_rate_hz: \S+ does not divide the loop rate"),
    "bus interface and channel": re.compile(r": bus: "),
    "NaN": re.compile(r": nan is not allowed; expected"),
    "waypoint at 0, 0": re.compile(r"\.waypoint: latitude .* which means no position"),
}
ANOTHER_FILE = "vehicle: a file that is not there or not a valid vehicle"  # the message names that file
# ... or, one that cannot be opened, the file whose `vehicle:` names it, the key and the value
VEHICLE_NOT_THERE = r": vehicle: .+: (no such file|is a directory|cannot read|a file name cannot hold a NUL byte)"


# ---- the files in the repository -----------------------------------------------------------------

def test_the_shipped_schemas_are_the_generated_ones():
    stale = [k.file_name for k in schema.kinds() if not k.path.is_file() or k.path.read_text() != schema.render(k)]
    assert stale == [], "regenerate them: auvemu schema all --out config/schema"
    assert sorted(p.name for p in schema.SCHEMA_DIR.iterdir()) == sorted(k.file_name for k in schema.kinds())


@pytest.mark.parametrize("kind", schema.kinds(), ids=lambda k: k.name)
def test_each_schema_is_valid_draft_2020_12_with_the_tables_in_it(kind):
    doc = json.loads(kind.path.read_text())
    jsonschema.Draft202012Validator.check_schema(doc)
    assert doc["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    if kind.name == "fleet":  # the configuration's tables are in each vehicle entry
        assert doc["required"] == ["vehicles"] and doc["properties"]["vehicles"]["minItems"] == 1
        doc = {**doc["properties"]["vehicles"]["items"], "$defs": doc["$defs"], "$comment": doc["$comment"]}
        assert doc["properties"]["sysid"]["maximum"] == 254
    if kind.name == "campaign":  # the configuration's tables are in the inline base mission
        assert doc["required"] == ["mission"]
        assert doc["properties"]["samples"]["minimum"] == 1 and doc["properties"]["sampling"]["enum"] == [
            "random", "latin_hypercube"]
        dist = doc["properties"]["vary"]["additionalProperties"]
        assert set(dist["properties"]) == {"uniform", "normal", "scale", "choice", "grid"} and dist["maxProperties"] == 1
        inline = doc["properties"]["mission"]["oneOf"][1]
        doc = {**inline, "$defs": doc["$defs"], "$comment": doc["$comment"]}
    plant = doc["properties"]["plant"]
    assert plant["additionalProperties"] is False
    limit = plant["properties"]["rudder"]["properties"]["limit_deg"]
    assert (limit["type"], limit["minimum"], limit["maximum"]) == ("number", 1.0, 45.0) and "deg" in limit["description"]
    assert plant["properties"]["model"]["enum"] == ["linear", "nps_auv2"]
    rate = doc["$defs"]["LOOP_RATE_HZ"]
    assert (rate["type"], rate["minimum"], rate["maximum"], rate["default"]) == ("integer", 10, 400, 50)
    assert "Hz" in rate["description"] and "next start" in rate["description"]
    assert doc["$defs"]["CTL_TYPE"]["enum"] == ["smc_paper", "hosmc_paper", "hosmc", 0, 1, 2]
    assert "SYS_PARAM_VER" not in doc["$defs"]  # read-only: a file may not set it
    for limit_text in kind.limits:
        assert limit_text in doc["$comment"]
    if kind.name in ("config", "fleet", "campaign"):  # a fleet's vehicle entry, a campaign's mission: all of it
        assert doc["$defs"]["item"]["properties"]["speed"]["required"] == ["speed_mps"]
        assert doc["$defs"]["item"]["properties"]["heading"]["required"] == ["heading_deg"]
        assert doc["$defs"]["event"]["required"] == ["at_s"]
    else:
        assert not set(VEHICLE_EXCLUDED) & set(doc["properties"])


def shipped_yaml() -> list[Path]:
    return sorted(CONFIG_DIR.rglob("*.yaml"))


@pytest.mark.parametrize("path", shipped_yaml(), ids=lambda p: str(p.relative_to(CONFIG_DIR)))
def test_every_shipped_file_names_its_schema_first_and_passes_it(path):
    kind = schema.of_shipped(path)
    assert kind is not None, f"{path}: no schema kind's file_match covers it"
    first = path.read_text().splitlines()[0]
    assert first == schema.modeline(kind, path)
    named = (path.parent / first.removeprefix(schema.MODELINE)).resolve()
    assert named == kind.path.resolve() and named.is_file()
    errors = schema_errors(kind.name, yaml.load(path.read_text(), Loader=StrictLoader))  # noqa: S506
    assert errors == []


def test_the_loader_reads_a_file_with_the_modeline_as_without(tmp_path):
    text = (CONFIG_DIR / "missions" / "lawnmower.yaml").read_text()
    assert text.startswith(schema.MODELINE)
    (tmp_path / "vehicles").mkdir()
    (tmp_path / "vehicles" / "nps_auv2.yaml").write_text((CONFIG_DIR / "vehicles" / "nps_auv2.yaml").read_text())
    (tmp_path / "missions").mkdir()
    with_line, without = tmp_path / "missions" / "a.yaml", tmp_path / "missions" / "b.yaml"
    with_line.write_text(text)
    without.write_text(text.split("\n", 1)[1])
    assert config.load(mission=with_line).mission == config.load(mission=without).mission
    assert config.load(mission=with_line).params == config.load(mission=without).params


def test_the_user_documentation_lists_what_only_auvemu_checks():
    doc = (ROOT / "docs" / "schema.md").read_text()
    for k in schema.kinds():
        assert f"config/schema/{k.file_name}" in doc
        for limit in k.limits:
            assert f"- {limit}\n" in doc
    assert "# yaml-language-server: $schema=../schema/config.schema.json" in doc
    assert "docs/schema.md" in (ROOT / "README.md").read_text()


# ---- the command ---------------------------------------------------------------------------------

def auvemu(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "bridge.cli", *args], capture_output=True, text=True, cwd=cwd)


@pytest.mark.parametrize("name", ["config", "configuration", "mission", "vehicle"])
def test_schema_prints_the_kind_and_the_aliases_print_the_same(name):
    r = auvemu("schema", name)
    assert r.returncode == 0 and r.stderr == ""
    assert r.stdout == schema.kind(name).path.read_text()


def test_schema_writes_out_and_all_writes_each_kind(tmp_path):
    r = auvemu("schema", "vehicle", "--out", str(tmp_path / "v.json"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "v.json").read_text() == schema.kind("vehicle").path.read_text()
    r = auvemu("schema", "all", "--out", str(tmp_path / "new"))
    assert r.returncode == 0, r.stderr
    for k in schema.kinds():
        assert (tmp_path / "new" / k.file_name).read_text() == k.path.read_text()
    listing = auvemu("schema")
    assert listing.returncode == 0 and [line.split()[0] for line in listing.stdout.splitlines()] == ["config", "vehicle", "fleet",
                                                                                                 "campaign"]
    for line, k in zip(listing.stdout.splitlines(), schema.kinds()):  # where the installed files are
        assert line.endswith(f"; shipped as {k.path}") and k.path.is_file()


@pytest.mark.parametrize("args, message", [
    (["schema", "armada"], "schema: unknown kind 'armada'; expected one of config (configuration, mission), vehicle, "
                           "fleet, campaign, or all"),
    (["schema", "vehicel"], "schema: unknown kind 'vehicel' (did you mean 'vehicle'?); expected one of config "
                            "(configuration, mission), vehicle, fleet, campaign, or all"),
    (["schema", "all"], "schema all: give --out DIR, the directory to write every schema in"),
    (["schema", "--out", "x.json"], "schema --out: name the KIND to write, or all (auvemu schema all --out DIR)"),
    (["schema", "config", "--out", "/nonexistent-dir/c.json"], "--out /nonexistent-dir/c.json: no such directory "
                                                                "/nonexistent-dir"),
])
def test_schema_bad_input_is_one_line(args, message):
    r = auvemu(*args)
    assert (r.returncode, r.stdout, r.stderr) == (2, "", f"auvemu: error: {message}\n")


def test_schema_output_that_cannot_be_written_is_one_line(tmp_path):
    (tmp_path / "a-file").write_text("kept\n")
    for args, message in (
        (["config", "--out", str(tmp_path)], f"--out {tmp_path}: is a directory; expected a file name"),
        (["config", "--out", "/dev/full"], "--out /dev/full: cannot write /dev/full: not a regular file"),
        (["all", "--out", str(tmp_path / "a-file")], f"--out {tmp_path / 'a-file'}: not a directory; `schema all` "
                                                     "writes one file per kind in a directory"),
    ):
        r = auvemu("schema", *args)
        assert (r.returncode, r.stdout, r.stderr) == (2, "", f"auvemu: error: {message}\n")
    assert (tmp_path / "a-file").read_text() == "kept\n"


# ---- the two directions ----------------------------------------------------------------------------

def as_json(data, memo=None):
    """What an editor validates: keys are strings (YAML aliases are followed once each: a mapping
    of aliases stays linear in size)."""
    memo = {} if memo is None else memo
    if isinstance(data, (dict, list)):
        if id(data) in memo:
            return memo[id(data)]
        if isinstance(data, dict):
            out: dict = {}
            memo[id(data)] = out
            for k, v in data.items():
                out[k if isinstance(k, str) else json.dumps(k) if isinstance(k, (bool, type(None))) else str(k)] = \
                    as_json(v, memo)
            return out
        out_list: list = []
        memo[id(data)] = out_list
        out_list.extend(as_json(v, memo) for v in data)
        return out_list
    return data


def schema_errors(kind: str, data) -> list[str]:
    """The schema's errors on a parsed file (what an editor would underline)."""
    return [f"{'/'.join(map(str, e.absolute_path))}: {e.message[:200]}"
            for e in VALIDATORS[kind].iter_errors(as_json(data))]


def loader_error(kind: str, text: str, tmp: Path) -> str | None:
    """The loader's one line for the file, or None if it loads. A vehicle file is loaded as the
    loader meets one: named by a mission's `vehicle:`."""
    tmp = tmp / kind
    tmp.mkdir(exist_ok=True)
    path = tmp / ("v.yaml" if kind == "vehicle" else "m.yaml")
    path.write_text(text)
    mission = path
    if kind == "vehicle":
        mission = tmp / "m.yaml"
        mission.write_text("vehicle: v.yaml\n")
    try:
        config.load(mission=mission)
    except ConfigError as e:
        msg = str(e)
        assert "\n" not in msg
        mine = msg.startswith(str(path)) and not re.match(re.escape(str(path)) + VEHICLE_NOT_THERE, msg)
        return msg if mine else f"{ANOTHER_FILE}: {msg}"
    return None


def exception_of(message: str) -> str | None:
    if message.startswith(ANOTHER_FILE):
        return ANOTHER_FILE
    return next((name for name, pattern in EXCEPTIONS.items() if pattern.search(message)), None)


class Tally:
    """Both verdicts on each file; what disagrees, and how many files each side refused."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.disagreements: list[str] = []
        self.both_refused = self.both_accepted = 0
        self.excepted: dict[str, int] = {}

    def check(self, kind: str, doc) -> None:
        text = yaml.dump(doc, Dumper=StrictDumper, sort_keys=False, allow_unicode=True)
        self.check_text(kind, text, doc)

    def check_text(self, kind: str, text: str, doc=None) -> None:
        refused = loader_error(kind, text, self.tmp)
        if refused and re.search(r": (YAML syntax error|line \d+, column \d+: key .* is given twice|nested too deeply"
                                 r"|a value cannot be read|not UTF-8)", refused):
            return  # not YAML the loader can read: the editor's YAML parser reports it, before any schema
        data = yaml.load(text, Loader=StrictLoader)  # noqa: S506 - a SafeLoader subclass
        if doc is not None:
            assert data == doc or _has_nan(doc), f"{doc!r} does not survive YAML"
        errors = schema_errors(kind, data)
        if refused and not errors:
            why = exception_of(refused)
            if why is None:
                self.disagreements.append(f"{kind}: loader refuses, schema accepts: {refused} | {text!r}"[:600])
            else:
                self.excepted[why] = self.excepted.get(why, 0) + 1
        elif errors and not refused:
            self.disagreements.append(f"{kind}: schema refuses ({errors[0]}), loader accepts: {text!r}"[:600])
        elif errors:
            self.both_refused += 1
        else:
            self.both_accepted += 1


def _has_nan(doc) -> bool:
    if isinstance(doc, float):
        return math.isnan(doc)
    if isinstance(doc, dict):
        return any(_has_nan(v) for v in doc.values())
    if isinstance(doc, list):
        return any(_has_nan(v) for v in doc)
    return False


def at(path: tuple, value) -> dict:
    doc = value
    for k in reversed(path):
        doc = {k: doc}
    return doc


def span(leaf: Leaf) -> float:
    return 1e-6 * max(1.0, abs(leaf.lo), abs(leaf.hi))


def good_values(leaf: Leaf) -> list:
    if leaf.kind == "choice":
        return [*leaf.choices, *([None] if leaf.nullable else [])]
    if leaf.kind == "str" and leaf.pattern:
        return ["", "org.auvemu.x", *([None] if leaf.nullable else [])]
    if leaf.kind == "str":
        return ["", "x", "a longer string, with: punctuation", *([None] if leaf.nullable else [])]
    if leaf.kind == "name":
        return ["", "x", 0, 255, *([None] if leaf.nullable else [])]
    if leaf.kind == "bool":
        return [True, False, *([None] if leaf.nullable else [])]
    out = [v for v in (leaf.default, leaf.lo, leaf.hi, (leaf.lo + leaf.hi) / 2) if v is not None and math.isfinite(v)]
    if leaf.kind == "int":
        out = [int(v) for v in out] + [float(int(leaf.lo))]  # 3.0 is an integer, as in JSON Schema
    return out + ([None] if leaf.nullable else [])


def bad_values(leaf: Leaf) -> list:
    out: list = [[1], {"a": 1}, *([] if leaf.nullable else [None])]
    if leaf.kind in ("float", "int"):
        out += ["fast", "1", True, float("inf"), -float("inf"), float("nan"), 10**400]
        if math.isfinite(leaf.lo):
            out += [leaf.lo - span(leaf), leaf.lo - 1]
        if math.isfinite(leaf.hi):
            out += [leaf.hi + span(leaf), leaf.hi + 1]
        if leaf.kind == "int":
            out.append(leaf.lo + 0.5)
    elif leaf.kind == "str":
        out += [5, 1.5, True] + (["Has Space", "x" * 81] if leaf.pattern else [])
    elif leaf.kind == "name":
        out += [1.5, True]
    elif leaf.kind == "bool":
        out += ["yes", 1, 0]
    else:
        out += ["nope", 3, True, "".join(reversed(str(leaf.choices[0]))) + "x"]
    return out


def leaves(spec: dict, prefix: tuple = ()):
    for k, v in spec.items():
        if isinstance(v, dict):
            yield from leaves(v, prefix + (k,))
        else:
            yield prefix + (k,), v


def sections(spec: dict, prefix: tuple = ()):
    for k, v in spec.items():
        if isinstance(v, dict):
            yield prefix + (k,), v
            yield from sections(v, prefix + (k,))


def item_body(kind: str) -> dict:
    """A complete item of `kind`: its needed keys (and a position, for a waypoint)."""
    body = {k: 1.0 for k, leaf in ITEM_SCHEMAS[kind].items() if leaf.needed}
    if kind == "waypoint":
        body.update(north_m=10.0, east_m=-20.0)
    return body


def test_the_corpus_from_the_tables_agrees_both_ways(tmp_path):
    t = Tally(tmp_path)
    for kind in ("config", "vehicle"):
        for doc in (None, {}, [1, 2], "text", 3, {"bogus": 1}, {1: 2}, {None: 1}, {True: 1}):
            t.check(kind, doc)
        for path, leaf in leaves(SCHEMA):
            if kind == "vehicle" and path[0] in VEHICLE_EXCLUDED:
                continue
            for v in good_values(leaf) + bad_values(leaf):
                t.check(kind, at(path, v))
        for path, spec in sections(SCHEMA):
            for v in (None, 3, "x", [], [{}], {"bogus": 1}, {next(iter(spec)) + "x": 1}):
                t.check(kind, at(path, v))
        for key in VEHICLE_EXCLUDED:
            for v in ([], "", None, "nps_auv2.yaml", [{"speed": {"speed_mps": 1}}]):
                t.check(kind, {key: v})
        # the firmware's parameters, nested and as one dotted key, and their sections
        for p in PARAMS:
            parts = tuple(p.yaml.split("."))
            values = [p.default, p.min, p.max, p.min - 1, p.max + 1, p.min - 1e-6 * max(1, abs(p.min)), "x", True,
                      None, {"a": 1}, float("nan"), p.min + 0.5]
            values += list(p.choices.values()) + list(p.choices) + ["nope", len(p.choices)]
            for v in values:
                t.check(kind, {"autopilot": at(parts, v)})
            if len(parts) > 1 and kind == "config":  # dotted keys; the vehicle's parameters are the same $defs
                for v in (p.default, p.max + 1, "x"):
                    t.check(kind, {"autopilot": {".".join(parts): v}})
                    t.check(kind, {"autopilot": at(parts[:1], {".".join(parts[1:]): v})})
            t.check(kind, {"autopilot": at(parts[:-1] + (parts[-1] + "x",), p.default)})
            if len(parts) > 1:
                for v in (None, 3, [], {}, {"bogus": 1}):
                    t.check(kind, {"autopilot": at(parts[:-1], v)})
                    t.check(kind, {"autopilot": {".".join(parts[:-1]): v}})
        for v in (None, 3, [], {}, {"bogus": 1}, {"Rate_hz": 50}, {"autopilot": {}}):
            t.check(kind, {"autopilot": v})
    # mission items
    for v in (None, {}, 3, "x", [None], [3], [[]], [{}], [{"turn": {}}]):
        t.check("config", {"items": v})
    for kind, spec in ITEM_SCHEMAS.items():
        t.check("config", {"items": [{kind: item_body(kind)}]})
        t.check("config", {"items": [{kind: item_body(kind), "bogus": {}}]})
        t.check("config", {"items": [{kind: item_body(kind), **{other: item_body(other) for other in ITEM_SCHEMAS
                                                                  if other != kind}}]})
        for v in (None, 3, [], {"bogus": 1}):
            t.check("config", {"items": [{kind: v}]})
        for name, leaf in spec.items():
            body = item_body(kind)
            t.check("config", {"items": [{kind: {k: x for k, x in body.items() if k != name}}]})
            for v in good_values(leaf) + bad_values(leaf):
                t.check("config", {"items": [{kind: {**body, name: v}}]})
    # a waypoint's position: every combination of the four keys given, null or missing
    keys = ("lat_deg", "lon_deg", "north_m", "east_m")
    values = {"lat_deg": 36.8, "lon_deg": -121.9, "north_m": 10.0, "east_m": -5.0}
    for mask in range(3 ** 4):
        body, m = {}, mask
        for k in keys:
            m, how = divmod(m, 3)
            if how == 1:
                body[k] = values[k]
            elif how == 2:
                body[k] = None
        t.check("config", {"items": [{"waypoint": body}]})
    for lat, lon in ((0, 0), (4e-8, -4e-8), (0, 1e-6)):
        t.check("config", {"items": [{"waypoint": {"lat_deg": lat, "lon_deg": lon}}]})
    # events
    for v in (None, {}, 3, [None], [{}], [{"at_s": 1}], [{"at_s": 1, "bogus": 1}]):
        t.check("config", {"events": v})
    for kind, spec in EVENT_SCHEMAS.items():
        body = {"name": "nav"} if kind == "node" else ({} if isinstance(spec, dict) else 1.0)
        t.check("config", {"events": [{"at_s": 1.0, kind: body}]})
        t.check("config", {"events": [{kind: body}]})
        other = {"current": {}} if kind != "current" else {"yaw_moment_Nm": 1.0}
        t.check("config", {"events": [{"at_s": 1.0, kind: body, **other}]})
        for v in good_values(config.EVENT_AT) + bad_values(config.EVENT_AT):
            t.check("config", {"events": [{"at_s": v, kind: body}]})
        if isinstance(spec, dict):
            for v in (None, 3, [], {"bogus": 1}):
                t.check("config", {"events": [{"at_s": 1.0, kind: v}]})
            for name, leaf in spec.items():
                t.check("config", {"events": [{"at_s": 1.0, kind: {k: x for k, x in body.items() if k != name}}]})
                for v in good_values(leaf) + bad_values(leaf):
                    t.check("config", {"events": [{"at_s": 1.0, kind: {**body, name: v}}]})
                    if kind == "node":
                        for node in config.NODE_NAMES:
                            t.check("config", {"events": [{"at_s": 1.0, "node": {"name": node, name: v}}]})
        else:
            for v in good_values(spec) + bad_values(spec):
                t.check("config", {"events": [{"at_s": 1.0, kind: v}]})
    assert t.disagreements == []
    assert t.both_refused > 2000 and t.both_accepted > 1000  # the corpus exercises both verdicts
    assert set(t.excepted) == {*EXCEPTIONS, ANOTHER_FILE}  # each documented exception is met, and only those


def test_the_file_fuzzers_mutations_agree_both_ways(tmp_path):
    """The mutated configuration and mission files of `auvemu fuzz --target files` (truncations,
    junk bytes, swapped lines, hostile numbers, wrong types, bad keys): those that are YAML at all."""
    from bridge.tools.fuzz.files import FileHarness

    t = Tally(tmp_path)
    h = FileHarness(seed=15)
    try:
        for i in range(400):
            data = h.document(("config", "mission_yaml")[i % 2])
            if len(data) > 5_000:
                continue  # deeply nested, or huge: the fuzzer's own test covers them
            try:
                text = data.decode("utf-8")
            except UnicodeDecodeError:
                continue
            t.check_text("config", text)
    finally:
        h.close()
    assert t.disagreements == []
    assert t.both_refused > 100 and t.both_accepted > 20


# ---- hypothesis: documents drawn from the tables, with hostile values ---------------------------------

# text without control characters or line separators (PyYAML does not read back every one it writes)
TEXT = st.text(st.characters(blacklist_categories=("Cs", "Cc", "Zl", "Zp")), max_size=4)
HOSTILE = st.one_of(st.none(), st.booleans(), TEXT, st.integers(-10**6, 10**6),
                    st.floats(allow_nan=True, allow_infinity=True), st.lists(st.integers(), max_size=2),
                    st.just({"x": 1}), st.just(10**400))


def leaf_values(leaf: Leaf):
    if leaf.kind in ("float", "int"):
        lo = leaf.lo if math.isfinite(leaf.lo) else -1e9
        hi = leaf.hi if math.isfinite(leaf.hi) else 1e9
        wide = (hi - lo) * 0.1 + 1
        good = (st.integers(int(math.ceil(lo)), int(math.floor(hi))) if leaf.kind == "int"
                else st.floats(lo, hi))
        return st.one_of(good, good, st.floats(lo - wide, hi + wide), st.sampled_from([lo, hi]), HOSTILE)
    return st.one_of(st.sampled_from(good_values(leaf)), HOSTILE)


def mapping_of(spec: dict):
    opt = {k: mapping_of(v) if isinstance(v, dict) else leaf_values(v) for k, v in spec.items()}
    return st.one_of(st.fixed_dictionaries({}, optional=opt), st.fixed_dictionaries({}, optional=opt),
                     st.fixed_dictionaries({"bogus": HOSTILE}, optional=opt), HOSTILE)


def param_values(p):
    good = (st.integers(int(p.min), int(p.max)) if p.integer else st.floats(p.min, p.max))
    return st.one_of(good, good, st.sampled_from([*p.choices.values(), *p.choices] or [p.default]),
                     st.floats(p.min - 10, p.max + 10), HOSTILE)


def autopilot_values():
    def key_of(p, dotted):
        return p.yaml if dotted else None

    @st.composite
    def build(draw):
        chosen = draw(st.lists(st.sampled_from(PARAMS), max_size=4, unique_by=lambda p: p.name))
        out: dict = {}
        for p in chosen:
            value = draw(param_values(p))
            parts = p.yaml.split(".")
            if len(parts) > 1 and draw(st.booleans()):
                out[".".join(parts)] = value
                continue
            node = out
            for s in parts[:-1]:
                node = node.setdefault(s, {}) if isinstance(node.get(s, {}), dict) else node
            node[parts[-1]] = value
        return out

    return st.one_of(build(), build(), HOSTILE)


ITEM = st.one_of(*(st.builds(lambda k, body: {k: body}, st.just(k), mapping_of(spec))
                   for k, spec in ITEM_SCHEMAS.items()), HOSTILE)
EVENT = st.builds(lambda at_s, kind, body, extra: {**({"at_s": at_s} if at_s is not None else {}), kind: body, **extra},
                  st.one_of(st.none(), leaf_values(config.EVENT_AT)), st.sampled_from(list(EVENT_SCHEMAS)),
                  st.one_of(mapping_of(EVENT_SCHEMAS["node"]), leaf_values(EVENT_SCHEMAS["yaw_moment_Nm"])),
                  st.one_of(st.just({}), st.just({}), st.just({"current": {}})))
TOP = {k: (mapping_of(v) if isinstance(v, dict) else leaf_values(v)) for k, v in SCHEMA.items() if k != "vehicle"}
DOCUMENTS = st.fixed_dictionaries({}, optional={**TOP, "autopilot": autopilot_values(),
                                                "items": st.lists(ITEM, max_size=3), "events": st.lists(EVENT, max_size=2)})


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.too_slow])
@given(doc=DOCUMENTS)
def test_documents_drawn_from_the_tables_agree_both_ways(tmp_path, doc):
    t = Tally(tmp_path)
    t.check("config", doc)
    vehicle = {k: v for k, v in doc.items() if k not in VEHICLE_EXCLUDED}
    t.check("vehicle", vehicle)
    assert t.disagreements == []


# ---- fleet files ------------------------------------------------------------------------------

FLEET_CASES = {  # a fleet file's text -> whether the loader (and so the schema) takes it
    "vehicles: [{name: a}, {name: b}]\n": True,
    "vehicles: [{name: a, sysid: 3, plant: {model: linear}, autopilot: {rate_hz: 100}}]\n": True,
    "base_port: 6000\nvehicles: [{name: a}]\n": True,
    "vehicles: [{name: a, mission: paper_step}]\n": True,  # a shipped mission's name
    "vehicles: []\n": False,
    "name: x\n": False,  # no vehicles
    "vehicle: [{name: a}]\n": False,  # a typo at the top
    "vehicles: [{name: a, sysidd: 2}]\n": False,  # a typo in a vehicle
    "vehicles: [{name: a, sysid: 0}]\n": False,
    "vehicles: [{name: a, sysid: 255}]\n": False,
    "vehicles: [{name: a, plant: {model: nps}}]\n": False,
    "vehicles: [{name: a, tcp_port: 70000}]\n": False,
    "vehicles: [{name: a, autopilot: {rate_hz: 7}}]\n": False,
    "base_port: -1\nvehicles: [{name: a}]\n": False,
    "vehicles: {name: a}\n": False,
}


@pytest.mark.parametrize("text", sorted(FLEET_CASES))
def test_the_fleet_schema_and_the_fleet_loader_agree(tmp_path, text):
    from bridge.files import fleet

    loader_and_schema_agree(tmp_path, "fleet", fleet.plan, text, FLEET_CASES[text])


def loader_and_schema_agree(tmp_path, kind: str, load, text: str, expected: bool) -> None:
    """The file `text` loads (`load(path)` raises no ConfigError) as `expected`, and the kind's
    schema takes it exactly when the loader does."""
    f = tmp_path / f"{kind}.yaml"
    f.write_text(text)
    try:
        load(f)
        loaded = True
    except ConfigError:
        loaded = False
    assert loaded == expected
    valid = VALIDATORS[kind].is_valid(yaml.safe_load(text))
    assert valid == loaded, (text, loaded)


# ---- campaign files ---------------------------------------------------------------------------

STEP = "{plant: {model: linear}, items: [{heading: {heading_deg: 10, hold_s: 20}}]}"
NAMED = "{name: a, plant: {model: linear}, items: [{heading: {heading_deg: 10, hold_s: 20}}]}"
CAMPAIGN_CASES = {  # a campaign file's text -> whether the loader (and so the schema) takes it
    f"mission: {STEP}\n": True,
    f"mission: {STEP}\nvary: {{plant.linear.b2: {{scale: [0.7, 1.3]}}}}\nsamples: 4\n": True,
    f"mission: {STEP}\nvary: {{plant.linear.b2: {{scale: {{normal: {{mean: 1, sd: 0.1}}}}}}}}\nsamples: 4\n": True,
    f"mission: {STEP}\nvary: {{autopilot.rate_hz: {{grid: [50, 100]}}}}\nsampling: random\n": True,
    f"mission: [{STEP}, {STEP}]\nrequire: [settling_time_2pct_s <= 14]\n": True,
    "mission: paper_step\n": True,  # a shipped mission's name
    f"mission: [box_loop, {STEP}]\n": True,
    "name: x\n": False,  # no mission
    f"mission: {STEP}\nsampels: 3\n": False,  # a typo at the top
    f"mission: {STEP}\nsamples: 0\n": False,
    f"mission: {STEP}\nsampling: sobol\n": False,
    f"mission: {STEP}\nvary: {{plant.linear.b2: {{uniform: [1]}}}}\nsamples: 2\n": False,
    f"mission: {STEP}\nvary: {{plant.linear.b2: {{uniform: [0, 1], grid: [1]}}}}\nsamples: 2\n": False,
    f"mission: {STEP}\nvary: {{plant.linear.b2: {{beta: [0, 1]}}}}\nsamples: 2\n": False,
    f"mission: {STEP}\nvary: {{plant.linear.b2: {{normal: {{mean: 1}}}}}}\nsamples: 2\n": False,
    "mission: {plant: {model: boat}}\n": False,
    f"mission: {STEP}\nworst: -1\n": False,
    f"mission: {STEP}\nrequire: settling_time_2pct_s <= 14\n": False,  # a list of criteria, not one
    # variants, and criteria of one mission or reading a variant's metrics
    f"mission: {STEP}\nvariants: {{ideal: {{sensors.nav.heading_noise_deg: 0}}}}\n"
    "require: ['p95(rudder_total_variation_deg / ideal.rudder_total_variation_deg) <= 1.5']\n": True,
    f"mission: [{NAMED}]\nrequire: [{{a: 'overshoot_pct <= 2'}}, 'a: settling_time_5pct_s - settling_time_2pct_s <= 3']\n":
        True,
    f"mission: {STEP}\nvariants: {{leg2: {{seed: 1}}}}\n": False,  # a name that reads as a leg
    f"mission: {STEP}\nvariants: {{ideal: {{}}}}\n": False,  # a variant that changes nothing
    f"mission: {STEP}\nvariants: [ideal]\n": False,
    f"mission: [{NAMED}]\nrequire: [{{a: 2}}]\n": False,  # a mission's criterion is text
    f"mission: [{NAMED}]\nrequire: [{{a: 'overshoot_pct <= 2', b: 'overshoot_pct <= 3'}}]\n": False,
}


@pytest.mark.parametrize("text", sorted(CAMPAIGN_CASES))
def test_the_campaign_schema_and_the_campaign_loader_agree(tmp_path, text):
    from bridge.files import campaign
    from bridge.tools.campaign.cli import metric_names

    loader_and_schema_agree(tmp_path, "campaign", lambda f: campaign.load(f, metric_names()), text,
                            CAMPAIGN_CASES[text])
