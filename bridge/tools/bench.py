"""`auvemu bench`: lockstep speed of the emulator, layer by layer, as JSON.

Each figure is the median of several runs of the same heading-step scenario (the default `hosmc`
controller at 50 Hz), without logging. Layers: "core" is firmware + plant over the in-memory bus;
"bus" adds DroneCAN: every message serialised to frames and back, the whole message set of
docs/dronecan.md at its rates, on the in-process `loopback` bus (the default) and, for comparison, on
python-can's `virtual` bus. `codec_us_per_tick` compares our codec's
encode and decode cost per tick with pydronecan's (when it is installed). `campaign`: runs per
minute of the paper's step through `auvemu campaign` on 1 and 2 local workers, and the cost per run
over the bare lockstep run (bridge/tools/campaign/bench.py).
The benchmark reads the wall clock only through the scheduler's own timing of its run.
"""

from __future__ import annotations

import os
import platform
import statistics
from pathlib import Path

from bridge.files import config
from bridge.bus.canbus import parse_bus_spec
from bridge.tools.bench_codec import measure_codec
from bridge.harness.sim import Simulation
from bridge.harness.priority import RealtimePriority

BENCH_SIM_S = 60.0


def machine() -> dict:
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "implementation": platform.python_implementation(),
        "system": f"{platform.system()} {platform.release()}",
        "load_average_1_5_15_min": [round(x, 2) for x in os.getloadavg()],  # the machine's load when measured
    }


def _cpu_jiffies() -> list[int] | None:
    """The machine's CPU time by state since boot (Linux's /proc/stat: user, nice, system, idle,
    iowait, irq, softirq, steal), or None where there is no such file."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
    except OSError:
        return None
    if not fields or fields[0] != "cpu" or len(fields) < 9:
        return None
    return [int(x) for x in fields[1:9]]


class MachineDuring:
    """What the whole machine did while a real-time run ran: the share of all its CPUs that was
    busy (every process, ours included) and the share its hypervisor took away (steal). A tick
    start error the run's own figures cannot explain often shows up here."""

    def __enter__(self) -> "MachineDuring":
        self._start = _cpu_jiffies()
        self._end = None
        return self

    def __exit__(self, *exc) -> None:
        self._end = _cpu_jiffies()

    def summary(self) -> dict | None:
        if self._start is None or self._end is None:
            return None
        d = [b - a for a, b in zip(self._start, self._end)]
        total = sum(d)
        if total <= 0:
            return None
        return {"busy_percent_of_all_cpus": round(100.0 * (total - d[3] - d[4] - d[7]) / total, 2),
                "steal_percent_of_all_cpus": round(100.0 * d[7] / total, 2), "cpus": os.cpu_count()}


def _scenario(plant: str, rate_hz: int) -> config.SimConfig:
    return config.assemble([config.check_layer({
        "name": "bench",
        "plant": {"model": plant},
        "autopilot": {"rate_hz": rate_hz},
        "items": [{"heading": {"heading_deg": 2.0, "hold_s": BENCH_SIM_S}}],
    }, "bench scenario")])


def _once(bus: str, plant: str, rate_hz: int, sim_s: float) -> tuple[int, float]:
    with Simulation(_scenario(plant, rate_hz), record=False, bus=parse_bus_spec(bus)) as sim:
        sim.start_mission()
        sim.scheduler.run(until_s=sim_s)
        return sim.scheduler.tick, sim.scheduler.wall_time_s


def _core_once(plant: str, rate_hz: int, sim_s: float) -> tuple[int, float]:
    return _once("memory", plant, rate_hz, sim_s)


def _bus_once(plant: str, rate_hz: int, sim_s: float) -> tuple[int, float]:
    return _once("loopback", plant, rate_hz, sim_s)


def _virtual_once(plant: str, rate_hz: int, sim_s: float) -> tuple[int, float]:
    return _once("virtual", plant, rate_hz, sim_s)


