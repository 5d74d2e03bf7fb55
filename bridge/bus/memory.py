"""The in-memory twin of the CAN bus.

Endpoints exchange the firmware's decoded message dataclasses directly: what the DroneCAN port
(bridge/dronecan) would encode into frames and decode again is handed over as it is. It is the
"core" layer of the benchmark and the default for unit tests of firmware logic; the same
behavioural tests also run over the real codec on python-can's virtual bus.

Service requests and responses travel as `ServiceReceived`, to the endpoints whose `local_ids`
hold their destination, with transfer IDs kept as the DroneCAN port keeps them.
"""

from __future__ import annotations

from collections import deque

from autopilot.messages import BusMessage, Received, ServiceReceived
from bridge.dronecan.dsdl_services import BY_MESSAGE_TYPE as SERVICE_BY_TYPE
from bridge.dronecan.port import REQUEST_PRIORITY
from bridge.dronecan.transport import TransferIdCounter


class MemoryBus:
    def __init__(self) -> None:
        self._endpoints: list[MemoryEndpoint] = []

    def endpoint(self, node_id: int | None = None, local_ids=None) -> "MemoryEndpoint":
        ep = MemoryEndpoint(self, node_id, local_ids)
        self._endpoints.append(ep)
        return ep

    def _deliver_service(self, sender: "MemoryEndpoint", rx: ServiceReceived) -> None:
        for ep in self._endpoints:
            if ep is not sender and rx.dest_node_id in ep.local_ids:
                ep._queue.append(rx)


class MemoryEndpoint:
    """A connection to the bus. `node_id` is the source ID used when `send` is not given one;
    `local_ids` the nodes it takes service transfers for (its own node ID by default)."""

    def __init__(self, bus: MemoryBus, node_id: int | None, local_ids=None) -> None:
        self._bus = bus
        self.node_id = node_id
        self.local_ids = frozenset(local_ids if local_ids is not None else () if node_id is None else (node_id,))
        self.now_s = 0.0  # stamped on sent messages; the owner keeps it current
        self._queue: deque = deque()
        self._tid = TransferIdCounter()
        self.sent = 0

    # dest_node_id, transfer_id and priority are meant to be named (a service transfer's), but are
    # not keyword-only: CPython 3.11 calls a function with keyword-only parameters by its general
    # path, about 500 instructions a call more, and the loop sends several messages a tick
    # (measured with callgrind; the DroneCAN port's send is declared the same way)
    def send(self, message: BusMessage, source_node_id: int | None = None, dest_node_id: int | None = None,
             transfer_id: int | None = None, priority: int | None = None) -> None:
        src = self.node_id if source_node_id is None else source_node_id
        if src is None:
            raise ValueError("memory bus: a message needs a source node ID")
        self.sent += 1
        found = SERVICE_BY_TYPE.get(type(message))
        if found is None:  # a broadcast: to every other endpoint
            rx = Received(src, message, self.now_s)
            for ep in self._bus._endpoints:
                if ep is not self:
                    ep._queue.append(rx)
            return
        service, request = found
        if dest_node_id is None or (transfer_id is None and not request):
            raise ValueError(f"memory bus: {service.name} needs its destination (and a response its transfer ID)")
        if transfer_id is None:
            transfer_id = self._tid.next(service.service_id, src, dest_node_id)
        priority = REQUEST_PRIORITY if priority is None else priority
        self._bus._deliver_service(self, ServiceReceived(src, dest_node_id, message, transfer_id, priority, self.now_s))

    def receive(self) -> list:
        q = self._queue
        out = list(q)
        q.clear()
        return out
