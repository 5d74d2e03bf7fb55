"""The `auvemu` process: what the console script and `python -m bridge.cli` run.

A Ctrl-C (SIGINT) or a SIGTERM at any moment ends the command with one line on stderr,
`auvemu: interrupted`, and exit status 130, never a traceback: while the command's code is still
being imported (numpy, pymavlink and the rest take a few tenths of a second), while it runs (its
own handler: `auvemu run` stops its vehicle cleanly and exits 0, `auvemu campaign` keeps the runs
that finished), and while Python shuts down after it. SIGTERM is taken as Ctrl-C, so that a
service manager or `timeout` stops a command as cleanly as a terminal does.

This module imports nothing of auvemu until it is inside the handler: the package faces above it
(`bridge`, `bridge.cli`) load in a few milliseconds.
"""

from __future__ import annotations

import os
import signal
import sys

EXIT_INTERRUPTED = 130
INTERRUPTED = "auvemu: interrupted"


def _terminated(signum, frame):
    raise KeyboardInterrupt  # SIGTERM stops a command as Ctrl-C does


def _exit_now(signum, frame):
    """After the command: Python is shutting down (threads joined, files flushed); a signal then
    ends the process at once, with the same line and status, rather than a traceback from
    Python's shutdown."""
    try:
        sys.stderr.write(INTERRUPTED + "\n")
    except Exception:  # noqa: BLE001 -- stderr itself may be what was interrupted
        pass
    _flush_and_exit(EXIT_INTERRUPTED)


_default_unraisable = sys.unraisablehook


def _unraisable(unraisable) -> None:
    """A Ctrl-C that lands while Python runs a finalizer (a __del__, a weakref's callback: the
    imports make them) is not raised but printed as `Exception ignored in ...`, and the command
    would go on as if never interrupted. It is sent again, from a thread, to be raised outside
    (should that land in a finalizer too, it comes back here, and is sent again)."""
    if unraisable.exc_type is not None and issubclass(unraisable.exc_type, KeyboardInterrupt):
        import _thread  # (a signal sent from here would be raised, and ignored, within this hook; a
        # threading.Thread's start() waits for the thread, and would be that)

        _thread.start_new_thread(os.kill, (os.getpid(), signal.SIGINT))
        return
    _default_unraisable(unraisable)


def was_interrupted(e: BaseException) -> bool:
    """Whether `e` is, or was caused by, a Ctrl-C: Python turns an exception raised while a class is
    made (a dataclass field's __set_name__) into a RuntimeError whose cause it is."""
    seen = set()
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def command(argv: list[str] | None = None) -> int:
    """Run `auvemu ARGS` (sys.argv's unless given) as the process does; its exit status. An
    interrupted command ends the process here, after what Python does at exit: CPython 3.11, once
    a Ctrl-C has ended code run by `exec` of a string (as dataclasses make their methods, while a
    module loads), kills itself with SIGINT at exit however the exception was handled, and the
    status would be the signal's rather than 130."""
    sys.unraisablehook = _unraisable
    try:
        signal.signal(signal.SIGTERM, _terminated)
        from bridge.cli.app import main

        status = main(argv)
    except BaseException as e:  # before main's own handler was reached, or after it returned
        if not was_interrupted(e):
            raise
        signal.signal(signal.SIGINT, _exit_now)
        print(INTERRUPTED, file=sys.stderr, flush=True)
        status = EXIT_INTERRUPTED
    signal.signal(signal.SIGINT, _exit_now)
    signal.signal(signal.SIGTERM, _exit_now)
    if status == EXIT_INTERRUPTED:
        _finish_and_exit(status)
    return status


def _finish_and_exit(status: int) -> None:
    """What Python does at exit, then the exit with `status`: threads joined, the atexit functions
    (multiprocessing's, which remove its semaphores, among them), the output flushed."""
    import atexit
    import threading

    try:
        threading._shutdown()  # as Py_FinalizeEx does first: the non-daemon threads end
        atexit._run_exitfuncs()
        _stop_resource_tracker()
    except BaseException:  # noqa: BLE001 -- a second Ctrl-C: leave at once
        pass
    _flush_and_exit(status)


def _stop_resource_tracker() -> None:
    """multiprocessing's resource tracker (a child process that a campaign's pool starts) ends
    when the last holder of its pipe closes it; closed here and waited for, it has ended before
    this process does, so that nothing the command started outlives it."""
    rt = sys.modules.get("multiprocessing.resource_tracker")
    tracker = getattr(rt, "_resource_tracker", None)
    if tracker is None:
        return
    stop = getattr(tracker, "_stop", None)  # Python 3.12 and later
    if stop is not None:
        stop()
        return
    fd, pid = getattr(tracker, "_fd", None), getattr(tracker, "_pid", None)
    if fd is None or pid is None:
        return
    os.close(fd)
    tracker._fd = tracker._pid = None
    try:
        os.waitpid(pid, 0)
    except ChildProcessError:  # already reaped
        pass


def _flush_and_exit(status: int) -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # noqa: BLE001 -- a closed pipe: nothing more can be said
            pass
    os._exit(status)
