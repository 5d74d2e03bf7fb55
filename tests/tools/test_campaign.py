"""`auvemu campaign` on Dask: the same rows from 1 local worker, 2 local workers and a real Dask
cluster (a `dask scheduler` and two `dask worker` processes on 127.0.0.1); results that survive a
kill and resume; Ctrl-C; crashed, hung and invalid cases recorded as such while the rest goes on;
worst cases that `auvemu mission` reproduces exactly; the report of a results directory; and every
class of bad input, in one line, before anything runs."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import IDEAL_NAV, MISSIONS, ROOT, ctrl_c_as_in_a_terminal

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

from bridge.files import campaign as C  # noqa: E402
from bridge.files import config  # noqa: E402
from bridge.harness.runner import run_mission  # noqa: E402
from bridge.tools.campaign import engine as E  # noqa: E402
from bridge.tools.campaign.cli import metric_names  # noqa: E402
from bridge.tools.campaign.results import ResultStore  # noqa: E402

# a short step on the linear model with the realistic sensors (so that the noise seeds matter), two
# controllers, a ±30 % rudder gain and a noise seed per sample: 6 runs of 1500 ticks
SMALL = """\
name: small
mission:
  name: short_step
  plant: {model: linear, rudder: {limit_deg: 30, rate_limit_dps: null, lag_s: 0}}
  autopilot: {rate_hz: 50, hosmc_paper: {switching: sat}}
  items: [{heading: {heading_deg: 10, hold_s: 30}}]
vary:
  autopilot.controller: {grid: [hosmc, hosmc_paper]}
  plant.linear.b2: {scale: [0.7, 1.3]}
  seed: {uniform: [0, 1000000]}
samples: 3
seed: 5
worst: 2
require:
  - settling_time_5pct_s <= 20
  - p95(rudder_total_variation_deg) <= 30
