"""Choosing and opening the CAN bus, and logging its frames with python-can's own loggers.

A bus is named `INTERFACE:CHANNEL`, e.g. `loopback` (in-process, the default for lockstep runs:
see bridge/bus/loopback.py), `virtual:auvemu` (python-can's own), `mcast:0` (CAN over UDP
multicast, ArduPilot SITL's and the DroneCAN GUI tool's wire: bridge/bus/mcast.py),
`remote:ws://127.0.0.1:54701/` (python-can-remote), `socketcan:can0` or `slcan:/dev/ttyACM0`;
`memory` selects the in-memory twin (no CAN framing at all, the benchmark's "core" layer). The
interface is any that python-can knows.

`slcan:PORT` is a serial CAN adapter (a CANable, a USBtin: python-can's slcan, through pyserial,
the `serial` extra) at 1 Mbit/s. One process holds the port, and an adapter does not hand back the
frames it sends, so the two halves of a vehicle cannot share one: `auvemu run` refuses it, and
`auvemu plant` and `auvemu autopilot` each take an adapter of their own on the one bus.
"""

from __future__ import annotations

import importlib.util
import itertools
import os
from dataclasses import dataclass
from pathlib import Path

import can

LOG_SUFFIXES = (".log", ".asc", ".blf", ".csv")
IN_PROCESS = ("memory", "loopback", "virtual")
# a serial adapter: one opener per port, its own frames not handed back (see the module docstring)
ONE_NODE_PER_PORT = ("slcan",)
# buses that may lose or reorder frames (datagrams) or carry foreign nodes: paced runs only across processes
NO_SPLIT_LOCKSTEP = ("mcast", "udp_multicast")
BITRATE = 1_000_000
_unique = itertools.count(1)


class BusSpecError(ValueError):
    pass


@dataclass(frozen=True)
class BusSpec:
    interface: str  # "memory", or a python-can interface name
    channel: str | None = None  # None: a channel of its own (virtual only)

    @property
    def in_memory(self) -> bool:
        return self.interface == "memory"

    @property
    def synchronous(self) -> bool:
        """These buses deliver a frame to the other buses before send() returns."""
        return self.interface in IN_PROCESS

    @property
    def in_process(self) -> bool:
        return self.interface in IN_PROCESS

    def check_in_process(self) -> None:
        """BusSpecError unless two ports of one process can join this bus on one channel (`auvemu run`)."""
        if self.interface in ONE_NODE_PER_PORT:
            raise BusSpecError(f"--can {self}: one serial adapter cannot carry both halves of a vehicle in one "
                               "process (an adapter does not hand back its own frames); run `auvemu autopilot` "
                               "and `auvemu plant`, each on its own adapter on the one bus")

    @property
    def split_lockstep(self) -> bool:
        """Whether two processes can run in lockstep over this bus (it delivers every frame, in order)."""
        return not self.in_process and self.interface not in NO_SPLIT_LOCKSTEP

    def __str__(self) -> str:
        return self.interface if self.channel is None else f"{self.interface}:{self.channel}"


def parse_bus_spec(text: str) -> BusSpec:
    """`INTERFACE[:CHANNEL]`; the channel is everything after the first colon."""
    iface, sep, channel = text.partition(":")
    iface = iface.strip()
    if not iface:
        raise BusSpecError(f"--can {text!r}: expected INTERFACE:CHANNEL, e.g. virtual:auvemu or socketcan:can0")
    known = set(can.interfaces.VALID_INTERFACES) | {"memory", "loopback"}
    if iface not in known:
        raise BusSpecError(f"--can {text!r}: unknown interface {iface!r}; python-can knows {', '.join(sorted(known))}")
    if iface == "memory":
        if channel:
            raise BusSpecError(f"--can {text!r}: the memory bus takes no channel")
        return BusSpec("memory")
    if iface == "mcast":
        from bridge.bus.mcast import McastChannelError, parse_channel

        try:
            parse_channel(channel)
        except McastChannelError as e:
            raise BusSpecError(f"--can {text!r}: {e}") from None
        return BusSpec("mcast", channel.strip() or "0")
    if not sep or not channel:
        if iface in ("virtual", "loopback"):
            return BusSpec(iface)
        raise BusSpecError(f"--can {text!r}: interface {iface} needs a channel, e.g. {iface}:can0")
    return BusSpec(iface, channel)


