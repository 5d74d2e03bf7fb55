"""Heading setpoints from a ground station, every standard way but CONDITION_YAW (a command).

* SET_ATTITUDE_TARGET: yaw from the quaternion (type_mask bit 7 clear), or a yaw rate (bit 2
  clear, attitude ignored); roll, pitch and thrust are ignored, as an AUV at constant depth has
  no use for them.
* SET_POSITION_TARGET_LOCAL_NED with only yaw or only yaw_rate used (position, velocity and
  acceleration ignored in type_mask). ArduSub drops this case silently; it is honoured here.
  In the BODY frames yaw is relative to the current heading.
* MANUAL_CONTROL `r` (±1000) in MANUAL (the rudder) and HEADING_HOLD (turns the held heading).

A setpoint in a mode that cannot take it is refused with a STATUSTEXT, at most once a second per
message type so that a 50 Hz stream of them does not flood the link.
"""

from __future__ import annotations

import math

from autopilot.modes import ModeId
from bridge.mavlink.dialect import mavlink as M
from bridge.mavlink.links import Channel

ATT_IGNORE_YAW_RATE = M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE  # 4
ATT_IGNORE_ATTITUDE = M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE  # 128
POS_IGNORE = (M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
              | M.POSITION_TARGET_TYPEMASK_Z_IGNORE | M.POSITION_TARGET_TYPEMASK_VX_IGNORE
              | M.POSITION_TARGET_TYPEMASK_VY_IGNORE | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE
              | M.POSITION_TARGET_TYPEMASK_AX_IGNORE | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
              | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
YAW_IGNORE = M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
YAW_RATE_IGNORE = M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
BODY_FRAMES = (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_BODY_FRD)
LOCAL_FRAMES = (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_LOCAL_FRD, *BODY_FRAMES)


class SetpointService:
    def __init__(self, vehicle) -> None:
        self.v = vehicle
        self.fw = vehicle.fw
        self.refused = 0
        self._last_refusal: dict[str, float] = {}

    def handlers(self) -> dict:
        return {
            "SET_ATTITUDE_TARGET": self._on_attitude_target,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_position_target,
            "MANUAL_CONTROL": self._on_manual_control,
        }

    def _refuse(self, kind: str, why: str) -> None:
        self.refused += 1
        last = self._last_refusal.get(kind)
        if last is None or self.v.now_s - last >= 1.0:
            self._last_refusal[kind] = self.v.now_s
            self.v.statustext("warning", f"{kind} refused: {why}")

    def _heading(self, kind: str, heading_rad: float) -> None:
        why = self.fw.set_heading(heading_rad)
        if why:
            self._refuse(kind, why)

    def _rate(self, kind: str, rate_radps: float) -> None:
        why = self.fw.set_yaw_rate(rate_radps, self.v.now_s)
        if why:
            self._refuse(kind, why)

    def _on_attitude_target(self, ch: Channel, msg, now_s: float) -> None:
        mask = msg.type_mask
        if not mask & ATT_IGNORE_ATTITUDE:
            w, x, y, z = msg.q
            if not all(math.isfinite(c) for c in (w, x, y, z)) or w * w + x * x + y * y + z * z < 1e-6:
                self._refuse("SET_ATTITUDE_TARGET", "quaternion is not a rotation")
                return
            self._heading("SET_ATTITUDE_TARGET", math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
        elif not mask & ATT_IGNORE_YAW_RATE:
            if not math.isfinite(msg.body_yaw_rate):
                self._refuse("SET_ATTITUDE_TARGET", f"body_yaw_rate {msg.body_yaw_rate!r}")
                return
            self._rate("SET_ATTITUDE_TARGET", msg.body_yaw_rate)
        else:
            self._refuse("SET_ATTITUDE_TARGET", "type_mask ignores both attitude and yaw rate")

    def _on_position_target(self, ch: Channel, msg, now_s: float) -> None:
        kind = "SET_POSITION_TARGET_LOCAL_NED"
        mask = msg.type_mask
        if mask & POS_IGNORE != POS_IGNORE:
            self._refuse(kind, "only yaw or yaw_rate targets are supported (type_mask must ignore position, "
                               "velocity and acceleration)")
            return
        if msg.coordinate_frame not in LOCAL_FRAMES:
            self._refuse(kind, f"coordinate_frame {msg.coordinate_frame} is not a local frame")
            return
        if not mask & YAW_IGNORE:
            if not math.isfinite(msg.yaw):
                self._refuse(kind, f"yaw {msg.yaw!r}")
                return
            yaw = msg.yaw
            if msg.coordinate_frame in BODY_FRAMES:
                est = self.fw.status.est
                if est is None or not est.valid:
                    self._refuse(kind, "no heading estimate yet for a body-frame yaw")
                    return
                yaw += est.psi
            self._heading(kind, yaw)
        elif not mask & YAW_RATE_IGNORE:
            if not math.isfinite(msg.yaw_rate):
                self._refuse(kind, f"yaw_rate {msg.yaw_rate!r}")
                return
            self._rate(kind, msg.yaw_rate)
        else:
            self._refuse(kind, "type_mask ignores both yaw and yaw_rate")

    def _on_manual_control(self, ch: Channel, msg, now_s: float) -> None:
        if msg.target not in (0, self.v.sysid):
            self.v.counters.not_for_us += 1
            return
        if self.fw.mode not in (ModeId.MANUAL, ModeId.HEADING_HOLD):
            self._refuse("MANUAL_CONTROL", f"mode {self.fw.mode.name} does not take the yaw stick "
                                           "(MANUAL and HEADING_HOLD do)")
            return
        if not -1000 <= msg.r <= 1000:
            self._refuse("MANUAL_CONTROL", f"r {msg.r}: expected -1000..1000")
            return
        self.fw.manual_input(msg.r / 1000.0, now_s)
