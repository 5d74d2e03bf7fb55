"""A campaign whose variation destabilises the plant: the diverged runs fail it by their status,
not pass it with plausible-looking numbers (the reviewer's `plant.linear.a11: {scale: [-5, 1.4]}`)."""

from __future__ import annotations

import json
import subprocess
import sys

from conftest import MISSIONS, ROOT


def test_diverged_runs_fail_the_campaign(tmp_path):
    f = tmp_path / "unstable.yaml"
    f.write_text(f"name: unstable\nmission: {MISSIONS / 'paper_step.yaml'}\nset:\n  autopilot.controller: hosmc\n"
                 "vary:\n  plant.linear.a11: {scale: {grid: [-5, 1]}}\n"
                 "require:\n  - abs(steady_state_error_deg) <= 0.01\n")
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "campaign", str(f), "--workers", "1", "--out",
                        str(tmp_path / "out"), "--json", "--quiet"], capture_output=True, text=True, cwd=ROOT,
                       timeout=300)
    assert r.returncode == 1, r.stderr  # the verdict: FAIL
    s = json.loads(r.stdout)
    assert s["status"] == {"diverged": 1, "ok": 1} and s["failures"] == 1
    (failed,) = s["failed"]
    assert failed["status"] == "diverged" and failed["inputs"]["plant.linear.a11"] > 0
    assert failed["error"].startswith("the simulation diverged at ")
    # the stable run is judged as before: its steady-state error is the only sample
    (crit,) = s["criteria"]
    assert crit["samples"] == 1 and crit["met"] is True
