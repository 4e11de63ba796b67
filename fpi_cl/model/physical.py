"""The physically normalised joint kernel, `weight: physical` (docs/method.md §3.5).

Per joint, over a segment of length Δs with scattering coefficient σ_b (μs) and
Henyey–Greenstein anisotropy g, the exact Poisson count of scatterings:

    K(T → T') = e^{−m} δ_ε(T', T) + Σ_{k≥1} Poisson(k; m) p_HG(T·T'; g^k),   m = σ_b Δs,

with δ_ε the von Mises–Fisher density of concentration κ = 1/ε² (ε = 0: the direction is
kept exactly) and p_HG(c; g) = (1 − g²) / (4π (1 + g² − 2 g c)^{3/2}) normalised on the
sphere. HG is closed under convolution on the sphere (its Legendre moments are g^l), so k
scatterings compose to one HG(g^k). K integrates to 1 over T', so the path weight
W = e^{−σ_a S} Π_j K_j makes G_M the density of the walk's end point (per volume) and final
direction (per steradian) at path length S for a unit pencil impulse.

In t = |T' − T|² = 2 (1 − T·T') the narrow part is exp(c0 − t κ/2) with
c0 = log(κ / (2π (1 − e^{−2κ}))) − m: the kernels' FPI-RT form with another c0, so the
one-λ kernels evaluate it unchanged (`joint_log_weight`). The broad part is sharply
peaked at t = 0 for g near 1 (HG(g) falls off over t ~ (1 − g)²/g), so its table is
uniform in v = log(1 + t/t0), t0 = (1 − g)²/g, in which one HG term is exactly linear.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import gammaln, logsumexp

from fpi_cl.model.weights import POISSON_WIDTH, T_MAX, TABLE_EMPTY, TABLE_TOLERANCE

LOG_4PI = math.log(4.0 * math.pi)
# The broad table is uniform in t (not warped) where HG's width t0 covers the range.
WARP_BELOW = T_MAX
# Scatterings per segment a solve takes: beyond, the segments are longer than the
# walk's lumping of scatterings at the joints can stand (and the Poisson search is long).
POISSON_MEAN_CEILING = 50.0
# Terms of the Poisson sum smaller than e^-40 of the largest possible are left out.
TERM_CUTOFF = 40.0


def poisson_mean(sigma_b: float, ds: float) -> float:
    """m = σ_b Δs: the expected number of scatterings a joint stands for."""
    return sigma_b * ds


def log_vmf_norm(kappa: float) -> float:
    """log of κ / (2π (1 − e^{−2κ})), the vMF density's value at its mode over e^κ."""
    if kappa < 1e-12:
        return -LOG_4PI
    return math.log(kappa) - math.log(2.0 * math.pi) - math.log(-math.expm1(-2.0 * kappa))


def narrow_constants(mean: float, eps: float):
    """(c0, κ/2) of the narrow term exp(c0 − t κ/2); None for ε = 0 (a delta: no density)."""
    if eps <= 0.0:
        return None
    kappa = 1.0 / (eps * eps)
    return log_vmf_norm(kappa) - mean, 0.5 * kappa


def hg_width(g: float) -> float:
    """t0 = (1 − g)²/g: HG(g) falls to a third of its peak at t ~ t0 (inf at g = 0)."""
    return math.inf if g <= 0.0 else (1.0 - g) ** 2 / g


def log_hg(t, g):
    """log p_HG at c = 1 − t/2: log(1 − g²) − log 4π − 1.5 log((1 − g)² + g t) (no cancellation)."""
    t = np.asarray(t, dtype=np.float64)
    g = np.asarray(g, dtype=np.float64)
    return np.log1p(-g * g) - LOG_4PI - 1.5 * np.log((1.0 - g) ** 2 + g * t)


