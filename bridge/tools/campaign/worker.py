"""What a worker process runs: one case of a campaign, in lockstep, in-process.

A worker (a Dask worker process, local or on a cluster) imports this module once and runs many cases
with `run_case`. The case arrives as one stand-alone mission mapping; it is validated and assembled
as `auvemu mission` does with a file (a combination that fails only once assembled is this case's
error, status `invalid`), run in lockstep on the bus it names (the campaign's default: memory), and
its report returned: every leg and waypoint metric, the run's figures, and a heading trace. A run
whose plant diverged (bridge.harness.runner's report) has status `diverged`, its metrics null.

The per-run timeout is a watchdog thread: at the deadline it raises CaseTimeout in the thread that
runs the case (the simulation is Python, so it stops at its next bytecode); if that thread is stuck
in C code (a blocking call) the watchdog records the case as timed out with the scheduler and ends
the worker process, whose nanny starts a fresh one; the scheduler gives the case to a worker again,
which finds the record and returns the timeout without running it.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import signal
import socket
import threading
import time
from functools import lru_cache
from pathlib import Path

STATUSES = ("ok", "invalid", "error", "timeout", "crashed", "diverged")
TRACE_DT_S = 0.1  # heading traces at 10 Hz ...
TRACE_MAX_POINTS = 2000  # ... or coarser, for long missions
KILL_GRACE_S = 5.0  # after the timeout, how long a case stuck in C code gets before its worker is ended
KILLED_EXIT = 75
METADATA_KEY = "auvemu-campaign"


class CaseTimeout(BaseException):
    """Raised in the case's thread at its deadline (a BaseException: no `except Exception` in the
    simulation swallows it)."""


def simulate(cfg):
    """Run one assembled configuration to its end: `auvemu mission`'s run."""
    from bridge.harness.runner import run_mission

    return run_mission(cfg)


def run_case(task: dict) -> dict:
    """One case: {"case_id", "mission" (a stand-alone mission mapping), "source", "timeout_s",
    "identity"} -> its result (see `result_of`)."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = {"case_id": task["case_id"], "status": "ok", "error": None, "worker": worker_name(),
           "sim_time_s": None, "finished": None, "legs": [], "waypoints": [], "trace": None}
    client = _dask_client()
    if client is not None:
        reason = client.get_metadata([METADATA_KEY, task["identity"], task["case_id"]], None)
        if reason is not None:  # a worker was ended on this case before: its reason stands
            out.update(status="timeout", error=reason, wall_time_s=time.perf_counter() - t0,
                       cpu_time_s=time.process_time() - c0)
            return out
    try:
        with _watchdog(task["timeout_s"], client, [METADATA_KEY, task["identity"], task["case_id"]]):
            run = _run(task)
        out.update(result_of(run))
        if run.report.get("divergence"):  # its metrics are null: it fails the campaign as a run that did not finish
            from bridge.tools.report import divergence_text

            out.update(status="diverged", error=divergence_text(run.report["divergence"]))
    except CaseTimeout:
        out.update(status="timeout", error=f"stopped after the per-run timeout of {task['timeout_s']:g} s")
    except _Invalid as e:
        out.update(status="invalid", error=str(e))
    except Exception as e:  # noqa: BLE001 -- any failure of one run is that case's error, the campaign goes on
        out.update(status="error", error=_one_line(f"{type(e).__name__}: {e}"))
    out["wall_time_s"] = time.perf_counter() - t0
    out["cpu_time_s"] = time.process_time() - c0  # the worker process's CPU, all its threads
    return out


class _Invalid(Exception):
    pass


def _run(task: dict):
    from bridge.files import config

    try:
        cfg = config.assemble([config.check_layer(task["mission"], task["source"])])
        config.check_reach(cfg)
    except config.ConfigError as e:
        raise _Invalid(str(e)) from None
    return simulate(cfg)


def result_of(run) -> dict:
    """The metrics of a MissionRun as a campaign row holds them: a leg's settling time that never came
    is +inf (a leg without a step has none: None), as are the waypoints' figures."""
    from bridge.harness.metrics import SETTLING_KEYS

    legs = []
    for m in run.report["legs"]:
        m = dict(m)
        for k in SETTLING_KEYS:
            if m[k] is None and m["overshoot_pct"] is not None:
                m[k] = math.inf
        legs.append(m)
    cols = run.columns
    return {"sim_time_s": run.report["sim_time_s"], "finished": run.finished, "legs": legs,
            "waypoints": [dict(w) for w in run.report.get("waypoints") or []],
            "trace": trace(cols, run.sim.rate_hz)}


