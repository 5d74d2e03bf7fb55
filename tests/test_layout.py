"""The layout rules of DESIGN.md, checked on the source: the firmware never imports the plant,
pymavlink or python-can; the plant imports no protocol; only the scheduler reads the wall clock."""

from __future__ import annotations

import ast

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
    allowed = {"autopilot/scheduler.py", "bridge/dronecan/bench_codec.py", "bridge/bench.py", "bridge/fuzz.py"}
    offenders = []
    for pkg in ("autopilot", "plant", "bridge"):
        for path in (ROOT / pkg).rglob("*.py"):
            rel = str(path.relative_to(ROOT))
            text = path.read_text()
            for fn in ("time.time(", "time.monotonic(", "time.perf_counter(", "datetime.now(", "time.sleep("):
                if fn in text and rel not in allowed:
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
        for pkg in ("autopilot", "plant") for p in (ROOT / pkg).rglob("*.py") if p.name != "__init__.py"
    )
    code = "import importlib, sys\nfor m in sys.argv[1:]:\n    importlib.import_module(m)\n"
    failures = []
    for m in modules:
        r = subprocess.run([sys.executable, "-c", code, m], capture_output=True, text=True, cwd=ROOT)
        if r.returncode:
            failures.append((m, r.stderr.strip().splitlines()[-1]))
    assert failures == []
