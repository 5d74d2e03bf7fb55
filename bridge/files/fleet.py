"""Fleet files (`config/fleets/*.yaml`) and `--vehicles N`: several vehicles for one ground station.

The conventions are ArduPilot's multi-instance SITL's: vehicle i (0-based) has system ID i+1 and
serves `tcpin:127.0.0.1:5760+10·i`, and every vehicle sends to one shared ground-station endpoint,
`udpout:127.0.0.1:14550`, where QGroundControl lists each system and MAVSDK's `systems()` returns
them all. A fleet file lists the vehicles:

    name: survey_pair
    config: ../default.yaml          # what every vehicle starts from (optional)
    vehicles:
      - name: alpha
        sysid: 1
        mission: ../missions/lawnmower.yaml
      - name: bravo
        sysid: 2
        vehicle: ../vehicles/nps_auv2.yaml
        home: {lat_deg: 36.8030, lon_deg: -121.8773}
        mission: ../missions/lawnmower.yaml
        environment: {current: {speed_mps: 0.3, direction_deg: 90}}

Each vehicle entry takes the keys of VEHICLE_KEYS and, as configuration overrides, every key of
a configuration file (SCHEMA's, `autopilot:`, `events:`, `items:`). A vehicle's configuration is,
later layers winning: the embedded defaults, a vehicle file, the fleet's `config:` (or
`--config`), its mission file, its own entry, then the command line's overrides. Paths are
relative to the fleet file. Each vehicle's sensor-noise seed is its configuration's plus its
index in the list, unless its entry sets `seed:`, so that no two vehicles draw the same noise.

`--vehicles N` is N copies of one configuration: system IDs 1…N, and vehicle i's home 50·i m
abeam of the first's (to starboard of the initial heading, as sim_vehicle.py's
`--auto-offset-line` moves each instance's home), so that its initial position and a north/east
mission move with it and tracks do not overlap.

Everything is checked before anything opens, and a clash is one line naming the fleet file (or
`--vehicles N`), the two vehicles and what they share: a system ID, a name (which names the log
directory), a TCP port, a parameter file, a mission store, a CAN log or plot, or the CAN channel
of a bus that is not in-process. In-process buses (memory, loopback, virtual) are private to
each vehicle: `virtual:NAME` becomes `virtual:NAME-<vehicle>`.
"""

from __future__ import annotations

import math
import string
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping

from bridge.bus.canbus import BusSpec
from bridge.files import config
from bridge.files.config import SCHEMA, ConfigError, Leaf
from bridge.files.shipped import relative_or_shipped
from bridge.files.text import show

MAX_VEHICLES = 250
SPACING_M = 50.0  # --vehicles: abeam distance between neighbours
PORT_STEP = 10  # ArduPilot SITL: instance i serves 5760 + 10·i
DEFAULT_BASE_PORT = 5760
DEFAULT_GROUND_STATION = "udpout:127.0.0.1:14550"
TEMPLATE_FIELDS = ("name", "sysid", "index")  # what a per-vehicle path may hold: auvemu-{sysid}.parm

# The keys of a vehicle entry that are the fleet's, not the configuration's.
VEHICLE_KEYS: dict[str, Leaf] = {
    "name": Leaf("str", None, nullable=True,
                 doc="auv<sysid>; names the vehicle on the console and its log directory, DIR/<name>/"),
    "sysid": Leaf("int", None, 1, 254, nullable=True, doc="the vehicle's place in the list, from 1"),
    "mission": Leaf("str", None, nullable=True, doc="no mission; the vehicle waits for one from a ground station. "
                    "A path relative to the fleet file, or a shipped mission's name"),
    "tcp_port": Leaf("int", None, 0, 65535, nullable=True,
                     doc="base_port + 10 × its index; 0: any free port"),
    "params": Leaf("str", None, nullable=True,
                   doc="auvemu-<sysid>.parm in the current directory (--params); 'none': not kept"),
    "mission_store": Leaf("str", None, nullable=True,
                          doc="auvemu-mission-<sysid>.plan in the current directory (--mission-store); "
                              "'none': not kept"),
}
# The configuration sections a vehicle entry takes besides SCHEMA's keys (as a configuration file does).
CONFIG_SECTIONS = ("autopilot", "events", "items")
# One vehicle entry: VEHICLE_KEYS, SCHEMA's keys (its `name` is the vehicle's), and CONFIG_SECTIONS.
VEHICLE_SCHEMA: dict = {**VEHICLE_KEYS, **{k: v for k, v in SCHEMA.items() if k not in VEHICLE_KEYS}}

