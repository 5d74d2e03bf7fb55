"""What `auvemu run` keeps in its directory (auvemu.parm, auvemu.parm.seed, auvemu-mission.plan)
is never lost: a store it would write in another format, a directory it cannot write in, a seed
that is not one, and a second run on the same files are each refused at start, in one line, exit
2, with every file as it was (bridge/files/lock.py, bridge/harness/emulator.py `prepare`)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from bridge.files.lock import FileLock, lock_path

RUN = ("run", "--lockstep", "--duration", "1", "--mavlink", "tcpin:127.0.0.1:0", "--quiet")


def auvemu(*args, cwd):
    return subprocess.run([sys.executable, "-m", "bridge.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=300)


def tree(d: Path) -> dict[str, bytes]:
    """Every file under `d` (hidden ones too) and its content."""
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def refused(r, line: str) -> None:
    assert (r.returncode, r.stdout, r.stderr) == (2, "", f"auvemu: error: {line}\n")


def test_a_mission_store_named_for_another_format_is_refused_and_kept(tmp_path):
    """Regression: `--mission-store keep.yaml` was overwritten with a .plan's JSON at the first upload."""
    keep = tmp_path / "keep.yaml"
    keep.write_text("name: mine\nitems:\n  - heading: {heading_deg: 30, hold_s: 10}\n")
    before = tree(tmp_path)
    r = auvemu(*RUN, "--mission", "paper_step", "--mission-store", "keep.yaml", cwd=tmp_path)
    refused(r, "keep.yaml: a mission store is written as a QGroundControl .plan file; expected a name ending in "
               ".plan, not '.yaml' (a mission to fly is --mission FILE; the store keeps the uploads)")
    assert tree(tmp_path) == before


@pytest.mark.parametrize("flag, name, line", [
    ("--params", "gone/p.parm", "gone/p.parm: no such directory {d}/gone"),
    ("--mission-store", "gone/m.plan", "gone/m.plan: no such directory {d}/gone"),
])
def test_a_kept_file_in_a_missing_directory_is_refused_before_the_banner(tmp_path, flag, name, line):
    """Regression: the banner said values "will be kept there" and nothing was ever saved."""
    r = auvemu("run", "--lockstep", "--duration", "1", "--mavlink", "tcpin:127.0.0.1:0", flag, name, cwd=tmp_path)
    refused(r, line.format(d=tmp_path))
    assert tree(tmp_path) == {} and not (tmp_path / "gone").exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes in a read-only directory")
