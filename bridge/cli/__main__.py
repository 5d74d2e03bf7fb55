"""`python -m bridge.cli`: the `auvemu` command."""

import sys

from bridge.cli.entry import command

if __name__ == "__main__":
    sys.exit(command())
