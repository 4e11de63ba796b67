"""FPI-SW G_5 and G_6 by numerical integration of the recursion (dissertation eq. 5.8-5.9).

Conventions (this project's, docs/method.md §1-§3): M segments, N = M - 2 free unit steps
β_1..β_N summing to q, tangents T_0 = ω_S, T_1..T_N = β_i, T_{N+1} = ω_R, and the weight
W = exp(-α Σ_j (1 - T_{j+1}·T_j)) over the M - 1 joints. Write

    H_N(r, a, b) = ∫ ∏_{i=1..N} dΩ(β_i) δ³(r - Σ β_i) exp(-α Σ_{j=0..N} (1 - T_{j+1}·T_j))

with T_0 = a and T_{N+1} = b: then G_M = Δs^{-3} H_{M-2}(q, ω_S, ω_R). Peeling the last
free step β' = β_N (its joint with b weighs e^{-α(1 - b·β')}) gives the recursion

    H_N(r, a, b) = ∫ dΩ(β') e^{-α (1 - b·β')} H_{N-1}(r - β', a, β'),

which is eq. 5.8-5.9 with the dissertation's subscript counting segments M (its G_2 is
δ(q): no free step) and its prefactor e^{-α}. Eq. 5.4 prints e^{-σ_a} there instead:
a slip, since one joint's weight is e^{-α} e^{α b·β'} (eq. 5.5-5.8 all carry e^{-α}).
Δs^{-3} comes once, from the 3-D delta function in physical units; the recursion itself
is in units of Δs. The base is H_2, the corrected closed form of G_4 (fpi_sw.py) with
general end tangents:

    H_2(r, a, b) = (2π/|r|) exp(-4α + (α/2)(|r|² + r·(a + b)))
                   I_0(α sqrt(1 - |r|²/4) |(a - b)_⊥r|),   |r| < 2, else 0.

Each recursion step is a 2-D integral over β' done with step_quadrature (d = |r - β'|
as the radial variable cancels H_2's 1/|r - β'|; H_3 has a kink at |r| = 1, where the
outer d interval of H_4 is split). The error is estimated by repeating the integral
with the rule coarsened twofold in every direction: |fine - coarse| bounds the coarse
rule's error and is a pessimistic estimate of the fine one's.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.special import ive, logsumexp

from fpi_cl.analytic.step_quadrature import Rule, sphere_nodes, step_nodes

G5_RULE = Rule(48, 48)
G6_RULE = Rule(32, 32)
CHUNK_NODES = 1 << 21     # inner nodes evaluated at once (memory, not accuracy)


def _dot(x, y):
    return np.einsum("...i,...i->...", x, y)


def log_h2(r, a, b, alpha: float) -> np.ndarray:
    """log H_2(r, a, b) elementwise over (..., 3) arrays; -inf where |r| >= 2."""
    r, a, b = (np.asarray(v, dtype=np.float64) for v in (r, a, b))
    length2 = _dot(r, r)
    length = np.sqrt(length2)
    diff = a - b
    along = _dot(diff, r)
    with np.errstate(divide="ignore", invalid="ignore"):
        perp2 = np.maximum(_dot(diff, diff) - np.where(length2 > 0, along * along / length2, 0.0), 0.0)
        z = alpha * np.sqrt(np.maximum(1.0 - length2 / 4.0, 0.0) * perp2)
        out = (np.log(2.0 * np.pi / length) - 4.0 * alpha
               + 0.5 * alpha * (length2 + _dot(r, a + b)) + np.log(ive(0, z)) + z)
    return np.where(length < 2.0, out, -np.inf)


def log_h3(r, a, b, alpha: float, rule: Rule = G5_RULE) -> np.ndarray:
    """log H_3(r, a, b) for rows r (P, 3), b (P, 3) and one a (3,) by one recursion step
    over H_2; r = 0 uses the whole sphere (every β' leaves |r - β'| = 1)."""
    r = np.atleast_2d(np.asarray(r, dtype=np.float64))
    b = np.broadcast_to(np.asarray(b, dtype=np.float64), r.shape)
    a = np.asarray(a, dtype=np.float64)
    out = np.empty(r.shape[0])
    zero = np.linalg.norm(r, axis=1) == 0.0
    per_row = rule.radial * rule.angular
    step = max(1, CHUNK_NODES // per_row)
    rows = np.flatnonzero(~zero)
    for start in range(0, rows.size, step):
        idx = rows[start:start + step]
        beta, log_w, _ = step_nodes(r[idx], rule, d_max=2.0)
        rest = r[idx, None, :] - beta
        terms = (log_w - alpha * (1.0 - _dot(b[idx, None, :], beta))
                 + log_h2(rest, a, beta, alpha))
        out[idx] = logsumexp(terms, axis=1)
    if np.any(zero):
        beta, log_w = sphere_nodes(rule)
        for i in np.flatnonzero(zero):
            terms = log_w - alpha * (1.0 - beta @ b[i]) + log_h2(-beta, a, beta, alpha)
            out[i] = logsumexp(terms)
    return out


def log_h4(r, a, b, alpha: float, rule: Rule = G6_RULE) -> float:
    """log H_4(r, a, b) for one r (3,), |r| > 0: a recursion step over H_3, the outer d
    interval split at 1 where H_3 has its kink."""
    r = np.asarray(r, dtype=np.float64)
    if np.linalg.norm(r) == 0.0:
        beta, log_w = sphere_nodes(rule)
    else:
        beta, log_w, _ = step_nodes(r[None, :], rule, d_max=3.0, breaks=(1.0,))
        beta, log_w = beta[0], log_w[0]
    rest = r[None, :] - beta
    keep = np.isfinite(log_w)
    inner = np.full(beta.shape[0], -np.inf)
    inner[keep] = log_h3(rest[keep], a, beta[keep], alpha, rule)
    terms = log_w - alpha * (1.0 - beta @ np.asarray(b, dtype=np.float64)) + inner
    return float(logsumexp(terms))


def _ends(bc):
    return (np.asarray(bc.q, dtype=np.float64), np.asarray(bc.source_direction, dtype=np.float64),
            np.asarray(bc.receiver_direction, dtype=np.float64))


def _refine(evaluate, rule: Rule):
    fine, coarse = evaluate(rule), evaluate(rule.coarsened())
    if not math.isfinite(fine):
        return fine, 0.0
    return fine, abs(fine - coarse)


def log_g5_recursion(bc, alpha: float, rule: Rule = G5_RULE):
    """(log G_5, error estimate of that log) by eq. 5.8: one recursion step over H_2."""
    if bc.segments != 5:
        raise ValueError(f"G_5 needs segments = 5, not {bc.segments}")
    q, omega_s, omega_r = _ends(bc)
    if np.linalg.norm(q) >= 3.0:
        return -math.inf, 0.0
    value, err = _refine(lambda ru: float(log_h3(q[None, :], omega_s, omega_r[None, :], alpha, ru)[0]), rule)
    return value - 3.0 * math.log(bc.ds), err


def log_g6_recursion(bc, alpha: float, rule: Rule = G6_RULE):
    """(log G_6, error estimate of that log) by eq. 5.9: two recursion steps over H_2."""
    if bc.segments != 6:
        raise ValueError(f"G_6 needs segments = 6, not {bc.segments}")
    q, omega_s, omega_r = _ends(bc)
    if np.linalg.norm(q) >= 4.0:
        return -math.inf, 0.0
    value, err = _refine(lambda ru: log_h4(q, omega_s, omega_r, alpha, ru), rule)
    return value - 3.0 * math.log(bc.ds), err
