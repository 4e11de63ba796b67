"""`weight: physical` for media whose σ_b varies from joint to joint (renders; docs/method.md §3.5).

Per joint, with λ = σ_b Δs at the joint (the mean number of scatterings; no N_p: HG is
normalised on the sphere),

    K(λ, t) = e^{−λ} [ vMF_{1/ε²}(t) + broad(λ, t) ],   broad(λ, t) = Σ_{k≥1} λ^k/k! p_HG(t; g^k),

t = |T' − T|² = 2 (1 − T'·T). As for FPI-RT's media table (media_weights.py) the kernels read

    h(u, w) = log broad(λ, t) − log(e^λ − 1),   u = log(1 + λ),

the log of E[p_HG(t; g^k) | k ≥ 1] for k Poisson(λ): analytic in λ at 0 (h → log p_HG(t; g)),
smooth in u. In t it is as peaked as HG at g near 1 (HG(g) falls off over t0 = (1 − g)²/g),
so the t axis is uniform in w = log(1 + t/t0) as the solves' one-λ table is
(physical.build_physical_table): one HG term is exactly linear in w, a mixture of them
smooth. Where t0 covers the range (g ≤ 0.2) the axis is t itself. The kernel
(joint_log_weight_at with FPI_MEDIA_PHYSICAL, weights.clh) interpolates with a 4-point
cubic in u and linearly in w, and evaluates

    log K = log_add(c0 − λ − t κ/2, h + log(1 − e^{−λ})),   c0 = log(κ / (2π (1 − e^{−2κ}))),

κ = 1/ε². The segments then carry e^{−σ_a Δs} only (σ_b is in the joints' e^{−λ}), as in a
solve: W = e^{−σ_a S} Π_j K_j.

The table is sized by measurement as media_weights._build sizes FPI-RT's: h on a grid
twice as fine in both variables, the table its even subgrid, the error of log K measured
at the other nodes against the exact series (physical.log_broad_physical), the axis with
the larger error refined until the largest is below TABLE_TOLERANCE.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from fpi_cl.model.media_weights import (MediaTableNodes, _log_add, interpolate_h, size_by_measurement,
                                      table_top)
from fpi_cl.model.physical import (POISSON_MEAN_CEILING, WARP_BELOW, hg_width, log_broad_physical, log_hg,
                                   narrow_constants)
from fpi_cl.model.weights import T_MAX, TABLE_TOLERANCE

# The largest λ = σ_b Δs a render's physical joints take: the solves' bound (beyond it the
# walk's lumping of a segment's scatterings at one joint is too coarse).
LAMBDA_CEILING = POISSON_MEAN_CEILING


def log_one_minus_exp(lam):
    """log(1 − e^{−λ}) as the kernel computes it, log(−expm1(−λ)); −inf at λ = 0."""
    lam = np.asarray(lam, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return np.log(-np.expm1(-lam))


def t_warp(g: float) -> float:
    """1/t0 of the t axis' warp w = log(1 + t/t0); 0 where the axis is t itself."""
    t0 = hg_width(g)
    return 1.0 / t0 if t0 < WARP_BELOW else 0.0


def h_exact(lam: float, t, g: float) -> np.ndarray:
    """h at one λ ≥ 0 (λ = 0: the limit, log p_HG(t; g))."""
    t = np.asarray(t, dtype=np.float64)
    if lam <= 0.0:
        return log_hg(t, g)
    return log_broad_physical(t, lam, g) - float(log_one_minus_exp(lam))


def exact_log_joint(lam, t, g: float, eps: float) -> np.ndarray:
    """log K(λ, t) exactly (double rounding) for one λ: physical.log_joint_physical."""
    from fpi_cl.model.physical import log_joint_physical
    return log_joint_physical(t, float(lam), g, eps)


