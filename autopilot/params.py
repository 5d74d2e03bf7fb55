"""Firmware parameters: one table of every tunable, with units, range, default and a stable name.

The same table feeds configuration validation (its `yaml` path under the `autopilot:` section of a
config or mission file), the MAVLink parameter protocol (names of at most 16 characters, stable
indices in table order) and the parameter file. Values are stored in the unit named by the
parameter (degrees for *_DEG, …); the firmware converts to SI where it uses them.

A value is either a float (MAV_PARAM_TYPE_REAL32) or an integer (MAV_PARAM_TYPE_INT32). Enum
parameters are integers with named choices; in YAML either the name or the number is accepted.
"""

from __future__ import annotations

import math
import reprlib
from dataclasses import dataclass, field
from typing import Callable, Iterable, Mapping


_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxother = _REPR.maxlong = 40
_REPR.maxlevel = 2


def _shown(value) -> str:
    """A refused value in a message: its repr, bounded (a file can hold a megabyte string)."""
    try:
        return _REPR.repr(value)
    except ValueError:  # an integer too long to print
        return f"<an integer of {value.bit_length()} bits>"


@dataclass(frozen=True)
class ParamDef:
    name: str
    default: float | int
    unit: str
    min: float
    max: float
    doc: str
    yaml: str  # path under the `autopilot:` section of a configuration file
    integer: bool = False
    choices: Mapping[int, str] = field(default_factory=dict)
    reboot_required: bool = False  # takes effect at the next start, not at the next tick
    readonly: bool = False

    def __post_init__(self) -> None:
        if len(self.name) > 16:
            raise ValueError(f"parameter name {self.name!r} is longer than MAVLink's 16 characters")
        if not (self.min <= self.default <= self.max):
            raise ValueError(f"parameter {self.name}: default {self.default} outside [{self.min}, {self.max}]")

    def allowed(self) -> str:
        if self.choices:
            return "one of " + ", ".join(f"{v} ({k})" for k, v in self.choices.items())
        kind = "an integer" if self.integer else "a number"
        unit = f" {self.unit}" if self.unit else ""
        if self.integer:  # an integer bound in full (1000000, not 1e+06)
            return f"{kind} in [{int(self.min)}, {int(self.max)}]{unit}"
        return f"{kind} in [{self.min:g}, {self.max:g}]{unit}"

    def coerce(self, value) -> float | int:
        """The value as this parameter stores it, or ValueError with what is allowed."""
        if isinstance(value, str) and self.choices:
            for k, v in self.choices.items():
                if v == value:
                    return k
            raise ValueError(f"{_shown(value)} is not allowed; expected {self.allowed()}")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{_shown(value)} is not allowed; expected {self.allowed()}")
        try:
            x = float(value)
        except OverflowError:  # an integer beyond any float
            raise ValueError(f"{_shown(value)} is out of range; expected {self.allowed()}") from None
        if math.isnan(x) or math.isinf(x):
            raise ValueError(f"{_shown(value)} is not allowed; expected {self.allowed()}")
        if self.integer:
            if x != math.floor(x):
                raise ValueError(f"{_shown(value)} is not allowed; expected {self.allowed()}")
            x = int(x)
            if self.choices and x not in self.choices:
                raise ValueError(f"{_shown(value)} is not allowed; expected {self.allowed()}")
        if not (self.min <= x <= self.max):
            raise ValueError(f"{_shown(value)} is out of range; expected {self.allowed()}")
        return x

    def display(self, value) -> str:
        if self.choices:
            return self.choices.get(int(value), str(value))
        return f"{value:g}"


CONTROLLERS = {0: "smc_paper", 1: "hosmc_paper", 2: "hosmc"}
SWITCHING = {0: "sign", 1: "sat"}
WAYPOINT_TURNS = {0: "fly_over", 1: "wheel_over"}  # GUID_WP_TURN, and a waypoint's own `turn`
NODE_LOSS_ACTIONS = {0: "neutral", 1: "hold"}
GCS_LOSS_ACTIONS = {0: "none", 1: "hold_heading", 2: "neutral", 3: "disarm"}
EST_TYPES = {0: "blend", 1: "kalman"}

# Telemetry streams: (parameter, MAVLink message, default Hz). A rate of 0 turns a stream off.
STREAMS = (
    ("SR_ATTITUDE", "ATTITUDE", 10.0),
    ("SR_ATT_QUAT", "ATTITUDE_QUATERNION", 10.0),
    ("SR_GLOBAL_POS", "GLOBAL_POSITION_INT", 5.0),
    ("SR_LOCAL_POS", "LOCAL_POSITION_NED", 5.0),
    ("SR_VFR_HUD", "VFR_HUD", 4.0),
    ("SR_SYS_STATUS", "SYS_STATUS", 1.0),
    ("SR_SERVO_OUT", "SERVO_OUTPUT_RAW", 4.0),
    ("SR_NAV_CTRL", "NAV_CONTROLLER_OUTPUT", 4.0),
    ("SR_NAMED_FLOAT", "NAMED_VALUE_FLOAT", 4.0),
    ("SR_SYSTEM_TIME", "SYSTEM_TIME", 1.0),
    ("SR_EXT_STATE", "EXTENDED_SYS_STATE", 1.0),
    ("SR_CURRENT_MODE", "CURRENT_MODE", 0.5),
    ("SR_MISSION_CUR", "MISSION_CURRENT", 1.0),
)


def _p(name, default, unit, lo, hi, yaml, doc, **kw) -> ParamDef:
    return ParamDef(name=name, default=default, unit=unit, min=lo, max=hi, yaml=yaml, doc=doc, **kw)


PARAM_TABLE_VERSION = 4  # bumped whenever names, order or meanings change (2: the navigation filter;
# 3: GUID_WP_TURN, waypoints flown over by default; 4: the planned heading reference and the
# consistent filter)

