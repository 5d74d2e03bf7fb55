"""One mission model, every format: YAML, QGroundControl .plan, QGC WPL 110 and MAVLink items.
Round trips are lossless for what each format holds (property tests) — north/east waypoints,
which the ground-station formats hold as latitude/longitude about home, are compared by
position — and bad files fail with one line naming the file, the place and what is wrong."""

from __future__ import annotations

import json
import math
import struct
import subprocess
import sys
from dataclasses import replace

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from autopilot.geo import LocalFrame
from autopilot.mission import HeadingLeg, Hold, Mission, SpeedChange, Waypoint
from bridge.files import config
from bridge.files import mission as MF
from bridge.files.config import ITEM_SCHEMAS, ConfigError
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
    st.builds(lambda la, lo, r, d, f, t: Waypoint(lat_deg=la, lon_deg=lo, radius_m=r, depth_m=d, altitude_frame=f,
                                                  turn=t),
              # a latitude of 0 to MISSION_ITEM_INT's 1e-7° would make (0, 0) "no position" possible
              st.floats(-89, 89, **finite).filter(lambda x: round(x * 1e7) != 0), st.floats(-180, 180, **finite),
              st.one_of(st.none(), st.floats(0.5, 500, **finite)), st.floats(-100, 100, **finite),
              st.sampled_from(["relative", "amsl"]), st.sampled_from([None, "wheel_over"])),
    # (an explicit turn: fly_over is MAVLink's pass radius 0, read back as GUID_WP_TURN's: see below)
    st.builds(lambda n, e, r, d, t: Waypoint(north_m=n, east_m=e, radius_m=r, depth_m=d, turn=t),
              st.floats(-1e5, 1e5, **finite), st.floats(-1e5, 1e5, **finite),
              st.one_of(st.none(), st.floats(0.5, 500, **finite)), st.floats(-100, 100, **finite),
              st.sampled_from([None, "wheel_over"])),
)
items = st.one_of(headings, waypoints, st.builds(SpeedChange, st.floats(0, 3, **finite)),
                  st.builds(Hold, st.floats(0.01, 1e5, **finite), st.sampled_from(["loiter_time", "delay"])))
missions = st.builds(lambda xs: Mission(tuple(xs)), st.lists(items, max_size=12))
# Homes anywhere a configuration allows (latitude ±89), many of them beside the antimeridian,
# where a waypoint east or west of home is across it.
homes = st.tuples(st.floats(-89, 89, **finite),
                  st.one_of(st.floats(-180, 180, **finite), st.floats(179.99, 180, **finite),
                            st.floats(-180, -179.99, **finite)))


def canonical(m: Mission):
    """Equality up to float −0.0 vs 0.0 (a depth of zero either way)."""
    return tuple(m.items)


FRAME = LocalFrame(*HOME)


def lands_on_null_island(mission: Mission, home: tuple[float, float]) -> bool:
    """A north/east waypoint that is latitude 0, longitude 0 from this home, to MISSION_ITEM_INT's
    1e-7° (degrees × 1e7 rounding to 0, 0): refused (MF.geodetic)."""
    frame = LocalFrame(*home)
    return any(isinstance(i, Waypoint) and i.local
               and tuple(round(d * 1e7) for d in frame.to_geodetic(i.north_m, i.east_m)) == (0, 0)
               for i in mission.items)


def render_or_refused(mission: Mission, kind: str, home: tuple[float, float]) -> str | None:
    """The mission as a ground-station file, or None when one of its north/east waypoints lands on
    0, 0 from this home, which must then be refused (checked here)."""
    if lands_on_null_island(mission, home):
        with pytest.raises(MF.MissionFileError, match=r"from home .* is latitude .*\(and not 0, 0\)"):
            MF.render(mission, kind, home)
        return None
    return MF.render(mission, kind, home)


