"""The MAVLink command protocol: COMMAND_LONG and COMMAND_INT, each answered with one COMMAND_ACK.

The ACK goes back on the channel the command came from, addressed to the sender's system and
component, from this vehicle's component. A retransmission — the same parameters as the sender's
(system, component) latest command with that command ID, with a higher `confirmation`, within
RETRANSMIT_WINDOW_S of simulated time of it — is answered again with the first result and not
acted on twice, whatever other commands came in between (QGC has several in flight at once).
Anything else is a new command and is acted on: arm, disarm, arm (confirmation 1) arms again.
Unknown commands get UNSUPPORTED; a bad parameter gets DENIED with a STATUSTEXT that says which
and why.

MAVSDK resends with `confirmation` 0 (it does not count), so commands here are written to be
idempotent where that matters: arming an armed vehicle, or an absolute heading, changes nothing.
"""

from __future__ import annotations

import math
import struct
from typing import Callable, NamedTuple

from autopilot.modes import MODES, ModeId
from autopilot.params import ParamError
from bridge.mavlink.dialect import mavlink as M
from bridge.files.text import counted
from bridge.mavlink.links import Channel

ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = (
    M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_TEMPORARILY_REJECTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED,
    M.MAV_RESULT_FAILED)

FORCE_DISARM_CODES = (21196, 2989)  # MAVLink's, and the one MAVProxy/QGC send for "force"
STANDARD_MODES = {M.MAV_STANDARD_MODE_MISSION: ModeId.AUTO}


# PX4 custom (main mode, sub mode) → ours: AUTO/MISSION runs the mission, AUTO/LOITER holds heading
PX4_MODES = {(4.0, 4.0): ModeId.AUTO, (4.0, 3.0): ModeId.HEADING_HOLD}


class Params7(NamedTuple):
    p1: float
    p2: float
    p3: float
    p4: float
    p5: float
    p6: float
    p7: float


class Outcome(NamedTuple):
    result: int
    why: str = ""  # for DENIED/FAILED: the STATUSTEXT
    replies: tuple = ()  # messages sent after the ACK (REQUEST_MESSAGE and friends)


class Latest(NamedTuple):
    """A sender's latest command with one command ID: what it was, and how it was answered."""

    key: tuple  # the parameters' bits
    confirmation: int
    t: float  # when it (or its latest retransmission) came [simulated s]
    result: int


