"""Quadrature over one free unit step β' whose remainder r - β' must stay within reach.

The FPI-SW references integrate over a unit vector β' (a free step) something that
depends on the rest of the span, r - β', and vanishes unless d = |r - β'| lies in some
[0, d_max). In coordinates about r̂ (polar angle from r̂, azimuth φ), d is a function of
the polar angle alone: cos θ = (|r|² + 1 - d²) / (2|r|), so

    dΩ(β') = (d / |r|) dd dφ,   d ∈ [| |r| - 1 |, min(|r| + 1, d_max)].

The Jacobian's factor d cancels the 1/d of a two-step circle (2π/d) exactly, and the
reach condition becomes the integration limit, so the integrands are smooth in (d, φ):
Gauss-Legendre in d (on pieces split at given break points, where the integrand has a
kink) and the periodic trapezoid rule in φ converge fast. Weights are returned as logs
(-inf for pieces of zero length), so integrands can be summed in log space.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np


@dataclass(frozen=True)
class Rule:
    """Nodes per piece of the d interval (Gauss-Legendre) and per circle (trapezoid)."""
    radial: int
    angular: int

    def refined(self) -> "Rule":
        return Rule(2 * self.radial, 2 * self.angular)

    def coarsened(self) -> "Rule":
        return Rule(max(2, self.radial // 2), max(2, self.angular // 2))


@lru_cache(maxsize=None)
def _gauss(n: int):
    x, w = np.polynomial.legendre.leggauss(n)
    return x, w


def perpendicular_frame(axis: np.ndarray):
    """Unit vectors e1, e2 completing each row of `axis` (unit, (..., 3)) to a frame."""
    axis = np.asarray(axis, dtype=np.float64)
    helper = np.zeros_like(axis)
    use_x = np.abs(axis[..., 0]) < 0.9
    helper[..., 0] = np.where(use_x, 1.0, 0.0)
    helper[..., 1] = np.where(use_x, 0.0, 1.0)
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    return e1, np.cross(axis, e1)


def step_nodes(r: np.ndarray, rule: Rule, d_max: float, breaks=()):
    """Nodes for ∫ dΩ(β') f(β') over the β' with |r - β'| < d_max, for each row of r
    ((P, 3), every |r| > 0). Returns beta (P, K, 3), log_weight (P, K) (including the
    Jacobian d/|r|) and d = |r - β'| (P, K), K = pieces * radial * angular."""
    r = np.atleast_2d(np.asarray(r, dtype=np.float64))
    length = np.linalg.norm(r, axis=1)
    if np.any(length <= 0.0):
        raise ValueError("step_nodes needs |r| > 0 (use sphere_nodes at r = 0)")
    axis = r / length[:, None]
    e1, e2 = perpendicular_frame(axis)
    lo = np.abs(length - 1.0)
    hi = np.minimum(length + 1.0, d_max)
    hi = np.maximum(hi, lo)
    edges = [lo] + [np.clip(b, lo, hi) for b in sorted(breaks)] + [hi]
    x, w = _gauss(rule.radial)
    d_pieces, wd_pieces = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        half = 0.5 * (b - a)
        d_pieces.append(0.5 * (a + b)[:, None] + half[:, None] * x[None, :])
        wd_pieces.append(half[:, None] * w[None, :])
    d = np.concatenate(d_pieces, axis=1)                      # (P, R)
    wd = np.concatenate(wd_pieces, axis=1)
    phi = 2.0 * np.pi * (np.arange(rule.angular) + 0.5) / rule.angular
    cos_t = (length[:, None] ** 2 + 1.0 - d * d) / (2.0 * length[:, None])
    cos_t = np.clip(cos_t, -1.0, 1.0)
    sin_t = np.sqrt(np.maximum(1.0 - cos_t * cos_t, 0.0))
    ring = (np.cos(phi)[None, None, :, None] * e1[:, None, None, :]
            + np.sin(phi)[None, None, :, None] * e2[:, None, None, :])   # (P, 1, A, 3)
    beta = cos_t[:, :, None, None] * axis[:, None, None, :] + sin_t[:, :, None, None] * ring
    with np.errstate(divide="ignore"):
        log_w = (np.log(wd) + np.log(d) - np.log(length)[:, None])[:, :, None] \
            + math.log(2.0 * math.pi / rule.angular)
    count = d.shape[1] * rule.angular
    log_w = np.broadcast_to(log_w, beta.shape[:3])
    return (beta.reshape(r.shape[0], count, 3), log_w.reshape(r.shape[0], count),
            np.broadcast_to(d[:, :, None], beta.shape[:3]).reshape(r.shape[0], count))


def sphere_nodes(rule: Rule):
    """Nodes for ∫ dΩ(β') f(β') over the whole sphere: Gauss-Legendre in cos θ, the
    trapezoid rule in φ. Returns beta (K, 3), log_weight (K,)."""
    x, w = _gauss(rule.radial)
    phi = 2.0 * np.pi * (np.arange(rule.angular) + 0.5) / rule.angular
    sin_t = np.sqrt(1.0 - x * x)
    beta = np.stack([sin_t[:, None] * np.cos(phi)[None, :], sin_t[:, None] * np.sin(phi)[None, :],
                     np.broadcast_to(x[:, None], (x.size, phi.size))], axis=-1).reshape(-1, 3)
    log_w = np.broadcast_to(np.log(w)[:, None] + math.log(2.0 * math.pi / rule.angular),
                            (x.size, phi.size)).reshape(-1)
    return beta, log_w