def assert_same_after_conversion(back: Mission, mission: Mission, home: tuple[float, float] = HOME) -> None:
    """`back` is `mission` item for item, exactly, except north/east waypoints: the ground-station
    formats hold those as latitude/longitude about home (MF.geodetic), so they come back as
    global waypoints, compared here by position after conversion back to north/east (within
    1 mm), and exactly in everything else."""
    frame = LocalFrame(*home)
    assert len(back.items) == len(mission.items)
    for n, (b, m) in enumerate(zip(back.items, mission.items)):
        if isinstance(m, Waypoint) and m.local:
            assert isinstance(b, Waypoint) and not b.local, f"item {n}: {b}"
            assert -180.0 <= b.lon_deg <= 180.0, f"item {n}: {b}"
            north, east = frame.to_local(b.lat_deg, b.lon_deg)
            assert abs(north - m.north_m) <= 1e-3 and abs(east - m.east_m) <= 1e-3, f"item {n}: {b} for {m}"
            assert (b.radius_m, b.depth_m, b.altitude_frame) == (m.radius_m, m.depth_m, "relative"), f"item {n}"
        else:
            assert b == m, f"item {n}"


@PROFILE
@given(missions, homes)
def test_yaml_plan_yaml_round_trip(tmp_path_factory, mission, home):
    """YAML → .plan → YAML as `auvemu mission convert` does it: lossless for every item but
    north/east waypoints, which the .plan holds as latitude/longitude about the YAML's home
    (compared by position); the .plan's plannedHomePosition is that home."""
    d = tmp_path_factory.mktemp("rt")
    y, p, y2 = d / "a.yaml", d / "a.plan", d / "b.yaml"
    y.write_text(MF.render(mission, "yaml", home))
    first, yaml_home = config.read_mission(y)
    assert canonical(first) == canonical(mission) and yaml_home == home  # YAML keeps north/east as they are
    text = render_or_refused(first, "plan", home)
    if text is None:
        return
    p.write_text(text)
    back, plan_home = config.read_mission(p)
    assert plan_home == home
    assert_same_after_conversion(back, mission, home)
    y2.write_text(MF.render(back, "yaml", plan_home))
    assert config.read_mission(y2) == (back, home)


@PROFILE
@given(missions, homes)
def test_yaml_wpl_yaml_round_trip(tmp_path_factory, mission, home):
    """YAML → WPL → YAML: as for .plan, but a WPL file has no home (MF.to_wpl): its waypoints are
    absolute, compared about the home given to render."""
    d = tmp_path_factory.mktemp("rt")
    y, w, y2 = d / "a.yaml", d / "a.waypoints", d / "b.yaml"
    y.write_text(MF.render(mission, "yaml", home))
    first, _ = config.read_mission(y)
    text = render_or_refused(first, "wpl", home)
    if text is None:
        return
    w.write_text(text)
    back, wpl_home = config.read_mission(w)
    assert wpl_home is None
    assert_same_after_conversion(back, mission, home)
    y2.write_text(MF.render(back, "yaml", home))
    assert canonical(config.read_mission(y2)[0]) == canonical(back)


@PROFILE
@given(missions, homes)
def test_the_vehicles_store_and_frame_one_files_are_lossless(tmp_path_factory, mission, home):
    """The vehicle's mission store (to_plan as it is) keeps every item in its own frame, north/east
    waypoints in MAV_FRAME_LOCAL_NED, and its home; .plan and WPL files with frame-1 items, made
    elsewhere, are read exactly."""
    d = tmp_path_factory.mktemp("rt")
    p, w = d / "a.plan", d / "a.waypoints"
    p.write_text(MF.to_plan(mission, home))
    assert config.read_mission(p)[1] == home
    w.write_text(MF.to_wpl(mission))
    assert canonical(config.read_mission(p)[0]) == canonical(config.read_mission(w)[0]) == canonical(mission)


