"""Progress bars of the long commands (bridge/tools/progress.py): drawn on stderr only when stdout
and stderr are both terminals, never with --quiet or without tqdm, never before a few seconds,
and never in the way of what goes to stdout; the harness's progress hook leaves a run unchanged
tick for tick. Terminals are real ones: a pseudo-terminal (pty) with a window size.

Nothing asserted depends on how fast the machine is: a bar's frames are drawn at every update
(tqdm's mininterval 0 and miniters 1, no redraw throttle) where a test looks for one, the delay
before a bar is one no run reaches, and the real-time factor is worked out on a clock the test
moves."""

from __future__ import annotations

import fcntl
import json
import os
import pty
import select
import struct
import subprocess
import sys
import termios

import pytest

from bridge.files import config
from bridge.harness.runner import run_mission
from bridge.harness.sim import Simulation, run_scheduler
from bridge.tools import progress
from conftest import MISSIONS, ROOT

SHORT = "name: short\nplant: {model: linear}\nitems:\n  - heading: {heading_deg: 2, hold_s: 20}\n"


def in_pty(args, *, stdout_tty=True, stderr_tty=True, env=None, code=None):
    """Run `auvemu ARGS` (or python -c CODE) with stdout and/or stderr on a pseudo-terminal of
    100 columns; returns (exit status, what the terminal showed, stdout if piped, stderr if piped)."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    cmd = [sys.executable, "-c", code] if code else [sys.executable, "-m", "bridge.cli", *args]
    p = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, cwd=ROOT,
                         stdout=slave if stdout_tty else subprocess.PIPE,
                         stderr=slave if stderr_tty else subprocess.PIPE,
                         env={**os.environ, **(env or {})})
    os.close(slave)
    shown = b""
    while True:
        ready, _, _ = select.select([master], [], [], 0.2)
        if ready:
            try:
                data = os.read(master, 65536)
            except OSError:  # the other side closed: Linux reports EIO
                break
            if not data:
                break
            shown += data
        elif p.poll() is not None:
            break
    out = p.stdout.read().decode() if p.stdout else None
    err = p.stderr.read().decode() if p.stderr else None
    p.wait(timeout=60)
    os.close(master)
    return p.returncode, shown.decode(errors="replace"), out, err


@pytest.fixture
def short_mission(tmp_path):
    p = tmp_path / "short.yaml"
    p.write_text(SHORT)
    return str(p)


NOW = {"TQDM_DELAY": "0", "TQDM_MININTERVAL": "0", "TQDM_MINITERS": "1"}  # tqdm's own variables: the bar at once,
# and every update drawn (no frame skipped because the machine was fast or slow)


def test_a_bar_is_drawn_when_stdout_and_stderr_are_terminals(short_mission):
    rc, shown, _, _ = in_pty(["mission", short_mission], env=NOW)
    assert rc == 0
    assert "mission short: " in shown and "100%|" in shown and "20/20 s simulated" in shown
    assert "× real time" in shown
    assert "item  heading" in shown  # the report follows the bar


def test_the_real_time_factor_is_simulated_over_wall_time(monkeypatch):
    """Shown once half a wall second has passed (before, the ratio is noise), on the bar's own clock."""
    wall = iter([100.0, 100.2, 102.0])
    monkeypatch.setattr(progress.time, "monotonic", lambda: next(wall))
    bar = progress.SimBar("x", quiet=True)
    bar._t0, bar._n0 = next(wall), 0.0  # the run started at wall 100.0, simulated 0
    assert bar._text(4.0, 20.0) == "4/20 s simulated"  # 0.2 s of wall time: no factor yet
    assert bar._text(60.0, None) == "60 s simulated, 30× real time"  # 60 s in 2 wall seconds


def test_no_bar_when_stdout_is_not_a_terminal_and_json_stays_clean(short_mission):
    rc, shown, out, _ = in_pty(["mission", short_mission, "--json"], stdout_tty=False, env=NOW)
    assert rc == 0 and shown == ""
    assert json.loads(out)["mission"] == "short"


def test_no_bar_when_stderr_is_not_a_terminal(short_mission):
    rc, shown, _, err = in_pty(["mission", short_mission], stderr_tty=False, env=NOW)
    assert rc == 0 and err == ""
    assert "item  heading" in shown and "mission short:" not in shown


def test_no_bar_with_quiet(short_mission):
    rc, shown, _, _ = in_pty(["mission", short_mission, "--quiet"], env=NOW)
    assert rc == 0 and "item  heading" in shown and "mission short:" not in shown


