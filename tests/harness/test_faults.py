"""Fault injection against the whole vehicle, as a ground station sees it: each fault's detection
time (simulated), the action the firmware takes, what the ground station is told (STATUSTEXT,
SYS_STATUS health bits, HEARTBEAT system status), and the recovery.

Documented detection times (autopilot/health.py, autopilot/faults.py, at the default 50 Hz):
a silent or refusing data stream is lost after FS_MISSED = 3 missed periods (servo Status and
navigation every 20 ms: ≤ 0.08 s; ESC Status every 0.1 s: ≤ 0.32 s); a stuck rudder after
RUD_STUCK_S = 1 s of mismatch without movement; a heading jump is refused until NAV_REALIGN_S = 1 s;
the ground-station failsafe fires FS_GCS_TIMEOUT = 5 s after the last heartbeat.
"""

from __future__ import annotations

import math
import re

import pytest

from autopilot.modes import ModeId
from bridge.api import Emulator
from bridge.files.config import ConfigError
from bridge.mavlink.dialect import mavlink as M
from bridge.mavlink.vehicle import ascii_text
from bridge.bus.nodes import NavNoise
from bridge.harness.fixtures import MavClient
from conftest import MISSIONS, UNDER_WAY, FakeWall

TICK = 0.02

BITS = {
    "rudder": M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS,
    "esc": M.MAV_SYS_STATUS_SENSOR_PROPULSION,
    "nav": M.MAV_SYS_STATUS_SENSOR_GPS,
}


@pytest.fixture
def vehicle():
    with Emulator(mavlink=["tcpin:127.0.0.1:0"], overrides=UNDER_WAY) as emu:
        emu.step(0.1)
        c = MavClient(emu)
        assert c.wait("HEARTBEAT") is not None
        yield c
        c.close()


def guided_on_heading(c: MavClient, heading_deg: float = 30.0, settle_s: float = 25.0) -> None:
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, int(ModeId.GUIDED)).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_CONDITION_YAW, heading_deg, 0, 0, 0).result == M.MAV_RESULT_ACCEPTED
    c.step(settle_s)


def event_after(c: MavClient, text: str, t0: float) -> float:
    times = [e.t for e in c.emu.firmware.events if text in e.text and e.t >= t0 - 1e-9]
    assert times, [e.text for e in c.emu.firmware.events]
    return times[0]


class RudderLog:
    """Every tick's rudder command and tick count, from the firmware, while stepping."""

    def __init__(self, c: MavClient) -> None:
        self.c = c
        self.samples: list[tuple[float, float]] = []

    def step(self, seconds: float) -> None:
        fw = self.c.emu.firmware

        def poll():
            self.c.poll()
            self.samples.append((self.c.emu.now_s, fw.status.rudder_cmd_rad))

        self.c.emu.step_until(lambda: False, seconds, poll)

    def between(self, t0: float, t1: float) -> list[float]:
        return [r for t, r in self.samples if t0 - 1e-9 <= t < t1 - 1e-9]

    def assert_sane(self, limit_rad: float) -> None:
        assert self.samples
        assert all(math.isfinite(r) and abs(r) <= limit_rad + 1e-12 for _, r in self.samples)


def sys_status_health(c: MavClient):
    c.mark()
    return c.wait("SYS_STATUS", timeout_s=1.5).onboard_control_sensors_health


# ---- a bus node's data: silent, stuck, frozen, NaN, jumping ------------------------------------

NODE_FAULTS = [
    # (fault, recovery, role, node id, reason on the ground station, detection bound [s])
    ({"node": {"name": "servo", "silent": True}}, {"node": {"name": "servo", "silent": False}},
     "rudder", 20, "no data for 3 periods", 4 * TICK),
    ({"rudder_stuck_deg": 10.0}, {"rudder_stuck_deg": None}, "rudder", 20, "stuck at +10.0°", 1.0 + 2 * TICK),
    ({"node": {"name": "esc", "silent": True}}, {"node": {"name": "esc", "silent": False}},
     "esc", 30, "no data for 3 periods", 0.3 + 2 * TICK),
    ({"node": {"name": "nav", "data_silent": True}}, {"node": {"name": "nav", "data_silent": False}},
     "nav", 40, "no data for 3 periods", 4 * TICK),
    ({"node": {"name": "nav", "frozen": True}}, {"node": {"name": "nav", "frozen": False}},
     "nav", 40, "frozen (the same solution repeated)", 4 * TICK),
    ({"node": {"name": "nav", "nan": True}}, {"node": {"name": "nav", "nan": False}},
     "nav", 40, "non-finite field", 4 * TICK),
]


