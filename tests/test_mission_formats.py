"""One mission model, every format: YAML, QGroundControl .plan, QGC WPL 110 and MAVLink items.
Round trips are lossless for what each format holds (property tests), and bad files fail with
one line naming the file, the place and what is wrong."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from autopilot.mission import HeadingLeg, Hold, Mission, SpeedChange, Waypoint
from bridge import missionfile as MF
from conftest import MISSIONS, ROOT

HOME = (36.8030, -121.8800)
PROFILE = settings(max_examples=150, derandomize=True, deadline=None,
                   suppress_health_check=[HealthCheck.function_scoped_fixture])

finite = dict(allow_nan=False, allow_infinity=False)
headings = st.builds(
    HeadingLeg,
    st.floats(0, 360, exclude_max=True, **finite),
    st.one_of(st.none(), st.floats(0.01, 1e5, **finite)),
    st.floats(0, 30, **finite),
    st.sampled_from([-1, 0, 1]),
)
waypoints = st.one_of(
    st.builds(lambda la, lo, r, d, f: Waypoint(lat_deg=la, lon_deg=lo, radius_m=r, depth_m=d, altitude_frame=f),
              st.floats(-89, 89, **finite).filter(lambda x: x != 0), st.floats(-180, 180, **finite),
              st.one_of(st.none(), st.floats(0.5, 500, **finite)), st.floats(-100, 100, **finite),
              st.sampled_from(["relative", "amsl"])),
    st.builds(lambda n, e, r, d: Waypoint(north_m=n, east_m=e, radius_m=r, depth_m=d),
              st.floats(-1e5, 1e5, **finite), st.floats(-1e5, 1e5, **finite),
              st.one_of(st.none(), st.floats(0.5, 500, **finite)), st.floats(-100, 100, **finite)),
)
items = st.one_of(headings, waypoints, st.builds(SpeedChange, st.floats(0, 3, **finite)),
                  st.builds(Hold, st.floats(0.01, 1e5, **finite), st.sampled_from(["loiter_time", "delay"])))
missions = st.builds(lambda xs: Mission(tuple(xs)), st.lists(items, max_size=12))


def canonical(m: Mission):
    """Equality up to float −0.0 vs 0.0 (a depth of zero either way)."""
    return tuple(m.items)


@PROFILE
@given(missions)
def test_yaml_plan_yaml_is_lossless(tmp_path_factory, mission):
    d = tmp_path_factory.mktemp("rt")
    y, p = d / "a.yaml", d / "a.plan"
    y.write_text(MF.to_yaml(mission, HOME))
    first, _ = MF.read_mission(y)
    p.write_text(MF.to_plan(first, HOME))
    back, home = MF.read_mission(p)
    assert canonical(back) == canonical(first) == canonical(mission)
    assert home == HOME


@PROFILE
@given(missions)
def test_yaml_wpl_yaml_is_lossless(tmp_path_factory, mission):
    d = tmp_path_factory.mktemp("rt")
    y, w = d / "a.yaml", d / "a.waypoints"
    y.write_text(MF.to_yaml(mission, HOME))
    first, _ = MF.read_mission(y)
    w.write_text(MF.to_wpl(first))
    back, _ = MF.read_mission(w)
    assert canonical(back) == canonical(mission)


@PROFILE
@given(st.one_of(items, st.just(SpeedChange(None))))
def test_mavlink_items_round_trip(item):
    assert MF.from_item(MF.to_item(item)) == item


def test_a_speed_change_of_minus_one_means_no_change(tmp_path):
    """MAV_CMD_DO_CHANGE_SPEED param2 -1 is "no change" (common.xml): accepted, kept in .plan and
    WPL files; other negative speeds are still refused."""
    assert MF.from_item(MF.RawItem(178, 2, 1.0, -1.0, -1.0)) == SpeedChange(None)
    assert MF.to_item(SpeedChange(None)) == MF.RawItem(178, 2, 1.0, -1.0, -1.0, 0.0)
    mission = Mission((HeadingLeg(10.0, 5.0), SpeedChange(None), SpeedChange(1.2)))
    plan, wpl = tmp_path / "a.plan", tmp_path / "a.waypoints"
    plan.write_text(MF.to_plan(mission, HOME))
    wpl.write_text(MF.to_wpl(mission))
    assert MF.read_mission(plan)[0] == MF.read_mission(wpl)[0] == mission
    yml = tmp_path / "a.yaml"  # YAML holds it as speed_mps: null, and reads it back
    yml.write_text(MF.to_yaml(mission, HOME))
    assert "speed_mps: null" in yml.read_text()
    assert MF.read_mission(yml)[0].items == mission.items
    missing = tmp_path / "m.yaml"  # null must be said: a speed item without speed_mps is an error
    missing.write_text("items:\n  - speed: {}\n")
    with pytest.raises(Exception, match=r"items\[0\]\.speed\.speed_mps: missing"):
        MF.read_mission(missing)
    with pytest.raises(MF.ItemError, match=r"speed -2\.0 m/s: expected 0\.\.3, or -1 \(no change\)"):
        MF.from_item(MF.RawItem(178, 2, 1.0, -2.0))


@pytest.mark.parametrize("raw, result, why", [
    (MF.RawItem(21, 3), MF.MISSION_UNSUPPORTED, "command 21 is not supported"),  # NAV_LAND
    (MF.RawItem(16, 8, x=36.8, y=-121.9), MF.MISSION_UNSUPPORTED_FRAME, "frame 8 is not supported"),
    (MF.RawItem(16, 2), MF.MISSION_UNSUPPORTED_FRAME, "has no position"),
    (MF.RawItem(16, 3, p1=5.0, x=36.8, y=-121.9), MF.MISSION_INVALID_PARAM1, "cannot stop at a waypoint"),
    (MF.RawItem(16, 3, p2=-1.0, x=36.8, y=-121.9), MF.MISSION_INVALID_PARAM1 + 1, "acceptance radius"),
    (MF.RawItem(16, 3, x=math.nan, y=-121.9), MF.MISSION_INVALID_PARAM1 + 4, "latitude nan"),
    (MF.RawItem(16, 3, x=36.8, y=200.0), MF.MISSION_INVALID_PARAM1 + 5, "longitude 200.0"),
    (MF.RawItem(16, 3, x=36.8, y=-121.9, z=math.inf), MF.MISSION_INVALID_PARAM1 + 6, "altitude inf"),
    (MF.RawItem(115, 2, p1=400.0), MF.MISSION_INVALID_PARAM1, "heading 400.0"),
    (MF.RawItem(115, 2, p1=10.0, p4=1.0), MF.MISSION_INVALID_PARAM1 + 3, "relative headings"),
    (MF.RawItem(115, 2, p1=10.0, z=-3.0), MF.MISSION_INVALID_PARAM1 + 6, "hold time -3.0"),
    (MF.RawItem(178, 2, p2=7.0), MF.MISSION_INVALID_PARAM1 + 1, "speed 7.0"),
    (MF.RawItem(19, 2, p1=0.0), MF.MISSION_INVALID_PARAM1, "time 0.0"),
])
def test_refused_items_name_their_result_and_why(raw, result, why):
    with pytest.raises(MF.ItemError) as e:
        MF.from_item(raw)
    assert e.value.result == result
    assert why in str(e.value)


def test_bad_files(tmp_path):
    bad_json = tmp_path / "a.plan"
    bad_json.write_text("{not json")
    with pytest.raises(MF.MissionFileError, match=r"a\.plan: not JSON \(line 1"):
        MF.read_mission(bad_json)
    survey = tmp_path / "s.plan"
    survey.write_text('{"fileType": "Plan", "mission": {"items": [{"type": "ComplexItem"}]}}')
    with pytest.raises(MF.MissionFileError, match=r"mission\.items\[0\]: type 'ComplexItem' is not supported"):
        MF.read_mission(survey)
    wpl = tmp_path / "w.waypoints"
    wpl.write_text("QGC WPL 110\n0\t1\t3\t16\t0\t0\t0\t0\t36.8\t-121.9\t0\t1\n1\t0\t3\t21\t0\t0\t0\t0\t36.8\t-121.9\t0\t1\n")
    with pytest.raises(MF.MissionFileError, match=r"w\.waypoints:3: command 21 is not supported"):
        MF.read_mission(wpl)
    wpl.write_text("QGC WPL 110\n0\t1\t3\t16\tx\t0\n")
    with pytest.raises(MF.MissionFileError, match=r"w\.waypoints:2: expected 12 fields"):
        MF.read_mission(wpl)
    with pytest.raises(MF.MissionFileError, match="unknown mission format '.kml'"):
        MF.read_mission(tmp_path / "a.kml")


def convert(*args):
    return subprocess.run([sys.executable, "-m", "bridge.cli", "mission", "convert", *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)


def test_convert_command(tmp_path):
    plan, wpl, yml = tmp_path / "l.plan", tmp_path / "l.waypoints", tmp_path / "l.yaml"
    assert convert(MISSIONS / "lawnmower.yaml", plan).returncode == 0
    assert convert(plan, wpl).returncode == 0
    assert convert(wpl, yml).returncode == 0
    assert MF.read_mission(yml)[0].items == MF.read_mission(MISSIONS / "lawnmower.yaml")[0].items
    assert wpl.read_text().startswith("QGC WPL 110\n0\t1\t1\t16\t")
    r = convert(tmp_path / "missing.yaml", plan)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "cannot read" in r.stderr
    assert "mission convert: expected IN and OUT" in convert(plan).stderr
