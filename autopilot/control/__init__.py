"""Heading controllers, by the names used in configuration and the CTL_TYPE parameter."""

from __future__ import annotations

from autopilot.control.base import ControlOutput, HeadingController
from autopilot.control.hosmc import Hosmc
from autopilot.control.hosmc_paper import HosmcPaper
from autopilot.control.smc_paper import SmcPaper
from autopilot.params import CONTROLLERS, Params

REGISTRY: dict[str, type[HeadingController]] = {c.name: c for c in (SmcPaper, HosmcPaper, Hosmc)}
assert set(REGISTRY) == set(CONTROLLERS.values())


def build(params: Params, dt: float, speed_ratio: float = 1.0) -> HeadingController:
    """The controller that CTL_TYPE selects, for a loop period dt."""
    return REGISTRY[CONTROLLERS[params["CTL_TYPE"]]](params, dt, speed_ratio)


__all__ = ["ControlOutput", "HeadingController", "REGISTRY", "build"]
