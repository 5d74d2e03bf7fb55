"""The file fuzz harness: mutated configuration, mission and parameter files, loaded the way
the CLI loads them; each must load or fail with one line naming the file."""

from __future__ import annotations

import json
import math
import random
import tempfile
import time
from pathlib import Path

from autopilot.params import PARAMS, Params
from bridge.files.shipped import shipped
from bridge.tools.fuzz.common import Findings, Report

JUNK = (b"\xff", b"\xfe\xff", b"\xc3\x28", b"\x00", b"\t", b"\r", b"\x1b[31m", b"\xe2\x80\xa8", b"\xef\xbb\xbf",
        b"#", b":", b"- ", b"{", b"[", b"]", b"}", b"'", b'"', b"&a ", b"*a ", b"!!python/object/apply:os.system",
        b"!!binary ", b"\n", b"  ", b"%YAML 1.1\n", b"---\n", b"...\n", b"NaN", b"Infinity", b"-Infinity", b"1e999",
        b",", b"\t9", b"? ", b"|", b">", b"@", b"\\", b"\xf0\x9f\x9a\x80", b"\x7f", b"0x1F", b"1_000", b"-0")
HOSTILE_NUMBERS = (b"nan", b".nan", b"inf", b"-.inf", b"1e999", b"-1e999", b"0x10", b"1_0", b"99999999999999999999",
                   b"-0", b"1e-400", b"true", b"null", b"[]", b"{}", b"''", b"1.5.2", b"+5", b"2e308", b"NaN", b"1,5",
                   b"1" + b"0" * 400, b"9" * 5000)
# loading one file must never take long (alias bombs). PyYAML's scanner is quadratic in the depth of
# flow collections, but its parser's recursion limit stops it at about a thousand levels: ~1 s. Counted
# in this process's CPU time, which other processes on a loaded machine do not stretch (wall time
# did: 4 kB files 'took' 7-11 s with the test suite in parallel beside other jobs).
MAX_SECONDS_PER_FILE = 5.0


def _hostile_value(rng: random.Random, json_only: bool):
    import datetime

    choices = [None, True, False, 0, -1, 1e400, -1e400, math.nan, 10**30, -(10**30), 2**64, 10**400, 1.5, "", "x",
               "nan", "1e5", "sMc", "A" * rng.choice((100, 5000, 200_000)), [], {}, [1, 2, 3], {"x": 1}, {"a\nb": 1},
               {"": None}, [[[[[[[[[[1]]]]]]]]]], [0] * rng.choice((10, 10_000)), "é\u2028\x00", -0.0, 5e-324]
    if not json_only:
        choices += [datetime.date(2020, 1, 1), b"\x00\xff", {1: 2}, {None: 1}, {3.5: "x"}, {True: 1}]
    x = rng.choice(choices)
    return x


def _paths(tree, prefix=()):
    """Every (path, value) in a parsed document, depth first."""
    yield prefix, tree
    if isinstance(tree, dict):
        for k, v in list(tree.items())[:50]:
            yield from _paths(v, prefix + (k,))
    elif isinstance(tree, list):
        for i, v in enumerate(tree[:50]):
            yield from _paths(v, prefix + (i,))


def _mutate_tree(rng: random.Random, tree, json_only: bool):
    """One structural change: a value replaced, a key added (often a bad one), a key removed."""
    import copy

    tree = copy.deepcopy(tree)
    if not isinstance(tree, (dict, list)) or rng.random() < 0.03:
        return _hostile_value(rng, json_only)
    paths = [p for p, _ in _paths(tree) if p]
    if not paths:
        return tree
    path = rng.choice(paths)
    parent = tree
    for k in path[:-1]:
        parent = parent[k]
    last = path[-1]
    how = rng.randrange(6)
    if how <= 2:
        parent[last] = _hostile_value(rng, json_only)
    elif how == 3 and isinstance(parent, dict):
        key = rng.choice(("x", "", "a\nb", "autopilot", "items", "plant", "limit_deg", "é", "key with space",
                          "heading_deg", "hold_s", "SMC_H_V", "A" * 300) + (() if json_only else (1, 3.5, None)))
        if json_only and not isinstance(key, str):
            key = str(key)
        parent[key] = _hostile_value(rng, json_only) if rng.random() < 0.5 else parent[last]
    elif how == 4:
        del parent[last]
    else:
        parent[last] = [parent[last]] if rng.random() < 0.5 else {"wrapped": parent[last]}
    return tree