@pytest.mark.parametrize("fault, recovery, role, node_id, reason, bound_s", NODE_FAULTS,
                         ids=["servo-silent", "servo-stuck", "esc-silent", "nav-silent", "nav-frozen", "nav-nan"])
def test_node_fault_detected_acted_on_told_and_recovered(vehicle, fault, recovery, role, node_id, reason, bound_s):
    c = vehicle
    fw = c.emu.firmware
    guided_on_heading(c)
    assert sys_status_health(c) & BITS[role]
    log = RudderLog(c)
    t0 = c.emu.now_s
    ticks0 = fw.status.ticks
    c.mark()
    c.emu.inject(fault)
    log.step(3.0)

    lost = event_after(c, f"{role} node {node_id} lost: {reason}", t0)
    assert 0 < lost - t0 <= bound_s + 1e-9
    # the action: node failsafe, rudder neutral (FS_NODE_ACTION = 0) from the detection on
    assert set(log.between(lost + TICK, c.emu.now_s)) == {0.0}
    assert fw.status.node_failsafe
    # what the ground station is told
    assert any(ascii_text(f"{role} node {node_id} lost: {reason}") in t for t in c.texts())
    assert not sys_status_health(c) & BITS[role]
    c.mark()
    assert c.wait("HEARTBEAT", timeout_s=1.5).system_status == M.MAV_STATE_CRITICAL

    t1 = c.emu.now_s
    c.emu.inject(recovery)
    log.step(30.0)
    ok = event_after(c, f"{role} node {node_id} OK", t1)
    assert ok - t1 <= 1.0 + 2 * TICK  # the next NodeStatus at the latest
    assert not fw.status.node_failsafe and fw.mode == ModeId.GUIDED and fw.armed
    assert sys_status_health(c) & BITS[role]
    assert c.heading_deg() == pytest.approx(30.0, abs=0.5)  # back on the setpoint
    # throughout: the loop kept its rate, the rudder stayed finite and within its travel
    assert fw.status.ticks - ticks0 == pytest.approx((c.emu.now_s - t0) / TICK, abs=1)
    log.assert_sane(fw.controller.rudder_limit_rad)


def test_a_single_bad_navigation_sample_is_refused_and_counted_without_a_failsafe(vehicle):
    c = vehicle
    fw = c.emu.firmware
    guided_on_heading(c)
    gate = fw.nav_gate
    c.emu.inject({"node": {"name": "nav", "nan": True}})
    c.step(TICK)
    c.emu.inject({"node": {"name": "nav", "nan": False, "heading_offset_deg": 90.0}})
    c.step(TICK)
    c.emu.inject({"node": {"name": "nav", "heading_offset_deg": 0.0}})
    c.step(2.0)
    assert gate.counts["nonfinite"] == 1 and gate.counts["jump"] == 1 and gate.counts["realigned"] == 0
    assert not any("nav node 40 lost" in e.text for e in fw.events)
    assert not fw.status.node_failsafe
    assert c.heading_deg() == pytest.approx(30.0, abs=0.2)


def test_a_persistent_heading_jump_is_refused_then_taken_as_a_realignment(vehicle):
    c = vehicle
    fw = c.emu.firmware
    p = c.emu.params
    guided_on_heading(c)
    truth0 = math.degrees(c.emu.plant_state.psi)
    t0 = c.emu.now_s
    c.mark()
    c.emu.inject({"node": {"name": "nav", "heading_offset_deg": 90.0}})
    c.step(2.0)
    lost = event_after(c, "nav node 40 lost: heading jump refused", t0)
    assert lost - t0 <= 4 * TICK + 1e-9
    assert event_after(c, "Navigation: heading jump of +", t0) - t0 <= TICK + 1e-9
    realigned = event_after(c, "Navigation realigned: heading reset by +", t0)
    assert realigned - t0 == pytest.approx(p["NAV_REALIGN_S"], abs=2 * TICK)
    assert event_after(c, "nav node 40 OK", realigned) - realigned <= TICK + 1e-9
    texts = c.texts()
    # the first refused sample's jump, as the ground station reads it: 90° and the sensor's noise
    jumps = [float(m.group(1)) for t in texts if (m := re.search(r"heading jump of \+(\d+\.\d) deg refused", t))]
    assert jumps and jumps[0] == pytest.approx(90.0, abs=1.0)
    assert any("Navigation realigned" in t for t in texts)
    # the new heading is believed: the vehicle turns until the *reported* heading is the setpoint
    c.step(40.0)
    assert c.heading_deg() == pytest.approx(30.0, abs=0.5)
    assert math.degrees(c.emu.plant_state.psi) - truth0 == pytest.approx(-90.0, abs=1.0)
    assert fw.nav_gate.counts["realigned"] == 1


