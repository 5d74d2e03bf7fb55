"""One MAVLink endpoint shared by several vehicles (a fleet's `udpout:127.0.0.1:14550`), and the
routing of what arrives on it.

Why one socket for the fleet rather than one per vehicle sending to the same port (as ArduPilot's
SITL instances do): ground stations answer a UDP link by sending every message to every address
they have heard from (MAVSDK's UdpConnection says so in its source, QGroundControl's UDP link does
the same). With a socket per vehicle, each command for vehicle 2 would reach all N sockets, every
vehicle would parse every other vehicle's traffic (N² in all), and a message for a system that no
vehicle has would be dropped, and counted, N times. With one socket the ground station sends
each message once, the fleet reads it once, and routes it here:

* a message with `target_system` k (MANUAL_CONTROL's field is `target`) goes to vehicle k only;
* target 0, and messages without a target (HEARTBEAT, ...), go to every vehicle;
* a target no vehicle has goes nowhere and is counted (`no_such_system`), as is what cannot be
  read at all (garbage, bad CRCs, unknown message IDs: `bad_data`, `unknown_ids`).

Each vehicle keeps its own conversation with each peer of the shared endpoint: its own parser,
sequence numbers, signing state and protocol version (a `Channel` whose writes go out through
the shared socket). The router reads the bytes once to find the target, and hands the packet's
own bytes to that vehicle's parser, which checks signatures as on any link. The router's own
parser checks no signature: it only reads where a packet goes.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from bridge.mavlink.dialect import mavlink
from bridge.mavlink.links import Channel, Link, _MAVLink


@dataclass
class RouteCounters:
    packets: int = 0  # every packet read (and routed or dropped)
    to_one: int = 0  # addressed to one vehicle, and delivered to it
    to_all: int = 0  # broadcast (target 0 or no target), delivered to every vehicle
    no_such_system: int = 0  # addressed to a system no vehicle has: dropped
    bad_data: int = 0  # garbage, truncated packets, bad CRCs: dropped
    unknown_ids: int = 0  # message IDs the dialect does not know (no target can be read): dropped

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


def target_of(msg) -> int | None:
    """The system a message is addressed to (0: all), or None if it has no target field."""
    ts = getattr(msg, "target_system", None)
    if ts is None and msg.get_type() == "MANUAL_CONTROL":
        ts = msg.target
    return ts


class SharedLink:
    """An open Link shared by vehicles; `view(sysid, compid)` is one vehicle's Link onto it.

    `route()` reads the endpoint (once per tick, before the vehicles run) and queues each packet
    for the vehicles it is addressed to; each vehicle's view hands them over when that vehicle
    polls its links."""

    def __init__(self, link: Link) -> None:
        self.link = link
        self.counters = RouteCounters()
        self.views: dict[int, "RoutedView"] = {}
        self._parsers: dict[int, tuple[Channel, _MAVLink]] = {}  # id(peer channel) -> (channel, parser)

    @property
    def url(self) -> str:
        return self.link.url

    @property
    def address(self) -> str:
        return self.link.address

    @property
    def endpoint(self) -> str:
        return self.link.endpoint

    def view(self, sysid: int, compid: int) -> "RoutedView":
        if sysid in self.views:
            raise ValueError(f"{self.link.url}: two vehicles with system ID {sysid} on one endpoint")
        v = RoutedView(self, sysid, compid)
        self.views[sysid] = v
        return v

    def _parser(self, ch: Channel) -> _MAVLink:
        entry = self._parsers.get(id(ch))
        if entry is None or entry[0] is not ch:
            p = _MAVLink(None, srcSystem=0, srcComponent=0)
            p.robust_parsing = True
            entry = self._parsers[id(ch)] = (ch, p)
        return entry[1]

    def route(self) -> None:
        c = self.counters
        polled = self.link.poll()
        if len(self._parsers) > len(self.link.channels) + 8:  # peers gone (TCP clients): forget their parsers
            live = {id(ch) for ch in self.link.channels}
            self._parsers = {k: v for k, v in self._parsers.items() if k in live}
        for ch, data in polled:
            try:
                msgs = self._parser(ch).parse_buffer(data) or []
            except mavlink.MAVError:
                c.bad_data += 1
                continue
            for msg in msgs:
                c.packets += 1
                kind = msg.get_type()
                if kind == "BAD_DATA":
                    c.bad_data += 1
                    continue
                if kind.startswith("UNKNOWN_"):
                    c.unknown_ids += 1
                    continue
                buf = bytes(msg.get_msgbuf())
                target = target_of(msg)
                if not target:  # 0 or no target field: everyone
                    c.to_all += 1
                    for v in self.views.values():
                        v.inbox.append((ch, buf))
                    continue
                v = self.views.get(target)
                if v is None:
                    c.no_such_system += 1
                    continue
                c.to_one += 1
                v.inbox.append((ch, buf))

    def close(self) -> None:
        self.link.close()

    def status(self) -> dict:
        return {"url": self.link.url, "address": self.link.address, "peers": len(self.link.channels),
                "vehicles": sorted(self.views), **asdict(self.link.counters), "routing": self.counters.as_dict()}


class RoutedView(Link):
    """One vehicle's side of a shared endpoint: a channel of its own for each peer, writing through
    the shared socket; `poll` returns the packets routed to this vehicle."""

    def __init__(self, shared: SharedLink, sysid: int, compid: int) -> None:
        super().__init__(shared.link.url)
        self.shared = shared
        self.counters = shared.link.counters  # the socket's bytes in and out, and its write drops
        self._ids = (sysid, compid)
        self._mine: dict[int, tuple[Channel, Channel]] = {}  # id(peer channel) -> (peer channel, ours)
        self.inbox: list[tuple[Channel, bytes]] = []

    def _ours(self, peer: Channel) -> Channel:
        entry = self._mine.get(id(peer))
        if entry is None or entry[0] is not peer:
            ch = Channel(self, peer.name, peer.write, *self._ids)
            entry = self._mine[id(peer)] = (peer, ch)
        return entry[1]

    @property
    def channels(self) -> list[Channel]:  # type: ignore[override]
        peers = self.shared.link.channels
        if len(self._mine) > len(peers):  # a peer went away: so does our channel to it
            live = {id(p) for p in peers}
            for key, (peer, ch) in list(self._mine.items()):
                if key not in live:
                    ch.closed = True
                    del self._mine[key]
        return [self._ours(p) for p in peers]

    @channels.setter
    def channels(self, value) -> None:  # Link.__init__ sets it; the peers are the shared link's
        pass

    @property
    def address(self) -> str:
        return self.shared.link.address

    def poll(self) -> list[tuple[Channel, bytes]]:
        if not self.inbox:
            return []
        out = [(self._ours(peer), data) for peer, data in self.inbox if not peer.closed]
        self.inbox = []
        return out

    def close(self) -> None:
        """The shared endpoint stays open for the other vehicles; its owner closes it."""
        for _, ch in self._mine.values():
            ch.closed = True
