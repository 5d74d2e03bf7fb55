"""The `auvemu` command, one module per command behind a small registry (as pip's commands/).

Every user error (a bad configuration key, an unreadable file, an impossible option) ends in one
line on stderr, `auvemu: error: ...`, and exit status 2; nothing is half-written. Set
AUVEMU_DEBUG=1 to get a traceback for an unexpected failure, which is always a bug.

    registry.py   command name -> its module, in the order `auvemu --help` lists them
    entry.py      the process: `auvemu` and `python -m bridge.cli` (Ctrl-C and SIGTERM at any moment)
    app.py        the top-level parser and main()
    common.py     the usage error and exit codes, the checks of options and outputs made before a
                  run, a mission by path or shipped name, the run's plots, the one-line-error parser
    options.py    the options several commands take: --controller/--switching/--plant/--rate,
                  --can/--can-log, the clock, --realtime-priority, --quiet
    run.py        run: one vehicle, or a fleet, for ground stations
    console.py    what run prints meanwhile: status lines, banner, STATUSTEXT, the loop's record
    mission.py    mission FILE, mission convert IN OUT
    compare.py    compare
    split.py      plant and autopilot, the vehicle in two processes over one CAN bus
    params.py, bench.py, soak.py, schema.py
    fuzz.py, campaign.py    list the command and hand its arguments to its own parser (bridge/tools/)

This package face only hands names on, and loads them when first asked for: the process entry
(entry.py) must be inside its Ctrl-C handler before anything slow is imported.
"""

_NAMES = {"Parser": "bridge.cli.common", "UsageError": "bridge.cli.common",  # common first: it sets the BLAS
          "build_parser": "bridge.cli.app", "main": "bridge.cli.app"}        # threads before numpy loads

__all__ = sorted(_NAMES)


def __getattr__(name: str):
    if name not in _NAMES:
        raise AttributeError(f"module 'bridge.cli' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(_NAMES[name]), name)
