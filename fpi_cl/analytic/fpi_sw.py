"""FPI-SW references for M = 4 (docs/method.md §3, §5; dissertation eq. 5.2-5.7, appendix D).

Path weight W = exp(-α Σ_j (1 - T_{j+1}·T_j)) over the M-1 joints, α = 1/(σ_b μ Δs),
tangents T_0 = ω_S, T_1..T_N free unit steps, T_{M-1} = ω_R, and
G_M = Δs^{-3} ∫ W dμ_N^q with μ_N^q = ∏ dΩ(β_i) δ³(q - Σ β_i).

Closed form for M = 4 (N = 2). Integrating β_2 against δ³(q - β_1 - β_2) leaves
δ(|q - β_1| - 1) on the sphere of β_1; with r = β_1·q̂ that is δ(r - q/2)/q, so
β_1 = q/2 + sqrt(1 - q²/4) u(ψ), u ⊥ q, β_2 = q - β_1, and
    G_4 = Δs^{-3} (1/q) ∫_0^{2π} W(ψ) dψ.
On that circle β_1·β_2 = q²/2 - 1 and ω_S·β_1 + β_2·ω_R = q·(ω_S + ω_R)/2
+ sqrt(1 - q²/4) u·(ω_S - ω_R), so the exponent is
    -4α + (α/2)(q² + q·(ω_S + ω_R)) + α sqrt(1 - q²/4) |(ω_S - ω_R)_⊥| cos ψ,
where ⊥ is the part perpendicular to q (u has no component along q). The ψ integral
is 2π I_0(...). Eq. 5.7 / D.43 as printed uses |ω_R - ω_S| in place of its
perpendicular part (the step D.37 -> D.38 drops the projection): the two agree only
when ω_S - ω_R ⊥ q (for instance ω_S = ω_R).

At q = 0 the circle is a whole sphere's worth of solutions (F_2(r) = 2π/r diverges):
G_4 is infinite there; q >= 2 has no paths and G_4 = 0.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.special import ive, logsumexp


def _m4_geometry(bc):
    if bc.segments != 4:
        raise ValueError(f"the M = 4 formulas need segments = 4, not {bc.segments}")
    q = np.asarray(bc.q, dtype=np.float64)
    omega_s = np.asarray(bc.source_direction, dtype=np.float64)
    omega_r = np.asarray(bc.receiver_direction, dtype=np.float64)
    return q, float(np.linalg.norm(q)), omega_s, omega_r


def _log_g4(bc, alpha: float, perpendicular: bool) -> float:
    q, q_len, omega_s, omega_r = _m4_geometry(bc)
    if q_len >= 2.0:
        return -math.inf
    if q_len == 0.0:
        return math.inf
    diff = omega_s - omega_r
    if perpendicular:
        diff = diff - (diff @ q) / (q_len * q_len) * q
    bessel_arg = alpha * math.sqrt(1.0 - q_len * q_len / 4.0) * float(np.linalg.norm(diff))
    # log I_0(z) = log(ive(0, z)) + z, finite for any z.
    log_i0 = math.log(ive(0, bessel_arg)) + bessel_arg
    return (-3.0 * math.log(bc.ds) + math.log(2.0 * math.pi / q_len) - 4.0 * alpha
            + 0.5 * alpha * (q_len * q_len + float(q @ (omega_s + omega_r))) + log_i0)


def log_g4_closed_form(bc, alpha: float) -> float:
    """log G_4 from the corrected eq. 5.7 (Bessel argument uses (ω_S - ω_R)_⊥)."""
    return _log_g4(bc, alpha, perpendicular=True)


def g4_closed_form(bc, alpha: float) -> float:
    return math.exp(log_g4_closed_form(bc, alpha))


def log_g4_dissertation_literal(bc, alpha: float) -> float:
    """log G_4 from eq. 5.7 exactly as printed (|ω_R - ω_S|): wrong unless ω_S - ω_R ⊥ q.
    Kept so the tests can show the difference."""
    return _log_g4(bc, alpha, perpendicular=False)


def g4_dissertation_literal(bc, alpha: float) -> float:
    return math.exp(log_g4_dissertation_literal(bc, alpha))


def _perpendicular_frame(axis: np.ndarray):
    """Two unit vectors completing axis (unit) to an orthonormal frame."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


def _log_circle_integral(bc, alpha: float, n: int) -> float:
    """log ∫_0^{2π} W(ψ) dψ by the n-point periodic trapezoid rule, W evaluated from the
    four tangents directly (not from the simplified exponent of the closed form)."""
    q, q_len, omega_s, omega_r = _m4_geometry(bc)
    e1, e2 = _perpendicular_frame(q / q_len)
    psi = 2.0 * math.pi * np.arange(n) / n
    radius = math.sqrt(max(0.0, 1.0 - q_len * q_len / 4.0))
    beta1 = 0.5 * q + radius * (np.cos(psi)[:, None] * e1 + np.sin(psi)[:, None] * e2)
    beta2 = q - beta1
    tangents = [np.broadcast_to(omega_s, beta1.shape), beta1, beta2, np.broadcast_to(omega_r, beta1.shape)]
    log_w = -alpha * sum(1.0 - np.sum(tangents[j + 1] * tangents[j], axis=1) for j in range(3))
    return float(logsumexp(log_w)) + math.log(2.0 * math.pi / n)


def log_g4_quadrature(bc, alpha: float, n: int = 256):
    """(log G_4, error estimate of that log) by quadrature of the discrete integral
    G_4 = Δs^{-3} (1/q) ∫_0^{2π} W(ψ) dψ. The trapezoid rule on a periodic analytic
    integrand converges exponentially, so |rule(n) - rule(n/2)| bounds rule(n/2)'s error
    and is a (very) pessimistic estimate for rule(n)'s."""
    q, q_len, _, _ = _m4_geometry(bc)
    if q_len >= 2.0:
        return -math.inf, 0.0
    if q_len == 0.0:
        return math.inf, 0.0
    if n < 4 or n % 2:
        raise ValueError("n must be even and >= 4")
    prefix = -3.0 * math.log(bc.ds) - math.log(q_len)
    fine, coarse = _log_circle_integral(bc, alpha, n), _log_circle_integral(bc, alpha, n // 2)
    return prefix + fine, abs(fine - coarse)


def g4_quadrature(bc, alpha: float, n: int = 256):
    """(G_4, absolute error estimate) by quadrature; see log_g4_quadrature."""
    log_value, log_error = log_g4_quadrature(bc, alpha, n)
    value = math.exp(log_value)
    return value, value * math.expm1(log_error) if math.isfinite(value) else 0.0