def measure(name: str, layers: list[str], plant: str, rate_hz: int, once, repeats: int, sim_s: float) -> dict:
    rates = []
    ticks = 0
    for _ in range(repeats):
        ticks, wall = once(plant, rate_hz, sim_s)
        rates.append(ticks / wall)
    tps = statistics.median(rates)
    return {
        "name": name,
        "plant": plant,
        "layers": layers,
        "rate_hz": rate_hz,
        "ticks": ticks,
        "ticks_per_s": round(tps, 1),
        "realtime_factor": round(tps / rate_hz, 1),
        "runs": repeats,
    }


def write_report(result: dict, directory: str | Path) -> tuple[Path, Path]:
    """bench.json and bench.png (ticks per second by layer and plant, real-time jitter histogram,
    command-to-actuator latency, start-up time, peak RSS) in `directory`."""
    import json

    from bridge.files.atomic import atomic_write
    from bridge.files.text import OutputError
    from bridge.tools.report import plot_bench

    d = Path(directory)
    try:
        d.mkdir(parents=True, exist_ok=True)
        atomic_write(d / "bench.json", json.dumps(result, indent=2, allow_nan=False) + "\n")
    except OSError as e:
        raise OutputError(f"{d}: cannot write the benchmark report: {e.strerror or e}") from None
    plot_bench(d / "bench.png", result)
    return d / "bench.json", d / "bench.png"


REALTIME_S = 60.0  # the real-time run of `auvemu bench`
REPORT_REALTIME_S = 600.0  # and of `auvemu bench --report`: ten minutes, for the worst tick


def run_bench(quick: bool = False, repeats: int = 5, realtime_s: float | None = None,
              log_download_mb: float | None = None, progress=None, priority: int | None = None) -> dict:
    """Every figure; `progress(done, total, name)`, if given, is told before each which it is
    (and once at the end), outside the timed runs. `priority`: the real-time runs' loops under
    SCHED_FIFO at that priority (bridge/harness/priority.py), their ground stations not."""
    from bridge.tools.campaign.bench import campaign_bench

    repeats = 1 if quick else max(1, repeats)
    sim_s = 5.0 if quick else BENCH_SIM_S
    rt_s = (3.0 if quick else REALTIME_S) if realtime_s is None else realtime_s
    dl_mb = (0.5 if quick else 10.0) if log_download_mb is None else log_download_mb
    lockstep = [(layers, bus, once, plant)
                for layers, bus, once in ((["core"], "memory", _core_once), (["core", "bus"], "loopback", _bus_once),
                                          (["core", "bus"], "virtual", _virtual_once),
                                          (["core", "bus", "mavlink"], "loopback", _full_once))
                for plant in ("linear", "nps_auv2")]
    fleet_sizes = (1, 3) if quick else FLEET_SIZES
    fleet_s = 2.0 if quick else FLEET_SIM_S
    total = len(lockstep) + 5 + (rt_s > 0) + (dl_mb > 0) + len(fleet_sizes) + (rt_s > 0)
    tell = progress or (lambda done, total, name: None)
    results = []
    for i, (layers, bus, once, plant) in enumerate(lockstep):
        name = "+".join(layers) + f"-{plant}" + ("-virtual" if bus == "virtual" else "")
        tell(i, total, f"{name}, {repeats} × {sim_s:g} s")
        r = measure(name, layers, plant, 50, once, repeats, sim_s)
        r["bus"] = bus
        results.append(r)
    done = len(lockstep)
    paced_s = 5.0 if quick else BENCH_SIM_S
    paced_runs = []
    for bus in ("loopback", "mcast"):
        tell(done, total, f"paced at {PACED_SPEEDUP:g}x on {bus}")
        paced_runs.append(paced(bus, PACED_SPEEDUP, paced_s, repeats))
        done += 1
    tell(done, total, "codec")
    codec = measure_codec(200 if quick else 2000)
    done += 1
    download = None
    if dl_mb > 0:
        tell(done, total, f"a {dl_mb:g} MB log downloaded in real time")
        download = log_download(dl_mb, idle_s=2.0 if quick else 10.0)
        done += 1
    rt = None
    if rt_s > 0:
        tell(done, total, f"real time, {rt_s:g} s with a ground station")
        rt = realtime(rt_s, priority=priority)
        done += 1
    fleet_runs = []
    for n in fleet_sizes:
        tell(done, total, f"a fleet of {n} in lockstep")
        fleet_runs.append(fleet_lockstep(n, fleet_s, min(repeats, 3)))
        done += 1
    fleet_rt = None
    if rt_s > 0:
        n = 3 if quick else FLEET_REALTIME_VEHICLES
        tell(done, total, f"a fleet of {n} in real time, {rt_s:g} s")
        fleet_rt = fleet_realtime(n, rt_s, priority=priority)
        done += 1
    tell(done, total, "a campaign on 1 and 2 local workers")
    # a campaign of 60 s paper steps on 1 local worker and on 2 (None without the campaign extra)
    campaign = campaign_bench(runs=2 if quick else 6, sim_s=5.0 if quick else BENCH_SIM_S, rounds=1 if quick else 3)
    done += 1
    tell(done, total, "start-up to the first HEARTBEAT")
    startup = startup_to_first_heartbeat()
    tell(total, total, "done")
    return {
        "campaign": campaign,
        "fleet": {"lockstep": fleet_runs, "realtime": fleet_rt},
        "log_download": download,
        "results": results,
        "codec_us_per_tick": {k: None if v is None else round(v, 1) for k, v in codec.items()},
        "paced": paced_runs,
        "realtime": rt,
        "startup_to_first_heartbeat_s": startup,
        "machine": machine(),  # the load average at the end
        "statistic": "median",
        "sim_time_s": sim_s,
    }


