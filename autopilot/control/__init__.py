"""Heading controllers, by the names used in configuration and the CTL_TYPE parameter.

    base.py         what every controller offers the firmware (HeadingController, ControlOutput),
                    the design model from the parameters, the switching function
    design.py       sliding-mode design from a linear design model: surfaces and gains
    reference.py    a heading reference that the design model can follow exactly
    smc_paper.py, hosmc_paper.py, hosmc.py    the controllers
    selection.py    the one CTL_TYPE selects, and whether parameters give one that can be designed

This package face only hands names on.
"""

from autopilot.control.base import ControlOutput, HeadingController
from autopilot.control.selection import (REGISTRY, SCHEDULE_RATIOS, build, design_problem, estimator_problem,
                                         rudder_problem)

__all__ = ["ControlOutput", "HeadingController", "REGISTRY", "SCHEDULE_RATIOS", "build", "design_problem",
           "estimator_problem", "rudder_problem"]