def test_north_east_waypoints_are_written_as_latitude_longitude_for_ground_stations(tmp_path):
    """Regression: `mission convert` wrote north/east waypoints in MAV_FRAME_LOCAL_NED. MAVProxy's
    wp load and QGC scale a file's x/y by 1e7 whatever the frame, the vehicle reads frame 1 as
    metres × 1e4: 250 m overflowed int32, 100 m arrived as 100 km."""
    mission = Mission((Waypoint(north_m=250.0, east_m=-60.0, radius_m=4.0, depth_m=2.0), SpeedChange(1.2),
                       Waypoint(lat_deg=36.81, lon_deg=-121.87)))
    lat, lon = FRAME.to_geodetic(250.0, -60.0)
    wpl = MF.render(mission, "wpl", HOME).splitlines()
    assert wpl[1].split("\t") == ["0", "1", "3", "16", "0.0", "4.0", "0.0", "nan", repr(lat), repr(lon), "-2.0", "1"]
    plan = json.loads(MF.render(mission, "plan", HOME))["mission"]["items"]
    assert (plan[0]["frame"], plan[0]["params"][4:]) == (3, [lat, lon, -2.0])
    assert [i["frame"] for i in plan] == [3, 2, 3]
    assert "north_m: 250.0" in MF.render(mission, "yaml", HOME)  # YAML keeps north/east
    assert MF.to_plan(mission, HOME).count('"frame": 1,') == 1  # the vehicle's store keeps frame 1
    with pytest.raises(MF.MissionFileError, match=r"items\[0\]: waypoint north 250000\.0 m, east 0\.0 m: beyond"):
        MF.render(Mission((Waypoint(north_m=250_000.0, east_m=0.0),)), "wpl", (89.0, 0.0))


def test_frame_one_waypoints_in_files_made_elsewhere_are_read(tmp_path):
    """MAV_FRAME_LOCAL_NED z is −depth here (z −3: 3 m down), as auvemu has always written it
    (see the module's "Depth"): the vehicle's stored missions hold it that way."""
    wpl = tmp_path / "w.waypoints"
    wpl.write_text("QGC WPL 110\n0\t1\t1\t16\t0\t0\t0\t0\t100.5\t-20.25\t-3\t1\n")
    plan = tmp_path / "p.plan"
    plan.write_text(json.dumps({"fileType": "Plan", "mission": {"items": [
        {"type": "SimpleItem", "command": 16, "frame": 1, "params": [0, 0, 0, None, 100.5, -20.25, -3]}]}}))
    expected = (Waypoint(north_m=100.5, east_m=-20.25, depth_m=3.0),)
    assert config.read_mission(wpl)[0].items == config.read_mission(plan)[0].items == expected


@PROFILE
@given(st.one_of(items, st.just(SpeedChange(None))))
def test_mavlink_items_round_trip(item):
    assert MF.from_item(MF.to_item(item)) == item


F32 = struct.Struct("<f")


def f32(x: float) -> float:
    """x as MAVLink's float32 params carry it."""
    return F32.unpack(F32.pack(x))[0]


def test_mavlink_float32_params_are_read_as_the_decimal_that_was_meant(tmp_path):
    """Regression: an uploaded DO_CHANGE_SPEED 1.8 (float32 on the wire: 1.7999999523162842) was
    stored, and written to .plan and YAML, as 1.7999999523162842. Params 1–4 and z are read as
    the shortest decimal that is the same float32; MISSION_ITEM_INT's integer x/y (× 1e-7) are
    exact and stay as they are; files (float64) are read exactly."""
    assert f32(1.8) == 1.7999999523162842
    speed = MF.from_item(MF.RawItem(178, 2, 1.0, f32(1.8), -1.0), float32=True)
    assert speed == SpeedChange(1.8)
    assert MF.from_item(MF.RawItem(178, 2, 1.0, f32(1.8), -1.0)) == SpeedChange(1.7999999523162842)  # files
    leg = MF.from_item(MF.RawItem(115, 2, f32(33.3), f32(2.2), 1.0, 0.0, 0.0, 0.0, f32(12.7)), float32=True)
    assert leg == HeadingLeg(33.3, 12.7, 2.2, 1)
    assert MF.from_item(MF.RawItem(19, 2, f32(0.1)), float32=True) == Hold(0.1)
    lat, lon = 368030123 / 1e7, -1218800007 / 1e7  # MISSION_ITEM_INT x, y
    wp = MF.from_item(MF.RawItem(16, 3, 0.0, f32(2.3), 0.0, math.nan, lat, lon, f32(-1.1)), float32=True)
    assert wp == Waypoint(lat_deg=lat, lon_deg=lon, radius_m=2.3, depth_m=1.1)
    assert wp.lat_deg == 36.8030123 and f32(lat) != lat  # not squeezed through float32
    mission = Mission((speed, leg, wp))
    assert "1.79999" not in MF.to_plan(mission, HOME) and "1.79999" not in MF.to_yaml(mission, HOME)
    assert "speed_mps: 1.8\n" in MF.to_yaml(mission, HOME)


