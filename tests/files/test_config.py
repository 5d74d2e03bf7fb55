"""Configuration validation: every class of bad input fails at load with one line naming the file,
the key path, the value and what is allowed — never a traceback."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest

from bridge.files import config
from bridge.files.config import ConfigError
from conftest import MISSIONS, ROOT


def load_error(path) -> str:
    with pytest.raises(ConfigError) as e:
        config.load(mission=path)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(str(path))
    return msg


def test_unknown_key_names_the_path_and_suggests(tmp_yaml):
    p = tmp_yaml("plant:\n  rudder:\n    limit_dge: 25\n")
    msg = load_error(p)
    assert "plant.rudder.limit_dge: unknown key (did you mean 'limit_deg'?)" in msg
    assert "allowed here: limit_deg, rate_limit_dps, lag_s" in msg


def test_unknown_top_level_key(tmp_yaml):
    msg = load_error(tmp_yaml("plants: {model: linear}\n"))
    assert "plants: unknown key (did you mean 'plant'?)" in msg


def test_unknown_autopilot_key(tmp_yaml):
    msg = load_error(tmp_yaml("autopilot:\n  hosmc:\n    betta: 1.0\n"))
    assert "autopilot.hosmc.betta: unknown key (did you mean 'autopilot.hosmc.beta'?)" in msg


def test_wrong_type(tmp_yaml):
    msg = load_error(tmp_yaml("plant:\n  rudder:\n    lag_s: fast\n"))
    assert "plant.rudder.lag_s: 'fast' is not allowed; expected a number in [0, 5] s" in msg


def test_wrong_type_for_a_section(tmp_yaml):
    msg = load_error(tmp_yaml("plant: 3\n"))
    assert "plant: 3 is not allowed; expected a mapping" in msg


def test_out_of_range(tmp_yaml):
    msg = load_error(tmp_yaml("plant:\n  rudder:\n    limit_deg: 90\n"))
    assert "plant.rudder.limit_deg: 90 is out of range; expected a number in [1, 45] deg" in msg


def test_out_of_range_parameter(tmp_yaml):
    msg = load_error(tmp_yaml("autopilot:\n  rate_hz: 1000\n"))
    assert "autopilot.rate_hz: 1000 is out of range; expected an integer in [10, 400] Hz" in msg


def test_bad_enum(tmp_yaml):
    msg = load_error(tmp_yaml("autopilot:\n  controller: pid\n"))
    assert "autopilot.controller: 'pid' is not allowed; expected one of smc_paper (0), hosmc_paper (1), hosmc (2)" in msg


@pytest.mark.parametrize("value", [".nan", ".inf", "true"])
def test_non_finite_and_bool_numbers(tmp_yaml, value):
    msg = load_error(tmp_yaml(f"initial:\n  heading_deg: {value}\n"))
    assert "initial.heading_deg:" in msg and "expected a number in [-360, 360] deg" in msg


def test_bad_rate_ratio(tmp_yaml):
    msg = load_error(tmp_yaml("autopilot: {rate_hz: 100}\nsensors: {esc_status_rate_hz: 30}\n"))
    assert "sensors.esc_status_rate_hz: 30 does not divide the loop rate of 100 Hz; allowed: 100, 50, 25, 20, 10 Hz" in msg


def test_unreadable_file(tmp_path):
    missing = tmp_path / "nope.yaml"
    msg = load_error(missing)
    assert "cannot read" in msg


def test_yaml_syntax_error(tmp_yaml):
    msg = load_error(tmp_yaml("plant: {model: linear\n"))
    assert "YAML syntax error at line" in msg


def test_not_utf8(tmp_path):
    p = tmp_path / "bin.yaml"
    p.write_bytes(b"name: \xff\xfe\n")
    assert "not UTF-8" in load_error(p)


def test_top_level_must_be_a_mapping(tmp_yaml):
    assert "top level is [1, 2]; expected a mapping" in load_error(tmp_yaml("[1, 2]\n"))


def test_safe_loading_refuses_python_tags(tmp_yaml):
    msg = load_error(tmp_yaml("name: !!python/object/apply:os.system ['true']\n"))
    assert "YAML syntax error" in msg


def test_items_need_one_kind_and_complete_fields(tmp_yaml):
    assert "items[0]: needs exactly one of heading, waypoint, speed, hold; got none" in load_error(
        tmp_yaml("items:\n  - {}\n"))
    assert "items[0]: needs exactly one of heading, waypoint, speed, hold; got heading, speed" in load_error(
        tmp_yaml("items:\n  - {heading: {heading_deg: 3}, speed: {speed_mps: 1}}\n"))
    assert "items[0].heading.heading_deg: missing" in load_error(tmp_yaml("items:\n  - heading: {hold_s: 3}\n"))
    assert "items[1].turn: unknown key" in load_error(
        tmp_yaml("items:\n  - heading: {heading_deg: 3, hold_s: 5}\n  - turn: {}\n"))
    assert "items[0].speed.speed_mps: 9 is out of range; expected a number in [0, 3] m/s" in load_error(
        tmp_yaml("items:\n  - speed: {speed_mps: 9}\n"))


def test_waypoints_need_one_position(tmp_yaml):
    assert "give either lat_deg and lon_deg, or north_m and east_m" in load_error(
        tmp_yaml("items:\n  - waypoint: {lat_deg: 36.8, north_m: 10}\n"))
    assert "items[0].waypoint.lon_deg: missing; a waypoint needs both lat_deg and lon_deg" in load_error(
        tmp_yaml("items:\n  - waypoint: {lat_deg: 36.8}\n"))
    assert "items[0].waypoint.lat_deg: .nan" not in load_error(
        tmp_yaml("items:\n  - waypoint: {lat_deg: .nan, lon_deg: 3}\n"))
    assert "items[0].waypoint.lat_deg: nan is not allowed" in load_error(
        tmp_yaml("items:\n  - waypoint: {lat_deg: .nan, lon_deg: 3}\n"))


def test_events_are_checked(tmp_yaml):
    assert "events[0].at_s: missing" in load_error(tmp_yaml("events:\n  - {yaw_moment_Nm: 5}\n"))
    assert "events[0].current.speed_mps: 9 is out of range" in load_error(
        tmp_yaml("events:\n  - {at_s: 1, current: {speed_mps: 9}}\n"))


def test_vehicle_file_errors_name_the_vehicle_file(tmp_path):
    (tmp_path / "v.yaml").write_text("plant:\n  rudder: {limit_deg: 0}\n")
    m = tmp_path / "m.yaml"
    m.write_text("vehicle: v.yaml\n")
    with pytest.raises(ConfigError, match=r"v\.yaml: plant\.rudder\.limit_deg: 0 is out of range"):
        config.load(mission=m)


def test_a_vehicle_file_that_cannot_be_opened_is_the_error_of_the_file_naming_it(tmp_path):
    """The mission's line, its `vehicle:` key and value, and where a relative name was looked for."""
    m = tmp_path / "m.yaml"
    m.write_text("vehicle: nosuch.yaml\n")
    with pytest.raises(ConfigError) as e:
        config.load(mission=m)
    assert str(e.value) == f"{m}: vehicle: nosuch.yaml: no such file ({tmp_path / 'nosuch.yaml'})"
    (tmp_path / "vdir").mkdir()
    m.write_text("vehicle: vdir\n")
    with pytest.raises(ConfigError) as e:
        config.load(mission=m)
    assert str(e.value) == f"{m}: vehicle: vdir: is a directory ({tmp_path / 'vdir'}); expected a vehicle file (YAML)"
    m.write_text('vehicle: "a\\0b.yaml"\n')
    with pytest.raises(ConfigError) as e:
        config.load(mission=m)
    assert str(e.value) == f"{m}: vehicle: 'a\\x00b.yaml': a file name cannot hold a NUL byte"
    m.write_text("name: m\n")
    with pytest.raises(ConfigError) as e:  # the command line's, and an absolute name as it is
        config.load(config=m, overrides={"vehicle": str(tmp_path / "gone.yaml")})
    assert str(e.value) == f"command line: vehicle: {tmp_path / 'gone.yaml'}: no such file"


