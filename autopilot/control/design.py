"""Sliding-mode design from a linear design model.

The design model is the paper's eq. (19) form, with state x = (v, r, ψ) and input δ:

    ẋ = A x + B δ,   A = [[a11, a12, 0], [a21, a22, 0], [0, 1, 0]],   B = (b1, b2, 0).

For a sliding surface s = hᵀ x̃ (x̃ = x − x_d):

* Textbook first-order SMC (Utkin): ṡ = hᵀA x + hᵀB δ = −K sign(s) gives
  δ = −(hᵀB)⁻¹ hᵀA x − (hᵀB)⁻¹ K sign(s).  For the paper's h = (0.15, 1.65, 1) the equivalent
  part is δ_eq = −0.526 v − 0.129 r. The paper's printed eq. (29),
  δ = 0.5260 v + 0.162 r + 4.3465 (ψ−ψd) + 1.5 sign(s/0.05), differs from it: the sign of its
  v term is flipped, its r term is 0.162 instead of 0.129, and its 4.3465 (ψ−ψd) term (≈ 1/|hᵀB|)
  has no counterpart, since A's ψ column is zero. `smc_paper` implements the printed law; this
  function gives the textbook one.

* Second-order SMC (paper eqs. 30–34): with s_c = ṡ + β s, ṡ_c = hᵀA ẋ + hᵀB δ̇ + β hᵀ ẋ, so
  δ̇ = −(hᵀB)⁻¹ (hᵀA + β hᵀ) ẋ + K′ sign(s_c) with K′ = −K/(hᵀB) gives ṡ_c = −K sign(s_c).
  For the paper's model, h and β = 0.25 this reproduces the printed −0.36215, 1.67170,
  1.09150 and, for K ≈ 0.172, K′ = 0.75.

* Surface placement (Ackermann's formula for sliding surfaces, Ackermann & Utkin 1998,
  IEEE TAC 43(2)): hᵀ = e_nᵀ C⁻¹ p(A), with C the controllability matrix and p the monic
  polynomial of the n−1 wanted sliding-mode eigenvalues.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class DesignError(ValueError):
    """The requested design does not exist for this model (e.g. hᵀB = 0)."""


@dataclass(frozen=True)
class DesignModel:
    """The firmware's linear sway–yaw model (paper eq. 19 form), SI units."""

    a11: float = -0.209
    a12: float = -0.605
    a21: float = -0.054
    a22: float = -0.569
    b1: float = 0.145
    b2: float = -0.152

    @property
    def A(self) -> np.ndarray:
        return np.array([[self.a11, self.a12, 0.0], [self.a21, self.a22, 0.0], [0.0, 1.0, 0.0]])

    @property
    def B(self) -> np.ndarray:
        return np.array([self.b1, self.b2, 0.0])

    def accelerations(self, v: float, r: float, rudder_rad: float) -> tuple[float, float]:
        """(v̇, ṙ) predicted by the model: what the firmware uses for the controllers' derivatives."""
        return (
            self.a11 * v + self.a12 * r + self.b1 * rudder_rad,
            self.a21 * v + self.a22 * r + self.b2 * rudder_rad,
        )

    def at_speed(self, ratio: float) -> "DesignModel":
        """The model at `ratio` times its design speed. The sway–yaw forces of a hull scale with
        u·v, u·r and u²·δ (e.g. the NPS AUV II's Y = r2 Y_v u v + … + r2 Y_δ u² δ), so the
        linearised A scales with u and B with u²."""
        k = ratio
        return DesignModel(self.a11 * k, self.a12 * k, self.a21 * k, self.a22 * k, self.b1 * k * k, self.b2 * k * k)

    def zero_dynamics_pole(self) -> float:
        """Pole of the sway dynamics when the yaw rate is prescribed: a11 − b1·a21/b2.

        A reference model that inverts the yaw channel is only usable when this is negative.
        """
        if self.b2 == 0.0:
            raise DesignError("design model: b2 = 0, the rudder has no yaw authority")
        return self.a11 - self.b1 * self.a21 / self.b2


@dataclass(frozen=True)
class SmcGains:
    """δ = k_eq · x̃ + k_switch · switch(s); for the textbook law k_eq = −(hᵀB)⁻¹ hᵀA."""

    k_eq: tuple[float, float, float]
    k_switch: float


@dataclass(frozen=True)
class HosmcGains:
    """δ̇ = g · ẋ + k_switch · switch(s_c), s_c = hᵀẋ + β hᵀx̃."""

    g: tuple[float, float, float]
    k_switch: float


def _hB(A: np.ndarray, B: np.ndarray, h: np.ndarray) -> float:
    hb = float(h @ B)
    if abs(hb) < 1e-12:
        raise DesignError(f"sliding surface h = {tuple(round(float(x), 6) for x in h)} gives hᵀB = 0: "
                          "the rudder cannot move s")
    return hb


def textbook_smc(A, B, h, k_reach: float) -> SmcGains:
    A, B, h = np.asarray(A, float), np.asarray(B, float), np.asarray(h, float)
    hb = _hB(A, B, h)
    k_eq = -(h @ A) / hb
    return SmcGains(tuple(float(x) for x in k_eq), float(-k_reach / hb))


def hosmc(A, B, h, beta: float, k_reach: float) -> HosmcGains:
    """Second-order SMC gains (paper eqs. 32–34) for any model, surface h, β and reaching gain K."""
    A, B, h = np.asarray(A, float), np.asarray(B, float), np.asarray(h, float)
    hb = _hB(A, B, h)
    g = -(h @ A + beta * h) / hb
    return HosmcGains(tuple(float(x) for x in g), float(-k_reach / hb))


def reaching_gain(A, B, h, k_switch: float) -> float:
    """K such that ṡ (or ṡ_c) = −K switch(·), for a given switching gain k_switch (e.g. the paper's K′)."""
    return float(-k_switch * _hB(np.asarray(A, float), np.asarray(B, float), np.asarray(h, float)))


def surface_from_poles(A, B, poles) -> np.ndarray:
    """Sliding surface h (scaled so its last entry is 1) whose sliding mode has the given n−1 poles."""
    A, B = np.asarray(A, float), np.asarray(B, float).reshape(-1)
    n = A.shape[0]
    poles = list(poles)
    if len(poles) != n - 1:
        raise DesignError(f"need {n - 1} sliding poles for a {n}-state model, got {len(poles)}")
    C = np.column_stack([np.linalg.matrix_power(A, k) @ B for k in range(n)])
    if abs(np.linalg.det(C)) < 1e-12:
        raise DesignError("design model is not controllable from the rudder")
    coeffs = np.real(np.poly(poles))  # monic, highest power first
    pA = sum(c * np.linalg.matrix_power(A, n - 1 - i) for i, c in enumerate(coeffs))
    e_n = np.zeros(n)
    e_n[-1] = 1.0
    h = e_n @ np.linalg.inv(C) @ pA
    return h / h[-1]


def sliding_poles(A, B, h) -> np.ndarray:
    """Eigenvalues of the sliding motion on hᵀx = 0 under equivalent control (n−1 of them)."""
    A, B, h = np.asarray(A, float), np.asarray(B, float).reshape(-1), np.asarray(h, float)
    hb = _hB(A, B, h)
    A_eq = A - np.outer(B, h @ A) / hb  # closed loop with δ_eq = −(hᵀB)⁻¹ hᵀA x
    eig = np.linalg.eigvals(A_eq)
    # one eigenvalue sits at 0 (the direction off the surface); drop it
    idx = int(np.argmin(np.abs(eig)))
    return np.sort_complex(np.delete(eig, idx))