# ---- paced runs: the bus between processes' wire and the in-process one ---------------------------

PACED_SPEEDUP = 10.0


def _private_mcast_channel() -> str:
    """A multicast group and port of its own on loopback, so that the benchmark meets no other traffic
    (and disturbs no DroneCAN GUI tool on mcast:0)."""
    import random

    rng = random.Random(os.getpid() ^ int.from_bytes(os.urandom(4), "little"))
    return f"239.{rng.randrange(100, 255)}.{rng.randrange(256)}.{rng.randrange(1, 255)}:{rng.randrange(20000, 60000)}"


def paced(bus: str, speedup: float, sim_s: float, repeats: int, rate_hz: int = 50) -> dict:
    """Core + bus paced at `speedup` times real time (as `auvemu run --speedup X --can BUS`): the
    ticks per second it kept, the CPU it took per tick, and how late the ticks started. `mcast` is
    CAN over UDP multicast on loopback (bridge/bus/mcast.py): every frame is a datagram through the
    kernel, and each port waits for its peer's frames of the tick."""
    import time

    from autopilot.scheduler import WallClock

    runs = []
    for _ in range(repeats):
        spec = parse_bus_spec(f"mcast:{_private_mcast_channel()}" if bus == "mcast" else bus)
        with Simulation(_scenario("nps_auv2", rate_hz), record=False, bus=spec, clock=WallClock(speedup)) as sim:
            sim.start_mission()
            cpu0 = time.process_time()
            sim.scheduler.run(until_s=sim_s)
            cpu = time.process_time() - cpu0
            s = sim.scheduler
            err = s.tick_period_error.summary_ms()
            runs.append({"ticks_per_s": s.tick / s.wall_time_s, "cpu_us_per_tick": 1e6 * cpu / s.tick,
                         "cpu_percent_of_one_core": 100.0 * cpu / s.wall_time_s, "overruns": s.overruns,
                         "p99_ms": err["p99_ms"], "max_ms": err["max_ms"], "ticks": s.tick})
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    return {
        "name": f"core+bus-paced-{bus}", "bus": bus, "layers": ["core", "bus"], "plant": "nps_auv2",
        "rate_hz": rate_hz, "speedup": speedup, "target_ticks_per_s": rate_hz * speedup,
        "ticks_per_s": round(med["ticks_per_s"], 1), "cpu_us_per_tick": round(med["cpu_us_per_tick"], 1),
        "cpu_percent_of_one_core": round(med["cpu_percent_of_one_core"], 1),
        "tick_period_error_ms": {"p99_ms": round(med["p99_ms"], 3), "max_ms": round(med["max_ms"], 3)},
        "overruns": int(max(r["overruns"] for r in runs)), "runs": repeats, "sim_time_s": sim_s,
    }