FLEET_SCHEMA: dict = {
    "name": Leaf("str", "", doc="the file's name"),
    "description": Leaf("str", ""),
    "config": Leaf("str", "", doc="a configuration file every vehicle starts from, relative to this file; "
                                  "'': the embedded default"),
    "base_port": Leaf("int", DEFAULT_BASE_PORT, 0, 65535 - PORT_STEP * (MAX_VEHICLES - 1),
                      doc="vehicle i (0-based) serves tcpin:127.0.0.1:base_port+10·i; 0: any free port"),
    "ground_station": Leaf("str", DEFAULT_GROUND_STATION,
                           doc="the MAVLink endpoint every vehicle shares (a pymavlink connection string); "
                               "'none': none"),
    "vehicles": [VEHICLE_SCHEMA],  # a list (1 to MAX_VEHICLES) of mappings, each checked against VEHICLE_SCHEMA
}


class FleetError(ConfigError):
    """A fleet that cannot start, as one line naming the fleet file (or --vehicles N), the vehicles
    and the problem."""


@dataclass(frozen=True)
class VehiclePlan:
    index: int  # 0-based place in the fleet
    name: str
    sysid: int
    cfg: config.SimConfig  # its configuration, system ID and seed set
    mission: str | None = None  # the mission file it flies (None: no --mission / mission:)
    tcp_port: int | None = None  # its own tcpin:127.0.0.1:PORT (0: any free port; None: none)
    params: str | None = None  # its parameter file (None: not kept)
    mission_store: str | None = None
    can_log: str | None = None
    plot: str | None = None
    bus: BusSpec | None = None  # the bus it runs on (the configuration's unless --can)
    given: frozenset = frozenset()  # the keys its fleet-file entry gave


@dataclass(frozen=True)
class FleetPlan:
    source: str  # the fleet file, or "--vehicles N"
    name: str
    vehicles: tuple[VehiclePlan, ...]
    ground_station: tuple[str, ...] = (DEFAULT_GROUND_STATION,)
    ground_station_from: str | None = None  # the file's key that gave it, for its errors (None: --mavlink)

    def __len__(self) -> int:
        return len(self.vehicles)


# ---------------------------------------------------------------------------------------------
# Building a plan
# ---------------------------------------------------------------------------------------------


def plan(
    fleet_file: str | Path | None = None,
    vehicles: int | None = None,
    *,
    config_file: str | Path | None = None,
    mission: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    params: str | None = None,
    mission_store: str | None = None,
    can_log: str | None = None,
    plot: str | None = None,
    bus: BusSpec | None = None,
    base_port: int | None = None,
    ground_station: tuple[str, ...] | list[str] | None = None,
) -> FleetPlan:
    """The checked plan of a fleet: a fleet file, or `vehicles` copies of a configuration.

    `params`, `mission_store`, `can_log` and `plot` are per-vehicle paths for every vehicle that
    does not give its own; they may hold {name}, {sysid} and {index} (auvemu-{sysid}.parm); None:
    no file. `base_port` and `ground_station` replace the fleet file's. Raises FleetError (or
    ConfigError from a configuration layer), one line, before anything is opened or written."""
    if (fleet_file is None) == (vehicles is None):
        raise FleetError("a fleet is a fleet file (--fleet FILE) or a number of vehicles (--vehicles N); give one")
    if fleet_file is not None:
        if mission is not None:
            raise FleetError(f"{fleet_file}: --mission {mission}: a fleet file gives each vehicle its mission "
                             "(mission: under each vehicle); remove --mission")
        fleet = _load_file(Path(fleet_file), config_file, overrides, base_port, ground_station)
    else:
        fleet = _copies(vehicles, config_file, mission, overrides, base_port, ground_station)
    return _finish(fleet, params=params, mission_store=mission_store, can_log=can_log, plot=plot, bus=bus)


