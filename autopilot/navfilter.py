"""The navigation filter (EST_TYPE kalman): a Kalman filter on the firmware's design model that
adapts its trust in the model to the manoeuvre, and checks every fusion against its prediction.

States x = (v, r, ψ, b, d, c): sway through the water, yaw rate, heading, the gyro's bias b, the yaw
acceleration the design model does not explain d, and the sway over ground less the sway through
the water c (a current across the hull, which the DVL sees and the hull's dynamics do not):

    v̇ = a11 v + a12 r + b1 δ + w_v        (EST_ACC_NOISE)
    ṙ = a21 v + a22 r + b2 δ + d + w_r    (EST_YACC_NOISE)
    ψ̇ = r,  ḃ = w_b,  ċ = w_c            (EST_GBIAS_RW, EST_SWAY_RW)
    ḋ = w_d,  E[w_d²] = q_d + q_m(t)      (EST_DIST_RW; EST_MODEL_ERR)
    measured: ψ (wrapped residual), r + b (the gyro), v + c (the DVL)   (EST_*_NOISE)

with the design model (the paper's eq. 19 at the scheduled speed) driven by the rudder the servo
reports.

**Why a model, and why it adapts.** The controllers feed the yaw-rate error back with a gain of
about 16 s (hosmc), so the gyro's own 0.1°/s of noise would be 1.6° of rudder noise: between
measurements the yaw rate must come from a model of the hull, which knows how the rudder moves
it. But a filter that trusts its design model when the hull differs follows the model, not its
sensors: the release-0.2 filter did, by up to 2° of heading and 1°/s of yaw rate in a turn of a
vehicle 25 % off the model. ArduPilot's EKF3 avoids that by propagating with the IMU and using no
vehicle model at all; here the model stays, as a weak aid when it is unreliable: the design
model's yaw acceleration is wrong by a share of each of its terms (EST_MODEL_ERR, 0.3 for ±25 %
coefficients and the hull's cross-flow drag), and that error changes as fast as those terms do,
so while the rudder moves or the yaw rate changes d's process noise grows by

    q_m = EST_MODEL_ERR² · T_m · ((b2 δ̇)² + (a22 ṙ)² + (a22 r / T_t)²)   (T_m = MANOEUVRE_S, 1 s;
                                                                  T_t = TURN_S, 20 s)

(δ̇ from the servo's reported rudder, ṙ the filter's own yaw acceleration, r its yaw rate): in a
turn the filter follows the gyro and the compass and d takes up the model's error within a
second. The last term keeps d free through a steady turn, where the rudder and the rate stand
still but the model is still wrong by a share of a22 r: without it the filter went back to
trusting the model there, and the gyro's bias, known only to its turn-on figure in the first
minute, took up the difference (the worst leg of robust_turns, a 90° turn from the start: 0.3°/s
off the yaw rate and 0.5° off the heading, RMS 0.27°; with it 0.09°). In a steady
hold, where the model is right but for a constant d, it smooths the sensors' noise with the
model, which the compass alone (0.3°) and the gyro alone (0.1°/s) could not.

**Consistency.** Each fusion's normalised innovation squared NIS = y²/S per sensor (y the
innovation, S its predicted variance) is handed on (`innovations`): for a consistent filter each is
a χ²(1) variable of mean 1. The firmware averages them (NAV_NIS_WINDOW) and resets the filter when
one stays beyond NAV_NIS_MAX, with one event naming the sensor; a non-finite or diverging
covariance or state resets it too. The next solution starts it again: it never hands the
controllers a NaN.

**Start.** One solution tells each state to within its sensor's noise, and the gyro's turn-on
bias only to within the sensor's figure (EST_GBIAS_INIT); the yaw acceleration the model does not
explain, d, is unknown at the start (a current, a moment, a hull unlike the model), and starts as
uncertain as the model's error on a full rudder, EST_MODEL_ERR · |b2| · START_RUDDER (30°), so that
the first seconds' measurements set it rather than the feedforward finding it out slowly. The
filter starts from that covariance, not from the steady state of a filter that has been running,
and runs the full recursion until it gets there (a minute or so, while the compass tells it the
bias).

**Arithmetic.** Discretised exactly for the loop period (zero-order hold, Van Loan's integral:
`autopilot.kalman`). While a solution arrives every tick, nothing manoeuvres and the covariance
is back at its steady state (the Riccati solution), the gain is the steady-state one and the
covariance arithmetic is skipped (a tick then costs a few dozen multiply-adds); otherwise the
full recursion runs (predict, then the three measurements as a batch, Joseph form) until the
covariance is back within 1e-6 of its steady state.

Position and surge speed are filtered apart, per axis: the position dead-reckons with the
estimated heading and the velocity over ground between fixes and takes a fix when a new one
arrives (a USBL or GNSS fix comes at about 1 Hz; the navigation solution holds it in between).
The filter is retuned, keeping its state, whenever its noise parameters change and whenever speed
scheduling changes the design model.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from autopilot.estimator import Estimate, NoiseFigures, _Nav
from autopilot.geo import LocalFrame, quaternion_xyzw_to_yaw, wrap_pi
from autopilot.kalman import FilterDesignError, dare_prior, discretize, steady_gain

if TYPE_CHECKING:
    from autopilot.control.design import DesignModel
    from autopilot.messages import GlobalNavigationSolution
    from autopilot.params import Params

TAU = 2.0 * math.pi
_PI = math.pi
STEADY_TOL = 1e-6  # the covariance is back at its steady state within this, relative
# diverging: the heading's standard deviation beyond 90°, or the yaw rate's beyond 60°/s
DIVERGED_PSI_VAR = (math.pi / 2) ** 2
DIVERGED_R_VAR = math.radians(60.0) ** 2
MANOEUVRE_S = 1.0  # how long the design model's error in a manoeuvre stays coherent [s]
# a hold: the servo's smoothed rate and the yaw acceleration within these are the noise's, not a manoeuvre
RATE_SMOOTH_S = 0.2
RUDDER_RATE_QUIET = math.radians(1.0)
YAW_ACCEL_QUIET = math.radians(0.1)
# in a steady turn the model's error (a share of its damping term a22 r: the hull's cross-flow drag
# grows with the rate) changes as the turn goes on: d may drift by that share over TURN_S, so that it,
# and not the gyro's bias, takes up the difference; a yaw rate within YAW_RATE_QUIET is a hold's
TURN_S = 20.0
YAW_RATE_QUIET = math.radians(0.5)
START_RUDDER = math.radians(30.0)  # d's uncertainty at the start: the model's error on this much rudder
Q_NEGLIGIBLE = 1e-3  # a manoeuvre's variance below this share of d's own is not worth the full recursion


class Innovations(NamedTuple):
    """The last fusion's normalised innovations squared, per sensor (None: nothing fused this tick)."""

    heading: float | None
    yaw_rate: float | None
    velocity: float | None


