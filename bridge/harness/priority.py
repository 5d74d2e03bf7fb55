"""Real-time scheduling for a paced run: the loop's thread under SCHED_FIFO, and back.

On a shared machine the operating system's fair scheduler lets any busy process delay the
loop's wake-up by a time slice or more (a fleet of 10 vehicles at 50 Hz next to two busy
processes on 2 cores: tick start error p99 9 ms and late ticks at normal priority; 0.05 ms and
none under SCHED_FIFO 20, docs/speed.md). `auvemu run --realtime-priority N` asks Linux for the
fixed-priority policy that real-time control software uses (PX4's POSIX build and cyclictest do
the same), for the loop's thread only and only while the loop runs.

The policy needs root, CAP_SYS_NICE or an RLIMIT_RTPRIO of at least N (`ulimit -r N`). Where
it is refused, or where the platform has no SCHED_FIFO, the run goes on at normal priority and
`RealtimePriority.reason` says why, for one line on the console.

A thread under SCHED_FIFO that never sleeps holds its core until it does (Linux keeps 5 % of
every second for the rest, `/proc/sys/kernel/sched_rt_runtime_us`). A paced loop sleeps between
ticks; a lockstep run never does, so the CLI refuses the option there.
"""
from __future__ import annotations

import errno
import os
from dataclasses import dataclass, field

POLICY = "SCHED_FIFO"


def priority_range() -> tuple[int, int]:
    """The priorities SCHED_FIFO allows here (1…99 on Linux)."""
    if hasattr(os, "sched_get_priority_min") and hasattr(os, "SCHED_FIFO"):
        return os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
    return 1, 99


def check_priority(priority, flag: str = "--realtime-priority") -> int:
    """The priority, or ValueError naming the flag, the value and the range allowed."""
    lo, hi = priority_range()
    if isinstance(priority, bool) or not isinstance(priority, int) or not lo <= priority <= hi:
        raise ValueError(f"{flag} {priority}: expected an integer {lo}…{hi} ({POLICY} priority; higher runs first)")
    return priority


@dataclass
class RealtimePriority:
    """`with RealtimePriority(n):` runs the block on the calling thread under SCHED_FIFO `n` (None:
    unchanged), and restores the thread's policy after. `granted` tells whether it took; `reason`,
    if not, why, in words an operator can act on. `os_` is the module whose sched_* functions are
    used (default: the `os` module; tests pass a fake)."""

    priority: int | None
    os_: object = field(default=None, repr=False)
    granted: bool = False
    reason: str | None = None
    _saved: tuple[int, object] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.priority is not None:
            check_priority(self.priority)

    def __enter__(self) -> "RealtimePriority":
        if self.priority is None:
            return self
        o = self.os_ if self.os_ is not None else os
        if not all(hasattr(o, n) for n in ("sched_setscheduler", "sched_getscheduler", "sched_getparam", "SCHED_FIFO")):
            self.reason = f"this platform has no {POLICY} (Linux has it); running at normal priority"
            return self
        try:
            saved = (o.sched_getscheduler(0), o.sched_getparam(0))
            o.sched_setscheduler(0, o.SCHED_FIFO, o.sched_param(self.priority))
        except OSError as e:
            if e.errno == errno.EPERM:
                self.reason = (f"{POLICY} {self.priority} not permitted (needs root, CAP_SYS_NICE or "
                               f"`ulimit -r {self.priority}`); running at normal priority")
            else:
                self.reason = f"{POLICY} {self.priority} refused: {e.strerror or e}; running at normal priority"
            return self
        self._saved = saved
        self.granted = True
        return self

    def __exit__(self, *exc) -> None:
        if self._saved is not None:
            policy, param = self._saved
            self._saved = None
            try:
                (self.os_ if self.os_ is not None else os).sched_setscheduler(0, policy, param)
            except OSError:  # dropping a privilege cannot be refused on Linux; nothing else to do
                pass

    def describe(self) -> str:
        """One line for the console and the reports."""
        if self.priority is None:
            return "normal priority"
        return f"{POLICY} {self.priority}" if self.granted else (self.reason or "normal priority")

    def summary(self) -> dict:
        return {"requested": self.priority, "policy": POLICY if self.priority is not None else None,
                "granted": self.granted, "reason": self.reason}
