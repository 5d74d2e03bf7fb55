"""The vehicle split over two processes that share a CAN bus: `auvemu plant` and `auvemu autopilot`.

`auvemu plant` runs the plant with its servo, ESC and navigation nodes on one bus connection;
`auvemu autopilot` runs the firmware on another. They find each other only through DroneCAN
frames, so either side can be replaced by real hardware on `socketcan` or `slcan`.

Two ways to keep time:

* paced (`--speedup X`, default 1): each process runs its own wall-clock-paced loop, as real
  firmware and a real HIL rig do; frames arrive when they arrive.
* `--lockstep`: the plant is the time master. Each tick it publishes the sensors (the navigation
  solution last) and waits for the autopilot's rudder command of that tick before it integrates;
  the autopilot runs one tick per navigation solution, taking its time from the solution's
  timestamp. Both then compute exactly what one in-process simulation computes. The first wait,
  while the other process starts, is `--wait` seconds; later ones `bus.wait_s`.

Start the autopilot first when the bus drops frames sent before a peer joins (python-can-remote
does); in lockstep the plant then waits for it.
"""

from __future__ import annotations

import math

from autopilot.firmware import Firmware
from autopilot.geo import LocalFrame
from autopilot.messages import MODE_INITIALIZATION, ArrayCommand, GlobalNavigationSolution, NodeStatus
from autopilot.params import Params
from autopilot.scheduler import Clock, LockstepClock, Scheduler, Task
from bridge.bus.canbus import BusSpec, BusSpecError, FrameLog, open_bus
from bridge.files.config import SimConfig, check_reach
from bridge.dronecan.port import AUTOPILOT_PRIORITY, LINE_RATE_FRAMES_PER_S, CanPort
from bridge.harness.metrics import leg_json, leg_metrics, rudder_before
from bridge.files.runlog import LOG_COLUMNS
from bridge.harness.sim import (BOARD_NODE_PARAMS, BOARD_RX, BOARD_SERVICES, FIRMWARE_RX, FIRMWARE_SERVICES,
                                PlantBoard, Recorder, design_check)

# the run log's last columns, the firmware's estimate and its filter's innovations: the plant
# process has neither
_FIRMWARE_ONLY = (math.nan,) * (len(LOG_COLUMNS) - LOG_COLUMNS.index("est_heading_deg"))
STARTUP_WAIT_S = 30.0


def _port(spec: BusSpec, node_id, accept, rate_hz: int, services, local_ids, priorities=None) -> CanPort:
    if spec.in_memory:
        raise BusSpecError("the memory bus cannot join two processes; use --can virtual:NAME only within one "
                           "process, remote:ws://HOST:PORT/ (python-can-remote), socketcan:IFACE or slcan:PORT")
    port = CanPort(open_bus(spec), node_id, accept, channel=spec.channel, services=services, local_ids=local_ids,
                   priorities=priorities)
    port.frame_cap = max(64, int(2 * LINE_RATE_FRAMES_PER_S / rate_hz))
    return port


class _Process:
    """What both halves share: configuration, one bus port, an optional frame log, a scheduler."""

    def __init__(self, cfg: SimConfig, spec: BusSpec, node_id: int | None, accept, *, lockstep: bool,
                 can_log: str | None, startup_wait_s: float, services=frozenset(), local_ids=None,
                 priorities=None) -> None:
        check_reach(cfg)  # ConfigError, before anything opens: a waypoint thousands of km from home
        self.cfg = cfg
        self.params = Params(values=cfg.params)
        self.rate_hz = int(self.params["LOOP_RATE_HZ"])
        # the bus first: a failure leaves an old log whole
        self.port = _port(spec, node_id, accept, self.rate_hz, services, local_ids, priorities)
        try:
            self.frame_log = FrameLog(can_log) if can_log else None
        except Exception:
            self.port.close()
            raise
        self.port.set_log(self.frame_log)
        self.lockstep = lockstep
        self.startup_wait_s = startup_wait_s
        self.scheduler: Scheduler

    def close(self) -> None:
        self.port.close()
        if self.frame_log:
            self.frame_log.close()

    def _start(self) -> None:
        """Lockstep start-up handshake (each half its own)."""

    def run(self, duration_s: float) -> None:
        try:
            if self.lockstep:
                self._start()
            self.scheduler.run(until_s=duration_s)
        finally:
            self.close()

    def _common_report(self) -> dict:
        s = self.scheduler
        return {
            "mission": self.cfg.name,
            "sim_time_s": s.now_s,
            "wall_time_s": s.wall_time_s,
            "loop": {"rate_hz": self.rate_hz, "ticks": s.tick, "overruns": s.overruns},
            "bus": {**self.port.counters.as_dict(), **self.port.reassembler.counters.as_dict(),
                    "lockstep_waits_timed_out": self.port.gate_misses},
        }


