"""The criteria of docs/campaigns.md judged on hand-made rows with known answers: a difference and a
ratio of two metrics of the same leg (a settling time that never came is +inf, and inf − inf the
worst value), a criterion scoped to one base mission, and one that pairs each case with its twin
flown as a variant; the summary's text and JSON say so."""

from __future__ import annotations

import math
import re

import pytest

from bridge.files.config import ConfigError
from bridge.files.criteria import parse_criteria
from bridge.harness.metrics import LEG_KEYS, WAYPOINT_KEYS
from bridge.tools.campaign.summary import summarize, text

METRICS = {"leg": LEG_KEYS, "wp": WAYPOINT_KEYS}
INF = math.inf


def row(index: int, mission: str = "step", status: str = "ok", variant: str | None = None, of: str | None = None,
        **legs) -> dict:
    """A row as results.row_of makes it: legs given as leg1_settling_time_2pct_s=12.0."""
    r = {"case_id": f"{mission}-{index}" + (f"-{variant}" if variant else ""), "index": index, "mission": mission,
         "variant": variant, "variant_of": of, "status": status, "error": None if status == "ok" else "boom"}
    r.update({k.replace("_", ".", 1): v for k, v in legs.items()})
    return r


def judge(rows, criteria, missions=None, variants=(), legs=(1,)):
    """`legs`: the item numbers that are a heading leg in any mission (their columns legN.)."""
    missions = missions or {"step": (legs, ())}
    parsed = parse_criteria(criteria, "c.yaml", METRICS, missions, list(variants))
    return summarize(rows, parsed, legs, (), [], worst=3, variants=variants)


TAIL = [  # 2 % and 5 % settling of four runs and of a leg without a step (no settling times: not judged)
    row(0, leg1_settling_time_2pct_s=12.0, leg1_settling_time_5pct_s=10.0),  # 2 s of tail
    row(1, leg1_settling_time_2pct_s=15.0, leg1_settling_time_5pct_s=11.0),  # 4 s
    row(2, leg1_settling_time_2pct_s=INF, leg1_settling_time_5pct_s=11.0),  # never within 2 %: +inf
    row(3, leg1_settling_time_2pct_s=INF, leg1_settling_time_5pct_s=INF),  # inf − inf: undefined, the worst
    row(4, leg1_settling_time_2pct_s=None, leg1_settling_time_5pct_s=None),
]


def test_a_difference_of_two_metrics_of_the_same_leg_per_run_and_aggregated():
    s = judge(TAIL, ["settling_time_2pct_s - settling_time_5pct_s <= 3",
                     "p50(settling_time_2pct_s - settling_time_5pct_s) <= 3",
                     "min(settling_time_2pct_s - settling_time_5pct_s) <= 3"])
    per_run, p50, low = s["criteria"]
    assert (per_run["runs"], per_run["violations"], per_run["met"]) == (4, 3, False)
    assert per_run["value"] is None and per_run["value_is"] == "+inf" and per_run["expression"]
    assert [w["index"] for w in s["worst"] if w["criterion"] == per_run["criterion"]] == [2, 3, 1]  # inf, inf, 4
    assert (p50["value"], p50["samples"], p50["met"]) == (4.0, 4, False)  # [2, 4, inf, inf]: the 2nd of 4
    assert (low["value"], low["met"]) == (2.0, True)
    assert s["runs_meeting_every_run_criterion"] == 2  # runs 0 and 4 (4 is not judged)
    lines = text(s)
    assert any(line.startswith("  MISSED  settling_time_2pct_s - settling_time_5pct_s <= 3") and
               line.endswith(" 1/4 runs, worst +inf") for line in lines), lines


def test_a_ratio_and_an_undefined_value_counted_as_the_worst_for_each_direction():
    s = judge(TAIL, ["settling_time_2pct_s / settling_time_5pct_s <= 1.3",
                     "settling_time_2pct_s / settling_time_5pct_s >= 1.1",
                     "max(settling_time_5pct_s / settling_time_2pct_s) <= 0.9",
                     "p50(settling_time_5pct_s / settling_time_2pct_s) <= 0.9"])
    le, ge, mx, p50 = s["criteria"]
    assert (le["runs"], le["violations"]) == (4, 3)  # 1.2 ok; 1.36, inf, undefined (+inf) not
    assert (ge["runs"], ge["violations"], ge["value_is"]) == (4, 1, "-inf")  # undefined is −inf here
    worst_ge = [w["index"] for w in s["worst"] if w["criterion"] == ge["criterion"]]
    assert worst_ge == [3, 0, 1]  # −inf, then 1.2, then 1.36
    # 10/12, 11/15, 11/inf = 0, and inf/inf undefined: the worst for <=, +inf ...
    assert (mx["value"], mx["value_is"], mx["met"]) == (None, "+inf", False)
    assert p50["value"] == pytest.approx(11 / 15) and p50["met"]
    s = judge(TAIL, ["min(settling_time_5pct_s / settling_time_2pct_s) >= 0.5"])
    assert s["criteria"][0]["value_is"] == "-inf"  # ... and for >=, −inf


def test_abs_of_a_difference_and_a_difference_of_two_legs_of_a_run():
    rows = [row(0, leg1_steady_state_error_deg=0.02, leg2_steady_state_error_deg=-0.05,
                leg1_settling_time_2pct_s=10.0, leg2_settling_time_2pct_s=13.5),
            row(1, leg1_steady_state_error_deg=-0.01, leg2_steady_state_error_deg=0.01,
                leg1_settling_time_2pct_s=10.0, leg2_settling_time_2pct_s=11.0)]
    s = judge(rows, ["abs(leg2.steady_state_error_deg - leg1.steady_state_error_deg) <= 0.05",
                     "leg2.settling_time_2pct_s - leg1.settling_time_2pct_s <= 2"], legs=(1, 2))
    a, b = s["criteria"]
    assert (a["samples"], a["violations"], a["value"]) == (2, 1, pytest.approx(0.07))  # one value per run
    assert (b["violations"], b["value"]) == (1, 3.5)


STEPS = {"step_20": ((1,), ()), "step_90": ((1,), ())}
BY_MISSION = [row(i, m, leg1_settling_time_2pct_s=v) for i, (m, v) in enumerate(
    [("step_20", 10.0), ("step_20", 11.0), ("step_20", 40.0), ("step_90", 20.0), ("step_90", 25.0), ("step_90", 27.0)])]


def test_a_criterion_scoped_to_one_mission_judges_its_runs_alone():
    s = judge(BY_MISSION, ["step_90: p95(settling_time_2pct_s) <= 27.6", {"step_20": "settling_time_2pct_s <= 30"},
                           "step_90: settling_time_2pct_s <= 30", "p95(settling_time_2pct_s) <= 27.6"], STEPS)
    p95_90, run_20, run_90, p95_all = s["criteria"]
    assert (p95_90["value"], p95_90["samples"], p95_90["met"], p95_90["mission"]) == (27.0, 3, True, "step_90")
    assert run_20["criterion"] == "step_20: settling_time_2pct_s <= 30"  # the mapping's text
    assert (run_20["runs"], run_20["violations"], run_20["value"]) == (3, 1, 40.0)
    assert (run_90["runs"], run_90["violations"], run_90["met"]) == (3, 0, True)
    assert (p95_all["value"], p95_all["met"]) == (40.0, False)
    assert {w["mission"] for w in s["worst"] if w["criterion"].startswith("step_90:")} == {"step_90"}
    assert s["runs_meeting_every_run_criterion"] == 5  # run 2 misses step_20's; step_20's do not judge step_90's


