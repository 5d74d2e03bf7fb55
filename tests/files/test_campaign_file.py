"""Campaign files (bridge/files/campaign.py): every class of bad input is one line naming the file,
the key path, the value and what is allowed, before anything runs; the draws follow from the seed
alone (the same cases whatever runs them), Latin hypercube draws are stratified, and a case is the
base mission with its overrides, as one stand-alone mission."""

from __future__ import annotations

import math

import pytest

from bridge.files import campaign as C
from bridge.files import config
from bridge.files.config import ConfigError
from bridge.harness.metrics import LEG_KEYS, WAYPOINT_KEYS
from conftest import MISSIONS, ROOT

METRICS = {"leg": LEG_KEYS, "wp": WAYPOINT_KEYS}
STEP = f"mission: {MISSIONS / 'paper_step.yaml'}\n"


def load(tmp_yaml, text: str, **kw) -> C.Campaign:
    return C.load(tmp_yaml(text, "c.yaml"), METRICS, **kw)


def error(tmp_yaml, text: str) -> str:
    p = tmp_yaml(text, "c.yaml")
    with pytest.raises(ConfigError) as e:
        C.load(p, METRICS)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(str(p)), msg
    return msg


@pytest.mark.parametrize("text, expect", [
    # unknown keys and paths
    (STEP + "samplez: 3\n", "samplez: unknown key (did you mean 'samples'?)"),
    (STEP + "vary:\n  plant.rudder.limit_dge: {uniform: [10, 20]}\nsamples: 2\n",
     "vary.plant.rudder.limit_dge: unknown key (did you mean 'limit_deg'?); allowed here: limit_deg, rate_limit_dps, lag_s"),
    (STEP + "vary:\n  autopilot.hosmc.betta: {uniform: [0.5, 1]}\nsamples: 2\n",
     "vary.autopilot.hosmc.betta: unknown key (did you mean 'autopilot.hosmc.beta'?)"),
    (STEP + "vary:\n  plant.rudder: {uniform: [10, 20]}\nsamples: 2\n",
     "vary.plant.rudder: a section, not a key; expected one of its keys: plant.rudder.limit_deg"),
    (STEP + "vary:\n  items[3].heading.heading_deg: {uniform: [1, 5]}\nsamples: 2\n",
     "vary.items[3].heading.heading_deg: the mission 'paper_step' has 1 items; expected an index below 1"),
    (STEP + "vary:\n  items[0].waypoint.north_m: {uniform: [1, 5]}\nsamples: 2\n",
     "vary.items[0].waypoint.north_m: items[0] of the mission 'paper_step' is a heading, not a waypoint"),
    (STEP + "vary:\n  vehicle: {choice: [a.yaml]}\nsamples: 2\n", "vary.vehicle: cannot be varied or set"),
    (STEP + "vary:\n  autopilot.param_table_version: {grid: [1, 2]}\n",
     "vary.autopilot.param_table_version: SYS_PARAM_VER is read-only"),
    # distributions
    (STEP + "vary:\n  plant.rudder.limit_deg: {uniform: [25, 15]}\nsamples: 2\n",
     "vary.plant.rudder.limit_deg.uniform: [25, 15]: lo 25 is above hi 15; expected [lo, hi] with lo ≤ hi"),
    (STEP + "vary:\n  plant.rudder.limit_deg: {uniform: [10, 90]}\nsamples: 2\n",
     "vary.plant.rudder.limit_deg.uniform: hi: 90.0 is out of range; expected a number in [1, 45] deg"),
    (STEP + "vary:\n  plant.rudder.limit_deg: {uniform: [10]}\nsamples: 2\n",
     "vary.plant.rudder.limit_deg.uniform: [10] is not allowed; expected [lo, hi], two numbers"),
    (STEP + "vary:\n  plant.linear.b1: {scale: [0.5, 100]}\nsamples: 2\n",
     "vary.plant.linear.b1.scale: the factor 100 makes 0.145 × 100 = 14.5 in the mission 'paper_step'; expected a "
     "number in [-10, 10]"),
    (STEP + "vary:\n  plant.linear.b1: {gaussian: [0, 1]}\nsamples: 2\n",
     "vary.plant.linear.b1.gaussian: unknown key; allowed here: uniform, normal, scale, choice, grid"),
    (STEP + "vary:\n  plant.linear.b1: {uniform: [0, 1], grid: [1]}\nsamples: 2\n",
     "vary.plant.linear.b1: uniform, grid is not a distribution; expected exactly one of uniform, normal, scale"),
    (STEP + "vary:\n  plant.linear.b1: {normal: {mean: 0.1}}\nsamples: 2\n",
     "vary.plant.linear.b1.normal.sd: missing; expected a number in [0, inf]"),
    (STEP + "vary:\n  plant.rudder.lag_s: {normal: {mean: 0.1, sd: 0.5}}\nsamples: 50\n",
     "vary.plant.rudder.lag_s.normal: sample"),
    (STEP + "vary:\n  plant.model: {uniform: [0, 1]}\nsamples: 2\n",
     "vary.plant.model.uniform: uniform draws numbers, and this key takes one of linear, nps_auv2; use choice or grid"),
    (STEP + "vary:\n  plant.model: {grid: [linear, cubic]}\n",
     "vary.plant.model.grid[1]: 'cubic' is not allowed; expected one of linear, nps_auv2"),
    (STEP + "vary:\n  plant.model: {grid: [linear, linear]}\n", "vary.plant.model.grid[1]: 'linear' is listed twice"),
    (STEP + "vary:\n  autopilot.controller: {choice: [hosmc, pid]}\nsamples: 2\n",
     "vary.autopilot.controller.choice[1]: 'pid' is not allowed; expected one of smc_paper (0), hosmc_paper (1), hosmc (2)"),
    (STEP + "vary:\n  plant.rudder.rate_limit_dps: {scale: [0.5, 2]}\nsamples: 2\n",
     "vary.plant.rudder.rate_limit_dps.scale: the mission 'paper_step' has plant.rudder.rate_limit_dps: null"),
    (STEP + "vary:\n  seed: {uniform: [0.2, 0.7]}\nsamples: 2\n", "vary.seed.uniform: [0.2, 0.7] holds no whole number"),
    # samples
    (STEP + "vary:\n  plant.linear.b1: {scale: [0.5, 1.5]}\nsamples: 0\n",
     "samples: 0 is out of range; expected an integer in [1, 1000000]"),
    (STEP + "vary:\n  plant.linear.b1: {scale: [0.5, 1.5]}\n", "samples: missing; vary draws plant.linear.b1 at random"),
    (STEP + "vary:\n  autopilot.rate_hz: {grid: [50, 100]}\nsamples: 4\n",
     "samples: 4: vary has no random distribution (only grid)"),
    # set
    (STEP + "set:\n  plant.rudder.limit_deg: 60\n", "set.plant.rudder.limit_deg: 60 is out of range; expected a number in [1, 45] deg"),
    (STEP + "set:\n  plant.rudder.limit_deg: 20\nvary:\n  plant.rudder.limit_deg: {grid: [10, 20]}\n",
     "vary.plant.rudder.limit_deg: also in set:; a key is either set or varied"),
    # require
    (STEP + "vary:\n  autopilot.rate_hz: {grid: [50, 100]}\nrequire: [settling_time_3pct_s <= 14]\n",
     "require[0]: 'settling_time_3pct_s <= 14': unknown metric 'settling_time_3pct_s' (did you mean 'settling_time_"),
    (STEP + "vary:\n  autopilot.rate_hz: {grid: [50, 100]}\nrequire: [settling_time_2pct_s is small]\n",
     "require[0]: 'settling_time_2pct_s is small' is not a criterion ('is' is not one of <=, <, >=, >); expected "
     "'METRIC OP NUMBER'"),
    (STEP + "vary:\n  autopilot.rate_hz: {grid: [50, 100]}\nrequire: ['p150(overshoot_pct) <= 2']\n",
     "require[0]: 'p150(overshoot_pct) <= 2': p150: expected a percentile p0 to p100"),
    (STEP + "vary:\n  autopilot.rate_hz: {grid: [50, 100]}\nrequire: ['leg2.overshoot_pct <= 2']\n",
     "require[0]: 'leg2.overshoot_pct <= 2': leg2: item 2 is no mission's heading leg (N is the item's number); "
     "expected one of leg1"),
    (STEP + "vary:\n  autopilot.rate_hz: {grid: [50, 100]}\nrequire: ['reached >= 1']\n",
     "require[0]: 'reached >= 1': reached is a metric of waypoints, and the missions have none"),
    (STEP + "vary:\n  autopilot.rate_hz: {grid: [50, 100]}\nrequire: settling_time_2pct_s <= 14\n",
     "require: 'settling_time_2pct_s <= 14' is not allowed; expected a list of criteria"),
    # the base mission
    ("vary:\n  autopilot.rate_hz: {grid: [50, 100]}\n", "mission: missing; expected the base mission"),
    ("mission: nowhere.yaml\n", "mission: 'nowhere.yaml': no such mission file"),
    ("mission: {items: [{heading: {heading_deg: 500}}]}\n", "items[0].heading.heading_deg: 500 is out of range"),
    ("mission: {plant: {model: linear}}\n", "mission: the mission has no items and no duration_s"),
    ("mission: [{name: a, items: [{hold: {hold_s: 5}}]}, {name: a, items: [{hold: {hold_s: 6}}]}]\n",
     "mission: two base missions are named 'a'"),
    ("mission: 5\n", "mission: 5 is not allowed; expected a mission file's path or an inline mission mapping"),
])
def test_bad_campaign_files_get_one_line_before_anything_runs(tmp_yaml, text, expect):
    assert expect in error(tmp_yaml, text)