def broad_terms(mean: float, g: float):
    """(k, log Poisson(k; m) + log(1 − g^{2k}) − log 4π, (1 − g^k)², g^k) for the k ≥ 1 worth
    summing: from 1 to m + 15 sqrt(m + 1) + 40, without those whose largest value
    (at t = 0) is below e^-40 of the largest term's."""
    if mean <= 0.0:
        return (np.zeros(0),) * 4
    k = np.arange(1, int(mean + POISSON_WIDTH * math.sqrt(mean + 1.0) + 40.0) + 1, dtype=np.float64)
    gk = g ** k
    coef = k * math.log(mean) - mean - gammaln(k + 1.0) + np.log1p(-gk * gk) - LOG_4PI
    a, b = (1.0 - gk) ** 2, gk
    peak = coef - 1.5 * np.log(a)             # each term at t = 0, its largest
    keep = peak >= peak.max() - TERM_CUTOFF
    return k[keep], coef[keep], a[keep], b[keep]


def log_broad_physical(t, mean: float, g: float) -> np.ndarray:
    """log Σ_{k≥1} Poisson(k; m) p_HG(t; g^k); −inf where m = 0."""
    t = np.asarray(t, dtype=np.float64)
    k, coef, a, b = broad_terms(mean, g)
    if k.size == 0:
        return np.full(t.shape, -np.inf)
    flat = t.ravel()
    out = logsumexp(coef[None, :] - 1.5 * np.log(a[None, :] + b[None, :] * flat[:, None]), axis=1)
    return out.reshape(t.shape)


def log_joint_physical(t, mean: float, g: float, eps: float) -> np.ndarray:
    """log K(t) of the module docstring, exact to double rounding (the reference every fit
    is measured against). With ε = 0 the delta is left out: this is K's density part."""
    t = np.asarray(t, dtype=np.float64)
    broad = log_broad_physical(t, mean, g)
    nc = narrow_constants(mean, eps)
    if nc is None:
        return broad
    narrow = nc[0] - t * nc[1]
    return np.logaddexp(narrow, broad)


@dataclass(frozen=True)
class PhysicalTable:
    """log broad on a grid uniform in v = log(1 + t w) (w = 1/t0; w = 0: uniform in t), as
    the kernels read it: index = v · v_scale, entries 0..last (float32)."""
    values: np.ndarray
    warp: float          # w = 1/t0, 0 for a table uniform in t
    v_scale: float
    last: int
    max_error: float

    def position(self, t):
        t = np.clip(np.asarray(t, dtype=np.float64), 0.0, T_MAX)
        v = np.log1p(t * self.warp) if self.warp > 0.0 else t
        return np.clip(v * self.v_scale, 0.0, self.last)

    def log_broad(self, t):
        pos = self.position(t)
        i = np.minimum(pos.astype(np.int64), self.last - 1)
        f = pos - i
        v = self.values.astype(np.float64)
        return v[i] + f * (v[i + 1] - v[i])


def build_physical_table(mean: float, g: float, eps: float, tolerance: float = TABLE_TOLERANCE,
                         max_size: int = 1 << 18) -> PhysicalTable:
    """The smallest power-of-two table (from 256 intervals) whose interpolated log K meets
    `tolerance` at every interval's midpoint and quarter point, or the largest tried."""
    t0 = hg_width(g)
    warp = 1.0 / t0 if t0 < WARP_BELOW else 0.0
    v_max = math.log1p(T_MAX * warp) if warp > 0.0 else T_MAX
    nc = narrow_constants(mean, eps)
    size = 256
    while True:
        v = np.linspace(0.0, v_max, size + 1)
        t = np.expm1(v) / warp if warp > 0.0 else v
        values = log_broad_physical(t, mean, g)
        values = np.where(np.isfinite(values), values, TABLE_EMPTY).astype(np.float32)
        table = PhysicalTable(values, warp, size / v_max, size, 0.0)
        probe_v = np.concatenate([np.arange(size) + 0.5, np.arange(size) + 0.25]) / table.v_scale
        probe = np.minimum(np.expm1(probe_v) / warp if warp > 0.0 else probe_v, T_MAX)
        fit = table.log_broad(probe)
        exact = log_broad_physical(probe, mean, g)
        if nc is not None:
            fit = np.logaddexp(nc[0] - probe * nc[1], fit)
            exact = np.logaddexp(nc[0] - probe * nc[1], exact)
        with np.errstate(invalid="ignore"):
            diff = np.where(np.isfinite(exact), np.abs(fit - exact), 0.0)
        err = float(np.max(diff)) if diff.size else 0.0
        table = PhysicalTable(values, warp, size / v_max, size, err)
        if err <= tolerance or size >= max_size:
            return table
        size *= 2