class CommandService:
    HISTORY = 256  # (sender, command ID) pairs remembered; the least recently used is forgotten first
    RETRANSMIT_WINDOW_S = 3.0  # QGC resends after about 1 s, up to 3 times; MAVProxy/pymavlink sooner

    def __init__(self, vehicle) -> None:
        self.v = vehicle
        self.fw = vehicle.fw
        # (src sys, src comp, command ID) -> that sender's latest command with that ID
        self._latest: dict[tuple[int, int, int], Latest] = {}
        self.refused = 0  # COMMAND_ACKs sent with any result but ACCEPTED (retransmissions too)
        self.table: dict[int, Callable[[Channel, Params7, object], Outcome]] = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            M.MAV_CMD_DO_SET_MODE: self._set_mode,
            M.MAV_CMD_DO_SET_STANDARD_MODE: self._set_standard_mode,
            M.MAV_CMD_CONDITION_YAW: self._condition_yaw,
            M.MAV_CMD_DO_CHANGE_SPEED: self._change_speed,
            M.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_message_interval,
            M.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_message_interval,
            M.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._request_capabilities,
            M.MAV_CMD_REQUEST_PROTOCOL_VERSION: self._request_protocol_version,
            M.MAV_CMD_GET_HOME_POSITION: self._get_home,
            M.MAV_CMD_PREFLIGHT_STORAGE: self._preflight_storage,
            M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: self._reboot,
            M.MAV_CMD_DO_SET_MISSION_CURRENT: self._set_mission_current,
            M.MAV_CMD_MISSION_START: self._mission_start,
        }

    def handlers(self) -> dict:
        return {"COMMAND_LONG": self._on_long, "COMMAND_INT": self._on_int}

    # ---- protocol ---------------------------------------------------------------------------
    def _on_long(self, ch: Channel, msg, now_s: float) -> None:
        p = Params7(msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._run(ch, msg, msg.command, p, msg.confirmation, now_s)

    def _on_int(self, ch: Channel, msg, now_s: float) -> None:
        # x, y are degE7 (or local), z metres: only DO_SET_MODE-like commands use p1..p4 here
        p = Params7(msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._run(ch, msg, msg.command, p, 0, now_s)

    def _run(self, ch: Channel, msg, command: int, p: Params7, confirmation: int, now_s: float) -> None:
        slot = (msg.get_srcSystem(), msg.get_srcComponent(), command)
        key = tuple(_bits(x) for x in p)
        last = self._latest.get(slot)
        if (last is not None and last.key == key and confirmation > last.confirmation
                and now_s - last.t <= self.RETRANSMIT_WINDOW_S + 1e-9):
            # a retransmission: answer as before, do not act again
            del self._latest[slot]  # re-inserted last: the least recently used is forgotten first
            self._latest[slot] = last._replace(confirmation=confirmation, t=now_s)
            self._ack(ch, msg, command, last.result)
            return
        handler = self.table.get(command)
        if handler is None:
            outcome = Outcome(UNSUPPORTED)
        else:
            outcome = handler(ch, p, msg)
        if outcome.why:  # the same refusal repeated: at most one STATUSTEXT a second (every one is ACKed)
            self.v.refusal_text(("command", command, outcome.why), f"{_command_name(command)}: {outcome.why}")
        self._latest.pop(slot, None)  # re-inserted last: the least recently used is forgotten first
        self._latest[slot] = Latest(key, confirmation, now_s, outcome.result)
        while len(self._latest) > self.HISTORY:
            self._latest.pop(next(iter(self._latest)))
        self._ack(ch, msg, command, outcome.result)
        for reply in outcome.replies:
            self.v.send(ch, reply)

    def _ack(self, ch: Channel, msg, command: int, result: int) -> None:
        if result != ACCEPTED:
            self.refused += 1
        self.v.send(ch, M.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(),
                                                      msg.get_srcComponent()))

    # ---- commands ---------------------------------------------------------------------------
    def _arm_disarm(self, ch, p: Params7, msg) -> Outcome:
        now = self.v.now_s
        if p.p1 == 1.0:
            reason = self.fw.arm(now)
            return Outcome(ACCEPTED) if reason is None else Outcome(DENIED)  # the firmware said why
        if p.p1 == 0.0:
            self.fw.disarm(now)
            return Outcome(ACCEPTED)
        return Outcome(DENIED, f"param1 {p.p1!r}: expected 1 (arm) or 0 (disarm)")

    def _mode(self, mode: ModeId) -> Outcome:
        reason = self.fw.set_mode(mode, self.v.now_s)
        if reason:
            return Outcome(DENIED, f"mode {mode.name} refused: {reason}")
        return Outcome(ACCEPTED)

    def _set_mode(self, ch, p: Params7, msg) -> Outcome:
        # only bit 0 (custom mode) of param1 matters: MAVSDK also sets the armed bit, which must not arm
        if not (math.isfinite(p.p1) and int(p.p1) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
            return Outcome(DENIED, "only custom modes (param1 bit 0) are supported; param2 is the mode")
        if math.isfinite(p.p3) and p.p3 != 0:
            # a custom sub mode: PX4's (main, sub) encoding, which MAVSDK uses for a generic
            # autopilot (ArduSub's table, ours, has no sub modes; MAVProxy sends 0)
            mode = PX4_MODES.get((p.p2, p.p3))
            if mode is None:
                return Outcome(DENIED, f"PX4 mode (main {p.p2!r}, sub {p.p3!r}) has no counterpart here; "
                                       "AUTO/MISSION (4, 4) and AUTO/LOITER (4, 3) do")
            return self._mode(mode)
        if not math.isfinite(p.p2) or int(p.p2) != p.p2 or int(p.p2) not in set(int(m) for m in MODES):
            names = ", ".join(f"{m.name} {int(m)}" for m in sorted(MODES, key=int) if MODES[m].user_selectable)
            return Outcome(DENIED, f"custom mode {p.p2!r} does not exist; modes: {names}")
        return self._mode(ModeId(int(p.p2)))

    def _set_standard_mode(self, ch, p: Params7, msg) -> Outcome:
        mode = STANDARD_MODES.get(int(p.p1)) if math.isfinite(p.p1) else None
        if mode is None:
            return Outcome(FAILED, f"standard mode {p.p1!r} is not offered (MISSION {M.MAV_STANDARD_MODE_MISSION} is)")
        return self._mode(mode)

    def _condition_yaw(self, ch, p: Params7, msg) -> Outcome:
        """param1 angle [deg, 0 = north], param2 rate [deg/s, 0 = default], param3 direction
        (−1 ccw, 0 shortest, 1 cw), param4 1 relative / 0 absolute."""
        angle, rate, direction, relative = p.p1, p.p2, p.p3, p.p4
        if not math.isfinite(angle) or not (0.0 <= angle <= 360.0 or (relative == 1.0 and abs(angle) <= 360.0)):
            return Outcome(DENIED, f"param1 angle {angle!r} deg: expected 0..360 (or ±360 relative)")
        if not math.isfinite(rate) or rate < 0.0:
            return Outcome(DENIED, f"param2 rate {rate!r} deg/s: expected ≥ 0 (0: the vehicle's default)")
        if direction not in (-1.0, 0.0, 1.0):
            return Outcome(DENIED, f"param3 direction {direction!r}: expected -1 (ccw), 0 (shortest) or 1 (cw)")
        if relative not in (0.0, 1.0):
            return Outcome(DENIED, f"param4 {relative!r}: expected 0 (absolute) or 1 (relative)")
        est = self.fw.status.est
        if relative == 1.0:
            if est is None or not est.valid:
                return Outcome(TEMPORARILY_REJECTED, "no heading estimate yet for a relative turn")
            base = self.fw.setpoint_rad if self.fw.setpoint_rad is not None else est.psi
            # a relative angle with direction: turn that many degrees that way
            sign = -1.0 if direction == -1.0 else 1.0
            target = base + sign * math.radians(abs(angle) if direction else angle)
        else:
            target = math.radians(angle)
        turn = int(direction)
        if relative == 1.0 and direction == 0.0 and abs(angle) > 180.0:
            turn = 1 if angle > 0 else -1  # a relative turn of more than half a circle: as asked
        why = self.fw.set_heading(target, turn, math.radians(rate) if rate > 0 else None)
        return Outcome(ACCEPTED) if why is None else Outcome(DENIED, why)

    def _change_speed(self, ch, p: Params7, msg) -> Outcome:
        speed = p.p2
        if speed == -1.0:
            return Outcome(ACCEPTED)  # "no change"
        why = self.fw.set_speed(speed, self.v.now_s)
        return Outcome(ACCEPTED) if why is None else Outcome(DENIED, f"param2 {why}")

    def _set_message_interval(self, ch, p: Params7, msg) -> Outcome:
        why = self.v.telemetry.set_interval(p.p1, p.p2)
        return Outcome(ACCEPTED) if why is None else Outcome(DENIED, why)

    def _get_message_interval(self, ch, p: Params7, msg) -> Outcome:
        """MESSAGE_INTERVAL for the message ID in param1 (superseded by REQUEST_MESSAGE(244),
        still what MAVProxy and older ground stations send)."""
        reply = self.v.telemetry.message_interval(p.p1)
        if reply is None:
            return Outcome(DENIED, f"param1 {p.p1!r}: expected a message ID (0..65535)")
        return Outcome(ACCEPTED, replies=(reply,))

    def _request_message(self, ch, p: Params7, msg) -> Outcome:
        if not math.isfinite(p.p1):
            return Outcome(DENIED, f"param1 message id {p.p1!r}")
        replies = self.v.telemetry.on_request(int(p.p1), p.p2, ch)
        if replies is None:
            return Outcome(UNSUPPORTED)
        if not replies:
            return Outcome(DENIED, f"message {int(p.p1)}: param2 {p.p2!r} selects nothing")
        return Outcome(ACCEPTED, replies=tuple(replies))

    def _request_capabilities(self, ch, p: Params7, msg) -> Outcome:
        return Outcome(ACCEPTED, replies=(self.v.identity.autopilot_version(c_cast=self.v.params.c_cast(ch)),))

    def _request_protocol_version(self, ch, p: Params7, msg) -> Outcome:
        return Outcome(ACCEPTED, replies=(self.v.identity.protocol_version(),))

    def _get_home(self, ch, p: Params7, msg) -> Outcome:
        return Outcome(ACCEPTED, replies=(self.v.telemetry.home_position(),))

    def _set_mission_current(self, ch, p: Params7, msg) -> Outcome:
        if not (math.isfinite(p.p1) and p.p1 == int(p.p1)):
            return Outcome(DENIED, f"param1 item {p.p1!r}: expected an item number")
        why = self.v.missions.set_current(int(p.p1))
        return Outcome(ACCEPTED) if why is None else Outcome(DENIED, why)

    def _mission_start(self, ch, p: Params7, msg) -> Outcome:
        """param1: the first item (0 from the start); the mission then runs in AUTO."""
        first = int(p.p1) if math.isfinite(p.p1) else 0
        why = self.v.missions.set_current(first)
        if why is None:
            why = self.fw.set_mode(ModeId.AUTO, self.v.now_s)
        return Outcome(ACCEPTED) if why is None else Outcome(DENIED, why)

    def _reboot(self, ch, p: Params7, msg) -> Outcome:
        """param1 1: reboot the autopilot, as ArduPilot's GCS_MAVLINK::handle_preflight_reboot
        answers it: FAILED while armed; UNSUPPORTED for any other param1 (0 nothing, 2 shut down, 3
        stay in the bootloader: there is none here); else ACCEPTED, the ACK sent, and the vehicle
        restarts after this tick from what is stored (bridge/harness/emulator.py: `reboot`)."""
        if self.fw.armed:
            return Outcome(FAILED, "refused while armed; disarm first")
        if p.p1 != 1.0:
            what = {0.0: "do nothing", 2.0: "shut down", 3.0: "reboot into the bootloader"}.get(p.p1)
            return Outcome(UNSUPPORTED, f"param1 {p.p1!r}{f' ({what})' if what else ''}: only 1 "
                                        "(reboot the autopilot) is offered")
        if self.v.reboot is None:
            return Outcome(DENIED, "this vehicle reboots only with its fleet (restart auvemu run)")
        why = self.v.reboot()
        if why is not None:
            return Outcome(FAILED, why)
        self.v.statustext("notice", "Rebooting")
        return Outcome(ACCEPTED)

    def _preflight_storage(self, ch, p: Params7, msg) -> Outcome:
        """param1: 0 read parameters from storage, 1 write them, 2 reset them to the values the
        vehicle starts with when none are stored (the configuration's) and empty the file."""
        store = self.v.params.store
        params = self.fw.params
        action = p.p1
        if action not in (0.0, 1.0, 2.0):
            return Outcome(DENIED, f"param1 {action!r}: expected 0 (load), 1 (save) or 2 (reset)")
        if store is None or store.path is None:
            return Outcome(FAILED, "no parameter file (start with --params FILE)")
        if action == 1.0:
            return Outcome(ACCEPTED) if store.save() else Outcome(FAILED, f"save failed: {store.error}")
        if action == 0.0:
            from bridge.files.params import ParamFileError

            try:
                values = store.load()
            except ParamFileError as e:
                return Outcome(FAILED, str(e))
            try:
                params.update(values, allow_readonly=True)  # all or none
            except ParamError as e:
                return Outcome(FAILED, f"{store.path.name}: {e}")
            self.v.statustext("info", f"Loaded {counted(len(values), 'parameter')} from {store.path.name}")
            return Outcome(ACCEPTED)
        # reset: to what the vehicle starts with when no file is stored, the configuration's values
        # (they design, but must fit the rudder full scale in effect until a reboot)
        try:  # start_values hold every parameter (the configuration's full set)
            params.update(self.v.start_values, allow_readonly=True)
        except ParamError as e:
            return Outcome(FAILED, f"reset refused: {e}")
        store.forget()
        ok = store.save()
        pending = [d.name for d in params.table if d.reboot_required and params[d.name] != params.active(d.name)]
        later = ""
        if pending:  # a stored file had changed them at this start
            later = f"; {', '.join(pending)} take{'s' if len(pending) == 1 else ''} effect after a restart"
        self.v.statustext("notice", f"Parameters reset to the configuration's values{later}")
        return Outcome(ACCEPTED) if ok else Outcome(FAILED, f"save failed: {store.error}")


def _bits(x: float) -> int:
    """A float's identity for de-duplication (NaN equals NaN)."""
    return struct.unpack("<Q", struct.pack("<d", float(x)))[0]


def _command_name(command: int) -> str:
    entry = M.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry else f"command {command}"