def test_a_yaml_syntax_error_names_the_campaign_file(tmp_yaml):
    assert "YAML syntax error" in error(tmp_yaml, "vary: {a: [\n")


def test_samples_on_the_command_line_are_checked_like_the_file(tmp_yaml):
    p = tmp_yaml(STEP + "vary:\n  plant.linear.b1: {scale: [0.5, 1.5]}\nsamples: 3\n", "c.yaml")
    with pytest.raises(ConfigError, match=r"^--samples 0 is out of range; expected an integer in \[1, 1000000\]$"):
        C.load(p, METRICS, samples=0)
    assert C.load(p, METRICS, samples=7).size == 7


def test_the_draws_follow_from_the_seed_and_a_larger_random_campaign_extends_a_smaller_one(tmp_yaml):
    text = STEP + ("vary:\n  plant.linear.b1: {scale: [0.5, 1.5]}\n  environment.yaw_moment_Nm: {uniform: [-5, 5]}\n"
                   "  seed: {uniform: [0, 100]}\nsamples: 20\nseed: 3\n")
    a = list(load(tmp_yaml, text).cases())
    b = list(load(tmp_yaml, text).cases())
    more = list(load(tmp_yaml, text, samples=40).cases())
    other = list(load(tmp_yaml, text.replace("seed: 3", "seed: 4")).cases())
    assert a == b and more[:20] == a and len({c.case_id for c in more}) == 40
    assert [c.inputs for c in other] != [c.inputs for c in a]
    b1 = [c.inputs["plant.linear.b1"] for c in more]
    assert all(0.145 * 0.5 <= x <= 0.145 * 1.5 for x in b1)
    assert all(isinstance(c.inputs["seed"], int) and 0 <= c.inputs["seed"] <= 100 for c in more)
    # the identity decides the results directory: the same with more samples, not with another seed
    assert load(tmp_yaml, text).identity == load(tmp_yaml, text, samples=40).identity
    assert load(tmp_yaml, text).identity != load(tmp_yaml, text.replace("seed: 3", "seed: 4")).identity
    assert load(tmp_yaml, text + "require: [overshoot_pct <= 5]\n").identity == load(tmp_yaml, text).identity


def test_latin_hypercube_draws_are_stratified(tmp_yaml):
    """Each variable's samples fall one in each of the N equal strata of its range."""
    n = 25
    text = STEP + (f"vary:\n  plant.linear.a11: {{uniform: [-0.3, -0.1]}}\n  environment.yaw_moment_Nm: "
                   f"{{uniform: [0, 100]}}\nsamples: {n}\nsampling: latin_hypercube\nseed: 9\n")
    cases = list(load(tmp_yaml, text).cases())
    for path, lo, hi in (("plant.linear.a11", -0.3, -0.1), ("environment.yaw_moment_Nm", 0.0, 100.0)):
        strata = sorted(math.floor((c.inputs[path] - lo) / (hi - lo) * n) for c in cases)
        assert strata == list(range(n)), path
    assert load(tmp_yaml, text).identity != load(tmp_yaml, text, samples=30).identity  # every draw depends on N


def test_a_truncated_normal_stays_within_its_bounds_and_follows_its_distribution(tmp_yaml):
    from statistics import NormalDist

    text = STEP + ("vary:\n  plant.rudder.lag_s: {normal: {mean: 0.1, sd: 0.05, lo: 0.0, hi: 0.3}}\n"
                   "samples: 400\nseed: 2\n")
    xs = sorted(c.inputs["plant.rudder.lag_s"] for c in load(tmp_yaml, text).cases())
    assert 0.0 <= xs[0] and xs[-1] <= 0.3
    d = NormalDist(0.1, 0.05)
    p_lo = d.cdf(0.0)
    # the empirical median is the truncated normal's (Kolmogorov–Smirnov bound at 400 samples: ±0.068)
    mid = d.inv_cdf(p_lo + 0.5 * (1 - p_lo))
    below = sum(x <= mid for x in xs) / len(xs)
    assert abs(below - 0.5) < 0.068


def test_grid_crosses_the_samples_with_the_same_draws_at_every_grid_point(tmp_yaml):
    text = STEP + ("vary:\n  autopilot.controller: {grid: [hosmc, hosmc_paper]}\n  autopilot.rate_hz: {grid: [50, 100]}\n"
                   "  plant.linear.b2: {scale: [0.8, 1.2]}\nsamples: 3\n")
    c = load(tmp_yaml, text)
    cases = list(c.cases())
    assert c.size == len(cases) == 12 and [x.index for x in cases] == list(range(12))
    assert [(x.inputs["autopilot.controller"], x.inputs["autopilot.rate_hz"]) for x in cases[:7:3]] == [
        ("hosmc", 50), ("hosmc", 100), ("hosmc_paper", 50)]
    draws = [tuple(x.inputs["plant.linear.b2"] for x in cases[k:k + 3]) for k in range(0, 12, 3)]
    assert len(set(draws)) == 1  # common random numbers: the grid points meet the same plants


def test_scale_on_a_grid_multiplies_each_base_missions_value(tmp_yaml):
    text = ("mission:\n  - {name: a, plant: {model: linear, linear: {b1: 0.2}}, items: [{hold: {hold_s: 5}}]}\n"
            "  - {name: b, plant: {model: linear}, items: [{hold: {hold_s: 5}}]}\n"
            "vary:\n  plant.linear.b1: {scale: {grid: [0.5, 2]}}\n")
    cases = list(load(tmp_yaml, text).cases())
    assert [(x.mission, x.inputs["plant.linear.b1"]) for x in cases] == [("a", 0.1), ("a", 0.4), ("b", 0.0725),
                                                                        ("b", 0.29)]


def test_a_case_is_the_base_mission_with_its_overrides_as_one_standalone_mission(tmp_yaml):
    text = STEP + ("set:\n  autopilot.controller: hosmc\n  items[0].heading.hold_s: 30\n"
                   "vary:\n  plant.linear.a22: {scale: [0.6, 1.4]}\n  autopilot.hosmc.k_switch: {uniform: [0.2, 0.4]}\n"
                   "samples: 2\n")
    c = load(tmp_yaml, text)
    case = next(c.cases())
    m = c.case_mapping(case)
    cfg = config.assemble([config.check_layer(m, "case")])
    base = config.load(mission=MISSIONS / "paper_step.yaml", overrides={
        "autopilot.controller": "hosmc", "plant.linear.a22": case.inputs["plant.linear.a22"],
        "autopilot.hosmc.k_switch": case.inputs["autopilot.hosmc.k_switch"], "bus.interface": "memory"})
    assert cfg.plant == base.plant and cfg.params == base.params and cfg.bus == base.bus
    assert cfg.mission.items[0].hold_s == 30.0 and m["vehicle"] == ""
    assert case.case_id == C.case_id(c.bases[0], case.inputs) and len(case.case_id) == 16


def test_the_case_id_hashes_the_base_mission_files_content(tmp_path):
    src = (MISSIONS / "paper_step.yaml").read_text()
    (tmp_path / "m.yaml").write_text(src)
    (tmp_path / "c.yaml").write_text("mission: m.yaml\nvary:\n  autopilot.rate_hz: {grid: [50, 100]}\n")
    a = [x.case_id for x in C.load(tmp_path / "c.yaml", METRICS).cases()]
    (tmp_path / "m.yaml").write_text(src + "# a comment\n")
    b = [x.case_id for x in C.load(tmp_path / "c.yaml", METRICS).cases()]
    assert len(set(a)) == 2 and not set(a) & set(b)


def test_a_campaign_names_a_shipped_mission_by_its_name(tmp_yaml):
    """As a fleet file and the command line do (`auvemu mission paper_step`), wherever the campaign file is."""
    vary = "vary:\n  autopilot.rate_hz: {grid: [50, 100]}\n"
    by_path = load(tmp_yaml, STEP + vary)
    for name in ("paper_step", "paper_step.yaml"):
        by_name = load(tmp_yaml, f"mission: {name}\n" + vary)
        assert [b.name for b in by_name.bases] == ["paper_step"]
        assert by_name.bases[0].mapping == by_path.bases[0].mapping
        assert [x.case_id for x in by_name.cases()] == [x.case_id for x in by_path.cases()]
    grid = load(tmp_yaml, "mission: [paper_step, box_loop]\n" + vary)
    assert [b.name for b in grid.bases] == ["paper_step", "box_loop"] and grid.size == 4


def test_a_mission_beside_the_campaign_file_comes_before_a_shipped_one_of_its_name(tmp_path):
    src = (MISSIONS / "paper_step.yaml").read_text()
    assert "heading_deg: 2" in src
    (tmp_path / "paper_step.yaml").write_text(src.replace("heading_deg: 2", "heading_deg: 7"))
    (tmp_path / "c.yaml").write_text("mission: paper_step.yaml\nvary:\n  autopilot.rate_hz: {grid: [50]}\n")
    (base,) = C.load(tmp_path / "c.yaml", METRICS).bases
    assert base.mapping["items"][0]["heading"]["heading_deg"] == 7


def test_an_unknown_mission_name_in_a_campaign_lists_the_shipped_missions(tmp_yaml):
    from bridge.files.shipped import shipped_missions

    shipped = ", ".join(shipped_missions())
    assert "paper_step" in shipped
    p = tmp_yaml("mission: paper_stp\n", "c.yaml")
    with pytest.raises(ConfigError) as e:
        C.load(p, METRICS)
    assert str(e.value) == (f"{p}: mission: paper_stp: no such mission file, nor a shipped mission; "
                            f"did you mean 'paper_step'? shipped: {shipped}")
    p = tmp_yaml("mission: [paper_step, nosuch]\n", "c.yaml")
    with pytest.raises(ConfigError) as e:
        C.load(p, METRICS)
    assert str(e.value) == f"{p}: mission[1]: nosuch: no such mission file, nor a shipped mission; shipped: {shipped}"


def test_a_directory_for_a_base_mission_is_said_to_be_one(tmp_path):
    (tmp_path / "c.yaml").write_text("mission: [paper_step, ../" + tmp_path.name + "]\n")
    with pytest.raises(ConfigError) as e:
        C.load(tmp_path / "c.yaml", METRICS)
    assert str(e.value) == (f"{tmp_path / 'c.yaml'}: mission[1]: ../{tmp_path.name}: is a directory "
                            f"({tmp_path / '..' / tmp_path.name}); expected a mission file (.yaml, .plan or WPL)")


def test_a_missing_vehicle_file_of_a_base_mission_names_the_mission_file(tmp_path):
    m = tmp_path / "m.yaml"
    m.write_text("vehicle: nosuch.yaml\nitems: [{hold: {hold_s: 5}}]\n")
    (tmp_path / "c.yaml").write_text("mission: m.yaml\n")
    with pytest.raises(ConfigError) as e:
        C.load(tmp_path / "c.yaml", METRICS)
    assert str(e.value) == f"{m}: vehicle: nosuch.yaml: no such file ({tmp_path / 'nosuch.yaml'})"


def test_a_combination_that_fails_only_once_assembled_loads_and_is_left_to_its_run(tmp_yaml):
    """Each value is in range; together, two node IDs clash: that case's error, not the campaign's."""
    c = load(tmp_yaml, STEP + "vary:\n  autopilot.can.servo_node_id: {grid: [20, 30]}\n")
    bad = list(c.cases())[1]
    with pytest.raises(ConfigError, match="do not work together"):
        config.assemble([config.check_layer(c.case_mapping(bad), "case")])


def test_the_campaign_runs_on_the_memory_bus_unless_the_mission_names_one(tmp_yaml):
    assert load(tmp_yaml, STEP + "vary:\n  autopilot.rate_hz: {grid: [50]}\n").bases[0].mapping["bus"]["interface"] == "memory"
    text = "mission: {bus: {interface: loopback}, items: [{hold: {hold_s: 5}}]}\nvary:\n  autopilot.rate_hz: {grid: [50]}\n"
    assert load(tmp_yaml, text).bases[0].mapping["bus"]["interface"] == "loopback"


@pytest.mark.parametrize("name", ["robust_linear.yaml", "nps_uncertainty.yaml"])
def test_the_shipped_campaigns_load(name):
    c = C.load(ROOT / "config" / "campaigns" / name, METRICS)
    assert c.size == {"robust_linear.yaml": 200, "nps_uncertainty.yaml": 100}[name]
    assert len({x.case_id for x in c.cases()}) == c.size


def test_criteria_parse():
    (a, b, d) = C.parse_criteria(["abs(leg1.steady_state_error_deg) < 0.01", "p95(rudder_max_deg)>=1e-3",
                                  "median(abs(overshoot_pct)) <= 2"], "f", METRICS, {"m": ((1,), ())})
    assert (a.metric, a.scope, a.absolute, a.op, a.threshold, a.per_run) == ("steady_state_error_deg", "leg1", True,
                                                                             "<", 0.01, True)
    assert (b.aggregate, b.quantile, b.op, b.threshold, b.worse_is_higher) == ("p95", 0.95, ">=", 1e-3, False)
    assert (d.aggregate, d.quantile, d.absolute) == ("median", 0.5, True)
    (e,) = C.parse_criteria(["overshoot_pct <= 1"], "f", METRICS, {"m": ((1,), ())})
    assert a.holds(0.0) and not a.holds(0.01) and not e.holds(math.inf)


