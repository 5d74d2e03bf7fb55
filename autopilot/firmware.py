"""The autopilot firmware: bus in, estimate, mode, heading control, bus out — once per tick.

The firmware does not know it is simulated. Its only inputs are decoded bus messages (from its
`BusPort`) and commands from the ground-station bridge (`arm`, `set_mode`, `set_heading`, …); its
only outputs are bus messages (ArrayCommand to the rudder servo, RawCommand to the ESC, its own
NodeStatus) and the telemetry snapshot `status`. Time is what the scheduler passes in.

Tasks (`tasks()`), in the order they run within a tick:
    control      at LOOP_RATE_HZ: read the bus, judge node health, estimate, run the mode and
                 the controller, command the actuators
    node_status  at 1 Hz: broadcast the autopilot's own NodeStatus
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Iterable, Protocol

from autopilot.control import selection
from autopilot.control.base import ControlOutput, design_model_from
from autopilot.estimator import EST_TYPES, Estimate, build_estimator
from autopilot.faults import MOVING_MPS, REFUSALS, ConsistencyWatch, NavGate, RudderWatch
from autopilot.geo import LocalFrame, wrap_pi
from autopilot.health import HealthMonitor
from autopilot.messages import (
    COMMAND_TYPE_UNITLESS,
    ESC_RAW_MAX,
    ActuatorStatus,
    ArrayCommand,
    BusMessage,
    Command,
    EscStatus,
    GlobalNavigationSolution,
    NodeStatus,
    RawCommand,
    Received,
    ServiceReceived,
)
from autopilot.mission import Mission, MissionExecutor, item_number
from autopilot.nodemonitor import NodeMonitor
from autopilot.modes import MODES, Demand, ModeId
from autopilot.params import GCS_LOSS_ACTIONS, Params
from autopilot.scheduler import Task

RUDDER_ACTUATOR_ID = 1
SEVERITY = {"emergency": 0, "alert": 1, "critical": 2, "error": 3, "warning": 4, "notice": 5, "info": 6, "debug": 7}


class BusPort(Protocol):
    """The firmware's CAN port: decoded messages in, messages out."""

    def receive(self) -> Iterable[Received]: ...

    def send(self, message: BusMessage) -> None: ...


@dataclass(frozen=True)
class Event:
    """Something worth telling the ground station (becomes a STATUSTEXT)."""

    t: float
    severity: str
    text: str


class EventLog:
    """The firmware's messages, oldest first: the latest `keep` of them, so that a vehicle running
    for days does not grow. Each has a sequence number; a reader keeps the number it has reached
    and asks for what came `since` (it loses the oldest only if it falls `keep` messages behind)."""

    def __init__(self, keep: int = 1000) -> None:
        self._items: deque[Event] = deque(maxlen=keep)
        self.total = 0  # messages ever logged: the sequence number of the next one

    def append(self, event: Event) -> None:
        self._items.append(event)
        self.total += 1

    def since(self, seq: int) -> list[Event]:
        missed = self.total - seq
        if missed <= 0:
            return []
        return list(self._items)[-missed:] if missed < len(self._items) else list(self._items)

    def __iter__(self):
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)


@dataclass(slots=True)
class Status:
    """What the firmware did in its last control tick: telemetry and logs read this."""

    t: float = 0.0
    mode: ModeId = ModeId.MANUAL
    armed: bool = False
    setpoint_rad: float | None = None
    heading_ref_rad: float = 0.0
    est: Estimate | None = None
    rudder_cmd_rad: float = 0.0
    prop_cmd_radps: float = 0.0
    s: float = 0.0
    s_c: float = 0.0
    node_failsafe: bool = False
    ticks: int = 0
    mission_index: int = 0
    setpoint_direction: int = 0  # the setpoint is to be reached turning this way (0: the shorter way)


