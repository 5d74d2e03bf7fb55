"""Telemetry: the streams ground stations plot, at rates set by parameter or SET_MESSAGE_INTERVAL.

Every stream's rate is its SR_* parameter (Hz, 0 = off); SET_MESSAGE_INTERVAL writes that
parameter (interval −1: off, 0: the default rate) the way PARAM_SET does (ParamService.write):
a new value is broadcast as PARAM_VALUE, so ground stations' parameter lists follow, and stored
in the parameter file like any other, so it persists. Each stream is scheduled in simulated
time; a rate above the loop rate is sent every tick. All time fields follow simulated time.

What the streams carry is the firmware's own view: its estimate, its setpoint and its commands,
and its node health in SYS_STATUS (a lost bus node clears its sensor's health bit).
"""

from __future__ import annotations

import math

from autopilot.params import STREAMS, ParamError
from bridge.mavlink.dialect import mavlink as M

# SYS_STATUS sensor bits for the bus nodes the firmware depends on
NODE_SENSOR_BITS = {
    "nav": M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_3D_GYRO,
    "rudder": M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS,
    "esc": M.MAV_SYS_STATUS_SENSOR_PROPULSION,
}
CONTROL_BITS = (M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
                | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL)
# There is no geofence: the bit is neither present nor enabled, but healthy, because MAVProxy
# assumes a healthy fence at start and announces "fence breach" when the health bit is clear.
NO_FENCE_HEALTHY = M.MAV_SYS_STATUS_GEOFENCE

INT32_MAX = 2**31 - 1
MSG_IDS = {name: getattr(M, f"MAVLINK_MSG_ID_{name}") for _, name, _ in STREAMS}
PARAM_OF = {MSG_IDS[name]: param for param, name, _ in STREAMS}
DEFAULT_HZ = {MSG_IDS[name]: hz for _, name, hz in STREAMS}


def cdeg(rad: float) -> int:
    """Heading in centidegrees, 0..35999 (GLOBAL_POSITION_INT.hdg); 65535 (unknown) if not finite."""
    if not math.isfinite(rad):
        return 65535
    return int(round(math.degrees(rad) * 100.0)) % 36000


F32_MAX = 3.4028234663852886e38


def sat(x: float, lo: int, hi: int, unknown: int = 0) -> int:
    """x rounded into an integer field of range [lo, hi]: saturated, and `unknown` for NaN. The
    estimate is the firmware's, and a field that cannot carry a value must not stop the link."""
    if x != x:
        return unknown
    if x >= hi:
        return hi
    if x <= lo:
        return lo
    return int(round(x))


def real32(x: float) -> float:
    """x for a float field: beyond float32's range, ±its largest (struct refuses those); NaN and
    ±inf as they are."""
    if -F32_MAX <= x <= F32_MAX or not math.isfinite(x):
        return x
    return math.copysign(F32_MAX, x)


INT16, INT32 = (-2**15, 2**15 - 1), (-2**31, 2**31 - 1)