def test_leg_and_waypoint_columns_are_named_by_the_item_number(tmp_yaml):
    """box_loop's waypoints are items 1, 2, 4 and 7, its heading leg item 8: its columns are wp1.,
    wp2., wp4., wp7. and leg8., as the report, the plots and STATUSTEXT number them; wp3. (the
    speed change) is refused with the numbers there are."""
    from bridge.tools.campaign.results import columns

    c = C.load(tmp_yaml("mission: box_loop\nrequire: ['wp4.reached >= 1', 'leg8.overshoot_pct <= 5']\n"), METRICS)
    assert (c.waypoints, c.legs) == ((1, 2, 4, 7), (8,))
    names = [name for name, _ in columns(c)]
    assert [n.split(".")[0] for n in names if n.endswith(".reached")] == ["wp1", "wp2", "wp4", "wp7"]
    assert "leg8.settling_time_0p5pct_s" in names and not any(n.startswith("leg1.") for n in names)
    assert [(x.scope, x.metric) for x in c.criteria] == [("wp4", "reached"), ("leg8", "overshoot_pct")]
    with pytest.raises(ConfigError) as e:
        C.load(tmp_yaml("mission: box_loop\nrequire: ['wp3.reached >= 1']\n"), METRICS)
    assert str(e.value).endswith("require[0]: 'wp3.reached >= 1': wp3: item 3 is no mission's waypoint (N is the "
                                 "item's number); expected one of wp1, wp2, wp4, wp7")


def test_items_and_events_are_varied_by_their_index(tmp_yaml):
    """A rudder that jams at a random time, at one of three angles (null: it never jams), on a heading
    leg whose setpoint is drawn too."""
    text = ("mission:\n  name: jam\n  items: [{heading: {heading_deg: 10, hold_s: 30}}]\n"
            "  events: [{at_s: 5, rudder_stuck_deg: 3}]\n"
            "vary:\n  events[0].rudder_stuck_deg: {grid: [null, -4, 4]}\n  events[0].at_s: {uniform: [5, 20]}\n"
            "  items[0].heading.heading_deg: {uniform: [5, 30]}\nsamples: 2\n")
    c = load(tmp_yaml, text)
    cases = list(c.cases())
    assert len(cases) == 6 and [x.inputs["events[0].rudder_stuck_deg"] for x in cases[::2]] == [None, -4.0, 4.0]
    for x in cases:
        cfg = config.assemble([config.check_layer(c.case_mapping(x), "case")])
        (ev,) = cfg.events
        assert ev.at_s == x.inputs["events[0].at_s"] and 5 <= ev.at_s <= 20
        assert ev.value == x.inputs["events[0].rudder_stuck_deg"]
        assert math.degrees(cfg.mission.items[0].heading_rad) == pytest.approx(x.inputs["items[0].heading.heading_deg"])
    assert "events[0].yaw_moment_Nm: events[0] of the mission 'jam' is a rudder_stuck_deg, not a yaw_moment_Nm" in \
        error(tmp_yaml, text.replace("events[0].at_s", "events[0].yaw_moment_Nm"))


# ---- the criteria's grammar (bridge/files/criteria.py), on a campaign of two missions with a variant ----

TWO = """\
mission:
  - {name: step_a, plant: {model: linear}, items: [{heading: {heading_deg: 10, hold_s: 20}}]}
  - name: step_b
    plant: {model: linear}
    items: [{heading: {heading_deg: 20, hold_s: 20}}, {heading: {heading_deg: 0, hold_s: 20}}]
vary:
  seed: {uniform: [0, 1000]}
samples: 2
variants:
  ideal: {sensors.nav.heading_noise_deg: 0, sensors.nav.yaw_rate_noise_dps: 0}
"""


def test_each_element_of_the_criteria_grammar_parses(tmp_yaml):
    from bridge.files.criteria import Abs, Binary, Ref

    text = TWO + """require:
  - settling_time_5pct_s - settling_time_2pct_s <= 3
  - settling_time_2pct_s / settling_time_5pct_s < 1.5
  - p99.5(abs(overshoot_pct - ideal.overshoot_pct)) <= 1
  - 'step_b: p95(settling_time_2pct_s) <= 27.6'
  - step_b: p95(settling_time_2pct_s) <= 27.6
  - p95(rudder_total_variation_deg / ideal.rudder_total_variation_deg) <= 1.5
  - step_b: ideal.leg2.rudder_max_deg >= -5
  - estimate_yaw_rate_within_3sigma >= 0.99
"""
    diff, ratio, paired_abs, scoped_text, scoped_map, paired, twin_leg, share = load(tmp_yaml, text).criteria
    assert diff.expr == Binary("-", Ref("settling_time_5pct_s"), Ref("settling_time_2pct_s"))
    assert (diff.per_run, diff.op, diff.threshold, diff.metric, diff.expression, diff.family) == (
        True, "<=", 3.0, None, True, "leg")
    assert ratio.expr == Binary("/", Ref("settling_time_2pct_s"), Ref("settling_time_5pct_s")) and ratio.op == "<"
    assert paired_abs.expr == Abs(Binary("-", Ref("overshoot_pct"), Ref("overshoot_pct", "ideal")))
    assert (paired_abs.aggregate, paired_abs.quantile, paired_abs.variants) == ("p99.5", 0.995, ("ideal",))
    assert scoped_text == scoped_map  # 'MISSION: ...' as text, or the mapping YAML makes of it unquoted
    assert (scoped_map.mission, scoped_map.text, scoped_map.metric) == (
        "step_b", "step_b: p95(settling_time_2pct_s) <= 27.6", "settling_time_2pct_s")
    assert paired.expr == Binary("/", Ref("rudder_total_variation_deg"), Ref("rudder_total_variation_deg", "ideal"))
    assert twin_leg.expr == Ref("rudder_max_deg", "ideal", "leg2") and twin_leg.threshold == -5.0
    assert (twin_leg.scope, twin_leg.mission, twin_leg.variants) == ("leg2", "step_b", ("ideal",))
    assert share.metric == "estimate_yaw_rate_within_3sigma" and share.op == ">="