def test_a_noisy_heading_jump_is_one_episode_not_a_flood(vehicle):
    """Regression: each refused sample's angle made a new message (about 100 STATUSTEXTs a second
    from a noisy sensor), pushing everything else out of the event log."""
    c = vehicle
    fw = c.emu.firmware
    fw.params.set("NAV_REALIGN_S", 10.0)
    c.emu.sim.board.nav.noise = NavNoise(heading_noise_deg=0.5)
    guided_on_heading(c)
    before = fw.events.total
    c.emu.inject({"node": {"name": "nav", "heading_offset_deg": 90.0}})
    c.step(12.0)
    texts = [e.text for e in fw.events][-(fw.events.total - before):]
    assert fw.nav_gate.counts["jump"] > 400  # every sample for 10 s was refused ...
    assert sum(t.startswith("Navigation: heading jump of") for t in texts) == 1  # ... in one message
    assert sum("nav node 40 lost" in t for t in texts) == 1
    assert sum(t.startswith("Navigation realigned") for t in texts) == 1
    assert len(texts) <= 6, texts


def test_the_first_navigation_after_an_outage_is_taken_at_once(vehicle):
    """Regression: after a long outage the estimate's dead-reckoned heading is far from the truth;
    the returning (good) navigation was refused as a jump for NAV_REALIGN_S, prolonging the failsafe."""
    c = vehicle
    fw = c.emu.firmware
    fw.params.set("FS_NODE_ACTION", 1)  # hold the rudder: the vehicle keeps turning blind
    fw.params.set("NAV_REALIGN_S", 10.0)
    guided_on_heading(c, 30.0, settle_s=20.0)
    c.command(M.MAV_CMD_CONDITION_YAW, 120, 0, 0, 0)
    c.step(2.0)
    c.emu.inject({"node": {"name": "nav", "data_silent": True}})
    c.step(30.0)
    t_back = c.emu.now_s
    c.emu.inject({"node": {"name": "nav", "data_silent": False}})
    c.step(1.0)
    ok = event_after(c, "nav node 40 OK", t_back)
    assert ok - t_back <= 2 * TICK + 1e-9  # not NAV_REALIGN_S later
    assert fw.nav_gate.counts["jump"] == 0
    realigned = [e.text for e in fw.events if e.text.startswith("Navigation realigned")]
    assert len(realigned) == 1 and "after 30.0 s without navigation" in realigned[0]
    c.step(40.0)
    assert c.heading_deg() == pytest.approx(120.0, abs=0.5)


def test_a_navigation_sensor_without_timestamps_is_not_frozen():
    """Regression: DroneCAN's timestamp 0 means unknown; a real sensor that sends it had every
    sample after the first refused as frozen."""
    from autopilot.faults import NavGate
    from autopilot.messages import GlobalNavigationSolution

    gate = NavGate(math.radians(30.0), 1.0, 0.06)
    a = GlobalNavigationSolution(timestamp=0, latitude=36.8, longitude=-121.9, orientation_xyzw=(0, 0, 0, 1))
    b = a._replace(latitude=36.80001)
    assert gate.check(a, None, True, 0.0) == ("accept", None)
    assert gate.check(b, 0.0, True, 0.02) == ("accept", None)
    assert gate.check(b, 0.0, True, 0.04) == ("reject", "frozen")  # the same values while moving still are


def test_a_lowered_rudder_limit_keeps_the_servo_scale_and_raises_no_stuck_alarm(vehicle):
    """Regression: RUD_LIMIT_DEG was also the full scale of the UNITLESS command, so lowering it
    from a ground station made the servo go further than commanded and the stuck-rudder watch
    flap (about 20 "stuck" node failsafes in 100 s). The servo's scale is now RUD_SCALE_DEG."""
    c = vehicle
    fw = c.emu.firmware
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, int(ModeId.GUIDED)).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    fw.params.set("RUD_LIMIT_DEG", 12.0)
    log = RudderLog(c)
    for heading in (120, 300, 60):
        c.command(M.MAV_CMD_CONDITION_YAW, heading, 0, 0, 0)
        log.step(35.0)
    assert not any("stuck" in e.text for e in fw.events)
    assert max(abs(r) for _, r in log.samples) == pytest.approx(math.radians(12.0))  # it used the travel
    assert math.degrees(abs(c.emu.sim.board.servo.command_rad)) <= 12.0 + 1e-9  # and the servo went no further
    c.mark()
    c.mav.param_set_send(1, 1, b"RUD_LIMIT_DEG", 30.0, M.MAV_PARAM_TYPE_REAL32)
    assert c.wait("PARAM_VALUE", lambda m: m.param_id == "RUD_LIMIT_DEG").param_value == 12.0
    assert any("beyond the servo's full scale" in t for t in c.texts())


