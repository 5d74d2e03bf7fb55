"""Running a campaign's cases on Dask distributed: a local pool of long-lived worker processes (a Dask
LocalCluster on this machine's cores) or the workers of a Dask scheduler (`--cluster
tcp://HOST:8786`), through the same code: `Client.submit` of `worker.run_case` per case and
`as_completed`, rows stored as each batch of runs arrives.

As many cases are in flight as the workers have threads: a worker holds the one case it runs, so a
worker that dies takes no innocent case with it, and Ctrl-C cancels nothing that has not started.
A worker that dies while running a case (a crash) is restarted by its nanny and the scheduler tries
the case again up to its `allowed-failures` (the local pool: once); then the case is recorded as
crashed. A case past its timeout is stopped by the worker's watchdog (`worker.py`).
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import time
from dataclasses import dataclass
from typing import Callable

from bridge.files.campaign import Campaign, Case
from bridge.tools.campaign import worker as W
from bridge.tools.campaign.results import ResultStore, row_of

CONNECT_TIMEOUT_S = 5.0  # a scheduler that does not answer: a one-line error within 10 s
WORKERS_TIMEOUT_S = 60.0  # a scheduler without workers
LOCAL_ALLOWED_FAILURES = 1  # the local pool retries a case whose worker died once, then calls it crashed


class CampaignError(Exception):
    """A problem running a campaign (the cluster, its workers), as one line."""


def _silence_dask() -> None:
    for name in ("distributed", "distributed.scheduler", "distributed.worker", "distributed.nanny",
                 "distributed.core", "distributed.comm", "distributed.client"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


class Engine:
    """A Dask client on a local pool or a cluster. Use as a context manager."""

    def __init__(self, workers: int | None = None, cluster: str | None = None) -> None:
        try:
            with signals_held():  # the threads Dask starts as it loads must inherit the mask (signals_held)
                import dask
                from distributed import Client, LocalCluster
        except ImportError:
            raise CampaignError("campaigns need Dask distributed and pyarrow: pip install 'auvemu[campaign]'") \
                from None
        _silence_dask()
        self.cluster = self.client = None
        self.address = cluster
        if cluster is not None:
            try:
                self.client = Client(cluster, timeout=f"{CONNECT_TIMEOUT_S}s", set_as_default=False)
            except (OSError, TimeoutError, ValueError) as e:
                raise CampaignError(f"--cluster {cluster}: cannot reach a Dask scheduler there "
                                    f"({type(e).__name__}: {_first_line(e)}); is `dask scheduler` running, "
                                    "and is the address tcp://HOST:PORT?") from None
            try:
                self.client.wait_for_workers(1, timeout=WORKERS_TIMEOUT_S)
            except (TimeoutError, OSError):
                self.client.close()
                raise CampaignError(f"--cluster {cluster}: no worker joined the scheduler in {WORKERS_TIMEOUT_S:g} s; "
                                    "start `dask worker` processes pointed at it") from None
        else:
            n = workers or local_cores()
            preload = list(dask.config.get("distributed.worker.preload", []) or []) + ["bridge.tools.campaign.worker"]
            settings = {"distributed.scheduler.allowed-failures": LOCAL_ALLOWED_FAILURES,
                        "distributed.worker.preload": preload,
                        "distributed.scheduler.worker-saturation": 1.0,
                        # a worker's event loop wakes as seldom as it may while a case runs in its other thread:
                        # no statistical profiler sampling the case every 10 ms, the loop's own watchdog tick
                        # once a second instead of every 20 ms, the system monitor every 5 s (each wake-up
                        # takes the GIL from the case, which on a loaded machine costs a time slice)
                        "distributed.worker.profile.enabled": False,
                        "distributed.admin.tick.interval": "1s",
                        "distributed.admin.system-monitor.interval": "5s"}
            # the pool's processes must not get the terminal's Ctrl-C (the driver stops them cleanly), and a
            # Ctrl-C or SIGTERM while they start must not leave half a cluster: both wait until it is up
            try:
                with signals_held(), dask.config.set(settings):
                    self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                                dashboard_address="127.0.0.1:0", worker_dashboard_address=None,
                                                silence_logs=logging.CRITICAL, memory_limit=0)
                    self.client = Client(self.cluster, set_as_default=False)
            except BaseException:  # a Ctrl-C held during the start-up is raised as the block ends
                self.close()
                raise
            self.address = self.cluster.scheduler_address
        try:
            self._check_workers()
        except BaseException:  # a refusal, or a Ctrl-C now
            self.close()
            raise

    def _check_workers(self) -> None:
        """Every worker runs this code (the same fingerprint), and has imported the harness."""
        try:
            found = self.client.run(W.probe)
        except Exception as e:  # noqa: BLE001 -- a worker without auvemu, or an older one
            raise CampaignError(f"the workers at {self.address} cannot run auvemu's campaign code "
                                f"({type(e).__name__}: {_first_line(e)}); install the same auvemu on every worker "
                                "host") from None
        here = W.code_fingerprint()
        other = {a: r["code"] for a, r in found.items() if r["code"] != here}
        if other:
            addr, code = next(iter(other.items()))
            raise CampaignError(f"the worker {addr} runs other auvemu code (fingerprint {code}, here {here}); "
                                "its rows would not agree with this machine's: install this version there")

    @property
    def threads(self) -> int:
        return max(1, sum(self.client.nthreads().values()))

    @property
    def workers(self) -> int:
        return len(self.client.nthreads())

    def close(self) -> None:
        """Stop the client and the local pool; a Ctrl-C meanwhile waits until they are gone (then raised)."""
        with signals_held():
            try:
                if self.client is not None:
                    self.client.close()
            finally:
                if self.cluster is not None:
                    self.cluster.close()

    def __enter__(self) -> "Engine":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@contextlib.contextmanager
def signals_held():
    """Ctrl-C (SIGINT) and SIGTERM held for the block, then raised as KeyboardInterrupt if one came.

    SIGINT is blocked (pthread_sigmask) rather than ignored: a blocked signal stays pending and is
    delivered when the block ends, where an ignored one (the old SIG_IGN around the pool's start)
    was lost, and the whole campaign ran. The mask is inherited by the threads started meanwhile
    and by the processes they start, so the pool's workers, started by Dask's threads, never get
    the terminal's Ctrl-C: hence `import distributed`, which starts some of those threads, is in
    such a block too. SIGTERM, sent to this process alone, is only noted: a handler, unlike a
    mask, is not inherited by a new program."""
    if not _main_thread():
        yield
        return
    from multiprocessing import resource_tracker

    # started now, not inside the block: its start unblocks SIGINT and SIGTERM in the thread that starts it
    resource_tracker.ensure_running()
    came: list[int] = []
    old_term = signal.signal(signal.SIGTERM, lambda signum, frame: came.append(signum))
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # a pending Ctrl-C is raised here
        if came:
            raise KeyboardInterrupt


def local_cores() -> int:
    """The cores this process may run on (`--workers`' default)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _first_line(e: BaseException) -> str:
    return (str(e).strip().splitlines() or [""])[0][:200]


@dataclass
class RunStats:
    ran: int = 0
    failed: int = 0
    wall_time_s: float = 0.0
    interrupted: bool = False


def task_of(campaign: Campaign, case: Case) -> dict:
    return {"case_id": case.case_id, "mission": campaign.case_mapping(case), "timeout_s": campaign.timeout_s,
            "identity": campaign.identity, "source": f"{campaign.name} case {case.case_id}"}


def run(campaign: Campaign, cases: list[Case], store: ResultStore, engine: Engine, *, done: int = 0,
        on_row: Callable[[dict], None] | None = None, bar=None) -> RunStats:
    """Run `cases` on the engine's workers; each batch of finished runs is stored before the next is
    awaited. `bar`, a bridge.tools.progress.Bar, is moved to the runs done (`done` before these)
    with the failures so far. KeyboardInterrupt (Ctrl-C) stops cleanly: what finished is stored, the rest cancelled,
    and the interrupt is raised again."""
    from distributed import as_completed
    from asyncio import CancelledError

    from distributed.client import FutureCancelledError

    stats = RunStats()
    pending = list(reversed(cases))  # popped from the end: index order
    by_key: dict[str, Case] = {}
    t0 = time.perf_counter()
    ac = as_completed([], with_results=True, raise_errors=False, loop=engine.client.loop)

    def submit_more() -> None:
        room = engine.threads - ac.count()
        while room > 0 and pending:
            case = pending.pop()
            fut = engine.client.submit(W.run_case, task_of(campaign, case), key=f"auvemu-case-{case.case_id}",
                                       pure=False, retries=0)
            by_key[fut.key] = case
            ac.add(fut)
            room -= 1

    try:
        submit_more()
        for batch in ac.batches():  # (future, its result or its error), the results fetched as they finish
            rows = []
            for fut, result in batch:
                case = by_key.pop(fut.key)
                if fut.status == "cancelled" or isinstance(result, (FutureCancelledError, CancelledError)):
                    continue
                if fut.status == "error":  # (type, exception, traceback): KilledWorker and the like, the run never returned
                    result = {"status": "crashed", "error": _crash_reason(result[1]), "worker": None, "wall_time_s": None}
                fut.release()
                rows.append(row_of(case, result, campaign))
            submit_more()  # the workers start on the next cases while this batch is written
            store.append(rows)
            for row in rows:
                stats.ran += 1
                stats.failed += row["status"] != "ok"
                if on_row:
                    on_row(row)
            if bar is not None:
                bar.set(done + stats.ran, postfix=f"{stats.failed} failed" if stats.failed else None)
    except KeyboardInterrupt:
        stats.interrupted = True
        try:
            engine.client.cancel(list(ac.futures) if hasattr(ac, "futures") else [])
        except Exception:  # noqa: BLE001 -- the cluster may be going away too
            pass
        raise
    finally:
        stats.wall_time_s = time.perf_counter() - t0
    return stats


def _crash_reason(e: BaseException) -> str:
    name = type(e).__name__
    if name == "KilledWorker":
        return ("the worker process running it died (a crash, or killed from outside) on every try; Dask: "
                + W._one_line(str(e), 200))
    return W._one_line(f"{name}: {e}", 300)


def rate_per_minute(n: int, seconds: float) -> float | None:
    return 60.0 * n / seconds if seconds > 0 and n else None