def _mutate_bytes(rng: random.Random, data: bytes) -> bytes:
    b = bytearray(data)
    for _ in range(rng.choice((1, 1, 1, 2, 3))):
        n = len(b)
        how = rng.randrange(7)
        if how == 0 and n:
            del b[rng.randrange(n + 1):]  # truncated
        elif how == 1 and n:
            i = rng.randrange(n)
            del b[i:i + rng.randrange(1, 40)]
        elif how == 2:
            i = rng.randrange(n + 1)
            b[i:i] = rng.choice(JUNK)
        elif how == 3 and n:
            i = rng.randrange(n)
            b[i:i] = b[i:i + rng.randrange(1, 80)]
        elif how == 4:
            import re

            numbers = [m.span() for m in re.finditer(rb"-?\d+(\.\d+)?", bytes(b))]
            if numbers:
                lo, hi = rng.choice(numbers)
                b[lo:hi] = rng.choice(HOSTILE_NUMBERS)
        elif how == 5 and n:
            i = rng.randrange(n)
            b[i] = rng.randrange(256)
        else:
            lines = bytes(b).split(b"\n")
            if len(lines) > 2:
                i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
                lines[i], lines[j] = lines[j], lines[i]
                b = bytearray(b"\n".join(lines))
    return bytes(b)