def test_a_leg_is_named_by_its_item_number_in_each_mission():
    """Two missions whose heading legs are different items: step_20's is item 1, turn_90's item 2
    (after a speed change, say). A criterion without a leg takes each run's own leg; leg1. is item 1,
    which only step_20 has; one mission's leg is named by its item number there, and another number
    is refused with the ones it has."""
    missions = {"step_20": ((1,), ()), "turn_90": ((2,), ())}
    rows = [row(0, "step_20", leg1_settling_time_2pct_s=10.0), row(1, "step_20", leg1_settling_time_2pct_s=12.0),
            row(2, "turn_90", leg2_settling_time_2pct_s=30.0)]
    parsed = parse_criteria(["settling_time_2pct_s <= 20", "turn_90: leg2.settling_time_2pct_s <= 25",
                             "leg1.settling_time_2pct_s <= 11"], "c.yaml", METRICS, missions)
    s = summarize(rows, parsed, (1, 2), (), [])
    every, turn, first = s["criteria"]
    assert (every["runs"], every["violations"], every["value"]) == (3, 1, 30.0)
    assert (turn["runs"], turn["violations"], turn["value"]) == (1, 1, 30.0)
    assert (first["runs"], first["violations"], first["value"]) == (2, 1, 12.0)  # turn_90 has no item 1 leg
    assert s["metrics"]["settling_time_2pct_s"]["n"] == 3
    with pytest.raises(ConfigError) as e:
        parse_criteria(["turn_90: leg1.settling_time_2pct_s <= 25"], "c.yaml", METRICS, missions)
    assert str(e.value) == ("c.yaml: require[0]: 'turn_90: leg1.settling_time_2pct_s <= 25': leg1: item 1 is not a "
                            "heading leg of the mission 'turn_90' (N is the item's number); expected one of leg2")


def paired_rows():
    """Four cases, each with its twin as `ideal`; the 4th twin failed. A row of a variant the
    campaign no longer declares is left out."""
    rows = []
    for i, (tv, ideal_tv) in enumerate([(30.0, 25.0), (36.0, 24.0), (50.0, 20.0), (40.0, 10.0)]):
        own = row(i, leg1_rudder_total_variation_deg=tv)
        rows.append(own)
        rows.append(row(i, variant="ideal", of=own["case_id"], status="ok" if i < 3 else "error",
                        leg1_rudder_total_variation_deg=ideal_tv if i < 3 else None))
        rows.append(row(i, variant="gone", of=own["case_id"], leg1_rudder_total_variation_deg=1.0))
    return rows


def test_a_criterion_pairs_each_case_with_its_twin_as_a_variant():
    crit = "p95(rudder_total_variation_deg / ideal.rudder_total_variation_deg) <= 1.5"
    s = judge(paired_rows(), [crit, "median(rudder_total_variation_deg / ideal.rudder_total_variation_deg) <= 1.5",
                              "rudder_total_variation_deg / ideal.rudder_total_variation_deg <= 1.5",
                              "max(ideal.rudder_total_variation_deg) <= 24"], variants=("ideal",))
    p95, median, per_run, ideal_max = s["criteria"]
    assert (p95["value"], p95["samples"], p95["met"], p95["variants"]) == (2.5, 3, False, ["ideal"])  # 1.2, 1.5, 2.5
    assert (median["value"], median["met"]) == (1.5, True)
    assert (per_run["runs"], per_run["violations"]) == (3, 1)  # case 3's twin failed: not judged by it ...
    assert (ideal_max["value"], ideal_max["met"]) == (25.0, False)
    assert (s["runs"], s["cases"], s["failures"], s["status"]) == (8, 4, 1, {"ok": 7, "error": 1})  # ... its failure is
    assert not s["ok"] and s["failed"][0]["variant"] == "ideal"  # the campaign's
    assert s["metrics"]["rudder_total_variation_deg"]["n"] == 4
    assert s["metrics"]["ideal.rudder_total_variation_deg"]["max"] == 25.0 and "gone.rudder_total_variation_deg" \
        not in s["metrics"]
    (top, *_) = [w for w in s["worst"] if w["criterion"] == crit]
    assert (top["case_id"], top["value"], top["twins"]) == ("step-2", 2.5, {"ideal": "step-2-ideal"})
    lines = text(s)
    assert lines[0] == "campaign : 8 runs (1 error, 7 ok): 4 cases, each also flown as ideal"
    assert any(re.fullmatch(rf"  MISSED  {re.escape(crit)} +value 2\.5 over 3 samples", line) for line in lines), lines
    assert "  case step-3-ideal (index 3, as ideal): error: boom" in lines


def test_a_campaign_without_variants_reads_rows_of_an_older_format():
    """Rows written before variants existed have no `variant` column: they are the cases' own."""
    rows = [{k: v for k, v in r.items() if k not in ("variant", "variant_of")} for r in TAIL]
    s = judge(rows, ["settling_time_5pct_s <= 12"])
    assert (s["runs"], s["cases"], s["criteria"][0]["runs"], s["criteria"][0]["violations"]) == (5, 5, 4, 1)
