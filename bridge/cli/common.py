"""What every command shares: the usage error and the exit codes, the checks of numeric options and
of outputs made before anything runs, a mission file by path or shipped name, the run's plots,
and the parser whose usage errors are one line."""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

# The firmware's linear algebra is on 4×4 matrices at design time; a BLAS thread pool only adds
# threads that spin on this 2-core class of machine and disturb the loop's timing.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


EXIT_DIVERGED = 1  # the run's simulation diverged: its report (printed) has null metrics
EXIT_USAGE = 2
EXIT_BUG = 3
EXIT_CODES_HELP = ("exit status: 0 done; 1 the simulation diverged (the report says where; its metrics are null); "
                   "2 a usage error (one line on stderr); 3 an internal error (a bug); 130 interrupted")


class UsageError(Exception):
    pass


# options that must be finite and positive (or, zero_ok, not negative): (attribute, flag, what it is, zero_ok)
POSITIVE_OPTIONS = (("speedup", "--speedup", "times real time", False),
                    ("duration", "--duration", "simulated seconds", False), ("wait", "--wait", "seconds", False),
                    ("realtime", "--realtime", "seconds (0 skips the run)", True),
                    ("log_download", "--log-download", "megabytes (0 skips the download)", True),
                    ("repeats", "--repeats", "runs per figure", False))


def check_options(args) -> None:
    """What argparse cannot judge, before anything runs: NaN, infinities, zero and negative values;
    a --plot without matplotlib (refused at the start, not after the whole run)."""
    if getattr(args, "plot", None):
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise UsageError(f"--plot {args.plot}: plotting needs matplotlib: pip install 'auvemu[plot]'") from None
    for attr, flag, what, zero_ok in POSITIVE_OPTIONS:
        x = getattr(args, attr, None)
        if x is None:
            continue
        if not (math.isfinite(x) and (x >= 0 if zero_ok else x > 0)):
            raise UsageError(f"{flag} {x:g}: expected a finite number {'≥' if zero_ok else '>'} 0 of {what}")