def _copies(n: Any, config_file, mission, overrides, base_port, ground_station) -> FleetPlan:
    source = f"--vehicles {n}"
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_VEHICLES:
        raise FleetError(f"{source}: expected a whole number of vehicles from 1 to {MAX_VEHICLES}")
    base = config.load(config=config_file, mission=mission, overrides=overrides)
    port0 = DEFAULT_BASE_PORT if base_port is None else base_port
    _check_ports(source, port0, n)
    from autopilot.geo import LocalFrame

    frame = LocalFrame(base.home_lat_deg, base.home_lon_deg)
    abeam = base.initial.heading_rad + math.pi / 2  # to starboard
    out = []
    for i in range(n):
        lat, lon = frame.to_geodetic(SPACING_M * i * math.cos(abeam), SPACING_M * i * math.sin(abeam))
        cfg = replace(base, home_lat_deg=lat, home_lon_deg=lon)
        out.append(_vehicle(cfg, i, f"auv{i + 1}", i + 1, str(mission) if mission is not None else None,
                            port0 + PORT_STEP * i if port0 else 0))
    gs = tuple(ground_station) if ground_station is not None else (DEFAULT_GROUND_STATION,)
    return FleetPlan(source, f"{n} vehicles", tuple(out), gs)


def _vehicle(cfg: config.SimConfig, index: int, name: str, sysid: int, mission: str | None, tcp_port: int | None,
             seed: int | None = None, **kw) -> VehiclePlan:
    params = {**cfg.params, "MAV_SYS_ID": sysid}
    cfg = replace(cfg, params=params, seed=(cfg.seed + index) % 2**32 if seed is None else seed)
    return VehiclePlan(index, name, sysid, cfg, mission, tcp_port, **kw)


def _check_ports(source: str, base_port: int, n: int) -> None:
    if isinstance(base_port, bool) or not isinstance(base_port, int) or not 0 <= base_port <= 65535:
        raise FleetError(f"{source}: base port {show(base_port)}: expected a TCP port in [0, 65535] (0: any free port)")
    top = base_port + PORT_STEP * (n - 1)
    if base_port and top > 65535:
        raise FleetError(f"{source}: base port {base_port}: vehicle {n} would serve TCP port {top}, beyond 65535; "
                         f"expected at most {65535 - PORT_STEP * (n - 1)} for {n} vehicles")


