"""One vehicle put together and run: plant, bus nodes, bus and firmware on one scheduler.

    sim.py       the in-process simulation and its tick order; a run's progress hook
    split.py     the plant and the autopilot as two processes over one bus
    emulator.py  the Emulator (public as `bridge.api.Emulator`): MAVLink, logs, stores, stepping
    fleet.py     the Fleet (public as `bridge.api.Fleet`): several Emulators on one clock, one shared endpoint
    priority.py  a paced run's loop under SCHED_FIFO (`--realtime-priority N`), and back
    runner.py    a mission run in lockstep and its report
    metrics.py   the control-quality metrics, one definition everywhere
    fixtures.py  the pytest fixtures (`auvemu_vehicle`, `mav_client`, `auvemu_fleet`, `fleet_client`),
                 registered as a pytest plugin

May import every room below it (`files`, `bus`, `dronecan`, `mavlink`); never `bridge.tools`
or the CLI.
"""
