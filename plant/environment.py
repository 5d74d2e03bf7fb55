"""The water the vehicle moves in: a constant ocean current and an external yaw moment.

Frames: positions are north/east (NED, metres); the current is given by its speed and the
direction it flows *towards*, measured clockwise from north, as on a nautical chart.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class Environment:
    current_speed_mps: float = 0.0
    current_direction_rad: float = 0.0  # direction the water flows towards, clockwise from north
    yaw_moment_Nm: float = 0.0  # external moment about the body z axis (positive turns to starboard)
    # the current as (north, east) velocity components, derived once
    current_ned_mps: tuple[float, float] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        c = self.current_speed_mps
        d = self.current_direction_rad
        object.__setattr__(self, "current_ned_mps", (c * math.cos(d), c * math.sin(d)))


CALM = Environment()