@settings(max_examples=300, derandomize=True, deadline=None)
@given(st.floats(width=32))
def test_shortest_float32_is_the_same_float32(x):
    """The same float32 bit for bit (−0.0 stays −0.0), never a longer decimal."""
    y = MF.shortest_float32(x)
    assert (math.isnan(x) and math.isnan(y)) or (F32.pack(y) == F32.pack(x) and len(repr(y)) <= len(repr(x)))


def test_legacy_mission_item_positions_are_read_as_the_decimal_that_was_meant():
    """Regression: a legacy MISSION_ITEM carries x/y as float32 as well as params 1–4 and z, but
    only those were shortened: latitude 36.803 was stored as 36.803001403808594. A raw item marked
    xy_float32 (raw_from_message, for MISSION_ITEM) has x/y shortened too; MISSION_ITEM_INT's
    are exact and are not."""
    raw = MF.RawItem(16, 3, 0.0, f32(2.3), 0.0, math.nan, f32(36.803), f32(-121.88), f32(-1.1), xy_float32=True)
    assert f32(36.803) == 36.803001403808594
    assert MF.from_item(raw, float32=True) == Waypoint(lat_deg=36.803, lon_deg=-121.88, radius_m=2.3, depth_m=1.1)
    local = MF.RawItem(16, 1, x=f32(120.3), y=f32(-40.7), z=f32(-2.2), xy_float32=True)
    assert MF.from_item(local, float32=True) == Waypoint(north_m=120.3, east_m=-40.7, depth_m=2.2)
    exact = 1799921875 / 1e7  # MISSION_ITEM_INT y: a float32 (179.9921875) whose shortest float32 decimal is shorter
    assert f32(exact) == exact and MF.shortest_float32(exact) != exact
    assert MF.from_item(MF.RawItem(16, 3, x=10.0, y=exact), float32=True).lon_deg == exact
    assert MF.from_item(raw) == MF.from_item(MF.RawItem(16, 3, 0.0, f32(2.3), 0.0, math.nan, f32(36.803), f32(-121.88),
                                                        f32(-1.1)))  # files: exact, as they are
    assert MF.from_item(raw).lat_deg == 36.803001403808594


def test_a_converted_waypoint_that_would_be_refused_is_refused_when_converting(tmp_path):
    """Regression: home 0, 0 and a waypoint at north 0, east 0 was written as latitude 0,
    longitude 0, which from_item then refuses ("not 0, 0"): the file could not be read back. The
    conversion checks every item as from_item does and names the item."""
    mission = Mission((SpeedChange(1.0), Waypoint(north_m=0.0, east_m=0.0, depth_m=2.0)))
    for kind in ("plan", "wpl"):
        with pytest.raises(MF.MissionFileError) as e:
            MF.render(mission, kind, (0.0, 0.0))
        assert str(e.value) == ("items[1]: waypoint north 0.0 m, east 0.0 m from home 0, 0 is latitude 0.0, "
                                "longitude 0.0: NAV_WAYPOINT: latitude 0.0: expected -90..90 (and not 0, 0)")
    assert "north_m: 0.0" in MF.render(mission, "yaml", (0.0, 0.0))  # YAML keeps north/east: nothing to refuse
    src, dst = tmp_path / "null.yaml", tmp_path / "null.plan"
    src.write_text("home: {lat_deg: 0, lon_deg: 0}\nitems:\n  - waypoint: {north_m: 0, east_m: 0}\n")
    r = convert(src, dst)
    assert r.returncode == 2 and not dst.exists() and r.stderr.count("\n") == 1
    assert r.stderr == (f"auvemu: error: {src}: items[0]: waypoint north 0.0 m, east 0.0 m from home 0, 0 is "
                        f"latitude 0.0, longitude 0.0: NAV_WAYPOINT: latitude 0.0: expected -90..90 (and not 0, 0) "
                        f"(writing {dst})\n")


