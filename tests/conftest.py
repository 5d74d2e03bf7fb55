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


# The ports a vehicle uses when not told otherwise (TCP 5760 + 10·i for a fleet, UDP 14550 for the
# ground station), as ArduPilot SITL's. The suite runs in parallel (pytest-xdist), so a test that
# binds one of them would collide with another test, or with a vehicle the user runs: they are
# held for the whole session, and such a test fails at once ("address in use") instead of by chance.
DEFAULT_TCP_PORTS = (5760, 5770, 5780)
DEFAULT_UDP_PORTS = (14550,)


@pytest.fixture(scope="session", autouse=True)
def default_ports_held():
    import socket

    held = []
    for kind, ports in ((socket.SOCK_STREAM, DEFAULT_TCP_PORTS), (socket.SOCK_DGRAM, DEFAULT_UDP_PORTS)):
        for port in ports:
            s = socket.socket(socket.AF_INET, kind)
            try:
                s.bind(("127.0.0.1", port))
                if kind == socket.SOCK_STREAM:
                    s.listen(1)
                held.append(s)
            except OSError:  # held already: by another worker of this run, or by a vehicle running here
                s.close()
    yield held
    for s in held:
        s.close()


def ctrl_c_as_in_a_terminal() -> None:
    """Popen's preexec_fn for a child that a test interrupts as a terminal's Ctrl-C does: SIGINT at
    its default. A command a shell starts in the background without job control (a CI runner's
    `cmd &`) inherits SIGINT ignored, and Python, as every POSIX program, then keeps ignoring it;
    a terminal's foreground command never has it ignored."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)
