"""The local north/east frame about home, everywhere a home may be: beside the antimeridian the
longitude difference is taken the short way round, and longitudes stay in −180..180."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.geo import LocalFrame

finite = dict(allow_nan=False, allow_infinity=False)
PROFILE = settings(max_examples=300, derandomize=True, deadline=None)
homes = st.tuples(st.floats(-89, 89, **finite),
                  st.one_of(st.floats(-180, 180, **finite), st.floats(179.99, 180, **finite),
                            st.floats(-180, -179.99, **finite)))
offsets = st.floats(-1e5, 1e5, **finite)


def test_a_point_across_the_antimeridian_is_metres_away():
    """Regression: home 10, 179.9995 and a point 200 m east (longitude −179.99867) came back
    39 469 971 m west of home."""
    f = LocalFrame(10.0, 179.9995)
    lat, lon = f.to_geodetic(0.0, 200.0)
    assert lat == 10.0 and -180.0 < lon < -179.998
    north, east = f.to_local(lat, lon)
    assert north == 0.0 and east == pytest.approx(200.0, abs=1e-6)
    west = LocalFrame(-45.0, -179.9999)  # 0.0002° west across the antimeridian, twice 0.0001° east
    assert west.to_local(-45.0, 179.9999)[1] == pytest.approx(-2 * west.to_local(-45.0, -179.9998)[1], rel=1e-6)
    assert -20.0 < west.to_local(-45.0, 179.9999)[1] < -10.0


def test_values_in_range_are_unchanged_bit_for_bit():
    from autopilot.geo import wrap_180

    assert [wrap_180(x) for x in (-180.0, -121.88, -0.0, 0.0, 179.9999999, 180.0)] == [-180.0, -121.88, -0.0, 0.0,
                                                                                        179.9999999, 180.0]
    assert math.copysign(1.0, wrap_180(-0.0)) == -1.0
    assert wrap_180(180.5) == -179.5 and wrap_180(-180.25) == 179.75 and wrap_180(540.0) == -180.0
    f = LocalFrame(36.803, -121.88)  # far from the antimeridian: exactly as before the wrap
    assert f.to_geodetic(120.0, -40.0) == (36.803 + 120.0 / f._m_per_deg_lat, -121.88 + -40.0 / f._m_per_deg_lon)
    assert f.to_local(36.81, -121.87) == ((36.81 - 36.803) * f._m_per_deg_lat, (-121.87 + 121.88) * f._m_per_deg_lon)


@PROFILE
@given(homes, offsets, offsets)
def test_north_east_round_trips_everywhere(home, north, east):
    f = LocalFrame(*home)
    lat, lon = f.to_geodetic(north, east)
    assert -180.0 <= lon <= 180.0
    n, e = f.to_local(lat, lon)
    assert abs(n - north) <= 1e-6 and abs(e - east) <= 1e-6


def test_non_finite_angles_pass_through_for_the_caller_to_judge():
    """Regression (the MAVLink fuzz campaign): an infinite east position reached wrap_180 from
    GLOBAL_POSITION_INT and math.remainder raised, failing the telemetry handler."""
    from autopilot.geo import wrap_180

    assert wrap_180(math.inf) == math.inf and wrap_180(-math.inf) == -math.inf and math.isnan(wrap_180(math.nan))
    lat, lon = LocalFrame(10.0, 20.0).to_geodetic(0.0, math.inf)
    assert lat == 10.0 and lon == math.inf


def test_the_wheel_over_distance_is_capped_at_a_turning_radius():
    """R·tan(Δχ/2) before the corner, R = U/r (2 m/s at 0.1 rad/s: 20 m), for a course change of
    up to 90°; past it R (a 177° turn back would be 12.7 R, and was capped at half the line only),
    and never more than half of either line."""
    from autopilot.guidance import LosState, wheel_over_m

    line = LosState((0.0, 0.0), (400.0, 0.0))
    for end, expected in (((400.0, 400.0), 20.0), ((600.0, 200.0 / math.sqrt(3)), 20.0 * math.tan(math.pi / 12)),
                          ((0.0, 20.0), 20.0), ((400.0, 30.0), 15.0)):
        turn = math.atan2(end[1], end[0] - 400.0)
        assert wheel_over_m(line, end, 2.0, 0.1) == pytest.approx(expected), math.degrees(turn)
    assert wheel_over_m(line, None, 2.0, 0.1) == 0.0