def test_a_waypoint_across_the_antimeridian_converts_to_where_it_was(tmp_path):
    """Regression: home 10, 179.9995 and a waypoint 200 m east was written as longitude −179.99867
    (right), but read back 39 469 971 m west of home: to_local did not take the longitude
    difference the short way round."""
    home = (10.0, 179.9995)
    src, plan, wpl = tmp_path / "a.yaml", tmp_path / "a.plan", tmp_path / "a.waypoints"
    src.write_text(f"home: {{lat_deg: {home[0]}, lon_deg: {home[1]}}}\nitems:\n"
                   "  - waypoint: {north_m: 0, east_m: 200}\n  - waypoint: {north_m: 50, east_m: -300}\n")
    assert convert(src, plan).returncode == 0 and convert(plan, wpl).returncode == 0  # wpl: about the plan's home
    lon = json.loads(plan.read_text())["mission"]["items"][0]["params"][5]
    assert -180.0 < lon < -179.998
    planned = config.read_mission(src)[0]
    for path in (plan, wpl):
        assert_same_after_conversion(config.read_mission(path)[0], planned, home)
    frame = LocalFrame(*home)
    assert frame.to_local(*frame.to_geodetic(0.0, 200.0)) == pytest.approx((0.0, 200.0), abs=1e-6)


def test_wpl_line_zero_is_the_first_item_as_mavproxy_uploads_it(tmp_path):
    """A WPL file holds no home (MF.to_wpl): MAVProxy's wp load uploads every line, line 0 as seq 0
    (pymavlink's MAVWPLoader, which wp load uses, loads it as an item), and this vehicle flies
    seq 0, so a home line would reach the vehicle as an extra first waypoint. Line 0 is the
    mission's first item, read back as one; read_mission gives no home for a WPL file."""
    from pymavlink import mavwp

    home = (10.0, 20.0)
    mission = Mission((Waypoint(north_m=100.0, east_m=0.0), SpeedChange(1.0)))
    w = tmp_path / "h.waypoints"
    w.write_text(MF.render(mission, "wpl", home))
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(w)) == len(mission.items)  # what wp load sends: MISSION_COUNT 2
    assert (loader.wp(0).seq, loader.wp(0).command, loader.wp(0).x) == (0, 16, LocalFrame(*home).to_geodetic(100.0, 0.0)[0])
    back, wpl_home = config.read_mission(w)
    assert wpl_home is None and len(back.items) == 2
    assert_same_after_conversion(back, mission, home)


def test_a_required_nullable_leaf():
    """speed_mps may be null (no change) but must be given: `required`, not a special case."""
    leaf = ITEM_SCHEMAS["speed"]["speed_mps"]
    assert leaf.required and leaf.nullable and leaf.coerce(None) is None
    assert not any(lf.required for kind, tree in ITEM_SCHEMAS.items() for k, lf in tree.items()
                   if (kind, k) != ("speed", "speed_mps"))