def test_a_fault_event_for_the_wrong_node_is_refused(vehicle):
    with pytest.raises(ConfigError, match=r"events\[0\]\.node\.frozen: True is not allowed for the servo node"):
        vehicle.emu.inject({"node": {"name": "servo", "frozen": True}})
    with pytest.raises(ConfigError, match=r"heading_offset_deg: 400 is out of range"):
        vehicle.emu.inject({"node": {"name": "nav", "heading_offset_deg": 400}})


# ---- the ground-station link -------------------------------------------------------------------

@pytest.mark.parametrize("mode", ["GUIDED", "AUTO"])
def test_gcs_link_lost_while_armed_holds_heading_and_recovers(tmp_path, mode):
    mission = MISSIONS / "heading_steps.yaml" if mode == "AUTO" else None
    with Emulator(mission=mission, overrides=UNDER_WAY, mavlink=["tcpin:127.0.0.1:0"]) as emu:
        emu.step(0.1)
        c = MavClient(emu)
        c.wait("HEARTBEAT")
        fw = emu.firmware
        assert c.command(M.MAV_CMD_DO_SET_MODE, 1, int(ModeId[mode])).result == M.MAV_RESULT_ACCEPTED
        assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        if mode == "GUIDED":
            c.command(M.MAV_CMD_CONDITION_YAW, 45, 0, 0, 0)
        c.step(30.0)
        item = fw.mission_executor.index if mode == "AUTO" else None
        c.heartbeat = False
        last_hb = fw.gcs_last_heartbeat_s
        c.mark()
        c.step(fw.params["FS_GCS_TIMEOUT"] + 3.0)
        lost = event_after(c, "Failsafe: ground station lost", last_hb)
        assert lost - last_hb == pytest.approx(fw.params["FS_GCS_TIMEOUT"], abs=TICK + 1e-9)
        # the action (FS_GCS_ACTION = hold_heading): FAILSAFE mode, holding the heading it had
        assert fw.mode == ModeId.FAILSAFE and fw.armed
        held = fw.status.setpoint_rad
        assert held is not None
        assert c.heading_deg() == pytest.approx(math.degrees(held) % 360, abs=1.0)
        if mode == "AUTO":
            assert fw.mission_executor.index == item  # paused, not advanced
        # told: the ground station hears it when it listens again (the downlink was up all along)
        assert any("Failsafe: ground station lost" in t for t in c.texts())
        c.mark()
        hb = c.wait("HEARTBEAT", timeout_s=1.5)
        assert hb.system_status == M.MAV_STATE_CRITICAL
        # recovery: heartbeats again, back to the mode it was in, the mission where it was
        c.heartbeat = True
        c.mark()
        c.step(1.5)
        assert fw.mode == ModeId[mode] and not fw.gcs_failsafe
        assert any("Failsafe cleared" in t for t in c.texts())
        if mode == "AUTO":
            assert fw.mission_executor.index == item
            c.step(60.0)
            assert fw.mission_executor.index > item  # and it goes on
        c.close()


# ---- the loop missing real time ----------------------------------------------------------------

def test_a_task_over_its_budget_is_reported_and_the_loop_catches_up_without_a_burst():
    from autopilot.scheduler import Task, WallClock

    with Emulator(mavlink=["tcpin:127.0.0.1:0"], overrides=UNDER_WAY, speedup=1.0) as emu:
        wall = FakeWall()
        emu.sim.scheduler.clock = WallClock(1.0, sleep=wall.sleep, now=wall.now)
        starts: list[float] = []
        slow_at = {round(5.0 * 50)}

        def slow(now_s: float) -> None:
            starts.append(wall.t)
            if round(now_s * 50) in slow_at:
                wall.t += 0.1  # this tick's task takes five periods of wall time

        emu.add_task(Task("slow", 50, slow, budget_s=0.005))
        c = MavClient(emu)
        c.wait("HEARTBEAT")
        guided_on_heading(c, 20.0, settle_s=20.0)
        texts = [t for t in c.texts() if t.startswith("Loop behind real time")]
        assert texts == ["Loop behind real time: 1 task overrun, 1 late tick re-anchored; "
                         "slow has taken up to 100.0 ms of its 5.0 ms budget"]
        sched = emu.sim.scheduler
        assert sched.late_ticks == 1 and dict(sched.stats())["slow"]["overruns"] == 1
        k = round(5.0 * 50)
        gaps = [b - a for a, b in zip(starts[k + 1:], starts[k + 2:])]
        assert min(gaps) == pytest.approx(0.02, abs=1e-9)  # re-anchored: no burst of back-to-back ticks
        assert emu.firmware.status.ticks == sched.tick  # no tick skipped in simulated time
        assert c.heading_deg() == pytest.approx(20.0, abs=0.5)
        c.close()


