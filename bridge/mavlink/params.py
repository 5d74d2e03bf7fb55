"""The MAVLink parameter protocol over the firmware's one parameter table.

* `param_count` is the table's length and indices are table order: both fixed for a firmware.
* Integer parameters are INT32, and how their value travels in PARAM_VALUE's float depends on
  the client (docs/ground-station-services.md, "Integer parameters", argues it from the clients'
  source): byte-wise (its bytes in the float, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), what
  QGroundControl and MAVSDK decode for a generic autopilot, by default; C-cast (the number as a
  float, ArduPilot's convention, _C_CAST), what MAVProxy decodes for any autopilot but PX4, on a
  channel whose client has shown it speaks that convention: it wrote an integer parameter as
  REAL32 with the number (MAVProxy writes every parameter so), or asked FTP for ArduPilot's
  parameter file @PARAM/param.pck (MAVProxy does, before it lists the parameters). A byte-wise
  write of an integer parameter turns the channel back. Every PARAM_VALUE, broadcasts included,
  goes to each channel in that channel's encoding, and AUTOPILOT_VERSION's capability bit says it.
* PARAM_SET is decoded by the type it arrives with: an integer type byte-wise (MAVSDK, QGC), REAL32
  by value (MAVProxy sends every parameter as REAL32). A write to a parameter that exists is
  always answered with PARAM_VALUE, broadcast on every link, carrying the old value when the
  write is refused (wrong type, out of range, NaN, read-only, does not work with the others),
  with a STATUSTEXT saying why. A name that does not exist gets no PARAM_VALUE (there is no value
  to send), only the STATUSTEXT. Refusal STATUSTEXTs go at most once a second (simulated time)
  per reason and parameter (`MavlinkVehicle.refusal_text`), NaN, inf and -inf each a reason of
  their own (not held back behind an out-of-range refusal); every refusal is still counted.
* Accepted writes reach the firmware at its next tick (it re-reads on a change of `version`)
  and are stored atomically in the parameter file, so they survive a restart. `write` is that
  path for the vehicle's own writes too (SET_MESSAGE_INTERVAL's stream rates). A write that
  changes nothing (the value it already has, and stores) does not touch the file; a file that
  cannot be saved is said with a STATUSTEXT at most once a second (`refusal_text`).
* Warnings from loading the parameter file (PREFLIGHT_STORAGE: a read-only parameter skipped)
  go out as STATUSTEXT.
* PARAM_REQUEST_LIST answers are spread over ticks, a few per tick, to the asking channel.
"""

from __future__ import annotations

import math
import struct
import weakref

from autopilot.params import ParamError
from bridge.mavlink.dialect import mavlink as M
from bridge.mavlink.links import Channel
from bridge.files.params import MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32, ParamFileError

PER_TICK = 10
_INT_FORMATS = {
    M.MAV_PARAM_TYPE_UINT8: "<B3x", M.MAV_PARAM_TYPE_INT8: "<b3x", M.MAV_PARAM_TYPE_UINT16: "<H2x",
    M.MAV_PARAM_TYPE_INT16: "<h2x", M.MAV_PARAM_TYPE_UINT32: "<I", M.MAV_PARAM_TYPE_INT32: "<i",
}


def encode(value: float | int, integer: bool, c_cast: bool = False) -> tuple[float, int]:
    """(param_value, param_type) for PARAM_VALUE: an integer byte-wise, or (`c_cast`) as the
    number; every integer parameter's range lies within ±2**24, where a float32 holds it exactly."""
    if integer:
        if c_cast:
            return float(int(value)), MAV_PARAM_TYPE_INT32
        return struct.unpack("<f", struct.pack("<i", int(value)))[0], MAV_PARAM_TYPE_INT32
    return float(value), MAV_PARAM_TYPE_REAL32


def f32(x: float) -> float:
    """The float32 nearest to x (what a REAL32 field carries); ±inf beyond float32's range."""
    try:
        return struct.unpack("<f", struct.pack("<f", x))[0]
    except OverflowError:
        return math.copysign(math.inf, x)


def meant(value: float, p, current: float) -> float:
    """The value a ground station means by a REAL32 `value` for parameter `p`: a float32 cannot
    carry most decimals, so the float32 nearest to the current value, the minimum or the maximum
    stands for that value. (EST_GAIN's minimum 0.01 arrives as 0.0099999998, below it; a ground
    station that writes back what it read would otherwise be refused or change the value.)"""
    if math.isfinite(value):
        for exact in (current, p.min, p.max):
            if value == f32(exact):
                return exact
    return value


def decode(param_value: float, param_type: int) -> float | int:
    """The number a PARAM_SET carries, by its type; ValueError for a type we cannot read."""
    if param_type == M.MAV_PARAM_TYPE_REAL32:
        return param_value
    fmt = _INT_FORMATS.get(param_type)
    if fmt is None:
        raise ValueError(f"param_type {param_type} is not supported; use REAL32 (9) or INT32 (6)")
    return struct.unpack(fmt, struct.pack("<f", param_value))[0]


def _name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\0", 1)[0].strip()


