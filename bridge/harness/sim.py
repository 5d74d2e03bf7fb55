"""One emulated vehicle: plant, plant-side bus nodes, the bus, and the firmware, on one scheduler.

Within a tick at simulated time t_k the tasks run in this order:

    events      timed environment and fault events of the mission
    sensors     the navigation sensor and the servo publish the state at t_k (the ESC at ≥ 10 Hz,
                NodeStatus at 1 Hz)
    control     the firmware reads the bus, estimates, steers, and sends its commands
    node_status the firmware's own NodeStatus (1 Hz)
    log         the state at t_k and what the firmware decided
    actuators   the servo and the ESC take the commands sent in this tick
    physics     the plant integrates from t_k to t_k+1 with them held (zero-order hold)

so on the in-memory bus (and on python-can's virtual bus) a command acts in the tick it is
computed: the bus adds no delay beyond the loop's own sample-and-hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

from autopilot.firmware import Firmware
from autopilot.geo import LocalFrame, turn_angle
from autopilot.messages import (
    MODE_OPERATIONAL,
    ActuatorStatus,
    ArrayCommand,
    EscStatus,
    GlobalNavigationSolution,
    NodeStatus,
    RawCommand,
    ServiceReceived,
)
from autopilot.mission import item_number
from autopilot.modes import ModeId
from autopilot.params import Params
from autopilot.scheduler import Clock, LockstepClock, Scheduler, Task
from bridge.files.config import HEALTH_NAMES, SimConfig, check_events, check_reach
from bridge.bus.canbus import BusSpec, BusSpecError, FrameLog, open_bus, private_channel
from bridge.dronecan.port import AUTOPILOT_PRIORITY, LINE_RATE_FRAMES_PER_S, CanPort
from bridge.bus.memory import MemoryBus
from bridge.bus.nodes import EscNode, NavNode, Normals, ServoNode
from bridge.bus.services import board_services
from bridge.files.runlog import LOG_COLUMNS
from plant.environment import Environment
from plant.vehicle import PlantInputs, PlantState, diverged, initial_state, step

FIRMWARE_RX = {ActuatorStatus, EscStatus, GlobalNavigationSolution, NodeStatus}
BOARD_RX = {ArrayCommand, RawCommand, NodeStatus}
# the services each side takes (bridge/dronecan/dsdl_services.py): the autopilot answers GetNodeInfo
# and RestartNode and asks for GetNodeInfo; the board's nodes answer those and param GetSet/ExecuteOpcode
FIRMWARE_SERVICES = frozenset({1, 5})
BOARD_SERVICES = frozenset({1, 5, 10, 11})
BOARD_NODE_PARAMS = ("CAN_SERVO_ID", "CAN_ESC_ID", "CAN_NAV_ID")

@dataclass
class Recorder:
    """Full-rate log of the run, one row per tick (see LOG_COLUMNS): kept in memory for reports,
    and/or streamed to a CSV sink for long runs."""

    rows: list[tuple] = field(default_factory=list)
    enabled: bool = True
    keep: bool = True
    sink: object = None  # a CsvSink

    def append(self, row: tuple) -> None:
        if self.keep:
            self.rows.append(row)
        if self.sink is not None:
            self.sink.write(row)

    def columns(self):
        import numpy as np

        arr = np.array(self.rows, dtype=float) if self.rows else np.zeros((0, len(LOG_COLUMNS)))
        return {name: arr[:, i] for i, name in enumerate(LOG_COLUMNS)}


def diverged_state(div: dict, why: str = "") -> str:
    """A PlantBoard.diverged record's state in words: "sway_mps -20.21 (beyond ±20`why`)", its value
    "not finite" when it was not, no bound for a state that only has to be finite."""
    value = "not finite" if div["value"] is None else f"{div['value']:.4g}"
    return f"{div['state']} {value}" + ("" if div["limit"] is None else f" (beyond ±{div['limit']:g}{why})")


class PlantBoard:
    """The plant and its servo, ESC and navigation nodes, sharing one bus connection."""

    def __init__(self, cfg: SimConfig, port, params: Params, rate_hz: int, frame: LocalFrame) -> None:
        self.cfg = cfg
        self.port = port
        self.rate_hz = rate_hz
        self.dt = 1.0 / rate_hz
        ap = int(params["CAN_NODE_ID"])
        self.servo = ServoNode(int(params["CAN_SERVO_ID"]), limit_rad=cfg.plant.rudder.limit_rad, autopilot_node_id=ap)
        self.esc = EscNode(int(params["CAN_ESC_ID"]), max_speed_radps=cfg.plant.propeller.max_speed_radps,
                           autopilot_node_id=ap)
        self.nav = NavNode(int(params["CAN_NAV_ID"]), frame=frame, noise=cfg.nav_noise,
                           rng=Normals(cfg.seed))
        self.plant = cfg.plant  # the physics in effect: the servo's and ESC's settings (param GetSet) change it
        ini = cfg.initial
        self.state: PlantState = initial_state(
            cfg.plant, ini.heading_rad, ini.north_m, ini.east_m, ini.sway_mps, ini.yaw_rate_radps, ini.rudder_rad,
            ini.surge_mps,
        )
        self.env: Environment = cfg.environment
        self.rudder_stuck_rad: float | None = None
        self.esc.command_radps = self.state.prop
        self.servo.command_rad = self.state.rudder
        if cfg.esc_status_rate_hz is None:
            self.esc_divisor = max(1, rate_hz // 10)  # the fastest rate ≥ 10 Hz that divides the loop
        else:
            self.esc_divisor = int(round(rate_hz / cfg.esc_status_rate_hz))
        self.services = board_services(self)  # GetNodeInfo, RestartNode, param GetSet/ExecuteOpcode
        # the first state beyond what the vehicle can do (plant.vehicle.diverged), when it came: the
        # plant stops there; on_diverged, if set, hears it once (a mission run stops)
        self.diverged: dict | None = None
        self.on_diverged = None

    def carry_over(self, old: "PlantBoard") -> None:
        """Take the physical vehicle over from `old` (an autopilot reboot: the vehicle, the water and
        the nodes' faults stay as they were; the actuators hold where they are until commanded)."""
        self.state, self.env, self.rudder_stuck_rad = old.state, old.env, old.rudder_stuck_rad
        self.diverged = old.diverged
        self.servo.command_rad, self.esc.command_radps = old.servo.command_rad, old.esc.command_radps
        for new, was in ((self.servo, old.servo), (self.esc, old.esc), (self.nav, old.nav)):
            for fault in ("silent", "data_silent", "status_silent", "health"):
                setattr(new, fault, getattr(was, fault))
        for fault in ("frozen", "heading_offset_deg", "nan"):
            setattr(self.nav, fault, getattr(old.nav, fault))

    def tasks(self) -> tuple[list[Task], list[Task]]:
        """(before the firmware, after the firmware)"""
        r = self.rate_hz
        # the navigation solution goes last: a peer that waits for it has then had the rest
        before = [
            Task("node_statuses", 1, self._node_statuses),
            Task("esc_status", r / self.esc_divisor, self._esc_status),
            Task("sensors", r, self._sensors),
        ]
        after = [Task("actuators", r, self._actuators), Task("physics", r, self._physics)]
        return before, after

    def _send(self, node, message) -> None:
        if not node.silent:
            self.port.send(message, node.node_id)

    def _sensors(self, now_s: float) -> None:
        now_us = int(round(now_s * 1e6))
        if not self.servo.data_silent:
            self._send(self.servo, self.servo.status(self.state))
            self.servo.mode = MODE_OPERATIONAL  # ready: it has measured and published its position
        if not self.nav.data_silent:
            self._send(self.nav, self.nav.solution(self.state, self.env, now_us))
            self.nav.mode = MODE_OPERATIONAL  # ready: it has published a solution

    def _esc_status(self, now_s: float) -> None:
        if not self.esc.data_silent:
            self._send(self.esc, self.esc.status(self.state))
            self.esc.mode = MODE_OPERATIONAL  # ready: it has published its speed

    def _node_statuses(self, now_s: float) -> None:
        for node in (self.servo, self.esc, self.nav):
            if not node.status_silent:
                self._send(node, node.node_status(now_s))

    def _actuators(self, now_s: float) -> None:
        for rx in self.port.receive():
            m = rx.message
            if type(rx) is ServiceReceived:
                self.services.handle(rx, now_s)
            elif isinstance(m, ArrayCommand) and not self.servo.silent:
                self.servo.on_array_command(m, rx.source_node_id)
            elif isinstance(m, RawCommand) and not self.esc.silent:
                self.esc.on_raw_command(m, rx.source_node_id)

    def _physics(self, now_s: float) -> None:
        if self.diverged is not None:
            return  # held at the first implausible state: integrated on it would overflow the sensors
        inputs = PlantInputs(self.servo.command_rad, self.esc.command_radps, self.rudder_stuck_rad)
        n = self.cfg.substeps
        h = self.dt / n
        s = self.state
        for _ in range(n):
            s = step(s, inputs, self.plant, self.env, h)
        self.state = s
        why = diverged(s)
        if why is not None:
            name, value, bound = why
            self.diverged = {"t_s": now_s + self.dt, "state": name,
                             "value": value if math.isfinite(value) else None, "limit": bound if math.isfinite(bound) else None}
            if self.on_diverged is not None:
                self.on_diverged()

    def apply_event(self, kind: str, value) -> None:
        if kind == "current":
            self.env = Environment(value["speed_mps"], math.radians(value["direction_deg"]), self.env.yaw_moment_Nm)
        elif kind == "yaw_moment_Nm":
            self.env = Environment(self.env.current_speed_mps, self.env.current_direction_rad, value)
        elif kind == "rudder_stuck_deg":
            self.rudder_stuck_rad = None if value is None else math.radians(value)
        elif kind == "node":
            node = {"servo": self.servo, "esc": self.esc, "nav": self.nav}[value["name"]]
            if value["silent"] is not None:
                node.silent = value["silent"]
            if value["data_silent"] is not None:
                node.data_silent = value["data_silent"]
            if value["status_silent"] is not None:
                node.status_silent = value["status_silent"]
            if value["health"] is not None:
                node.health = HEALTH_NAMES.index(value["health"])
            if node is self.nav:
                if value["frozen"] is not None:
                    self.nav.frozen = value["frozen"]
                if value["heading_offset_deg"] is not None:
                    self.nav.heading_offset_deg = value["heading_offset_deg"]
                if value["nan"] is not None:
                    self.nav.nan = value["nan"]
        else:  # the schema admits no other kind
            raise ValueError(f"unknown event kind {kind!r}")


# A progress hook: called with the simulated time now and the time the run ends at (None: when
# it is stopped), every PROGRESS_EVERY_S simulated seconds and at the end. The tools connect it to a
# progress bar (bridge/tools/progress.py); the harness knows nothing of terminals.
Progress = Callable[[float, "float | None"], None]
PROGRESS_EVERY_S = 1.0


def run_scheduler(scheduler: Scheduler, until_s: float | None = None, progress: Progress | None = None) -> None:
    """`scheduler.run(until_s=...)`, telling `progress` how far it has got. The run is the same
    tick for tick with or without it: it runs in slices of whole ticks, and a stop requested
    during one (the mission's end, a signal, even one that arrives inside `progress`) ends it."""
    if progress is None:
        scheduler.run(until_s=until_s)
        return
    end_tick = None if until_s is None else int(math.ceil(until_s * scheduler.base_rate_hz - 1e-9))
    step = max(1, int(round(PROGRESS_EVERY_S * scheduler.base_rate_hz)))
    while True:
        n = step if end_tick is None else min(step, end_tick - scheduler.tick)
        if n <= 0:
            break
        before = scheduler.tick
        scheduler.run(ticks=n)
        progress(scheduler.now_s, until_s)
        if scheduler.tick - before < n or scheduler.stop_requested:
            break


class Simulation:
    """Everything needed to run one vehicle in-process, on the bus the configuration names.

    `layers` is ("core",) on the in-memory bus and ("core", "bus") on a CAN bus, where every
    message is serialised to DroneCAN frames and back. Use as a context manager, or call close(),
    to shut the buses down and flush a frame log.
    """

    def __init__(
        self, cfg: SimConfig, *, clock: Clock | None = None, record: bool = True, can_log: str | None = None,
        bus: BusSpec | None = None, boot_s: float = 0.0,
    ) -> None:
        """`boot_s`: the firmware starts that long after the plant (a reboot: the vehicle is in the
        water meanwhile); its tasks do nothing until then, and its uptime counts from then."""
        check_reach(cfg)  # ConfigError: a waypoint thousands of km from home
        self.cfg = cfg
        self.params = Params(values=cfg.params)
        self.rate_hz = int(self.params["LOOP_RATE_HZ"])
        self.frame = LocalFrame(cfg.home_lat_deg, cfg.home_lon_deg)
        self.bus_spec = bus or cfg.bus
        if can_log and self.bus_spec.in_memory:  # refused before the log file is created
            raise BusSpecError("--can-log needs a CAN bus; the memory bus has no frames")
        self.frame_log = None
        self._ports: list = []
        ap_id = int(self.params["CAN_NODE_ID"])
        if self.bus_spec.in_memory:
            mem = MemoryBus()
            fw_port = mem.endpoint(ap_id)
            board_port = mem.endpoint(None, {int(self.params[k]) for k in BOARD_NODE_PARAMS})
            self.layers = ("core",)
            self.can_channel = None
        else:
            self.bus_spec.check_in_process()
            if self.bus_spec.interface == "loopback":
                self.can_channel = private_channel(self.bus_spec.channel or "auvemu", "loopback")
                ch_name = self.can_channel.name
            else:
                self.can_channel = self.bus_spec.channel or private_channel()
                ch_name = self.can_channel
            ch = self.can_channel
            # the buses first, the frame log last: a bus that cannot be opened leaves an old log whole
            buses = []
            try:
                buses.append(open_bus(self.bus_spec, ch))
                buses.append(open_bus(self.bus_spec, ch))
                self.frame_log = FrameLog(can_log) if can_log else None
            except Exception:
                for b in buses:
                    b.shutdown()
                raise
            fw_port = CanPort(buses[0], ap_id, FIRMWARE_RX, log=self.frame_log, channel=ch_name,
                              services=FIRMWARE_SERVICES, priorities=AUTOPILOT_PRIORITY)
            board_port = CanPort(buses[1], None, BOARD_RX, channel=ch_name, services=BOARD_SERVICES,
                                 local_ids={int(self.params[k]) for k in BOARD_NODE_PARAMS})
            # each side listens to its peers only: the firmware to its three nodes, the board to the autopilot
            fw_port.known_sources = frozenset(int(self.params[k]) for k in ("CAN_SERVO_ID", "CAN_ESC_ID", "CAN_NAV_ID"))
            board_port.known_sources = frozenset((ap_id,))
            self._ports = [fw_port, board_port]
            for port in self._ports:
                port.frame_cap = max(64, int(2 * LINE_RATE_FRAMES_PER_S / self.rate_hz))
            if not self.bus_spec.synchronous:
                # lockstep over an asynchronous bus: each side waits for the other's message of this tick
                nav_id = int(self.params["CAN_NAV_ID"])
                fw_port.gate = lambda rx: rx.source_node_id == nav_id and type(rx.message) is GlobalNavigationSolution
                board_port.gate = lambda rx: rx.source_node_id == ap_id and type(rx.message) is ArrayCommand
                fw_port.gate_wait_s = board_port.gate_wait_s = cfg.bus_wait_s
            self.layers = ("core", "bus")
        self._clocked = [fw_port, board_port]
        self.firmware = Firmware(self.params, fw_port, self.frame, mission=cfg.mission if cfg.mission.items else None)
        self.firmware.node_monitor.expect(cfg.node_names)
        self.params.check = design_check(self.rate_hz)  # no write may leave the firmware without a controller
        self.board = PlantBoard(cfg, board_port, self.params, self.rate_hz, self.frame)
        self.recorder = Recorder(enabled=record)
        self._directed_setpoint: tuple[float, int, float] | None = None  # (setpoint, direction, as logged)
        self._events = list(cfg.events)
        before, after = self.board.tasks()
        firmware = self.firmware.tasks()
        if boot_s > 0:
            self.firmware.boot_s = boot_s
            firmware = [Task(t.name, t.rate_hz, _from(boot_s, t.run), t.budget_s) for t in firmware]
        tasks = [Task("events", self.rate_hz, self._run_events), *before, *firmware,
                 Task("log", self.rate_hz, self._log), *after]
        self.scheduler = Scheduler(self.rate_hz, tasks, clock or LockstepClock())

    def close(self) -> None:
        for port in self._ports:
            port.close()
        self._ports = []
        if self.frame_log:
            self.frame_log.close()

    def __enter__(self) -> "Simulation":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- running ----------------------------------------------------------------------------
    def start_mission(self) -> None:
        """Arm and enter AUTO at the first tick where every node is healthy (mission start)."""
        self.firmware.autostart = True

    def inject(self, event: dict, source: str = "inject") -> None:
        """Apply one simulation event now: a mapping as in a mission's `events:` list, without
        `at_s` (e.g. {"node": {"name": "nav", "frozen": True}}); validated like the file is."""
        (ev,) = check_events([{**event, "at_s": 0.0}], source)
        self.board.apply_event(ev.kind, ev.value)

    def _run_events(self, now_s: float) -> None:
        for port in self._clocked:
            port.now_s = now_s
        while self._events and self._events[0].at_s <= now_s + 1e-9:
            ev = self._events.pop(0)
            self.board.apply_event(ev.kind, ev.value)

    def _log(self, now_s: float) -> None:
        fw = self.firmware
        if not self.recorder.enabled:
            return
        s = self.board.state
        st = fw.status
        psi = s.psi
        sp_unwrapped = self._setpoint_as_asked(psi, st.setpoint_rad, st.setpoint_direction)
        ref_unwrapped = psi + _wrap(st.heading_ref_rad - psi)
        self.recorder.append((
            now_s, math.degrees(psi), math.degrees(sp_unwrapped), math.degrees(ref_unwrapped), s.v,
            math.degrees(s.r), s.u, math.degrees(st.rudder_cmd_rad), math.degrees(s.rudder), st.s, st.s_c,
            s.north_m, s.east_m, s.prop, int(st.mode), int(st.armed),
            item_number(st.mission_index) if st.mode == ModeId.AUTO and st.armed else 0,
            *_estimate_columns(st.est), *_nis_columns(getattr(fw.estimator, "innovations", None)),
        ))

    def _setpoint_as_asked(self, psi: float, sp: float | None, direction: int) -> float:
        """The setpoint on the true heading's continuous convention, as the turn to it was asked
        for: the shorter way, the setpoint within 180° of the heading (as the log has always had
        it); a directed turn's (CONDITION_YAW clockwise to 350° from 0°: +350°, not −10°) fixed
        where the turn began, so that it neither jumps halfway round nor follows the heading."""
        if sp is None:
            return math.nan
        if direction == 0:
            return psi + _wrap(sp - psi)
        held = self._directed_setpoint
        if held is None or held[:2] != (sp, direction):
            held = self._directed_setpoint = (sp, direction, psi + turn_angle(psi, sp, direction))
        return held[2]

    def run_mission(self, progress: Progress | None = None) -> bool:
        """Run the mission in lockstep from its start to its end: its fixed length, duration_s, or
        (waypoints, legs that end when settled) until it finishes, at most max_duration_s.
        Returns whether the mission finished. `progress`: see `run_scheduler`."""
        self.start_mission()
        self.board.on_diverged = self.scheduler.request_stop  # nothing after it is the vehicle's
        duration = self.cfg.duration_s if self.cfg.duration_s is not None else self.cfg.mission_duration_s
        if duration is not None:
            run_scheduler(self.scheduler, duration, progress)
            return True  # a timed mission (or a fixed duration) has run its length
        fw = self.firmware
        end = self.cfg.max_duration_s
        stop_check = Task("mission_end", self.rate_hz, lambda t: self.scheduler.request_stop()
                          if fw.mission_executor is None or fw.mission_executor.finished else None)
        self.scheduler.add(stop_check)
        run_scheduler(self.scheduler, end, progress)
        return fw.mission_executor is None or fw.mission_executor.finished

    @property
    def now_s(self) -> float:
        return self.scheduler.now_s


def _from(start_s: float, run: Callable[[float], None]) -> Callable[[float], None]:
    """`run`, doing nothing before `start_s`."""
    def task(now_s: float) -> None:
        if now_s >= start_s - 1e-9:
            run(now_s)
    return task


def design_check(rate_hz: int):
    """Params.check for a firmware running at `rate_hz`: refuse values that leave no controller
    design or make the estimator diverge (the firmware would fail at its next tick), at this rate
    and at the rate LOOP_RATE_HZ asks for from the next start (the stored values must start)."""
    from autopilot.control.selection import design_problem

    def check(params) -> str | None:
        why = design_problem(params, 1.0 / rate_hz)
        later = int(params["LOOP_RATE_HZ"])
        if why is None and later != rate_hz:
            why = design_problem(params, 1.0 / later)
            if why:
                why = f"at LOOP_RATE_HZ {later} (from the next start): {why}"
        return why

    return check


def _estimate_columns(est) -> tuple[float, float, float]:
    """est_heading_deg, est_yaw_rate_dps, est_gyro_bias_dps: the firmware's estimate (NaN before it has one)."""
    if est is None or not est.valid:
        return math.nan, math.nan, math.nan
    return math.degrees(est.psi), math.degrees(est.r), math.degrees(est.gyro_bias)


def _nis_columns(innovations) -> tuple[float, float, float]:
    """nis_heading, nis_yaw_rate, nis_velocity: the filter's innovations at this tick (NaN where
    none: the blend estimator, a tick without a solution)."""
    if innovations is None:
        return math.nan, math.nan, math.nan
    return tuple(math.nan if x is None else x for x in innovations)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi
