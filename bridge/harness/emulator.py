"""The emulator as a Python object: start it, step it in simulated time, talk MAVLink to it.

    from bridge.api import Emulator

    with Emulator(mavlink=["tcpin:127.0.0.1:0"]) as emu:    # port 0: any free port
        print(emu.mavlink_address)                           # e.g. "tcp:127.0.0.1:40123"
        emu.step(5.0)                                        # five simulated seconds, lockstep
        ...                                                  # a pymavlink client connects and talks
        emu.step_until(lambda: emu.firmware.armed, timeout_s=10)

`Emulator` is what `auvemu run` runs, and what the project's own tests use; `bridge.harness.fixtures`
wraps it in pytest fixtures. In lockstep (the default) nothing moves between calls to `step`;
`run()` keeps going until `stop()` or the duration, paced by the wall clock when `speedup` is
given. Parameters a ground station sets persist in `params_file`; `log_dir` receives the
full-rate CSV, the CAN frame log and a .tlog of all MAVLink traffic, and keeps the earlier runs in
numbered directories, which ground stations download as logs (bridge/files/runs.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

from autopilot.scheduler import LockstepClock, Task, WallClock, rate_at_most
from bridge.files import config
from bridge.bus.canbus import BusSpec, BusSpecError
from bridge.mavlink.vehicle import MavlinkVehicle
from bridge.files.params import ParamStore
from bridge.files.runlog import CsvSink
from bridge.files.text import counted
from bridge.harness.sim import Progress, Simulation, diverged_state, run_scheduler

DEFAULT_ENDPOINTS = ("tcpin:127.0.0.1:5760", "udpout:127.0.0.1:14550")
# MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: from the ACK to the rebooted firmware's first heartbeat, in
# simulated time; longer than the heartbeat time-outs of MAVSDK (3 s) and QGC's link loss, so that a
# ground station sees the vehicle go and come back, as it does when a real autopilot reboots
BOOT_TIME_S = 5.0


@dataclass
class Prepared:
    """One vehicle read and checked, nothing opened yet (`prepare`): what `Emulator` starts from.
    A fleet prepares every vehicle before it opens anything, so that a refusal leaves every file
    as it was."""

    cfg: config.SimConfig  # the configuration (with the stored mission, if it loads), without the stored parameters
    run_cfg: config.SimConfig  # what runs: with the stored parameters
    store: ParamStore
    mission_store: Any  # bridge.files.mission.MissionStore
    overruled: Mapping[str, float | int] = None  # stored values not used: the run's files or overrides set them
    locks: list = field(default_factory=list)  # of the kept files (bridge/files/lock.py), until the vehicle closes

    def release(self) -> None:
        """The kept files' locks, released (the vehicle has closed, or did not start)."""
        for lock in self.locks:
            lock.release()
        self.locks = []


    @property
    def sysid(self) -> int:
        return int(self.run_cfg.params["MAV_SYS_ID"])

    @property
    def compid(self) -> int:
        return int(self.run_cfg.params["MAV_COMP_ID"])


def prepare(cfg: config.SimConfig, *, mission_given: bool, params_file: str | Path | None = None,
            mission_file: str | Path | None = None, require_mission_items: bool = False,
            mission_label: object = None, fixed: Mapping[str, float | int] | None = None,
            warn: Callable[[str], None] | None = None,
            fixed_by: str | Mapping[str, str] = "the fleet gives this vehicle", lock: bool = True) -> Prepared:
    """Read and check what a vehicle starts with: the mission store (loaded when no mission is
    given), the stored parameters (checked with the configuration). Raises MissionFileError or
    ParamFileError, one line naming the file. `fixed`: parameters the stored file may not change
    (a fleet's system IDs; a mission file's or the command line's explicit autopilot values); a
    stored value that differs is left out (Prepared.overruled), with a warning saying who sets it
    (`fixed_by`, or its entry for the parameter). The kept files are locked for this process
    until `Prepared.release` (the vehicle's close); `lock=False` when the process holds them
    already (a reboot)."""
    from bridge.files.mission import MissionFileError, MissionStore, check_store_suffix

    if require_mission_items and not cfg.mission.items:
        raise MissionFileError(f"{mission_label}: items: the mission has no items; expected at least one heading, "
                               "waypoint, speed or hold item (without --mission the vehicle waits for one from "
                               "a ground station)")
    if mission_file is not None:
        check_store_suffix(mission_file)
    locks = _lock_kept_files(params_file, mission_file) if lock else []
    try:
        return _prepared(cfg, mission_given, params_file, MissionStore(mission_file, (cfg.home_lat_deg, cfg.home_lon_deg)),
                         fixed, fixed_by, warn, locks)
    except BaseException:
        for lock in locks:
            lock.release()
        raise


