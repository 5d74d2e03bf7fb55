"""Ctrl-C (SIGINT to the process group, as a terminal sends it) and SIGTERM at any moment of a
command: exit status 130 and one line on stderr, never a traceback (bridge/cli/entry.py); a
campaign keeps what finished, stops its workers and leaks nothing.

The moments are events the test sees, not times: the child runs under `python -v`, which writes a
line to stderr as each module is imported (and, at exit, as Python clears its modules), so the
signal goes out when the child has reached a given import of its start-up, of a worker's, or
reports a finished run."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys

import pytest

from conftest import ctrl_c_as_in_a_terminal

# what `python -v` itself writes on stderr (the imports, the site set-up, the clean-up at exit)
VERBOSE = re.compile(r"^(#|import |Processing |Adding directory|PyThreadState_Clear: |\[\d+\] removing |"
                     r"p?\[\d\] |Python \d|Type \"help\")")


def interrupt_at(args, moment, sig, cwd) -> tuple[int, list[str]]:
    """Run `auvemu ARGS` under `python -v`, send `sig` when `moment(line, lines)` is true of a line of
    its stderr; its exit status and what it wrote on stderr besides -v's own lines. No process it
    started may outlive it."""
    proc = subprocess.Popen([sys.executable, "-v", "-m", "bridge.cli", *map(str, args)], cwd=cwd,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=ctrl_c_as_in_a_terminal,
                            env={**os.environ, "COLUMNS": "100"})
    lines: list[str] = []
    try:
        for line in proc.stderr:
            lines.append(line)
            if moment(line, lines):
                break
        else:
            raise AssertionError("the command ended before the moment: " + "".join(lines[-20:]))
        if sig == signal.SIGINT:
            os.killpg(proc.pid, sig)  # a terminal's Ctrl-C reaches every process of the group
        else:
            proc.send_signal(sig)  # a service manager, `kill` or `timeout` signal the process alone
        _, rest = proc.communicate(timeout=120)
        assert not living(proc.pid), f"processes the command started outlived it: {living(proc.pid)}"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    own = [_own_part(line.rstrip("\n")) for line in [*lines, *rest.splitlines(True)]]
    return proc.returncode, [line for line in own if line]


def _own_part(line: str) -> str:
    """What the command itself wrote on a line of its stderr. The signal may cut a line of -v's
    short (its write returns EINTR, and the handler runs before the newline is written): the
    command's own line then follows on the same line, `# code object from ...auvemu: interrupted`."""
    if not VERBOSE.match(line):
        return line
    cut = line.find("auvemu: ")
    return line[cut:] if cut > 0 else ""


def living(group: int) -> list[str]:
    """The processes of a process group still running (not zombies, which are only waiting for
    whoever inherited them to note their end)."""
    found = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        state, _ppid, pgrp = stat.rsplit(")", 1)[1].split()[:3]
        if int(pgrp) == group and state != "Z":
            found.append(stat[:stat.rindex(")") + 1])
    return found


def imported(module: str, nth: int = 1):
    """The moment the nth import of `module` (in any process of the command) is done."""
    def moment(line, lines):
        return line.startswith(f"import '{module}'") and sum(x.startswith(f"import '{module}'") for x in lines) >= nth

    return moment


# modules every command loads at start, in the order it does (~0.3 s from the first to the last)
START = ("bridge.cli.app", "yaml", "numpy", "autopilot.params", "bridge.files.mission", "bridge.files.config")


@pytest.mark.parametrize("module", START)
@pytest.mark.parametrize("argv", [("params", "list"), ("schema", "mission"), ("mission", "paper_step", "--json")],
                         ids=lambda a: a[0])
def test_ctrl_c_while_a_command_starts_is_one_line_and_130(argv, module, tmp_path):
    status, err = interrupt_at(argv, imported(module), signal.SIGINT, tmp_path)
    assert (status, err) == (130, ["auvemu: interrupted"])


@pytest.mark.parametrize("module", ("bridge.cli.app", "numpy", "bridge.files.config"))
def test_sigterm_while_a_command_starts_is_one_line_and_130(module, tmp_path):
    status, err = interrupt_at(("params", "list"), imported(module), signal.SIGTERM, tmp_path)
    assert (status, err) == (130, ["auvemu: interrupted"])


