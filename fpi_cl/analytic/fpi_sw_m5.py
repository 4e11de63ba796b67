"""FPI-SW at M = 5 by direct 3-D quadrature of the discrete integral (docs/method.md §5).

G_5 = Δs^{-3} ∫ dΩ(β_1) dΩ(β_2) dΩ(β_3) δ³(q - β_1 - β_2 - β_3) W, with W evaluated from
the five tangents ω_S, β_1, β_2, β_3, ω_R directly (four joints). The first free step
β_1 is integrated over the sphere in coordinates about q̂ with d = |q - β_1| as radial
variable (step_quadrature); the last two close on the circle of r = q - β_1, where the
delta function leaves (1/d) dψ:

    G_5 = Δs^{-3} ∫ dΩ(β_1) (1/d) ∫_0^{2π} W(β_1, ψ) dψ,   d = |q - β_1| < 2.

This peels the first step and integrates the circle numerically, while the recursion
(fpi_sw_recursion.py) peels the last step and uses the Bessel closed form: the two
agree only if both are right. Error estimate as there (rule coarsened twofold).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.special import logsumexp

from fpi_cl.analytic.step_quadrature import Rule, perpendicular_frame, sphere_nodes, step_nodes

DIRECT_RULE = Rule(48, 48)


def _dot(x, y):
    return np.einsum("...i,...i->...", x, y)


def _log_integral(q, omega_s, omega_r, alpha: float, rule: Rule) -> float:
    q_len = float(np.linalg.norm(q))
    if q_len == 0.0:
        beta1, log_w = sphere_nodes(rule)
    else:
        beta1, log_w, _ = step_nodes(q[None, :], rule, d_max=2.0)
        beta1, log_w = beta1[0], log_w[0]
    r = q[None, :] - beta1                                        # (K, 3)
    d = np.linalg.norm(r, axis=1)
    axis = r / d[:, None]
    e1, e2 = perpendicular_frame(axis)
    psi = 2.0 * np.pi * (np.arange(rule.angular) + 0.5) / rule.angular
    radius = np.sqrt(np.maximum(1.0 - d * d / 4.0, 0.0))
    u = (np.cos(psi)[None, :, None] * e1[:, None, :] + np.sin(psi)[None, :, None] * e2[:, None, :])
    beta2 = 0.5 * r[:, None, :] + radius[:, None, None] * u                 # (K, A, 3)
    beta3 = r[:, None, :] - beta2
    b1 = np.broadcast_to(beta1[:, None, :], beta2.shape)
    tangents = [np.broadcast_to(omega_s, beta2.shape), b1, beta2, beta3,
                np.broadcast_to(omega_r, beta2.shape)]
    log_w_path = -alpha * sum(1.0 - _dot(tangents[j + 1], tangents[j]) for j in range(4))
    terms = (log_w - np.log(d))[:, None] + math.log(2.0 * math.pi / rule.angular) + log_w_path
    return float(logsumexp(terms))


def log_g5_direct(bc, alpha: float, rule: Rule = DIRECT_RULE):
    """(log G_5, error estimate of that log) by direct 3-D quadrature."""
    if bc.segments != 5:
        raise ValueError(f"the M = 5 quadrature needs segments = 5, not {bc.segments}")
    q = np.asarray(bc.q, dtype=np.float64)
    if np.linalg.norm(q) >= 3.0:
        return -math.inf, 0.0
    omega_s = np.asarray(bc.source_direction, dtype=np.float64)
    omega_r = np.asarray(bc.receiver_direction, dtype=np.float64)
    fine = _log_integral(q, omega_s, omega_r, alpha, rule)
    coarse = _log_integral(q, omega_s, omega_r, alpha, rule.coarsened())
    return fine - 3.0 * math.log(bc.ds), abs(fine - coarse)
