"""`auvemu fuzz`: listed in `auvemu --help`; its arguments go to the fuzz campaign's own parser
(bridge/tools/fuzz/campaign.py), with the CLI's one-line usage errors."""

from __future__ import annotations

from bridge.cli.common import Parser


def main(argv: list[str]) -> int:
    from bridge.tools.fuzz.campaign import main as fuzz_main

    return fuzz_main(argv, parser_class=Parser)


def register(sub, name: str) -> None:
    # listed here for --help; main() hands `auvemu fuzz ...` to bridge.tools.fuzz.campaign's own parser
    sub.add_parser(name, add_help=False, help="the long fuzzing campaign (auvemu fuzz --help); prints JSON")