def trace(cols: dict, rate_hz: int) -> dict | None:
    """The heading ψ(t) and its setpoint, every TRACE_DT_S (at most TRACE_MAX_POINTS), as float32."""
    import numpy as np

    n = len(cols["t_s"])
    if n == 0:
        return None
    step = max(1, round(rate_hz * TRACE_DT_S), math.ceil(n / TRACE_MAX_POINTS))
    return {"t0_s": float(cols["t_s"][0]), "dt_s": step / rate_hz,
            "heading_deg": cols["heading_deg"][::step].astype(np.float32),
            "setpoint_deg": cols["setpoint_deg"][::step].astype(np.float32)}


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _one_line(text: str, limit: int = 300) -> str:
    from bridge.files.text import one_line

    return one_line(" ".join(text.split()), limit)


# ---- the watchdog -------------------------------------------------------------------------------

_lock = threading.Lock()


class _watchdog:
    """Raise CaseTimeout in this thread after `timeout_s`; end the process KILL_GRACE_S later if the
    thread is still in the case (stuck in C code), having told the scheduler why."""

    def __init__(self, timeout_s: float, client, key: list) -> None:
        self.timeout_s, self.client, self.key = timeout_s, client, key
        self.thread = threading.get_ident()
        self.active = False
        self.timers: list[threading.Timer] = []

    def __enter__(self):
        with _lock:
            self.active = True
        for delay, fn in ((self.timeout_s, self._interrupt), (self.timeout_s + KILL_GRACE_S, self._kill)):
            t = threading.Timer(delay, fn)
            t.daemon = True
            t.start()
            self.timers.append(t)
        return self

    def __exit__(self, *exc) -> None:
        with _lock:
            self.active = False
        for t in self.timers:
            t.cancel()

    def _interrupt(self) -> None:
        with _lock:
            if self.active:
                ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(self.thread), ctypes.py_object(CaseTimeout))

    def _kill(self) -> None:
        with _lock:
            if not self.active:
                return
        reason = (f"stopped after the per-run timeout of {self.timeout_s:g} s; the run did not return to Python "
                  f"within {KILL_GRACE_S:g} s more, so its worker process was ended")
        if self.client is not None:
            try:
                self.client.set_metadata(self.key, reason)
            except Exception:  # noqa: BLE001 -- the scheduler is gone: the case ends as crashed instead
                pass
            os._exit(KILLED_EXIT)
        # not under Dask (a bare in-process run): nothing restarts this process, so leave it to the caller


def _dask_client():
    """The Dask client of the worker running this task, or None outside a Dask worker."""
    try:
        from distributed import get_client, get_worker
    except ImportError:
        return None
    try:
        get_worker()
    except ValueError:
        return None
    return get_client()


# ---- what the driver asks every worker before it submits --------------------------------------

@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """A hash of the code that decides a run's results (autopilot/, plant/, bridge/): a driver and its
    workers must run the same code for their rows to agree."""
    root = Path(__file__).resolve().parents[3]
    h = hashlib.sha256()
    for pkg in ("autopilot", "plant", "bridge"):
        for p in sorted((root / pkg).rglob("*.py")):
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()[:16]


def probe() -> dict:
    """Run on every worker before a campaign: what it runs, and the harness imported (once)."""
    import bridge.harness.runner  # noqa: F401 -- imported here once, not in the first case

    return {"code": code_fingerprint(), "worker": worker_name()}


def dask_setup(worker) -> None:  # noqa: ARG001 -- Dask's preload hook for the local pool's workers
    """The local pool's workers ignore Ctrl-C: the driver stops them (a terminal sends SIGINT to the
    whole process group)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
