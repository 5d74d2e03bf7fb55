"""The `auvemu` command as a user runs it: JSON report, plot, CSV log, compare and bench."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import MISSIONS, ROOT

LEG_KEYS = {
    "heading_deg", "settling_time_2pct_s", "settling_time_5pct_s", "settling_time_0p5pct_s", "overshoot_pct",
    "steady_state_error_deg",
    "rudder_total_variation_deg", "rudder_max_deg", "rudder_hf_power_share",
    "heading_error_rms_deg", "rudder_rate_rms_dps", "estimate_heading_error_rms_deg",
    "estimate_yaw_rate_error_rms_dps", "estimate_yaw_rate_within_3sigma",
    "estimate_nis_heading", "estimate_nis_yaw_rate", "estimate_nis_velocity",
    "item", "hold_s", "elapsed_s", "cut_short",  # which item it is, what the run did with the leg (tests/harness/test_report_status.py)
}
REPORT_KEYS = {"mission", "controller", "plant", "sim_time_s", "wall_time_s", "legs", "loop",
               "mission_started", "mission_completed", "diverged", "divergence"}


def auvemu(*args, check=True):
    r = subprocess.run([sys.executable, "-m", "bridge.cli", *map(str, args)], capture_output=True, text=True,
                       cwd=ROOT, timeout=300)
    if check:
        assert r.returncode == 0, r.stderr
    return r


def test_mission_json_is_one_object_with_the_agreed_keys():
    r = auvemu("mission", MISSIONS / "paper_step.yaml", "--json")
    report = json.loads(r.stdout)  # exactly one JSON document on stdout
    assert set(report) == REPORT_KEYS
    assert report["mission"] == "paper_step"
    assert report["controller"] == "hosmc_paper (sat)"
    assert report["plant"] == "linear"
    assert set(report["loop"]) == {"rate_hz", "ticks", "overruns"}
    assert report["loop"]["rate_hz"] == 100
    assert report["sim_time_s"] == pytest.approx(60.0)
    (leg,) = report["legs"]
    assert set(leg) == LEG_KEYS
    assert leg["settling_time_2pct_s"] == pytest.approx(15.15, abs=0.3)
    # a 2° step's 0.5 % is 0.01°: its band is the 0.05° floor, wider than the 2 % band (measured 14.45 s)
    assert leg["settling_time_0p5pct_s"] == pytest.approx(14.45, abs=0.3)


def test_infinite_settling_time_is_null():
    r = auvemu("mission", MISSIONS / "paper_step.yaml", "--controller", "hosmc_paper", "--switching", "sign",
               "--json")
    leg = json.loads(r.stdout)["legs"][0]
    assert leg["settling_time_2pct_s"] is None
    assert "null" in r.stdout


def test_overrides_from_the_command_line():
    r = auvemu("mission", "paper_step", "--controller", "hosmc", "--plant", "nps_auv2", "--rate", "50", "--json")
    report = json.loads(r.stdout)
    assert (report["controller"], report["plant"], report["loop"]["rate_hz"]) == ("hosmc", "nps_auv2", 50)


def test_plot_and_log(tmp_path):
    png, log = tmp_path / "run.png", tmp_path / "run.csv"
    r = auvemu("mission", MISSIONS / "paper_step.yaml", "--plot", png, "--log", log)
    assert "settle 2%" in r.stdout
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    rows = list(csv.DictReader(log.open()))
    assert len(rows) == 6000  # the full-rate log: one row per 100 Hz tick
    assert float(rows[-1]["heading_deg"]) == pytest.approx(2.0, abs=0.01)


def test_same_mission_same_seed_same_csv(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    noisy = tmp_path / "noisy.yaml"  # the vehicle's realistic sensors: noise, biases, a random walk, fixes
    noisy.write_text((MISSIONS / "realistic_step.yaml").read_text().replace("../vehicles/", f"{MISSIONS.parent}/vehicles/")
                     .replace("hold_s: 120", "hold_s: 30"))
    auvemu("mission", noisy, "--log", a)
    auvemu("mission", noisy, "--log", b)
    assert a.read_bytes() == b.read_bytes()
    c = tmp_path / "c.csv"
    other = tmp_path / "other.yaml"
    other.write_text(noisy.read_text().replace("seed: 1", "seed: 2"))
    auvemu("mission", other, "--log", c)
    assert c.read_bytes() != a.read_bytes()


def test_compare_runs_every_controller(tmp_path):
    png = tmp_path / "cmp.png"
    r = auvemu("compare", MISSIONS / "paper_step.yaml", "--json", "--plot", png)
    out = json.loads(r.stdout)
    names = [run["controller"] for run in out["runs"]]
    assert names == ["smc_paper (sign)", "smc_paper (sat)", "hosmc_paper (sign)", "hosmc_paper (sat)", "hosmc"]
    tv = {run["controller"]: run["legs"][0]["rudder_total_variation_deg"] for run in out["runs"]}
    assert tv["hosmc"] < tv["hosmc_paper (sat)"] < tv["smc_paper (sign)"] / 100
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_bench_prints_json_and_writes_its_report(tmp_path):
    r = auvemu("bench", "--quick", "--report", tmp_path / "bench", "--realtime-priority", "1")
    out = json.loads(r.stdout)
    assert json.loads((tmp_path / "bench" / "bench.json").read_text()) == out
    assert (tmp_path / "bench" / "bench.png").read_bytes()[:4] == b"\x89PNG"
    hist = out["realtime"]["tick_period_error_histogram"]
    assert sum(n for _, n in hist) == out["realtime"]["seconds"] * 50 - 1  # every tick after the first
    assert len(out["realtime"]["command_to_actuator_ms"]["samples_ms"]) == out["realtime"]["command_to_actuator_ms"]["samples"]
    assert {"results", "machine", "codec_us_per_tick", "realtime", "startup_to_first_heartbeat_s"} <= set(out)
    for res in out["results"]:
        assert {"name", "plant", "layers", "rate_hz", "ticks", "ticks_per_s", "realtime_factor"} <= set(res)
        assert res["ticks_per_s"] > 0 and res["realtime_factor"] == pytest.approx(res["ticks_per_s"] / 50, rel=0.01)
    assert {r["plant"] for r in out["results"]} == {"linear", "nps_auv2"}
    assert {tuple(r["layers"]) for r in out["results"]} == {("core",), ("core", "bus"), ("core", "bus", "mavlink")}
    rt = out["realtime"]
    assert rt["overruns"] >= 0 and rt["tick_period_error_ms"]["p99_ms"] >= 0 and rt["peak_rss_mb"] > 10
    # the worst tick, not only p99: when it was, the longest tick, the control task's budget, the collector
    loop = rt["loop"]
    assert loop["ticks"] == rt["seconds"] * 50 and loop["overruns"] == rt["overruns"]
    assert loop["worst_start_error_ms"] == pytest.approx(rt["tick_period_error_ms"]["max_ms"], abs=1e-3)
    assert 0 < loop["worst_start_error_at_s"] < rt["seconds"] and 0 <= loop["longest_tick_at_s"] < rt["seconds"]
    assert 0 < loop["longest_tick_ms"] and loop["period_ms"] == 20.0
    assert loop["budgets"]["control"]["budget_ms"] == 10.0 and loop["budgets"]["control"]["max_ms"] > 0
    assert set(loop["gc"]) == {"collections_between_ticks", "max_ms", "forced", "deferred", "startup_collection_ms"}
    assert loop["gc"]["startup_collection_ms"] > 0
    assert rt["gc_collections"]["in_tasks"] == [0, 0, 0]  # gc.callbacks saw none inside a task
    assert rt["gc_collections"]["outside_tasks"][2] >= 1  # the full one before the first tick, at least
    assert out["startup_to_first_heartbeat_s"] > 0
    dl = out["log_download"]  # --quick: half a megabyte, downloaded whole by a ground station process
    assert dl["complete"] and dl["bytes"] >= 500_000 and 0 < dl["kbytes_per_s"] <= dl["rate_limit_kbytes_per_s"]
    assert dl["downloading"]["tick_period_error_ms"]["count"] > 0
    assert out["codec_us_per_tick"]["ours_encode_us"] < out["codec_us_per_tick"]["pydronecan_encode_us"]
    fleet = out["fleet"]  # --quick: fleets of 1 and 3 in lockstep, 3 vehicles in real time
    assert [r["vehicles"] for r in fleet["lockstep"]] == [1, 3]
    for r in fleet["lockstep"]:
        assert r["vehicle_ticks_per_s"] > 0
        assert r["us_per_vehicle_tick"] == pytest.approx(1e6 / r["vehicle_ticks_per_s"], rel=0.01)
    frt = fleet["realtime"]
    assert frt["vehicles"] == 3 and frt["ground_station"]["systems_heard"] == 3
    assert sum(n for _, n in frt["tick_period_error_histogram"]) == frt["seconds"] * 50 - 1
    assert frt["overruns"] == frt["late_ticks"] + frt["task_overruns"] and 0 < frt["cpu_percent_of_one_core"]
    t = frt["targets"]  # each target judged against the run's own figures
    assert frt["targets_met"] == {
        "tick_period_error_p99": frt["tick_period_error_ms"]["p99_ms"] <= t["tick_period_error_p99_ms_max"],
        "overruns": frt["overruns"] == 0, "cpu": frt["cpu_percent_of_one_core"] <= t["cpu_percent_of_one_core_max"]}
    for run in (rt, frt):  # the loops under SCHED_FIFO 1, or why not (without the privilege)
        p = run["priority"]
        assert (p["requested"], p["policy"]) == (1, "SCHED_FIFO") and p["granted"] == (p["reason"] is None)
        during = run["machine_during_run"]  # Linux: from /proc/stat; the run itself kept a CPU busy
        assert during["cpus"] == os.cpu_count() and 0 < during["busy_percent_of_all_cpus"] <= 100
        assert 0 <= during["steal_percent_of_all_cpus"] <= 100
    assert len(out["machine"]["load_average_1_5_15_min"]) == 3
    camp = out["campaign"]  # --quick: 2 paper steps of 5 s through a campaign on 1 and on 2 local workers, once
    assert (camp["runs_per_round"], camp["rounds"]) == (2, 1) and camp["bare_run_s"] > 0 and camp["cores"] >= 1
    for n in (1, 2):
        assert camp[f"workers_{n}"]["runs_per_minute"] > 0 and camp[f"workers_{n}"]["pool_start_s"] > 0
    assert camp["speedup_2_over_1"] == pytest.approx(  # one round: its ratio is the ratio of the medians
        camp["workers_2"]["runs_per_minute"] / camp["workers_1"]["runs_per_minute"], rel=0.01)
    assert camp["overhead_per_run"] > -1 and camp["cpu_overhead_per_run"] > -1


def test_unwritable_output_is_a_one_line_error(tmp_path):
    missing = tmp_path / "no" / "such" / "dir.csv"
    r = auvemu("mission", MISSIONS / "paper_step.yaml", "--log", missing, check=False)
    assert r.returncode == 2  # refused before the run
    assert r.stderr == f"auvemu: error: --log {missing}: no such directory {missing.parent}\n"
    taken = tmp_path / "taken"
    taken.mkdir()
    r = auvemu("mission", MISSIONS / "paper_step.yaml", "--log", taken, check=False)
    assert r.returncode == 2
    assert r.stderr == f"auvemu: error: --log {taken}: is a directory; expected a file name\n"
    # what the pre-check cannot foresee fails at writing, as one line too
    from bridge.files.runlog import write_csv
    from bridge.files.text import OutputError

    with pytest.raises(OutputError, match=rf"^{taken}: cannot write the log: "):
        write_csv(taken, [])


def test_missing_mission_is_a_one_line_error():
    r = auvemu("mission", "no_such_mission", check=False)
    assert r.returncode == 2
    assert r.stderr == ("auvemu: error: no_such_mission: no such mission file, nor a shipped mission; shipped: "
                        "box_loop, heading_steps, lawnmower, paper_step, paper_step_actuator, realistic_step, transit_current\n")
    r = auvemu("mission", "paper_stp", check=False)  # a typo of a shipped name
    assert r.returncode == 2
    assert r.stderr.startswith("auvemu: error: paper_stp: no such mission file, nor a shipped mission; "
                               "did you mean 'paper_step'? shipped: box_loop,")


def test_a_missing_vehicle_file_names_the_mission_and_its_vehicle_key(tmp_path):
    (tmp_path / "m.yaml").write_text("name: m\nvehicle: nosuch.yaml\nitems:\n  - heading: {heading_deg: 5, hold_s: 2}\n")
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "mission", "m.yaml"], capture_output=True, text=True,
                       cwd=tmp_path, timeout=300)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr == "auvemu: error: m.yaml: vehicle: nosuch.yaml: no such file\n"


def test_a_directory_for_a_mission_is_said_to_be_one(tmp_path):
    r = auvemu("mission", tmp_path, check=False)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr == f"auvemu: error: {tmp_path}: is a directory; expected a mission file (.yaml, .plan or WPL)\n"
    (tmp_path / "paper_step").mkdir()  # a shipped mission's name is the shipped mission, a directory of its name aside
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "mission", "paper_step", "--json"], capture_output=True,
                       text=True, cwd=tmp_path, timeout=300)
    assert r.returncode == 0 and json.loads(r.stdout)["mission"] == "paper_step", r.stderr


def test_help_lists_the_commands():
    r = auvemu("--help")
    for cmd in ("mission", "compare", "bench", "params"):
        assert cmd in r.stdout


def test_a_ground_station_mission_file_runs_as_it_is(tmp_path):
    """`auvemu mission` (and `run --mission`) take a QGC .plan or a WPL file as well as YAML."""
    out = {}
    for suffix in (".plan", ".waypoints"):
        f = tmp_path / f"lawn{suffix}"
        auvemu("mission", "convert", MISSIONS / "lawnmower.yaml", f)
        out[suffix] = json.loads(auvemu("mission", f, "--json").stdout)
    for report in out.values():
        assert len(report["waypoints"]) == 7 and all(w["reached"] for w in report["waypoints"])
    assert [w["north_m"] for w in out[".plan"]["waypoints"]] == pytest.approx(
        [w["north_m"] for w in out[".waypoints"]["waypoints"]], abs=0.01)
    bad = tmp_path / "bad.plan"
    bad.write_text("{not json")
    r = auvemu("mission", bad, check=False)
    assert r.returncode == 2 and r.stderr.startswith(f"auvemu: error: {bad}: not JSON") and r.stderr.count("\n") == 1


@pytest.mark.parametrize("rate", [25, 15])
def test_run_at_a_loop_rate_that_ten_does_not_divide(tmp_path, rate):
    """Regression: the console task ran at a fixed 10 Hz, which must divide the loop rate:
    `auvemu run --rate 25` stopped with an internal error."""
    r = auvemu("run", "--rate", rate, "--lockstep", "--duration", "12", "--params", "none", "--mission-store", "none",
               "--mavlink", "udpout:127.0.0.1:9", "--log-dir", tmp_path)
    assert "auvemu: stopped at 12.0 s" in r.stdout and r.stderr == ""
    assert "rudder node 20 OK" in r.stdout  # the console printed the firmware's messages


def test_run_mission_json_and_plot(tmp_path):
    """`auvemu run --mission` reports like `auvemu mission` (issue 5): --json puts the report alone
    on stdout (status lines go to stderr), --plot writes the time and track plots."""
    png = tmp_path / "run.png"
    r = auvemu("run", "--mission", MISSIONS / "paper_step.yaml", "--start", "--lockstep", "--duration", "61",
               "--params", "none", "--mission-store", "none", "--mavlink", "udpout:127.0.0.1:9", "--json",
               "--plot", png)
    report = json.loads(r.stdout)  # exactly one JSON document
    assert report["mission"] == "paper_step" and set(report["legs"][0]) == LEG_KEYS
    assert report["legs"][0]["heading_deg"] == 2.0  # rounded, not 2.0000000000000027
    assert report["legs"][0]["settling_time_2pct_s"] == pytest.approx(15.15, abs=0.5)
    assert "auvemu: stopped at 60.0 s" in r.stderr  # the mission completed (60.01 s) before --duration 61
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("flag", [["--json"], ["--plot", "x.png"]])
def test_run_report_options_need_a_mission(flag):
    r = auvemu("run", "--lockstep", "--duration", "1", "--params", "none", *flag, check=False)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr == f"auvemu: error: {flag[0]} reports on a mission: give --mission FILE too\n"


def test_plot_without_a_suffix_is_written_where_asked(tmp_path):
    """matplotlib appends .png to a name without a suffix; the report said the name as given."""
    out = tmp_path / "figure"
    r = auvemu("mission", MISSIONS / "paper_step.yaml", "--plot", out)
    assert out.read_bytes()[:4] == b"\x89PNG" and not (tmp_path / "figure.png").exists()
    assert f"plot        {out}" in r.stdout


@pytest.mark.parametrize("text", ["name: empty\n", "name: empty\nitems: []\n"])
def test_a_mission_with_nothing_to_run_is_refused(tmp_path, text):
    f = tmp_path / "empty.yaml"
    f.write_text(text)
    r = auvemu("mission", f, check=False)
    assert r.returncode == 2 and r.stdout == "" and r.stderr.count("\n") == 1
    assert r.stderr.startswith(f"auvemu: error: {f}: items: the mission has no items and no duration_s")


def test_a_mission_with_only_a_duration_runs(tmp_path):
    f = tmp_path / "drift.yaml"
    f.write_text("name: drift\nduration_s: 5\n")
    report = json.loads(auvemu("mission", f, "--json").stdout)
    assert report["sim_time_s"] == pytest.approx(5.0) and report["legs"] == []


def test_can_log_on_the_memory_bus_is_refused_before_the_file_is_made(tmp_path):
    log = tmp_path / "frames.log"
    r = auvemu("mission", MISSIONS / "paper_step.yaml", "--can", "memory", "--can-log", log, check=False)
    assert r.returncode == 2
    assert r.stderr == "auvemu: error: --can-log needs a CAN bus; the memory bus has no frames\n"
    assert not log.exists()


def test_a_leg_without_a_step_shows_dashes_not_never(tmp_path):
    f = tmp_path / "hold.yaml"
    f.write_text("name: hold\ninitial: {heading_deg: 30}\nitems:\n  - heading: {heading_deg: 30, hold_s: 20}\n")
    r = auvemu("mission", f)
    row = next(line for line in r.stdout.splitlines() if line.startswith("   1 "))  # item 1
    assert "never" not in row and row.split()[2:5] == ["-", "-", "-"]
    leg = json.loads(auvemu("mission", f, "--json").stdout)["legs"][0]
    assert leg["settling_time_2pct_s"] is None and leg["overshoot_pct"] is None


@pytest.mark.parametrize("args, message", [
    (["run", "--speedup", "0"], "--speedup 0: expected a finite number > 0 of times real time"),
    (["run", "--speedup", "nan"], "--speedup nan: expected a finite number > 0 of times real time"),
    (["run", "--speedup", "-2"], "--speedup -2: expected a finite number > 0 of times real time"),
    (["run", "--duration", "inf"], "--duration inf: expected a finite number > 0 of simulated seconds"),
    (["run", "--duration", "-1"], "--duration -1: expected a finite number > 0 of simulated seconds"),
    (["plant", "--can", "virtual", "--speedup", "0"], "--speedup 0: expected a finite number > 0 of times real time"),
    (["autopilot", "--can", "virtual", "--lockstep", "--wait", "nan"], "--wait nan: expected a finite number > 0"),
    (["bench", "--repeats", "0"], "--repeats 0: expected a finite number > 0 of runs per figure"),
    (["bench", "--realtime", "-1"], "--realtime -1: expected a finite number ≥ 0 of seconds"),
    (["bench", "--log-download", "nan"], "--log-download nan: expected a finite number ≥ 0 of megabytes"),
    (["bench", "--log-download", "-1"], "--log-download -1: expected a finite number ≥ 0 of megabytes (0 skips"),
    (["run", "--realtime-priority", "0"], "--realtime-priority 0: expected an integer 1…99 (SCHED_FIFO priority"),
    (["bench", "--realtime-priority", "100"], "--realtime-priority 100: expected an integer 1…99"),
    (["run", "--lockstep", "--realtime-priority", "20"],
     "--realtime-priority 20 --lockstep: a lockstep run never waits, so under SCHED_FIFO it would hold a core"),
    (["run", "--vehicles", "2", "--lockstep", "--realtime-priority", "20"], "--realtime-priority 20 --lockstep:"),
    (["plant", "--can", "virtual", "--lockstep", "--realtime-priority", "5"], "--realtime-priority 5 --lockstep:"),
])
def test_impossible_numeric_options_are_usage_errors_not_bugs(args, message):
    """Regression: `--speedup 0` and `--duration nan` ended in "internal error" (exit 3), and
    `--duration -1` ran for no time at all and said nothing."""
    r = auvemu(*args, "--params", "none", check=False) if args[0] == "run" else auvemu(*args, check=False)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.startswith(f"auvemu: error: {message}") and r.stderr.count("\n") == 1


@pytest.mark.parametrize("command", ["run", "mission"])
def test_an_output_that_cannot_be_written_is_refused_before_the_run(tmp_path, command):
    out = tmp_path / "no" / "such" / "dir" / "x.png"
    args = (["run", "--mission", MISSIONS / "paper_step.yaml", "--lockstep", "--duration", "5", "--params", "none"]
            if command == "run" else ["mission", MISSIONS / "paper_step.yaml"])
    r = auvemu(*args, "--plot", out, check=False)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr == f"auvemu: error: --plot {out}: no such directory {out.parent}\n"


def test_run_with_an_empty_mission_file_is_refused(tmp_path):
    """Even when the mission store holds a mission: it loads only when no --mission is given."""
    f = tmp_path / "empty.yaml"
    f.write_text("name: empty\n")
    store = tmp_path / "store.plan"
    auvemu("mission", "convert", MISSIONS / "lawnmower.yaml", store)
    r = auvemu("run", "--mission", f, "--lockstep", "--duration", "5", "--params", "none", "--mission-store", store,
               "--mavlink", "udpout:127.0.0.1:9", check=False)
    assert r.returncode == 2 and r.stdout == "" and r.stderr.count("\n") == 1
    assert r.stderr.startswith(f"auvemu: error: {f}: items: the mission has no items")


def test_convert_of_a_waypoint_with_no_latitude_from_home_is_one_line(tmp_path):
    """Ground-station files hold latitude/longitude: 150 km north of a home at 89° is past the pole."""
    src, dst = tmp_path / "pole.yaml", tmp_path / "pole.plan"
    src.write_text("name: pole\nhome: {lat_deg: 89, lon_deg: 0}\nitems:\n  - waypoint: {north_m: 150000, east_m: 0}\n")
    r = auvemu("mission", "convert", src, dst, check=False)
    assert r.returncode == 2 and not dst.exists()
    assert r.stderr == (f"auvemu: error: {src}: items[0]: waypoint north 150000.0 m, east 0.0 m: beyond a pole "
                        f"from home 89, 0; expected a latitude in -90..90 (writing {dst})\n")


def test_the_run_console_shows_the_vehicles_refusals_as_well_as_the_firmwares_events():
    """A newcomer watching `auvemu run` saw "rudder node 20 OK" but not why a ground station's
    PARAM_SET was refused; the console now prints every STATUSTEXT the vehicle sends, once."""
    from bridge.api import Emulator
    from bridge.cli.console import ConsoleFeed
    from bridge.mavlink.dialect import mavlink as M
    from bridge.harness.fixtures import MavClient

    with Emulator(mavlink=["tcpin:127.0.0.1:0"], params_file=None) as emu:
        feed = ConsoleFeed(emu)
        emu.step(0.1)
        first = feed.lines()
        assert any("rudder node 20 OK" in line for line in first)
        c = MavClient(emu)
        c.mav.param_set_send(1, 1, b"HSM_BETA", 500.0, M.MAV_PARAM_TYPE_REAL32)
        c.step(0.1)
        lines = feed.lines()
        (refusal,) = [line for line in lines if "PARAM_SET HSM_BETA refused" in line]
        assert "WARNING" in refusal and "out of range" in refusal
        assert not any("rudder node 20 OK" in line for line in lines)  # each text once
        assert feed.lines() == []
        c.close()


def test_an_existing_writable_file_in_a_read_only_directory_is_a_valid_plot(tmp_path):
    """The pre-check must not refuse what can be written: a plot is written in place."""
    import os

    from bridge.cli.common import UsageError, _writable_output

    ro = tmp_path / "ro"
    ro.mkdir()
    out = ro / "out.png"
    out.write_bytes(b"")
    ro.chmod(0o555)
    try:
        _writable_output(str(out), "--plot")  # in place: fine
        if os.geteuid() != 0:  # root may write anywhere: only an ordinary user sees the refusal
            with pytest.raises(UsageError, match="cannot write in"):
                _writable_output(str(out), "--log", in_place=False)
            with pytest.raises(UsageError, match="cannot write in"):
                _writable_output(str(ro / "new.png"), "--plot")
    finally:
        ro.chmod(0o755)


def paramfile_values(path) -> dict:
    from bridge.files import params as paramfile

    return paramfile.read(path)


def test_params_import_refuses_a_node_id_that_clashes_with_a_default(tmp_path):
    """CAN_SERVO_ID 30 is the ESC's default ID: stored, the vehicle would refuse to start."""
    src, store = tmp_path / "s.parm", tmp_path / "v.parm"
    src.write_text("CAN_SERVO_ID 30\n")
    r = auvemu("params", "import", src, "--params", store, check=False)
    assert r.returncode == 2 and not store.exists() and r.stderr.count("\n") == 1
    assert "CAN_SERVO_ID (autopilot.can.servo_node_id) and CAN_ESC_ID" in r.stderr or \
        "CAN_ESC_ID (autopilot.can.esc_node_id) and CAN_SERVO_ID" in r.stderr
    assert r.stderr.rstrip().endswith("nothing imported")
    src.write_text("CAN_SERVO_ID 30\nCAN_ESC_ID 31\n")  # moving both is fine
    auvemu("params", "import", src, "--params", store)
    assert paramfile_values(store) == {"CAN_SERVO_ID": 30, "CAN_ESC_ID": 31}