NO_INNOVATIONS = Innovations(None, None, None)


# the measurement rows, in fusing order: heading, gyro (r + b), sway
H_ROWS = np.array([[0.0, 0.0, 1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0, 0.0, 1.0]])


class FilterDesign(NamedTuple):
    F: np.ndarray  # state transition over one period
    G: np.ndarray  # rudder input over one period (zero-order hold)
    Qd: np.ndarray  # process noise over one period
    R: np.ndarray  # measurement variances (heading, gyro, sway)
    P_prior: np.ndarray  # steady-state covariance before a tick's measurements
    P_post: np.ndarray  # ... and after them
    K: np.ndarray  # steady-state gain for the three measurements as a batch
    S: tuple[float, float, float]  # the steady innovation variances (heading, gyro, sway)


@lru_cache(maxsize=128)
def filter_design(model: DesignModel, noise: NoiseFigures, dt: float) -> FilterDesign:
    """The filter for a design model, noise figures and period (cached: speed scheduling and the
    parameter checks ask for the same ones again). FilterDesignError if it has no steady state."""
    m = model
    A = np.zeros((6, 6))
    A[0, :2] = m.a11, m.a12
    A[1, :2] = m.a21, m.a22
    A[1, 4] = 1.0  # d acts on ṙ
    A[2, 1] = 1.0  # ψ̇ = r
    B = np.array([m.b1, m.b2, 0.0, 0.0, 0.0, 0.0])
    Qc = np.diag([noise.accel ** 2, noise.yaw_accel ** 2, 0.0, noise.gyro_bias_walk ** 2, noise.disturbance_walk ** 2,
                  noise.sway_offset_walk ** 2])
    F, G, Qd = discretize(A, B, Qc, dt)
    R = np.array([noise.heading_rad ** 2, noise.yaw_rate_radps ** 2, noise.velocity_mps ** 2])
    P_prior = dare_prior(F, H_ROWS, Qd, np.diag(R))
    K = steady_gain(P_prior, H_ROWS, np.diag(R))
    P_post = P_prior - K @ H_ROWS @ P_prior
    closed_loop = np.max(np.abs(np.linalg.eigvals((np.eye(6) - K @ H_ROWS) @ F)))
    if not (np.all(np.isfinite(K)) and closed_loop < 1.0):
        raise FilterDesignError("the navigation filter has no stable steady state with these noise figures")
    for a in (F, G, Qd, R, P_prior, K):
        a.setflags(write=False)
    P_post = 0.5 * (P_post + P_post.T)
    P_post.setflags(write=False)
    S = H_ROWS @ P_prior @ H_ROWS.T + np.diag(R)
    return FilterDesign(F, G, Qd, R, P_prior, P_post, K, (float(S[0, 0]), float(S[1, 1]), float(S[2, 2])))


