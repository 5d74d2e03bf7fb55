"""The emulator as a Python object: start it, step it in simulated time, talk MAVLink to it.

    from bridge.api import Emulator

    with Emulator(mavlink=["tcpin:127.0.0.1:0"]) as emu:    # port 0: any free port
        print(emu.mavlink_address)                           # e.g. "tcp:127.0.0.1:40123"
        emu.step(5.0)                                        # five simulated seconds, lockstep
        ...                                                  # a pymavlink client connects and talks
        emu.step_until(lambda: emu.firmware.armed, timeout_s=10)

`Emulator` is what `auvemu run` runs, and what the project's own tests use; `bridge.testing`
wraps it in pytest fixtures. In lockstep (the default) nothing moves between calls to `step`;
`run()` keeps going until `stop()` or the duration, paced by the wall clock when `speedup` is
given. Parameters a ground station sets persist in `params_file`; `log_dir` receives the
full-rate CSV, the CAN frame log and a .tlog of all MAVLink traffic.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable, Mapping

from autopilot.scheduler import LockstepClock, Task, WallClock
from bridge import config
from bridge.canbus import BusSpec
from bridge.mavlink.vehicle import MavlinkVehicle
from bridge.paramfile import ParamStore
from bridge.report import CsvSink
from bridge.sim import Simulation

DEFAULT_ENDPOINTS = ("tcpin:127.0.0.1:5760", "udpout:127.0.0.1:14550")


class Emulator:
    def __init__(
        self,
        config_file: str | Path | None = None,
        mission: str | Path | None = None,
        overrides: Mapping[str, Any] | None = None,
        *,
        mavlink: list[str] | tuple[str, ...] = DEFAULT_ENDPOINTS,
        speedup: float | None = None,
        params_file: str | Path | None = None,
        log_dir: str | Path | None = None,
        bus: BusSpec | None = None,
        signing_passphrase: str | None = None,
        start_mission: bool = False,
        keep_log: bool = False,
        can_log: str | Path | None = None,
        mission_file: str | Path | None = None,
    ) -> None:
        from dataclasses import replace

        from bridge.missionfile import MissionStore

        self.cfg = config.load(config=config_file, mission=mission, overrides=overrides)
        self.mission_store = MissionStore(mission_file, (self.cfg.home_lat_deg, self.cfg.home_lon_deg))
        if not self.cfg.mission.items:
            stored_mission = self.mission_store.load()  # MissionFileError: one line naming the file
            if stored_mission is not None:
                self.cfg = replace(self.cfg, mission=stored_mission)
        self.store = ParamStore(params_file)
        stored = self.store.load()  # ParamFileError: a one-line message naming the file and line
        cfg = self.cfg
        if stored:
            cfg = _with_params(cfg, stored)
        self.log_dir = Path(log_dir) if log_dir else None
        if self.log_dir:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        if can_log is None and self.log_dir and not (bus or cfg.bus).in_memory:
            can_log = self.log_dir / "can.log"
        clock = LockstepClock() if speedup is None else WallClock(speedup)
        self.sim = Simulation(cfg, clock=clock, record=True, can_log=str(can_log) if can_log else None, bus=bus)
        self.sim.recorder.keep = keep_log
        self.csv = CsvSink(self.log_dir / "run.csv") if self.log_dir else None
        self.sim.recorder.sink = self.csv
        self.sim.recorder.enabled = keep_log or self.csv is not None
        try:
            self.vehicle = MavlinkVehicle(
                self.sim.firmware, self.sim.frame, list(mavlink), boot_unix_s=self.sim.scheduler.boot_unix_s,
                tlog=self.log_dir / "mavlink.tlog" if self.log_dir else None,
                signing_passphrase=signing_passphrase, param_store=self.store, mission_store=self.mission_store,
            )
        except Exception:
            self.sim.close()
            raise
        self.vehicle.load_source = self.sim.scheduler.busy_fraction
        mav_in, mav_out = self.vehicle.tasks(self.sim.rate_hz)
        self.sim.scheduler.insert_before("control", mav_in)
        self.sim.scheduler.insert_after("log", mav_out)
        if start_mission:
            self.sim.start_mission()
        self._closed = False

    # ---- what users reach for -----------------------------------------------------------------
    @property
    def firmware(self):
        return self.sim.firmware

    @property
    def params(self):
        return self.sim.firmware.params

    @property
    def plant_state(self):
        return self.sim.board.state

    @property
    def now_s(self) -> float:
        return self.sim.scheduler.now_s

    @property
    def time_boot_ms(self) -> int:
        return int(round(self.now_s * 1000))

    @property
    def mavlink_address(self) -> str:
        """A pymavlink connection string a client can use for the first endpoint."""
        return self.vehicle.links[0].address

    def addresses(self) -> list[str]:
        return [link.address for link in self.vehicle.links]

    def step(self, seconds: float) -> None:
        """Advance by `seconds` of simulated time (whole ticks, at least one)."""
        if not (seconds > 0 and math.isfinite(seconds)):
            raise ValueError(f"step: {seconds!r} s is not a positive duration")
        self.sim.scheduler.run(ticks=max(1, int(round(seconds * self.sim.rate_hz))))

    def step_until(self, condition: Callable[[], bool], timeout_s: float, poll: Callable[[], None] | None = None
                   ) -> bool:
        """Step one tick at a time until `condition()` holds or `timeout_s` simulated seconds pass.
        `poll` runs after every tick (e.g. a client draining its socket)."""
        end = self.now_s + timeout_s
        while self.now_s < end - 1e-9:
            self.sim.scheduler.step()
            if poll is not None:
                poll()
            if condition():
                return True
        return False

    def add_task(self, task: Task) -> None:
        self.sim.scheduler.add(task)

    def run(self, duration_s: float | None = None) -> None:
        """Run until stop(), or for `duration_s` simulated seconds."""
        if duration_s is None:
            self.sim.scheduler.run()
        else:
            self.sim.scheduler.run(until_s=self.now_s + duration_s)

    def stop(self) -> None:
        """Ask a running `run()` to return after the current tick (safe from a signal handler)."""
        self.sim.scheduler.request_stop()

    def close(self) -> None:
        """Stop the links, flush the logs and save the parameters."""
        if self._closed:
            return
        self._closed = True
        self.vehicle.close()
        self.sim.close()
        if self.csv:
            self.csv.close()
        if self.store.values:
            self.store.save()

    def __enter__(self) -> "Emulator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _with_params(cfg: config.SimConfig, values: Mapping[str, float | int]) -> config.SimConfig:
    from dataclasses import replace

    return replace(cfg, params={**cfg.params, **values})