# what a second process keeping the same file would lose, and how `auvemu run` gives it others
KEPT = {"params": ("its parameters", "--params FILE, or none"),
        "mission": ("the missions uploaded to it", "--mission-store FILE, or none")}


def _lock_kept_files(params_file, mission_file) -> list:
    """The locks of the files a vehicle keeps (bridge/files/lock.py): its parameters (with the seed
    beside them) and its mission store. Another process holding one refuses the start, naming its
    PID (ParamFileError, MissionFileError); so does a directory where they cannot be written, before
    the banner says values "will be kept there"."""
    from bridge.files.lock import FileLock, LockError, lock_path
    from bridge.files.mission import MissionFileError
    from bridge.files.params import ParamFileError

    locks = []
    try:
        for path, kind, error in ((params_file, "params", ParamFileError), (mission_file, "mission", MissionFileError)):
            if path is None:
                continue
            what, other = KEPT[kind]
            lock = FileLock(lock_path(path), str(path), holder="another auvemu vehicle",
                            hint=f"it keeps {what} there; give this one another file ({other}), or stop that one")
            try:
                locks.append(lock.acquire())
            except LockError as e:
                raise error(str(e)) from None
    except BaseException:
        for lock in locks:
            lock.release()
        raise
    return locks


def _prepared(cfg, mission_given, params_file, mission_store, fixed, fixed_by, warn, locks) -> Prepared:
    from dataclasses import replace

    from bridge.files.params import ParamFileError, warn_stderr

    warn = warn or warn_stderr
    if not mission_given and not cfg.mission.items:  # the store loads when no mission is given
        stored_mission = mission_store.load()  # MissionFileError: one line naming the file
        if stored_mission is not None:
            from autopilot.geo import LocalFrame
            from bridge.files.mission import first_out_of_reach

            far = first_out_of_reach(stored_mission, LocalFrame(cfg.home_lat_deg, cfg.home_lon_deg))
            if far:  # uploaded about another home: start without it, and keep the file as it is
                warn(f"{mission_store.path}: the stored mission is not loaded: waypoint {far[1]}; "
                     "the file is kept (--mission-store none starts without it)")
            else:
                cfg = replace(cfg, mission=stored_mission, items_source=str(mission_store.path))
    store = ParamStore(params_file)
    store.check_seed()  # ParamFileError: a seed file that is not one (the hardware UID would change)
    stored = store.load()  # ParamFileError: a one-line message naming the file and line
    from autopilot.params import BY_NAME

    overruled = {}
    for name, value in (fixed or {}).items():
        if name in stored and stored[name] != value:
            show = BY_NAME[name].display
            who = fixed_by if isinstance(fixed_by, str) else fixed_by[name]
            warn(f"{store.path}: {name} {show(stored[name])} is not used: {who} {show(value)}")
            overruled[name] = stored.pop(name)
    run_cfg = cfg
    if stored:
        run_cfg = _with_params(cfg, stored)
        why = config.params_problem(run_cfg.params)
        if why:  # each stored value is valid, but not with this configuration
            raise ParamFileError(f"{store.path}: the stored parameters do not work with the configuration: "
                                 f"{why}; change or remove the file")
    return Prepared(cfg, run_cfg, store, mission_store, overruled, locks)


def open_links(urls, sysid: int, compid: int, where: str | None = None) -> list:
    """Open every endpoint (a connection string, or a Link already open); on a failure, close the
    ones opened and raise (LinkError: one line naming the endpoint; `where` names it as its
    source does, default `--mavlink URL`)."""
    from bridge.mavlink.links import Link, open_link

    links = []
    try:
        for url in urls:
            links.append(url if isinstance(url, Link) else open_link(url, sysid, compid, where))
    except Exception:
        for link in links:
            if link not in urls:
                link.close()
        raise
    return links


