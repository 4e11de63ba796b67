"""fpi_cl.studies.tissue_guide, the numpy prototype for the tissue case: its gridded
tilted-HG sampler against the density it claims (chi-square), its look-ahead's moments
against a simulation of HG walks, and its estimate against the kernel's forward solver."""
from __future__ import annotations

import math

import numpy as np
import pytest

import fpi_cl
from fpi_cl.model.frame import frame_basis
from fpi_cl.model.physical import log_hg
from fpi_cl.reference.forward import hg_sample, hg_sample_cos
from fpi_cl.studies.tissue_guide import grid_directions, remaining_moments, tilted_hg_grid, walk
from tests.chi2 import assert_chi2, assert_rejects
from tests.solvers.test_forward import RECEIVER, physical


def hg_cdf(mu, g):
    """P(cos θ ≤ mu) under HG(g), in closed form (independent of hg_sample_cos)."""
    return (1 - g * g) / (2 * g) * ((1 + g * g - 2 * g * mu) ** -0.5 - 1 / (1 + g))


@pytest.mark.parametrize("gk", [0.9, 0.5])
def test_tilted_hg_grid_draws_the_density_it_claims(gk):
    nu, nphi, n = 8, 8, 200_000
    d = np.array([[0.0, 0.0, 1.0]])
    aim = np.array([math.sin(1.0), 0.0, math.cos(1.0)])         # 57° off the forward peak
    def log_psi(t):
        return 4.0 * np.einsum("pnk,k->pn", t, aim)
    rng = np.random.default_rng(5)
    t, log_ratio = tilted_hg_grid(rng, np.repeat(d, n, 0), np.full(n, gk), log_psi, nu, nphi)
    e1, e2 = frame_basis(d)
    draws = np.stack([t @ d[0], np.mod(np.arctan2(t @ e2[0], t @ e1[0]), 2 * np.pi)], axis=1)
    w = np.exp(log_psi(grid_directions(d, np.array([gk]), nu, nphi)))[0].reshape(nu, nphi)

    def claimed(points, tilt=True):
        mu, phi = points[:, 0], points[:, 1]
        iu = np.minimum((hg_cdf(mu, gk) * nu).astype(int), nu - 1)
        ip = np.minimum((phi / (2 * np.pi) * nphi).astype(int), nphi - 1)
        factor = nu * nphi * w[iu, ip] / w.sum() if tilt else 1.0
        return np.exp(log_hg(2 - 2 * mu, gk)) * factor
    # chart cells inside the grid's cells, where the claimed density is smooth
    mu_edges = hg_sample_cos(gk, np.linspace(0, 1, 2 * nu + 1))
    phi_edges = np.linspace(0, 2 * np.pi, 2 * nphi + 1)
    assert_chi2(draws, [mu_edges, phi_edges], claimed)
    assert_rejects(draws, [mu_edges, phi_edges], lambda p: claimed(p, tilt=False))
    # and the weight it reports is p_HG / q at the draw
    q = claimed(draws)
    assert np.allclose(log_ratio, np.log(np.exp(log_hg(2 - 2 * draws[:, 0], gk)) / q), atol=1e-9)


def test_the_remaining_displacement_has_the_moments_the_look_ahead_uses():
    """Runs of 4, 2, 6, 3 segments after run 0 (direction ẑ), scatterings g^1, g^2, g^1, g^1:
    the mean of what is left is m_0 ẑ and its covariance σ² I (isotropic, as HG's second
    moment being its first squared makes it)."""
    g = 0.8
    n = np.array([[5.0, 4.0, 2.0, 6.0, 3.0]])
    gam = np.array([[1.0, g, g * g, g, g]])
    m, second = remaining_moments(n, gam)
    sigma2 = (second[0, 0] - m[0, 0] ** 2) / 3
    rng = np.random.default_rng(9)
    p = 400_000
    t = np.tile([0.0, 0.0, 1.0], (p, 1))
    rest = np.zeros((p, 3))
    for c in range(1, 5):
        t = hg_sample(t, np.full(p, gam[0, c]), rng.random(p), rng.random(p))
        rest += n[0, c] * t
    se = np.sqrt(sigma2 / p)
    assert abs(rest[:, 2].mean() - m[0, 0]) < 5 * se, (rest[:, 2].mean(), m[0, 0])
    assert np.all(np.abs(rest[:, :2].mean(axis=0)) < 5 * se)
    cov = np.cov(rest.T)
    # the variance of a sample variance is ≲ 2σ⁴/p (Gaussian) — 4σ⁴/p for these tails
    tol = 5 * math.sqrt(4 / p) * sigma2
    assert np.allclose(np.diag(cov), sigma2, atol=tol), (np.diag(cov), sigma2)
    assert np.all(np.abs(cov[np.triu_indices(3, 1)]) < tol)


@pytest.mark.opencl
def test_the_prototype_estimates_what_the_kernel_does(device):
    """Two independent samplers of one discrete walk (numpy's generator against Philox) at
    g 0.5, μs 2, M = 20, where both converge."""
    cfg = physical("integrate", 0.0, paths=100_000, segments=20,
                   medium=dict(sigma_a=0.01, sigma_b=2.0, g=0.5, epsilon=0.0))
    got = fpi_cl.solve(cfg, device)[0]
    want, want_se = 10 ** got.log10, 10 ** got.log10 * got.rel_stderr
    w, _ = walk(20, cfg["arclength"], RECEIVER, cfg["medium"], 20_000, seed=3)
    value, se = w.mean(), w.std() / math.sqrt(w.size)
    z = (value - want) / math.hypot(se, want_se)
    assert abs(z) < 4, f"prototype {value:.4g} ± {se:.2g}, kernel {want:.4g} ± {want_se:.2g}, z = {z:.2f}"