def test_ctrl_c_while_python_shuts_down_prints_nothing_more(tmp_path):
    """After the command's output, while Python clears its modules: the process ends at once, by the
    signal (the shell shows 130) or with 130, and says no more than its usage error said."""
    status, err = interrupt_at(("params", "list", "--params", tmp_path / "no.badext"),
                               lambda line, lines: line.startswith("# cleanup"), signal.SIGINT, tmp_path)
    assert status in (130, -signal.SIGINT)
    assert not any("Traceback" in line or "Error" in line for line in err), err
    said = [line for line in err if line.startswith("auvemu")]  # (-v's last line may be cut off by the end)
    assert said[0].startswith("auvemu: error: --params ") and said[1:] in ([], ["auvemu: interrupted"]), err


BIG = """\
name: big
mission:
  name: short_step
  plant: {model: linear}
  autopilot: {rate_hz: 20}
  items: [{heading: {heading_deg: 10, hold_s: 30}}]
vary:
  seed: {uniform: [0, 1000000]}
samples: 200
seed: 5
"""
FINISHED = re.compile(r"^auvemu campaign: \d+/200 ok case ")


def _first_run(line, lines):
    return bool(FINISHED.match(line))


CAMPAIGN_MOMENTS = {
    "driver imports dask": imported("distributed"),
    "driver imports the cluster": imported("distributed.deploy.local"),
    "a pool process starts": imported("numpy", nth=2),  # the driver imported it first
    "a worker imports the harness": imported("bridge.harness.runner"),
    "first run finished": _first_run,
}


@pytest.mark.parametrize("sig", (signal.SIGINT, signal.SIGTERM), ids=("SIGINT", "SIGTERM"))
@pytest.mark.parametrize("moment", CAMPAIGN_MOMENTS)
def test_a_campaign_stops_at_any_moment_keeping_what_finished(moment, sig, tmp_path):
    """From the driver's imports through the pool's start-up to its runs: 130, the one line that
    says what is saved, nothing leaked (no `leaked semaphore` from multiprocessing's tracker), no
    process of the campaign left, and the runs the line counts are the ones on disk."""
    pytest.importorskip("distributed")
    pytest.importorskip("pyarrow")
    from bridge.tools.campaign.results import ResultStore

    (tmp_path / "big.yaml").write_text(BIG)
    out = tmp_path / "big.parquet"
    status, err = interrupt_at(("campaign", "big.yaml", "--workers", "2", "--verbose", "--out", out),
                               CAMPAIGN_MOMENTS[moment], sig, tmp_path)
    # the processes write -v's lines to one pipe, so a line may be cut into another: what counts is
    # what auvemu says, and that nothing else says Traceback, Error, Warning or leaked
    tail = [line for line in err if line.startswith("auvemu") and not FINISHED.match(line)]
    assert status == 130, err
    assert not [line for line in err if re.search(r"Traceback|Error|Warning|leaked", line)], err
    assert len(tail) == 1, err
    m = re.fullmatch(r"auvemu campaign: interrupted; (\d+) of 200 runs are saved in (.*); the same command resumes",
                     tail[0])
    assert m and m.group(2) == str(out), err
    saved = len(ResultStore.existing(out).read()) if (out / "_campaign.json").exists() else 0
    assert int(m.group(1)) == saved < 200


def test_a_ctrl_c_that_lands_in_a_finalizer_is_raised_outside_it():
    """Python does not raise an exception from a finalizer (a __del__, a weakref callback: imports
    run them) but prints `Exception ignored in ...`; a Ctrl-C landing there would be lost, and the
    command would run on to exit 0 (seen once in the suite's start-up moments). The process's hook
    sends it again, so that it is raised where the command is."""
    code = """if True:
        import sys, threading
        from bridge.cli import entry
        sys.unraisablehook = entry._unraisable
        class Finalized:
            def __del__(self):
                raise KeyboardInterrupt
        try:
            Finalized()
            threading.Event().wait(60)
            print("not interrupted")
        except KeyboardInterrupt:
            print("interrupted")
    """
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       preexec_fn=ctrl_c_as_in_a_terminal)
    assert (r.stdout, r.stderr) == ("interrupted\n", "")