# ---- the full stack: bus and MAVLink ------------------------------------------------------------

def _udp_sink():
    import socket

    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    return sink


def _drain(sock) -> int:
    n = 0
    while True:
        try:
            sock.recv(65535)
            n += 1
        except BlockingIOError:
            return n


def _full_once(plant: str, rate_hz: int, sim_s: float) -> tuple[int, float]:
    """Bus in the loop and MAVLink telemetry at the default rates to a live UDP endpoint."""
    from autopilot.scheduler import Task
    from bridge.harness.emulator import Emulator

    sink = _udp_sink()
    try:
        with Emulator(mavlink=[f"udpout:127.0.0.1:{sink.getsockname()[1]}"], params_file=None,
                      overrides={"plant.model": plant, "autopilot.rate_hz": rate_hz}) as emu:
            got = [0]
            emu.add_task(Task("ground_station", rate_hz, lambda t: got.__setitem__(0, got[0] + _drain(sink))))
            emu.step(sim_s)
            if got[0] == 0:
                raise RuntimeError("bench: no telemetry reached the UDP endpoint")
            return emu.sim.scheduler.tick, emu.sim.scheduler.wall_time_s
    finally:
        sink.close()


class GcWatch:
    """Every garbage collection of a run, from gc.callbacks: how many began while a tick's tasks
    ran (the deadline misses a collection causes), and how long they took, by generation."""

    def __init__(self, scheduler) -> None:
        self.scheduler = scheduler
        self.in_tasks = [0, 0, 0]
        self.in_tasks_max_ms = [0.0, 0.0, 0.0]
        self.between = [0, 0, 0]
        self._start: tuple[float, bool] | None = None

    def __call__(self, phase: str, info: dict) -> None:
        import time

        if phase == "start":
            self._start = (time.perf_counter(), self.scheduler.in_tick)
            return
        if self._start is None:
            return
        took_ms = (time.perf_counter() - self._start[0]) * 1e3
        gen = min(2, info["generation"])
        if self._start[1]:
            self.in_tasks[gen] += 1
            self.in_tasks_max_ms[gen] = max(self.in_tasks_max_ms[gen], round(took_ms, 3))
        else:
            self.between[gen] += 1
        self._start = None

    def __enter__(self) -> "GcWatch":
        import gc

        gc.callbacks.append(self)
        return self

    def __exit__(self, *exc) -> None:
        import gc

        gc.callbacks.remove(self)

    def summary(self) -> dict:
        return {"in_tasks": list(self.in_tasks), "in_tasks_max_ms": list(self.in_tasks_max_ms),
                "outside_tasks": list(self.between)}