class PlantProcess(_Process):
    def __init__(self, cfg: SimConfig, spec: BusSpec, *, lockstep: bool, clock: Clock | None = None,
                 can_log: str | None = None, startup_wait_s: float = STARTUP_WAIT_S) -> None:
        params = Params(values=cfg.params)
        super().__init__(cfg, spec, None, BOARD_RX, lockstep=lockstep, can_log=can_log,
                         startup_wait_s=startup_wait_s, services=BOARD_SERVICES,
                         local_ids={int(params[k]) for k in BOARD_NODE_PARAMS})
        self.board = PlantBoard(cfg, self.port, self.params, self.rate_hz,
                                LocalFrame(cfg.home_lat_deg, cfg.home_lon_deg))
        self.port.known_sources = frozenset((int(self.params["CAN_NODE_ID"]),))  # the plant listens to the autopilot
        if lockstep:
            ap_id = int(self.params["CAN_NODE_ID"])
            self.port.gate = lambda rx: rx.source_node_id == ap_id and type(rx.message) is ArrayCommand
        self.recorder = Recorder()
        self._events = list(cfg.events)
        self.start_tick: int | None = None  # first tick with the propeller commanded: the mission start
        before, after = self.board.tasks()
        actuators, physics = after
        # the log sees the state at t_k and the command the servo took in this tick
        tasks = [Task("events", self.rate_hz, self._run_events), *before, actuators,
                 Task("log", self.rate_hz, self._log), physics]
        self.scheduler = Scheduler(self.rate_hz, tasks, clock or LockstepClock())

    def _run_events(self, now_s: float) -> None:
        self.port.now_s = now_s
        # the first lockstep wait covers the autopilot starting up
        self.port.gate_wait_s = self.startup_wait_s if self.scheduler.tick == 0 else self.cfg.bus_wait_s
        while self._events and self._events[0].at_s <= now_s + 1e-9:
            ev = self._events.pop(0)
            self.board.apply_event(ev.kind, ev.value)

    def _log(self, now_s: float) -> None:
        b = self.board
        armed = b.esc.command_radps != 0.0
        if armed and self.start_tick is None:
            self.start_tick = self.scheduler.tick
        s = b.state
        nan = math.nan
        self.recorder.append((
            now_s, math.degrees(s.psi), nan, nan, s.v, math.degrees(s.r), s.u, math.degrees(b.servo.command_rad),
            math.degrees(s.rudder), nan, nan, s.north_m, s.east_m, s.prop, -1, int(armed), -1,
            *_FIRMWARE_ONLY,
        ))

    def _start(self) -> None:
        """Hear the autopilot's NodeStatus before publishing tick 0, so that the first navigation
        solution is not sent to a bus the autopilot has not joined yet."""
        ap_id = int(self.params["CAN_NODE_ID"])
        heard = self.port.prime(lambda rx: rx.source_node_id == ap_id and type(rx.message) is NodeStatus,
                                self.startup_wait_s)
        if heard is None:
            raise TimeoutError(f"no NodeStatus from the autopilot (node {ap_id}) within {self.startup_wait_s:g} s")

    def legs(self) -> list[dict]:
        """Heading-leg metrics from the plant's truth, the legs timed from the mission start."""
        if self.start_tick is None or not self.recorder.rows:
            return []
        cols = self.recorder.columns()
        out = []
        start = self.start_tick
        for leg in self.cfg.mission.items:
            n = int(round(leg.hold_s * self.rate_hz))
            idx = slice(start, min(start + n, len(cols["t_s"])))
            if idx.start >= idx.stop:
                break
            before = rudder_before(cols, start)
            out.append(leg_metrics(cols["t_s"][idx], cols["heading_deg"][idx], math.degrees(leg.heading_rad),
                                   cols["rudder_cmd_deg"][idx], self.rate_hz, before, servo_deg=cols["rudder_deg"][idx],
                                   servo_before_deg=cols["rudder_deg"][start - 1] if start > 0 else None))
            start += n
        return out

    def report(self) -> dict:
        return {**self._common_report(), "plant": self.cfg.plant_name, "legs": [leg_json(m) for m in self.legs()]}


