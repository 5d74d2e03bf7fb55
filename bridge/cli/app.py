"""The top-level parser and `main()`: a command's arguments go to its own parser, and every user error
ends in one line and exit status 2 (the package's docstring)."""

from __future__ import annotations

import argparse
import os
import sys

from bridge.cli import registry
from bridge.cli.common import EXIT_BUG, EXIT_USAGE, Parser, UsageError, check_options, exit_statuses, version_text
from bridge.cli.entry import EXIT_INTERRUPTED, INTERRUPTED, was_interrupted


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(
        prog="auvemu",
        usage="auvemu COMMAND [options]",
        description="Emulated AUV firmware: sliding-mode heading control over DroneCAN, flown over MAVLink. "
                    "Options may come in any order; `auvemu COMMAND --help` describes a command.",
    )
    ap.add_argument("--version", action="version", version=version_text(),
                    help="the version and the commit of its source, and exit")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")
    ap.commands = sub.choices  # main() hands a command's arguments to its own parser (any order)
    for name in registry.COMMANDS:
        registry.module(name).register(sub, name)
    for name, command in sub.choices.items():
        command.prog = f"auvemu {name}"  # not the top-level usage, in its own usage and errors
        command.epilog = exit_statuses(name)
    return ap


def parse_args(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.Namespace:
    """A command's arguments, its options and operands in any order (`params export --all all.parm`),
    parsed by the command's own parser so that an error shows its usage."""
    import difflib

    commands = parser.commands
    argv = _negative_values(argv)
    if argv and argv[0] in commands:
        args = commands[argv[0]].parse_intermixed_args(argv[1:])
        args.command = argv[0]
        return args
    if argv and not argv[0].startswith("-"):
        near = difflib.get_close_matches(argv[0], list(commands), n=1)
        hint = f" (did you mean '{near[0]}'?)" if near else ""
        parser.error(f"{argv[0]!r} is not a command{hint}; the commands: {', '.join(commands)}")
    return parser.parse_args(argv)


NEGATIVE_VALUES = ("--home",)  # options whose value may start with a minus sign: --home -35.36,149.17, as SITL's


def _negative_values(argv: list[str]) -> list[str]:
    """`--home -35.36,149.17` as `--home=-35.36,149.17`: argparse takes a word starting with '-' for
    an option unless it is a plain number."""
    out = []
    i = 0
    while i < len(argv):
        if argv[i] in NEGATIVE_VALUES and i + 1 < len(argv) and argv[i + 1][:2] in {f"-{d}" for d in "0123456789."}:
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
            continue
        out.append(argv[i])
        i += 1
    return out


def main(argv: list[str] | None = None) -> int:
    """`auvemu ARGS` in this process (sys.argv's unless given): its exit status."""
    try:
        return _main(sys.argv[1:] if argv is None else list(argv))
    except KeyboardInterrupt:
        print(INTERRUPTED, file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # whoever read stdout stopped (`auvemu params list | head`): not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit's flush
        return 0
    except Exception as e:  # a bug: say so in one line unless asked for the traceback
        if was_interrupted(e):  # Ctrl-C in code that turns exceptions into others (a class body being made)
            print(INTERRUPTED, file=sys.stderr)
            return EXIT_INTERRUPTED
        if os.environ.get("AUVEMU_DEBUG"):
            raise
        print(f"auvemu: internal error (a bug; AUVEMU_DEBUG=1 shows the traceback): {type(e).__name__}: {e}",
              file=sys.stderr)
        return EXIT_BUG


def _main(argv: list[str]) -> int:
    from bridge.bus.canbus import BusSpecError
    from bridge.files.config import ConfigError
    from bridge.files.text import OutputError

    if argv and argv[0] in registry.HANDED_OVER:
        return registry.module(argv[0]).main(argv[1:])
    parser = build_parser()
    args = parse_args(parser, argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USAGE
    try:
        check_options(args)
        return args.func(args)
    except (ConfigError, UsageError, OutputError, BusSpecError) as e:
        print(f"auvemu: error: {e}", file=sys.stderr)
        return EXIT_USAGE