def test_command_line_overrides_are_validated():
    with pytest.raises(ConfigError, match=r"^command line: autopilot.rate_hz: 5 is out of range"):
        config.load(mission=MISSIONS / "paper_step.yaml", overrides={"autopilot.rate_hz": 5})


def test_default_yaml_equals_the_embedded_defaults():
    assert config.load(config=ROOT / "config" / "default.yaml") == config.load()


def test_vehicle_file_restates_the_builtin_nps_auv2():
    m = config.load()
    v = config.assemble([config.load_layer(ROOT / "config" / "vehicles" / "nps_auv2.yaml")])
    assert v.plant == m.plant


def test_paper_step_is_the_papers_case():
    c = config.load(mission=MISSIONS / "paper_step.yaml")
    assert c.plant_name == "linear"
    assert c.plant.rudder.limit_rad == pytest.approx(math.radians(30))
    assert c.plant.rudder.rate_limit_radps == math.inf and c.plant.rudder.lag_s == 0.0
    assert c.initial.heading_rad == 0.0
    assert [(round(math.degrees(i.heading_rad), 9), i.hold_s) for i in c.mission.items] == [(2.0, 60.0)]
    assert c.params["RUD_LIMIT_DEG"] == 30  # the firmware's UNITLESS full scale follows the servo


