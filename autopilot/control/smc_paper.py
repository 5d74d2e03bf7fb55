"""First-order SMC, the paper's eq. (29) as printed.

    δ = 0.5260 v + 0.162 r + 4.3465 (ψ − ψd) + 1.5 sign(s/0.05),   s = 0.15 v + 1.65 r + (ψ − ψd)

This is *not* the textbook equivalent control for that surface, −(hᵀB)⁻¹ hᵀA x = −0.526 v
− 0.129 r (see `design.textbook_smc`): the printed v term has the opposite sign, the r term
differs, and the 4.3465 (ψ − ψd) term (≈ 1/|hᵀB|) has no textbook counterpart. It stabilises all
the same because the switching term dominates. With `sign` it chatters bang-bang at the loop
rate between the rudder limits; `sat` replaces sign(s/Φ) by the boundary layer sat(s/Φ).
"""

from __future__ import annotations

from autopilot.control.base import ControlOutput, HeadingController, switch
from autopilot.estimator import Estimate
from autopilot.geo import wrap_pi
from autopilot.params import Params


class SmcPaper(HeadingController):
    name = "smc_paper"

    def retune(self, params: Params, speed_ratio: float | None = None) -> None:
        super().retune(params, speed_ratio)
        self.h = (params["SMC_H_V"], params["SMC_H_R"], params["SMC_H_PSI"])
        self.k = (params["SMP_K_V"], params["SMP_K_R"], params["SMP_K_PSI"])
        self.k_switch = params["SMP_K_SW"]
        self.phi = params["SMP_PHI"]
        self.switching = params["SMP_SWITCH"]

    def update(self, est: Estimate, setpoint_rad: float) -> ControlOutput:
        e = wrap_pi(est.psi - setpoint_rad)
        hv, hr, hp = self.h
        kv, kr, kp = self.k
        s = hv * est.v + hr * est.r + hp * e
        delta = kv * est.v + kr * est.r + kp * e + self.k_switch * switch(s, self.phi, self.switching)
        return ControlOutput(self.clamp_rudder(delta), s, 0.0, setpoint_rad)