def realtime(seconds: float = 60.0, rate_hz: int = 50, priority: int | None = None) -> dict:
    """A real-time run with a ground station connected over TCP: loop timing, CPU, and the time
    from a CONDITION_YAW leaving the ground station to the first ArrayCommand that acts on it.
    `priority`: the loop's thread under SCHED_FIFO (the ground station's thread stays as it was)."""
    import resource
    import threading
    import time

    from pymavlink import mavutil

    from autopilot.messages import ArrayCommand
    from bridge.harness.emulator import Emulator
    from bridge.mavlink.dialect import mavlink as M

    emu = Emulator(mavlink=["tcpin:127.0.0.1:0"], speedup=1.0, params_file=None,
                   overrides={"autopilot.rate_hz": rate_hz})
    latencies: list[float] = []
    pending: list[float] = []  # send times of CONDITION_YAWs not yet acted on
    fw = emu.firmware
    port_send = fw.port.send
    last_setpoint = [None]

    def send(message, *a, **k):
        if type(message) is ArrayCommand:
            if pending and fw.setpoint_rad != last_setpoint[0]:  # the first rudder command on the new setpoint
                latencies.append(time.perf_counter() - pending.pop(0))
                pending.clear()
            last_setpoint[0] = fw.setpoint_rad
        return port_send(message, *a, **k)

    fw.port.send = send
    stop = threading.Event()

    def ground_station() -> None:
        gcs = mavutil.mavlink_connection(emu.mavlink_address, source_system=255, source_component=190, dialect="all")
        gcs.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        gcs.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0)
        gcs.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        gcs.mav.param_request_list_send(1, 1)
        k = 0
        while not stop.wait(0.5):
            while gcs.recv_match(blocking=False) is not None:
                pass
            k += 1
            if k % 2 == 0:
                gcs.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            if k % 4 == 1 and k > 4:
                pending.append(time.perf_counter())
                gcs.mav.command_long_send(1, 1, M.MAV_CMD_CONDITION_YAW, 0, 10 + 10 * (k // 4 % 2), 0, 0, 0, 0, 0, 0)
        gcs.close()

    t = threading.Thread(target=ground_station, daemon=True)
    cpu0 = time.process_time()
    wall0 = time.perf_counter()
    t.start()
    prio = RealtimePriority(priority)
    try:
        with GcWatch(emu.sim.scheduler) as gc_watch, prio, MachineDuring() as during:
            emu.run(seconds)
    finally:
        stop.set()
        t.join(5)
        emu.close()
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    s = emu.sim.scheduler
    lat = sorted(latencies)
    return {
        "seconds": seconds,
        "rate_hz": rate_hz,
        "tick_period_error_ms": {k: round(v, 4) for k, v in s.tick_period_error.summary_ms().items()
                                 if k in ("p50_ms", "p99_ms", "max_ms")},
        # every tick's start error against its due time: (bucket upper edge [ms], ticks)
        "tick_period_error_histogram": [[round(edge * 1e3, 4), n] for edge, n in s.tick_period_error.buckets()],
        "overruns": s.overruns,
        # the worst tick of the run, not only p99: its start error and the longest tick, when they
        # happened, the control task against its budget, and the collections between ticks
        "loop": s.realtime_summary(),
        # every collection by generation (0, 1, 2), from gc.callbacks: inside a task there should be none
        "gc_collections": gc_watch.summary(),
        "cpu_percent_of_one_core": round(100.0 * cpu / wall, 2),
        "priority": prio.summary(),
        "machine_during_run": during.summary(),
        "command_to_actuator_ms": {
            "samples": len(lat),
            "median": round(1e3 * lat[len(lat) // 2], 3) if lat else None,
            "max": round(1e3 * lat[-1], 3) if lat else None,
            "control_period": round(1e3 / rate_hz, 3),
            "samples_ms": [round(1e3 * x, 3) for x in latencies],
        },
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
    }


def log_download(size_mb: float = 10.0, rate_hz: int = 50, timeout_s: float = 600.0, idle_s: float = 10.0) -> dict:
    """A run of `size_mb` MB downloaded over TCP on loopback by a pymavlink ground station (its own
    process) with the log protocol's retries (MAVProxy's: everything from 0, then what is
    missing), the vehicle in real time: the transfer rate, and the loop's timing while the log
    downloads, beside the same figures for the `idle_s` before it (connected, not downloading)."""
    import hashlib
    import random
    import tempfile
    import threading
    import time


    from bridge.files.runs import RunStore, write_manifest
    from bridge.harness.emulator import Emulator

    with tempfile.TemporaryDirectory(prefix="auvemu-bench-log-") as tmp:
        run = Path(tmp) / "logs" / "run-0001"
        run.mkdir(parents=True)
        write_manifest(run, 0.0, {"note": "bench"})
        (run / "mavlink.tlog").write_bytes(random.Random(7).randbytes(int(size_mb * 1e6)))
        entry = RunStore(run.parent).entries()[0]
        want = hashlib.sha256(RunStore(run.parent).archive(run).read(0, entry.size)).hexdigest()
        emu = Emulator(mavlink=["tcpin:127.0.0.1:0"], speedup=1.0, params_file=None, log_dir=Path(tmp) / "logs",
                       overrides={"autopilot.rate_hz": rate_hz})
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")  # a ground station of its own, as QGC or MAVProxy is
        results = ctx.Queue()
        gs = ctx.Process(target=_log_ground_station, daemon=True,
                         args=(emu.mavlink_address, entry.log_id, entry.size, want, timeout_s, idle_s, results))
        result: dict = {}
        idle: dict = {}
        from autopilot.scheduler import Histogram

        def watch() -> None:
            sched = emu.sim.scheduler
            results.get()  # the download starts: the timing so far is the idle baseline
            idle["tick"], sched.tick_period_error = sched.tick_period_error, Histogram()
            for task, st in sched.table():
                if task.name in ("control", "mavlink_out"):
                    idle[task.name], st.exec_time = st.exec_time, Histogram()
            result.update(results.get())
            emu.stop()

        t = threading.Thread(target=watch, daemon=True)
        cpu0 = time.process_time()
        wall0 = time.perf_counter()
        gs.start()
        t.start()
        try:
            emu.run(timeout_s + 60)
        finally:
            gs.join(10)
            if gs.is_alive():
                gs.terminate()
            t.join(1)
            emu.close()
        wall = time.perf_counter() - wall0
        cpu = time.process_time() - cpu0
    s = emu.sim.scheduler
    return {
        "size_mb": size_mb,
        **result,
        "kbytes_per_s": round(result.get("bytes", 0) / 1e3 / result["seconds"], 1) if result.get("seconds") else None,
        "rate_limit_kbytes_per_s": round(emu.vehicle.bulk.per_tick * rate_hz / 1e3, 1),
        "rate_hz": rate_hz,
        "downloading": {"tick_period_error_ms": _ms3(s.tick_period_error),
                        **{f"{t.name}_exec_ms": _ms3(st.exec_time) for t, st in s.table()
                           if t.name in ("control", "mavlink_out")}},
        "idle_before": {"seconds": idle_s, "tick_period_error_ms": _ms3(idle["tick"]) if idle else None,
                        **{f"{n}_exec_ms": _ms3(idle[n]) for n in ("control", "mavlink_out") if n in idle}},
        "overruns": s.overruns,
        "cpu_percent_of_one_core": round(100.0 * cpu / wall, 2),
    }


def _ms3(h) -> dict:
    return {k: round(v, 4) for k, v in h.summary_ms().items() if k in ("p50_ms", "p99_ms", "max_ms", "count")}


def _log_ground_station(address: str, log_id: int, size: int, want: str, timeout_s: float, idle_s: float,
                        out) -> None:
    """The ground station of `log_download`, in its own process: connected and idle for `idle_s`,
    then MAVProxy's download with retries."""
    import hashlib
    import time

    from pymavlink import mavutil

    from bridge.mavlink.dialect import mavlink as M

    gcs = mavutil.mavlink_connection(address, source_system=255, source_component=190, dialect="all")
    end = time.perf_counter() + idle_s
    while time.perf_counter() < end:
        gcs.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        while gcs.recv_match(blocking=True, timeout=1.0) is not None and time.perf_counter() < end:
            pass
    out.put("start")
    got: dict[int, bytes] = {}
    bins = -(-size // 90)
    t0 = time.perf_counter()
    last = hb = t0
    requests = 1
    gcs.mav.log_request_data_send(1, 1, log_id, 0, 0xFFFFFFFF)
    while len(got) < bins and time.perf_counter() - t0 < timeout_s:
        m = gcs.recv_match(type="LOG_DATA", blocking=True, timeout=0.2)
        now = time.perf_counter()
        if now - hb > 1.0:
            gcs.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = now
        if m is not None and m.count:
            got[m.ofs // 90] = bytes(m.data[:m.count])
            last = now
        elif now - last > 0.7:  # the retry: everything from the first gap on, again
            missing = next(i for i in range(bins) if i not in got)
            gcs.mav.log_request_data_send(1, 1, log_id, missing * 90, 0xFFFFFFFF)
            requests += 1
            last = now
    elapsed = time.perf_counter() - t0
    gcs.mav.log_request_end_send(1, 1)
    data = b"".join(got[k] for k in sorted(got))
    out.put({"bytes": len(data), "seconds": round(elapsed, 2), "requests": requests,
             "complete": hashlib.sha256(data).hexdigest() == want})
    gcs.close()


def startup_to_first_heartbeat(timeout_s: float = 60.0) -> float:
    """Seconds from launching `auvemu run` to its first HEARTBEAT on a UDP ground station."""
    import subprocess
    import sys
    import time

    from bridge.mavlink.dialect import mavlink as M

    sink = _udp_sink()
    sink.setblocking(True)
    sink.settimeout(timeout_s)
    port = sink.getsockname()[1]
    parser = M.MAVLink(None)
    parser.robust_parsing = True
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "bridge.cli", "run", "--quiet", "--params", "none",
                             "--duration", "30", "--mavlink", f"udpout:127.0.0.1:{port}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        while True:
            data = sink.recv(65535)
            if any(m.get_type() == "HEARTBEAT" for m in parser.parse_buffer(data) or []):
                return round(time.perf_counter() - t0, 3)
    finally:
        proc.terminate()
        proc.wait(10)
        sink.close()


# ---- fleets: several vehicles on one clock -------------------------------------------------------

FLEET_SIZES = (1, 10, 50)
FLEET_SIM_S = 10.0
FLEET_REALTIME_VEHICLES = 10
# what a fleet of 10 at 50 Hz with a ground station should hold in real time (docs/fleets.md)
FLEET_REALTIME_TARGETS = {"tick_period_error_p99_ms_max": 1.0, "overruns": 0, "cpu_percent_of_one_core_max": 50.0}


def fleet_lockstep(n: int, sim_s: float, repeats: int, rate_hz: int = 50) -> dict:
    """A fleet of `n` (`auvemu run --vehicles N --lockstep`: each vehicle the full stack, bus and
    MAVLink, its TCP server idle, all sending telemetry to one shared UDP endpoint, drained):
    vehicle-ticks per second, and the CPU per vehicle-tick that it means (flat if the cost per
    vehicle does not grow with the fleet)."""
    from autopilot.scheduler import Task
    from bridge.harness.fleet import Fleet

    rates = []
    for _ in range(repeats):
        sink = _udp_sink()
        try:
            with Fleet(vehicles=n, base_port=0, ground_station=[f"udpout:127.0.0.1:{sink.getsockname()[1]}"],
                       overrides={"autopilot.rate_hz": rate_hz}, keep_log=False) as f:
                got = [0]
                f.add_task(Task("ground_station", rate_hz, lambda t: got.__setitem__(0, got[0] + _drain(sink))))
                f.step(sim_s)
                if got[0] == 0:
                    raise RuntimeError("bench: no telemetry reached the fleet's UDP endpoint")
                s = f.scheduler
                rates.append(n * s.tick / s.wall_time_s)
        finally:
            sink.close()
    vts = statistics.median(rates)
    return {"vehicles": n, "rate_hz": rate_hz, "sim_time_s": sim_s, "runs": repeats,
            "vehicle_ticks_per_s": round(vts, 1), "us_per_vehicle_tick": round(1e6 / vts, 1),
            "realtime_factor": round(vts / n / rate_hz, 2)}


def fleet_realtime(n: int = FLEET_REALTIME_VEHICLES, seconds: float = 60.0, rate_hz: int = 50,
                   priority: int | None = None) -> dict:
    """`n` vehicles in real time at `rate_hz` with a ground station in its own process on the shared
    UDP endpoint (as QGroundControl on 14550: it reads everything, heartbeats, puts every vehicle in
    GUIDED, arms it and sends it a heading in turn): the fleet clock's tick start error, overruns,
    and the CPU of the fleet's process. `priority`: the fleet's loop under SCHED_FIFO (the ground
    station's process, started before, stays at normal priority)."""
    import multiprocessing
    import time

    from bridge.harness.fleet import Fleet

    ctx = multiprocessing.get_context("spawn")
    ports, results, stop = ctx.Queue(), ctx.Queue(), ctx.Event()
    gs = ctx.Process(target=_fleet_ground_station, daemon=True, args=(n, ports, results, stop))
    gs.start()
    try:
        port = ports.get(timeout=60)
        load = [round(x, 2) for x in os.getloadavg()]
        fleet = Fleet(vehicles=n, base_port=0, ground_station=[f"udpout:127.0.0.1:{port}"], speedup=1.0,
                      overrides={"autopilot.rate_hz": rate_hz}, keep_log=False)
        prio = RealtimePriority(priority)
        cpu0, wall0 = time.process_time(), time.perf_counter()
        try:
            with prio, MachineDuring() as during:
                fleet.run(seconds)
        finally:
            wall = time.perf_counter() - wall0
            cpu = time.process_time() - cpu0
            stop.set()
            fleet.close()
        seen = results.get(timeout=30)
    finally:
        gs.join(10)
        if gs.is_alive():
            gs.terminate()
    s = fleet.scheduler
    errors = s.tick_period_error.summary_ms()
    cpu_pct = 100.0 * cpu / wall
    targets = FLEET_REALTIME_TARGETS
    return {
        "vehicles": n, "seconds": seconds, "rate_hz": rate_hz,
        "tick_period_error_ms": {k: round(v, 4) for k, v in errors.items() if k in ("p50_ms", "p99_ms", "max_ms")},
        "tick_period_error_histogram": [[round(edge * 1e3, 4), c] for edge, c in s.tick_period_error.buckets()],
        "late_ticks": s.late_ticks, "task_overruns": fleet.task_overruns, "overruns": fleet.overruns,
        "cpu_percent_of_one_core": round(cpu_pct, 2),
        "priority": prio.summary(),
        "machine_during_run": during.summary(),
        "ground_station": seen,
        "load_average_at_start": load,  # a shared machine: what else ran then
        "targets": targets,
        "targets_met": {"tick_period_error_p99": errors["p99_ms"] <= targets["tick_period_error_p99_ms_max"],
                        "overruns": fleet.overruns <= targets["overruns"],
                        "cpu": cpu_pct <= targets["cpu_percent_of_one_core_max"]},
    }


def _fleet_ground_station(n: int, ports, results, stop) -> None:
    """The ground station of `fleet_realtime`, in its own process: bound like QGroundControl, it
    reads every message, sends a heartbeat a second, and, once it has heard all `n` vehicles, puts
    each in GUIDED, arms it and sends one of them a CONDITION_YAW every half second in turn."""
    import time

    from pymavlink import mavutil

    from bridge.mavlink.dialect import mavlink as M

    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190, dialect="all")
    ports.put(gcs.port.getsockname()[1])
    heard: dict[int, int] = {}
    commanded = False
    hb = nxt = 0.0
    k = 0
    acks = 0
    while not stop.is_set():
        m = gcs.recv_match(blocking=True, timeout=0.05)
        now = time.perf_counter()
        if m is not None and m.get_type() != "BAD_DATA":
            heard[m.get_srcSystem()] = heard.get(m.get_srcSystem(), 0) + 1
            acks += m.get_type() == "COMMAND_ACK" and m.result == M.MAV_RESULT_ACCEPTED
        if now - hb >= 1.0:
            if heard:  # a udpin: connection answers whoever spoke last; until then it has nobody to send to
                gcs.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = now
        if not commanded and len(heard) >= n:
            for sysid in range(1, n + 1):
                gcs.mav.command_long_send(sysid, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0)
                gcs.mav.command_long_send(sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            commanded, nxt = True, now + 1.0
        if commanded and now >= nxt:
            gcs.mav.command_long_send(k % n + 1, 1, M.MAV_CMD_CONDITION_YAW, 0, 10 + 10 * (k // n % 2), 0, 0, 0, 0,
                                      0, 0)
            k, nxt = k + 1, now + 0.5
    results.put({"systems_heard": len(heard), "messages": sum(heard.values()), "commands_accepted": acks,
                 "headings_sent": k})
    gcs.close()