PARAMS: tuple[ParamDef, ...] = (
    _p("SYS_PARAM_VER", PARAM_TABLE_VERSION, "", 0, 1e6, "param_table_version",
       "version of this parameter table (read-only; ground stations can tell tables apart)",
       integer=True, readonly=True),
    # Loop
    _p("LOOP_RATE_HZ", 50, "Hz", 10, 400, "rate_hz", "control loop rate", integer=True, reboot_required=True),
    # Controller choice
    _p("CTL_TYPE", 2, "", 0, 2, "controller", "heading controller", integer=True, choices=CONTROLLERS),
    # The firmware's design model (paper eq. 19)
    _p("DM_A11", -0.209, "1/s", -10, 10, "design_model.a11", "design model: ∂v̇/∂v"),
    _p("DM_A12", -0.605, "m/s/rad", -10, 10, "design_model.a12", "design model: ∂v̇/∂r"),
    _p("DM_A21", -0.054, "rad/s/m", -10, 10, "design_model.a21", "design model: ∂ṙ/∂v"),
    _p("DM_A22", -0.569, "1/s", -10, 10, "design_model.a22", "design model: ∂ṙ/∂r"),
    _p("DM_B1", 0.145, "m/s²/rad", -10, 10, "design_model.b1", "design model: ∂v̇/∂δ"),
    _p("DM_B2", -0.152, "1/s²", -10, 10, "design_model.b2", "design model: ∂ṙ/∂δ"),
    _p("DM_SPEED", 1.8, "m/s", 0.3, 3, "design_model.speed_mps", "the speed the design model holds at"),
    _p("DM_SCHEDULE", 1, "", 0, 1, "design_model.speed_scheduled",
       "rescale the design model with the measured speed (A ∝ u, B ∝ u²), and the turn-rate caps with it",
       integer=True, choices={0: "off", 1: "on"}),
    # Sliding surface of the paper's laws, s = h_v ṽ + h_r r̃ + h_psi ψ̃ (paper eq. 24)
    _p("SMC_H_V", 0.15, "rad·s/m", -100, 100, "surface.h_v", "paper surface: sway weight (ϖ)"),
    _p("SMC_H_R", 1.65, "s", -100, 100, "surface.h_r", "paper surface: yaw-rate weight (χ)"),
    _p("SMC_H_PSI", 1.0, "", -100, 100, "surface.h_psi", "paper surface: heading weight (ϑ)"),
    # smc_paper: eq. (29) as printed
    _p("SMP_K_V", 0.526, "rad·s/m", -100, 100, "smc_paper.k_v", "eq. 29: sway gain as printed"),
    _p("SMP_K_R", 0.162, "s", -100, 100, "smc_paper.k_r", "eq. 29: yaw-rate gain as printed"),
    _p("SMP_K_PSI", 4.3465, "", -100, 100, "smc_paper.k_psi", "eq. 29: heading gain as printed"),
    _p("SMP_K_SW", 1.5, "rad", 0, 10, "smc_paper.k_switch", "eq. 29: switching gain"),
    _p("SMP_PHI", 0.05, "", 1e-6, 10, "smc_paper.phi", "eq. 29: boundary layer Φ (used by sat)"),
    _p("SMP_SWITCH", 0, "", 0, 1, "smc_paper.switching", "eq. 29: sign as printed, or sat(s/Φ)",
       integer=True, choices=SWITCHING),
    # hosmc_paper: eqs. (30)-(34), gains derived from the design model and surface
    _p("HSP_BETA", 0.25, "1/s", 1e-3, 100, "hosmc_paper.beta", "eq. 32: s_c = ṡ + β s"),
    _p("HSP_K_SW", 0.75, "rad/s", 0, 10, "hosmc_paper.k_switch", "eq. 34: switching gain K′"),
    _p("HSP_PHI", 0.05, "", 1e-6, 10, "hosmc_paper.phi", "eq. 34: boundary layer Φ (used by sat)"),
    _p("HSP_SWITCH", 0, "", 0, 1, "hosmc_paper.switching", "eq. 34: sign as printed, or sat(s_c/Φ)",
       integer=True, choices=SWITCHING),
    # hosmc: the project's reference-model second-order SMC with integral action
    _p("HSM_REF_TIME", 13.7, "s", 1, 120, "hosmc.reference_step_s",
       "heading reference: how long a planned step takes (it settles within 2 % about 2 s before)"),
    _p("HSM_REF_RATE", 4.3, "deg/s", 0.1, 30, "hosmc.reference_rate_dps",
       "heading reference: largest turn rate it plans (at the design speed; the vehicle's own limit governs it)"),
    _p("HSM_REF_ACC", 1.5, "deg/s²", 0.01, 30, "hosmc.reference_accel_dps2",
       "heading reference: largest yaw acceleration it plans"),
    _p("HSM_POLE", 1.0, "rad/s", 0.01, 10, "hosmc.sliding_pole",
       "sliding-mode dynamics λ: on the surface the heading error has a double pole at −λ"),
    _p("HSM_BETA", 1.0, "1/s", 1e-3, 100, "hosmc.beta", "s_c = ṡ + β s"),
    _p("HSM_K_SW", 0.3, "rad/s", 0, 10, "hosmc.k_switch", "switching gain on sat(s_c/Φ)"),
    _p("HSM_PHI", 0.02, "", 1e-6, 10, "hosmc.phi",
       "boundary layer Φ of s_c, at least (it widens with the navigation filter's noise: HSM_NOISE_RATE)"),
    _p("HSM_NOISE_RATE", 0.1, "deg/s", 0.001, 30, "hosmc.noise_rate_dps",
       "the rudder rate (1σ) the switching term may make of the estimate's noise: Φ = max(HSM_PHI, K′σ(s_c)/this)"),
    _p("HSM_DOB_TAU", 0.35, "s", 0, 60, "hosmc.disturbance_tau_s",
       "disturbance feedforward: the filter's unexplained yaw acceleration, low-passed over this (0: none)"),
    # Rudder, as the firmware knows it (ArrayCommand UNITLESS ±1 = ±RUD_SCALE_DEG)
    _p("RUD_LIMIT_DEG", 20.0, "deg", 1, 45, "rudder_limit_deg",
       "rudder travel the controllers may use (at most RUD_SCALE_DEG)"),
    _p("RUD_SCALE_DEG", 20.0, "deg", 1, 90, "rudder_scale_deg",
       "the servo's full scale: the angle its UNITLESS command ±1 means (a property of the servo)",
       reboot_required=True),
    # Estimator: the navigation filter (autopilot/navfilter.py; the blend: autopilot/estimator.py). The
    # measurement figures follow the vehicle's sensors (sensors: nav:) unless set explicitly; the
    # process-noise figures tune it.
    _p("EST_TYPE", 1, "", 0, 1, "estimator.type",
       "state estimator: kalman (the navigation filter), or blend (0.1's fixed blend, EST_GAIN)",
       integer=True, choices=EST_TYPES),
    _p("EST_GAIN", 1.0, "", 0.01, 1, "estimator_gain",
       "EST_TYPE blend only: weight of the measurement against the design-model prediction (1: measurement only)"),
    _p("EST_HDG_NOISE", 0.3, "deg", 1e-3, 30, "estimator.heading_noise_deg",
       "filter: 1σ of the measured heading (white)"),
    _p("EST_RATE_NOISE", 0.1, "deg/s", 1e-4, 30, "estimator.yaw_rate_noise_dps",
       "filter: 1σ of the measured yaw rate (white)"),
    _p("EST_VEL_NOISE", 0.02, "m/s", 1e-4, 2, "estimator.velocity_noise_mps",
       "filter: 1σ of the measured sway and surge velocity (white)"),
    _p("EST_POS_NOISE", 0.5, "m", 1e-3, 100, "estimator.position_noise_m",
       "filter: 1σ of a position fix, per axis"),
    _p("EST_GBIAS_RW", 0.001, "deg/s/√s", 1e-6, 1, "estimator.gyro_bias_walk",
       "filter: random walk of the gyro bias (what the bias may drift in one second, 1σ)"),
    _p("EST_GBIAS_INIT", 0.05, "deg/s", 1e-4, 10, "estimator.gyro_bias_initial_dps",
       "filter: 1σ of the gyro's bias when the filter starts (the sensor's turn-on bias)"),
    _p("EST_YACC_NOISE", 1e-3, "deg/s²/√s", 1e-6, 100, "estimator.yaw_accel_noise",
       "filter: white yaw acceleration the design model does not explain"),
    _p("EST_ACC_NOISE", 0.001, "m/s²/√s", 1e-6, 10, "estimator.accel_noise",
       "filter: white sway and surge acceleration the design model does not explain"),
    _p("EST_DIST_RW", 0.002, "deg/s²/√s", 1e-6, 10, "estimator.disturbance_walk",
       "filter: random walk of the unknown yaw acceleration (a yaw moment, a model error)"),
    _p("EST_MODEL_ERR", 0.3, "", 0, 3, "estimator.model_error",
       "filter: the design model's relative error in a manoeuvre (each term of its yaw acceleration), which "
       "the unknown yaw acceleration must be free to follow"),
    _p("EST_SWAY_RW", 0.001, "m/s/√s", 1e-6, 1, "estimator.sway_offset_walk",
       "filter: random walk of the sway over ground less the sway through the water (a current across the hull)"),
    # Speed and propulsion
    _p("SPD_CRUISE", 1.8, "m/s", 0, 3, "cruise_speed_mps", "surge speed the propeller is set for"),
    _p("PROP_ADV_M", 0.012, "m/rad", 1e-4, 1, "propeller_advance_m", "shaft speed for a speed: n = U / PROP_ADV_M"),
    _p("ESC_MAX_RADS", 300.0, "rad/s", 1, 5000, "esc_full_scale_radps", "propeller speed at RawCommand ±8191"),
    # Bus: node IDs (DroneCAN 1..127) and loss detection
    _p("CAN_NODE_ID", 10, "", 1, 127, "can.node_id", "the autopilot's own DroneCAN node ID",
       integer=True, reboot_required=True),
    _p("CAN_SERVO_ID", 20, "", 1, 127, "can.servo_node_id", "node ID of the rudder servo",
       integer=True, reboot_required=True),
    _p("CAN_ESC_ID", 30, "", 1, 127, "can.esc_node_id", "node ID of the propeller ESC",
       integer=True, reboot_required=True),
    _p("CAN_NAV_ID", 40, "", 1, 127, "can.nav_node_id", "node ID of the navigation sensor",
       integer=True, reboot_required=True),
    _p("FS_MISSED", 3, "", 1, 100, "failsafe.missed_periods",
       "a data stream (servo Status, navigation, ESC Status) is lost after this many missed periods",
       integer=True),
    _p("FS_NODE_TIMEOUT", 3.0, "s", 1.5, 60, "failsafe.node_timeout_s",
       "a node whose NodeStatus is silent this long is lost (DroneCAN OFFLINE_TIMEOUT_MS is 3 s; "
       "NodeStatus comes at 1 Hz, so less than 1.5 s would lose healthy nodes)"),
    _p("FS_NODE_ACTION", 0, "", 0, 1, "failsafe.node_loss_action",
       "rudder on a lost or failed node: neutral, or hold the last command",
       integer=True, choices=NODE_LOSS_ACTIONS),
    _p("FS_GCS_TIMEOUT", 5.0, "s", 0.5, 600, "failsafe.gcs_timeout_s",
       "armed, and no ground-station heartbeat (from any system) for this long: ground-station failsafe"),
    _p("FS_GCS_ACTION", 1, "", 0, 3, "failsafe.gcs_loss_action",
       "what a ground-station failsafe does", integer=True, choices=GCS_LOSS_ACTIONS),
    _p("NAV_JUMP_DEG", 30.0, "deg", 5, 180, "failsafe.nav_jump_deg",
       "a navigation heading this far from the estimate's prediction is refused as a jump ..."),
    _p("NAV_REALIGN_S", 1.0, "s", 0.1, 60, "failsafe.nav_realign_s",
       "... until it has persisted this long: then it is taken as a realignment"),
    _p("NAV_NIS_MAX", 10.0, "", 2, 1000, "failsafe.nav_nis_max",
       "the navigation filter is no longer consistent, and is reset, when a sensor's normalised innovation "
       "squared (1 on average for a consistent filter) averages beyond this ..."),
    _p("NAV_NIS_WINDOW", 10.0, "s", 1, 600, "failsafe.nav_nis_window_s", "... over this long"),
    _p("RUD_STUCK_DEG", 5.0, "deg", 1, 45, "failsafe.rudder_stuck_deg",
       "the servo reports a position this far from the command, and does not move ..."),
    _p("RUD_STUCK_S", 1.0, "s", 0.1, 60, "failsafe.rudder_stuck_s", "... for this long: stuck"),
    # Missions and waypoint guidance
    _p("MIS_SETTLE_DEG", 0.5, "deg", 0.01, 45, "mission.settle_band_deg",
       "a heading leg without a hold time is done once within this of its heading ..."),
    _p("MIS_SETTLE_S", 5.0, "s", 0, 600, "mission.settle_for_s", "... for this long"),
    _p("MIS_SETTLE_MAX", 120.0, "s", 1, 3600, "mission.settle_timeout_s",
       "a heading leg that has not settled after this long goes on anyway (and says so)"),
    _p("GUID_LOOKAHEAD", 20.0, "m", 1, 500, "guidance.lookahead_m",
       "line-of-sight lookahead distance Δ (about 4 hull lengths: the heading loop is slow)"),
    _p("GUID_WP_RADIUS", 5.0, "m", 0.5, 500, "guidance.waypoint_radius_m", "default acceptance radius"),
    _p("GUID_TURN_RATE", 4.0, "deg/s", 0.5, 20, "guidance.turn_rate_dps",
       "turn rate between waypoint lines: caps the heading reference, and sets the wheel-over point"),
    _p("GUID_WP_TURN", 0, "", 0, 1, "guidance.waypoint_turn",
       "a waypoint without its own turn: fly_over (pass within its radius, then turn) or wheel_over (turn "
       "early onto the next line, at most a turning radius before the corner)", integer=True, choices=WAYPOINT_TURNS),
    _p("GUID_CRAB", 1, "", 0, 1, "guidance.crab_compensation",
       "steer heading = course − measured crab angle, so a current leaves no cross-track offset",
       integer=True, choices={0: "off", 1: "on"}),
    _p("GUID_CRAB_TAU", 2.0, "s", 0.01, 60, "guidance.crab_filter_s", "low-pass time constant of the crab angle"),
    _p("GUID_KI", 0.0, "", 0, 10, "guidance.integral_gain", "integral LOS gain σ (0: off)"),
    # Pilot input
    _p("MAN_YAW_RATE", 5.0, "deg/s", 0.1, 30, "manual_yaw_rate_dps",
       "HEADING_HOLD: heading rate at full yaw stick (MANUAL_CONTROL r = ±1000)"),
    _p("MAN_TIMEOUT", 1.0, "s", 0.1, 10, "manual_timeout_s",
       "a yaw stick or yaw-rate setpoint older than this counts as centred (no turn)"),
    # MAVLink identity and telemetry
    _p("MAV_SYS_ID", 1, "", 1, 254, "mavlink.system_id", "MAVLink system ID", integer=True, reboot_required=True),
    _p("MAV_COMP_ID", 1, "", 1, 254, "mavlink.component_id", "MAVLink component ID (1: MAV_COMP_ID_AUTOPILOT1)",
       integer=True, reboot_required=True),
    *(_p(name, hz, "Hz", 0, 50, f"mavlink.streams.{msg.lower()}_hz", f"telemetry rate of {msg} (0: off)")
      for name, msg, hz in STREAMS),
)