def _log_directory(path: str | None) -> None:
    """Refuse a --log-dir that could not hold the run's logs, before anything opens and without
    writing anything: an existing one must be a writable directory; a missing one, made by the
    run, needs its nearest existing parent to be one."""
    if path is None:
        return
    p = Path(path)
    if p.exists():
        if not p.is_dir():
            raise UsageError(f"--log-dir {path}: is a file; expected a directory for the run's logs")
        if not os.access(p, os.W_OK | os.X_OK):
            raise UsageError(f"--log-dir {path}: the directory cannot be written")
        return
    parent = p.absolute().parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise UsageError(f"--log-dir {path}: cannot be made: {parent} is a file, not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"--log-dir {path}: cannot be made: {parent} cannot be written")


def _logs_opened(emus, owner=None) -> None:
    """After start-up, before the first tick: a --log-dir the system refused to make (which the
    checks above cannot foresee, e.g. under /proc, or as root) stops the run, closed, as a usage
    error; a vehicle run through the API would go on without its logs and say so."""
    for emu in emus:
        if emu.log_failures:
            path, reason = next(iter(emu.log_failures.items()))
            (owner or emu).close()
            raise UsageError(f"--log-dir {path}: {reason}")


def _writable_output(path: str, flag: str, in_place: bool = True) -> None:
    """Refuse an output that cannot be written, before a long run: its directory missing, or not
    writable. An output written in place (a plot, a frame log) may also be an existing writable
    file in a read-only directory; one written atomically (a temporary file renamed) may not."""
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{flag} {path}: is a directory; expected a file name")
    if in_place and p.exists():
        if not os.access(p, os.W_OK):
            raise UsageError(f"{flag} {path}: the file cannot be written")
        return
    parent = p.resolve().parent
    if not parent.is_dir():
        raise UsageError(f"{flag} {path}: no such directory {parent}")
    if not os.access(parent, os.W_OK):
        raise UsageError(f"{flag} {path}: cannot write in {parent}")


def _mission_path(arg: str) -> Path:
    """A mission file: the path as given, else a shipped mission by its name (paper_step, or
    paper_step.yaml), wherever auvemu is installed."""
    from bridge.files.shipped import path_or_shipped

    try:
        return path_or_shipped(arg, "missions", "mission")
    except ValueError as e:
        raise UsageError(str(e)) from None


def _plot_report(path: str, report: dict, sim, cfg) -> None:
    """The run's time plots (and its track, with waypoints) as `auvemu mission --plot` draws them."""
    from bridge.tools.report import plot_run

    wps = report.get("waypoints") or []
    plot_run(path, sim.recorder.columns(), f"{cfg.name}: {report['controller']} on {cfg.plant_name}", wps or None,
             (cfg.initial.north_m, cfg.initial.east_m))


# what each command's exit status 1 means, beyond the statuses every command shares (EXIT_STATUSES)
EXIT_ONE = {
    "soak": "a limit was broken (memory growth, its slope, time drift)",
    "fuzz": "a finding",
    "campaign": "a criterion failed, or a run did not finish",
}


def exit_statuses(command: str) -> str:
    """The exit statuses of `auvemu COMMAND`, for the end of its --help."""
    one = f" 1 {EXIT_ONE[command]};" if command in EXIT_ONE else ""
    ok = "0 stopped by Ctrl-C or SIGTERM once running, as at the end of its duration" if command == "run" else "0 done"
    return (f"Exit status: {ok};{one} 2 a usage error or a file or option refused (one line on stderr, nothing "
            f"written); 3 an internal error (a bug); 130 interrupted (Ctrl-C or SIGTERM).")


def version_text() -> str:
    """`auvemu --version` and the run's banner: the package's version (its metadata) and the commit
    of its source (the checkout's, or the one the wheel was built from)."""
    from autopilot.build import git_hash, package_version

    commit = git_hash()
    return f"auvemu {package_version()} ({f'git {commit[:12]}' if commit else 'commit unknown'})"


class Parser(argparse.ArgumentParser):
    """argparse, with a command's usage errors in one line as every other user error:
    `auvemu: error: COMMAND: MESSAGE; usage: USAGE`, exit status 2. Also: no option taken by a
    prefix of its name (`--speed 2` is not --speedup), a misspelt option answered with "did you
    mean", an empty value (`--plot ''`) refused rather than taken for no option, and the exit
    statuses at the end of every command's --help."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs["allow_abbrev"] = False
        super().__init__(*args, **kwargs)
        command = (self.prog or "").removeprefix("auvemu").strip()
        if command and self.epilog is None:
            self.epilog = exit_statuses(command)

    def parse_known_args(self, args=None, namespace=None):
        ns, extras = super().parse_known_args(args, namespace)
        for action in self._actions:
            value = getattr(ns, action.dest, None) if action.dest != argparse.SUPPRESS else None
            if value == "" or (isinstance(value, list) and "" in value):
                what = action.metavar or "a value"
                if action.option_strings:
                    self.error(f"{action.option_strings[-1]} '': an empty value; expected {what} (leave the option "
                               "out for its default)")
                self.error(f"{what} '': an empty value; expected {what}")
        return ns, extras

    def error(self, message: str):
        message += self._did_you_mean(message)
        formatter = self.formatter_class(prog=self.prog, width=100_000)  # no wrapping: one line
        formatter.add_usage(self.usage, self._actions, self._mutually_exclusive_groups, prefix="")
        usage = ""
        for line in (" ".join(line.split()) for line in formatter.format_help().splitlines()):
            if line:  # a usage of several forms, one a line, reads "A | B"; a wrapped one is one line again
                usage += (" | " if line.startswith(self.prog + " ") else " ") + line if usage else line
        command = self.prog.removeprefix("auvemu").strip()
        self.exit(EXIT_USAGE, f"auvemu: error: {command + ': ' if command else ''}{message}; usage: {usage} "
                              f"({self.prog} --help says more)\n")

    def _did_you_mean(self, message: str) -> str:
        """For `unrecognized arguments: --spedup 2`: the nearest option of this parser's."""
        import difflib

        if not message.startswith("unrecognized arguments: "):
            return ""
        options = [o for a in self._actions for o in a.option_strings if o.startswith("--")]
        for word in message.removeprefix("unrecognized arguments: ").split():
            if word.startswith("--"):
                near = difflib.get_close_matches(word.split("=", 1)[0], options, n=1, cutoff=0.6)
                if near:
                    return f" (did you mean {near[0]}?)"
        return ""
