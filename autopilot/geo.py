"""Angles, quaternions and the local north–east frame about a home point.

Positions near home use the WGS-84 radii of curvature at the home latitude (a flat-earth tangent
plane), which is accurate to well under a metre over the few kilometres of an AUV mission.
"""

from __future__ import annotations

import math

WGS84_A_M = 6_378_137.0
WGS84_E2 = 6.694_379_990_14e-3


def wrap_pi(angle_rad: float) -> float:
    """The angle in [−π, π)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def turn_angle(from_angle, to_angle, direction: int = 0, full_turn: float = 2.0 * math.pi):
    """The turn from one heading to another as it is asked for: the shorter way (direction 0,
    in [−half, half) of a full turn), clockwise (1, in [0, full)) or counter-clockwise (−1, in
    (−full, 0]): MAV_CMD_CONDITION_YAW's param 3. Radians, or degrees with full_turn 360; numpy
    arrays too."""
    half = full_turn / 2.0
    d = (to_angle - from_angle + half) % full_turn - half
    if direction > 0:
        return d + full_turn * (d < 0)
    if direction < 0:
        return d - full_turn * (d > 0)
    return d


def wrap_180(angle_deg: float) -> float:
    """The angle in −180..180 degrees; one already in that range is returned as it is, bit for
    bit (math.remainder is exact)."""
    if -180.0 <= angle_deg <= 180.0 or not math.isfinite(angle_deg):  # NaN, ±inf: left for the caller
        return angle_deg
    return math.remainder(angle_deg, 360.0)


def wrap_2pi(angle_rad: float) -> float:
    """The angle in [0, 2π)."""
    return angle_rad % (2.0 * math.pi)


def yaw_to_quaternion_xyzw(yaw_rad: float) -> tuple[float, float, float, float]:
    """NED→body quaternion of a level vehicle heading `yaw_rad` (x, y, z, w)."""
    return (0.0, 0.0, math.sin(yaw_rad / 2.0), math.cos(yaw_rad / 2.0))


def quaternion_xyzw_to_yaw(q: tuple[float, float, float, float]) -> float:
    """Yaw (ZYX Euler) of a NED→body quaternion, in [−π, π]."""
    x, y, z, w = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def radii_of_curvature(lat_deg: float) -> tuple[float, float]:
    """Meridian (north) and prime-vertical (east) radii of curvature, in metres."""
    s = math.sin(math.radians(lat_deg))
    d = 1.0 - WGS84_E2 * s * s
    return WGS84_A_M * (1.0 - WGS84_E2) / d**1.5, WGS84_A_M / math.sqrt(d)


class LocalFrame:
    """North/east metres about a home point, and back to latitude/longitude in degrees."""

    __slots__ = ("home_lat_deg", "home_lon_deg", "_m_per_deg_lat", "_m_per_deg_lon")

    def __init__(self, home_lat_deg: float, home_lon_deg: float) -> None:
        self.home_lat_deg = home_lat_deg
        self.home_lon_deg = home_lon_deg
        rn, re = radii_of_curvature(home_lat_deg)
        self._m_per_deg_lat = math.radians(1.0) * rn
        self._m_per_deg_lon = math.radians(1.0) * re * math.cos(math.radians(home_lat_deg))

    def to_geodetic(self, north_m: float, east_m: float) -> tuple[float, float]:
        """Latitude and longitude of a point about home; the longitude in −180..180 (a point east
        of a home near 180° is at −179.99…, not 180.00…)."""
        return (
            self.home_lat_deg + north_m / self._m_per_deg_lat,
            wrap_180(self.home_lon_deg + east_m / self._m_per_deg_lon),
        )

    def to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """North and east of a point about home; the longitude difference is taken the short way
        round (−180..180°), so a point across the antimeridian from home is metres away, not the
        width of the Earth."""
        return (
            (lat_deg - self.home_lat_deg) * self._m_per_deg_lat,
            wrap_180(lon_deg - self.home_lon_deg) * self._m_per_deg_lon,
        )