def test_cli_prints_one_line_and_exits_2(tmp_yaml):
    p = tmp_yaml("plant:\n  rudder:\n    limit_deg: 90\n")
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "mission", str(p)], capture_output=True, text=True,
                       cwd=ROOT)
    assert r.returncode == 2
    assert r.stdout == ""
    assert r.stderr.count("\n") == 1
    assert r.stderr.startswith(f"auvemu: error: {p}: plant.rudder.limit_deg: 90 is out of range")


def test_clashing_node_ids_are_refused_naming_both(tmp_yaml):
    msg = load_error(tmp_yaml("autopilot:\n  can: {servo_node_id: 25, esc_node_id: 25}\n"))
    assert ("autopilot: the parameters do not work together: CAN_SERVO_ID (autopilot.can.servo_node_id) and "
            "CAN_ESC_ID (autopilot.can.esc_node_id) are both 25; every node on the bus needs its own node ID") in msg


def test_nps_auv2_model_error_keys_reach_the_hull(tmp_yaml):
    from plant.nps_auv2 import NpsAuv2Hull

    p = tmp_yaml("plant:\n  model: nps_auv2\n  nps_auv2:\n    mass_kg: 6000\n    Iz_kgm2: 14000\n"
                 "    scale: {all: 0.9, N_r: 1.25}\n")
    hull = config.load(mission=p).plant.hull
    base = NpsAuv2Hull()
    assert (hull.mass_kg, hull.Iz_kgm2) == (6000.0, 14000.0)
    assert hull.N_r == base.N_r * 0.9 * 1.25 and hull.Y_v == base.Y_v * 0.9
    assert config.load().plant.hull == base  # the defaults are Healey & Lienard's


@pytest.mark.parametrize("text, expect", [
    ("plant:\n  nps_auv2:\n    scale: {N_r: 11}\n", "plant.nps_auv2.scale.N_r: 11 is out of range; expected a number in [0, 10]"),
    ("plant:\n  nps_auv2:\n    scale: {Nr: 1}\n", "plant.nps_auv2.scale.Nr: unknown key (did you mean 'N_r'?)"),
    ("plant:\n  nps_auv2:\n    mass_kg: -5\n", "plant.nps_auv2.mass_kg: -5 is out of range; expected a number in [100, 1e+06] kg"),
    ("plant:\n  nps_auv2:\n    mass_kg: 100\n    Iz_kgm2: 10\n    scale: {Y_vdot: 0, N_rdot: 0, Y_rdot: 10, N_vdot: 10}\n",
     "plant.nps_auv2: the mass matrix is not physical"),
])
def test_nps_auv2_model_error_keys_are_validated(tmp_yaml, text, expect):
    p = tmp_yaml(text)
    assert expect in load_error(p)


@pytest.mark.parametrize("name", [*sorted(p.name for p in MISSIONS.glob("*.yaml")), "../default.yaml"])
def test_a_standalone_mapping_configures_what_its_layers_do(name):
    """config.standalone: every shipped mission (and the default configuration) as one mapping
    needing no vehicle file, written as YAML and read back, assembles to the same SimConfig."""
    import yaml

    from bridge.files.yamlio import StrictDumper, StrictLoader

    layers = [config.load_mission_layer(MISSIONS / name)]
    mapping = config.standalone(layers)
    assert mapping["vehicle"] == ""
    text = yaml.dump(mapping, Dumper=StrictDumper, sort_keys=False, allow_unicode=True)
    back = config.assemble([config.check_layer(yaml.load(text, Loader=StrictLoader), "standalone")])
    assert back == config.assemble(layers)