@pytest.mark.parametrize("criterion, expect", [
    ("settling_time_2pct_s - overshoot_pct <= 3",
     "a difference of settling_time_2pct_s (s) and overshoot_pct (%) means nothing; a difference needs one unit on "
     "both sides (a ratio, /, takes any two)"),
    ("p95(settling_time_2pct_s) - p95(settling_time_5pct_s) <= 2",
     "'p95(settling_time_2pct_s)': an aggregate goes around the whole left-hand side, as in p95(a - b) <= 3, and not "
     "within it (a difference or ratio of two aggregates is not a criterion)"),
    ("abs(max(overshoot_pct)) <= 2", "'max(overshoot_pct)': an aggregate goes around the whole left-hand side"),
    ("p99.5(overshoot_pct) - ideal.overshoot_pct <= 2",
     "'p99.5(overshoot_pct)': an aggregate goes around the whole left-hand side, as in p99.5(a - b) <= 3"),
    ("overshoot_pct - overshoot_pct <= 1",
     "overshoot_pct - overshoot_pct is always 0; compare two different metrics, or one metric with a variant's"),
    ("rudder_max_deg / rudder_max_deg <= 1", "rudder_max_deg / rudder_max_deg is always 1"),
    ("overshoot_pct + rudder_max_deg <= 1", "'overshoot_pct + rudder_max_deg': expected a difference (-) or a ratio (/)"),
    ("(settling_time_2pct_s - settling_time_5pct_s) / settling_time_2pct_s <= 1",
     "'settling_time_2pct_s - settling_time_5pct_s': one difference or ratio of two metrics at most"),
    ("overshoot_pct - 3 <= 1", "'3' is a number where a metric is expected"),
    ("sqrt(overshoot_pct) <= 1", "unknown function 'sqrt'; expected abs(...), or an aggregate"),
    ("stepa: overshoot_pct <= 2",
     "'stepa: overshoot_pct <= 2': unknown mission 'stepa' (did you mean 'step_a'?); the campaign's missions: "
     "step_a, step_b"),
    ("p95(rudder_total_variation_deg / idael.rudder_total_variation_deg) <= 1.5",
     "'idael.rudder_total_variation_deg': unknown variant 'idael' (did you mean 'ideal'?); the campaign's variants: "
     "ideal"),
    ("rudder_max_deg / ideal.rudder_max_dge <= 3", "unknown metric 'rudder_max_dge' (did you mean 'rudder_max_deg'?)"),
    ("step_a: leg2.overshoot_pct <= 2", "leg2: item 2 is not a heading leg of the mission 'step_a' (N is the item's "
                                        "number); expected one of leg1"),
    ("ideal.leg3.overshoot_pct <= 2", "leg3: item 3 is no mission's heading leg (N is the item's number); expected "
                                      "one of leg1, leg2"),
    ("leg2.overshoot_pct - rudder_max_deg <= 1", "name the leg or waypoint (leg2.) of every metric or of none"),
    ("overshoot_pct / reached <= 1", "overshoot_pct is a metric of heading legs and reached of waypoints"),
    ("a.b.overshoot_pct <= 1", "'a.b.overshoot_pct': expected [VARIANT.][legN.|wpN.]METRIC"),
    ("overshoot_pct == 2", "'overshoot_pct == 2' is not a criterion ('==' is not one of <=, <, >=, >)"),
    ("2 >= overshoot_pct", "is not a criterion (the number goes after the comparison, as in 'overshoot_pct <= 2')"),
    ("overshoot_pct <= 1e999", "is not a criterion (after the comparison '1e999' is not a finite number)"),
    ("overshoot_pct <= 1 <= 2", "is not a criterion (expected one comparison)"),
    ("p95(overshoot_pct <= 2", "'p95(overshoot_pct <= 2' is not a criterion; expected 'METRIC OP NUMBER'"),
    ("mean(overshoot_pct, rudder_max_deg) <= 1", "mean(...) takes one expression"),
    ({"step_a": "x <= 1", "step_b": "y <= 2"}, "is not allowed; expected a criterion, or one mission's as "
                                               "{MISSION: CRITERION}"),
    ({"step_a": 3}, "is not allowed; expected a criterion, or one mission's as {MISSION: CRITERION}"),
    ("overshoot_pct <= " + "1" * 500, "is not a criterion (longer than 400 characters)"),
])
def test_every_bad_criterion_is_one_line(tmp_yaml, criterion, expect):
    import json

    msg = error(tmp_yaml, TWO + "require: [" + json.dumps(criterion) + "]\n")
    assert ": require[0]: " in msg and expect in msg, msg