class FileHarness:
    """Writes hostile files and loads them the way `auvemu` does. A file either loads, and then is
    usable (the configuration builds, a mission survives saving and loading again), or is
    refused with the right kind of error in one line that starts with the file's name."""

    KINDS = ("config", "mission_yaml", "parm", "params", "plan", "wpl")

    def __init__(self, seed: int = 0, simulate_every: int = 20) -> None:
        self.rng = random.Random(seed)
        self.report = Report("files", seed)
        self.findings = Findings(self.report)
        self._tmp = tempfile.TemporaryDirectory(prefix="auvemu-fuzz-")
        self.dir = Path(self._tmp.name)
        self.simulate_every = simulate_every
        self.loaded = 0
        self.refused = 0
        self.saved: dict[str, bytes] = {}  # the first input behind each kind of finding
        self.seeds = {k: self._seed_documents(k) for k in self.KINDS}

    # ---- documents to start from --------------------------------------------------------------
    def random_mission(self):
        from autopilot.mission import HeadingLeg, Hold, Mission, SpeedChange, Waypoint

        rng = self.rng
        items = []
        for _ in range(rng.randrange(1, 7)):
            k = rng.randrange(5)
            if k == 0:
                items.append(HeadingLeg(round(rng.uniform(0, 359), 2), rng.choice((None, round(rng.uniform(1, 60), 1))),
                                        rng.choice((0.0, 5.0)), rng.choice((-1, 0, 1))))
            elif k == 1:
                items.append(Waypoint(lat_deg=36.803 + rng.uniform(-0.01, 0.01),
                                      lon_deg=-121.88 + rng.uniform(-0.01, 0.01),
                                      radius_m=rng.choice((None, 5.0)), depth_m=rng.choice((0.0, 10.0))))
            elif k == 2:
                items.append(Waypoint(north_m=round(rng.uniform(-500, 500), 1),
                                      east_m=round(rng.uniform(-500, 500), 1)))
            elif k == 3:
                items.append(SpeedChange(round(rng.uniform(0.5, 3.0), 2)))
            else:
                items.append(Hold(round(rng.uniform(1, 30), 1), rng.choice(("loiter_time", "delay"))))
        return Mission(tuple(items), rng.choice(("", "fuzz")))

    def _seed_documents(self, kind: str) -> list[bytes]:
        from bridge.files import mission as missionfile
        from bridge.files import params as paramfile

        home = (36.803, -121.88)
        docs: list[bytes] = []
        if kind == "config":
            for p in [shipped("default.yaml"), *sorted(shipped("vehicles").glob("*.yaml"))]:
                if p.exists():
                    docs.append(p.read_bytes())
            docs.append(b"autopilot:\n  controller: smc_paper\n  design_model: {a11: -0.3, b2: -0.2}\n"
                        b"plant: {model: linear, rudder: {limit_deg: 25}}\nseed: 7\n")
        elif kind == "mission_yaml":
            for p in sorted(shipped("missions").glob("*.yaml")):
                docs.append(p.read_bytes())
            for _ in range(3):
                docs.append(missionfile.to_yaml(self.random_mission(), home).encode())
        elif kind in ("parm", "params"):
            names = [p.name for p in PARAMS if not p.readonly]
            for _ in range(4):
                values = {n: Params()[n] for n in self.rng.sample(names, self.rng.randrange(1, len(names)))}
                docs.append(paramfile.render(values, "qgc" if kind == "params" else "mavproxy").encode())
        elif kind == "plan":
            for _ in range(4):
                docs.append(missionfile.to_plan(self.random_mission(), home).encode())
        else:
            for _ in range(4):
                docs.append(missionfile.to_wpl(self.random_mission()).encode())
        return docs

    def document(self, kind: str) -> bytes:
        """A hostile document of `kind`: a seed mutated as a tree, as bytes, or a special one."""
        import yaml

        rng = self.rng
        seed = rng.choice(self.seeds[kind])
        r = rng.random()
        structured = kind in ("config", "mission_yaml", "plan")
        if r < 0.02:
            depth = rng.choice((200, 2000, 20000))
            opener, closer = (b"[", b"]") if rng.random() < 0.5 else (b"{a: ", b"}")
            if kind == "plan":
                opener, closer = (b"[", b"]") if rng.random() < 0.5 else (b'{"a": ', b"}")
            inner = opener * depth + b"1" + closer * depth
            return b'{"fileType": "Plan", "mission": ' + inner + b"}" if kind == "plan" else b"autopilot: " + inner
        if r < 0.06 and kind in ("config", "mission_yaml"):
            return self._alias_bomb()
        if r < 0.08:
            return rng.choice((b"", b"\n", b"# only a comment\n", b"\xef\xbb\xbf", b"\x00" * 10, b"---\n...\n",
                               seed[: rng.randrange(len(seed) + 1)], seed + b"\n" + seed, rng.randbytes(200)))
        if structured and r < 0.6:
            try:
                tree = json.loads(seed) if kind == "plan" else yaml.safe_load(seed)
            except Exception:  # noqa: BLE001 - a seed that does not parse: mutate its bytes instead
                return _mutate_bytes(rng, seed)
            for _ in range(rng.choice((1, 1, 2, 3))):
                tree = _mutate_tree(rng, tree, json_only=kind == "plan")
            try:
                if kind == "plan":
                    return json.dumps(tree).encode()
                return yaml.safe_dump(tree, allow_unicode=rng.random() < 0.5,
                                      default_flow_style=rng.choice((None, False, True))).encode("utf-8")
            except (ValueError, TypeError, RecursionError, yaml.YAMLError):
                return _mutate_bytes(rng, seed)
        return _mutate_bytes(rng, seed)

    def _alias_bomb(self) -> bytes:
        """Mappings of aliases of mappings ("billion laughs"): small to parse, huge to walk."""
        levels = self.rng.choice((5, 6))
        lines = ["anchors:", "  l0: &l0 {a: 1, b: 1, c: 1, d: 1, e: 1, f: 1, g: 1, h: 1, i: 1, j: 1}"]
        for i in range(1, levels):
            refs = ", ".join(f"{k}: *l{i - 1}" for k in "abcdefghij")
            lines.append(f"  l{i}: &l{i} {{{refs}}}")
        where = self.rng.choice(("autopilot", "plant", "items", "events"))
        if where == "items":
            lines.append(f"items: [*l{levels - 1}]")
        elif where == "events":
            lines.append(f"events: [{{at_s: 1, node: *l{levels - 1}}}]")
        else:
            lines.append(f"{where}: *l{levels - 1}")
        return ("\n".join(lines) + "\n").encode()

    # ---- loading ------------------------------------------------------------------------------
    def one(self, kind: str | None = None, data: bytes | None = None) -> str | None:
        """Load one document (`data`, or a hostile one of `kind`); the error it was refused with."""
        from bridge.files import config as cfgmod
        from bridge.files import mission as missionfile
        from bridge.files import params as paramfile

        kind = kind or self.rng.choice(self.KINDS)
        data = self.document(kind) if data is None else data
        ext = {"config": "yaml", "mission_yaml": "yaml", "parm": "parm", "params": "params", "plan": "plan",
               "wpl": "waypoints"}[kind]
        path = self.dir / f"fuzz-{kind}.{ext}"
        path.write_bytes(data)
        self.report.inputs += 1
        expected = {"config": (cfgmod.ConfigError,), "mission_yaml": (cfgmod.ConfigError,),
                    "parm": (paramfile.ParamFileError,), "params": (paramfile.ParamFileError,),
                    "plan": (missionfile.MissionFileError,), "wpl": (missionfile.MissionFileError,)}[kind]
        t0 = time.process_time()
        message = None
        try:
            if kind == "config":
                result = cfgmod.load(config=path)
            elif kind == "mission_yaml":
                result = cfgmod.load(mission=path)
            elif kind in ("parm", "params"):
                result = paramfile.read(path)
            else:
                result = missionfile.read_gcs_mission(path)
        except expected as e:
            self.refused += 1
            message = str(e)
            self._check_message(kind, path, message, data)
        except RecursionError as e:
            self._save(kind, "RecursionError", data)
            self.findings.exception(f"loading a {kind} file", e, f"({len(data)} bytes)")
        except Exception as e:  # noqa: BLE001 - a traceback for the user: a bug
            self._save(kind, type(e).__name__, data)
            self.findings.exception(f"loading a {kind} file", e, f"input {data[:120]!r}")
        else:
            self.loaded += 1
            self._check_loaded(kind, path, result, data)
        took = time.process_time() - t0
        if took > MAX_SECONDS_PER_FILE:
            self._save(kind, "slow", data)
            self.findings.violation(f"a {kind} file of {len(data)} bytes took {took:.1f} s of CPU time to load or "
                                    "refuse")
        return message

    def _save(self, kind: str, what: str, data: bytes) -> None:
        self.saved.setdefault(f"{kind}-{what}", data)

    def _check_message(self, kind: str, path: Path, msg: str, data: bytes) -> None:
        problem = None
        if "\n" in msg or "\r" in msg:
            problem = "is more than one line"
        elif not (msg.startswith(str(self.dir)) or msg.startswith("'" + str(self.dir))):
            problem = "does not start with the file's name"
        elif len(msg) > 600:
            problem = f"is {len(msg)} characters long"
        if problem:
            self._save(kind, "message", data)
            self.findings.violation(f"refusing a {kind} file, the error {problem}: {msg[:300]!r}")

    def _check_loaded(self, kind: str, path: Path, result, data: bytes) -> None:
        from autopilot.control.selection import design_problem
        from bridge.files import config as cfgmod
        from bridge.files import params as paramfile

        try:
            if kind in ("config", "mission_yaml"):
                cfg = result
                params = Params(values=cfg.params)
                why = design_problem(params, 1.0 / int(params["LOOP_RATE_HZ"]))
                if why:
                    self._save(kind, "accepted-undesignable", data)
                    self.findings.violation(f"a {kind} file was accepted but its controller cannot run: {why}")
                    return
                self._round_trip(cfg.mission, (cfg.home_lat_deg, cfg.home_lon_deg), kind, data)
                if self.simulate_every and self.loaded % self.simulate_every == 0:
                    from bridge.bus.canbus import BusSpec
                    from bridge.files.config import check_reach
                    from bridge.harness.sim import Simulation

                    try:
                        check_reach(cfg)  # a mission planned about another home loads, but does not run
                    except cfgmod.ConfigError as e:
                        self._check_message(kind, path, str(e), data)
                        return
                    with Simulation(cfg, record=False, bus=BusSpec("loopback")) as sim:
                        sim.scheduler.run(ticks=5)
            elif kind in ("parm", "params"):
                Params(values=result)
                again = paramfile.parse(paramfile.render(result), "round trip")
                if again != result:
                    self.findings.violation(f"a {kind} file does not survive saving: {result} became {again}")
            else:
                mission, home = result
                if home is not None and not (all(math.isfinite(x) for x in home) and abs(home[0]) <= 90
                                             and abs(home[1]) <= 180):
                    self._save(kind, "accepted-bad-home", data)
                    self.findings.violation(f"a {kind} file was accepted with home {home}")
                    return
                self._round_trip(mission, home or (36.803, -121.88), kind, data)
        except Exception as e:  # noqa: BLE001
            self._save(kind, f"after-load-{type(e).__name__}", data)
            self.findings.exception(f"using a {kind} file that loaded", e, f"input {data[:120]!r}")

    def _round_trip(self, mission, home, kind: str, data: bytes) -> None:
        """An accepted mission is stored as .plan and uploaded as MAVLink items: both must give
        it back as it was."""
        from bridge.files import mission as missionfile

        items = mission.items
        back = [missionfile.from_item(missionfile.to_item(i)) for i in items]
        if tuple(back) != tuple(items):
            self._save(kind, "mission-items", data)
            self.findings.violation(f"a {kind} mission's items change as MAVLink items: {items} became {back}")
            return
        plan, _ = missionfile.from_plan(missionfile.to_plan(mission, home), "round trip")
        if plan.items != items:
            self._save(kind, "mission-plan", data)
            self.findings.violation(f"a {kind} mission changes when stored as .plan: {items} became {plan.items}")

    def run(self, n_inputs: int, progress=None) -> Report:
        """`progress(report)`, if given, is called after each input (a progress bar)."""
        start = time.perf_counter()
        while self.report.inputs < n_inputs:
            self.one()
            if progress is not None:
                progress(self.report)
        self.report.wall_time_s += time.perf_counter() - start
        self.fill()
        return self.report

    def fill(self) -> None:
        """The report's counters, as they are now."""
        self.report.refusals = self.refused
        self.report.counters = {"loaded": self.loaded, "refused": self.refused}

    def close(self) -> None:
        self._tmp.cleanup()


