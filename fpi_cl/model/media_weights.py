"""FPI-RT joint weights for media whose σ_b varies from joint to joint (docs/method.md §3, §6).

In a render each joint has its own λ = σ_b(x) Δs N_p (σ_b at the joint, Δs per path), so
the solver's per-λ Chebyshev fit (fpi_cl/weights.py) does not apply. The kernels split
log K = log(narrow + broad) as the solver does; narrow (k = 0) does not depend on λ, and

    broad(λ, t) = Σ_{k≥1} (λ^k / k!) g_k(t),  g_k(t) = (2π a_k)^{-3/2} e^{-t/(2 a_k)},

with t = x², a_k = ε² + kμ. Written as broad = (e^λ - 1) · E[g_k | k ≥ 1] with k Poisson(λ),
the table holds

    h(u, t) = log broad(λ, t) - log(e^λ - 1),   u = log(1 + λ),

a log-mean of a smooth function of k: analytic in λ at 0 (h → log g_1(t), so λ = 0 is
simply the first row), like -1.5 log λ for large λ, and smooth in both variables. u is
linear in λ for small λ and in log λ for large λ, where h is close to linear in each.
The kernel interpolates with a 4-point cubic (Lagrange) in u and linearly in t: ~100 × 257
nodes meet the 1e-5 docs/method.md §3 asks for. λ = 0 (σ_b = 0) gives broad = 0, K = narrow.

The table is sized by measurement: h is computed on a grid twice as fine in both
variables, the table is its even subgrid, and the interpolation error of log K (what
matters: narrow + broad, not h alone) is measured at every other node of the fine grid;
the axis with the larger error is refined until the largest error is below
TABLE_TOLERANCE.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.special import logsumexp

from fpi_cl.model.weights import (T_MAX, TABLE_TOLERANCE, log_term_coefficients, narrow_c0, phase_norm,
                                  series_window)

LAMBDA_CEILING = 1e4       # largest λ a table covers (a joint in σ_b Δs ~ 7000)
MAX_TABLE_NODES = 1 << 21  # 8 MiB of float32


def log_expm1(lam):
    """log(e^λ - 1), accurate for small and large λ; -inf at λ = 0."""
    lam = np.asarray(lam, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return lam + np.log(-np.expm1(-lam))


def log_broad_exact(lam: float, t, mu: float, eps: float) -> np.ndarray:
    """log Σ_{k≥1} λ^k/k! g_k(t) for one λ > 0 (terms in the Poisson window only)."""
    t = np.asarray(t, dtype=np.float64)
    coef, a = log_term_coefficients(series_window(lam, 1, trim_low=True), lam, mu, eps)
    return logsumexp(coef[None, :] - t.reshape(-1, 1) / (2.0 * a[None, :]), axis=1).reshape(t.shape)


def h_exact(lam: float, t, mu: float, eps: float) -> np.ndarray:
    return log_broad_exact(lam, t, mu, eps) - float(log_expm1(lam))


def h_limit(t, mu: float, eps: float) -> np.ndarray:
    """h as λ → 0: log g_1(t)."""
    a1 = eps * eps + mu
    return -1.5 * math.log(2.0 * math.pi * a1) - np.asarray(t, dtype=np.float64) / (2.0 * a1)


def _log_add(a, b):
    m = np.maximum(a, b)
    with np.errstate(invalid="ignore"):
        lo = np.minimum(a, b) - m
    return m + np.log1p(np.exp(np.where(np.isfinite(lo), lo, -np.inf)))


def cubic_weights(f):
    """4-point Lagrange weights for nodes -1, 0, 1, 2 at offset f from node 0."""
    f = np.asarray(f, dtype=np.float64)
    return ((-f * (f - 1.0) * (f - 2.0) / 6.0), ((f + 1.0) * (f - 1.0) * (f - 2.0) / 2.0),
            (-(f + 1.0) * f * (f - 2.0) / 2.0), ((f + 1.0) * f * (f - 1.0) / 6.0))


def interpolate_h(values: np.ndarray, pu, pt) -> np.ndarray:
    """The kernels' table lookup (double arithmetic) at fractional node positions pu (rows)
    and pt (columns), already clipped into the table: a 4-point cubic in u (stencil rows
    i-1 .. i+2, clamped so the end intervals extrapolate the end cubic), linear in t."""
    u_last, t_last = values.shape[0] - 1, values.shape[1] - 1
    i = np.clip(pu.astype(np.int64), 1, u_last - 2)
    j = np.minimum(pt.astype(np.int64), t_last - 1)
    f, g = pu - i, pt - j
    v = values.astype(np.float64)
    out = 0.0
    for k, w in zip(range(-1, 3), cubic_weights(f)):
        row = v[i + k, j] + g * (v[i + k, j + 1] - v[i + k, j])
        out = out + w * row
    return out


def size_by_measurement(measure, u_hi: float, t_max: float, tolerance: float):
    """The adaptive sizing both media tables use. `measure(u_step, t_step, n_u, n_t)`
    builds h on a grid twice as fine as the table's nodes and returns (table, err): the
    table (its even subgrid) and |Δ log K| on the fine grid. The axis whose between-node
    error is largest is halved until the largest error is below `tolerance`, an axis
    whose refinement stopped paying (h not smooth there, or float32 rounding) rests, or
    the table would pass MAX_TABLE_NODES. Returns (table, worst error)."""
    u_step, t_step = 0.25, t_max / 32
    stalled = {"u": False, "t": False}
    last = {"u": math.inf, "t": math.inf}
    while True:
        n_u = max(4, int(math.ceil(u_hi / u_step - 1e-9)) + 1)
        n_t = int(round(t_max / t_step)) + 1
        table, err = measure(u_step, t_step, n_u, n_t)
        e = {"u": float(np.max(err[1::2, ::2])),      # between u nodes
             "t": float(np.max(err[::2, 1::2]))}      # between t nodes
        worst = max(e["u"], e["t"], float(np.max(err[1::2, 1::2])))
        for axis in e:
            stalled[axis] = stalled[axis] or e[axis] > 0.5 * last[axis]
        live = {a: v for a, v in e.items() if not stalled[a] and v > tolerance}
        top = max(live.values(), default=0.0)
        refine = [a for a, v in live.items() if v >= 0.25 * top or worst > 2.0 * top]
        if worst <= tolerance or not refine or n_u * n_t * 2 > MAX_TABLE_NODES:
            return table, worst
        for axis in ("u", "t"):
            last[axis] = e[axis] if axis in refine else math.inf
        if "u" in refine:
            u_step *= 0.5
        if "t" in refine:
            t_step *= 0.5


@dataclass(frozen=True)
class MediaTableNodes:
    """A (u, t) table as the kernels read it: values at u = i / u_scale (i = 0..u_last) and
    t = j / t_scale (j = 0..t_last), row-major by u, float32."""
    values: np.ndarray          # (u_last + 1, t_last + 1) float32, u_last >= 3
    u_scale: float
    t_scale: float

    @property
    def u_last(self) -> int:
        return self.values.shape[0] - 1

    @property
    def t_last(self) -> int:
        return self.values.shape[1] - 1


@dataclass(frozen=True)
class MediaWeightTable(MediaTableNodes):
    """FPI-RT's h(u, t) (MediaTableNodes), the narrow part's constants beside it."""
    mu: float
    epsilon: float
    lambda_max: float           # the largest λ the table covers
    max_error: float            # measured max |Δ log K| (host mirror, double arithmetic)

    @property
    def c0(self) -> float:
        return narrow_c0(self.epsilon)

    @property
    def inv_2eps2(self) -> float:
        return 1.0 / (2.0 * self.epsilon ** 2)

    @property
    def phase_norm(self) -> float:
        return phase_norm(self.mu)

    def h(self, lam, t) -> np.ndarray:
        """Mirror of the kernel's lookup (double arithmetic): cubic in u, linear in t."""
        lam = np.asarray(lam, dtype=np.float64)
        t = np.asarray(t, dtype=np.float64)
        pu = np.clip(np.log1p(lam) * self.u_scale, 0.0, self.u_last)
        pt = np.clip(t * self.t_scale, 0.0, self.t_last)
        return interpolate_h(self.values, pu, pt)

    def log_joint(self, lam, t) -> np.ndarray:
        """log K(λ, t) as the kernel computes it (joint_log_weight_at in weights.clh)."""
        t = np.asarray(t, dtype=np.float64)
        broad = self.h(lam, t) + log_expm1(lam)
        return _log_add(self.c0 - t * self.inv_2eps2, broad)