class Emulator:
    fleet = None  # the Fleet that steps this vehicle (bridge/harness/fleet.py), if any
    fleet_name: str | None = None  # its name there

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
        require_mission_items: bool = False,
        fixed: Mapping[str, float | int] | None = None,
        fixed_by: str = "the fleet",
    ) -> None:
        """Everything that can refuse (configuration, stored files, MAVLink endpoints) is checked
        before a log file is opened: a refused start leaves what the user saved as it was.
        `fixed`: parameters the stored file may not change (`auvemu run --sysid N`), `fixed_by`
        what fixes them, for the warning."""
        # what a reboot reads again (`reboot`): the configuration and the files it keeps
        self._sources = dict(config_file=config_file, mission=mission, overrides=overrides, params_file=params_file,
                             mission_file=mission_file, fixed=dict(fixed or {}), fixed_by=fixed_by)
        prep = self._prepare(require_mission_items)
        try:
            (bus or prep.run_cfg.bus).check_in_process()  # before the links and the logs, as every refusal
            links = open_links(mavlink, prep.sysid, prep.compid)  # before the logs: a port in use truncates nothing
            clock = LockstepClock() if speedup is None else WallClock(speedup)
            self._start(prep, links, clock=clock, log_dir=log_dir, bus=bus, signing_passphrase=signing_passphrase,
                        keep_log=keep_log, can_log=can_log, start_mission=start_mission)
        except BaseException:
            prep.release()
            raise

    def _prepare(self, require_mission_items: bool = False, lock: bool = True) -> Prepared:
        src = self._sources
        mission, overrides = src["mission"], src["overrides"]
        cfg = config.load(config=src["config_file"], mission=mission, overrides=overrides)
        # what the mission file and the command line say explicitly wins over the stored file
        by = {n: f"{mission}: autopilot: sets" for n in (config.load_mission_layer(mission).params if mission else {})}
        by.update({n: "the command line sets" for n in config.override_params(overrides)})
        fixed = {n: cfg.params[n] for n in by}
        for name, value in src["fixed"].items():  # an option of its own (--sysid): it says so
            by[name], fixed[name] = f"{src['fixed_by']} gives this vehicle", value
        return prepare(cfg, mission_given=mission is not None, params_file=src["params_file"],
                       mission_file=src["mission_file"], require_mission_items=require_mission_items,
                       mission_label=mission, fixed=fixed, fixed_by=by, lock=lock)

    @classmethod
    def from_prepared(cls, prep: Prepared, links: list, *, clock, log_dir=None, bus: BusSpec | None = None,
                      signing_passphrase: str | None = None, keep_log: bool = False, can_log=None,
                      start_mission: bool = False, boot_unix_s: float | None = None) -> "Emulator":
        """A vehicle from what `prepare` checked, on links already open (a fleet's), with its clock."""
        emu = cls.__new__(cls)
        emu._sources = None  # a fleet's vehicle: it reboots with its fleet only
        emu._start(prep, links, clock=clock, log_dir=log_dir, bus=bus, signing_passphrase=signing_passphrase,
                   keep_log=keep_log, can_log=can_log, start_mission=start_mission, boot_unix_s=boot_unix_s)
        return emu

    def _start(self, prep: Prepared, links, *, clock, log_dir, bus, signing_passphrase, keep_log, can_log,
               start_mission, boot_unix_s: float | None = None) -> None:
        self._opened = dict(log_dir=log_dir, bus=bus, keep_log=keep_log, can_log=can_log)  # for a reboot
        self._user_tasks: list[Task] = []
        self._reboot_prep: Prepared | None = None
        self._stopping = False
        self.reboots = 0
        self.cfg = prep.cfg
        self.store = prep.store
        self.overruled = dict(prep.overruled or {})
        self.mission_store = prep.mission_store
        self._prepared = prep  # its locks, released at close
        try:
            self._open(prep.run_cfg, links, clock, log_dir, bus, signing_passphrase, keep_log, can_log,
                       start_mission, boot_unix_s)
        except Exception:
            for link in links:
                link.close()
            raise

    def _open(self, cfg, links, clock, log_dir, bus, signing_passphrase, keep_log, can_log, start_mission,
              boot_unix_s, boot_s: float = 0.0) -> None:
        """The simulation, its logs and the MAVLink vehicle on the links already open."""
        self.log_dir = Path(log_dir) if log_dir else None
        # Logs that cannot be written (a read-only directory, a full disk) stop logging, not the
        # vehicle; the vehicle says so (STATUSTEXT) once per log. An explicit --can-log that cannot
        # be opened is refused at start instead, like any unusable argument.
        self.log_failures: dict[str, str] = {}
        if self.log_dir:
            from bridge.files.runs import archive_previous

            try:
                self.log_dir.mkdir(parents=True, exist_ok=True)
            except OSError as e:
                self.log_failures[str(self.log_dir)] = f"cannot create: {e.strerror or e}"
                self.log_dir = None
            try:  # the previous run's files into their run-NNNN directory, before they are reopened
                if self.log_dir:
                    archive_previous(self.log_dir)
            except OSError as e:  # never overwrite a run that could not be kept: no logs this time
                self.log_failures[str(self.log_dir)] = f"cannot keep the previous run: {e.strerror or e}"
                self.log_dir = None
        default_can_log = can_log is None and self.log_dir and not (bus or cfg.bus).in_memory
        if default_can_log:
            can_log = self.log_dir / "can.log"
        try:
            self.sim = Simulation(cfg, clock=clock, record=True, can_log=str(can_log) if can_log else None, bus=bus,
                                  boot_s=boot_s)
        except BusSpecError as e:
            if not default_can_log or "cannot write" not in str(e):
                raise
            self.log_failures[str(can_log)] = "cannot open"
            self.sim = Simulation(cfg, clock=clock, record=True, bus=bus, boot_s=boot_s)
        self.sim.recorder.keep = keep_log
        if boot_unix_s is not None:  # a fleet's vehicles share one date of boot
            self.sim.scheduler.boot_unix_s = boot_unix_s
        if self.log_dir:
            from bridge.files.runs import write_manifest
            from bridge.mavlink.identity import git_hash, package_version

            try:
                write_manifest(self.log_dir, self.sim.scheduler.boot_unix_s, {
                    "system_id": int(cfg.params.get("MAV_SYS_ID", 1)), "auvemu": package_version(),
                    "git_hash": git_hash(), "config": cfg.name})
            except OSError:
                pass  # the run's own logs say whether they write
        self.csv = CsvSink(self.log_dir / "run.csv") if self.log_dir else None
        self.sim.recorder.sink = self.csv
        self.sim.recorder.enabled = keep_log or self.csv is not None
        try:
            self.vehicle = MavlinkVehicle(
                self.sim.firmware, self.sim.frame, links, boot_unix_s=self.sim.scheduler.boot_unix_s,
                tlog=self.log_dir / "mavlink.tlog" if self.log_dir else None,
                signing_passphrase=signing_passphrase, param_store=self.store, mission_store=self.mission_store,
                log_dir=self.log_dir,
                start_values=self.cfg.params,  # without the stored file: what PREFLIGHT_STORAGE reset returns to
            )
        except Exception:
            self.sim.close()
            if self.csv is not None:
                self.csv.close()
            raise
        self.vehicle.load_source = self.sim.scheduler.busy_fraction
        self.vehicle.booting_until_s = boot_s
        if getattr(self, "_sources", None) is not None:
            self.vehicle.reboot = self._reboot_accepted
        self._log_reported: set[str] = set()
        if log_dir:
            self.vehicle.logging_ok = lambda: not self.log_failures
        mav_in, mav_out = self.vehicle.tasks(self.sim.rate_hz)
        self.sim.scheduler.insert_before("control", mav_in)
        self.sim.scheduler.insert_after("log", mav_out)
        self.sim.scheduler.add(Task("log_watch", 1, self._watch_logs))
        self.sim.scheduler.add(Task("loop_watch", 1, self._watch_loop))
        self.sim.board.on_diverged = self._plant_diverged  # the vehicle stays up for its ground station
        self._loop_seen = (0, 0)  # (overruns, late ticks) already reported
        self._loop_said_s = -1e9
        if start_mission:
            self.sim.start_mission()
        self._closed = False

    def _watch_logs(self, now_s: float) -> None:
        logs = [self.csv, self.vehicle.tlog, self.sim.frame_log]
        for log in logs:
            if log is not None and log.failed and str(log.path) not in self.log_failures:
                self.log_failures[str(log.path)] = log.failed
        for path, reason in self.log_failures.items():
            if path not in self._log_reported:
                self._log_reported.add(path)
                self.firmware.event(now_s, "error", f"Logging stopped: {path}: {reason}")

    def _plant_diverged(self) -> None:
        """The simulated vehicle reached a state no vehicle can (plant.vehicle.diverged): said once to
        the ground station and the console; the plant is held there (PlantBoard._physics)."""
        d = self.sim.board.diverged
        self.firmware.event(d["t_s"], "critical", f"Simulation diverged at {d['t_s']:.2f} s: {diverged_state(d)}; "
                                                  "the plant is held there (check the model's coefficients)")

    LOOP_REPORT_EVERY_S = 10.0

    def _watch_loop(self, now_s: float) -> None:
        """Tell the ground station when the loop misses real time: tasks over their budget, ticks
        that started more than a period late (the loop re-anchors rather than bursting). At most
        one message every LOOP_REPORT_EVERY_S, counting what happened since the last."""
        sched = self.sim.scheduler
        late = sched.late_ticks
        over = sched.overruns - late
        seen_over, seen_late = self._loop_seen
        if (over, late) == self._loop_seen or now_s - self._loop_said_s < self.LOOP_REPORT_EVERY_S - 1e-9:
            return
        worst = max(((t.name, st.exec_time.max, t.budget_s) for t, st in sched.table() if t.budget_s),
                    key=lambda x: x[1] / x[2], default=None)
        detail = ""
        if worst is not None:  # in wall time, as the run's closing record says (Scheduler.realtime_summary)
            speedup = sched.clock.speedup if sched.clock.paced else 1.0
            at = "" if speedup == 1.0 else f" (wall time at {speedup:g}x)"
            detail = (f"; {worst[0]} has taken up to {worst[1] * 1e3:.{1 if speedup == 1.0 else 2}f} ms of its "
                      f"{worst[2] / speedup * 1e3:.{1 if speedup == 1.0 else 2}f} ms budget{at}")
        self.firmware.event(now_s, "warning", f"Loop behind real time: {counted(over - seen_over, 'task overrun')}, "
                                              f"{counted(late - seen_late, 'late tick')} re-anchored{detail}")
        self._loop_seen = (over, late)
        self._loop_said_s = now_s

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
        """A client's connection string for each endpoint (tcp:HOST:PORT for a tcpin:, udpout: for a udpin:)."""
        return [link.address for link in self.vehicle.links]

    def endpoints(self) -> list[str]:
        """Each endpoint as `--mavlink` names it, with its real port (`auvemu run`'s banner)."""
        return [link.endpoint for link in self.vehicle.links]

    def _own_clock(self) -> None:
        if self.fleet is not None:
            raise RuntimeError(f"vehicle {self.fleet_name} runs on its fleet's clock: step the fleet "
                               "(Fleet.step, step_until, run), which steps every vehicle")

    def step(self, seconds: float) -> None:
        """Advance by `seconds` of simulated time (whole ticks, at least one)."""
        self._own_clock()
        if not (seconds > 0 and math.isfinite(seconds)):
            raise ValueError(f"step: {seconds!r} s is not a positive duration")
        left = max(1, int(round(seconds * self.sim.rate_hz)))  # ticks
        while left > 0:
            sched = self.sim.scheduler
            before = sched.tick
            sched.run(ticks=left)
            left -= sched.tick - before
            if not self._serve_reboot():
                return
            left = int(round(left * self.sim.rate_hz / sched.base_rate_hz))  # the rebooted loop's ticks

    def step_until(self, condition: Callable[[], bool], timeout_s: float, poll: Callable[[], None] | None = None
                   ) -> bool:
        """Step one tick at a time until `condition()` holds or `timeout_s` simulated seconds pass.
        `poll` runs after every tick (e.g. a client draining its socket)."""
        self._own_clock()
        left = timeout_s
        while left > 1e-9:
            sched = self.sim.scheduler
            sched.step()
            left -= sched.period_s
            self._serve_reboot()
            if poll is not None:
                poll()
            if condition():
                return True
        return False

    def inject(self, event: dict) -> None:
        """Fault injection, now: a mapping as in a mission's `events:` list, without `at_s`:
        {"node": {"name": "servo", "silent": True}}, {"rudder_stuck_deg": 8}, {"current": {...}}."""
        self.sim.inject(event)

    def add_task(self, task: Task) -> None:
        """A task of the caller's in the vehicle's loop, kept across a reboot."""
        self.sim.scheduler.add(task)
        self._user_tasks.append(task)

    def run(self, duration_s: float | None = None, progress: Progress | None = None) -> None:
        """Run until stop(), or for `duration_s` simulated seconds (a reboot's included).
        `progress(now_s, end_s)`, if given, hears how far the run has got
        (bridge.harness.sim.run_scheduler)."""
        self._own_clock()
        self._stopping = False
        left = duration_s
        while True:
            start = self.now_s
            run_scheduler(self.sim.scheduler, None if left is None else self.now_s + left, progress)
            if left is not None:
                left -= self.now_s - start
            if not self._serve_reboot() or (left is not None and left <= 1e-9):
                return

    def stop(self) -> None:
        """Ask a running `run()` to return after the current tick (safe from a signal handler)."""
        self._stopping = True
        self.sim.scheduler.request_stop()

    # ---- reboot (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN) -----------------------------------------------
    def _reboot_accepted(self) -> str | None:
        """The vehicle accepted a reboot: read what the next boot starts from now (a refusal, one
        line, fails the command and changes nothing), and stop the loop after this tick."""
        from bridge.files.mission import MissionFileError
        from bridge.files.params import ParamFileError

        if self.store.error is not None:  # what the vehicle could not save yet: a last try
            self.store.save()
        try:
            self._reboot_prep = self._prepare(lock=False)  # this process holds the kept files' locks
        except (ParamFileError, MissionFileError, config.ConfigError) as e:
            return f"cannot reboot: {e}"
        self.sim.scheduler.request_stop()
        return None

    def _serve_reboot(self) -> bool:
        """Reboot if one was accepted (and the user has not asked to stop); whether it did."""
        prep, self._reboot_prep = self._reboot_prep, None
        if prep is None or self._stopping:
            return False
        self.reboot(prep)
        return True

    def reboot(self, prep: Prepared | None = None) -> None:
        """Restart the autopilot as a power cycle does, in place: the configuration, the stored
        parameters (those that take effect at the next start included: the loop rate, node and
        system IDs) and the mission store read again, a new run in the log directory, the firmware
        and its MAVLink services new and silent for BOOT_TIME_S; what is kept is the world: the
        vehicle's state in the water, the links with their clients, the signing key, the console's
        messages. Simulated time starts at 0 again (time since boot)."""
        prep = prep or self._prepare(lock=False)
        prep.locks, self._prepared.locks = self._prepared.locks, []  # the same files, still this process's
        self._prepared = prep
        old_sim, old_vehicle = self.sim, self.vehicle
        links = old_vehicle.links
        for link in links:
            link.set_ids(prep.sysid, prep.compid)
        boot_unix_s = old_sim.scheduler.boot_unix_s + old_sim.now_s
        old_vehicle.close(keep_links=True)
        old_sim.close()
        if self.csv:
            self.csv.close()
        self.cfg, self.store, self.mission_store = prep.cfg, prep.store, prep.mission_store
        self.overruled = dict(prep.overruled or {})
        o = self._opened
        self._open(prep.run_cfg, links, old_sim.scheduler.clock, o["log_dir"], o["bus"], None, o["keep_log"],
                   o["can_log"], False, boot_unix_s, boot_s=BOOT_TIME_S)
        self.sim.board.carry_over(old_sim.board)
        fw, v = self.sim.firmware, self.vehicle
        fw.events = old_sim.firmware.events  # one history, on the console and to the ground station
        v.texts = old_vehicle.texts
        v._event_cursor = fw.events.total
        v.key = old_vehicle.key  # kept across a reboot, as ArduPilot keeps it in its storage
        v.params.inherit(old_vehicle.params)  # each client's parameter encoding: the clients are the same
        for task in self._user_tasks:
            rate = rate_at_most(self.sim.rate_hz, task.rate_hz) if task.rate_hz >= 1 else task.rate_hz
            self.sim.scheduler.add(Task(task.name, rate, task.run, task.budget_s))
        self.reboots += 1
        said = []

        def announce(now_s: float) -> None:  # once the firmware is up: to the ground station and the console
            if not said and now_s >= BOOT_TIME_S - 1e-9:
                said.append(now_s)
                fw.event(now_s, "notice", f"Rebooted; loop at {self.sim.rate_hz} Hz")
        self.sim.scheduler.add(Task("reboot_notice", 1, announce))

    def close(self) -> None:
        """Stop the links, flush the logs, and save the parameters if their last save failed
        (every accepted write is saved when it is made: a file nobody changed is left alone)."""
        if self._closed:
            return
        self._closed = True
        self.vehicle.close()
        self.sim.close()
        if self.csv:
            self.csv.close()
        if self.store.error is not None:  # a retry of a save that failed (a reset's empty file too)
            self.store.save()
        self._prepared.release()

    def __enter__(self) -> "Emulator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _with_params(cfg: config.SimConfig, values: Mapping[str, float | int]) -> config.SimConfig:
    from dataclasses import replace

    return replace(cfg, params={**cfg.params, **values})