def test_a_kept_file_in_a_read_only_directory_is_refused(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        r = auvemu(*RUN, "--params", "ro/p.parm", cwd=tmp_path)
        refused(r, f"ro/p.parm: cannot write in {ro}: Permission denied")
    finally:
        ro.chmod(0o755)
    assert list(ro.iterdir()) == []


def test_a_log_dir_that_cannot_be_made_is_refused(tmp_path):
    (tmp_path / "afile").write_text("x")
    r = auvemu(*RUN, "--log-dir", "afile/logs", cwd=tmp_path)
    refused(r, f"--log-dir afile/logs: cannot be made: {tmp_path / 'afile'} is a file, not a directory")
    assert tree(tmp_path) == {"afile": b"x"}


@pytest.mark.parametrize("content, reason", [
    (b"not a seed\n", "no seed in it (a line of 32 hex digits), and the vehicle's hardware UID comes from it"),
    (b"\xff\xfe0123\n", "cannot read the seed of the vehicle's hardware UID: not ASCII text"),
])
def test_a_corrupt_seed_is_refused_and_kept(tmp_path, content, reason):
    """Regression: a corrupt auvemu.parm.seed was replaced silently, and the hardware UID changed."""
    (tmp_path / "auvemu.parm.seed").write_bytes(content)
    r = auvemu(*RUN, cwd=tmp_path)
    refused(r, f"auvemu.parm.seed: {reason}; restore it, or remove it for a new UID")
    assert tree(tmp_path) == {"auvemu.parm.seed": content}


def _start_run(cwd: Path) -> subprocess.Popen:
    """`auvemu run` in real time, once it has said where it is (its banner: its files are locked by then)."""
    proc = subprocess.Popen([sys.executable, "-m", "bridge.cli", "run", "--mavlink", "tcpin:127.0.0.1:0"], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for line in proc.stdout:
        if line.startswith("auvemu: mission:"):  # the banner's last line
            return proc
    proc.wait(30)
    raise AssertionError(f"auvemu run ended before it was ready: {proc.stderr.read()}")


def test_a_second_run_on_the_same_files_is_refused_naming_the_first(tmp_path):
    """Regression: two runs in one directory both acknowledged PARAM_SET and auvemu.parm kept the
    last writer's value; both had one UID seed. The second is refused unless given other files."""
    (tmp_path / "auvemu.parm").write_text("CTL_TYPE 1\n")
    first = _start_run(tmp_path)
    try:
        before = tree(tmp_path)
        r = auvemu(*RUN, cwd=tmp_path)
        refused(r, f"auvemu.parm: in use by another auvemu vehicle (PID {first.pid}); it keeps its parameters "
                   "there; give this one another file (--params FILE, or none), or stop that one")
        r = auvemu(*RUN, "--params", "other.parm", cwd=tmp_path)
        refused(r, f"auvemu-mission.plan: in use by another auvemu vehicle (PID {first.pid}); it keeps the missions "
                   "uploaded to it there; give this one another file (--mission-store FILE, or none), or stop that one")
        assert tree(tmp_path) == before  # the refused runs wrote nothing, not even their own seed
        r = auvemu(*RUN, "--params", "other.parm", "--mission-store", "other.plan", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        (tmp_path / "set.parm").write_text("CTL_TYPE 2\n")
        r = auvemu("params", "import", "set.parm", cwd=tmp_path)
        refused(r, f"--params auvemu.parm: in use by a running auvemu vehicle (PID {first.pid}); it keeps its "
                   "parameters there and would overwrite the import; stop it first, or set them from a ground station")
    finally:
        first.send_signal(signal.SIGINT)
        first.communicate(timeout=60)
    assert first.returncode == 0
    assert (tmp_path / "auvemu.parm").read_text() == "CTL_TYPE 1\n"
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".lock")]  # removed at the end


def test_a_lock_left_by_a_dead_process_does_not_block(tmp_path):
    """A killed run leaves its lock file, unlocked (the kernel drops a dead process's locks): the
    next run takes it over, and removes it at its end."""
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale = lock_path(tmp_path / "auvemu.parm")
    stale.write_text(dead.stdout)
    r = auvemu(*RUN, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert not stale.exists()


def test_a_killed_run_leaves_an_unlocked_lock_that_the_next_run_takes(tmp_path):
    first = _start_run(tmp_path)
    first.kill()  # no clean-up at all
    first.wait(30)
    assert lock_path(tmp_path / "auvemu.parm").read_text() == f"{first.pid}\n"
    r = auvemu(*RUN, cwd=tmp_path)
    assert r.returncode == 0, r.stderr


def test_two_emulators_in_one_process_cannot_share_a_parameter_file(tmp_path):
    from bridge.files.params import ParamFileError
    from bridge.harness.emulator import Emulator

    p = tmp_path / "p.parm"
    with Emulator(mavlink=[], params_file=p, mission_file=tmp_path / "a.plan"):
        with pytest.raises(ParamFileError, match=rf"^{p}: in use by another auvemu vehicle \(PID {os.getpid()}\); "):
            Emulator(mavlink=[], params_file=p, mission_file=tmp_path / "b.plan")
        assert not (tmp_path / "b.plan").exists() and not lock_path(tmp_path / "b.plan").exists()
    with Emulator(mavlink=[], params_file=p):  # released at close
        pass


def test_the_lock_is_taken_again_after_its_file_was_removed_by_its_holder(tmp_path):
    """A holder removes its lock file as it releases it; a process that opened the old one takes
    the new one (the inode check), and one lock is never held twice."""
    target = lock_path(tmp_path / "x")
    a = FileLock(target, "x").acquire()
    fd = os.open(target, os.O_RDWR)  # as a second process would, just before `a` releases
    a.release()
    assert not target.exists()
    b = FileLock(target, "x").acquire()
    c = FileLock(target, "x")
    with pytest.raises(OSError, match=rf"^x: in use by another auvemu \(PID {os.getpid()}\)$"):
        c.acquire()
    b.release()
    os.close(fd)


def test_a_campaign_results_directory_is_locked_by_the_same_mechanism(tmp_path):
    pytest.importorskip("pyarrow")
    from bridge.files import campaign as C
    from bridge.tools.campaign.cli import metric_names
    from bridge.tools.campaign.results import ResultsError, ResultStore

    f = tmp_path / "c.yaml"
    f.write_text("name: c\nmission:\n  items: [{heading: {heading_deg: 5, hold_s: 5}}]\n")
    camp = C.load(f, metric_names())
    out = tmp_path / "c.parquet"
    store = ResultStore.for_campaign(out, camp)
    try:
        with pytest.raises(ResultsError) as e:
            ResultStore.for_campaign(out, camp)
        assert str(e.value) == (f"--out {out}: in use by another `auvemu campaign` (PID {os.getpid()}); it writes "
                                "its results there; wait for it, or give another --out")
    finally:
        store.close()
    ResultStore.for_campaign(out, camp).close()