"""
VOLATILE = ("wall_time_s", "cpu_time_s", "worker")


def auvemu(*args, cwd, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "bridge.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=timeout)


def stable(rows: dict) -> dict:
    return {k: {c: v for c, v in r.items() if c not in VOLATILE} for k, r in rows.items()}


@pytest.fixture(scope="module")
def engine():
    with E.Engine(workers=2) as e:
        yield e


def run_in_process(d: Path, name: str, text: str, engine, out: str = "ref.parquet"):
    """A campaign file written to d and every run of it (cases and twins) run here on `engine`:
    (the file, its stats, its rows by case id)."""
    f = d / f"{name}.yaml"
    f.write_text(text)
    camp = C.load(f, metric_names())
    store = ResultStore.for_campaign(d / out, camp)
    stats = E.run(camp, list(camp.runs()), store, engine)
    rows = store.read()
    store.close()
    return f, stats, rows


@pytest.fixture(scope="module")
def small(tmp_path_factory, engine):
    """The small campaign run in-process on 2 local workers: (campaign file, its rows)."""
    f, stats, rows = run_in_process(tmp_path_factory.mktemp("small"), "small", SMALL, engine)
    assert stats.ran == 6 and len(rows) == 6
    return f, rows


def test_the_rows_hold_every_input_and_metric_and_both_workers_ran(small):
    _, rows = small
    assert all(r["status"] == "ok" and r["error"] is None and r["finished"] for r in rows.values())
    r = next(iter(rows.values()))
    for key in ("case_id", "index", "mission", "autopilot.controller", "plant.linear.b2", "seed", "sim_time_s",
                "leg1.settling_time_2pct_s", "leg1.rudder_rate_rms_dps", "leg1.estimate_heading_error_rms_deg",
                "trace_heading_deg", "trace_setpoint_deg"):
        assert key in r
    assert r["sim_time_s"] == 30.0 and len(r["trace_heading_deg"]) == 300 and r["trace_dt_s"] == pytest.approx(0.1)
    assert len({r["worker"] for r in rows.values()}) == 2  # two long-lived processes shared the cases
    assert len({r["seed"] for r in rows.values()}) == 3  # each sample its own noise seed, at both grid points


def test_a_worst_case_is_a_standalone_mission_that_reproduces_its_row_exactly(small, tmp_path):
    """`auvemu mission` on a worst case's YAML gives the row's leg metrics bit for bit."""
    f, rows = small
    r = auvemu("campaign", f, "--out", tmp_path / "out.parquet", "--json", "--workers", "1", cwd=tmp_path)
    summary = json.loads(r.stdout)
    worst = summary["worst"][0]
    assert worst["criterion"] == "settling_time_5pct_s <= 20" and Path(worst["file"]).is_file()
    row = rows[worst["case_id"]]
    m = auvemu("mission", worst["file"], "--json", cwd=tmp_path / "out.parquet" / "_worst")
    assert m.returncode == 0, m.stderr
    leg = json.loads(m.stdout)["legs"][0]
    from bridge.harness.metrics import LEG_KEYS, LEG_STATUS_KEYS

    # every metric is a column; what the run did with the leg (hold, elapsed, cut short) is not
    assert set(leg) == set(LEG_KEYS) | set(LEG_STATUS_KEYS)
    for k in LEG_KEYS:
        v = leg[k]
        assert row[f"leg1.{k}"] == (float("inf") if v is None and k.startswith("settling") else v), k
    # and in-process, from the file
    run = run_mission(config.load(mission=worst["file"]))
    assert run.report["legs"][0] == leg


def test_one_worker_gives_the_rows_of_two(small, tmp_path):
    f, rows = small
    r = auvemu("campaign", f, "--workers", "1", "--out", tmp_path / "one.parquet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    store = ResultStore.existing(tmp_path / "one.parquet")
    assert stable(store.read()) == stable(rows)
    assert "6 runs in" in r.stdout and "on 1 worker, " in r.stdout and "verdict    PASS" in r.stdout


def _dask(*args, cwd):
    return subprocess.Popen([sys.executable, "-m", "dask", *args], cwd=cwd, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _stop(procs) -> None:
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(10)


def test_a_dask_cluster_on_loopback_gives_the_rows_of_the_local_run(small, tmp_path):
    """A real `dask scheduler` and two `dask worker` processes on 127.0.0.1 (port 0: free ports)."""
    from distributed import Client

    f, rows = small
    procs = [_dask("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", cwd=tmp_path)]
    try:
        address = None
        for line in procs[0].stderr:
            found = re.search(r"Scheduler at:\s+(tcp://127\.0\.0\.1:\d+)", line)
            if found:
                address = found.group(1)
                break
        assert address, "the scheduler did not say where it listens"
        for _ in range(2):
            procs.append(_dask("worker", address, "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard",
                               cwd=tmp_path))
        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=120)
        r = auvemu("campaign", f, "--cluster", address, "--out", tmp_path / "cluster.parquet", "--json", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        summary = json.loads(r.stdout)
        assert summary["workers"] == 2 and summary["ran"] == 6
        got = ResultStore.existing(tmp_path / "cluster.parquet").read()
        assert stable(got) == stable(rows)
        assert len({row["worker"] for row in got.values()}) == 2
    finally:
        _stop(procs)


def test_an_unreachable_cluster_is_one_line_within_ten_seconds(small, tmp_path, monkeypatch):
    """Within ten seconds: the client is given CONNECT_TIMEOUT_S (5 s), checked here as the argument
    it gets, not as a wall time that a loaded machine would stretch."""
    import socket

    import distributed

    s = socket.socket()
    s.bind(("127.0.0.1", 0))  # a port nobody listens on
    port = s.getsockname()[1]
    s.close()
    given = []

    def client(address, timeout=None, **kw):
        given.append((address, timeout))
        raise OSError("refused")

    monkeypatch.setattr(distributed, "Client", client)
    with pytest.raises(E.CampaignError, match=rf"^--cluster tcp://127.0.0.1:{port}: cannot reach a Dask scheduler"):
        E.Engine(cluster=f"tcp://127.0.0.1:{port}")
    assert given == [(f"tcp://127.0.0.1:{port}", f"{E.CONNECT_TIMEOUT_S}s")] and E.CONNECT_TIMEOUT_S <= 10
    r = auvemu("campaign", small[0], "--cluster", f"tcp://127.0.0.1:{port}", "--out", tmp_path / "x.parquet",
               cwd=tmp_path)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1
    assert r.stderr.startswith(f"auvemu: error: --cluster tcp://127.0.0.1:{port}: cannot reach a Dask scheduler there")


def _start(args, cwd, env=None):
    return subprocess.Popen([sys.executable, "-m", "bridge.cli", *map(str, args)], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, env=env,
                            preexec_fn=ctrl_c_as_in_a_terminal)


def _await_runs(proc, n: int) -> list[str]:
    """Read the --verbose lines until n runs are reported (each is printed once its row is on disk)."""
    seen = []
    for line in proc.stderr:
        if line.startswith("auvemu campaign: "):
            seen.append(line)
            if len(seen) >= n:
                return seen
    raise AssertionError(f"the campaign ended after {len(seen)} runs: {proc.stderr.read()}")


def test_a_killed_campaign_loses_only_the_runs_in_flight_and_resumes(small, tmp_path):
    f, rows = small
    out = tmp_path / "kill.parquet"
    proc = _start(["campaign", f, "--workers", "1", "--verbose", "--out", out], tmp_path)
    try:
        done = _await_runs(proc, 2)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the driver and its workers, as an OOM killer or a power cut would
        proc.wait(30)
    saved = ResultStore.existing(out).read()
    reported = {re.search(r"case (\w+)", line).group(1) for line in done}
    assert reported <= set(saved) and len(saved) < 6
    assert stable(saved) == stable({k: rows[k] for k in saved})
    r = auvemu("campaign", f, "--workers", "1", "--out", out, "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["resumed"] == len(saved) and summary["ran"] == 6 - len(saved) and summary["runs"] == 6
    assert stable(ResultStore.existing(out).read()) == stable(rows)
    assert len(ResultStore.existing(out).parts()) == 1  # compacted once complete


def test_ctrl_c_stops_cleanly_keeping_what_finished(small, tmp_path):
    """SIGINT to the whole process group, as a terminal's Ctrl-C: exit 130, one line, no traceback from
    the driver or its workers, and the finished runs kept for the next run."""
    f, _ = small
    out = tmp_path / "int.parquet"
    proc = _start(["campaign", f, "--workers", "2", "--verbose", "--out", out], tmp_path)
    try:
        _await_runs(proc, 1)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    tail = [line for line in err.splitlines() if not line.startswith("auvemu campaign: ") or "interrupted" in line]
    assert len(tail) == 1 and re.match(r"auvemu campaign: interrupted; (\d) of 6 runs are saved in .*; the same command "
                                       r"resumes$", tail[0]), err
    n = int(re.search(r"interrupted; (\d)", tail[0]).group(1))
    assert n >= 1 and len(ResultStore.existing(out).read()) == n


FAULTS = """\
name: faults
timeout_s: 3
mission:
  name: short_step
  plant: {model: linear}
  autopilot: {rate_hz: 20}
  sensors: {nav: {heading_noise_deg: 0}}
  items: [{heading: {heading_deg: 5, hold_s: 4}}]
vary:
  autopilot.can.servo_node_id: {grid: [20, 30]}
  initial.heading_deg: {grid: [0, 13, 17, 19]}
"""


def test_crashed_hung_and_invalid_cases_are_recorded_and_the_rest_goes_on(tmp_path):
    """The worker preload tests/campaign_faults.py makes the cases with ψ(0) = 13° crash their worker
    process, 17° block in C code and 19° loop in Python; servo node 30 clashes with the ESC's (valid
    values that fail once assembled). Each is recorded with its reason; the healthy case runs."""
    f = tmp_path / "faults.yaml"
    f.write_text(FAULTS)
    env = dict(os.environ, DASK_DISTRIBUTED__WORKER__PRELOAD=json.dumps([str(ROOT / "tests" / "campaign_faults.py")]))
    r = auvemu("campaign", f, "--workers", "2", "--json", "--out", tmp_path / "f.parquet", cwd=tmp_path, env=env)
    assert r.returncode == 1, r.stderr  # the campaign ran, and failed
    rows = sorted(ResultStore.existing(tmp_path / "f.parquet").read().values(), key=lambda x: x["index"])
    got = {(x["autopilot.can.servo_node_id"], x["initial.heading_deg"]): (x["status"], x["error"]) for x in rows}
    assert got[(20, 0.0)] == ("ok", None)
    assert got[(20, 13.0)][0] == "crashed" and "worker process running it died" in got[(20, 13.0)][1]
    assert got[(20, 17.0)][0] == "timeout" and "its worker process was ended" in got[(20, 17.0)][1]
    assert got[(20, 19.0)] == ("timeout", "stopped after the per-run timeout of 3 s")
    for h in (0.0, 13.0, 17.0, 19.0):
        status, error = got[(30, h)]
        assert status == "invalid" and "the parameters do not work together" in error and "CAN_SERVO_ID" in error
    summary = json.loads(r.stdout)
    assert summary["failures"] == 7 and summary["status"] == {"ok": 1, "invalid": 4, "timeout": 2, "crashed": 1}
    assert not summary["ok"]


def test_the_report_of_a_results_directory_summarises_and_plots_it_again(small, tmp_path):
    f, rows = small
    out = tmp_path / "rep.parquet"
    first = auvemu("campaign", f, "--workers", "1", "--out", out, "--json", "--csv", tmp_path / "rows.csv",
                   cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    r = auvemu("campaign", "report", out, "--json", "--plot", tmp_path / "plots", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    a, b = json.loads(first.stdout), json.loads(r.stdout)
    for k in ("runs", "status", "criteria", "metrics", "worst", "ok", "identity"):
        assert a[k] == b[k], k
    assert b["ran"] if "ran" in b else True
    names = sorted(Path(p).name for p in b["plots"])
    assert names == ["cdf.png", "envelope.png", "sensitivity-rudder_total_variation_deg.png",
                     "sensitivity-settling_time_5pct_s.png"]
    assert all(Path(p).stat().st_size > 10_000 for p in b["plots"])
    text = (tmp_path / "rows.csv").read_text().splitlines()
    assert len(text) == 7 and text[0].startswith("case_id,index,mission,variant,variant_of,autopilot.controller,plant.linear.b2,seed,")
    import pyarrow.parquet as pq

    assert pq.read_table(out).num_rows == 6  # pandas, polars, DuckDB and pyarrow read the directory as one table


def test_a_results_directory_of_another_campaign_is_refused(small, tmp_path):
    f, _ = small
    out = tmp_path / "ref.parquet"
    assert auvemu("campaign", f, "--workers", "1", "--out", out, cwd=tmp_path).returncode == 0
    other = tmp_path / "other.yaml"
    other.write_text(SMALL.replace("seed: 5", "seed: 6"))
    before = sorted(p.name for p in out.iterdir())
    r = auvemu("campaign", other, "--out", out, cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert re.match(rf"auvemu: error: --out {re.escape(str(out))}: holds the results of another campaign \('small' "
                    r"from .*small.yaml, identity \w{16}\); this is 'small', identity \w{16} ", r.stderr)
    assert sorted(p.name for p in out.iterdir()) == before


@pytest.mark.parametrize("args, expect", [
    (["--workers", "0"], "--workers 0: expected a number of worker processes in [1, 1024]"),
    (["--timeout", "nan"], "--timeout nan: expected a finite number of seconds > 0"),
    (["--samples", "0"], "--samples 0 is out of range; expected an integer in [1, 1000000]"),
    (["--cluster", "127.0.0.1:8786"], "--cluster 127.0.0.1:8786: expected a Dask scheduler address, tcp://HOST:PORT"),
    (["--out", "{file}"], "--out {file}: is a file; expected a results directory"),
    (["--plot", "{file}"], "--plot {file}: is a file; expected a directory"),
])
def test_bad_options_are_one_line_before_anything_runs(small, tmp_path, args, expect):
    f, _ = small
    args = [a.replace("{file}", str(f)) for a in args]
    r = auvemu("campaign", f, *args, cwd=tmp_path)
    assert r.returncode == 2 and r.stdout == "" and r.stderr.count("\n") == 1
    assert r.stderr.startswith("auvemu: error: " + expect.replace("{file}", str(f))), r.stderr


def test_a_bad_campaign_file_is_one_line_and_nothing_is_written(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text(f"mission: {MISSIONS / 'paper_step.yaml'}\nvary:\n  plant.linear.b1: {{uniform: [1, 0]}}\nsamples: 3\n")
    r = auvemu("campaign", f, cwd=tmp_path)
    assert r.returncode == 2 and r.stderr == (f"auvemu: error: {f}: vary.plant.linear.b1.uniform: [1, 0]: lo 1 is above "
                                              "hi 0; expected [lo, hi] with lo ≤ hi\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml"]
    r = auvemu("campaign", "report", tmp_path, cwd=tmp_path)
    assert r.returncode == 2 and "not a campaign's results directory" in r.stderr


def test_an_unknown_mission_name_in_a_campaign_file_is_one_line(tmp_path):
    from bridge.files.shipped import shipped_missions

    f = tmp_path / "bad.yaml"
    f.write_text((ROOT / "config" / "campaigns" / "robust_linear.yaml").read_text()
                 .replace("mission: ../missions/paper_step.yaml", "mission: paper_stp"))
    r = auvemu("campaign", f, "--samples", "2", "--workers", "1", cwd=tmp_path)
    assert r.returncode == 2 and r.stdout == "" and r.stderr == (
        f"auvemu: error: {f}: mission: paper_stp: no such mission file, nor a shipped mission; did you mean "
        f"'paper_step'? shipped: {', '.join(shipped_missions())}\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml"]


def test_a_directory_for_a_campaign_file_is_said_to_be_one(tmp_path):
    r = auvemu("campaign", tmp_path, "--samples", "2", "--workers", "1", cwd=tmp_path)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr == f"auvemu: error: {tmp_path}: is a directory; expected a campaign file (.yaml)\n"
    assert list(tmp_path.iterdir()) == []


# ---- the shipped campaigns, on a subset of their cases (the full runs: docs/campaigns.md) ----

def _run_shipped(name: str, samples: int, engine, tmp_path):
    """The first `samples` samples of a shipped random campaign: cases of the full campaign. The full
    campaign meets every criterion (docs/campaigns.md), so the subset must meet each criterion a
    subset cannot escape: the per-run ones, and a max (a min) that must stay below (above) a limit.
    A percentile of a subset is not the campaign's: it is computed, and not judged."""
    from bridge.tools.campaign.summary import summarize

    camp = C.load(ROOT / "config" / "campaigns" / f"{name}.yaml", metric_names(), samples=samples)
    assert camp.sampling == "random"
    store = ResultStore.for_campaign(tmp_path / f"{name}.parquet", camp)
    E.run(camp, list(camp.cases()), store, engine)
    rows = list(store.read().values())
    store.close()
    s = summarize(rows, camp.criteria, camp.legs, camp.waypoints, [a.path for a in camp.axes], 1)
    assert s["failures"] == 0
    for c, judged in zip(camp.criteria, s["criteria"]):
        extreme = (c.aggregate == "max" and c.worse_is_higher) or (c.aggregate == "min" and not c.worse_is_higher)
        binding = c.per_run or extreme
        assert judged["value"] is not None and (judged["met"] or not binding), judged
    return s