class ParamService:
    def __init__(self, vehicle, store) -> None:
        self.v = vehicle
        self.params = vehicle.fw.params
        self.store = store
        self._queue: list[tuple[Channel, int]] = []
        self._c_cast = weakref.WeakSet()  # channels answered in the C-cast convention (module docstring)
        self.refused = 0
        if store is not None:
            store.warn = lambda text: self.v.statustext("warning", text)

    def handlers(self) -> dict:
        return {
            "PARAM_REQUEST_LIST": self._on_list,
            "PARAM_REQUEST_READ": self._on_read,
            "PARAM_SET": self._on_set,
        }

    def c_cast(self, ch: Channel) -> bool:
        """Whether `ch` is answered in the C-cast convention (else byte-wise)."""
        return ch in self._c_cast

    def speaks(self, ch: Channel, c_cast: bool) -> None:
        """The client on `ch` has shown the convention it uses (module docstring)."""
        if c_cast:
            self._c_cast.add(ch)
        else:
            self._c_cast.discard(ch)

    def inherit(self, old: "ParamService") -> None:
        """Keep what `old` knew of its clients' conventions (a reboot: the same clients on the same links)."""
        for ch in old._c_cast:
            if not ch.closed:
                self._c_cast.add(ch)

    def value_message(self, index: int, ch: Channel):
        """PARAM_VALUE of the parameter at `index`, encoded for `ch`."""
        p = self.params.table[index]
        value, ptype = encode(self.params[p.name], p.integer, self.c_cast(ch))
        return M.MAVLink_param_value_message(p.name.encode(), value, ptype, len(self.params), index)

    def broadcast_value(self, index: int) -> None:
        """PARAM_VALUE on every link, each channel in its own encoding."""
        for ch in self.v.channels:
            self.v.send(ch, self.value_message(index, ch))

    def _on_list(self, ch: Channel, msg, now_s: float) -> None:
        self._queue = [(c, i) for c, i in self._queue if c is not ch]
        self._queue.extend((ch, i) for i in range(len(self.params)))

    def _on_read(self, ch: Channel, msg, now_s: float) -> None:
        if msg.param_index >= 0:
            index = msg.param_index
            if index >= len(self.params):
                self.v.refusal_text(("PARAM_REQUEST_READ", "index", index),
                                    f"PARAM_REQUEST_READ: no parameter at index {index}")
                return
        else:
            name = _name(msg.param_id)
            if name not in self.params:
                self.v.refusal_text(("PARAM_REQUEST_READ", "unknown", name),
                                    f"PARAM_REQUEST_READ: no parameter {name!r}")
                return
            index = self.params.index(name)
        self.v.send(ch, self.value_message(index, ch))

    def _on_set(self, ch: Channel, msg, now_s: float) -> None:
        name = _name(msg.param_id)
        if name not in self.params:  # no PARAM_VALUE: there is no value to send (MAVLink)
            self.refused += 1
            self.v.refusal_text(("PARAM_SET", "unknown", name), f"PARAM_SET {name!r}: no such parameter")
            return
        p = self.params.definition(name)
        if p.integer and msg.param_type in _INT_FORMATS:  # the byte-wise convention (QGC, MAVSDK)
            self.speaks(ch, c_cast=False)
        elif p.integer and msg.param_type == M.MAV_PARAM_TYPE_REAL32:  # the number: C-cast (MAVProxy)
            self.speaks(ch, c_cast=True)
        try:
            number = decode(msg.param_value, msg.param_type)
            if msg.param_type != M.MAV_PARAM_TYPE_REAL32 and not p.integer:
                raise ValueError(f"{name} is REAL32 (9); got param_type {msg.param_type}")
        except ValueError as e:
            self._refuse(name, "type", str(e))
        else:
            if not p.integer:
                number = meant(number, p, self.params[name])
            try:
                self.write(name, number, announce=False)
            except ParamError as e:
                # NaN, inf and -inf each a reason of their own: a NaN right after an out-of-range
                # value (or the other way round) is a different mistake, said, not held back as a repeat
                self._refuse(name, e.reason if math.isfinite(number) else f"{e.reason} {number}", str(e))
        self.broadcast_value(self.params.index(name))

    def write(self, name: str, value, *, announce: bool = True, pin: bool = True) -> None:
        """Set `name` as an accepted PARAM_SET does: stored for the next start, said so if it takes
        effect only then, and (`announce`) its PARAM_VALUE broadcast if it changed. A refused
        write raises ParamError (the old value stays); saying why is the caller's.

        `pin`: a value set explicitly is stored even if it is already the one in effect, so a
        later change of the configuration does not move it (a PARAM_SET); without `pin` only a
        change is stored (SET_MESSAGE_INTERVAL, which ground stations repeat at every connect)."""
        version = self.params.version
        self.params.set(name, value)
        x = self.params[name]
        changed = self.params.version != version
        stored = self.store.values.get(name) if self.store is not None else None
        differs = stored != x if pin else (stored is not None and stored != x)
        if self.store is not None and (changed or differs):
            try:
                self.store.remember([(name, x)])
                saved = self.store.save()
                why = self.store.error
            except ParamFileError as e:
                saved, why = False, str(e)
            if not saved:  # repeated: at most one STATUSTEXT a second, as every refusal
                self.v.refusal_text(("parameter file", "save"), f"Parameter file not saved: {why}", "error")
        if self.params.definition(name).reboot_required and x != self.params.active(name):
            self.v.statustext("notice", f"{name} takes effect after a restart")
        if announce and self.params.version != version:
            self.broadcast_value(self.params.index(name))

    def _refuse(self, name: str, reason: str, text: str) -> None:
        self.refused += 1
        text = text.removeprefix(f"parameter {name}: ")
        self.v.refusal_text(("PARAM_SET", reason, name), f"PARAM_SET {name} refused: {text}")

    def transmit(self, now_s: float) -> None:
        for _ in range(min(PER_TICK, len(self._queue))):
            ch, index = self._queue.pop(0)
            if not ch.closed:
                self.v.send(ch, self.value_message(index, ch))