class KalmanEstimator(_Nav):
    """The navigation filter (module docstring)."""

    kind = "kalman"

    def __init__(self, model: DesignModel, dt: float, noise: NoiseFigures, frame: LocalFrame) -> None:
        super().__init__(dt, frame)
        self._x: list[float] | None = None  # (v, r, psi, b, d, c)
        self._P: np.ndarray | None = None  # None: at the steady-state posterior
        self._delta_prev = 0.0  # the rudder the servo reported at the last tick [rad]
        self._rudder_rate = 0.0  # its rate, smoothed [rad/s]
        self.innovations = NO_INNOVATIONS
        self._pos: list[float] | None = None  # north, east
        self._pos_var = 0.0
        self._last_fix: tuple[float, float] | None = None
        self._u = 0.0
        self._u_var = 0.0
        self.resets = 0
        self.full_ticks = 0  # ticks that ran the covariance recursion (a benchmark's interest)
        self.retune(model, noise)

    # ---- design --------------------------------------------------------------------------
    def retune(self, model: DesignModel, noise: "NoiseFigures | Params") -> None:
        """Take a new design model or new noise figures. The state is kept; the covariance moves to
        the new steady state. FilterDesignError if there is none (the parameter checks refuse such
        figures before they reach the firmware)."""
        if not isinstance(noise, NoiseFigures):
            noise = NoiseFigures.from_params(noise)
        design = filter_design(model, noise, self.dt)
        self.model, self.noise, self.design = model, noise, design
        self.F, self.Qd, self.R = design.F, design.Qd, design.R
        self.G = design.G
        self.P_prior, self.P_post = design.P_prior, design.P_post
        self._post_scale = float(np.max(np.abs(design.P_post)))
        self._R_diag = np.diag(design.R)
        self._eye = np.eye(6)
        self._S = design.S
        self._q_scale = MANOEUVRE_S * self.dt  # q_m over one tick, per unit of EST_MODEL_ERR² (b2 δ̇)² ...
        self._q_negligible = Q_NEGLIGIBLE * float(design.Qd[4, 4])
        self._rate_smooth = min(1.0, self.dt / RATE_SMOOTH_S)
        # the hot path's constants, as plain floats
        F, G = design.F, design.G
        self._g = tuple(float(x) for x in G[:3])
        # the hot path's constants, flat: the rows of F that move (v, r, ψ depend on v, r, d) and G
        self._fg = tuple(float(F[i, j]) for i in range(3) for j in (0, 1, 4)) + self._g
        self._kf = tuple(float(x) for x in design.K.ravel())
        self._model_vr = (model.a11, model.a12, model.b1, model.a21, model.a22, model.b2)  # v̇ and ṙ
        self._heading_sd_steady = math.sqrt(float(design.P_post[2, 2]))
        # position and surge: a random walk per axis, dead-reckoned between fixes (the position's
        # growth from the velocity's noise and from the heading's, at 2 m/s)
        self._pos_q = self.dt ** 2 * (noise.velocity_mps ** 2 + (2.0 * noise.heading_rad) ** 2)
        self._pos_r = noise.position_m ** 2
        self._u_q = self.dt * noise.accel ** 2
        self._u_r = noise.velocity_mps ** 2
        self._half_dt = 0.5 * self.dt
        self._P = None  # mid-transient or not: from the new steady state

    # ---- what the navigation gate asks ---------------------------------------------------------
    def realign(self, nav: GlobalNavigationSolution) -> None:
        """The sensor has realigned: the filter starts again from this solution."""
        self._x = None
        self._P = None
        self.on_nav(nav)

    def predicted_heading(self) -> float | None:
        """The filter's one-step prediction of the heading (the innovation's reference), or None."""
        x = self._x
        if x is None:
            return None
        f20, f21, f24, g2 = self._fg[6], self._fg[7], self._fg[8], self._g[2]
        return x[2] + f20 * x[0] + f21 * x[1] + f24 * x[4] + g2 * self.rudder_rad

    def moving(self, threshold_mps: float) -> bool:
        return self._x is not None and math.hypot(self._u, self._x[0] + self._x[5]) > threshold_mps

    @property
    def covariance(self) -> np.ndarray:
        """The posterior covariance of (v, r, ψ, b, d, c)."""
        return self.P_post.copy() if self._P is None else self._P.copy()

    @property
    def steady(self) -> bool:
        return self._P is None

    def poison(self) -> None:
        """Fault injection (tests): make the covariance non-finite, as a numerical failure would."""
        P = self.covariance
        P[1, 1] = math.nan
        self._P = P

    # ---- the tick ------------------------------------------------------------------------
    def step(self, t: float) -> Estimate:
        delta = self.rudder_rad
        nav = self._nav if self._nav_fresh else None
        self._nav_fresh = False
        x = self._x
        q = 0.0 if x is None else self._manoeuvre_q(x, delta)
        self._delta_prev = delta
        if x is not None and nav is not None and self._P is None and q <= self._q_negligible:
            est = self._steady_step(t, x, delta, nav)  # the common tick: steady state
            if est is not None:
                return est
            self._reset("the state is not finite")
            self._start(nav)
        elif x is None:
            self.innovations = NO_INNOVATIONS
            if nav is None:
                return Estimate(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, delta, 0.0, 0.0, False)
            self._start(nav)
        else:
            self._full_tick(x, delta, nav, q)
            if nav is not None:
                self._fuse_position(nav)
            else:
                self._dead_reckon()
            why = self._health()
            if why is not None:
                self._reset(why)
                if nav is None:
                    return Estimate(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, delta, 0.0, 0.0, False)
                self._start(nav)
        if self._x is None:  # a solution that is not finite starts nothing
            return Estimate(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, delta, 0.0, 0.0, False)
        v, r, psi, b, d, c = self._x
        m = self.model
        v_dot = m.a11 * v + m.a12 * r + m.b1 * delta
        r_dot = m.a21 * v + m.a22 * r + m.b2 * delta
        pos = self._pos
        sd = self._heading_sd_steady if self._P is None else math.sqrt(max(0.0, float(self._P[2, 2])))
        return Estimate(t, self._u, v + c, r, psi, v_dot, r_dot, delta, pos[0], pos[1], True, b, d, sd)

    def reset(self, why: str) -> None:
        """Start again from the next solution (the firmware's consistency check asks this)."""
        self._reset(why)

    def _reset(self, why: str) -> None:
        self.reset_reason = why
        self.resets += 1
        self._x = None
        self._P = None
        self.innovations = NO_INNOVATIONS

    def _start(self, nav: GlobalNavigationSolution) -> None:
        x = [nav.linear_velocity_body[1], nav.angular_velocity_body[2],
             wrap_pi(quaternion_xyzw_to_yaw(nav.orientation_xyzw)), 0.0, 0.0, 0.0]
        n, e = self.frame.to_local(nav.latitude, nav.longitude)
        if not math.isfinite(sum(x) + n + e + nav.linear_velocity_body[0]):
            self._x = None  # the next finite solution starts the filter
            return
        self._x = x
        # one solution tells each state to within its sensor's noise, and the gyro's turn-on bias to
        # within the sensor's figure: the filter starts from that, not from the steady state of a
        # filter that has been running, and runs the full recursion until it gets there
        R = self.R
        b0 = self.noise.gyro_bias_initial ** 2
        d0 = (self.noise.model_error * abs(self._model_vr[5]) * START_RUDDER) ** 2
        start = (R[2], R[1] + b0, R[0], b0, d0, R[2])  # v, r, ψ, b, d, c
        P = np.array(self.P_post)
        for i, var in enumerate(start):
            if var > P[i, i]:
                P[i, :] = 0.0
                P[:, i] = 0.0
                P[i, i] = var
        self._P = P
        self._delta_prev = self.rudder_rad
        self._u = nav.linear_velocity_body[0]
        self._u_var = self._u_r
        self._pos = [n, e]
        self._pos_var = self._pos_r
        self._last_fix = (nav.latitude, nav.longitude)

    def _manoeuvre_q(self, x: list[float], delta: float) -> float:
        """What one tick adds to d's variance while the vehicle manoeuvres (module docstring)."""
        k = self.noise.model_error
        if k == 0.0:
            return 0.0
        a11, a12, b1, a21, a22, b2 = self._model_vr
        v, r, _, _, d, _ = x
        # the servo's rate, smoothed over RATE_SMOOTH_S: what the rudder's noise makes of it in a hold
        # stays within RUDDER_RATE_QUIET
        self._rudder_rate += (abs(delta - self._delta_prev) / self.dt - self._rudder_rate) * self._rate_smooth
        rudder_rate = max(0.0, self._rudder_rate - RUDDER_RATE_QUIET)
        yaw_accel = max(0.0, abs(a21 * v + a22 * r + b2 * delta + d) - YAW_ACCEL_QUIET)
        turn = max(0.0, abs(r) - YAW_RATE_QUIET) / TURN_S
        return self._q_scale * k * k * ((b2 * rudder_rate) ** 2 + (a22 * yaw_accel) ** 2 + (a22 * turn) ** 2)

    def _full_tick(self, x: list[float], delta: float, nav: GlobalNavigationSolution | None, q: float) -> None:
        """The full recursion: predict (d's variance grown by the manoeuvre's q), then the three
        measurements as a batch in Joseph form; back at the steady state, the steady gain again."""
        self.full_ticks += 1
        P = self.P_post if self._P is None else self._P
        xs = self.F @ np.array(x) + self.G * delta
        P = self.F @ P @ self.F.T + self.Qd
        if q:
            P[4, 4] += q
        if nav is None:
            self.innovations = NO_INNOVATIONS
            self._x = [float(xs[0]), float(xs[1]), wrap_pi(float(xs[2])), float(xs[3]), float(xs[4]), float(xs[5])]
            self._P = P
            return
        z = np.array([quaternion_xyzw_to_yaw(nav.orientation_xyzw), nav.angular_velocity_body[2],
                      nav.linear_velocity_body[1]])
        y = z - H_ROWS @ xs
        y[0] = wrap_pi(float(y[0]))
        S = H_ROWS @ P @ H_ROWS.T + self._R_diag
        try:
            K = np.linalg.solve(S, H_ROWS @ P).T
        except np.linalg.LinAlgError:  # S not finite (a rudder report far out of range made q so)
            self.innovations = NO_INNOVATIONS
            self._P = np.full_like(P, np.nan)  # `step` resets the filter: the covariance is not finite
            return
        IKH = self._eye - K @ H_ROWS
        P = IKH @ P @ IKH.T + K @ self._R_diag @ K.T
        P = 0.5 * (P + P.T)
        # back at the steady state: the steady gain from the next tick
        self._P = None if float(np.max(np.abs(P - self.P_post))) <= STEADY_TOL * self._post_scale else P
        xs = xs + K @ y
        self._x = [float(xs[0]), float(xs[1]), wrap_pi(float(xs[2])), float(xs[3]), float(xs[4]), float(xs[5])]
        self.innovations = Innovations(float(y[0] ** 2 / S[0, 0]), float(y[1] ** 2 / S[1, 1]),
                                       float(y[2] ** 2 / S[2, 2]))

    def _steady_step(self, t: float, x: list[float], delta: float, nav: GlobalNavigationSolution) -> Estimate | None:
        """The common tick, every tick of a run: `_steady_tick`, then `_fuse_position` (with its
        `_dead_reckon`), then the estimate, as `step` makes it, written out in one function with
        the same arithmetic in the same order (tests/autopilot/test_estimator.py checks it, bit for
        bit): the calls and attribute lookups cost about as much as the filter's arithmetic. None
        if the state is no longer finite (`step` then resets)."""
        f00, f01, f04, f10, f11, f14, f20, f21, f24, g0, g1, g2 = self._fg
        v, r, psi, b, d, c = x
        vp = f00 * v + f01 * r + f04 * d + g0 * delta
        rp = f10 * v + f11 * r + f14 * d + g1 * delta
        psip = psi + f20 * v + f21 * r + f24 * d + g2 * delta
        qx, qy, qz, qw = nav.orientation_xyzw  # quaternion_xyzw_to_yaw
        y0 = (math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz)) - psip + _PI) % TAU - _PI
        velocity = nav.linear_velocity_body
        y1 = nav.angular_velocity_body[2] - rp - b
        y2 = velocity[1] - vp - c
        k00, k01, k02, k10, k11, k12, k20, k21, k22, k30, k31, k32, k40, k41, k42, k50, k51, k52 = self._kf
        v = vp + k00 * y0 + k01 * y1 + k02 * y2
        r = rp + k10 * y0 + k11 * y1 + k12 * y2
        psi = (psip + k20 * y0 + k21 * y1 + k22 * y2 + _PI) % TAU - _PI
        b = b + k30 * y0 + k31 * y1 + k32 * y2
        d = d + k40 * y0 + k41 * y1 + k42 * y2
        c = c + k50 * y0 + k51 * y1 + k52 * y2
        self._x = [v, r, psi, b, d, c]
        # dead reckoning over the tick, from the heading at mid-tick and the velocity over ground
        dt = self.dt
        vg, psi_mid = v + c, psi - self._half_dt * r
        cos, sin = math.cos(psi_mid), math.sin(psi_mid)
        u, pos = self._u, self._pos
        north = pos[0] + dt * (u * cos - vg * sin)
        east = pos[1] + dt * (u * sin + vg * cos)
        pos_var = self._pos_var + self._pos_q
        u_var = self._u_var + self._u_q
        # surge: a random walk, measured by the DVL every solution
        u_r = self._u_r
        k = u_var / (u_var + u_r)
        self._u = u = u + k * (velocity[0] - u)
        self._u_var = (1.0 - k) * (1.0 - k) * u_var + k * k * u_r
        lat, lon = nav.latitude, nav.longitude
        last = self._last_fix
        if lat != last[0] or lon != last[1]:  # a new position fix (the sensor holds its last between)
            self._last_fix = (lat, lon)
            n, e = self.frame.to_local(lat, lon)
            pos_r = self._pos_r
            k = pos_var / (pos_var + pos_r)
            north += k * (n - north)
            east += k * (e - east)
            pos_var = (1.0 - k) * (1.0 - k) * pos_var + k * k * pos_r
        pos[0], pos[1] = north, east
        self._pos_var = pos_var
        if not math.isfinite(v + r + psi + b + d + c + north + east + u):
            return None
        s0, s1, s2 = self._S
        self.innovations = Innovations(y0 * y0 / s0, y1 * y1 / s1, y2 * y2 / s2)
        a11, a12, b1, a21, a22, b2 = self._model_vr
        return Estimate(t, u, v + c, r, psi, a11 * v + a12 * r + b1 * delta, a21 * v + a22 * r + b2 * delta,
                        delta, north, east, True, b, d, self._heading_sd_steady)

    def _dead_reckon(self) -> None:
        """The position over one tick, from the heading at mid-tick and the velocity over ground."""
        x = self._x
        v, psi = x[0] + x[5], x[2] - self._half_dt * x[1]
        c, s = math.cos(psi), math.sin(psi)
        u, dt, pos = self._u, self.dt, self._pos
        pos[0] += dt * (u * c - v * s)
        pos[1] += dt * (u * s + v * c)
        self._pos_var += self._pos_q
        self._u_var += self._u_q

    def _fuse_position(self, nav: GlobalNavigationSolution) -> None:
        """Dead-reckon over the tick, take the DVL's surge, and a position fix if a new one came."""
        self._dead_reckon()
        # surge: a random walk, measured by the DVL every solution
        u, u_var = self._u, self._u_var
        k = u_var / (u_var + self._u_r)
        self._u = u + k * (nav.linear_velocity_body[0] - u)
        self._u_var = (1.0 - k) * (1.0 - k) * u_var + k * k * self._u_r
        lat, lon = nav.latitude, nav.longitude
        last = self._last_fix
        if lat == last[0] and lon == last[1]:
            return  # the sensor holds its last fix between fixes: nothing new to fuse
        self._last_fix = (lat, lon)
        n, e = self.frame.to_local(lat, lon)
        pos, var, r = self._pos, self._pos_var, self._pos_r
        k = var / (var + r)
        pos[0] += k * (n - pos[0])
        pos[1] += k * (e - pos[1])
        self._pos_var = (1.0 - k) * (1.0 - k) * var + k * k * r

    def _health(self) -> str | None:
        P = self._P
        if P is not None:
            if not np.all(np.isfinite(P)):
                return "the covariance is not finite"
            if P[2, 2] > DIVERGED_PSI_VAR or P[1, 1] > DIVERGED_R_VAR:
                return (f"the covariance diverged (heading σ {math.degrees(math.sqrt(P[2, 2])):.0f}°, "
                        f"yaw rate σ {math.degrees(math.sqrt(P[1, 1])):.0f}°/s)")
        x = self._x
        if not math.isfinite(x[0] + x[1] + x[2] + x[3] + x[4] + x[5] + self._pos[0] + self._pos[1] + self._u):
            return "the state is not finite"
        return None


