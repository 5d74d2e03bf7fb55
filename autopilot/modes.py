"""Flight modes: small classes with a fixed number, an entry check and a `run`.

`run` returns what the mode wants this tick: a heading setpoint for the heading controller, or a
direct rudder angle (MANUAL). Entering a mode that steers a heading resets the controller from the
current state (the firmware does this), so a mode change never makes the rudder jump.
"""

from __future__ import annotations

from enum import IntEnum
from typing import TYPE_CHECKING, NamedTuple

from autopilot.estimator import Estimate

if TYPE_CHECKING:
    from autopilot.firmware import Firmware


class ModeId(IntEnum):
    """custom_mode numbers on MAVLink; fixed forever."""

    MANUAL = 0
    HEADING_HOLD = 1
    GUIDED = 2
    AUTO = 3
    FAILSAFE = 4


class Demand(NamedTuple):
    setpoint_rad: float | None = None  # steer this heading
    rudder_rad: float | None = None  # or put the rudder here


class Mode:
    id: ModeId
    steers_heading = True
    user_selectable = True

    def enter(self, fw: Firmware, est: Estimate) -> str | None:
        """None to accept, or the reason for refusing."""
        return None

    def run(self, fw: Firmware, est: Estimate, now_s: float) -> Demand:
        raise NotImplementedError


class Manual(Mode):
    id = ModeId.MANUAL
    steers_heading = False

    def run(self, fw, est, now_s):
        return Demand(rudder_rad=fw.manual_rudder_rad)


class HeadingHold(Mode):
    """Holds the heading it had on entry (or the last setpoint, if one was given)."""

    id = ModeId.HEADING_HOLD

    def enter(self, fw, est):
        if fw.setpoint_rad is None:
            fw.setpoint_rad = est.psi
        return None

    def run(self, fw, est, now_s):
        return Demand(setpoint_rad=fw.setpoint_rad)


class Guided(Mode):
    """Steers the heading setpoints a ground station sends."""

    id = ModeId.GUIDED

    def enter(self, fw, est):
        if fw.setpoint_rad is None:
            fw.setpoint_rad = est.psi
        return None

    def run(self, fw, est, now_s):
        return Demand(setpoint_rad=fw.setpoint_rad)


class Auto(Mode):
    """Runs the loaded mission from its current item; at the end, holds the last heading."""

    id = ModeId.AUTO

    def enter(self, fw, est):
        if fw.mission_executor is None or not fw.mission_executor.mission.items:
            return "no mission loaded"
        return None

    def run(self, fw, est, now_s):
        sp = fw.mission_executor.heading_setpoint(now_s, est.psi)
        fw.setpoint_rad = sp
        return Demand(setpoint_rad=sp)


class Failsafe(Mode):
    """Entered by the firmware on a failsafe, not by request: holds the heading it had."""

    id = ModeId.FAILSAFE
    user_selectable = False

    def enter(self, fw, est):
        if fw.setpoint_rad is None:
            fw.setpoint_rad = est.psi
        return None

    def run(self, fw, est, now_s):
        return Demand(setpoint_rad=fw.setpoint_rad)


MODES: dict[ModeId, Mode] = {m.id: m for m in (Manual(), HeadingHold(), Guided(), Auto(), Failsafe())}
