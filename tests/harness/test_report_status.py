"""What a mission report says besides its metrics, on real lockstep runs: whether the mission
started and completed, and which leg or waypoint the end of the run cut short (docs/missions.md,
"What the report says about the run")."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from bridge.files import config
from bridge.harness.runner import run_mission
from bridge.tools.report import NEVER_STARTED, summary_lines, warning_lines
from conftest import MISSIONS, PAPER_STEP, ROOT

# `auvemu run` on no real port: MAVLink out to the discard port of loopback
RUN = ("run", "--lockstep", "--params", "none", "--mission-store", "none", "--mavlink", "udpout:127.0.0.1:9", "--quiet")
STATUS_KEYS = {"mission_started", "mission_completed"}
LEG_STATUS_KEYS = {"hold_s", "elapsed_s", "cut_short"}


def auvemu(*args) -> subprocess.CompletedProcess:
    r = subprocess.run([sys.executable, "-m", "bridge.cli", *map(str, args)], capture_output=True, text=True,
                       cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    return r


def test_a_run_without_start_says_the_mission_never_started():
    """No --start: the vehicle stays disarmed in HEADING_HOLD; the report says the mission never
    ran instead of listing seven unreached waypoints as if it had failed."""
    r = auvemu(*RUN, "--mission", "lawnmower", "--duration", "60", "--json")
    report = json.loads(r.stdout)
    assert report["mission_started"] is False and report["mission_completed"] is False
    assert report["legs"] == [] and len(report["waypoints"]) == 7
    assert not any(w["reached"] or w["cut_short"] for w in report["waypoints"])  # none began
    assert warning_lines(report) == [f"warning     {NEVER_STARTED}"]
    text = auvemu(*RUN, "--mission", "lawnmower", "--duration", "60").stdout
    assert ("warning     mission never started: the vehicle was not put in AUTO (give --start, or switch to AUTO "
            "from a ground station)\n") in text
    assert "cut short" not in text


def test_a_run_that_ends_inside_a_hold_says_the_leg_was_cut_short():
    """--start --duration 20 on the paper's 60 s hold: the leg ran 20 s of it."""
    r = auvemu(*RUN, "--mission", PAPER_STEP, "--start", "--duration", "20", "--json")
    report = json.loads(r.stdout)
    assert report["mission_started"] is True and report["mission_completed"] is False
    (leg,) = report["legs"]
    assert leg["cut_short"] is True and leg["hold_s"] == 60.0 and leg["elapsed_s"] == pytest.approx(20.0)
    assert leg["settling_time_2pct_s"] is not None  # it did settle: the metrics stay, the flag says what they cover
    lines = summary_lines(report)
    assert "warning     item 1 (heading) cut short at 20.0 s of its 60 s hold" in lines
    assert "warning     mission not completed: the run ended at 20.0 s, before its last item was done" in lines
    text = auvemu(*RUN, "--mission", PAPER_STEP, "--start", "--duration", "20").stdout
    assert "warning     item 1 (heading) cut short at 20.0 s of its 60 s hold\n" in text


def test_a_mission_cut_by_max_duration_marks_the_waypoint_in_progress():
    cfg = config.load(mission=MISSIONS / "lawnmower.yaml", overrides={"max_duration_s": 100})
    run = run_mission(cfg)
    assert not run.finished
    wps = run.report["waypoints"]
    assert [w["cut_short"] for w in wps] == [True] + [False] * 6  # the first line is 250 m: not done in 100 s
    assert not wps[0]["reached"]
    assert run.report["mission_completed"] is False
    assert "warning     item 1 (waypoint) cut short: not reached when the run ended" in summary_lines(run.report)


def test_a_leg_until_settled_cut_short_says_so():
    cfg = config.load(overrides={"plant.model": "linear", "max_duration_s": 3,
                                 "items": [{"heading": {"heading_deg": 30}}]})
    report = run_mission(cfg).report
    (leg,) = report["legs"]
    assert leg["cut_short"] is True and leg["hold_s"] is None and leg["elapsed_s"] == pytest.approx(3.0)
    assert "warning     item 1 (heading) cut short at 3.0 s, before it settled" in summary_lines(report)