@pytest.mark.slow
def test_robust_linear_meets_its_requirements(engine, tmp_path):
    """The first 12 of its 200 cases."""
    s = _run_shipped("robust_linear", 12, engine, tmp_path)
    assert s["runs"] == 12
    assert [c["criterion"] for c in s["criteria"]] == [
        "settling_time_2pct_s <= 16", "abs(steady_state_error_deg) <= 0.01", "p95(rudder_total_variation_deg) <= 9"]


@pytest.mark.slow
def test_nps_uncertainty_meets_its_requirements(engine, tmp_path):
    """The first 3 of its 50 samples, flown on both missions."""
    s = _run_shipped("nps_uncertainty", 3, engine, tmp_path)
    assert s["runs"] == 6 and s["status"] == {"ok": 6}
    assert sum(c["per_run"] for c in s["criteria"]) == 4


def test_the_progress_bar_counts_the_runs_done_resumed_ones_included(tmp_path, engine):
    """The engine moves the bar (bridge/tools/progress.py's Bar) to the runs done, counting those
    resumed before, and says nothing of failures while there are none."""
    f = tmp_path / "bar.yaml"
    f.write_text(SMALL.replace("samples: 3", "samples: 2"))
    camp = C.load(f, metric_names())
    cases = list(camp.cases())

    class Recorder:
        def __init__(self):
            self.calls = []

        def set(self, n, *, total=None, desc=None, postfix=None):
            self.calls.append((n, postfix))

    bar = Recorder()
    store = ResultStore.for_campaign(tmp_path / "bar.parquet", camp)
    try:
        stats = E.run(camp, cases[1:], store, engine, done=1, bar=bar)
    finally:
        store.close()
    assert stats.ran == len(cases) - 1 == 3
    ns = [n for n, _ in bar.calls]
    assert ns == sorted(ns) and ns[-1] == len(cases) and ns[0] >= 2  # from the one resumed, one batch at a time
    assert all(p is None for _, p in bar.calls)  # no failures: nothing said


