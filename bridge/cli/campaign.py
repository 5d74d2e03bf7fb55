"""`auvemu campaign`: listed in `auvemu --help`; its arguments go to the campaign's own parser
(bridge/tools/campaign/cli.py), with the CLI's one-line usage errors."""

from __future__ import annotations

from bridge.cli.common import Parser


def main(argv: list[str]) -> int:
    from bridge.tools.campaign.cli import main as campaign_main

    return campaign_main(argv, parser_class=Parser)


def register(sub, name: str) -> None:
    # listed here for --help; main() hands `auvemu campaign ...` to bridge.tools.campaign.cli's own parser
    sub.add_parser(name, add_help=False, help="Monte-Carlo runs and sweeps on every core or a Dask cluster "
                                              "(auvemu campaign --help)")