def h_nodes(us: np.ndarray, t: np.ndarray, mu: float, eps: float) -> np.ndarray:
    rows = [h_limit(t, mu, eps) if u == 0.0 else h_exact(math.expm1(u), t, mu, eps) for u in us]
    return np.stack(rows)


def exact_log_joint(lam, t, mu: float, eps: float, h_values: np.ndarray) -> np.ndarray:
    return _log_add(narrow_c0(eps) - np.asarray(t) / (2.0 * eps * eps), h_values + log_expm1(lam))


@lru_cache(maxsize=16)
def _build(mu: float, eps: float, u_hi: float, tolerance: float) -> MediaWeightTable:
    def measure(u_step, t_step, n_u, n_t):
        fine_u = 0.5 * u_step * np.arange(2 * n_u - 1)
        fine_t = np.linspace(0.0, T_MAX, 2 * n_t - 1)
        fine = h_nodes(fine_u, fine_t, mu, eps)
        table = MediaWeightTable(fine[::2, ::2].astype(np.float32), 1.0 / u_step,
                                 (n_t - 1) / T_MAX, mu, eps, math.expm1((n_u - 1) * u_step), 0.0)
        lam = np.expm1(fine_u)[:, None]
        exact = exact_log_joint(lam, fine_t[None, :], mu, eps, fine)
        approx = table.log_joint(np.broadcast_to(lam, fine.shape), np.broadcast_to(fine_t, fine.shape))
        return table, np.abs(approx - exact)
    table, worst = size_by_measurement(measure, u_hi, T_MAX, tolerance)
    return MediaWeightTable(table.values, table.u_scale, table.t_scale, mu, eps,
                            table.lambda_max, worst)