@dataclass
class Firmware:
    params: Params
    port: BusPort
    frame: LocalFrame
    mission: Mission | None = None
    status: Status = field(default_factory=Status)
    events: EventLog = field(default_factory=EventLog)

    def __post_init__(self) -> None:
        p = self.params
        self.rate_hz = int(p["LOOP_RATE_HZ"])
        self.dt = 1.0 / self.rate_hz
        self.node_id = int(p["CAN_NODE_ID"])
        self.ids = {"rudder": int(p["CAN_SERVO_ID"]), "esc": int(p["CAN_ESC_ID"]), "nav": int(p["CAN_NAV_ID"])}
        self.health = HealthMonitor.for_ids(self.ids, self.dt, int(p["FS_MISSED"]), p["FS_NODE_TIMEOUT"])
        self.nav_gate = NavGate(math.radians(p["NAV_JUMP_DEG"]), p["NAV_REALIGN_S"], int(p["FS_MISSED"]) * self.dt)
        self._nav_refusal: str | None = None
        self.rudder_watch = RudderWatch(math.radians(p["RUD_STUCK_DEG"]), p["RUD_STUCK_S"])
        self.consistency = ConsistencyWatch(p["NAV_NIS_MAX"], p["NAV_NIS_WINDOW"], self.dt)
        self._rudder_sent = 0.0  # the rudder command of the previous tick [rad]
        self._rudder_scale_rad = math.radians(p["RUD_SCALE_DEG"])  # UNITLESS ±1 at the servo
        self.speed_ratio = 1.0  # measured speed over DM_SPEED, as the design model is scheduled
        self.estimator = build_estimator(p, design_model_from(p), self.dt, self.frame)
        self._est_type = p["EST_TYPE"]
        self._est_gain_check = True  # look at EST_GAIN at the next tick (at start, after a change)
        self._est_gain_noted = False
        self.controller = selection.build(p, self.dt)
        self._tune_controller_to_estimator()
        self._params_version = p.version
        self._ctl_type = p["CTL_TYPE"]
        self.mode: ModeId = ModeId.HEADING_HOLD
        self.armed = False
        self.setpoint_rad: float | None = None
        self._turn = (math.nan, 0)  # (setpoint, direction) of the last directed turn (command_turn)
        self.speed_mps = p["SPD_CRUISE"]
        self._manual = (0.0, -1e9)  # (yaw stick in [−1, 1], when it was received)
        self._yaw_rate = (0.0, -1e9)  # (yaw-rate setpoint [rad/s], when it was received)
        self.man_yaw_rate_radps = math.radians(p["MAN_YAW_RATE"])
        # ground-station link: failsafe in simulated time
        self.gcs_last_heartbeat_s: float | None = None
        self.gcs_failsafe = False
        self.failsafe_neutral = False
        self._mode_before_failsafe: ModeId | None = None
        self._cruise_raw = self._esc_raw()
        self.mission_executor = MissionExecutor(self.mission, self.frame) if self.mission else None
        self._needs_reset = True
        self._last_output = ControlOutput(0.0, 0.0, 0.0, 0.0)
        self._pending_mode: ModeId | None = None
        self.autostart = False  # arm and run the mission at the first tick every node is healthy
        self.propeller_rpm = 0
        self.boot_s = 0.0
        self.node_monitor = NodeMonitor(self)  # its own node services, and the nodes it uses (GetNodeInfo)

    # ---- the task table ------------------------------------------------------------------
    def tasks(self) -> list[Task]:
        return [
            # half the period: the other half is the bus, MAVLink and, in this process, the plant
            Task("control", self.rate_hz, self._control, budget_s=0.5 * self.dt),
            Task("node_status", 1, self._node_status),
        ]

    # ---- commands (from the ground-station bridge or a mission runner) ---------------------
    def event(self, now_s: float, severity: str, text: str) -> None:
        self.events.append(Event(now_s, severity, text))

    def arm(self, now_s: float) -> str | None:
        """Arm; None on success, else the reason it was refused."""
        if self.armed:
            return None
        failing = self.health.failing()
        if failing:
            reason = "; ".join(f"{n.role} node {n.node_id}: {n.reason}" for n in failing)
            self.event(now_s, "critical", f"Arming refused: {reason}")
            return reason
        self.armed = True
        self._needs_reset = True
        self.event(now_s, "info", "Armed")
        return None

    def disarm(self, now_s: float) -> None:
        if self.armed:
            self.armed = False
            self.event(now_s, "info", "Disarmed")
        if self.gcs_failsafe:
            self.gcs_failsafe = self.failsafe_neutral = False
            if self.mode == ModeId.FAILSAFE:
                back = self._mode_before_failsafe
                self._pending_mode = back if back is not None else ModeId.HEADING_HOLD
            self._mode_before_failsafe = None

    def set_mode(self, mode: ModeId, now_s: float) -> str | None:
        """Switch mode; None on success, else the reason it was refused.

        An accepted mode is in effect when this returns (a heading setpoint may follow at once),
        from the last tick's estimate. Before the first valid estimate it is entered at the first
        tick that has one; during a ground-station failsafe it is the mode to return to."""
        m = MODES[mode]
        if not m.user_selectable:
            return f"{mode.name} cannot be selected"
        if mode == ModeId.AUTO and (self.mission_executor is None or not self.mission_executor.mission.items):
            return "no mission loaded"
        est = self.status.est
        if self.gcs_failsafe:
            self._pending_mode = None
            self._mode_before_failsafe = mode  # taken when the failsafe clears
            return None
        if est is None or not est.valid:
            self._pending_mode = mode
            return None
        self._pending_mode = None  # this request supersedes one the firmware had queued
        return self._enter_mode(mode, est, now_s)

    @property
    def intended_mode(self) -> ModeId:
        """The mode the vehicle is in, or is heading for: during a ground-station failsafe the one
        it takes when the failsafe clears; before the first valid estimate one still to be entered."""
        if self.gcs_failsafe and self.mode == ModeId.FAILSAFE and self._mode_before_failsafe is not None:
            return self._mode_before_failsafe
        if self._pending_mode is not None:
            return self._pending_mode
        return self.mode

    def set_heading(self, heading_rad: float, direction: int = 0, max_rate_radps: float | None = None) -> str | None:
        """A ground station's heading setpoint; None if taken, else why it was refused.

        direction: 0 the shorter way, 1 clockwise, −1 counter-clockwise; max_rate_radps caps the
        turn rate for this turn (None: the controller's own limit).
        """
        if not MODES[self.mode].takes_setpoints:
            return f"mode {self.mode.name} does not take heading setpoints; switch to GUIDED"
        if not math.isfinite(heading_rad) or direction not in (-1, 0, 1) or (
                max_rate_radps is not None and not (max_rate_radps > 0 and math.isfinite(max_rate_radps))):
            return "invalid heading setpoint"
        self.setpoint_rad = wrap_pi(heading_rad)
        self.command_turn(direction, max_rate_radps, self.setpoint_rad)
        return None

    def command_turn(self, direction: int, max_rate_radps: float | None, setpoint_rad: float | None = None) -> None:
        """The next setpoint (`setpoint_rad`, if known) is to be reached turning this way (0: the
        shorter way), no faster than max_rate_radps (None: the controller's limit). The status
        says the direction for as long as that setpoint stands (Status.setpoint_direction)."""
        self.controller.command_turn(direction, max_rate_radps)
        self._turn = (math.nan if setpoint_rad is None else setpoint_rad, direction)

    def set_speed(self, speed_mps: float, now_s: float) -> str | None:
        """Cruise speed (DO_CHANGE_SPEED); None if taken, else why it was refused."""
        p = self.params.definition("SPD_CRUISE")
        if not (math.isfinite(speed_mps) and p.min <= speed_mps <= p.max):
            return f"speed {speed_mps:g} m/s is out of range; expected [{p.min:g}, {p.max:g}] m/s"
        self.speed_mps = speed_mps
        self._cruise_raw = self._esc_raw()
        self.event(now_s, "info", f"Speed {speed_mps:.2f} m/s")
        return None

    def set_yaw_rate(self, rate_radps: float, now_s: float) -> str | None:
        """Turn at this rate (GUIDED): the setpoint moves with it until MAN_TIMEOUT passes without
        a new one. None if taken, else why it was refused."""
        if not MODES[self.mode].takes_setpoints:
            return f"mode {self.mode.name} does not take heading setpoints; switch to GUIDED"
        limit = math.radians(self.params["HSM_REF_RATE"])
        if not math.isfinite(rate_radps) or abs(rate_radps) > 4 * limit:
            return f"yaw rate {rate_radps!r} rad/s: expected at most ±{4 * limit:.3f} rad/s"
        if self.setpoint_rad is None and self.status.est is not None:
            self.setpoint_rad = self.status.est.psi
        self._yaw_rate = (rate_radps, now_s)
        return None

    def yaw_rate(self, now_s: float) -> float:
        rate, t = self._yaw_rate
        return rate if now_s - t <= self.params["MAN_TIMEOUT"] + 1e-9 else 0.0

    def manual_input(self, yaw: float, now_s: float) -> None:
        """The pilot's yaw stick in [−1, 1] (MANUAL_CONTROL r / 1000), positive turns clockwise."""
        if math.isfinite(yaw):
            self._manual = (max(-1.0, min(1.0, yaw)), now_s)

    def clear_manual_input(self) -> None:
        """Forget the pilot's last yaw stick (it was meant for a mode that has ended)."""
        self._manual = (0.0, -1e9)

    def manual_yaw(self, now_s: float) -> float:
        yaw, t = self._manual
        return yaw if now_s - t <= self.params["MAN_TIMEOUT"] + 1e-9 else 0.0

    def gcs_heartbeat(self, now_s: float) -> None:
        """A ground station is alive (any system ID: QGC 255, MAVSDK 245, scripts)."""
        self.gcs_last_heartbeat_s = now_s

    @property
    def system_state(self) -> str:
        """standby, active or critical (MAV_STATE_*)."""
        if self.gcs_failsafe or (self.armed and not self.health.all_ok):
            return "critical"
        return "active" if self.armed else "standby"

    def load_mission(self, mission: Mission, now_s: float) -> None:
        """Replace the mission as a whole (an upload that completed). In AUTO the new one starts
        from its first item; an empty mission clears, and AUTO falls back to HEADING_HOLD."""
        old = self.mission_executor
        self.mission = mission if mission.items else None
        self.mission_executor = MissionExecutor(mission, self.frame) if mission.items else None
        if old is not None and self.mode == ModeId.AUTO:
            if self.mission_executor is None:
                self._pending_mode = ModeId.HEADING_HOLD
            else:
                self.mission_executor.resume(now_s)
        self.event(now_s, "info", f"Mission: {len(mission.items)} items" if mission.items else "Mission cleared")

    def set_mission_current(self, index: int, now_s: float) -> str | None:
        ex = self.mission_executor
        if ex is None:
            return "no mission loaded"
        n = len(ex.mission.items)
        if not 0 <= index < n:
            return f"item {item_number(index)} (seq {index}) does not exist; the mission has {n} item{'s' * (n != 1)}"
        ex.set_current(index)
        self.event(now_s, "info", f"Mission current item {item_number(index)}")
        return None

    # ---- the control task ----------------------------------------------------------------
    def _dispatch(self, rx: Received, now_s: float) -> None:
        role = self.health.role_of(rx.source_node_id)
        if role is None:
            return  # foreign node: ignored
        msg = rx.message
        if isinstance(msg, NodeStatus):
            self.health.on_node_status(role, msg, now_s)
        elif role == "nav" and isinstance(msg, GlobalNavigationSolution):
            gate = self.nav_gate
            verdict, kind = gate.check(msg, self.estimator.predicted_heading(), self.estimator.moving(MOVING_MPS), now_s)
            if verdict == "reject":
                self.health.on_refused("nav", REFUSALS[kind])
                if kind != self._nav_refusal:
                    self.event(now_s, "warning", f"Navigation: {gate.detail}")
                self._nav_refusal = kind
                return
            self._nav_refusal = None
            if verdict == "realign":
                self.estimator.realign(msg)
                self._needs_reset = True  # the reference restarts from the new heading
                self.event(now_s, "warning", f"Navigation realigned: {gate.detail}")
            else:
                self.estimator.on_nav(msg)
            self.health.on_data("nav", now_s)
        elif role == "rudder" and isinstance(msg, ActuatorStatus):
            if msg.actuator_id == RUDDER_ACTUATOR_ID and math.isfinite(msg.position):
                self.estimator.on_rudder(msg.position)
                self.health.on_data("rudder", now_s)
        elif role == "esc" and isinstance(msg, EscStatus):
            if msg.esc_index == 0:
                self.propeller_rpm = msg.rpm
                self.health.on_data("esc", now_s)

    def _apply_params(self) -> None:
        p = self.params
        if p["CTL_TYPE"] != self._ctl_type:
            self.controller = selection.build(p, self.dt, self.speed_ratio)
            self._ctl_type = p["CTL_TYPE"]
            self._needs_reset = True
        else:
            self.controller.retune(p, self.speed_ratio)
        if p["EST_TYPE"] != self._est_type:  # another estimator: it starts again from the next solution
            self.estimator = build_estimator(p, design_model_from(p, self.speed_ratio), self.dt, self.frame)
            self._est_type = p["EST_TYPE"]
            self._needs_reset = True
        else:
            self.estimator.retune(design_model_from(p, self.speed_ratio), p)
        self._tune_controller_to_estimator()
        self.health.missed_periods = int(p["FS_MISSED"])
        self.health.node_timeout_s = p["FS_NODE_TIMEOUT"]
        gate = self.nav_gate
        gate.jump_rad, gate.realign_s, gate.stale_s = math.radians(p["NAV_JUMP_DEG"]), p["NAV_REALIGN_S"], \
            int(p["FS_MISSED"]) * self.dt
        self.rudder_watch.band_rad, self.rudder_watch.time_s = math.radians(p["RUD_STUCK_DEG"]), p["RUD_STUCK_S"]
        self.consistency.nis_max, self.consistency.window_s = p["NAV_NIS_MAX"], p["NAV_NIS_WINDOW"]
        self.speed_mps = p["SPD_CRUISE"]
        self._cruise_raw = self._esc_raw()
        self.man_yaw_rate_radps = math.radians(p["MAN_YAW_RATE"])
        self._est_gain_check = True
        self._params_version = p.version

    def _gcs_watch(self, now_s: float, est: Estimate) -> None:
        """Ground-station failsafe: armed, and heartbeats stopped for FS_GCS_TIMEOUT."""
        p = self.params
        last = self.gcs_last_heartbeat_s
        silent = last is None or now_s - last > p["FS_GCS_TIMEOUT"] + 1e-9
        if not self.gcs_failsafe:
            if self.armed and silent and last is not None and p["FS_GCS_ACTION"] != 0:
                self.gcs_failsafe = True
                action = GCS_LOSS_ACTIONS[p["FS_GCS_ACTION"]]
                self.event(now_s, "critical", f"Failsafe: ground station lost for {now_s - last:.1f} s, {action}")
                if action == "disarm":
                    self.disarm(now_s)
                else:
                    self._mode_before_failsafe = self.mode
                    self.failsafe_neutral = action == "neutral"
                    self._enter_mode(ModeId.FAILSAFE, est, now_s)
        elif not silent:
            self.gcs_failsafe = False
            self.failsafe_neutral = False
            self.event(now_s, "notice", "Failsafe cleared: ground station back")
            back = self._mode_before_failsafe
            self._mode_before_failsafe = None
            if back is not None and self.mode == ModeId.FAILSAFE:
                self._enter_mode(back, est, now_s)

    SCHEDULE_STEP = 0.03  # retune when the speed has moved by 3 % of DM_SPEED, onto a grid of that step

    def _schedule(self, est: Estimate) -> None:
        """Speed scheduling: keep the design model at the measured speed (DM_SCHEDULE), on a grid
        of SCHEDULE_STEP about DM_SPEED. On the grid, a speed met before gives the same design
        model, whose filter design is cached: the measured speed itself made a new model at every
        retune, each a new entry of the design cache (3.5 kB each, up to its 128), which a soak
        saw as steady memory growth for hours, and a new Riccati solution every time."""
        p = self.params
        ratio = 1.0
        if p["DM_SCHEDULE"]:
            ratio = max(0.3, min(1.7, math.hypot(est.u, est.v) / p["DM_SPEED"]))
        if abs(ratio - self.speed_ratio) >= self.SCHEDULE_STEP or (ratio == 1.0 and self.speed_ratio != 1.0):
            step = self.SCHEDULE_STEP
            ratio = max(0.3, min(1.7, round(1.0 + round((ratio - 1.0) / step) * step, 9)))
            self.speed_ratio = ratio
            self.controller.retune(p, ratio)
            self.estimator.retune(design_model_from(p, ratio), p)
            self._tune_controller_to_estimator()

    def _control(self, now_s: float) -> None:
        monitor, dispatch = self.node_monitor, self._dispatch
        for rx in self.port.receive():
            # the monitor takes service transfers and watches NodeStatus (NodeMonitor.take); the data
            # messages, most of what comes in, skip a call that would do nothing with them
            if type(rx) is not ServiceReceived and type(rx.message) is not NodeStatus:
                dispatch(rx, now_s)
            elif not monitor.take(rx, now_s):
                dispatch(rx, now_s)
        monitor = self.node_monitor  # a new one if a RestartNode request has just restarted the firmware
        if now_s >= monitor.retry_due_s - 1e-9:  # as NodeMonitor.update tests first, without the call
            monitor.update(now_s)
        if self.params.version != self._params_version:
            self._apply_params()
        if self._est_gain_check:
            self._note_est_gain(now_s)
        self._watch_rudder(now_s)
        for role, ok, reason in self.health.update(now_s):
            node = f"{role} node {self.ids[role]}"
            if ok:
                self.event(now_s, "notice", f"{node} OK")
            else:
                self.event(now_s, "critical" if self.armed else "warning", f"{node} lost: {reason}")
        est = self.estimator.step(now_s)
        self._watch_consistency()
        if self.estimator.reset_reason:
            self.event(now_s, "warning", f"Navigation filter reset: {self.estimator.reset_reason}")
            self.estimator.reset_reason = None
            self._needs_reset = True
        if est.valid:
            self._schedule(est)

        if self.autostart and est.valid and self.health.all_ok:
            self.autostart = False
            if self.arm(now_s) is None and self.set_mode(ModeId.AUTO, now_s) is not None:
                self.event(now_s, "warning", "Mission start refused: no mission loaded")
        if self._pending_mode is not None and est.valid:
            if self.gcs_failsafe:
                self._mode_before_failsafe = self._pending_mode  # taken when the failsafe clears
            else:
                self._enter_mode(self._pending_mode, est, now_s)
            self._pending_mode = None
        if est.valid:
            self._gcs_watch(now_s, est)

        node_failsafe = self.armed and not self.health.all_ok
        rudder, out = 0.0, self._last_output
        if not self.armed or not est.valid:
            self._needs_reset = True
        elif node_failsafe:
            # hold: the last command, within the travel as it is now (RUD_LIMIT_DEG may have dropped)
            rudder = self.controller.clamp_rudder(self._last_output.rudder_rad) if self.params["FS_NODE_ACTION"] == 1 else 0.0
            self._needs_reset = True
        else:
            demand: Demand = MODES[self.mode].run(self, est, now_s)
            if demand.setpoint_rad is not None:
                if self._needs_reset:
                    self.controller.reset(est, demand.setpoint_rad)
                    self._needs_reset = False
                out = self.controller.update(est, demand.setpoint_rad)
                rudder = out.rudder_rad
            else:
                rudder = self.controller.clamp_rudder(demand.rudder_rad or 0.0)
                self._needs_reset = True
        if not node_failsafe:
            self._last_output = ControlOutput(rudder, out.s, out.s_c, out.heading_ref_rad)
        self._actuate(rudder)

        st = self.status
        st.t, st.mode, st.armed, st.setpoint_rad = now_s, self.mode, self.armed, self.setpoint_rad
        st.heading_ref_rad, st.est = out.heading_ref_rad, est
        st.rudder_cmd_rad, st.s, st.s_c = rudder, out.s, out.s_c
        st.node_failsafe = node_failsafe
        st.ticks += 1
        st.mission_index = self.mission_executor.index if self.mission_executor else 0
        turn_sp, direction = self._turn
        st.setpoint_direction = direction if self.setpoint_rad == turn_sp else 0

    def _watch_consistency(self) -> None:
        """The filter stopped being consistent with a sensor (ConsistencyWatch): it starts again from
        the next solution, and the reset says which sensor and by how much (`reset_reason`)."""
        innovations = getattr(self.estimator, "innovations", None)
        if innovations is None:
            return
        if self.estimator.reset_reason:  # it reset itself this tick: its averages start again
            self.consistency.restart()
            return
        worst = self.consistency.update(innovations)
        if worst is not None:
            sensor, nis = worst
            c = self.consistency
            self.estimator.reset(f"its {sensor} innovations averaged {nis:.1f} times their predicted variance "
                                 f"over {c.window_s:g} s (NAV_NIS_MAX {c.nis_max:g})")
            c.restart()

    def _tune_controller_to_estimator(self) -> None:
        self.controller.set_estimate_covariance(getattr(self.estimator, "P_post", None))

    def _note_est_gain(self, now_s: float) -> None:
        """EST_GAIN (0.1's estimator) set while the navigation filter runs: say once that it does
        nothing, so that an old parameter file loads and the operator learns why nothing changed."""
        p = self.params
        self._est_gain_check = False
        if not self._est_gain_noted and p["EST_GAIN"] != 1.0 and EST_TYPES[int(p["EST_TYPE"])] == "kalman":
            self.event(now_s, "notice", f"EST_GAIN {p['EST_GAIN']:g} has no effect with EST_TYPE kalman "
                                        "(the navigation filter); EST_TYPE blend selects 0.1's fixed blend")
            self._est_gain_noted = True

    def _watch_rudder(self, now_s: float) -> None:
        if self.health.nodes["rudder"].last_data_s is None:
            return
        measured = self.estimator.rudder_rad
        change = self.rudder_watch.update(self._rudder_sent, measured, now_s)
        if change is True:
            self.health.set_fault(
                "rudder", f"stuck at {math.degrees(measured):+.1f}° (command {math.degrees(self._rudder_sent):+.1f}°)")
        elif change is False:
            self.health.set_fault("rudder", None)

    def _enter_mode(self, mode: ModeId, est: Estimate, now_s: float) -> str | None:
        """Enter `mode` now; None if it took over, else the reason it refused (also logged)."""
        refusal = MODES[mode].enter(self, est)
        if refusal:
            self.event(now_s, "warning", f"Mode {mode.name} refused: {refusal}")
            return refusal
        if mode != self.mode:
            MODES[self.mode].leave(self, now_s)
            self.event(now_s, "info", f"Mode {mode.name}")
        self.mode = mode
        self._needs_reset = True
        return None

    def _esc_raw(self) -> int:
        """The RawCommand value for the cruise speed: n = U / PROP_ADV_M, scaled to ±8191."""
        n = self.speed_mps / self.params["PROP_ADV_M"]
        raw = int(round(n / self.params["ESC_MAX_RADS"] * ESC_RAW_MAX))
        return max(-ESC_RAW_MAX, min(ESC_RAW_MAX, raw))

    def _actuate(self, rudder_rad: float) -> None:
        unitless = rudder_rad / self._rudder_scale_rad
        unitless = 1.0 if unitless > 1.0 else -1.0 if unitless < -1.0 else unitless
        raw = self._cruise_raw if self.armed else 0
        # the rudder command last: a plant that waits for it then has the propeller's too
        self.port.send(RawCommand((raw,)))
        self.port.send(ArrayCommand((Command(RUDDER_ACTUATOR_ID, COMMAND_TYPE_UNITLESS, unitless),)))
        self._rudder_sent = unitless * self._rudder_scale_rad
        self.status.prop_cmd_radps = raw / ESC_RAW_MAX * self.params["ESC_MAX_RADS"]

    def _node_status(self, now_s: float) -> None:
        self.port.send(self.node_monitor.node_status(now_s))  # INITIALIZATION until it has an estimate
