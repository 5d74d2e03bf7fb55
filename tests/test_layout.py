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
    """time.time/monotonic/perf_counter appear only in the scheduler and the benchmarks (which
    measure the emulator from outside, as a user's stopwatch would)."""
    allowed = {"autopilot/scheduler.py", "bridge/dronecan/bench_codec.py", "bridge/bench.py"}
    offenders = []
    for pkg in ("autopilot", "plant", "bridge"):
        for path in (ROOT / pkg).rglob("*.py"):
            rel = str(path.relative_to(ROOT))
            text = path.read_text()
            for fn in ("time.time(", "time.monotonic(", "time.perf_counter(", "datetime.now(", "time.sleep("):
                if fn in text and rel not in allowed:
                    offenders.append((rel, fn))
    assert offenders == []
