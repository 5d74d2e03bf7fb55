"""`auvemu bench`: lockstep speed of the emulator, layer by layer, as JSON.

Each figure is the median of several runs of the same heading-step scenario (the default `hosmc`
controller at 50 Hz), without logging. Layers: "core" is firmware + plant over the in-memory bus;
"bus" adds DroneCAN: every message serialised to frames on python-can's virtual bus and back,
the whole message set of DESIGN.md at its rates. `codec_us_per_tick` compares our codec's
encode and decode cost per tick with pydronecan's (when it is installed).
The benchmark reads the wall clock only through the scheduler's own timing of its run.
"""

from __future__ import annotations

import os
import platform
import statistics

from bridge import config
from bridge.canbus import parse_bus_spec
from bridge.dronecan.bench_codec import measure_codec
from bridge.sim import Simulation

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
    }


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


def run_bench(quick: bool = False, repeats: int = 5) -> dict:
    repeats = 1 if quick else max(1, repeats)
    sim_s = 5.0 if quick else BENCH_SIM_S
    results = []
    for layers, once in ((["core"], _core_once), (["core", "bus"], _bus_once)):
        for plant in ("linear", "nps_auv2"):
            results.append(measure("+".join(layers) + f"-{plant}", layers, plant, 50, once, repeats, sim_s))
    codec = measure_codec(200 if quick else 2000)
    return {
        "results": results,
        "codec_us_per_tick": {k: None if v is None else round(v, 1) for k, v in codec.items()},
        "machine": machine(),
        "statistic": "median",
        "sim_time_s": sim_s,
    }
