"""Missions in AUTO: the shipped examples and their expected outcomes, waypoint guidance in a
cross current, and the executor's semantics (holds, until-settled legs, resume, the end)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from autopilot.mission import HeadingLeg, Hold, Mission, SpeedChange, Waypoint
from autopilot.modes import ModeId
from bridge.files import config
from bridge.harness.runner import run_mission
from bridge.harness.sim import Simulation
from conftest import IDEAL_NAV, MISSIONS, UNDER_WAY

SURVEY_LINES = (1, 3, 5, 7)  # the lawnmower's 250 m lines (item numbers); 2, 4, 6 are the 60 m crossings


def waypoints(run) -> dict[int, dict]:
    return {w["item"]: w for w in run.report["waypoints"]}


def test_lawnmower_in_a_cross_current():
    """Issue target: on nps_auv2 in a 0.2 m/s cross current, every waypoint is reached and the
    cross-track error RMS is at most 1 m once on each survey line."""
    run = run_mission(config.load(mission=MISSIONS / "lawnmower.yaml"))
    wps = waypoints(run)
    assert run.finished and all(w["reached"] for w in wps.values())
    for i in SURVEY_LINES:
        assert wps[i]["cross_track_error_rms_on_line_m"] <= 1.0, (i, wps[i])
    assert run.report["plant"] == "nps_auv2"


@pytest.fixture(scope="module")
def realistic_step():
    """realistic_step.yaml as shipped (the NPS AUV II's realistic sensors), and the same mission with
    ideal navigation: what the sensors' noise costs."""
    noisy = run_mission(config.load(mission=MISSIONS / "realistic_step.yaml")).legs[0]
    ideal = run_mission(config.load(mission=MISSIONS / "realistic_step.yaml",
                                    overrides={f"sensors.nav.{k}": v for k, v in IDEAL_NAV.items()})).legs[0]
    return noisy, ideal


def test_realistic_sensors_leave_the_rudder_chattering_free(realistic_step):
    """The navigation issue's targets: a 20° step held 120 s on nps_auv2 with the realistic sensor
    set (MEMS AHRS, DVL, 1 Hz USBL fixes), default parameters. Measured at seed 1 (the planned
    reference and the disturbance feedforward of issue 21): settling 11.72 s, overshoot 0.65 %,
    rudder TV 40.0° against 27.3° with ideal sensors (1.46x; 1.52-1.59x at seeds 2-4, as the
    feedforward passes some of the sensors' noise on; the controller before had 35.7° against
    27.0°, 1.32x), HF share 0.04 %, hold error RMS 0.015°, the filter's heading error RMS 0.026°;
    0.1's fixed blend (EST_GAIN 1) gave TV 1 415° and HF share 5.1 % on the same mission."""
    noisy, ideal = realistic_step
    assert noisy["settling_time_2pct_s"] is not None and noisy["settling_time_2pct_s"] <= 13.0
    assert noisy["overshoot_pct"] <= 2.0
    assert noisy["rudder_total_variation_deg"] <= 1.5 * ideal["rudder_total_variation_deg"]
    assert noisy["rudder_hf_power_share"] <= 0.01
    assert noisy["heading_error_rms_deg"] <= 0.1  # the sensor itself: 0.3° (1σ)
    assert noisy["estimate_heading_error_rms_deg"] <= 0.1
    assert ideal["estimate_heading_error_rms_deg"] <= 0.001  # an ideal sensor: the filter follows it
    # the yaw-rate estimate against a gyro of 0.1 °/s (1σ), measured at seed 1: RMS 0.016 °/s, every
    # sample within 3σ; with the ideal gyro RMS 0.0006 °/s, and no σ to be within
    assert noisy["estimate_yaw_rate_error_rms_dps"] <= 0.05 and noisy["estimate_yaw_rate_within_3sigma"] >= 0.99
    assert ideal["estimate_yaw_rate_error_rms_dps"] <= 0.002 and ideal["estimate_yaw_rate_within_3sigma"] is None


def test_without_the_filter_the_noise_reaches_the_rudder():
    """The same mission on 0.1's estimator (EST_TYPE blend, EST_GAIN 1: the measurement as it is)."""
    legs = run_mission(config.load(mission=MISSIONS / "realistic_step.yaml",
                                   overrides={"autopilot.estimator.type": "blend"})).legs[0]
    assert legs["rudder_total_variation_deg"] > 500.0 and legs["rudder_hf_power_share"] > 0.03


@pytest.mark.parametrize("bias_dps", [0.2, -0.2])
def test_a_gyro_bias_leaves_no_steady_heading_error(bias_dps):
    leg = run_mission(config.load(mission=MISSIONS / "realistic_step.yaml",
                                  overrides={"sensors.nav.yaw_rate_bias_dps": bias_dps})).legs[0]
    assert abs(leg["steady_state_error_deg"]) <= 0.02
    assert leg["heading_error_rms_deg"] <= 0.1


def test_plain_los_would_leave_an_offset_in_the_current():
    """Without crab-angle compensation the same survey sits off its lines: the compensation is
    what the previous test measures."""
    run = run_mission(config.load(mission=MISSIONS / "lawnmower.yaml",
                                  overrides={"autopilot.guidance.crab_compensation": "off"}))
    worst = max(waypoints(run)[i]["cross_track_error_rms_on_line_m"] or 99 for i in SURVEY_LINES)
    assert worst > 2.0


def test_integral_los_removes_the_offset_on_a_long_line():
    """ILOS (GUID_KI) integrates the cross-track error; it starts afresh on each line, so it needs
    a long line to act: on the first one it removes most of plain LOS's offset."""
    def first_line(**ov):
        run = run_mission(config.load(mission=MISSIONS / "lawnmower.yaml", overrides={
            "autopilot.guidance.crab_compensation": "off", **ov}))
        return waypoints(run)[1]["cross_track_error_rms_on_line_m"]

    plain, ilos = first_line(), first_line(**{"autopilot.guidance.integral_gain": 0.8})
    assert ilos < 0.5 * plain


def test_heading_steps_mission():
    run = run_mission(config.load(mission=MISSIONS / "heading_steps.yaml"))
    legs = {m["item"]: m for m in run.legs}
    timed = [i + 1 for i, item in enumerate(run.sim.cfg.mission.items) if isinstance(item, HeadingLeg) and item.hold_s]
    for i in timed:
        assert legs[i]["settling_time_2pct_s"] is not None, legs[i]
        # the vehicle's realistic sensors: the legs after the 90° turns end up to 0.12° off (measured,
        # seeds 1-4: the filter's estimate settles after the turn's model error; 0.05° with ideal sensors)
        assert abs(legs[i]["steady_state_error_deg"]) <= 0.15, legs[i]
        assert legs[i]["overshoot_pct"] <= 5.0, legs[i]
    # the leg held until settled (item 7) has no steady part: no steady-state or hold error
    assert run.sim.cfg.mission.items[6].hold_s is None
    assert legs[7]["steady_state_error_deg"] is None and legs[7]["heading_error_rms_deg"] is None
    # the 90° turns are no faster than the reference's 5°/s (slower once the speed is lower)
    assert max(abs(r) for r in run.columns["yaw_rate_dps"]) <= 5.0 * 1.1
    events = [e.text for e in run.sim.firmware.events]
    assert "Speed 1.40 m/s" in events
    assert any(t.startswith("Mission complete: holding heading 45.0") for t in events)


def test_transit_in_a_cross_current():
    run = run_mission(config.load(mission=MISSIONS / "transit_current.yaml"))
    wps = waypoints(run)
    assert run.finished and all(w["reached"] for w in wps.values())
    assert all(w["cross_track_error_rms_on_line_m"] <= 1.5 for w in wps.values()), wps
    assert all(w["time_to_reach_s"] > 0 for w in wps.values())


def mission_sim(items, **ov) -> Simulation:
    cfg = config.load(overrides={"bus.interface": "memory", **UNDER_WAY, **ov})
    from dataclasses import replace

    sim = Simulation(replace(cfg, mission=Mission(tuple(items))))
    sim.start_mission()
    return sim


def test_heading_leg_until_settled_ends_when_settled():
    sim = mission_sim([HeadingLeg(20.0), Hold(10.0)])
    sim.scheduler.run(until_s=60)
    ex = sim.firmware.mission_executor
    assert 0 in ex.reached_s
    settle_band = sim.params["MIS_SETTLE_DEG"]
    c = sim.recorder.columns()
    t_done = ex.reached_s[0]
    i = int(round(t_done * sim.rate_hz))
    window = slice(i - int(5 * sim.rate_hz), i)
    # the firmware judges its estimate: within the band for MIS_SETTLE_S before
    assert max(abs(h - 20.0) for h in c["est_heading_deg"][window]) <= settle_band
    # and the true heading with it, give or take the filter's error (measured 0.63° at most)
    assert max(abs(h - 20.0) for h in c["heading_deg"][window]) <= settle_band + 0.2
    assert 10 < t_done < 40


def test_speed_change_and_hold():
    sim = mission_sim([SpeedChange(1.2), Hold(30.0)])
    sim.scheduler.run(until_s=200)
    assert sim.firmware.speed_mps == 1.2
    s = sim.board.state
    # the propeller and the hull followed (the NPS AUV II's surge time constant is about 40 s)
    assert s.u == pytest.approx(1.2, abs=0.03)
    assert math.degrees(s.psi) == pytest.approx(0.0, abs=0.5)  # the hold kept the heading


def test_a_speed_change_with_no_speed_keeps_the_speed():
    sim = mission_sim([SpeedChange(1.2), Hold(5.0), SpeedChange(None), Hold(5.0)])
    sim.scheduler.run(until_s=12)
    ex = sim.firmware.mission_executor
    assert ex.finished and sorted(ex.reached_s) == [0, 1, 2, 3]
    assert sim.firmware.speed_mps == 1.2
    assert not any(e.severity == "warning" for e in sim.firmware.events)


def test_leaving_auto_pauses_and_returning_resumes():
    sim = mission_sim([HeadingLeg(10.0, hold_s=40.0), HeadingLeg(30.0, hold_s=40.0)])
    fw = sim.firmware
    sim.scheduler.run(until_s=20)
    assert fw.mission_executor.index == 0
    fw.set_mode(ModeId.GUIDED, 20)
    fw.set_heading(math.radians(-10))
    sim.scheduler.run(until_s=50)
    assert fw.mission_executor.index == 0  # the leg's clock stood still outside AUTO
    fw.set_mode(ModeId.AUTO, 50)
    sim.scheduler.run(until_s=68)
    assert fw.mission_executor.index == 0  # 20 s done before, 18 s now: 2 s to go
    sim.scheduler.run(until_s=72)
    assert fw.mission_executor.index == 1


def test_the_end_holds_the_last_heading():
    sim = mission_sim([HeadingLeg(25.0, hold_s=30.0)])
    sim.scheduler.run(until_s=80)
    fw = sim.firmware
    assert fw.mission_executor.finished and fw.mode == ModeId.AUTO
    # 50 s after the end of a 25° leg; with the vehicle's realistic sensors the heading is 0.056°
    # off there (measured; the filter's tail after the turn), with ideal ones within 0.05°
    assert math.degrees(sim.board.state.psi) == pytest.approx(25.0, abs=0.1)
    assert any(e.text == "Mission complete: holding heading 25.0°" for e in fw.events)


def test_a_leg_that_turns_the_long_way_is_measured_and_logged_as_that_turn():
    """`direction: cw` to 350° from 0°: the metrics follow the 350° turn that was asked for (a
    +350° step, not −10° with an overshoot of 1 799 %), and the log's setpoint, which the plots
    draw, is 350° from the leg's first tick to its end instead of jumping from −10° halfway round."""
    cfg = config.load(overrides={"bus.interface": "memory", **UNDER_WAY})
    from dataclasses import replace

    run = run_mission(replace(cfg, mission=Mission((HeadingLeg(350.0, hold_s=120.0, direction=1),))))
    (leg,) = run.legs
    assert leg["step_deg"] == pytest.approx(350.0)
    assert leg["overshoot_pct"] < 1.0 and leg["settling_time_2pct_s"] < 100.0
    sp = run.columns["setpoint_deg"][run.columns["item"] == 1]
    assert len(sp) == 6000 and set(sp) == {350.0}
    assert max(run.columns["heading_deg"]) == pytest.approx(350.0, abs=1.0)  # it did turn all the way


def test_set_current_item():
    sim = mission_sim([HeadingLeg(10.0, hold_s=100.0), HeadingLeg(-30.0, hold_s=100.0)])
    sim.scheduler.run(until_s=5)
    assert sim.firmware.set_mission_current(1, 5) is None
    sim.scheduler.run(until_s=40)
    assert math.degrees(sim.board.state.psi) == pytest.approx(-30.0, abs=0.5)
    assert sim.firmware.set_mission_current(5, 40) == "item 6 (seq 5) does not exist; the mission has 2 items"


def test_a_mission_report_has_waypoints_in_json(tmp_path):
    import json
    import subprocess
    import sys

    from conftest import ROOT

    png = tmp_path / "t.png"
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "mission", str(MISSIONS / "transit_current.yaml"),
                        "--json", "--plot", str(png)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert {"mission", "controller", "plant", "sim_time_s", "wall_time_s", "legs", "loop", "waypoints",
            "mission_started", "mission_completed", "diverged", "divergence"} == set(out)
    for w in out["waypoints"]:
        assert {"cross_track_error_rms_m", "cross_track_error_max_m", "time_to_reach_s"} <= set(w)
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_waypoints_in_latitude_longitude_and_local_agree():
    """The same point given both ways is the same target."""
    cfg = config.load()
    from autopilot.geo import LocalFrame

    f = LocalFrame(cfg.home_lat_deg, cfg.home_lon_deg)
    lat, lon = f.to_geodetic(120.0, -40.0)
    a = Waypoint(lat_deg=lat, lon_deg=lon).position(f)
    assert a == pytest.approx((120.0, -40.0), abs=1e-6)


def test_box_loop_mission():
    """The soak's mission: every waypoint reached, on each side within 1 m RMS once on the line
    (the last side starts after a hold, from where the vehicle is), and it completes."""
    run = run_mission(config.load(mission=MISSIONS / "box_loop.yaml"))
    wps = waypoints(run)
    assert run.finished and sorted(wps) == [1, 2, 4, 7] and all(w["reached"] for w in wps.values())
    assert all(w["cross_track_error_rms_on_line_m"] <= 1.0 for w in wps.values()), wps
    events = [e.text for e in run.sim.firmware.events]
    assert "Speed 1.40 m/s" in events and "Speed 1.80 m/s" in events


def test_a_speed_change_between_waypoints_keeps_the_line_and_the_wheel_over():
    """Regression: a speed change between two waypoints used to make the next leg start from
    where the vehicle was, and hid the next line from the wheel-over, so the turn overshot."""
    items = [Waypoint(north_m=150, east_m=0, turn="wheel_over"), SpeedChange(1.5),
             Waypoint(north_m=150, east_m=150, turn="wheel_over"), SpeedChange(1.8), Waypoint(north_m=0, east_m=150)]
    sim = mission_sim(items)
    sim.scheduler.run(until_s=400)
    ex = sim.firmware.mission_executor
    assert ex.finished
    assert ex.paths[2].start == pytest.approx((150.0, 0.0)) and ex.paths[4].start == pytest.approx((150.0, 150.0))
    c = sim.recorder.columns()
    assert max(c["north_m"]) < 160.0  # wheel-over before the first corner: no overshoot past it


# ---- fly-over and wheel-over waypoints (autopilot/guidance.py) ------------------------------------

def test_a_waypoint_is_flown_over_before_the_turn_back():
    """The issue's case: north 200 m, then back to (0, 10). The wheel-over turn of 0.1 switched at
    north 100 m (half the line: a 177° course change) and its track never came within 70 m of
    (200, 0), reported reached; flown over, the track passes within its 5 m radius, then turns."""
    run = run_mission(replace(config.load(overrides={"bus.interface": "memory", **UNDER_WAY}), mission=Mission((
        Waypoint(north_m=200, east_m=0), Waypoint(north_m=0, east_m=10)))))
    first, back = run.report["waypoints"]
    assert first["turn"] == "fly_over" and first["radius_m"] == 5.0
    assert first["reached"] and first["closest_approach_m"] <= 1.0  # on its line: measured 0.03 m
    assert max(run.columns["north_m"]) >= 199.0
    assert back["reached"] and back["closest_approach_m"] <= back["radius_m"]


def test_a_waypoint_passed_outside_its_radius_is_reported_missed():
    """A 40 m crossing after a fly-over turn of 26 m radius: the vehicle cannot settle on it and
    passes its end abeam, outside 5 m. The report says NO (reached is the track within the
    radius), a warning line says how close it came, and the vehicle said so in a STATUSTEXT."""
    from bridge.tools.report import summary_lines

    run = run_mission(replace(config.load(overrides={"bus.interface": "memory", **UNDER_WAY}), mission=Mission((
        Waypoint(north_m=100, east_m=0), Waypoint(north_m=100, east_m=40), Waypoint(north_m=0, east_m=40)))))
    corner = run.report["waypoints"][1]
    assert not corner["reached"] and corner["closest_approach_m"] > 5.0 and corner["time_to_reach_s"] is None
    assert (f"warning     item 2 (waypoint) missed: the track came within {corner['closest_approach_m']:.1f} m of "
            "it, outside its 5.0 m radius") in summary_lines(run.report)
    said = [e.text for e in run.sim.firmware.events if e.text.startswith("Item 2: passed")]
    assert len(said) == 1 and said[0].endswith("m from the waypoint, outside its 5 m radius")


def test_wheel_over_is_a_parameter_and_a_waypoints_own_choice_and_never_overrides_an_explicit_radius():
    """GUID_WP_TURN wheel_over turns early at every waypoint without its own `turn`: the 90°
    corner's default radius widens to its wheel-over distance R·tan 45° = U/r (1.8 m/s at 4°/s:
    25.8 m; the speed the firmware measures); an explicit radius_m 8 caps the early turn instead,
    and the waypoint is judged by 8 m; a waypoint's own fly_over wins over the parameter."""
    def corner(**wp):
        items = (Waypoint(north_m=150, east_m=0, **wp), Waypoint(north_m=150, east_m=150))
        run = run_mission(replace(config.load(overrides={"bus.interface": "memory",
                                                         "autopilot.guidance.waypoint_turn": "wheel_over"}),
                                  mission=Mission(items)))
        return run.report["waypoints"][0]

    default = corner()
    assert default["turn"] == "wheel_over" and default["radius_m"] == pytest.approx(1.8 / math.radians(4), rel=0.03)
    assert default["reached"] and default["closest_approach_m"] > 5.0  # it cut the corner
    capped = corner(radius_m=8.0)
    assert capped["turn"] == "wheel_over" and capped["radius_m"] == 8.0 and capped["reached"]
    over = corner(turn="fly_over")
    assert over["turn"] == "fly_over" and over["radius_m"] == 5.0 and over["closest_approach_m"] <= 1.0


def test_the_vehicle_starts_at_rest_unless_its_configuration_says_otherwise():
    """As ArduPilot SITL: at rest, propeller stopped, and a disarmed vehicle stays there (it used to
    start at 1.8 m/s and coast down); initial.surge_mps starts it under way at its trim propeller
    speed; the linear model has no surge dynamics and moves at plant.surge_speed_mps whatever it says."""
    from bridge.api import Emulator

    with Emulator(mavlink=[], params_file=None) as emu:
        s = emu.plant_state
        assert (s.u, s.prop) == (0.0, 0.0)
        emu.step(10.0)
        assert not emu.firmware.armed and emu.plant_state.u == 0.0 and emu.plant_state.north_m == 0.0
    under_way = Simulation(config.load(overrides={"bus.interface": "memory", "initial.surge_mps": 1.8})).board.state
    assert under_way.u == 1.8 and under_way.prop == pytest.approx(1.8 / 0.012)
    linear = Simulation(config.load(overrides={"bus.interface": "memory", "plant.model": "linear",
                                               "initial.surge_mps": 0.0})).board.state
    assert linear.u == 1.8
    # armed from rest, the propeller brings it to the cruise speed (surge time constant about 40 s)
    sim = mission_sim([Hold(200.0)], **{"initial.surge_mps": 0.0})
    sim.scheduler.run(until_s=200)
    assert sim.board.state.u == pytest.approx(1.8, abs=0.05)
