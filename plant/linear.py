"""The paper's linear sway–yaw model of the NPS AUV II (paper eq. 19).

    v̇ = −0.209 v − 0.605 r + 0.145 δ
    ṙ = −0.054 v − 0.569 r − 0.152 δ
    ψ̇ = r

SI units: v [m/s], r [rad/s], δ [rad]. The coefficients are those of the NPS AUV II
(Healey & Lienard 1993) linearised at about 1.8 m/s; positive rudder gives a negative yaw
moment. The model has no surge dynamics: the vehicle moves at the constant surge speed u0.

An external yaw moment (environment) enters as ṙ += N/I, with I the effective yaw inertia of
the NPS AUV II, Iz − r5·N_ṙ (see `nps_auv2`), so that one moment means the same on both plants.
"""

from __future__ import annotations

from dataclasses import dataclass

from plant.nps_auv2 import NPS_YAW_INERTIA_KGM2


@dataclass(frozen=True, slots=True)
class LinearHull:
    a11: float = -0.209
    a12: float = -0.605
    a21: float = -0.054
    a22: float = -0.569
    b1: float = 0.145
    b2: float = -0.152
    surge_speed_mps: float = 1.8
    yaw_inertia_kgm2: float = NPS_YAW_INERTIA_KGM2

    name = "linear"

    def accelerations(
        self, u: float, v: float, r: float, rudder_rad: float, prop_radps: float, yaw_moment_Nm: float
    ) -> tuple[float, float, float]:
        dv = self.a11 * v + self.a12 * r + self.b1 * rudder_rad
        dr = self.a21 * v + self.a22 * r + self.b2 * rudder_rad + yaw_moment_Nm / self.yaw_inertia_kgm2
        return (0.0, dv, dr)

    def trim_propeller_radps(self, speed_mps: float) -> float:
        """The linear model has no surge dynamics; report the NPS AUV II trim shaft speed for telemetry."""
        return speed_mps / 0.012