class AutopilotProcess(_Process):
    def __init__(self, cfg: SimConfig, spec: BusSpec, *, lockstep: bool, clock: Clock | None = None,
                 can_log: str | None = None, startup_wait_s: float = STARTUP_WAIT_S) -> None:
        params = Params(values=cfg.params)
        super().__init__(cfg, spec, int(params["CAN_NODE_ID"]), FIRMWARE_RX, lockstep=lockstep, can_log=can_log,
                         startup_wait_s=startup_wait_s, services=FIRMWARE_SERVICES, priorities=AUTOPILOT_PRIORITY)
        self.firmware = Firmware(self.params, self.port, LocalFrame(cfg.home_lat_deg, cfg.home_lon_deg),
                                 mission=cfg.mission if cfg.mission.items else None)
        self.firmware.node_monitor.expect(cfg.node_names)
        self.params.check = design_check(self.rate_hz)
        self.port.known_sources = frozenset(int(self.params[k]) for k in ("CAN_SERVO_ID", "CAN_ESC_ID", "CAN_NAV_ID"))
        self.firmware.autostart = bool(cfg.mission.items)
        nav_id = int(self.params["CAN_NAV_ID"])
        self._is_nav = lambda rx: rx.source_node_id == nav_id and type(rx.message) is GlobalNavigationSolution
        if lockstep:
            self.port.gate = self._is_nav
            self.port.gate_wait_s = cfg.bus_wait_s
        tasks = [Task("bus_clock", self.rate_hz, self._bus_clock), *self.firmware.tasks()]
        self.scheduler = Scheduler(self.rate_hz, tasks, clock or LockstepClock())

    def _bus_clock(self, now_s: float) -> None:
        self.port.now_s = now_s

    def _start(self) -> None:
        """Announce ourselves (NodeStatus, initialising) about once a second until the plant's
        first navigation solution arrives, then take its time as ours."""
        for _ in range(max(1, int(math.ceil(self.startup_wait_s)))):
            self.port.send(NodeStatus(uptime_sec=0, mode=MODE_INITIALIZATION))
            first = self.port.prime(self._is_nav, 1.0)
            if first is not None:
                self.scheduler.tick = int(round(first.message.timestamp * 1e-6 * self.rate_hz))
                return
        raise TimeoutError(f"no navigation solution from node {int(self.params['CAN_NAV_ID'])} "
                           f"within {self.startup_wait_s:g} s")

    def report(self) -> dict:
        st = self.firmware.status
        return {
            **self._common_report(),
            "mode": st.mode.name,
            "armed": st.armed,
            "heading_deg": None if st.est is None else math.degrees(st.est.psi),
            "events": [f"{e.t:.2f} s {e.text}" for e in self.firmware.events],
        }


__all__ = ["AutopilotProcess", "PlantProcess", "LOG_COLUMNS"]