def table_top(lambda_max: float) -> float:
    """The table's top in u = log(1 + λ): lambda_max's, rounded up to a whole unit (at least
    1), so that nearby scenes share a cached table."""
    return max(float(math.ceil(math.log1p(max(lambda_max, 0.0)) + 1e-9)), 1.0)


def build_media_weight_table(mu: float, eps: float, lambda_max: float,
                             tolerance: float = TABLE_TOLERANCE) -> MediaWeightTable:
    """The table for phase parameters (μ, ε) covering λ in [0, lambda_max] (the top is
    rounded up to a whole unit of u so that nearby scenes share a cached table)."""
    if not lambda_max <= LAMBDA_CEILING:
        raise ValueError(f"λ = σ_b Δs N_p up to {lambda_max:.3g} exceeds {LAMBDA_CEILING:g}")
    return _build(float(mu), float(eps), table_top(lambda_max), float(tolerance))


SERIES_MAX_TERMS = 4000    # the kernel's series fallback sums at most this many terms


@dataclass(frozen=True)
class MediaWeightFit:
    """What a render's kernels read for joints whose λ varies: the (u, t) table, or, where
    the table cannot follow h (phase functions too narrow), the series' per-k constants
    (log(1/k! (2π a_k)^{-3/2}), 1/(2 a_k)) for k = 1..series_terms."""
    table: MediaWeightTable
    series_terms: int            # 0: the table is used
    values: np.ndarray           # float32, as the kernel reads it
    shape: tuple                 # (u_scale, t_scale, u_last, t_last); zeros for the series
    lambda_max: float

    def summary(self) -> dict:
        series = bool(self.series_terms)
        return {"method": "series" if series else "table",
                "series_terms": self.series_terms or None,
                "table_nodes": None if series else list(self.table.values.shape),
                "table_error": None if series else self.table.max_error,
                "rejected_table_error": self.table.max_error if series else None,
                "lambda_max": self.lambda_max}


def build_media_weight_fit(mu: float, eps: float, lambda_max: float) -> MediaWeightFit:
    """The table where it meets TABLE_TOLERANCE, else the series (ValueError when the series
    would need more than SERIES_MAX_TERMS terms)."""
    table = build_media_weight_table(mu, eps, lambda_max)
    if table.max_error <= TABLE_TOLERANCE:
        return MediaWeightFit(table, 0, table.values.ravel(),
                              (table.u_scale, table.t_scale, table.u_last, table.t_last), lambda_max)
    k = series_window(lambda_max, 1)
    if k.size > SERIES_MAX_TERMS:
        raise ValueError(f"μ = {mu:g} is too narrow for the weight table and λ up to "
                         f"{lambda_max:.3g} too large for the series")
    coef, a = log_term_coefficients(k, None, mu, eps)
    values = np.stack([coef, 1.0 / (2.0 * a)], axis=1).astype(np.float32).ravel()
    return MediaWeightFit(table, int(k.size), values, (0.0, 0.0, 0, 0), lambda_max)