def test_auvemu_campaign_draws_its_bar_on_a_terminal(tmp_path):
    from test_progress import NOW, in_pty

    f = tmp_path / "small.yaml"
    f.write_text(SMALL.replace("samples: 3", "samples: 1"))
    rc, shown, _, _ = in_pty(["campaign", f, "--workers", "1", "--out", tmp_path / "r.parquet"], env=NOW)
    assert rc == 0, shown
    assert re.search(r"small: +100%.*2/2", shown), shown
    rc, shown, _, _ = in_pty(["campaign", f, "--workers", "1", "--out", tmp_path / "q.parquet", "--quiet"], env=NOW)
    assert rc == 0 and "100%|" not in shown and "campaign small: 2 runs (2 ok)" in shown, shown




# ---- a campaign of two missions with a paired variant (docs/campaigns.md "Variants") ----

PAIRED = """\
name: paired
mission:
  - name: step_a
    plant: {model: linear, rudder: {limit_deg: 30, rate_limit_dps: null, lag_s: 0}}
    autopilot: {rate_hz: 50}
    items: [{heading: {heading_deg: 10, hold_s: 20}}]
  - name: step_b
    plant: {model: linear, rudder: {limit_deg: 30, rate_limit_dps: null, lag_s: 0}}
    autopilot: {rate_hz: 50}
    items: [{heading: {heading_deg: 20, hold_s: 20}}]
vary:
  plant.linear.b2: {scale: [0.7, 1.3]}
  seed: {uniform: [0, 1000000]}
samples: 2
seed: 5
worst: 1
variants:
  ideal: {IDEAL}
require:
  - settling_time_2pct_s - settling_time_5pct_s <= 10
  - 'step_b: p95(settling_time_2pct_s) <= 20'
  - p95(rudder_total_variation_deg / ideal.rudder_total_variation_deg) <= 5
  - estimate_yaw_rate_within_3sigma >= 0.9
""".replace("{IDEAL}", "{" + ", ".join(f"sensors.nav.{k}: {'null' if v is None else v}"
                                       for k, v in IDEAL_NAV.items()) + "}")
