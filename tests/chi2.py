"""Pearson chi-square goodness-of-fit test for samplers, after Mitsuba 3's chi2 tests.

The draws are mapped by the caller into a chart: a box in some coordinates (cos θ, φ),
(t, ρ²/ρ_max², φ), ... with cell edges per coordinate (any monotone edges, so cells can
follow a density's scale or a kink). The density the sampler claims, written in the
chart's coordinates (Jacobian included), is integrated over every cell by tensor
Gauss–Legendre quadrature; the histogram of the draws is compared with those expected
counts. Cells expecting fewer than 5 draws are pooled (smallest first) until the pool
expects 5, so the statistic's chi-square law holds. Draws outside the box (or not
finite) go to one overflow cell that expects the rest of the unit mass, so a density
that does not integrate to one over the box, or draws where it claims nothing, fail too.

Seeds are fixed, so a test never flakes; it fails when p < threshold (1e-3 by default).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy.stats import chi2 as chi2_law

MIN_EXPECTED = 5.0
THRESHOLD = 1e-3


@dataclass
class Chi2Result:
    statistic: float
    dof: int
    p_value: float
    draws: int
    box_mass: float       # the claimed density integrated over the chart's box
    outside: int          # draws outside the box
    empty_cell_draws: int  # draws in cells where the density claims exactly nothing

    def __str__(self):
        return (f"chi2 = {self.statistic:.1f} on {self.dof} dof, p = {self.p_value:.3g}; "
                f"{self.draws} draws, {self.outside} outside the box; the density integrates "
                f"to {self.box_mass:.6f} over it; {self.empty_cell_draws} draws where it is 0")


def cell_masses(pdf: Callable[[np.ndarray], np.ndarray], edges: Sequence[np.ndarray],
                nodes: int = 4) -> np.ndarray:
    """∫ pdf over every cell of the grid `edges` (one edge array per coordinate):
    shape (cells along coordinate 0, cells along 1, ...). pdf takes points (P, dims)."""
    x, w = np.polynomial.legendre.leggauss(nodes)
    points, weights = [], []
    for e in edges:
        e = np.asarray(e, dtype=np.float64)
        mid, half = 0.5 * (e[1:] + e[:-1]), 0.5 * (e[1:] - e[:-1])
        points.append(mid[:, None] + half[:, None] * x[None, :])     # (cells, nodes)
        weights.append(half[:, None] * w[None, :])
    grid = np.meshgrid(*[p.ravel() for p in points], indexing="ij")
    values = np.asarray(pdf(np.stack([g.ravel() for g in grid], axis=1)), dtype=np.float64)
    values = values.reshape(grid[0].shape)
    shape = [size for wk in weights for size in wk.shape]      # (cells, nodes) per coordinate
    operands = [values.reshape(shape), list(range(2 * len(weights)))]
    for k, wk in enumerate(weights):
        operands += [wk, [2 * k, 2 * k + 1]]
    return np.einsum(*operands, list(range(0, 2 * len(weights), 2)))


def histogram(draws: np.ndarray, edges: Sequence[np.ndarray]) -> tuple[np.ndarray, int]:
    """Counts per cell and the number of draws outside the box (or not finite)."""
    draws = np.asarray(draws, dtype=np.float64).reshape(len(draws), -1)
    inside = np.all(np.isfinite(draws), axis=1)
    for k, e in enumerate(edges):
        inside &= (draws[:, k] >= e[0]) & (draws[:, k] <= e[-1])
    counts, _ = np.histogramdd(draws[inside], bins=[np.asarray(e, float) for e in edges])
    return counts, int(np.count_nonzero(~inside))


def chi2_test(draws, edges, pdf, nodes: int = 4, min_expected: float = MIN_EXPECTED) -> Chi2Result:
    """Pearson's test of `draws` (n, dims) in chart coordinates against `pdf` there."""
    edges = [np.asarray(e, dtype=np.float64) for e in edges]
    draws = np.asarray(draws, dtype=np.float64).reshape(len(draws), len(edges))
    n = draws.shape[0]
    observed, outside = histogram(draws, edges)
    masses = cell_masses(pdf, edges, nodes)
    box_mass = float(masses.sum())
    observed = np.append(observed.ravel(), outside)
    expected = n * np.append(masses.ravel(), max(1.0 - box_mass, 0.0))
    empty = expected <= 0.0
    empty_cell_draws = int(observed[empty].sum())
    observed, expected = observed[~empty], expected[~empty]

    # Pool the cells expecting least until each pool expects min_expected.
    order = np.argsort(expected, kind="stable")
    observed, expected = observed[order], expected[order]
    terms_obs, terms_exp = [], []
    pool_obs = pool_exp = 0.0
    for k in range(expected.size):
        if expected[k] >= min_expected and pool_exp == 0.0:
            terms_obs.append(observed[k:])
            terms_exp.append(expected[k:])
            break
        pool_obs += observed[k]
        pool_exp += expected[k]
        if pool_exp >= min_expected:
            terms_obs.append(np.array([pool_obs]))
            terms_exp.append(np.array([pool_exp]))
            pool_obs = pool_exp = 0.0
    if pool_exp > 0.0:       # a remainder expecting < min_expected: into the smallest pool
        if terms_exp:
            terms_obs[0] = terms_obs[0].copy()
            terms_exp[0] = terms_exp[0].copy()
            terms_obs[0][0] += pool_obs
            terms_exp[0][0] += pool_exp
        else:
            terms_obs.append(np.array([pool_obs]))
            terms_exp.append(np.array([pool_exp]))
    obs, exp = np.concatenate(terms_obs), np.concatenate(terms_exp)
    statistic = float(np.sum((obs - exp) ** 2 / exp))
    dof = max(obs.size - 1, 1)
    p_value = float(chi2_law.sf(statistic, dof))
    if empty_cell_draws:
        p_value = 0.0
    return Chi2Result(statistic, dof, p_value, n, box_mass, outside, empty_cell_draws)


def assert_chi2(draws, edges, pdf, threshold: float = THRESHOLD, **options) -> Chi2Result:
    """Fails when the draws reject the density at level `threshold`."""
    result = chi2_test(draws, edges, pdf, **options)
    assert result.p_value >= threshold, f"the draws do not follow the claimed density: {result}"
    return result


def assert_rejects(draws, edges, wrong_pdf, threshold: float = THRESHOLD, **options) -> Chi2Result:
    """The sanity check: the same draws must reject a deliberately wrong density."""
    result = chi2_test(draws, edges, wrong_pdf, **options)
    assert result.p_value < threshold, f"a wrong density was not rejected: {result}"
    return result


def tilted(pdf, coordinate: int, period: float = 2.0 * np.pi, amount: float = 0.1):
    """pdf × (1 + amount cos(2π x_k / period)): as normalised as pdf whenever x_k is an
    angle-like coordinate over whole periods, and wrong by `amount` in shape."""
    def wrong(x):
        return pdf(x) * (1.0 + amount * np.cos(2.0 * np.pi * x[:, coordinate] / period))
    return wrong
