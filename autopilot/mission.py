"""The firmware's mission model and its executor.

A mission is a sequence of items. This module is the one internal model; YAML files (and, in the
MAVLink bridge, mission items) convert to and from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Union

from autopilot.geo import wrap_pi


@dataclass(frozen=True)
class HeadingLeg:
    """Hold a heading for hold_s seconds."""

    heading_rad: float
    hold_s: float


MissionItem = Union[HeadingLeg]


@dataclass(frozen=True)
class Mission:
    items: tuple[MissionItem, ...] = ()
    name: str = ""


class MissionExecutor:
    """Runs a mission item by item from the current index; resumable."""

    def __init__(self, mission: Mission) -> None:
        self.mission = mission
        self.index = 0
        self.item_start_s: float | None = None
        self.finished = not mission.items
        self.last_heading_rad: float | None = None
        self.reached: list[int] = []  # indices reached since last drained

    def set_current(self, index: int) -> None:
        self.index = index
        self.item_start_s = None
        self.finished = index >= len(self.mission.items)

    def heading_setpoint(self, now_s: float, current_heading_rad: float) -> float:
        """The heading to steer now; advances through items whose time is up."""
        while not self.finished:
            item = self.mission.items[self.index]
            if self.item_start_s is None:
                self.item_start_s = now_s
            if isinstance(item, HeadingLeg):
                self.last_heading_rad = item.heading_rad
                if now_s - self.item_start_s < item.hold_s - 1e-9:
                    return item.heading_rad
            self.reached.append(self.index)
            self.index += 1
            self.item_start_s = None
            self.finished = self.index >= len(self.mission.items)
        if self.last_heading_rad is None:
            self.last_heading_rad = current_heading_rad
        return self.last_heading_rad

    def leg_start_s(self) -> float | None:
        return self.item_start_s


def heading_deg_to_rad(deg: float) -> float:
    return wrap_pi(math.radians(deg))