BY_NAME: dict[str, ParamDef] = {p.name: p for p in PARAMS}

# parameters of earlier releases that no longer exist, and why: a parameter file that holds one still
# loads (the line is skipped, with a notice), so that a stored auvemu.parm or an exported file is not
# refused; a configuration file's key for one is refused with the reason
_PLANNED = ("the heading reference is planned since table version 3 (HSM_REF_TIME, HSM_REF_RATE, HSM_REF_ACC; "
            "docs/controllers.md)")
RETIRED: dict[str, str] = {
    "HSM_REF_POLE": _PLANNED,
    "HSM_REF_WN": _PLANNED,
    "HSM_REF_ZETA": _PLANNED,
}
RETIRED_YAML = {"hosmc.reference_pole": "HSM_REF_POLE", "hosmc.reference_wn": "HSM_REF_WN",
                "hosmc.reference_zeta": "HSM_REF_ZETA"}
BY_YAML: dict[str, ParamDef] = {p.yaml: p for p in PARAMS}


NODE_ID_PARAMS = ("CAN_NODE_ID", "CAN_SERVO_ID", "CAN_ESC_ID", "CAN_NAV_ID")  # one bus: each its own


def node_id_clash(values) -> tuple[str, str, int] | None:
    """The first two node-ID parameters in `values` (a Params or a mapping of parameter names)
    with the same node ID, and that ID; None if every node has its own. Missing names are skipped."""
    seen: dict[int, str] = {}
    for name in NODE_ID_PARAMS:
        if name not in values:
            continue
        node = int(values[name])
        if node in seen:
            return seen[node], name, node
        seen[node] = name
    return None


