"""A fleet: several emulated vehicles on one clock, for one ground station.

    from bridge.api import Fleet

    with Fleet(vehicles=3, base_port=0, ground_station=["udpin:127.0.0.1:0"]) as fleet:
        print(fleet.ground_station_address)          # one ground station there sees systems 1, 2 and 3
        print(fleet.vehicles[1].mavlink_address)     # vehicle 2's own TCP port
        fleet.step(5.0)                              # five simulated seconds for every vehicle

Each vehicle is a whole `Emulator` — its own firmware, plant, DroneCAN bus, parameter file,
mission store and logs — and nothing of one is shared with another but the clock and the
ground-station endpoint. One scheduler (the fleet's) owns time: in lockstep (the default) or
paced by the wall clock (`speedup`), each of its ticks first routes what the shared endpoint
received (bridge/mavlink/router.py), then steps each vehicle's own scheduler, in the fleet's
order. Vehicles of different loop rates run on a base rate that is a common multiple of theirs
(at most MAX_BASE_RATE_HZ), each stepped at its own rate.

A fault, a failsafe or a refusal on one vehicle is that vehicle's: the others do not see it. With
`isolate=True` (what `auvemu run` uses) even an unexpected error in one vehicle's loop (a bug)
stops that vehicle alone: it is reported once, its endpoints close, and the others fly on.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any, Callable, Mapping

from autopilot.scheduler import FollowerClock, LockstepClock, Scheduler, Task, WallClock
from bridge.bus.canbus import BusSpec
from bridge.files import fleet as fleetfile
from bridge.files.fleet import FleetError, FleetPlan
from bridge.files.text import show
from bridge.harness.emulator import Emulator, open_links, prepare
from bridge.mavlink.router import SharedLink

MAX_BASE_RATE_HZ = 1000


class Fleet:
    def __init__(
        self,
        fleet_file: str | Path | None = None,
        vehicles: int | None = None,
        config_file: str | Path | None = None,
        mission: str | Path | None = None,
        overrides: Mapping[str, Any] | None = None,
        *,
        ground_station: list[str] | tuple[str, ...] | None = None,
        base_port: int | None = None,
        host: str = "127.0.0.1",
        speedup: float | None = None,
        params: str | None = None,
        mission_store: str | None = None,
        log_dir: str | Path | None = None,
        bus: BusSpec | None = None,
        signing_passphrase: str | None = None,
        start_mission: bool = False,
        keep_log: bool | None = None,
        can_log: str | None = None,
        isolate: bool = False,
        plan: FleetPlan | None = None,
    ) -> None:
        """A fleet file, or `vehicles` copies of a configuration (bridge/files/fleet.py). Per-vehicle
        paths (`params`, `mission_store`, `can_log`) may hold {name}, {sysid} and {index}; None
        keeps no file. `ground_station`: the endpoints every vehicle shares (default
        udpout:127.0.0.1:14550, or the fleet file's); `base_port`: vehicle i serves
        tcpin:HOST:base_port+10·i (0: each any free port). `keep_log`: keep each vehicle's
        full-rate log in memory for its mission report (None: the vehicles given a mission).
        Everything is checked, and every endpoint opened, before a log is touched."""
        self.plan = plan or fleetfile.plan(
            fleet_file, vehicles, config_file=config_file, mission=mission, overrides=overrides, params=params,
            mission_store=mission_store, can_log=can_log, bus=bus, base_port=base_port,
            ground_station=ground_station)
        p = self.plan
        preps: list = []
        try:
            for v in p.vehicles:
                preps.append(prepare(v.cfg, mission_given=v.mission is not None, params_file=v.params,
                                     mission_file=v.mission_store, require_mission_items=v.mission is not None,
                                     mission_label=v.mission, fixed={"MAV_SYS_ID": v.sysid}))
            self._open(p, preps, host, speedup, log_dir, signing_passphrase, start_mission, keep_log, isolate)
        except BaseException:
            for prep in preps:  # their kept files' locks (each vehicle that started released its own)
                prep.release()
            raise

    def _open(self, p, preps, host, speedup, log_dir, signing_passphrase, start_mission, keep_log,
              isolate) -> None:
        """The fleet's clock, endpoints and vehicles, from what `prepare` checked."""
        rates = [int(prep.run_cfg.params["LOOP_RATE_HZ"]) for prep in preps]
        base = math.lcm(*rates)
        if base > MAX_BASE_RATE_HZ:
            shown = ", ".join(f"{v.name} {r} Hz" for v, r in zip(p.vehicles, rates))
            raise FleetError(f"{p.source}: loop rates {shown} need a common clock of {base} Hz; expected rates whose "
                             f"least common multiple is at most {MAX_BASE_RATE_HZ} Hz (e.g. all the same)")
        clock = LockstepClock() if speedup is None else WallClock(speedup)
        self.scheduler = Scheduler(base, [], clock)
        self.rates = rates
        # every endpoint before any log: a port in use refuses the start with nothing truncated
        self.shared: list[SharedLink] = []
        own_links: list[list] = []
        try:
            for url in p.ground_station:
                where = None if p.ground_station_from is None else f"{p.ground_station_from}: {show(url)}"
                (link,) = open_links([url], preps[0].sysid, preps[0].compid, where)
                self.shared.append(SharedLink(link))
            for v, prep in zip(p.vehicles, preps):
                urls = [] if v.tcp_port is None else [f"tcpin:{_host(host)}:{v.tcp_port}"]
                # named as the vehicle's: its port is the fleet's (tcp_port, base_port), not a --mavlink
                own_links.append(open_links(urls, prep.sysid, prep.compid,
                                            f"{p.source}: vehicle {v.name} (sysid {v.sysid}): {urls[0]}" if urls else None))
        except Exception:
            for links in own_links:
                for link in links:
                    link.close()
            for s in self.shared:
                s.close()
            raise
        self.vehicles: list[Emulator] = []
        self.names = [v.name for v in p.vehicles]
        self.failed: dict[str, str] = {}  # vehicle name -> the error that stopped it (isolate)
        self.isolate = isolate
        self._closed = False
        boot = self.scheduler.boot_unix_s
        try:
            for v, prep, links in zip(p.vehicles, preps, own_links):
                views = [s.view(prep.sysid, prep.compid) for s in self.shared]
                vdir = Path(log_dir) / v.name if log_dir else None
                emu = Emulator.from_prepared(prep, [*links, *views], clock=FollowerClock(self.scheduler),
                                             log_dir=vdir, bus=v.bus, signing_passphrase=signing_passphrase,
                                             keep_log=bool(v.cfg.mission.items) if keep_log is None else keep_log,
                                             can_log=v.can_log, start_mission=start_mission,
                                             boot_unix_s=boot)
                emu.fleet, emu.fleet_name = self, v.name
                self.vehicles.append(emu)
                own_links[len(self.vehicles) - 1] = []  # the vehicle owns them now
        except Exception:
            for emu in self.vehicles:
                emu.close()
            for links in own_links:
                for link in links:
                    link.close()
            for s in self.shared:
                s.close()
            raise
        self.scheduler.add(Task("route", base, self._route))
        for v, emu, rate in zip(p.vehicles, self.vehicles, rates):
            self.scheduler.add(Task(f"vehicle:{v.name}", rate, self._stepper(v.name, emu)))

    # ---- the loop -----------------------------------------------------------------------------
    def _route(self, now_s: float) -> None:
        for s in self.shared:
            s.route()

    def _stepper(self, name: str, emu: Emulator) -> Callable[[float], None]:
        step = emu.sim.scheduler.step

        def run(now_s: float) -> None:
            if name in self.failed:
                return
            if not self.isolate:
                step()
                return
            try:
                step()
            except Exception as e:  # noqa: BLE001 - a bug in one vehicle must not stop the others
                self._fail(name, emu, f"{type(e).__name__}: {e}")

        return run

    def _fail(self, name: str, emu: Emulator, why: str) -> None:
        self.failed[name] = why
        print(f"auvemu: vehicle {name} stopped at {self.now_s:.2f} s by an internal error (a bug; the other "
              f"vehicles fly on): {why}", file=sys.stderr, flush=True)
        for s in self.shared:
            s.views.pop(emu.vehicle.sysid, None)
        try:
            emu.close()
        except Exception:  # noqa: BLE001 - it is already broken; the fleet goes on
            pass

    # ---- what users reach for -----------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.vehicles)

    def __iter__(self):
        return iter(self.vehicles)

    def __getitem__(self, key: int | str) -> Emulator:
        """A vehicle by its index in the fleet or its name."""
        if isinstance(key, str):
            return self.vehicles[self.names.index(key)]
        return self.vehicles[key]

    def by_sysid(self, sysid: int) -> Emulator:
        return next(emu for emu in self.vehicles if emu.vehicle.sysid == sysid)

    @property
    def now_s(self) -> float:
        return self.scheduler.now_s

    @property
    def ground_station_address(self) -> str:
        """A pymavlink connection string for the first shared endpoint (a `udpin:` one: udpout:HOST:PORT)."""
        return self.shared[0].address

    def step(self, seconds: float) -> None:
        """Advance every vehicle by `seconds` of simulated time (whole ticks, at least one)."""
        if not (seconds > 0 and math.isfinite(seconds)):
            raise ValueError(f"step: {seconds!r} s is not a positive duration")
        self.scheduler.run(ticks=max(1, int(round(seconds * self.scheduler.base_rate_hz))))

    def step_until(self, condition: Callable[[], bool], timeout_s: float, poll: Callable[[], None] | None = None
                   ) -> bool:
        """Step one tick at a time until `condition()` holds or `timeout_s` simulated seconds pass."""
        end = self.now_s + timeout_s
        while self.now_s < end - 1e-9:
            self.scheduler.step()
            if poll is not None:
                poll()
            if condition():
                return True
        return False

    def add_task(self, task: Task) -> None:
        """A task on the fleet's clock (after every vehicle's tick)."""
        self.scheduler.add(task)

    def run(self, duration_s: float | None = None) -> None:
        """Run until stop(), or for `duration_s` simulated seconds."""
        try:
            if duration_s is None:
                self.scheduler.run()
            else:
                self.scheduler.run(until_s=self.now_s + duration_s)
        finally:  # each vehicle ran for as long as the fleet's clock did (its report's wall_time_s)
            for emu in self.vehicles:
                emu.sim.scheduler.wall_time_s = self.scheduler.wall_time_s

    def stop(self) -> None:
        """Ask a running `run()` to return after the current tick (safe from a signal handler)."""
        self.scheduler.request_stop()

    def missions_finished(self) -> bool:
        """Whether every vehicle given a mission has finished it (a vehicle without one counts as done)."""
        for v, emu in zip(self.plan.vehicles, self.vehicles):
            ex = emu.firmware.mission_executor
            if v.cfg.mission.items and v.name not in self.failed and (ex is None or not ex.finished):
                return False
        return True

    def run_missions(self, max_duration_s: float | None = None) -> bool:
        """Start every vehicle's mission (arm and AUTO when its nodes are up) and step until all have
        finished, at most `max_duration_s` (default: the longest max_duration_s of their
        configurations). Returns whether they all finished."""
        for v, emu in zip(self.plan.vehicles, self.vehicles):
            if v.cfg.mission.items:
                emu.sim.start_mission()
        limit = max_duration_s if max_duration_s is not None else max(v.cfg.max_duration_s for v in self.plan.vehicles)
        return self.step_until(self.missions_finished, limit)

    def routing(self) -> dict[str, int]:
        """What the shared endpoints routed and dropped, summed (bridge/mavlink/router.py)."""
        total: dict[str, int] = {}
        for s in self.shared:
            for k, n in s.counters.as_dict().items():
                total[k] = total.get(k, 0) + n
        return total

    @property
    def task_overruns(self) -> int:
        """Tasks over their budget in the vehicles' own schedulers (a late tick is the fleet's,
        counted once by its scheduler; each vehicle counts it too)."""
        return sum(emu.sim.scheduler.overruns - emu.sim.scheduler.late_ticks for emu in self.vehicles)

    @property
    def overruns(self) -> int:
        """The fleet's late ticks and every vehicle's tasks over budget."""
        return self.scheduler.overruns + self.task_overruns

    def realtime_summary(self) -> dict:
        """The fleet's real-time record (Scheduler.realtime_summary of its clock), its overruns
        counting every vehicle's tasks over budget, and each budgeted task's worst over all
        vehicles (the vehicle named). Times in wall milliseconds."""
        s = self.scheduler.realtime_summary()
        s["task_overruns"] = self.task_overruns
        s["overruns"] = self.overruns
        budgets: dict[str, dict] = {}
        for name, emu in zip(self.names, self.vehicles):
            for task, b in emu.sim.scheduler.realtime_summary()["budgets"].items():
                mine = budgets.get(task)
                if mine is None:
                    budgets[task] = {**b, "vehicle": name}
                else:
                    mine["overruns"] += b["overruns"]
                    if b["max_ms"] > mine["max_ms"]:
                        mine["max_ms"], mine["vehicle"] = b["max_ms"], name
        s["budgets"] = budgets
        return s

    def status(self) -> dict:
        sched = self.scheduler
        return {
            "fleet": self.plan.name,
            "source": self.plan.source,
            "now_s": self.now_s,
            "base_rate_hz": sched.base_rate_hz,
            "overruns": self.overruns,
            "ground_station": [s.status() for s in self.shared],
            "routing": self.routing(),
            "vehicles": [{"name": n, "sysid": emu.vehicle.sysid, "addresses": emu.addresses(),
                          "failed": self.failed.get(n)} for n, emu in zip(self.names, self.vehicles)],
        }

    def close(self) -> None:
        """Stop every vehicle (links, logs, a parameter save that failed), then the shared endpoints."""
        if self._closed:
            return
        self._closed = True
        for name, emu in zip(self.names, self.vehicles):
            if name not in self.failed:
                emu.close()
            else:
                emu._prepared.release()  # a vehicle stopped by its error keeps its files no longer
        for s in self.shared:
            s.close()

    def __enter__(self) -> "Fleet":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _host(host: str) -> str:
    return f"[{host}]" if ":" in host else host