def test_no_bar_for_a_run_shorter_than_the_delay(short_mission, terminal, monkeypatch, capsys):
    """No bar before DELAY_S (3 s): made longer than any run here takes, the bar never shows."""
    monkeypatch.setattr(progress, "DELAY_S", 1e6)
    assert cli("mission", short_mission) == 0
    out, err = capsys.readouterr()
    assert "item  heading" in out and err == ""


def test_the_delay_is_given_to_tqdm_unless_its_own_variable_is_set(monkeypatch):
    import tqdm

    seen = []
    monkeypatch.setattr(progress, "shown", lambda quiet=False, stdout=None: True)
    monkeypatch.setattr(tqdm, "tqdm", lambda **kw: seen.append(kw.get("delay")))
    monkeypatch.delenv("TQDM_DELAY", raising=False)
    progress.Bar("x")
    monkeypatch.setenv("TQDM_DELAY", "0")
    progress.Bar("x")
    assert seen == [progress.DELAY_S, None]  # None: tqdm reads TQDM_DELAY itself


def test_without_tqdm_the_commands_run_without_a_bar(short_mission):
    code = ("import sys; sys.modules['tqdm'] = None  # import tqdm now fails\n"
            "from bridge.cli import main\n"
            f"sys.exit(main(['mission', {short_mission!r}]))")
    rc, shown, _, _ = in_pty(None, code=code, env=NOW)
    assert rc == 0 and "item  heading" in shown and "mission short:" not in shown and "Error" not in shown


def test_run_lockstep_prints_its_console_above_the_bar():
    rc, shown, _, _ = in_pty(["run", "--lockstep", "--duration", "30", "--params", "none", "--mission-store", "none",
                              "--mavlink", "udpout:127.0.0.1:9"], env=NOW)
    assert rc == 0
    assert "run: " in shown and "30/30 s simulated" in shown
    assert "   20.0s HEADING_HOLD" in shown and "auvemu: stopped at 30.0 s" in shown


# ---- in-process: each command's bar, with stdout and stderr captured (as if both were terminals) ----

@pytest.fixture
def terminal(monkeypatch):
    """Both streams taken for terminals, no delay, and every update drawn (no redraw throttle,
    tqdm's mininterval 0 and miniters 1); the bar goes to the captured stderr."""
    monkeypatch.setattr(progress, "shown", lambda quiet=False, stdout=None: not quiet)
    monkeypatch.setattr(progress, "DELAY_S", 0.0)
    monkeypatch.setattr(progress, "REDRAW_S", 0.0)
    monkeypatch.delenv("TQDM_DELAY", raising=False)
    monkeypatch.setenv("TQDM_MININTERVAL", "0")
    monkeypatch.setenv("TQDM_MINITERS", "1")


def cli(*args) -> int:
    from bridge.cli import main

    return main(list(args))


def test_fuzz_shows_inputs_and_findings(terminal, capsys):
    assert cli("fuzz", "--target", "files", "--inputs", "40", "--json") == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["inputs"] == 40
    assert "fuzz files: 100%" in err and "40/40" in err and "0 findings" in err


def test_fuzz_quiet_shows_nothing(terminal, capsys):
    assert cli("fuzz", "--target", "files", "--inputs", "10", "--json", "--quiet") == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["inputs"] == 10 and err == ""


def test_bench_tells_which_figure_before_each_and_shows_it(terminal, capsys, monkeypatch):
    from bridge.tools import bench

    told = []
    real = bench.run_bench

    def spy(**kw):
        hook = kw["progress"]
        return real(**{**kw, "progress": lambda i, n, name: (told.append((i, n, name)), hook(i, n, name))})

    monkeypatch.setattr(bench, "run_bench", spy)
    assert cli("bench", "--quick", "--realtime", "0", "--compact") == 0
    out, err = capsys.readouterr()
    assert len(json.loads(out)["results"]) == 8
    names = [name for _, _, name in told]
    assert names[:2] == ["core-linear, 1 × 5 s", "core-nps_auv2, 1 × 5 s"]
    assert names[8:] == ["paced at 10x on loopback", "paced at 10x on mcast", "codec",
                         "a 0.5 MB log downloaded in real time", "a fleet of 1 in lockstep", "a fleet of 3 in lockstep",
                         "a campaign on 1 and 2 local workers", "start-up to the first HEARTBEAT",
                         "done"]  # --realtime 0: no real-time runs
    assert [i for i, _, _ in told] == list(range(17)) and {n for _, n, _ in told} == {16}
    assert "bench: done: 100%" in err and "16/16" in err