PAIRED_CRITERION = "p95(rudder_total_variation_deg / ideal.rudder_total_variation_deg) <= 5"


@pytest.fixture(scope="module")
def paired(tmp_path_factory, engine):
    """The paired campaign run in-process on 2 local workers: (its file, its rows)."""
    f, _, rows = run_in_process(tmp_path_factory.mktemp("paired"), "paired", PAIRED, engine)
    assert len(rows) == 8 and all(r["status"] == "ok" for r in rows.values())
    return f, rows


def test_every_case_has_its_twin_flown_with_the_same_draws(paired):
    _, rows = paired
    own = {k: r for k, r in rows.items() if r["variant"] is None}
    twins = [r for r in rows.values() if r["variant"] == "ideal"]
    assert len(own) == len(twins) == 4 and {t["variant_of"] for t in twins} == set(own)
    for t in twins:
        case = own[t["variant_of"]]
        assert (t["index"], t["mission"], t["seed"], t["plant.linear.b2"]) == (
            case["index"], case["mission"], case["seed"], case["plant.linear.b2"])
        assert t["leg1.estimate_yaw_rate_within_3sigma"] is None  # its gyro has no noise: no σ to be within
        assert case["leg1.estimate_yaw_rate_within_3sigma"] > 0.9
        assert t["leg1.rudder_total_variation_deg"] != case["leg1.rudder_total_variation_deg"]  # another run


