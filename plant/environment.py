"""The water the vehicle moves in: a constant ocean current, an external yaw moment and the seafloor.

Frames: positions are north/east (NED, metres); the current is given by its speed and the
direction it flows *towards*, measured clockwise from north, as on a nautical chart. It is
horizontal (no vertical current).

The seafloor is flat at `water_depth_m` below the surface (the 6-DOF plant grounds on it and its
DVL altitude is measured to it; the 3-DOF plants ignore it). The default, 100 m, is coastal
shelf water of the kind the NPS AUV II and its successors worked in (Monterey Bay), and within the
bottom-lock range of a 300 kHz DVL (about 200 m) so that the altitude is always available;
None is deep water, with no seafloor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class Environment:
    current_speed_mps: float = 0.0
    current_direction_rad: float = 0.0  # direction the water flows towards, clockwise from north
    yaw_moment_Nm: float = 0.0  # external moment about the body z axis (positive turns to starboard)
    water_depth_m: float | None = 100.0  # the flat seafloor's depth below the surface; None: no seafloor
    # the current as (north, east) velocity components, derived once
    current_ned_mps: tuple[float, float] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.water_depth_m is not None and not self.water_depth_m > 0.0:
            raise ValueError(f"water_depth_m {self.water_depth_m!r}: the seafloor must lie below the surface "
                             "(a depth > 0 m), or None for deep water")
        c = self.current_speed_mps
        d = self.current_direction_rad
        object.__setattr__(self, "current_ned_mps", (c * math.cos(d), c * math.sin(d)))


CALM = Environment()
