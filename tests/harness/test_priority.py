"""Real-time priority for paced runs (bridge/harness/priority.py, `--realtime-priority N`)."""

from __future__ import annotations

import errno
import os
import types

import pytest

from bridge import cli
from bridge.harness import priority
from bridge.harness.priority import RealtimePriority, check_priority


class FakeOs:
    """The sched_* calls of the `os` module, recorded; `refuse` makes sched_setscheduler fail as
    Linux does without the privilege."""

    SCHED_OTHER, SCHED_FIFO = 0, 1

    def __init__(self, refuse: int | None = None) -> None:
        self.refuse = refuse
        self.policy, self.param = self.SCHED_OTHER, types.SimpleNamespace(sched_priority=0)
        self.calls: list[tuple[int, int]] = []

    sched_param = staticmethod(lambda p: types.SimpleNamespace(sched_priority=p))

    def sched_getscheduler(self, pid):
        return self.policy

    def sched_getparam(self, pid):
        return self.param

    def sched_setscheduler(self, pid, policy, param):
        assert pid == 0  # the calling thread only
        if self.refuse is not None and policy == self.SCHED_FIFO:
            raise OSError(self.refuse, os.strerror(self.refuse))
        self.calls.append((policy, param.sched_priority))
        self.policy, self.param = policy, param


def test_the_block_runs_under_fifo_and_the_policy_is_restored_after():
    fake = FakeOs()
    with RealtimePriority(20, os_=fake) as p:
        assert (fake.policy, fake.param.sched_priority) == (fake.SCHED_FIFO, 20)
        assert p.granted and p.reason is None and p.describe() == "SCHED_FIFO 20"
    assert fake.calls == [(fake.SCHED_FIFO, 20), (fake.SCHED_OTHER, 0)]
    assert p.summary() == {"requested": 20, "policy": "SCHED_FIFO", "granted": True, "reason": None}


def test_the_policy_is_restored_when_the_run_raises():
    fake = FakeOs()
    with pytest.raises(KeyboardInterrupt):
        with RealtimePriority(5, os_=fake):
            raise KeyboardInterrupt
    assert fake.policy == fake.SCHED_OTHER


def test_without_the_privilege_the_run_goes_on_and_says_how_to_get_it():
    fake = FakeOs(refuse=errno.EPERM)
    with RealtimePriority(30, os_=fake) as p:
        assert fake.policy == fake.SCHED_OTHER
    assert not p.granted and fake.calls == []
    assert p.reason == ("SCHED_FIFO 30 not permitted (needs root, CAP_SYS_NICE or `ulimit -r 30`); "
                        "running at normal priority")
    assert p.summary()["granted"] is False


def test_another_refusal_names_the_system_error():
    with RealtimePriority(30, os_=FakeOs(refuse=errno.EINVAL)) as p:
        pass
    assert p.reason == f"SCHED_FIFO 30 refused: {os.strerror(errno.EINVAL)}; running at normal priority"


def test_a_platform_without_sched_fifo_runs_at_normal_priority():
    with RealtimePriority(10, os_=types.SimpleNamespace()) as p:
        pass
    assert not p.granted and p.reason == "this platform has no SCHED_FIFO (Linux has it); running at normal priority"


def test_no_priority_asked_changes_nothing():
    fake = FakeOs()
    with RealtimePriority(None, os_=fake) as p:
        pass
    assert fake.calls == [] and not p.granted and p.describe() == "normal priority"


@pytest.mark.parametrize("bad", [0, 100, -1, 1.5, True, "20"])
def test_a_priority_out_of_range_is_refused_with_the_range(bad):
    lo, hi = priority.priority_range()
    with pytest.raises(ValueError) as e:
        check_priority(bad)
    assert str(e.value) == f"--realtime-priority {bad}: expected an integer {lo}…{hi} (SCHED_FIFO priority; " \
                           "higher runs first)"


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="Linux only: this platform has no SCHED_FIFO")
def test_on_this_machine_the_real_call_either_takes_and_is_undone_or_says_why():
    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    with RealtimePriority(1) as p:
        inside = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    after = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    assert after == before
    if p.granted:
        assert inside == (os.SCHED_FIFO, 1)
    else:
        assert inside == before and "not permitted" in p.reason


def _paced_run(monkeypatch, capsys, fake, *extra):
    monkeypatch.setattr(priority, "os", fake)
    code = cli.main(["run", "--duration", "0.2", "--speedup", "20", "--params", "none", "--mission-store", "none",
                     "--mavlink", "udpout:127.0.0.1:9", "--realtime-priority", "15", *extra])
    return code, capsys.readouterr()


def test_a_refused_priority_is_one_line_on_stderr_and_the_run_goes_on(monkeypatch, capsys):
    fake = FakeOs(refuse=errno.EPERM)
    code, out = _paced_run(monkeypatch, capsys, fake, "--quiet")
    assert code == 0 and out.out == ""
    assert out.err == ("auvemu: --realtime-priority 15: SCHED_FIFO 15 not permitted (needs root, CAP_SYS_NICE or "
                       "`ulimit -r 15`); running at normal priority\n")


def test_a_granted_priority_is_announced_and_undone_after_the_loop(monkeypatch, capsys):
    fake = FakeOs()
    code, out = _paced_run(monkeypatch, capsys, fake)
    assert code == 0 and "auvemu: loop under SCHED_FIFO 15\n" in out.out
    assert fake.calls == [(fake.SCHED_FIFO, 15), (fake.SCHED_OTHER, 0)]


def test_a_fleet_loop_takes_the_priority_too(monkeypatch, capsys):
    fake = FakeOs()
    code, out = _paced_run(monkeypatch, capsys, fake, "--vehicles", "2", "--base-port", "0", "--quiet")
    assert code == 0 and out.err == "" and fake.calls == [(fake.SCHED_FIFO, 15), (fake.SCHED_OTHER, 0)]