def node_id_problem(values) -> str | None:
    """Why these node IDs cannot share one bus (two nodes with the same ID), or None."""
    clash = node_id_clash(values)
    if clash is None:
        return None
    a, b, node = clash
    return (f"{a} (autopilot.{BY_NAME[a].yaml}) and {b} (autopilot.{BY_NAME[b].yaml}) are both {node}; "
            "every node on the bus needs its own node ID")


class ParamError(ValueError):
    """A refused parameter write: unknown name, wrong type, out of range, NaN, or read-only.

    `reason` says which: "unknown", "readonly", "value" (type, range, NaN) or "joint" (the value is
    fine on its own but not with the other parameters)."""

    def __init__(self, message: str, reason: str = "value") -> None:
        super().__init__(message)
        self.reason = reason


class Params:
    """Current parameter values, in table order (the index is stable for a given firmware).

    The values given at construction are the ones the firmware starts with: a parameter that
    takes effect at the next start (`reboot_required`) keeps its value from then in `active`,
    while a write changes only the value stored for the next start. `boot` gives other values in
    effect instead (a trial set of a running vehicle, whose pending values differ from them). Read-only parameters never
    change: they keep their table value whatever is written or loaded."""

    def __init__(self, table: Iterable[ParamDef] = PARAMS, values: Mapping[str, float | int] | None = None, *,
                 boot: Mapping[str, float | int] | None = None) -> None:
        self.table: tuple[ParamDef, ...] = tuple(table)
        self._defs = {p.name: p for p in self.table}
        self._values: dict[str, float | int] = {p.name: p.default for p in self.table}
        self.version = 0  # incremented on every accepted change; the firmware re-reads on change
        # A joint check of all the values (each is in its own range, but e.g. the design model and
        # the sliding surface together may leave no controller design): the reason a set of
        # values is unusable, or None. Whoever runs the firmware installs it (bridge/harness/sim.py).
        self.check: Callable[["Params"], str | None] | None = None
        for name, value in (values or {}).items():
            self.set(name, value, allow_readonly=True)
        # the values in effect of the parameters that take effect at the next start: `boot`'s
        # (a trial set for a running vehicle: what it started with), else the ones given
        boot = boot or {}
        self._boot = {p.name: boot.get(p.name, self._values[p.name]) for p in self.table if p.reboot_required}

    def active(self, name: str) -> float | int:
        """The value in effect now: for a parameter that takes effect at the next start, the one
        it started with (a write since is pending); for any other, the current value."""
        return self._boot[name] if name in self._boot else self[name]

    def with_values(self, values: Mapping[str, float | int]) -> "Params":
        """A copy with `values` set unchecked (for trying a change): the same values in effect
        (`active`), no joint check installed."""
        return Params(self.table, {**self._values, **values}, boot=self._boot)

    def __getitem__(self, name: str) -> float | int:
        return self._values[name]

    def __contains__(self, name: str) -> bool:
        return name in self._values

    def __len__(self) -> int:
        return len(self.table)

    def definition(self, name: str) -> ParamDef:
        try:
            return self._defs[name]
        except KeyError:
            raise ParamError(f"parameter {_shown(name)} does not exist", "unknown") from None

    def index(self, name: str) -> int:
        return self.table.index(self.definition(name))

    def items(self):
        return ((p.name, self._values[p.name]) for p in self.table)

    def as_dict(self) -> dict[str, float | int]:
        return dict(self.items())

    def set(self, name: str, value, *, allow_readonly: bool = False) -> float | int:
        """Set a parameter; returns the stored value or raises ParamError (the old value stays).

        A read-only parameter is refused; with `allow_readonly` (a whole parameter set, such as a
        reset or a file listing every parameter) it is accepted at its own value only."""
        p = self.definition(name)
        if p.readonly and not allow_readonly:
            raise ParamError(f"parameter {name} is read-only", "readonly")
        try:
            x = p.coerce(value)
        except ValueError as e:
            raise ParamError(f"parameter {name}: {e}") from None
        if p.readonly and x != self._values[name]:
            raise ParamError(f"parameter {name} is read-only: it stays {p.display(self._values[name])}, "
                             f"not {p.display(x)}", "readonly")
        if self._values[name] != x:
            old = self._values[name]
            self._values[name] = x
            why = self.check(self) if self.check is not None else None
            if why:
                self._values[name] = old
                raise ParamError(f"parameter {name}: {p.display(x)} does not work with the other parameters: {why}",
                                 "joint")
            self.version += 1
        return x

    def update(self, values: Mapping[str, float | int], *, allow_readonly: bool = False) -> None:
        """Set several parameters at once, all or none (ParamError; the old values stay): the
        joint check sees only the final values, never a mix of old and new ones."""
        before, version = dict(self._values), self.version
        check, self.check = self.check, None
        try:
            for name, value in values.items():
                self.set(name, value, allow_readonly=allow_readonly)
            why = check(self) if check is not None and self._values != before else None
            if why:
                raise ParamError(f"the new values do not work together: {why}", "joint")
        except ParamError:
            self._values, self.version = before, version
            raise
        finally:
            self.check = check