def test_convert_onto_its_own_input_is_refused_and_the_file_kept(tmp_path):
    """A conversion keeps the items and home only: written over its input, a YAML mission would
    lose its vehicle, environment, events, autopilot settings and comments."""
    f = tmp_path / "m.yaml"
    text = (MISSIONS / "transit_current.yaml").read_text()
    f.write_text(text)
    r = auvemu("mission", "convert", f, tmp_path / "." / "m.yaml", check=False)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "is the input file" in r.stderr
    assert f.read_text() == text


def _saved_files(tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    files = {logs / "run.csv": "precious run\n", logs / "can.log": "precious frames\n",
             logs / "mavlink.tlog": "precious tlog\n", tmp_path / "keep.parm": "# my notes\nHSM_BETA 1.5\n"}
    for f, text in files.items():
        f.write_text(text)
    return logs, files


def test_a_refused_start_leaves_the_logs_and_parameters_as_they_were(tmp_path):
    """Regression: a run refused for an empty --mission had already emptied run.csv, can.log and
    mavlink.tlog in --log-dir and rewritten the parameter file without its comments."""
    logs, files = _saved_files(tmp_path)
    empty = tmp_path / "empty.yaml"
    empty.write_text("name: empty\n")
    r = auvemu("run", "--mission", empty, "--lockstep", "--duration", "5", "--log-dir", logs,
               "--params", tmp_path / "keep.parm", "--mission-store", "none", "--mavlink", "tcpin:127.0.0.1:0",
               check=False)
    assert r.returncode == 2 and "the mission has no items" in r.stderr
    assert {f: f.read_text() for f in files} == files


def test_a_port_in_use_refuses_the_start_before_any_log_is_opened(tmp_path):
    import socket

    logs, files = _saved_files(tmp_path)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        r = auvemu("run", "--lockstep", "--duration", "5", "--log-dir", logs, "--params", tmp_path / "keep.parm",
                   "--mission-store", "none", "--mavlink", f"tcpin:127.0.0.1:{port}", check=False)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and str(port) in r.stderr
    assert {f: f.read_text() for f in files} == files


@pytest.mark.parametrize("fleet", [False, True])
def test_a_log_dir_that_cannot_hold_the_logs_is_refused_with_exit_2(tmp_path, fleet):
    """Regression: `--log-dir /proc/x` printed `Logging stopped` on the console and ran on, exit 0,
    while --can-log to a missing directory was refused."""
    afile = tmp_path / "afile"
    afile.write_text("not a directory\n")
    run = ["run", "--lockstep", "--duration", "1", "--params", "none", "--mission-store", "none", "--quiet",
           "--mavlink", "udpout:127.0.0.1:9"] + (["--vehicles", "2", "--base-port", "0"] if fleet else [])
    cases = [(afile, f"--log-dir {afile}: is a file; expected a directory for the run's logs"),
             (afile / "sub", f"--log-dir {afile / 'sub'}: cannot be made: {afile} is a file, not a directory")]
    if Path("/proc/self").is_dir():  # Linux: a directory nobody can make, whatever the checks foresee
        cases.append((Path("/proc/auvemu-x"), "--log-dir /proc/auvemu-x" + ("/auv1" if fleet else "") +
                      ": cannot create: No such file or directory"))
    for path, message in cases:
        r = auvemu(*run, "--log-dir", path, check=False)
        assert r.returncode == 2 and r.stdout == "" and r.stderr == f"auvemu: error: {message}\n"
    assert afile.read_text() == "not a directory\n"


def test_a_run_that_changes_no_parameter_leaves_the_file_as_the_user_wrote_it(tmp_path):
    f = tmp_path / "keep.parm"
    f.write_text("# tuned for the tank tests\nHSM_BETA 1.5\n")
    r = auvemu("run", "--lockstep", "--duration", "3", "--params", f, "--mission-store", "none",
               "--mavlink", "udpout:127.0.0.1:9")
    assert "stopped at 3.0 s" in r.stdout
    assert f.read_text() == "# tuned for the tank tests\nHSM_BETA 1.5\n"


def test_params_import_and_export_need_a_real_parameter_file(tmp_path):
    """`--params none` means "no file" for `run`; `params import` used to write a file named none."""
    src = tmp_path / "s.parm"
    src.write_text("HSM_BETA 2\n")
    for action, f in (("import", src), ("export", tmp_path / "out.parm")):
        r = subprocess.run([sys.executable, "-m", "bridge.cli", "params", action, str(f), "--params", "none"],
                           capture_output=True, text=True, cwd=tmp_path, timeout=60)
        assert r.returncode == 2 and r.stderr.startswith(f"auvemu: error: params {action}: --params none names no")
    assert not (tmp_path / "none").exists()


def test_compare_checks_its_plot_before_the_five_runs(tmp_path):
    out = tmp_path / "no" / "x.png"
    r = auvemu("compare", MISSIONS / "paper_step.yaml", "--plot", out, check=False)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr == f"auvemu: error: --plot {out}: no such directory {out.parent}\n"


def test_a_wpl_mission_planned_about_another_home_is_refused_not_run_for_an_hour(tmp_path):
    """A WPL file holds no home: converted from a YAML with home 10, 20, its waypoint is 13 000 km
    from the default home. It used to run for max_duration_s and report NOT finished."""
    src, wpl, home = tmp_path / "h.yaml", tmp_path / "h.waypoints", tmp_path / "home.yaml"
    src.write_text("name: h\nhome: {lat_deg: 10, lon_deg: 20}\nitems:\n  - waypoint: {north_m: 100, east_m: 0}\n")
    auvemu("mission", "convert", src, wpl)
    r = auvemu("mission", wpl, check=False)
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert r.stderr.startswith(f"auvemu: error: {wpl}: items[0].waypoint: 10.0009, 20 is 13,006 km from home "
                               "36.803, -121.88; expected within 200 km")
    home.write_text("home: {lat_deg: 10, lon_deg: 20}\n")
    report = json.loads(auvemu("mission", wpl, "--config", home, "--json").stdout)
    (w,) = report["waypoints"]
    assert w["reached"] and w["north_m"] == pytest.approx(100.0, abs=0.01)


@pytest.mark.parametrize("command", [["mission", MISSIONS / "paper_step.yaml"],
                                     ["plant", "--lockstep", "--duration", "1"]])
def test_a_bus_that_cannot_be_opened_leaves_an_old_frame_log_whole(tmp_path, command):
    """The bus opens first, the frame log after: this machine has no CAN in its kernel, so
    socketcan fails, and the old log must still be there (it was truncated first)."""
    log = tmp_path / "old.asc"
    log.write_text("old frames\n")
    r = auvemu(*command, "--can", "socketcan:vcan77", "--can-log", log, check=False)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "cannot open the bus" in r.stderr
    assert log.read_text() == "old frames\n"


def test_a_stored_mission_planned_about_another_home_does_not_stop_the_start(tmp_path):
    """Regression: a far waypoint uploaded before the reach check existed was stored, and every
    later start was refused. The vehicle now starts without it, says so, and keeps the file."""
    src, store = tmp_path / "far.yaml", tmp_path / "store.plan"
    src.write_text("name: far\nhome: {lat_deg: 10, lon_deg: 20}\nitems:\n  - waypoint: {north_m: 100, east_m: 0}\n")
    auvemu("mission", "convert", src, store)
    before = store.read_bytes()
    r = auvemu("run", "--lockstep", "--duration", "2", "--params", "none", "--mission-store", store,
               "--mavlink", "udpout:127.0.0.1:9")
    assert "auvemu: stopped at 2.0 s" in r.stdout
    assert f"auvemu: warning: {store}: the stored mission is not loaded: waypoint 10.0009, 20 is 13,006 km" in r.stderr
    assert store.read_bytes() == before


def test_a_passphrase_that_is_not_utf8_is_a_usage_error():
    r = auvemu("run", "--lockstep", "--duration", "1", "--params", "none", "--signing-passphrase", "\udcff",
               check=False)
    assert r.returncode == 2 and r.stderr.startswith("auvemu: error: --signing-passphrase: not valid UTF-8")


def test_params_export_all_needs_no_parameter_file(tmp_path):
    out = tmp_path / "all.parm"
    auvemu("params", "export", out, "--all", "--params", "none")
    assert "HSM_BETA" in out.read_text() and not (tmp_path / "none").exists()


def test_the_machine_during_a_real_time_run_is_its_cpu_shares_from_proc_stat(monkeypatch):
    from bridge.tools import bench

    # user, nice, system, idle, iowait, irq, softirq, steal: +100 user, +10 system, +200 idle, +40 steal
    seq = iter([[100, 0, 50, 800, 10, 0, 0, 40], [200, 0, 60, 1000, 10, 0, 0, 80]])
    monkeypatch.setattr(bench, "_cpu_jiffies", lambda: next(seq))
    with bench.MachineDuring() as d:
        pass
    assert d.summary() == {"busy_percent_of_all_cpus": 31.43, "steal_percent_of_all_cpus": 11.43,
                           "cpus": os.cpu_count()}
    monkeypatch.setattr(bench, "_cpu_jiffies", lambda: None)  # not Linux: no /proc/stat
    with bench.MachineDuring() as d:
        pass
    assert d.summary() is None


def test_compare_on_a_waypoint_mission_shows_each_controllers_waypoints(tmp_path):
    """It printed empty leg tables: now each controller's waypoint table, and no table without rows."""
    f = tmp_path / "north.yaml"
    f.write_text("plant: {model: linear}\nitems:\n  - waypoint: {north_m: 120, east_m: 0}\n")
    out = auvemu("compare", f, "--quiet").stdout.splitlines()
    assert out[0] == "mission north on linear, 50 Hz, the mission's navigation sensors"
    assert not any(line.startswith("controller          item settle") for line in out)  # no legs: no leg tables
    rows = [line.split() for line in out if line.split()[-1:] == ["m"] and " 1 " in line]
    names = ["smc_paper (sign)", "smc_paper (sat)", "hosmc_paper (sign)", "hosmc_paper (sat)", "hosmc"]
    assert [" ".join(r[:2]) if r[1].startswith("(") else r[0] for r in rows] == names
    assert all(r[r.index("/") + 3] == "yes" for r in rows)  # closest / radius m, then reached


def test_compare_plots_each_controllers_own_setpoint(monkeypatch):
    """On waypoints each controller's guidance asks for its own heading: each run's setpoint is
    drawn (dashed, in its colour), not the first run's for all."""
    import numpy as np

    from bridge.tools import report

    figs = []
    monkeypatch.setattr(report, "_save", lambda fig, path: figs.append(fig))
    t = np.arange(0.0, 10.0, 0.1)
    runs = [(f"c{i}", {"t_s": t, "heading_deg": t * i, "setpoint_deg": t * i + 1.0, "rudder_cmd_deg": 0 * t,
                       "s": 0 * t}, False) for i in range(3)]
    report.plot_compare("unused.png", runs, "title")
    dashed = [line for line in figs[0].axes[0].lines if line.get_linestyle() == "--"]
    assert [list(line.get_ydata()) for line in dashed] == [list(c["setpoint_deg"]) for _, c, _ in runs]
