"""`hosmc`: the project's chattering-free second-order sliding-mode heading controller.

The paper's HOSMC acts on the raw step: its rudder jumps into motion, its surface leaves a
steady error under a constant disturbance (the sway term of s), and its speed is fixed by β and
the surface. This controller keeps the paper's structure — the rudder *rate* is the control and
the rudder its integral, so δ is continuous — and adds four things:

1. a planned reference (`reference.HeadingReference`) that the design model can follow exactly and
   that reaches the setpoint in finite time, giving ψ_r, r_r, v_r and the feedforward rudder δ_r
   and rate δ̇_r; when the rudder saturates it is planned again from the vehicle's state, so it
   never runs ahead of what the vehicle can do;
2. integral action: the error state is z = (ṽ, r̃, ψ̃, ∫ψ̃) with x̃ = x − x_r, so a constant yaw
   disturbance or model error leaves no steady heading error;
3. a sliding surface s = hᵀz with h = (0, 1, 2λ, λ²), λ = HSM_POLE (`yaw_surface`): on s = 0 the
   heading error obeys ψ̃̈ + 2λ ψ̃̇ + λ² ψ̃ = 0, a double pole at −λ, and the sway error ṽ (absent
   from s) follows its own stable dynamics driven by r̃; the firmware knows ṽ only through
   the design-model estimate. (`design.surface_from_poles` places all sliding poles by
   Ackermann's formula instead, weighting ṽ too; this controller does not use it.)
4. disturbance feedforward: the navigation filter estimates the yaw acceleration the design model
   does not explain, d (the hull's own error, a yaw moment); the rudder gets −d_f/b2 on top of the
   sliding-mode law, d_f being d low-passed over HSM_DOB_TAU, and the law's ż takes the
   compensated acceleration (the design model's ṙ with the rudder it commands, not with the
   feedforward). The sliding mode then meets the design model it was designed on, whatever the
   hull: a hull 25 % weaker in the rudder, or the NPS AUV II's own cross-flow drag in a hard
   turn, no longer stores its model error in the integrator, to be given back as an overshoot
   after the turn.

With s_c = ṡ + β s and the augmented model (A_z, B_z), the second-order law is

    δ̇ = δ̇_r − (hᵀB_z)⁻¹ (hᵀA_z + β hᵀ) ż + K′ sat(s_c/Φ)

(`design.hosmc` on the augmented model), integrated into δ with anti-windup at the rudder limit;
while the rudder is saturated the integrator of ψ̃ is frozen and the reference is planned again
from the vehicle's state, so that neither winds up when a turn asks for more rudder than there is.
On the nominal model the error stays at zero and the rudder is δ_r; the sliding-mode feedback
only corrects what the design model and the disturbance estimate get wrong.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.control import design
from autopilot.control.base import ControlOutput, HeadingController, design_model_from, switch
from autopilot.control.reference import HeadingReference
from autopilot.estimator import Estimate
from autopilot.geo import wrap_pi
from autopilot.params import Params


def augmented_model(model: design.DesignModel) -> tuple[np.ndarray, np.ndarray]:
    """(A_z, B_z) for z = (ṽ, r̃, ψ̃, ∫ψ̃)."""
    A = np.zeros((4, 4))
    A[:3, :3] = model.A
    A[3, 2] = 1.0
    B = np.zeros(4)
    B[:3] = model.B
    return A, B


def yaw_surface(pole_radps: float) -> np.ndarray:
    """h = (0, 1, 2λ, λ²) on z = (ṽ, r̃, ψ̃, ∫ψ̃): on s = 0 the heading error obeys
    ψ̃̈ + 2λ ψ̃̇ + λ² ψ̃ = 0 (after differentiating once), a double pole at −λ."""
    lam = pole_radps
    return np.array([0.0, 1.0, 2.0 * lam, lam * lam])


DOB_RUDDER_RATE = math.radians(5.0)  # [rad/s]


class Hosmc(HeadingController):
    name = "hosmc"

    def __init__(self, params: Params, dt: float, speed_ratio: float = 1.0) -> None:
        self.delta = 0.0  # the sliding-mode law's own rudder, the integral of its δ̇ [rad]
        self.integral = 0.0
        self.disturbance = 0.0  # d_f, the filter's unexplained yaw acceleration low-passed [rad/s²]
        self.saturated = False  # the last command was at the rudder's limit
        self.reference: HeadingReference | None = None
        super().__init__(params, dt, speed_ratio)

    def retune(self, params: Params, speed_ratio: float | None = None) -> None:
        super().retune(params, speed_ratio)
        model = design_model_from(params, self.speed_ratio)
        A, B = augmented_model(model)
        self.b2 = model.b2
        tau = params["HSM_DOB_TAU"]
        self.dob_gain = 0.0 if tau <= 0.0 else min(1.0, self.dt / tau)  # 0: no disturbance feedforward
        # the feedforward moves the rudder at most at DOB_RUDDER_RATE: well within the servo's rate, so
        # that the loop it closes through the filter never meets the servo's rate limit
        self._dob_step = abs(model.b2) * DOB_RUDDER_RATE * self.dt
        pole = params["HSM_POLE"]
        h = yaw_surface(pole)
        self.beta = params["HSM_BETA"]
        self.h = tuple(float(x) for x in h)
        self.g = design.hosmc(A, B, h, self.beta, k_reach=0.0).g
        self.k_switch = params["HSM_K_SW"]
        self.phi_min = params["HSM_PHI"]
        self.noise_rate_radps = math.radians(params["HSM_NOISE_RATE"])
        # ∂s_c/∂(v, r, ψ, b, d, c) of the estimate's errors: s_c = ṡ + βs with ṡ = r̃̇ + 2λr̃ + λ²ψ̃ and
        # r̃̇ from the design model, a21 v + a22 r + b2 δ + d (the ∫ψ̃ term moves too slowly to matter)
        self._sc_row = np.array([model.a21, model.a22 + 2 * pole + self.beta, pole * pole + 2 * pole * self.beta,
                                 0.0, 1.0, 0.0])
        self._widen()
        # the limits as they are: a vehicle that cannot turn as fast (slower, or a weaker hull) saturates
        # its rudder, and the reference then follows what it achieves (`update`)
        ref = (math.radians(params["HSM_REF_RATE"]), math.radians(params["HSM_REF_ACC"]), params["HSM_REF_TIME"])
        if self.reference is None:
            self.reference = HeadingReference(model, *ref, self.dt)
        else:
            self.reference.retune(model, *ref)

    def set_estimate_covariance(self, covariance) -> None:
        self._covariance = None if covariance is None else np.asarray(covariance)
        self._widen()

    def _widen(self) -> None:
        """Φ = max(HSM_PHI, K′ σ(s_c) / HSM_NOISE_RATE): inside the boundary layer the switching term
        is the linear feedback (K′/Φ) s_c, so the estimate's noise σ(s_c) becomes rudder-rate noise
        K′σ/Φ; the layer is made wide enough that this stays within HSM_NOISE_RATE. With an ideal
        sensor σ is tiny and Φ is HSM_PHI."""
        P = getattr(self, "_covariance", None)
        sigma = 0.0
        if P is not None and P.shape == (6, 6):
            sigma = math.sqrt(max(0.0, float(self._sc_row @ P @ self._sc_row)))
        self.sigma_sc = sigma
        self.phi = max(self.phi_min, self.k_switch * sigma / self.noise_rate_radps)

    def command_turn(self, direction: int, max_rate_radps: float | None) -> None:
        self.reference.command_turn(direction, max_rate_radps)

    def reset(self, est: Estimate, setpoint_rad: float) -> None:
        """Start from where the vehicle is: zero error, the rudder where it is measured."""
        self.reference.reset(est.psi, est.r, est.r_dot + est.yaw_disturbance, est.v)
        self.disturbance = est.yaw_disturbance if self.dob_gain else 0.0
        self.delta = self.clamp_rudder(est.rudder) + self.disturbance / self.b2
        self.integral = 0.0
        self.saturated = False

    def update(self, est: Estimate, setpoint_rad: float) -> ControlOutput:
        ref = self.reference.update(setpoint_rad)
        # the disturbance feedforward, and the yaw acceleration the law sees: the design model's with
        # the rudder the law commands (the measured rudder less the feedforward), i.e. ṙ + d
        if self.dob_gain and not self.saturated:  # at the limit the feedforward holds (anti-windup)
            step = self.dob_gain * (est.yaw_disturbance - self.disturbance)
            lim = self._dob_step
            self.disturbance += lim if step > lim else -lim if step < -lim else step
        feedforward = -self.disturbance / self.b2
        ev = est.v - ref.v
        er = est.r - ref.r
        epsi = wrap_pi(est.psi - ref.psi)
        hv, hr, hp, hi = self.h
        s = hv * ev + hr * er + hp * epsi + hi * self.integral
        # ż = (ṽ̇, r̃̇, ψ̃̇, ψ̃), from the design model driven by the measured rudder
        z_dot = (est.v_dot - ref.v_dot, est.r_dot + self.disturbance - ref.a, er, epsi)
        s_dot = hv * z_dot[0] + hr * z_dot[1] + hp * z_dot[2] + hi * z_dot[3]
        s_c = s_dot + self.beta * s
        g = self.g
        delta_dot = (
            ref.rudder_rate
            + g[0] * z_dot[0] + g[1] * z_dot[1] + g[2] * z_dot[2] + g[3] * z_dot[3]
            + self.k_switch * switch(s_c, self.phi, 1)
        )
        unclamped = self.delta + self.dt * delta_dot
        rudder = self.clamp_rudder(unclamped + feedforward)
        self.saturated = rudder != unclamped + feedforward
        if not self.saturated:
            self.delta = unclamped
            self.integral += self.dt * epsi
        else:
            # saturated: the law's rudder stops at the limit, and the reference is planned again from
            # the vehicle's state instead of running ahead (anti-windup)
            self.delta = rudder - feedforward
            self.reference.track(est.psi, est.r, est.r_dot + self.disturbance, est.v)
        return ControlOutput(rudder, s, s_c, ref.psi)