def test_compare_shows_each_controller(terminal, capsys, short_mission, monkeypatch):
    """Regression: under load tqdm skipped the `1 of 5` frame (its mininterval), and the test failed.
    The hook's calls say which controller each run is; every one of them is drawn."""
    descs = []
    real = progress.SimBar.__call__

    def spy(self, now_s, end_s, desc=None):
        if desc is not None:
            descs.append(desc)
        return real(self, now_s, end_s, desc)

    monkeypatch.setattr(progress.SimBar, "__call__", spy)
    assert cli("compare", short_mission, "--json") == 0
    out, err = capsys.readouterr()
    assert len(json.loads(out)["runs"]) == 5
    expected = ["compare: smc_paper (sign), 1 of 5", "compare: smc_paper (sat), 2 of 5",
                "compare: hosmc_paper (sign), 3 of 5", "compare: hosmc_paper (sat), 4 of 5", "compare: hosmc, 5 of 5"]
    assert list(dict.fromkeys(descs)) == expected
    assert all(d in err for d in expected)
    assert "100/100 s simulated" in err


def test_soak_shows_hours_real_time_and_memory(terminal, capsys, monkeypatch):
    """The soak's own run is the harness's (tested below); here what the command makes of it."""
    from bridge.tools import soak

    seen = {}

    def fake_run(hours, seed, mission, max_growth_mb, progress=None, max_slope_mb_h=None):
        seen["progress"] = progress
        for t in range(0, 1801, 60):
            progress(float(t), 1800.0)
        return {"ok": True, "failures": []}

    monkeypatch.setattr(soak, "run", fake_run)
    assert cli("soak", "--hours", "0.5") == 0
    out, err = capsys.readouterr()
    assert json.loads(out) == {"ok": True, "failures": []}
    assert "soak: 100%" in err and "0.50/0.5 h simulated" in err and "RSS " in err and " MB" in err
    assert seen["progress"] is not None

    def quiet_run(hours, seed, mission, max_growth_mb, progress=None, max_slope_mb_h=None):
        seen["progress"] = progress
        return {"ok": True, "failures": []}

    monkeypatch.setattr(soak, "run", quiet_run)
    assert cli("soak", "--hours", "0.5", "--quiet") == 0
    assert seen["progress"] is None  # --quiet: no hook at all, the run as before
    assert capsys.readouterr().err == ""


def test_an_inactive_bar_prints_and_draws_nothing(capsys):
    bar = progress.Bar("x", total=10)  # pytest's captured streams are not terminals
    assert not bar.active
    bar.set(5, postfix=lambda: pytest.fail("worked out for nothing"))
    bar.write("a line")
    bar.close()
    assert capsys.readouterr() == ("a line\n", "")


# ---- the harness's hook ------------------------------------------------------------------------------

def test_a_run_with_the_hook_is_the_run_without_it(tmp_path):
    p = tmp_path / "settle.yaml"  # legs that end when settled: the run ends when the mission finishes
    p.write_text("plant: {model: linear}\nitems:\n  - heading: {heading_deg: 10}\n  - heading: {heading_deg: -5}\n")
    cfg = config.load(mission=p)
    calls = []
    plain = run_mission(cfg)
    hooked = run_mission(cfg, progress=lambda now, end: calls.append((now, end)))
    assert hooked.sim.recorder.rows == plain.sim.recorder.rows
    assert hooked.report["legs"] == plain.report["legs"] and hooked.finished and plain.finished
    assert plain.report["sim_time_s"] < cfg.max_duration_s  # it finished, before its limit
    times = [t for t, _ in calls]
    assert times == sorted(times) and times[0] == 1.0 and times[-1] == plain.report["sim_time_s"]
    assert {end for _, end in calls} == {cfg.max_duration_s}
    assert all(b - a <= 1.0 + 1e-9 for a, b in zip(times, times[1:]))  # about once a simulated second


def test_a_stop_requested_inside_the_hook_ends_the_run():
    cfg = config.load(mission=MISSIONS / "paper_step.yaml")
    with Simulation(cfg, record=False) as sim:
        def hook(now, end):
            if now >= 5.0:
                sim.scheduler.request_stop()  # as a signal handler would, between two slices

        run_scheduler(sim.scheduler, 60.0, hook)
        assert sim.scheduler.now_s == 5.0
        run_scheduler(sim.scheduler, None, lambda now, end: sim.scheduler.request_stop() if now >= 7 else None)
        assert sim.scheduler.now_s == 7.0
