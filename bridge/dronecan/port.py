"""A DroneCAN node's port on a python-can bus: decoded messages in, frames out, and back.

The firmware's CAN port and the plant board's share this class. `send` serialises a message
(bridge/dronecan/dsdl.py), frames it with the node's transfer-ID counter and writes the frames to
the bus stamped with simulated time; `receive` drains the bus, reassembles transfers per source,
decodes them and returns `Received` messages.

Time is the port's own `now_s` (simulated; the owner keeps it current from the scheduler) in both
directions. A received frame's own timestamp is whatever the interface put there — the sender's
simulated time on `virtual` and `loopback`, but host epoch time on `remote` and `socketcan` — so
`receive` restamps every frame with `now_s` before it is logged (candump and the other logs are
then deterministic) and before it is reassembled (partial-transfer expiry and the transfer-ID
timeout run on simulated time), and `Received.timestamp_s` is the arrival time in the receiver's
clock.

Services: a port given `services` (service type IDs) also takes the requests and responses of
those services addressed to its `local_ids` (its own node ID by default), from any node, and
returns them as `ServiceReceived`; `send` then also takes a request (to `dest_node_id`, with the
next transfer ID of that service, source and destination) or a response (to the asker, with its
transfer ID and priority). Service frames to other nodes, or of other services, are dropped and
counted (`not_for_us`, `unknown_dtid`), as is a malformed service transfer (`decode_errors`).

Nothing that arrives — a corrupted frame, an unknown data type, a foreign node, a flood, the
same transfer twice — raises or stops the caller: it is dropped and counted in `counters` (the
port's) or `reassembler.counters` (the transport's).

Lockstep across a bus that does not deliver synchronously (another process, a real interface):
`receive(until=...)` keeps reading, waiting up to `wait_s` of wall time inside python-can's
`recv(timeout)`, until a message the caller names has arrived (the autopilot waits for this
tick's navigation solution, the plant for this tick's rudder command).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Callable

import can

from autopilot.messages import (
    ActuatorStatus,
    ArrayCommand,
    EscStatus,
    GlobalNavigationSolution,
    NodeStatus,
    RawCommand,
    Received,
    ServiceReceived,
)
from bridge.dronecan.dsdl import BY_DTID, BY_TYPE, DecodeError
from bridge.dronecan.dsdl_services import BY_ID as SERVICE_BY_ID
from bridge.dronecan.dsdl_services import BY_MESSAGE_TYPE as SERVICE_BY_TYPE
from bridge.dronecan.transport import (
    MESSAGE,
    REQUEST,
    Reassembler,
    TransferIdCounter,
    encode_service_transfer,
    encode_transfer,
)

# libcanard's priority levels: 0 highest … 31 lowest (CANARD_TRANSFER_PRIORITY_HIGH, _MEDIUM, _LOW, _LOWEST)
PRIORITY_HIGH, PRIORITY_MEDIUM, PRIORITY_LOW, PRIORITY_LOWEST = 8, 16, 24, 31
PRIORITY = {  # every node's, as a peripheral sends them; AUTOPILOT_PRIORITY where the autopilot differs
    # ArduPilot's DroneCAN driver (libraries/AP_DroneCAN/AP_DroneCAN.cpp, AP_DroneCAN::init) sends
    # act_out_array at CANARD_TRANSFER_PRIORITY_HIGH and esc_raw at CANARD_TRANSFER_PRIORITY_HIGH - 1,
    # "one higher than high priority to ensure that it is given higher priority over act_out_array"
    RawCommand: PRIORITY_HIGH - 1,
    ArrayCommand: PRIORITY_HIGH,
    # AP_Periph nodes publish their feedback at CANARD_TRANSFER_PRIORITY_LOW: actuator.Status in
    # Tools/AP_Periph/Servo_telem.cpp (servo_telem_update) and actuator_telem.cpp, esc.Status in
    # Tools/AP_Periph/can.cpp (esc_telem_update)
    ActuatorStatus: PRIORITY_LOW,
    EscStatus: PRIORITY_LOW,
    GlobalNavigationSolution: PRIORITY_MEDIUM,
    NodeStatus: PRIORITY_LOW,  # AP_Periph: node_status_pub at CANARD_TRANSFER_PRIORITY_LOW (Tools/AP_Periph/can.cpp)
}
# the autopilot's own: AP_DroneCAN::init publishes node_status at CANARD_TRANSFER_PRIORITY_LOWEST
AUTOPILOT_PRIORITY = {NodeStatus: PRIORITY_LOWEST}
# a service request: libcanard's C++ Sender default (canard/publisher.h), which AP_DroneCAN's GetNodeInfo
# client (AP_DroneCAN_DNA_Server's node_info_client) keeps; a response goes at its request's priority
# (canard/service_server.h: rsp_transfer.priority = transfer.priority)
REQUEST_PRIORITY = PRIORITY_MEDIUM
SERVICE_SIGNATURES = {s.service_id: s.signature for s in SERVICE_BY_ID.values()}
SIGNATURES = {c.dtid: c.signature for c in BY_DTID.values()}
_DECODERS = {c.dtid: c.decode for c in BY_DTID.values()}

# Classic CAN at 1 Mbit/s carries at most ~7 700 extended frames per second (≈ 130 bits each);
# a receive call reads at most this many seconds' worth, so a flood cannot stall the loop.
LINE_RATE_FRAMES_PER_S = 7_700


class Frame(can.Message):
    """A classic-CAN extended data frame, built and copied without can.Message's generic paths.

    python-can's virtual bus deep-copies every frame once for each other bus on the channel, and
    `can.Message.__deepcopy__` spends most of its 5 µs copying the data bytearray through the
    `copy` module; `can.Message.__init__` validates arguments we construct correctly by design.
    `Frame.data_frame` and `__deepcopy__` set the same slots directly (≈ 0.5 µs each, measured on
    CPython 3.11). tests/dronecan/test_dronecan_port.py checks both against can.Message.
    """

    __slots__ = ()

    @classmethod
    def data_frame(cls, timestamp: float, arbitration_id: int, data: bytes | bytearray, channel=None) -> "Frame":
        """A frame to transmit (is_rx False)."""
        f = object.__new__(cls)
        f.timestamp = timestamp
        f.arbitration_id = arbitration_id
        f.is_extended_id = True
        f.is_remote_frame = False
        f.is_error_frame = False
        f.channel = channel
        f.dlc = len(data)
        f.data = bytearray(data)
        f.is_fd = False
        f.is_rx = False
        f.bitrate_switch = False
        f.error_state_indicator = False
        return f

    def __deepcopy__(self, memo) -> "Frame":
        f = object.__new__(Frame)
        f.timestamp = self.timestamp
        f.arbitration_id = self.arbitration_id
        f.is_extended_id = self.is_extended_id
        f.is_remote_frame = self.is_remote_frame
        f.is_error_frame = self.is_error_frame
        f.channel = self.channel
        f.dlc = self.dlc
        f.data = bytearray(self.data)
        f.is_fd = self.is_fd
        f.is_rx = self.is_rx
        f.bitrate_switch = self.bitrate_switch
        f.error_state_indicator = self.error_state_indicator
        return f


@dataclass
class PortCounters:
    frames_sent: int = 0
    frames_received: int = 0
    messages_received: int = 0
    decode_errors: int = 0
    bus_errors: int = 0  # error frames, remote frames, standard IDs, or a failing bus
    unknown_sources: int = 0  # whole transfers from a node this port does not listen to (dropped)
    send_errors: int = 0
    backlog_deferred: int = 0  # receive calls that stopped at the per-call frame cap

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


class CanPort:
    def __init__(
        self,
        bus: can.BusABC,
        node_id: int | None,
        accept: set[type],
        *,
        frame_cap: int = 2 * LINE_RATE_FRAMES_PER_S // 10,
        log: Callable[[can.Message], None] | None = None,
        log_received: bool = True,
        channel: str | None = None,
        known_sources: set[int] | frozenset[int] | None = None,
        services: set[int] | frozenset[int] | None = None,
        local_ids: set[int] | frozenset[int] | None = None,
        priorities: dict | None = None,
    ) -> None:
        """`priorities`: the message priorities that differ from PRIORITY's for this port's node
        (AUTOPILOT_PRIORITY for the autopilot's)."""
        self.bus = bus
        self._priority = {**PRIORITY, **(priorities or {})}
        self._drain = getattr(bus, "drain", None)  # LoopbackBus: read everything at once
        self.channel = channel  # written on transmitted frames (and so into logs)
        self.node_id = node_id
        # the nodes this port listens to (None: every node); a transfer from any other is dropped
        # before it is decoded, and counted in `unknown_sources`
        self.known_sources = None if known_sources is None else frozenset(known_sources)
        self.now_s = 0.0  # simulated time stamped on sent frames; the owner keeps it current
        self._accept = {BY_TYPE[t].dtid for t in accept}
        # the services this port takes (requests and responses), for these destinations
        self.local_ids = frozenset(local_ids if local_ids is not None else () if node_id is None else (node_id,))
        self.reassembler = Reassembler(
            SIGNATURES, accepted_dtids=self._accept,
            services=None if services is None else {i: SERVICE_SIGNATURES[i] for i in services},
            local_node_ids=self.local_ids)
        self._tid = TransferIdCounter()
        self.frame_cap = frame_cap
        self.counters = PortCounters()
        self._log = log
        self._log_rx = log_received
        # lockstep over an asynchronous bus: receive() waits for a message that satisfies `gate`
        self.gate: Callable[[Received], bool] | None = None
        self.gate_wait_s = 2.0
        self.gate_misses = 0
        self._pending: list[Received] = []

    def set_log(self, log: Callable[[can.Message], None] | None) -> None:
        """Log every frame from now on (sent ones, and received ones if the port logs those):
        a process opens its bus first and its frame log after, so a bus that fails leaves an
        old log whole."""
        self._log = log

    def send(self, message, source_node_id: int | None = None, dest_node_id: int | None = None,
             transfer_id: int | None = None, priority: int | None = None) -> None:
        """Broadcast a message; or send a service request to `dest_node_id` (the next transfer ID of
        its own unless `transfer_id` is given), or a response to the asker with the request's
        `transfer_id` and `priority`. Those three are meant to be named, but are not keyword-only:
        CPython 3.11 calls a function with keyword-only parameters by its general path, about 500
        instructions a call more (bridge/bus/memory.py's send says the same)."""
        src = self.node_id if source_node_id is None else source_node_id
        codec = BY_TYPE.get(type(message))
        if codec is None:
            frames = self._service_frames(message, src, dest_node_id, transfer_id, priority)
        else:
            frames = encode_transfer(
                codec.dtid, codec.signature, codec.encode(message), src, self._tid.next(codec.dtid, src),
                self._priority[type(message)],
            )
        now = self.now_s
        bus_send = self.bus.send
        log = self._log
        for can_id, data in frames:
            frame = Frame.data_frame(now, can_id, data, self.channel)
            try:
                bus_send(frame)
            except (can.CanError, OSError, ValueError):
                self.counters.send_errors += 1
                return
            if log is not None:
                log(frame)
        self.counters.frames_sent += len(frames)

    def _service_frames(self, message, src: int, dest: int | None, tid: int | None, priority: int | None):
        found = SERVICE_BY_TYPE.get(type(message))
        if found is None:
            raise TypeError(f"not a supported DroneCAN message or service type: {type(message).__name__}")
        service, request = found
        if dest is None:
            raise ValueError(f"{service.name}: a service transfer needs its destination node")
        if tid is None:
            if not request:
                raise ValueError(f"{service.name}: a response needs its request's transfer ID")
            tid = self._tid.next(service.service_id, src, dest)
        return encode_service_transfer(service.service_id, service.signature, service.encode(message), src, dest,
                                       request, tid, REQUEST_PRIORITY if priority is None else priority)

    def receive(self, until: Callable[[Received], bool] | None = None, wait_s: float | None = None) -> list[Received]:
        """Everything that has arrived; with `until` (or the port's `gate`), also wait for a
        message that satisfies it, up to `wait_s` seconds of wall time per frame."""
        if until is None:
            until = self.gate
        if wait_s is None:
            wait_s = self.gate_wait_s
        out: list[Received] = self._pending
        self._pending = []
        if out and until is not None and any(until(rx) for rx in out):
            until = None
        feed = self.reassembler.feed
        decoders = _DECODERS
        waiting = until is not None
        budget = self.frame_cap
        log = self._log if self._log_rx else None
        now = self.now_s
        n = 0
        bad = 0
        foreign = 0
        known = self.known_sources
        drain = self._drain
        while n < budget:
            if drain is not None and not waiting:
                frames = drain(budget - n)  # in-process fast path: everything that has arrived
                if not frames:
                    break
            else:
                try:
                    frame = self.bus.recv(wait_s if waiting else 0.0)
                except (can.CanError, OSError, ValueError):
                    bad += 1
                    break
                if frame is None:
                    break
                frames = (frame,)
            for frame in frames:
                n += 1
                frame.timestamp = now  # simulated arrival time: never the interface's host clock
                if log is not None:
                    log(frame)
                if frame.is_error_frame or frame.is_remote_frame or not frame.is_extended_id:
                    bad += 1
                    continue
                transfer = feed(frame.arbitration_id, frame.data, now)
                if transfer is None:
                    continue
                if transfer.kind != MESSAGE:  # a service transfer to us, from any node
                    rx = self._service_received(transfer)
                    if rx is not None:
                        out.append(rx)
                    continue
                if known is not None and transfer.source_node_id not in known:
                    foreign += 1
                    continue
                try:
                    msg = decoders[transfer.dtid](transfer.payload)
                except DecodeError:
                    self.counters.decode_errors += 1
                    continue
                rx = Received(transfer.source_node_id, msg, transfer.timestamp_s)
                out.append(rx)
                if waiting and until(rx):
                    waiting = False
        c = self.counters
        c.frames_received += n
        c.messages_received += len(out)
        c.bus_errors += bad
        c.unknown_sources += foreign
        if n >= budget:
            c.backlog_deferred += 1
        if waiting:
            self.gate_misses += 1
        return out

    def _service_received(self, transfer) -> ServiceReceived | None:
        request = transfer.kind == REQUEST
        try:
            msg = SERVICE_BY_ID[transfer.dtid].decode(transfer.payload, request)
        except DecodeError:
            self.counters.decode_errors += 1
            return None
        return ServiceReceived(transfer.source_node_id, transfer.dest_node_id, msg, transfer.transfer_id,
                               transfer.priority, transfer.timestamp_s)

    def prime(self, until: Callable[[Received], bool], wait_s: float) -> Received | None:
        """Wait for a first message that satisfies `until` (a peer starting up); everything read
        meanwhile is kept for the next `receive`. Returns that message, or None on time-out."""
        got = self.receive(until, wait_s)
        self._pending = got + self._pending
        return next((rx for rx in got if until(rx)), None)

    def close(self) -> None:
        try:
            self.bus.shutdown()
        except (can.CanError, OSError):
            pass