def test_a_variant_read_by_a_campaign_without_variants_says_there_are_none(tmp_yaml):
    msg = error(tmp_yaml, TWO.split("variants:")[0] + "require: ['ideal.overshoot_pct <= 2']\n")
    assert msg.endswith("require[0]: 'ideal.overshoot_pct <= 2': 'ideal.overshoot_pct': no variant 'ideal'; the "
                        "campaign declares none (variants: names each one, with the keys it changes)")


@pytest.mark.parametrize("variants, expect", [
    ("[ideal]", "variants: [ideal] is not allowed; expected a mapping of variant names to the mission keys"),
    ("{leg2: {seed: 1}}", "variants.leg2: not a variant's name; expected a name of letters, digits and _ that does "
                          "not begin with a digit and is not legN or wpN"),
    ("{2fast: {seed: 1}}", "variants.2fast: not a variant's name"),
    ("{ideal: {}}", "variants.ideal: {} is not allowed; expected a mapping of one or more mission key paths"),
    ("{ideal: {sensors.nav.heading_noise_dge: 0}}",
     "variants.ideal.sensors.nav.heading_noise_dge: unknown key (did you mean 'heading_noise_deg'?)"),
    ("{ideal: {plant.rudder.limit_deg: 90}}",
     "variants.ideal.plant.rudder.limit_deg: 90 is out of range; expected a number in [1, 45] deg"),
    ('{ideal: {"items[1].heading.heading_deg": 5}}',
     "variants.ideal.items[1].heading.heading_deg: the mission 'step_a' has 1 items; expected an index below 1"),
    ("{a: {seed: 1}, b: {seed: 1}}", "variants.b: sets what variants.a sets; expected each variant to differ"),
    ("{clash: {autopilot.can.servo_node_id: 30}}", "(mission 'step_a' as the variant clash)"),
])
def test_every_bad_variant_is_one_line(tmp_yaml, variants, expect):
    msg = error(tmp_yaml, TWO.split("variants:")[0] + f"variants: {variants}\n")
    assert expect in msg, msg


def test_every_case_is_followed_by_its_twin_as_each_variant(tmp_yaml):
    """The twin is its case with the variant's keys applied last (a varied key too: its row keeps the
    case's draw); its id hashes the variant's keys too; variants are not the campaign's identity."""
    text = TWO.replace("  ideal: {", "  reseeded: {seed: 7}\n  ideal: {")
    c = load(tmp_yaml, text)
    cases, runs = list(c.cases()), list(c.runs())
    assert c.size == len(cases) == 4 and c.run_count == len(runs) == 12
    assert [(r.index, r.variant) for r in runs[:3]] == [(0, None), (0, "reseeded"), (0, "ideal")]
    own, reseeded, ideal = runs[:3]
    assert own == cases[0] and reseeded.inputs == ideal.inputs == own.inputs
    assert reseeded.variant_of == ideal.variant_of == own.case_id and len({own.case_id, reseeded.case_id,
                                                                           ideal.case_id}) == 3
    assert ideal.case_id == C.case_id(c.bases[0], own.inputs, c.variants[1].overrides)
    m = c.case_mapping(ideal)
    assert m == C.apply_overrides(c.case_mapping(own), {"sensors.nav.heading_noise_deg": 0.0,
                                                         "sensors.nav.yaw_rate_noise_dps": 0.0})
    assert m["sensors"]["nav"]["heading_noise_deg"] == 0.0 and m["seed"] == own.inputs["seed"]  # the same draws
    assert c.case_mapping(reseeded)["seed"] == 7 and reseeded.inputs["seed"] == own.inputs["seed"]
    plain = load(tmp_yaml, TWO.split("variants:")[0])
    assert plain.identity == c.identity and [x.case_id for x in plain.runs()] == [x.case_id for x in cases]