def test_a_slow_tick_in_lockstep_is_not_an_overrun():
    """Budgets are real-time deadlines: in lockstep nothing waits on a slow task, nothing is said."""
    from autopilot.scheduler import Task

    with Emulator(mavlink=["tcpin:127.0.0.1:0"], overrides=UNDER_WAY) as emu:
        wall = FakeWall()
        emu.sim.scheduler.clock.now = wall.now  # the stopwatch the scheduler times its tasks with
        emu.add_task(Task("slow", 50, lambda t: setattr(wall, "t", wall.t + 0.1), budget_s=0.005))
        emu.step(12.0)
        stats = emu.sim.scheduler.stats()["slow"]
        assert stats["runs"] == 600 and stats["exec"]["max_ms"] == pytest.approx(100.0)  # it was slow ...
        assert emu.sim.scheduler.overruns == 0  # ... and that is no overrun in lockstep
        assert not any("Loop behind" in e.text for e in emu.firmware.events)


# ---- logging ------------------------------------------------------------------------------------

def test_a_full_disk_stops_the_logs_not_the_vehicle(tmp_path):
    """/dev/full fails every write with ENOSPC: the CSV log and the tlog stop, the vehicle flies
    on, and says once per log that logging stopped."""
    logs = tmp_path / "logs"
    logs.mkdir()
    for name in ("run.csv", "mavlink.tlog"):
        (logs / name).symlink_to("/dev/full")
    with Emulator(mavlink=["tcpin:127.0.0.1:0"], overrides=UNDER_WAY, log_dir=logs) as emu:
        emu.step(0.1)
        c = MavClient(emu)
        c.wait("HEARTBEAT")
        c.mark()
        guided_on_heading(c, 20.0, settle_s=20.0)
        texts = c.texts()
        for name in ("run.csv", "mavlink.tlog"):
            stopped = [t for t in texts if t.startswith("Logging stopped") and name in t]
            assert len(stopped) == 1 and "No space left on device" in stopped[0]
        assert emu.csv.failed and emu.vehicle.tlog.failed
        assert not sys_status_health(c) & M.MAV_SYS_STATUS_LOGGING
        assert emu.firmware.armed and c.heading_deg() == pytest.approx(20.0, abs=0.5)
        c.close()


def test_an_unwritable_log_directory_still_flies_and_says_so(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with Emulator(mavlink=["tcpin:127.0.0.1:0"], overrides=UNDER_WAY, log_dir=blocker / "logs") as emu:
        c = MavClient(emu)  # connected from the first tick: it hears the message
        c.wait("HEARTBEAT")
        c.step(0.1)
        assert any(t.startswith(f"Logging stopped: {blocker / 'logs'}: cannot create") for t in c.texts()), c.texts()
        # a ground station that connects later sees it in SYS_STATUS: logging present, enabled, unhealthy
        assert M.MAV_SYS_STATUS_LOGGING & c.wait("SYS_STATUS").onboard_control_sensors_enabled
        assert not sys_status_health(c) & M.MAV_SYS_STATUS_LOGGING
        guided_on_heading(c, 10.0, settle_s=15.0)
        assert c.heading_deg() == pytest.approx(10.0, abs=0.5)
        c.close()


def test_working_logs_are_reported_healthy(tmp_path):
    with Emulator(mavlink=["tcpin:127.0.0.1:0"], overrides=UNDER_WAY, log_dir=tmp_path / "logs") as emu:
        c = MavClient(emu)
        c.wait("HEARTBEAT")
        c.step(3.0)
        assert sys_status_health(c) & M.MAV_SYS_STATUS_LOGGING
        assert not any("Logging stopped" in t for t in c.texts())
        c.close()
    assert (tmp_path / "logs" / "run.csv").stat().st_size > 0