def test_a_speed_change_of_minus_one_means_no_change(tmp_path):
    """MAV_CMD_DO_CHANGE_SPEED param2 -1 is "no change" (common.xml): accepted, kept in .plan and
    WPL files; other negative speeds are still refused."""
    assert MF.from_item(MF.RawItem(178, 2, 1.0, -1.0, -1.0)) == SpeedChange(None)
    assert MF.to_item(SpeedChange(None)) == MF.RawItem(178, 2, 1.0, -1.0, -1.0, 0.0)
    mission = Mission((HeadingLeg(10.0, 5.0), SpeedChange(None), SpeedChange(1.2)))
    plan, wpl = tmp_path / "a.plan", tmp_path / "a.waypoints"
    plan.write_text(MF.to_plan(mission, HOME))
    wpl.write_text(MF.to_wpl(mission))
    assert config.read_mission(plan)[0] == config.read_mission(wpl)[0] == mission
    yml = tmp_path / "a.yaml"  # YAML holds it as speed_mps: null, and reads it back
    yml.write_text(MF.to_yaml(mission, HOME))
    assert "speed_mps: null" in yml.read_text()
    assert config.read_mission(yml)[0].items == mission.items
    missing = tmp_path / "m.yaml"  # null must be said: a speed item without speed_mps is an error
    missing.write_text("items:\n  - speed: {}\n")
    with pytest.raises(ConfigError) as e:
        config.read_mission(missing)
    assert str(e.value) == (f"{missing}: items[0].speed.speed_mps: missing; expected a number in [0, 3] m/s, "
                            "or null (no change, MAVLink's speed -1)")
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
        config.read_mission(bad_json)
    survey = tmp_path / "s.plan"
    survey.write_text('{"fileType": "Plan", "mission": {"items": [{"type": "ComplexItem"}]}}')
    with pytest.raises(MF.MissionFileError, match=r"mission\.items\[0\]: type 'ComplexItem' is not supported"):
        config.read_mission(survey)
    wpl = tmp_path / "w.waypoints"
    wpl.write_text("QGC WPL 110\n0\t1\t3\t16\t0\t0\t0\t0\t36.8\t-121.9\t0\t1\n1\t0\t3\t21\t0\t0\t0\t0\t36.8\t-121.9\t0\t1\n")
    with pytest.raises(MF.MissionFileError, match=r"w\.waypoints:3: command 21 is not supported"):
        config.read_mission(wpl)
    wpl.write_text("QGC WPL 110\n0\t1\t3\t16\tx\t0\n")
    with pytest.raises(MF.MissionFileError, match=r"w\.waypoints:2: expected 12 fields"):
        config.read_mission(wpl)
    with pytest.raises(MF.MissionFileError, match="unknown mission format '.kml'"):
        config.read_mission(tmp_path / "a.kml")


def convert(*args):
    return subprocess.run([sys.executable, "-m", "bridge.cli", "mission", "convert", *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)


def test_convert_command(tmp_path):
    plan, wpl, yml = tmp_path / "l.plan", tmp_path / "l.waypoints", tmp_path / "l.yaml"
    assert convert(MISSIONS / "lawnmower.yaml", plan).returncode == 0
    assert convert(plan, wpl).returncode == 0
    assert convert(wpl, yml).returncode == 0
    assert_same_after_conversion(config.read_mission(yml)[0], config.read_mission(MISSIONS / "lawnmower.yaml")[0])
    assert wpl.read_text().startswith("QGC WPL 110\n0\t1\t3\t16\t")  # latitude/longitude, not frame 1
    assert convert(MISSIONS / "lawnmower.yaml", yml).returncode == 0  # YAML to YAML: north/east as they were
    assert config.read_mission(yml)[0].items == config.read_mission(MISSIONS / "lawnmower.yaml")[0].items
    r = convert(tmp_path / "missing.yaml", plan)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "cannot read" in r.stderr
    assert "mission convert: expected IN and OUT" in convert(plan).stderr


def test_a_position_that_rounds_to_0_0_on_the_wire_is_no_position():
    """Regression: 3e-8° from (0, 0) passed convert but became integers 0, 0 in MISSION_ITEM_INT,
    refused at upload. Anything within 5e-8° of (0, 0) is refused everywhere alike."""
    for lat, lon in ((0.0, 0.0), (3e-8, -3e-8), (-4.9e-8, 0.0)):
        with pytest.raises(MF.ItemError, match=r"\(and not 0, 0\)"):
            MF.from_item(MF.RawItem(16, 3, x=lat, y=lon))
    assert MF.from_item(MF.RawItem(16, 3, x=1e-7, y=0.0)).lat_deg == 1e-7  # one unit of 1e-7°: a position


def test_a_waypoints_turn_is_mavlinks_pass_radius():
    """MAV_CMD_NAV_WAYPOINT param 3, the pass radius: 0 ("pass through", what ground stations send)
    is the vehicle's GUID_WP_TURN; any other ("pass by", either side) a wheel-over turn, written as
    1. An explicit fly_over is written as 0, so it reads back as GUID_WP_TURN's (fly-over unless set)."""
    wp = dict(lat_deg=36.81, lon_deg=-121.87)
    assert MF.to_item(Waypoint(**wp, turn="wheel_over")).p3 == 1.0
    assert MF.to_item(Waypoint(**wp)).p3 == MF.to_item(Waypoint(**wp, turn="fly_over")).p3 == 0.0
    raw = MF.to_item(Waypoint(**wp))
    for p3, turn in ((0.0, None), (20.0, "wheel_over"), (-15.0, "wheel_over")):
        assert MF.from_item(replace(raw, p3=p3)).turn == turn, p3
    yaml_back = MF.item_from_yaml("waypoint", {**MF.item_to_yaml(Waypoint(**wp, turn="fly_over"))["waypoint"],
                                               "north_m": None, "east_m": None, "radius_m": None, "depth_m": 0.0,
                                               "altitude_frame": "relative"})
    assert yaml_back.turn == "fly_over"  # YAML holds all three


def test_converting_an_explicit_fly_over_to_a_ground_station_file_says_what_it_becomes(tmp_path):
    src, dst = tmp_path / "fo.yaml", tmp_path / "fo.plan"
    src.write_text("items:\n  - waypoint: {north_m: 100, east_m: 0, turn: fly_over}\n"
                   "  - waypoint: {north_m: 100, east_m: 50, turn: wheel_over}\n")
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "mission", "convert", src, dst], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0 and r.stdout == f"wrote 2 items to {dst}\n"
    assert r.stderr == (f"auvemu: warning: {dst}: a QGroundControl .plan holds a mission's name, home and items only; "
                        "not written: turn: fly_over of item 1 (written as pass radius 0, which a vehicle reads as its "
                        "GUID_WP_TURN)\n")
    items = json.loads(dst.read_text())["mission"]["items"]
    assert [it["params"][2] for it in items] == [0.0, 1.0]


