"""Healey & Lienard's cross-flow drag strip integrals in six degrees of freedom, in closed form.

A station at x along the hull (body axes, x forward) moves through the water across the hull with
a = v + x r sideways and b = w − x q downwards (the velocity of the point (x, 0, 0) is
(u, v, w) + ω × (x, 0, 0)). Healey & Lienard (1993) load each strip with the drag
(ρ/2)·D(x) = (ρ/2)·(C_dy h a² + C_dz b b²) along the local cross-flow direction (a, b)/U_cf,
U_cf = √(a² + b²), so that over x ∈ [−ℓ, ℓ] (ℓ = L/2)

    Y_cf = −(ρ/2) ∫ D a/U_cf dx        Z_cf = −(ρ/2) ∫ D b/U_cf dx
    N_cf = −(ρ/2) ∫ D a x/U_cf dx      M_cf = +(ρ/2) ∫ D b x/U_cf dx

(the moment of a force F_z at x about the y axis is −x F_z, about the z axis +x F_y). With b ≡ 0
these are the 3-DOF model's integrals (`plant.nps_auv2.cross_flow_integrals`) times C_dy h.

MSS's `npsauv.m` sums the same integrand over 11 stations 0.53 m apart, each weighted with the full
spacing (a rule that over-counts ∫x² dx by 32 %); here the integral is exact. Writing the
cross-flow as c(x) = P + x Q with P = (v, w), Q = (r, −q), and t = x − x₀ measured from the
station x₀ of least cross-flow d = |c(x₀)|, U = √(|Q|² t² + d²) and every integrand is a cubic or
quartic in t over U, whose antiderivatives are the standard ones (K_m = ∫ t^m/U dt by
K_m = t^(m−1) U/(m |Q|²) − (m−1)/m (d²/|Q|²) K_(m−2)). Where |Q| ℓ < 0.05 |P| (a nearly uniform cross-flow, where
those antiderivatives would cancel) three-point Gauss–Legendre quadrature is used instead: the
integrand is then analytic on the hull with its nearest singularity 20 half-lengths away, and the
rule is exact for the cubic it nearly is (its error is below 1e-9 of the drag). A test checks both
against fine quadrature and each other at the switch.
"""

from __future__ import annotations

import math

_GAUSS_NODE = math.sqrt(0.6)  # ±√(3/5) of the half-length; weights 8/9 (centre) and 5/9
_UNIFORM_RATIO_SQ = 0.05**2  # |Q|ℓ/|P| below which the flow along the hull is nearly uniform


def strip_cross_flow(v: float, w: float, q: float, r: float, c_y: float, c_z: float,
                     half_length_m: float) -> tuple[float, float, float, float]:
    """(∫ D a/U dx, ∫ D b/U dx, ∫ D a x/U dx, ∫ D b x/U dx) over x ∈ [−ℓ, ℓ], with a = v + x r,
    b = w − x q, U = √(a² + b²) and D = c_y a² + c_z b² (c_y = C_dy·height, c_z = C_dz·width)."""
    ell = half_length_m
    k = q * q + r * r
    p2 = v * v + w * w
    if k * ell * ell < _UNIFORM_RATIO_SQ * p2:
        g = _GAUSS_NODE * ell
        u0 = math.sqrt(p2)
        d0 = (c_y * v * v + c_z * w * w) / u0 * (8.0 / 9.0) * ell
        a1, b1 = v + g * r, w - g * q
        a2, b2 = v - g * r, w + g * q
        d1 = (c_y * a1 * a1 + c_z * b1 * b1) / math.sqrt(a1 * a1 + b1 * b1) * (5.0 / 9.0) * ell
        d2 = (c_y * a2 * a2 + c_z * b2 * b2) / math.sqrt(a2 * a2 + b2 * b2) * (5.0 / 9.0) * ell
        return (d0 * v + d1 * a1 + d2 * a2, d0 * w + d1 * b1 + d2 * b2,
                g * (d1 * a1 - d2 * a2), g * (d1 * b1 - d2 * b2))
    if k == 0.0:  # no flow at all
        return (0.0, 0.0, 0.0, 0.0)
    ik = 1.0 / k
    x0 = (w * q - v * r) * ik  # the station of least cross-flow
    a0, b0 = v + x0 * r, w - x0 * q  # the cross-flow there, perpendicular to Q
    d2 = a0 * a0 + b0 * b0
    t1, t2 = -ell - x0, ell - x0  # t = x − x0; U(t) = √(k t² + d²)
    u1, u2 = math.sqrt(k * t1 * t1 + d2), math.sqrt(k * t2 * t2 + d2)
    # K_m = ∫ t^m/U dt = t^(m−1) U/(m k) − (m−1)/m (d²/k) K_(m−2)
    if d2 > 1e-300:  # K0 = ln((√k t2 + U2)/(√k t1 + U1))/√k, each sum written without cancellation
        sk = math.sqrt(k)
        y1, y2 = sk * t1, sk * t2
        f1 = y1 + u1 if y1 >= 0.0 else d2 / (u1 - y1)
        f2 = y2 + u2 if y2 >= 0.0 else d2 / (u2 - y2)
        k0 = math.log(f2 / f1) / sk
    else:  # the cross-flow vanishes at x0: every coefficient of K0 carries d² or more
        k0 = 0.0
    e = d2 * ik
    p1, p2 = t1 * u1, t2 * u2
    k1 = (u2 - u1) * ik
    k2 = 0.5 * ((p2 - p1) * ik - e * k0)
    k3 = ((t2 * p2 - t1 * p1) * ik - 2.0 * e * k1) / 3.0
    k4 = 0.25 * ((t2 * t2 * p2 - t1 * t1 * p1) * ik - 3.0 * e * k2)
    # D(t) = α0 + α1 t + α2 t²; D·a and D·b as cubics in t
    al0 = c_y * a0 * a0 + c_z * b0 * b0
    al1 = 2.0 * (c_y * a0 * r - c_z * b0 * q)
    al2 = c_y * r * r + c_z * q * q
    A0, A1, A2, A3 = al0 * a0, al0 * r + al1 * a0, al1 * r + al2 * a0, al2 * r
    B0, B1, B2, B3 = al0 * b0, al1 * b0 - al0 * q, al2 * b0 - al1 * q, -al2 * q
    fy = A0 * k0 + A1 * k1 + A2 * k2 + A3 * k3
    fz = B0 * k0 + B1 * k1 + B2 * k2 + B3 * k3
    return (fy, fz, x0 * fy + A0 * k1 + A1 * k2 + A2 * k3 + A3 * k4, x0 * fz + B0 * k1 + B1 * k2 + B2 * k3 + B3 * k4)
