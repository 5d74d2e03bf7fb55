"""What users edit and keep, read with one-line errors and written atomically.

    config.py    configuration and mission YAML -> one validated SimConfig (the schema table)
    fleet.py     fleet files and --vehicles N -> one checked plan of vehicles (FLEET_SCHEMA), over config
    campaign.py  campaign files: base missions, set, vary, variants, the draws and the cases
    criteria.py  a campaign's require: lines: their grammar, checks and what each computes
    schema.py    JSON Schema of each kind of user file, generated from config's tables
    mission.py   mission items in YAML, QGroundControl .plan and WPL 110; the mission store
    params.py    parameter files (MAVProxy .parm, QGC .params) and the stored parameters
    runlog.py    the full-rate run log (run.csv)
    yamlio.py    the project's YAML loader and dumper
    atomic.py    atomic replacement of a file
    text.py      reading a user's text file; one-line error helpers
    shipped.py   where the shipped configuration, vehicles and missions are

May import `bridge.bus` (bus specs, sensor settings), `autopilot` and `plant`; never the wires
above it, the harness or the tools. `config` imports `mission`, never the other way; `schema`,
`fleet`, `campaign` and `criteria` build on `config`, which imports none of them.
"""

from bridge import _moved


def __getattr__(attr: str):  # bridge.files was a module in 0.1: its names, for one release
    return _moved.old_files_attr(attr)
