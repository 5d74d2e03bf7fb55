"""Everything that meets the outside world: wires, emulated devices, user files, the simulation
harness, the tools and the command line. The firmware is `autopilot/`, the physics `plant/`.

Rooms, from the bottom up; a room imports only the rooms below it (and `autopilot`, `plant`):

    dronecan/   the DroneCAN (UAVCAN v0) wire format: codec and transport, bit-identical to pydronecan
    bus/        CAN buses: opening python-can interfaces, the loopback and in-memory twins, frame
                logs, and the emulated bus nodes (servo, ESC, navigation sensor)
    files/      what users edit and keep: configuration and mission YAML, ground-station mission
                formats, parameter files, the run log, atomic writes, the shipped files
    mavlink/    the vehicle's MAVLink side: links, telemetry and the microservices
    harness/    one vehicle put together and run: the simulation, split processes, the Emulator,
                mission runs and their metrics, the pytest fixtures
    tools/      what measures and exercises the harness: bench, soak, reports and plots, fuzz/
    api.py      the public Python API (`from bridge.api import Emulator`)
    cli/        the `auvemu` command, one module per command (bridge/cli/registry.py)

`tests/test_layout.py` checks these rules on the source. The flat module paths of 0.1
(`bridge.config`, `bridge.sim`, ...) still import, with a DeprecationWarning (`bridge._moved`).
"""

from bridge import _moved

_moved.install()
