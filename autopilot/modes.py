"""Flight modes: small classes with a fixed number, an entry check and a `run`.

`run` returns what the mode wants this tick: a heading setpoint for the heading controller, or a
direct rudder angle (MANUAL). Entering a mode that steers a heading resets the controller from the
current state (the firmware does this), so a mode change never makes the rudder jump. `enter`
runs while `fw.mode` is still the mode being left.
"""

from __future__ import annotations

from enum import IntEnum
from typing import TYPE_CHECKING, NamedTuple

from autopilot.estimator import Estimate
from autopilot.geo import wrap_pi

if TYPE_CHECKING:
    from autopilot.firmware import Firmware


class ModeId(IntEnum):
    """custom_mode numbers on MAVLink; fixed forever.

    They follow ArduSub's numbering where the meaning is close (MANUAL 19, AUTO 3, GUIDED 4), so
    that ground stations which name a submarine's modes by ArduSub's table (MAVProxy, pymavlink's
    mode_mapping) show and set them correctly: HEADING_HOLD is ArduSub's STABILIZE (0), which holds
    heading, and FAILSAFE its SURFACE (9). Ground stations that read AVAILABLE_MODES get our names.
    """

    HEADING_HOLD = 0
    AUTO = 3
    GUIDED = 4
    FAILSAFE = 9
    MANUAL = 19


class Demand(NamedTuple):
    setpoint_rad: float | None = None  # steer this heading
    rudder_rad: float | None = None  # or put the rudder here


class Mode:
    id: ModeId
    steers_heading = True
    user_selectable = True
    takes_setpoints = False  # accepts heading setpoints from a ground station

    def enter(self, fw: Firmware, est: Estimate) -> str | None:
        """None to accept, or the reason for refusing."""
        return None

    def leave(self, fw: Firmware, now_s: float) -> None:
        """Called when another mode takes over."""

    def run(self, fw: Firmware, est: Estimate, now_s: float) -> Demand:
        raise NotImplementedError


class Manual(Mode):
    """The pilot's yaw stick (MANUAL_CONTROL r, ±1) is the rudder, ±RUD_LIMIT_DEG."""

    id = ModeId.MANUAL
    steers_heading = False

    def leave(self, fw, now_s):
        fw.clear_manual_input()  # a stick deflection for the rudder must not turn the next mode's heading

    def run(self, fw, est, now_s):
        return Demand(rudder_rad=-fw.manual_yaw(now_s) * fw.controller.rudder_limit_rad)


def _hold_on_entry(fw: Firmware, est: Estimate) -> None:
    """A heading-holding mode's setpoint on entry: the last one, if the mode before steered it;
    the heading it has now if there is none, or if the mode before did not steer a heading
    (MANUAL: the old setpoint is stale, the vehicle has turned since)."""
    if fw.setpoint_rad is None or not MODES[fw.mode].steers_heading:
        fw.setpoint_rad = est.psi


class HeadingHold(Mode):
    """Holds the heading it had on entry (or the last setpoint, if one was given and the mode
    before steered it; after MANUAL, the heading it has); the pilot's yaw stick (MANUAL_CONTROL r)
    turns that heading at up to MAN_YAW_RATE."""

    id = ModeId.HEADING_HOLD

    def enter(self, fw, est):
        _hold_on_entry(fw, est)
        return None

    def run(self, fw, est, now_s):
        if fw.setpoint_rad is None:  # the mode the firmware boots in was never entered: hold this heading
            fw.setpoint_rad = est.psi
        r = fw.manual_yaw(now_s)
        if r:
            fw.setpoint_rad = wrap_pi(fw.setpoint_rad + r * fw.man_yaw_rate_radps * fw.dt)
        return Demand(setpoint_rad=fw.setpoint_rad)


class Guided(Mode):
    """Steers the heading setpoints a ground station sends (until the first, what HEADING_HOLD
    would hold on entry)."""

    id = ModeId.GUIDED
    takes_setpoints = True

    def enter(self, fw, est):
        _hold_on_entry(fw, est)
        return None

    def run(self, fw, est, now_s):
        if fw.setpoint_rad is None:
            fw.setpoint_rad = est.psi
        rate = fw.yaw_rate(now_s)
        if rate:
            fw.setpoint_rad = wrap_pi(fw.setpoint_rad + rate * fw.dt)
        return Demand(setpoint_rad=fw.setpoint_rad)


class Auto(Mode):
    """Runs the loaded mission from its current item; at the end, holds the last heading."""

    id = ModeId.AUTO

    def enter(self, fw, est):
        if fw.mission_executor is None or not fw.mission_executor.mission.items:
            return "no mission loaded"
        fw.mission_executor.resume(est.t)
        return None

    def leave(self, fw, now_s):
        if fw.mission_executor is not None:  # None: the mission was cleared while it ran
            fw.mission_executor.pause(now_s)

    def run(self, fw, est, now_s):
        sp = fw.mission_executor.step(fw, est, now_s)
        fw.setpoint_rad = sp
        return Demand(setpoint_rad=sp)


class Failsafe(Mode):
    """Entered by the firmware on a ground-station failsafe, not by request: holds the heading it
    had (FS_GCS_ACTION hold), or puts the rudder neutral (neutral)."""

    id = ModeId.FAILSAFE
    user_selectable = False

    def enter(self, fw, est):
        fw.setpoint_rad = est.psi
        return None

    def run(self, fw, est, now_s):
        if fw.failsafe_neutral:
            return Demand(rudder_rad=0.0)
        return Demand(setpoint_rad=fw.setpoint_rad)


MODES: dict[ModeId, Mode] = {m.id: m for m in (Manual(), HeadingHold(), Guided(), Auto(), Failsafe())}