def _load_file(path: Path, config_file, overrides, base_port, ground_station) -> FleetPlan:
    src = str(path)
    data = config.read_yaml(path)  # ConfigError: unreadable, not YAML, duplicate keys
    for k in data:  # against every top-level key, `vehicles` too (checked on its own below)
        if k not in FLEET_SCHEMA:
            raise config._unknown(src, "", k, FLEET_SCHEMA)
    top = {k: v for k, v in data.items() if k != "vehicles"}
    tree = config._check_tree(top, {k: v for k, v in FLEET_SCHEMA.items() if k != "vehicles"}, src, "")
    tree = {**{k: leaf.default for k, leaf in FLEET_SCHEMA.items() if k != "vehicles"}, **tree}
    if "vehicles" not in data:
        raise FleetError(f"{src}: vehicles: missing; expected a list of 1 to {MAX_VEHICLES} vehicles")
    entries = data["vehicles"]
    if not isinstance(entries, list) or not 1 <= len(entries) <= MAX_VEHICLES:
        got = f"{len(entries)} vehicles" if isinstance(entries, list) else config._show(entries)
        raise FleetError(f"{src}: vehicles: {got}; expected a list of 1 to {MAX_VEHICLES} vehicles")
    base_dir = path.parent
    if config_file is not None:
        base_layers = [config.load_layer(config_file)]
    elif tree["config"]:
        base_layers = [config.load_layer(base_dir / tree["config"])]
    else:
        base_layers = []
    cli = _override_layer(overrides)
    port0 = tree["base_port"] if base_port is None else base_port
    _check_ports(src, port0, len(entries))
    out = []
    for i, entry in enumerate(entries):
        where = f"vehicles[{i}]"
        if not isinstance(entry, dict):
            raise FleetError(f"{src}: {where}: {config._show(entry)} is not allowed; expected a mapping of a "
                             "vehicle's keys (name, sysid, mission, ... and configuration overrides)")
        own = config._check_tree({k: v for k, v in entry.items() if k in VEHICLE_KEYS}, VEHICLE_KEYS, src, where)
        rest = {k: v for k, v in entry.items() if k not in VEHICLE_KEYS}
        for k in rest:
            if k not in SCHEMA and k not in CONFIG_SECTIONS:
                raise config._unknown(src, where, k, (*VEHICLE_KEYS, *(k2 for k2 in SCHEMA if k2 not in VEHICLE_KEYS),
                                                      *CONFIG_SECTIONS))
        if own.get("mission") is not None and "items" in rest:
            raise FleetError(f"{src}: {where}: mission and items: give the vehicle's mission one way, not both")
        sysid = own.get("sysid") or i + 1
        name = own.get("name") or f"auv{sysid}"
        _check_name(src, where, name)
        files = list(base_layers)
        mission = None
        if own.get("mission"):
            try:  # a path relative to the fleet file, or a shipped mission's name
                mission = str(relative_or_shipped(own["mission"], base_dir, "missions", "mission"))
            except ValueError as e:
                raise FleetError(f"{src}: {where}.mission: {e}") from None
            try:
                files.append(config.load_mission_layer(mission))
            except ConfigError as e:  # the mission's own line, said as the fleet file's
                raise FleetError(f"{src}: {where}.mission: {own['mission']}: "
                                 f"{str(e).removeprefix(mission + ': ')}") from None
        mine = config.check_layer(rest, f"{src}: {where}", base_dir)
        if mine.params.get("MAV_SYS_ID", sysid) != sysid:
            raise FleetError(f"{src}: {where}: autopilot.mavlink.system_id {mine.params['MAV_SYS_ID']} differs from "
                             f"the vehicle's sysid {sysid}; give the system ID as sysid only")
        cfg = config.assemble([*files, mine] + ([cli] if cli is not None else []))
        if not any(layer.tree.get("name") for layer in (*files, mine)):
            # named as the configuration or mission file it flies would be on its own (its report's `mission`)
            last = files[-1].source if files else ""
            cfg = replace(cfg, name=Path(last).stem if last.endswith((".yaml", ".yml")) else "default")
        tcp = own.get("tcp_port")
        if tcp is None:
            tcp = port0 + PORT_STEP * i if port0 else 0
        out.append(_vehicle(cfg, i, name, sysid, mission, tcp, seed=cfg.seed if "seed" in rest else None,
                            params=_given_path(own, "params", base_dir),
                            mission_store=_given_path(own, "mission_store", base_dir),
                            given=frozenset(entry)))
    gs = tuple(ground_station) if ground_station is not None else (
        () if tree["ground_station"] in ("", "none") else (tree["ground_station"],))
    return FleetPlan(src, tree["name"] or path.stem, tuple(out), gs,
                     None if ground_station is not None else f"{src}: ground_station")


_NAME_CHARS = frozenset(string.ascii_letters + string.digits + "-_.")


def _check_name(src: str, where: str, name: str) -> None:
    if not name or len(name) > 32 or not set(name) <= _NAME_CHARS or name.startswith("."):
        raise FleetError(f"{src}: {where}.name: {show(name)} is not allowed; expected 1 to 32 of a-z A-Z 0-9 - _ . "
                         "(it names the vehicle's log directory), not starting with a dot")


def _given_path(own: dict, key: str, base_dir: Path) -> str | None:
    """An entry's own path: 'none' for no file (""), else relative to the fleet file; None if not given."""
    value = own.get(key)
    if value is None:
        return None
    return "" if value in ("none", "") else str(base_dir / value)


def _override_layer(overrides: Mapping[str, Any] | None):
    return config.override_layer(overrides) if overrides else None


