"""`auvemu run --vehicles N` and `auvemu run --fleet FILE` as a user runs them: the console (one
line per vehicle, every text with its vehicle's name), one mission report per vehicle with
--json, per-vehicle files, ArduPilot's ports by default, and every refusal in one line before
anything is written."""

from __future__ import annotations

import json
import re

import pytest

from bridge.files import fleet as fleetfile
from conftest import MISSIONS, ROOT
from test_cli import LEG_KEYS, auvemu

QUIET = ("--mavlink", "udpout:127.0.0.1:9", "--base-port", "0")


def pair(tmp_path, mission=MISSIONS / "paper_step.yaml"):
    f = tmp_path / "pair.yaml"
    f.write_text(f"name: pair\nvehicles:\n  - {{name: red, sysid: 4, mission: {mission}}}\n"
                 f"  - {{name: blue, sysid: 7, mission: {mission}, autopilot: {{controller: hosmc}}}}\n")
    return f


def test_a_fleet_file_reports_one_mission_per_vehicle_as_json(tmp_path):
    png = tmp_path / "run-{name}.png"
    r = auvemu("run", "--fleet", pair(tmp_path), "--start", "--lockstep", "--duration", "61", *QUIET,
               "--params", tmp_path / "p-{sysid}.parm", "--mission-store", "none", "--json", "--plot", png)
    out = json.loads(r.stdout)  # exactly one JSON document
    assert out["fleet"] == "pair" and [(v["name"], v["sysid"]) for v in out["vehicles"]] == [("red", 4), ("blue", 7)]
    red, blue = (v["report"] for v in out["vehicles"])
    assert red["mission"] == blue["mission"] == "paper_step"
    assert red["controller"] == "hosmc_paper (sat)" and blue["controller"] == "hosmc"
    assert set(red["legs"][0]) == LEG_KEYS and red["sim_time_s"] == pytest.approx(61.0)
    # the same as `auvemu mission` computes for the first (the second draws other noise: the paper's is ideal)
    alone = json.loads(auvemu("mission", MISSIONS / "paper_step.yaml", "--json").stdout)
    assert red["legs"][0]["settling_time_2pct_s"] == pytest.approx(alone["legs"][0]["settling_time_2pct_s"], abs=0.1)
    assert out["routing"]["no_such_system"] == 0
    for name in ("red", "blue"):
        assert (tmp_path / f"run-{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "auvemu: fleet stopped at 61.0 s" in r.stderr
    assert sorted(p.name for p in tmp_path.glob("p-*.seed")) == ["p-4.parm.seed", "p-7.parm.seed"]


def test_the_console_has_a_line_per_vehicle_and_names_every_text(tmp_path):
    r = auvemu("run", "--vehicles", "3", "--lockstep", "--duration", "12", *QUIET, "--params", "none",
               "--mission-store", "none", "--log-dir", tmp_path / "logs")
    lines = r.stdout.splitlines()
    banner = [line for line in lines if line.startswith("auvemu: vehicle")]
    assert [re.match(r"auvemu: vehicle (auv\d): system (\d), component 1, on tcpin:127\.0\.0\.1:\d+, udpout:127\.0\.0\.1:9$", b).groups()
            for b in banner] == [("auv1", "1"), ("auv2", "2"), ("auv3", "3")]
    assert re.search(r"^auvemu: fleet of 3 \(--vehicles 3\), shared udpout:127\.0\.0\.1:9; lockstep; "
                     r"auvemu \S+ \((git [0-9a-f]{12}|commit unknown)\); Ctrl-C stops$",
                     r.stdout, re.M)
    at_ten = [line for line in lines if re.match(r" +10\.0 s  ", line)]
    assert [line.split()[2] for line in at_ten] == ["auv1", "auv2", "auv3", "fleet"]
    assert all("HEADING_HOLD disarmed" in line for line in at_ten[:3])
    assert "3 vehicles  loop 50 Hz ok" in at_ten[3] and "(1 peer)  dropped 0 (to no system)" in at_ten[3]
    texts = [line for line in lines if re.match(r" +\d+\.\d\d s  ", line)]
    assert texts and all(re.match(r" +\d+\.\d\d s  auv[123] +(INFO|NOTICE|WARNING) ", t) for t in texts)
    assert sorted(t.split()[2] for t in texts if "nav node 40 OK" in t) == ["auv1", "auv2", "auv3"]
    assert sorted(p.name for p in (tmp_path / "logs").iterdir()) == ["auv1", "auv2", "auv3"]


def test_by_default_a_fleet_follows_ardupilots_instances():
    plan = fleetfile.plan(vehicles=3, params="auvemu-{sysid}.parm", mission_store="auvemu-mission-{sysid}.plan")
    assert [(v.name, v.sysid, v.tcp_port, v.params, v.mission_store) for v in plan.vehicles] == [
        ("auv1", 1, 5760, "auvemu-1.parm", "auvemu-mission-1.plan"),
        ("auv2", 2, 5770, "auvemu-2.parm", "auvemu-mission-2.plan"),
        ("auv3", 3, 5780, "auvemu-3.parm", "auvemu-mission-3.plan")]
    assert plan.ground_station == ("udpout:127.0.0.1:14550",)
    assert [int(v.cfg.params["MAV_SYS_ID"]) for v in plan.vehicles] == [1, 2, 3]
    assert fleetfile.plan(vehicles=250).vehicles[-1].tcp_port == 5760 + 2490


@pytest.mark.parametrize("args, message", [
    (["--vehicles", "0"], "--vehicles 0: expected a whole number of vehicles from 1 to 250"),
    (["--vehicles", "251"], "--vehicles 251: expected a whole number of vehicles from 1 to 250"),
    (["--vehicles", "2", "--fleet", "trio"], "--vehicles 2 --fleet trio: give one"),
    (["--fleet", "survey_pair", "--mission", "paper_step"],
     "config/fleets/survey_pair.yaml: --mission paper_step: a fleet file gives each vehicle its mission"),
    (["--fleet", "nowhere"], "--fleet nowhere: no such fleet file, nor a shipped fleet; shipped: survey_pair, trio"),
    (["--base-port", "6000"], "--base-port 6000: applies to a fleet"),
    (["--vehicles", "2", "--base-port", "65530"], "--vehicles 2: base port 65530: vehicle 2 would serve TCP port "
                                                  "65540, beyond 65535"),
    (["--vehicles", "2", "--params", "one.parm"], "--vehicles 2: vehicles auv1 (sysid 1) and auv2 (sysid 2): both "
                                                  "have parameter file one.parm; each vehicle keeps its own parameters"),
    (["--vehicles", "2", "--params", "p-{id}.parm"], "--params p-{id}.parm: {id} is not a field"),
    (["--vehicles", "2", "--can", "mcast:5"], "--vehicles 2: vehicles auv1 (sysid 1) and auv2 (sysid 2): both have "
                                              "CAN channel mcast:5"),
    (["--vehicles", "2", "--json"], "--json reports on missions: no vehicle of --vehicles 2 has one"),
])
def test_a_fleet_that_cannot_start_is_one_line_and_writes_nothing(tmp_path, args, message):
    r = auvemu("run", *args, "--lockstep", "--duration", "1", "--log-dir", tmp_path / "logs", check=False)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.startswith("auvemu: error: ") and r.stderr.count("\n") == 1 and message in r.stderr, r.stderr
    assert not (tmp_path / "logs").exists()
    assert not list(ROOT.glob("auvemu-*.parm*"))  # the defaults would be in the current directory


def test_a_misspelt_top_level_key_of_a_fleet_file_lists_vehicles_and_suggests_it(tmp_path):
    """`vehicles` is a top-level key like the others: listed as allowed, and offered for a near miss."""
    f = tmp_path / "trio.yaml"
    text = (ROOT / "config" / "fleets" / "trio.yaml").read_text()
    assert "\nvehicles:" in text
    f.write_text(text.replace("\nvehicles:", "\nvehicls:"))
    r = auvemu("run", "--fleet", f, "--duration", "1", "--lockstep", "--params", "none", "--mission-store", "none",
               "--log-dir", tmp_path / "logs", check=False)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr == (f"auvemu: error: {f}: vehicls: unknown key (did you mean 'vehicles'?); allowed here: "
                        "name, description, config, base_port, ground_station, vehicles\n")
    assert not (tmp_path / "logs").exists()


def test_a_directory_for_a_fleet_or_a_vehicles_mission_is_said_to_be_one(tmp_path):
    args = ("--duration", "1", "--lockstep", "--params", "none", "--mission-store", "none", "--log-dir", tmp_path / "logs")
    r = auvemu("run", "--fleet", tmp_path, *args, check=False)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr == f"auvemu: error: --fleet {tmp_path}: is a directory; expected a fleet file (.yaml)\n"
    (tmp_path / "m").mkdir()
    f = tmp_path / "f.yaml"
    f.write_text("vehicles:\n  - {name: a, mission: m}\n")
    r = auvemu("run", "--fleet", f, *args, check=False)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr == (f"auvemu: error: {f}: vehicles[0].mission: m: is a directory ({tmp_path / 'm'}); expected "
                        "a mission file (.yaml, .plan or WPL)\n")
    assert not (tmp_path / "logs").exists()


def test_per_vehicle_logs_and_plots_come_from_a_template():
    plan = fleetfile.plan(vehicles=3, bus=None)
    assert all(v.bus.in_process for v in plan.vehicles)
    with pytest.raises(fleetfile.FleetError):
        fleetfile.plan(vehicles=2, can_log="same.log")
    plan = fleetfile.plan(vehicles=2, can_log="can-{name}.log", plot="{sysid}.png")
    assert [(v.can_log, v.plot) for v in plan.vehicles] == [("can-auv1.log", "1.png"), ("can-auv2.log", "2.png")]