class Telemetry:
    def __init__(self, vehicle) -> None:
        self.v = vehicle
        self.fw = vehicle.fw
        self.params = vehicle.fw.params
        self._next: dict[int, float] = {}
        self._builders = {
            M.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self.attitude_quaternion,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position_int,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.local_position_ned,
            M.MAVLINK_MSG_ID_VFR_HUD: self.vfr_hud,
            M.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self.servo_output_raw,
            M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: self.nav_controller_output,
            M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: self.named_value_floats,
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self.system_time,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            M.MAVLINK_MSG_ID_CURRENT_MODE: lambda: self.v.current_mode_message(),
            M.MAVLINK_MSG_ID_MISSION_CURRENT: lambda: self.v.missions.current_message(),
        }
        # Each stream starts its own number of ticks after the first (HEARTBEAT goes at whole
        # seconds), so that streams of the same or related rates do not all go out in one tick: at
        # every whole second they did, and at --speedup 20 that tick (1 ms of wall time) made the
        # next one late, one whole second in five.
        self._phase_ticks = {msg_id: k for k, msg_id in enumerate(self._builders, 1)}

    def handlers(self) -> dict:
        return {}

    # ---- rates -------------------------------------------------------------------------------
    def rate_hz(self, msg_id: int) -> float:
        return self.params[PARAM_OF[msg_id]]

    def interval_us(self, msg_id: float) -> int | None:
        if not math.isfinite(msg_id) or int(msg_id) not in PARAM_OF:
            return None
        hz = self.rate_hz(int(msg_id))
        return -1 if hz == 0 else min(INT32_MAX, int(round(1e6 / hz)))  # a rate of 1e-6 Hz: int32's largest

    def set_interval(self, msg_id: float, interval_us: float) -> str | None:
        """SET_MESSAGE_INTERVAL; None if taken, else why not."""
        if not math.isfinite(msg_id) or int(msg_id) not in PARAM_OF:
            streamed = ", ".join(f"{n} ({MSG_IDS[n]})" for _, n, _ in STREAMS)
            return f"message {msg_id!r} is not a stream; streams: {streamed}"
        mid = int(msg_id)
        if not math.isfinite(interval_us) or (interval_us < 0 and interval_us != -1):
            return f"interval {interval_us!r} µs: expected > 0, 0 (default) or -1 (off)"
        name = PARAM_OF[mid]
        p = self.params.definition(name)
        if interval_us == -1:
            hz = 0.0
        elif interval_us == 0:
            hz = p.default
        else:
            hz = min(p.max, 1e6 / interval_us)
        try:
            self.v.params.write(name, hz, pin=False)
        except ParamError as e:
            return str(e)
        self._next.pop(mid, None)
        return None

    # ---- output ------------------------------------------------------------------------------
    def transmit(self, now_s: float) -> None:
        if not self.v.channels:
            return
        for msg_id, build in self._builders.items():
            hz = self.rate_hz(msg_id)
            if hz <= 0.0:
                continue
            period = 1.0 / hz
            due = self._next.get(msg_id)
            if due is None:  # the stream's first message (or its first at a new rate): at its phase
                due = now_s + (self._phase_ticks[msg_id] * self.fw.dt) % period
                self._next[msg_id] = due
            if now_s + 1e-9 < due:
                continue
            self._next[msg_id] = due + period if now_s - due < period else now_s + period
            built = build()
            if isinstance(built, tuple):  # (message, extension bytes)
                self.v.broadcast(*built)
            else:
                for msg in (built if isinstance(built, list) else (built,)):
                    self.v.broadcast(msg)

    def on_request(self, msg_id: int, param2: float, ch) -> list | None:
        """Messages for REQUEST_MESSAGE from channel `ch`, or None if that message cannot be requested."""
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return [self.v.identity.autopilot_version(c_cast=self.v.params.c_cast(ch))]
        if msg_id == M.MAVLINK_MSG_ID_PROTOCOL_VERSION:
            return [self.v.identity.protocol_version()]
        extra = self.v.requestable.get(msg_id)
        if extra is not None:
            return extra(param2)
        if msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
            return [self.home_position()]
        if msg_id == M.MAVLINK_MSG_ID_AVAILABLE_MODES:
            index = int(param2) if math.isfinite(param2) and param2 > 0 else 0
            return self.v.available_modes_messages(index)
        if msg_id == M.MAVLINK_MSG_ID_MESSAGE_INTERVAL:  # common.xml: param2 is the message ID asked about
            reply = self.message_interval(param2)
            return [reply] if reply is not None else []
        if msg_id == M.MAVLINK_MSG_ID_PARAM_VALUE:
            index = int(param2) if math.isfinite(param2) else -1
            return [self.v.params.value_message(index, ch)] if 0 <= index < len(self.params) else []
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return [self.v.heartbeat_message()]
        build = self._builders.get(msg_id)
        if build is None:
            return None
        built = build()
        if isinstance(built, tuple):
            return [built[0]]  # a REQUEST_MESSAGE reply goes without the extension
        return built if isinstance(built, list) else [built]

    def message_interval(self, msg_id: float):
        """MESSAGE_INTERVAL for `msg_id` with common.xml's convention (-1 disabled, 0 not
        available, else the interval): a stream's from its rate, HEARTBEAT's 1 s, anything else 0;
        None for a value that is no message ID (NaN, negative, fractional, above 65535)."""
        if not (math.isfinite(msg_id) and msg_id == int(msg_id) and 0 <= msg_id <= 0xFFFF):
            return None
        interval = self.interval_us(msg_id)
        if interval is None:
            interval = 1_000_000 if int(msg_id) == M.MAVLINK_MSG_ID_HEARTBEAT else 0
        return M.MAVLink_message_interval_message(int(msg_id), interval)

    # ---- the messages ------------------------------------------------------------------------
    def _est(self):
        return self.fw.status.est

    def _ms(self) -> int:
        return int(round(self.v.now_s * 1000.0))

    def _ground_velocity_ned(self) -> tuple[float, float]:
        e = self._est()
        if e is None:
            return 0.0, 0.0
        psi = e.psi if math.isfinite(e.psi) else math.nan  # cos(inf) raises; NaN passes through
        c, s = math.cos(psi), math.sin(psi)
        return e.u * c - e.v * s, e.u * s + e.v * c

    def attitude(self):
        e = self._est()
        psi, r = (e.psi, e.r) if e else (0.0, 0.0)
        return M.MAVLink_attitude_message(self._ms(), 0.0, 0.0, real32(psi), 0.0, 0.0, real32(r))

    def attitude_quaternion(self):
        e = self._est()
        psi, r = (e.psi, e.r) if e else (0.0, 0.0)
        psi = psi if math.isfinite(psi) else math.nan
        return M.MAVLink_attitude_quaternion_message(self._ms(), math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2),
                                                     0.0, 0.0, real32(r), [0.0, 0.0, 0.0, 0.0])

    def _lat_lon(self) -> tuple[int, int]:
        e = self._est()
        north, east = (e.north_m, e.east_m) if e else (0.0, 0.0)
        lat, lon = self.v.frame.to_geodetic(north, east)
        return sat(lat * 1e7, *INT32), sat(lon * 1e7, *INT32)

    def global_position_int(self):
        e = self._est()
        lat, lon = self._lat_lon()
        vn, ve = self._ground_velocity_ned()
        hdg = cdeg(e.psi) if e and e.valid else 65535
        return M.MAVLink_global_position_int_message(self._ms(), lat, lon, 0, 0, sat(vn * 100, *INT16),
                                                     sat(ve * 100, *INT16), 0, hdg)

    def local_position_ned(self):
        e = self._est()
        vn, ve = self._ground_velocity_ned()
        north, east = (e.north_m, e.east_m) if e else (0.0, 0.0)
        return M.MAVLink_local_position_ned_message(self._ms(), real32(north), real32(east), 0.0, real32(vn),
                                                    real32(ve), 0.0)

    def vfr_hud(self):
        e = self._est()
        vn, ve = self._ground_velocity_ned()
        heading = sat(math.degrees(e.psi), -720, 720) % 360 if e else 0
        throttle = int(round(100.0 * abs(self.fw.status.prop_cmd_radps) / self.params["ESC_MAX_RADS"]))
        speed = e.u if e else 0.0
        return M.MAVLink_vfr_hud_message(real32(speed), real32(math.hypot(vn, ve)), heading, min(100, throttle),
                                         0.0, 0.0)

    def sys_status(self):
        fw = self.fw
        present = CONTROL_BITS
        health = CONTROL_BITS | NO_FENCE_HEALTHY
        for role, node in fw.health.nodes.items():
            present |= NODE_SENSOR_BITS[role]
            if node.ok:
                health |= NODE_SENSOR_BITS[role]
        enabled = present if fw.armed else present & ~CONTROL_BITS
        if self.v.logging_ok is not None:  # logs were asked for: present, enabled, healthy while they write
            present |= M.MAV_SYS_STATUS_LOGGING
            enabled |= M.MAV_SYS_STATUS_LOGGING
            if self.v.logging_ok():
                health |= M.MAV_SYS_STATUS_LOGGING
        stats = self.v.counters
        # errors_comm: bad MAVLink data; errors_count1: every MAVLink input dropped or refused;
        # errors_count2: CAN frames and transfers the firmware's port dropped (each 65535 at most)
        # no battery is modelled: voltage UINT16_MAX, current and remaining -1 ("not measured")
        return M.MAVLink_sys_status_message(present, enabled, health, self.load_permille(), 65535, -1, -1,
                                            0, min(65535, stats.bad_data), min(65535, self.v.mavlink_refusals()),
                                            min(65535, self.v.can_refusals()), 0, 0)

    def load_permille(self) -> int:
        """Share of the loop period spent running tasks (MAVLink `load`, 0–1000)."""
        source = self.v.load_source
        return 0 if source is None else max(0, min(1000, int(round(source() * 1000))))

    def servo_output_raw(self):
        st = self.fw.status
        # what the servo's ±1 (1000…2000 µs) means now: the full scale in effect, not a pending one
        scale = math.radians(self.params.active("RUD_SCALE_DEG"))
        rudder = 1500 + sat(500 * st.rudder_cmd_rad / scale, -500, 500)
        esc = 1500 + int(round(500 * st.prop_cmd_radps / self.params["ESC_MAX_RADS"]))
        return M.MAVLink_servo_output_raw_message(int(round(self.v.now_s * 1e6)) & 0xFFFFFFFF, 0, rudder, 0, esc,
                                                  0, 0, 0, 0, 0)

    def nav_controller_output(self):
        st = self.fw.status
        e = self._est()
        sp = st.setpoint_rad if st.setpoint_rad is not None else (e.psi if e else 0.0)
        bearing = sat(math.degrees(sp), -720, 720) % 360
        return M.MAVLink_nav_controller_output_message(0.0, 0.0, bearing, bearing, 0, 0.0, 0.0, 0.0)

    def named_value_floats(self) -> list:
        st = self.fw.status
        e = self._est()
        err = 0.0
        if e and st.setpoint_rad is not None:
            err = math.degrees((e.psi - st.setpoint_rad + math.pi) % (2 * math.pi) - math.pi)
        ms = self._ms()
        return [
            M.MAVLink_named_value_float_message(ms, b"s", real32(st.s)),
            M.MAVLink_named_value_float_message(ms, b"s_c", real32(st.s_c)),
            M.MAVLink_named_value_float_message(ms, b"rudder_deg", real32(math.degrees(st.rudder_cmd_rad))),
            M.MAVLink_named_value_float_message(ms, b"hdg_err", real32(err)),
        ]

    def system_time(self):
        return M.MAVLink_system_time_message(self.v.unix_us(self.v.now_s), self._ms() & 0xFFFFFFFF)

    def extended_sys_state(self):
        return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, M.MAV_LANDED_STATE_UNDEFINED)

    def home_position(self):
        f = self.v.frame
        return M.MAVLink_home_position_message(int(round(f.home_lat_deg * 1e7)), int(round(f.home_lon_deg * 1e7)),
                                               0, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                               int(round(self.v.now_s * 1e6)))
