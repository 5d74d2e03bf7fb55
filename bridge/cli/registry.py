"""The commands of `auvemu`, by name: the module that holds each, in the order `auvemu --help` lists
them (as pip's commands/ and MAVProxy's modules).

A command module has `register(sub, name)`, which adds the command's parser to the subparsers
`sub`, its function set as `func`. A command handed over also has `main(argv)`: its arguments go,
before the top-level parser is built, to a parser of its own.
"""

from __future__ import annotations

import importlib
from types import ModuleType

COMMANDS = {
    "mission": "bridge.cli.mission",
    "compare": "bridge.cli.compare",
    "plant": "bridge.cli.split",
    "autopilot": "bridge.cli.split",
    "bench": "bridge.cli.bench",
    "soak": "bridge.cli.soak",
    "schema": "bridge.cli.schema",
    "fuzz": "bridge.cli.fuzz",
    "campaign": "bridge.cli.campaign",
    "params": "bridge.cli.params",
    "run": "bridge.cli.run",
}
HANDED_OVER = ("fuzz", "campaign")  # their own parsers (bridge/tools/fuzz, bridge/tools/campaign) read their arguments


def module(name: str) -> ModuleType:
    """The module of the command `name`."""
    return importlib.import_module(COMMANDS[name])
