"""The layout rules, checked on the source (docs/layout.md, bridge/__init__.py): the firmware never
imports the plant, pymavlink or python-can; the plant imports no protocol; bridge/'s rooms import
only the rooms below them (the tools import the harness, never the other way); only the scheduler
and the tools read the wall clock; no file of the product is over 1 000 lines; the 0.1 import
paths still work, with a DeprecationWarning."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from conftest import ROOT


def imports(pkg: str):
    for path in sorted((ROOT / pkg).rglob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    yield path, a.name
            elif isinstance(node, ast.ImportFrom) and node.module:
                yield path, node.module


@pytest.mark.parametrize("pkg, forbidden", [
    ("autopilot", ("plant", "bridge", "pymavlink", "can", "yaml", "dronecan")),
    ("plant", ("autopilot", "bridge", "pymavlink", "can", "yaml", "dronecan")),
])
def test_package_does_not_import(pkg, forbidden):
    bad = [(p.relative_to(ROOT), m) for p, m in imports(pkg) if m.split(".")[0] in forbidden]
    assert bad == []


def test_only_the_scheduler_reads_the_wall_clock():
    """time.time/monotonic/perf_counter appear only in the scheduler, the benchmarks and the fuzzing
    campaigns (which measure the emulator from outside, as a user's stopwatch would)."""
    offenders = []
    for pkg in ("autopilot", "plant", "bridge"):
        for path in (ROOT / pkg).rglob("*.py"):
            rel = str(path.relative_to(ROOT))
            text = path.read_text()
            for fn in ("time.time(", "time.monotonic(", "time.perf_counter(", "datetime.now(", "time.sleep("):
                if fn in text and rel != "autopilot/scheduler.py" and not rel.startswith("bridge/tools/"):
                    offenders.append((rel, fn))
    assert offenders == []


def test_every_module_imports_on_its_own():
    """Regression: `import autopilot.modes` (or autopilot.estimator) first used to fail on a
    circular import that the test suite's import order hid. The firmware and plant packages, whose
    modules import each other most (bridge's entry points are imported first by their own tests)."""
    import subprocess
    import sys

    modules = sorted(
        ".".join(p.relative_to(ROOT).with_suffix("").parts)
        for pkg in ("autopilot", "plant", "bridge") for p in (ROOT / pkg).rglob("*.py") if p.name != "__init__.py"
    )
    code = "import importlib, sys\nfor m in sys.argv[1:]:\n    importlib.import_module(m)\n"
    failures = []
    for m in modules:
        r = subprocess.run([sys.executable, "-c", code, m], capture_output=True, text=True, cwd=ROOT)
        if r.returncode:
            failures.append((m, r.stderr.strip().splitlines()[-1]))
    assert failures == []


# bridge/'s rooms from the bottom up: a module may import its own room and the rooms before it
ROOMS = ("dronecan", "bus", "files", "mavlink", "harness", "tools", "api", "cli")


def room_of(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if parts[0] == "bridge" and len(parts) > 1 and parts[1] in ROOMS else None


def upward_imports(pairs) -> list[tuple[str, str]]:
    """(module path under bridge/, imported module) pairs that import a room above their own."""
    bad = []
    for rel, module in pairs:
        parts = Path(rel).parts
        here = parts[0] if len(parts) > 1 else Path(rel).stem
        if here not in ROOMS:  # bridge/__init__.py and the compatibility finder
            continue
        there = room_of(module)
        if there is not None and ROOMS.index(there) > ROOMS.index(here):
            bad.append((rel, module))
    return bad


def test_bridge_rooms_import_only_the_rooms_below_them():
    pairs = [(str(path.relative_to(ROOT / "bridge")), module) for path, module in imports("bridge")]
    assert len(pairs) > 200  # every import statement, the lazy ones inside functions too
    assert upward_imports(pairs) == []


def test_the_rule_catches_an_upward_import():
    assert upward_imports([("harness/sim.py", "bridge.tools.report"), ("files/config.py", "bridge.mavlink.links"),
                           ("tools/bench.py", "bridge.harness.sim"), ("cli/run.py", "bridge.tools.bench")]) == [
        ("harness/sim.py", "bridge.tools.report"), ("files/config.py", "bridge.mavlink.links")]


def files_imports() -> dict[str, set[str]]:
    """bridge/files/ module -> the bridge/files/ modules it imports (either import form)."""
    deps: dict[str, set[str]] = {}
    for path in sorted((ROOT / "bridge/files").glob("*.py")):
        got = deps.setdefault(path.stem, set())
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.module == "bridge.files":
                got.update(a.name for a in node.names)  # from bridge.files import config
            elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("bridge.files."):
                got.add(node.module.split(".")[2])
            elif isinstance(node, ast.Import):
                got.update(a.name.split(".")[2] for a in node.names if a.name.startswith("bridge.files."))
    return deps


def test_no_module_in_files_imports_config_but_config_itself():
    """The 0.1 cycle config <-> missionfile is broken: no module that config.py builds on (the
    mission formats, text, yamlio, ... and what they import) imports config. The modules of
    files/ that build on config in turn, fleet.py (fleet files are configurations, layered),
    campaign.py (a campaign names a mission and varies its keys) with criteria.py (its require:
    lines, whose errors are config's) and schema.py (the JSON Schema of config's tables), are above
    it: config never imports them, directly or not."""
    deps = files_imports()
    below, todo = set(), ["config"]
    while todo:
        for m in deps.get(todo.pop(), ()):
            if m not in below and m in deps:
                below.add(m)
                todo.append(m)
    assert {"mission", "text", "yamlio"} <= below  # what the rule was written for is among those checked
    assert "config" not in below  # no cycle through config
    importers = {m for m, d in deps.items() if "config" in d and m != "config"}
    assert importers <= {"fleet", "schema", "campaign", "criteria"}
    assert not importers & below


MAX_LINES = 1000  # the longest a file of the product may be (docs/layout.md)


def long_files(*roots: Path) -> list[tuple[str, int]]:
    """(file, lines) of each file under `roots` longer than MAX_LINES."""
    long = []
    for root in roots:
        for path in root.rglob("*"):
            if path.is_file() and "__pycache__" not in path.parts:
                n = len(path.read_bytes().splitlines())
                if n > MAX_LINES:
                    long.append((str(path.relative_to(root.parent)), n))
    return sorted(long)


def test_no_file_of_the_product_is_over_1000_lines():
    """A module long because it holds many subjects (bridge/cli.py had every command in 1 232 lines)
    is split into a package of modules, one a subject."""
    roots = [ROOT / pkg for pkg in ("autopilot", "plant", "bridge")]
    assert sum(1 for root in roots for _ in root.rglob("*.py")) > 100  # every module is looked at
    assert long_files(*roots) == []


def test_the_rule_catches_a_long_file(tmp_path):
    pkg = tmp_path / "bridge"
    (pkg / "cli").mkdir(parents=True)
    (pkg / "cli.py").write_text("x = 1\n" * 1232)
    (pkg / "cli" / "run.py").write_text("x = 1\n" * 1001)  # one line over
    (pkg / "cli" / "app.py").write_text("x = 1\n" * 1000)  # at the limit
    (pkg / "data.json").write_text("{}\n" * 2000)  # any file of the product, not only its modules
    assert long_files(pkg) == [("bridge/cli.py", 1232), ("bridge/cli/run.py", 1001), ("bridge/data.json", 2000)]

OLD_PATHS = {  # 0.1 path -> (a name it had, the new module that holds it)
    "bridge.config": ("load", "bridge.files.config"),
    "bridge.missionfile": ("read_mission", "bridge.files.config"),
    "bridge.paramfile": ("atomic_write", "bridge.files.atomic"),
    "bridge.canbus": ("parse_bus_spec", "bridge.bus.canbus"),
    "bridge.loopback": ("LoopbackBus", "bridge.bus.loopback"),
    "bridge.memory_bus": ("MemoryBus", "bridge.bus.memory"),
    "bridge.nodes": ("NavNode", "bridge.bus.nodes"),
    "bridge.sim": ("Simulation", "bridge.harness.sim"),
    "bridge.split": ("PlantProcess", "bridge.harness.split"),
    "bridge.runner": ("run_mission", "bridge.harness.runner"),
    "bridge.metrics": ("leg_metrics", "bridge.harness.metrics"),
    "bridge.testing": ("MavClient", "bridge.harness.fixtures"),
    "bridge.bench": ("run_bench", "bridge.tools.bench"),
    "bridge.soak": ("run", "bridge.tools.soak"),
    "bridge.report": ("CsvSink", "bridge.files.runlog"),
    "bridge.fuzz": ("MavlinkHarness", "bridge.tools.fuzz.mavlink"),
    "bridge.dronecan.bench_codec": ("measure_codec", "bridge.tools.bench_codec"),
}


@pytest.mark.parametrize("old", sorted(OLD_PATHS))
def test_a_0_1_import_path_still_works_and_says_where_it_went(old):
    """Run in a fresh interpreter: the alias is made at first import, and warns then."""
    import subprocess
    import sys

    name, new = OLD_PATHS[old]
    code = (f"import importlib, warnings\nwarnings.simplefilter('error', DeprecationWarning)\n"
            f"try:\n    importlib.import_module({old!r})\nexcept DeprecationWarning as w:\n    print(w)\n"
            f"warnings.simplefilter('ignore')\nold = importlib.import_module({old!r})\n"
            f"assert getattr(old, {name!r}) is getattr(importlib.import_module({new!r}), {name!r})\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().startswith(f"{old} moved to bridge.") and "goes in auvemu 0.3" in r.stdout


def test_from_bridge_import_an_old_module_name_works():
    import subprocess
    import sys

    code = ("import warnings\nwarnings.simplefilter('ignore')\n"
            "from bridge import config, missionfile, paramfile\nfrom bridge.files import TextFileError\n"
            "import bridge.files.config, bridge.files.text\n"
            "assert config.load is bridge.files.config.load and TextFileError is bridge.files.text.TextFileError\n"
            "assert missionfile.MissionStore.__module__ == 'bridge.files.mission'\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr


def test_the_pytest_plugin_is_registered_at_its_new_home():
    from importlib.metadata import entry_points

    (ep,) = [e for e in entry_points(group="pytest11") if e.name == "auvemu"]
    assert ep.value == "bridge.harness.fixtures"
