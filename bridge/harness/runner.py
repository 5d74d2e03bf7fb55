"""Run a configured mission in lockstep and report on it (`auvemu mission`, `auvemu compare`)."""

from __future__ import annotations

from dataclasses import dataclass

from autopilot.params import CONTROLLERS, SWITCHING
from bridge.files.config import SimConfig
from bridge.harness.metrics import leg_json, mission_legs, mission_status, null_diverged, waypoint_metrics
from bridge.harness.sim import Progress, Simulation


def controller_label(params) -> str:
    name = CONTROLLERS[params["CTL_TYPE"]]
    if name == "smc_paper":
        return f"{name} ({SWITCHING[params['SMP_SWITCH']]})"
    if name == "hosmc_paper":
        return f"{name} ({SWITCHING[params['HSP_SWITCH']]})"
    return name


@dataclass
class MissionRun:
    report: dict  # the agreed JSON report
    sim: Simulation
    legs: list[dict]  # full metrics, including the step of each leg
    finished: bool = True  # the mission reached its end (not cut by max_duration_s)

    @property
    def columns(self) -> dict:
        return self.sim.recorder.columns()


def run_mission(cfg: SimConfig, *, can_log: str | None = None, bus=None,
                progress: Progress | None = None) -> MissionRun:
    """`progress(now_s, end_s)`, if given, hears how far the run has got (bridge.harness.sim.run_scheduler)."""
    with Simulation(cfg, can_log=can_log, bus=bus) as sim:
        finished = sim.run_mission(progress)
    report, legs = mission_report(sim, cfg)
    return MissionRun(report, sim, legs, finished)


def mission_report(sim: Simulation, cfg: SimConfig) -> tuple[dict, list[dict]]:
    """The agreed report of a run (auvemu mission --json), and the full per-leg metrics."""
    sched = sim.scheduler
    cols = sim.recorder.columns()
    legs = mission_legs(cols, sim.rate_hz, cfg.mission.items, cfg.nav_noise.yaw_rate_noise_dps)
    waypoints = waypoint_metrics(cols, sim.firmware.mission_executor, sim.frame, sim.params)
    status = mission_status(cols, sim.rate_hz, sim.firmware.mission_executor, legs, waypoints)
    divergence = sim.board.diverged
    null_diverged(cols, sim.rate_hz, divergence, legs, waypoints)
    report = {
        "mission": cfg.name,
        "controller": controller_label(sim.params),
        "plant": cfg.plant_name,
        "sim_time_s": sched.now_s,
        "wall_time_s": sched.wall_time_s,
        "legs": [leg_json(m) for m in legs],
        "loop": {"rate_hz": sim.rate_hz, "ticks": sched.tick, "overruns": sched.overruns},
        **status,
        "diverged": divergence is not None,
        "divergence": None if divergence is None else dict(divergence),
    }
    if waypoints:
        report["waypoints"] = waypoints
    return report, legs