# ---------------------------------------------------------------------------------------------
# Per-vehicle files and clashes
# ---------------------------------------------------------------------------------------------


def expand(template: str, flag: str, v: VehiclePlan) -> str:
    """A per-vehicle path from a template: {name}, {sysid}, {index}; FleetError for another field."""
    try:
        fields = [f for _, f, _, _ in string.Formatter().parse(template) if f is not None]
    except ValueError as e:
        raise FleetError(f"{flag} {template}: {e}; a per-vehicle path may hold {{name}}, {{sysid}} and {{index}}, "
                         "and {{ }} for a brace") from None
    bad = [f for f in fields if f not in TEMPLATE_FIELDS]
    if bad:
        raise FleetError(f"{flag} {template}: {{{bad[0]}}} is not a field; a per-vehicle path may hold {{name}}, "
                         "{sysid} and {index}")
    return template.format(name=v.name, sysid=v.sysid, index=v.index)


def _finish(fleet: FleetPlan, *, params, mission_store, can_log, plot, bus) -> FleetPlan:
    out = []
    for v in fleet.vehicles:
        p = v.params if v.params is not None else (expand(params, "--params", v) if params else "")
        ms = v.mission_store if v.mission_store is not None else (
            expand(mission_store, "--mission-store", v) if mission_store else "")
        vbus = _private_bus(bus or v.cfg.bus, v.name)
        out.append(replace(v, params=p or None, mission_store=ms or None,
                           can_log=expand(can_log, "--can-log", v) if can_log else None,
                           plot=expand(plot, "--plot", v) if plot else None, bus=vbus))
    fleet = replace(fleet, vehicles=tuple(out))
    check_clashes(fleet)
    return fleet


def _private_bus(spec: BusSpec, name: str) -> BusSpec:
    """In-process buses are each vehicle's own: a named virtual channel gets the vehicle's name."""
    if spec.interface == "virtual" and spec.channel is not None:
        return BusSpec("virtual", f"{spec.channel}-{name}")
    return spec


def can_channel_key(spec: BusSpec) -> tuple | None:
    """What two buses share when they are the same wire (None for in-process buses, each private)."""
    if spec.in_process:
        return None
    if spec.interface == "mcast":
        from bridge.bus.mcast import parse_channel

        ch = parse_channel(spec.channel)
        return ("mcast", ch.group, ch.port)
    return (spec.interface, spec.channel)


def check_clashes(fleet: FleetPlan) -> None:
    """FleetError naming the fleet, the first two vehicles that share what must be each one's own."""
    def resolved(path: str | None):
        return None if path is None else str(Path(path).resolve())

    def why_port(v):
        return None if not v.tcp_port else v.tcp_port

    checks = (
        ("sysid", lambda v: v.sysid, "system ID", "every vehicle needs its own system ID"),
        ("name", lambda v: v.name, "name", "the name names its log directory and its console lines"),
        ("tcp_port", why_port, "TCP port", "each vehicle serves its own (0: any free port)"),
        ("params", lambda v: resolved(v.params), "parameter file", "each vehicle keeps its own parameters"),
        ("mission_store", lambda v: resolved(v.mission_store), "mission store", "each vehicle keeps its own mission"),
        ("can_log", lambda v: resolved(v.can_log), "CAN log", "use {name} or {sysid} in the path"),
        ("plot", lambda v: resolved(v.plot), "plot", "use {name} or {sysid} in the path"),
        ("bus", lambda v: can_channel_key(v.bus), "CAN channel",
         "vehicles on one bus would hear each other's nodes; give each its own channel (in-process buses are private)"),
    )
    for key, of, what, why in checks:
        seen: dict = {}
        for v in fleet.vehicles:
            value = of(v)
            if value is None:
                continue
            if value in seen:
                first = seen[value]
                shown = {"bus": str(v.bus), "params": v.params, "mission_store": v.mission_store,
                         "can_log": v.can_log, "plot": v.plot}.get(key, value)
                raise FleetError(f"{fleet.source}: vehicles {first.name} (sysid {first.sysid}) and {v.name} "
                                 f"(sysid {v.sysid}): both have {what} {shown}; {why}")
            seen[value] = v