def test_a_paired_campaign_on_one_worker_gives_the_rows_of_two_and_its_worst_cases_replay(paired, tmp_path):
    """`auvemu campaign` on 1 worker: the rows of the 2-worker run; the paired criterion's value is the
    ratio of each case's rudder TV to its twin's, computed here from the rows; the worst case and its
    twin are written as missions that `auvemu mission` reproduces exactly; `campaign report` says the
    same again."""
    f, rows = paired
    out = tmp_path / "one.parquet"
    r = auvemu("campaign", f, "--workers", "1", "--out", out, "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert stable(ResultStore.existing(out).read()) == stable(rows)
    s = json.loads(r.stdout)
    assert (s["runs"], s["cases"], s["variants"], s["ran"], s["expected"]) == (8, 4, ["ideal"], 8, 8)
    judged = {c["criterion"]: c for c in s["criteria"]}
    assert list(judged) == ["settling_time_2pct_s - settling_time_5pct_s <= 10",
                            "step_b: p95(settling_time_2pct_s) <= 20", PAIRED_CRITERION,
                            "estimate_yaw_rate_within_3sigma >= 0.9"] and all(c["met"] for c in judged.values())
    own = [x for x in rows.values() if x["variant"] is None]
    twin = {x["variant_of"]: x for x in rows.values() if x["variant"] == "ideal"}
    ratios = {x["case_id"]: x["leg1.rudder_total_variation_deg"] / twin[x["case_id"]]["leg1.rudder_total_variation_deg"]
              for x in own}
    assert judged[PAIRED_CRITERION]["value"] == max(ratios.values())  # p95 of 4 samples: the largest
    tails = [x["leg1.settling_time_2pct_s"] - x["leg1.settling_time_5pct_s"] for x in own]
    assert judged["settling_time_2pct_s - settling_time_5pct_s <= 10"]["value"] == max(tails)
    step_b = judged["step_b: p95(settling_time_2pct_s) <= 20"]
    assert step_b["samples"] == 2 and step_b["value"] == max(x["leg1.settling_time_2pct_s"] for x in own
                                                            if x["mission"] == "step_b")
    (worst,) = [w for w in s["worst"] if w["criterion"] == PAIRED_CRITERION]
    assert worst["case_id"] == max(ratios, key=ratios.get) and worst["twins"] == {"ideal": twin[worst["case_id"]][
        "case_id"]}
    for path, row in ((worst["file"], rows[worst["case_id"]]), (worst["twin_files"]["ideal"], twin[worst["case_id"]])):
        leg = run_mission(config.load(mission=path)).report["legs"][0]
        for k, v in leg.items():
            if f"leg1.{k}" in row:
                assert row[f"leg1.{k}"] == (float("inf") if v is None and k.startswith("settling") else v), (path, k)
    assert worst["twin_files"]["ideal"].endswith(f"-1-{worst['case_id']}.ideal.yaml")
    rep = auvemu("campaign", "report", out, "--json", cwd=tmp_path)
    assert rep.returncode == 0, rep.stderr
    again = json.loads(rep.stdout)
    for k in ("runs", "cases", "criteria", "metrics", "worst", "ok"):
        assert again[k] == s[k], k
    text = auvemu("campaign", "report", out, cwd=tmp_path).stdout
    assert "campaign paired: 8 runs (8 ok): 4 cases, each also flown as ideal" in text
    assert re.search(rf"  met     {re.escape(PAIRED_CRITERION)} +value [\d.]+ over 4 samples", text), text
    assert re.search(r"its twin as ideal: .*\.ideal\.yaml", text), text


def test_a_variant_added_or_changed_runs_only_the_twins(paired, tmp_path, engine):
    """The campaign without its variant first (the same identity: the same cases); then with it, the
    same command resumes and runs the 4 twins alone; with the variant's keys changed, 4 new twins,
    and the report leaves the old ones out."""
    f, rows = paired
    plain, stats, _ = run_in_process(tmp_path, "plain", PAIRED.split("variants:")[0] + "require: []\n", engine,
                                     "grow.parquet")
    out = tmp_path / "grow.parquet"
    assert stats.ran == 4 and C.load(f, metric_names()).identity == C.load(plain, metric_names()).identity
    r = auvemu("campaign", f, "--workers", "1", "--out", out, "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert (s["resumed"], s["ran"], s["runs"]) == (4, 4, 8)
    assert stable(ResultStore.existing(out).read()) == stable(rows)
    changed = tmp_path / "changed.yaml"
    assert "sensors.nav.heading_noise_deg: 0," in PAIRED
    changed.write_text(PAIRED.replace("sensors.nav.heading_noise_deg: 0,", "sensors.nav.heading_noise_deg: 0.01,"))
    r = auvemu("campaign", changed, "--workers", "1", "--out", out, "--json", cwd=tmp_path)
    s = json.loads(r.stdout)
    assert (s["resumed"], s["ran"], s["runs"]) == (4, 4, 8)
    stored = ResultStore.existing(out).read()
    assert len(stored) == 12  # the old twins are kept ...
    rep = json.loads(auvemu("campaign", "report", out, "--json", cwd=tmp_path).stdout)
    assert (rep["runs"], rep["cases"], rep["criteria"]) == (8, 4, s["criteria"])  # ... and not judged