@dataclass(frozen=True)
class PhysicalMediaTable(MediaTableNodes):
    """h(u, w) (MediaTableNodes, its second axis w = j / t_scale), w = log(1 + t·warp)
    (warp 0: w = t)."""
    warp: float
    g: float
    epsilon: float
    lambda_max: float           # the largest λ the table covers
    max_error: float            # measured max |Δ log K| (host mirror, double arithmetic)

    @property
    def c0(self) -> float:
        """log of the vMF(1/ε²) density at its mode (the e^{−λ} is the kernel's, per joint)."""
        return narrow_constants(0.0, self.epsilon)[0]

    @property
    def inv_2eps2(self) -> float:
        return narrow_constants(0.0, self.epsilon)[1]

    def w(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        return np.log1p(t * self.warp) if self.warp > 0.0 else t

    def h(self, lam, t) -> np.ndarray:
        """Mirror of the kernel's lookup (double arithmetic): cubic in u, linear in w."""
        lam = np.asarray(lam, dtype=np.float64)
        pu = np.clip(np.log1p(lam) * self.u_scale, 0.0, self.u_last)
        pt = np.clip(self.w(t) * self.t_scale, 0.0, self.t_last)
        return interpolate_h(self.values, pu, pt)

    def log_joint(self, lam, t) -> np.ndarray:
        """log K(λ, t) as the kernel computes it (joint_log_weight_at, FPI_MEDIA_PHYSICAL)."""
        lam = np.asarray(lam, dtype=np.float64)
        t = np.asarray(t, dtype=np.float64)
        narrow = self.c0 - lam - t * self.inv_2eps2
        return _log_add(narrow, self.h(lam, t) + log_one_minus_exp(lam))

    def summary(self) -> dict:
        return {"method": "table", "series_terms": None, "table_nodes": list(self.values.shape),
                "table_error": self.max_error, "rejected_table_error": None,
                "lambda_max": self.lambda_max, "g": self.g, "t_warp": self.warp}


@lru_cache(maxsize=16)
def _build(g: float, eps: float, u_hi: float, tolerance: float) -> PhysicalMediaTable:
    warp = t_warp(g)
    w_max = math.log1p(T_MAX * warp) if warp > 0.0 else T_MAX
    c0, inv = narrow_constants(0.0, eps)

    def measure(u_step, w_step, n_u, n_t):
        fine_u = 0.5 * u_step * np.arange(2 * n_u - 1)
        fine_w = np.linspace(0.0, w_max, 2 * n_t - 1)
        fine_t = np.minimum(np.expm1(fine_w) / warp, T_MAX) if warp > 0.0 else fine_w
        lam = np.expm1(fine_u)
        fine = np.stack([h_exact(float(x), fine_t, g) for x in lam])
        table = PhysicalMediaTable(fine[::2, ::2].astype(np.float32), 1.0 / u_step, (n_t - 1) / w_max,
                                   warp, g, eps, math.expm1((n_u - 1) * u_step), 0.0)
        lam_g = np.broadcast_to(lam[:, None], fine.shape)
        t_g = np.broadcast_to(fine_t[None, :], fine.shape)
        exact = _log_add(c0 - lam_g - t_g * inv, fine + log_one_minus_exp(lam_g))
        return table, np.abs(table.log_joint(lam_g, t_g) - exact)
    table, worst = size_by_measurement(measure, u_hi, w_max, tolerance)
    return PhysicalMediaTable(table.values, table.u_scale, table.t_scale, warp, g, eps,
                              table.lambda_max, worst)


def build_physical_media_table(g: float, eps: float, lambda_max: float,
                               tolerance: float = TABLE_TOLERANCE) -> PhysicalMediaTable:
    """The table for (g, ε > 0) covering λ in [0, lambda_max] (the top rounded up to a whole
    unit of u, so that nearby scenes share a cached table)."""
    if not eps > 0.0:
        raise ValueError("medium.epsilon: must be > 0 for a render with weight: physical")
    if not lambda_max <= LAMBDA_CEILING:
        raise ValueError(f"λ = σ_b Δs up to {lambda_max:.3g} exceeds {LAMBDA_CEILING:g}")
    return _build(float(g), float(eps), table_top(lambda_max), float(tolerance))


@dataclass(frozen=True)
class PhysicalMediaFit:
    """What a render's kernels read for physical joints: media_weights.MediaWeightFit's
    fields (the table only: there is no series fallback for HG terms)."""
    table: PhysicalMediaTable
    lambda_max: float
    series_terms: int = 0

    @property
    def values(self) -> np.ndarray:
        return self.table.values.ravel()

    @property
    def shape(self) -> tuple:
        t = self.table
        return (t.u_scale, t.t_scale, t.u_last, t.t_last)

    def summary(self) -> dict:
        return {**self.table.summary(), "lambda_max": self.lambda_max}


def build_physical_media_fit(g: float, eps: float, lambda_max: float) -> PhysicalMediaFit:
    return PhysicalMediaFit(build_physical_media_table(g, eps, lambda_max), lambda_max)