ARDUPILOT_WPL = ("QGC WPL 110\n"
                 "0\t1\t0\t16\t0\t0\t0\t0\t-35.363261\t149.165230\t584.090000\t1\n"  # ArduPilot's home row
                 "1\t0\t3\t16\t0\t0\t0\t0\t-35.361354\t149.163033\t0.000000\t1\n"
                 "2\t0\t3\t16\t0\t0\t0\t0\t-35.360000\t149.164000\t0.000000\t1\n")


def test_a_wpl_files_home_row_is_its_home_not_an_item(tmp_path):
    """ArduPilot and QGroundControl write their home on line 0 (NAV_WAYPOINT, MAV_FRAME_GLOBAL,
    params 1-4 zero): it is the mission's home, and `mission convert` keeps it (it put Monterey's
    there for a file at -35.36, 149.17, and auvemu then refused the file it wrote)."""
    src, dst = tmp_path / "cmac.waypoints", tmp_path / "cmac.yaml"
    src.write_text(ARDUPILOT_WPL)
    mission, home = MF.read_gcs_mission(src)
    assert home == (-35.363261, 149.16523) and len(mission.items) == 2
    assert mission.items[0] == Waypoint(lat_deg=-35.361354, lon_deg=149.163033)
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "mission", "convert", src, dst], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0 and r.stderr == "" and r.stdout == f"wrote 2 items to {dst}\n"
    assert "home:\n  lat_deg: -35.363261\n  lon_deg: 149.16523\n" in dst.read_text()
    ok = subprocess.run([sys.executable, "-m", "bridge.cli", "mission", dst, "--quiet", "--json"],
                        capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0, ok.stderr  # the file it wrote runs: its waypoints are near its home


def test_a_wpl_file_without_a_home_row_says_whose_home_it_gets(tmp_path):
    """A file auvemu (or MAVProxy's wp save from auvemu) wrote has its first item on line 0: it
    stays an item, and the conversion says the output gets the configuration's home."""
    src, dst = tmp_path / "ours.waypoints", tmp_path / "ours.yaml"
    src.write_text(MF.to_wpl(Mission((Waypoint(lat_deg=36.81, lon_deg=-121.87),))))
    mission, home = MF.read_gcs_mission(src)
    assert home is None and len(mission.items) == 1
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "mission", "convert", src, dst], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.startswith("wrote 1 item") and r.stdout.endswith(f" to {dst}\n")
    assert r.stderr == (f"auvemu: warning: {src}: no home row (line 0 is a mission item, not a NAV_WAYPOINT home in "
                        "MAV_FRAME_GLOBAL as ArduPilot and QGroundControl write it); "
                        f"{dst} gets the configuration's home 36.803, -121.88\n")