def open_bus(spec: BusSpec, channel=None) -> can.BusABC:
    """A python-can bus for `spec`; `channel` overrides the spec's (a private virtual channel name,
    or the LoopbackChannel object of a loopback bus)."""
    if spec.interface == "loopback":
        from bridge.bus.loopback import LoopbackBus, LoopbackChannel

        if not isinstance(channel, LoopbackChannel):
            raise BusSpecError("--can loopback: the loopback bus only joins buses within one process")
        return LoopbackBus(channel)
    ch = channel or spec.channel
    kwargs: dict = {}
    if spec.interface == "virtual":
        kwargs = {"preserve_timestamps": True, "receive_own_messages": False}
    elif spec.interface in ("socketcan",):
        kwargs = {"receive_own_messages": False}
    elif spec.interface in ("slcan", "pcan", "kvaser", "vector", "ixxat", "gs_usb"):
        kwargs = {"bitrate": BITRATE}
    if spec.interface in ONE_NODE_PER_PORT and importlib.util.find_spec("serial") is None:
        raise BusSpecError(f"--can {spec}: a serial adapter needs pyserial: pip install 'auvemu[serial]'")
    try:
        return can.Bus(interface=spec.interface, channel=ch, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as e:
        raise BusSpecError(f"--can {spec}: cannot open the bus: {_why(e)}") from None


def _why(e: BaseException) -> str:
    """An error in one line: the operating system's words where an OSError lies underneath
    (python-can wraps pyserial's, whose text repeats the device and the errno twice), unless an
    error was raised `from None`, which has already put it in its own words."""
    cause: BaseException | None = e
    while cause is not None:
        if isinstance(cause, OSError) and cause.errno:
            return os.strerror(cause.errno)
        # an error raised `from None` already says it in its own words (the mcast bus's)
        cause = cause.__cause__ or (None if cause.__suppress_context__ else cause.__context__)
    return " ".join(str(e).split()) or type(e).__name__


def private_channel(base: str = "auvemu", interface: str = "virtual"):
    """A channel no other simulation in this process uses: a virtual channel name, or a new
    LoopbackChannel."""
    if interface == "loopback":
        from bridge.bus.loopback import LoopbackChannel

        return LoopbackChannel(f"{base}-{next(_unique)}")
    return f"{base}-{next(_unique)}"


class FrameLog:
    """Every frame, written by python-can's logger for the file's suffix; timestamps are simulated."""

    def __init__(self, path: str | Path) -> None:
        p = Path(path)
        if p.suffix.lower() not in LOG_SUFFIXES:
            raise BusSpecError(f"--can-log {p}: unsupported format {p.suffix or '(none)'!r}; "
                               f"use one of {', '.join(LOG_SUFFIXES)}")
        try:
            self._logger = can.Logger(str(p))
        except OSError as e:
            raise BusSpecError(f"--can-log {p}: cannot write: {e.strerror or e}") from None
        self.path = p
        self.frames = 0
        self.failed: str | None = None

    def __call__(self, frame: can.Message) -> None:
        if self.failed:
            return
        try:
            self._logger.on_message_received(frame)
            self.frames += 1
        except (OSError, ValueError) as e:  # disk full, closed file: keep flying, stop logging
            self.failed = str(e)

    def close(self) -> None:
        try:
            self._logger.stop()
        except (OSError, ValueError) as e:
            self.failed = self.failed or str(e)
