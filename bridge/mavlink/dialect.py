"""The MAVLink dialect the vehicle speaks: MAVLink 2, pymavlink's `all` (a superset of common;
AVAILABLE_MODES and CURRENT_MODE exist only in `development` and `all` in pymavlink 2.4.50)."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")  # before anything imports mavutil: it picks v1 otherwise

from pymavlink.dialects.v20 import all as mavlink  # noqa: E402

__all__ = ["mavlink"]
