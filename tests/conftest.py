"""Shared helpers: run missions in lockstep with configuration overrides."""

from __future__ import annotations

from pathlib import Path

import pytest

from bridge.files import config
from bridge.harness.runner import MissionRun, run_mission

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "config" / "missions"
PAPER_STEP = MISSIONS / "paper_step.yaml"

# The paper's ideal navigation sensor (the vehicle's default set is realistic: config/vehicles/
# nps_auv2.yaml), for tests of what noise would hide: protocol round trips to a hundredth of a
# degree, the paper's 2 % band of a 2° step
# A vehicle under way at the cruise speed the design model holds at (plant.surge_speed_mps): the
# vehicle starts at rest unless its configuration says so (initial.surge_mps, default 0, as SITL),
# and these tests fly one that is already moving, as the shipped missions do.
UNDER_WAY = {"initial.surge_mps": 1.8}
IDEAL_NAV = {"heading_noise_deg": 0, "yaw_rate_noise_dps": 0, "velocity_noise_mps": 0, "position_noise_m": 0,
             "yaw_rate_bias_dps": 0, "yaw_rate_bias_walk": 0, "heading_resolution_deg": 0,
             "yaw_rate_resolution_dps": 0, "velocity_resolution_mps": 0, "position_resolution_m": 0,
             "position_fix_rate_hz": None}
IDEAL_SENSORS_YAML = "sensors:\n  nav: {" + ", ".join(f"{k}: {'null' if v is None else v}" for k, v in IDEAL_NAV.items()) + "}\n"

# The NPS AUV II's default rudder (docs/plant.md, config/vehicles/nps_auv2.yaml): ±20°, 20°/s, 0.1 s lag
DEFAULT_RUDDER = {"plant.rudder.limit_deg": 20, "plant.rudder.rate_limit_dps": 20, "plant.rudder.lag_s": 0.1}


class FakeWall:
    """A wall clock for paced runs in simulated time: it moves only when the scheduler sleeps
    (each sleep noted in `sleeps`) or a task 'works' by advancing `t` (no real waits)."""

    def __init__(self) -> None:
        self.t = 1000.0
        self.sleeps: list[float] = []

    def now(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.sleeps.append(dt)
        self.t += dt


def run(mission: Path = PAPER_STEP, **overrides) -> MissionRun:
    """Run a mission file with dotted-key overrides written with '__' for '.'."""
    ov = {k.replace("__", "."): v for k, v in overrides.items()}
    return run_mission(config.load(mission=mission, overrides=ov))


def leg(mission: Path = PAPER_STEP, **overrides) -> dict:
    return run(mission, **overrides).legs[0]


@pytest.fixture
def tmp_yaml(tmp_path):
    def write(text: str, name: str = "m.yaml") -> Path:
        p = tmp_path / name
        p.write_text(text)
        return p

    return write