def test_a_leg_held_until_settled_has_no_steady_state_error_in_the_table():
    """It ends MIS_SETTLE_S after it came within MIS_SETTLE_DEG: its last 10 s are its transient's
    end, so the tables show '-' for ss error and hold error, and the notes say why."""
    cfg = config.load(overrides={"plant.model": "linear", "items": [{"heading": {"heading_deg": 30}}]})
    report = run_mission(cfg).report
    (leg,) = report["legs"]
    assert leg["cut_short"] is False and leg["steady_state_error_deg"] is None and leg["heading_error_rms_deg"] is None
    lines = summary_lines(report)

    def column(header_start: str, name: str) -> str:  # the leg's entry under a header, right-aligned to it
        i = next(n for n, x in enumerate(lines) if x.startswith(header_start))
        end = lines[i].index(name) + len(name)
        return lines[i + 1][:end].split()[-1]

    assert column("item  heading   settle 2%", "ss error") == "-"
    assert column("item  heading   settle 0.5%", "hold error RMS") == "-"
    notes = " ".join(lines)
    assert "('-' for a leg held until settled, or shorter than 10 s: it has no steady part)" in notes


def test_a_complete_mission_reports_as_before_with_the_new_keys():
    """`auvemu mission` always starts the mission. The paper's step ends on the tick its 60 s hold
    runs out, before the executor moves past it: complete, not cut short. The metrics are those of
    the report before these keys were added, re-measured on the same seed when the navigation filter
    changed (issue 21: rudder max 1.71160 → 1.71163°, TV 3.57229 → 3.57234°; paper_step.yaml)."""
    report = run_mission(config.load(mission=PAPER_STEP)).report
    assert set(report) == {"mission", "controller", "plant", "sim_time_s", "wall_time_s", "legs", "loop",
                           *STATUS_KEYS, "diverged", "divergence"}
    assert report["diverged"] is False and report["divergence"] is None
    assert report["mission_started"] is True and report["mission_completed"] is True
    (leg,) = report["legs"]
    assert leg["cut_short"] is False and leg["hold_s"] == 60.0 and leg["elapsed_s"] == pytest.approx(60.0)
    assert leg["settling_time_2pct_s"] == 15.15 and leg["settling_time_5pct_s"] == 12.27
    assert leg["rudder_max_deg"] == pytest.approx(1.7116250718142683, rel=1e-12)
    assert leg["rudder_total_variation_deg"] == pytest.approx(3.5723398021800095, rel=1e-12)
    assert warning_lines(report) == []


def test_waypoints_of_a_complete_mission_are_not_cut_short():
    report = run_mission(config.load(mission=MISSIONS / "transit_current.yaml")).report
    assert report["mission_completed"] is True
    assert all(w["reached"] and w["cut_short"] is False for w in report["waypoints"])
    assert not any(line.startswith("warning") for line in summary_lines(report))


def test_run_takes_the_mission_files_duration(tmp_path):
    """`auvemu run --mission F` runs F's duration_s (it ran on 824 s past a 20 s mission), and
    --duration still wins over it."""
    f = tmp_path / "twenty.yaml"
    f.write_text("duration_s: 20\nitems:\n  - heading: {heading_deg: 10, hold_s: 600}\n")
    report = json.loads(auvemu(*RUN, "--mission", f, "--start", "--json").stdout)
    assert report["sim_time_s"] == pytest.approx(20.0) and report["legs"][0]["cut_short"] is True
    report = json.loads(auvemu(*RUN, "--mission", f, "--start", "--duration", "5", "--json").stdout)
    assert report["sim_time_s"] == pytest.approx(5.0)


def test_a_lockstep_run_stops_when_its_mission_completes():
    """`run --lockstep --mission` ends as `auvemu mission` does: the tick after the last item is
    done (the paper's 60 s hold), not at Ctrl-C; the report says it completed."""
    report = json.loads(auvemu(*RUN, "--mission", PAPER_STEP, "--start", "--json").stdout)
    assert report["mission_completed"] is True
    assert report["sim_time_s"] == pytest.approx(60.01)  # 60 s of hold, the mission done in the tick after


def test_a_zero_duration_is_refused(tmp_path):
    f = tmp_path / "zero.yaml"
    f.write_text("duration_s: 0\nitems:\n  - heading: {heading_deg: 10}\n")
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "mission", f], capture_output=True, text=True, cwd=ROOT,
                       timeout=60)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr == (f"auvemu: error: {f}: duration_s: 0 is out of range; expected a number in [0.01, 1e+07] s, or "
                        "null (until the mission ends; auvemu run: until Ctrl-C)\n")


def test_a_mission_too_short_to_start_says_why_without_naming_run_options(tmp_path):
    """`auvemu mission` starts the mission itself once every node is up: a run whose navigation
    node is silent from the start says so, not "give --start", an option auvemu mission does not have."""
    f = tmp_path / "silent.yaml"
    f.write_text("duration_s: 5\nitems:\n  - heading: {heading_deg: 10}\n"
                 "events:\n  - {at_s: 0, node: {name: nav, silent: true}}\n")
    text = auvemu("mission", f).stdout
    assert ("warning     mission never started: it starts once every node is up (servo, ESC, nav), and the run "
            "ended before they were\n") in text
    assert "--start" not in text
