"""Chi-square tests (tests/chi2.py) of every proposal of the path generator, through its
numpy mirror (fpi_cl/reference/paths.py, lens.py; docs/method.md §2): each sampler's
draws against the density the code claims for them, the factor it returns being that
density's inverse. The circle and the cap are checked in their angles, the lens and the
split points in the lens chart (t, ρ²/ρ_max², φ), short four-step spans in the folded
chart about their start. The midpoint `dissertation` is left out: it is only run with
estimator `uniform`, which ignores its factor (it claims no density).

Uniforms come from a seeded numpy generator, in (0, 1] like the kernels' Philox draws."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tests.chi2 import assert_chi2, assert_rejects, tilted
from tests.proposal_densities import (ANGLE_EDGES, TWO_PI, FoldedEndChart, LensChart,
                                      angle_about, cap_one_minus_c0, four_step_bridge_density,
                                      gaussian_bridge_density, gaussian_bridge_edges,
                                      uniform_edges, uniform_lens_density, unit)
from fpi_cl.reference.lens import lens_make, lens_sample
from fpi_cl.reference.paths import cap_steps, circle_steps, split_point

DRAWS = 100_000
AXIS = unit([0.36, -0.48, 0.8])      # off the coordinate axes, so the frames are exercised


def uniforms(count: int, seed: int, draws: int = DRAWS):
    return 1.0 - np.random.default_rng(seed).random((count, draws))


def span(d: float, draws: int = DRAWS):
    return np.broadcast_to(d * AXIS, (draws, 3)).copy(), np.full(draws, d)


# --- circle ----------------------------------------------------------------------------

@pytest.mark.parametrize("d", [0.05, 1.0, 1.9, 1.999])
def test_circle_step_is_uniform_on_its_circle(d):
    r, dd = span(d)
    log_f, b1, b2 = circle_steps(r, dd, 2.0 - dd, uniforms(1, 11)[0], "double")
    np.testing.assert_allclose(np.linalg.norm(b1, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(b1 + b2, r, atol=1e-12)
    np.testing.assert_allclose(log_f, math.log(TWO_PI / d), rtol=1e-14)
    phi = angle_about(b1, AXIS)[:, None]
    assert_chi2(phi, [uniform_edges(0.0, TWO_PI, 36)], lambda x: np.full(len(x), 1.0 / TWO_PI))


# --- cap: the first step uniform on the reachable cap, then the circle ------------------

def cap_draws(d: float, seed: int):
    r, dd = span(d)
    u0, u1, u2 = uniforms(3, seed)
    log_f, b1, b2, b3 = cap_steps(r, dd, 3.0 - dd, u0, u1, u2, "double")
    one_c0 = float(cap_one_minus_c0(d, 3.0 - d))
    for b in (b1, b2, b3):
        np.testing.assert_allclose(np.linalg.norm(b, axis=1), 1.0, atol=1e-9)
    np.testing.assert_allclose(b1 + b2 + b3, r, atol=1e-9)
    # the factor is the measure of the cap times the circle's 2π/|r - b1|
    np.testing.assert_allclose(log_f, np.log(TWO_PI * one_c0 * TWO_PI / np.linalg.norm(r - b1, axis=1)),
                               rtol=1e-9)
    chart = np.stack([b1 @ AXIS, angle_about(b1, AXIS), angle_about(b2, unit(r - b1))], axis=1)
    edges = [uniform_edges(1.0 - one_c0, 1.0, 10), ANGLE_EDGES, ANGLE_EDGES]
    return chart, edges, lambda x: np.full(len(x), 1.0 / (one_c0 * TWO_PI ** 2))


@pytest.mark.parametrize("d", [0.6, 1.5, 2.5, 2.95])
def test_cap_steps_are_uniform_on_the_cap_and_circle(d):
    assert_chi2(*cap_draws(d, 12))


# --- lens: uniform points of B(0, r1) ∩ B(d axis, r2) -----------------------------------

LENSES = [(2, 2, 3.9), (2, 2, 1.0), (3, 5, 2.5), (2, 3, 0.7), (3, 2, 4.5), (4, 4, 0.2)]


def lens_draws(r1, r2, d, seed):
    draws = DRAWS
    dd = np.full(draws, float(d))
    lens = lens_make(float(r1), float(r2), dd, r1 + r2 - dd)
    in_a, s, b1, b2 = lens_sample(lens, float(r1), float(r2), *uniforms(3, seed))
    chart = LensChart(r1, r2, d)
    np.testing.assert_allclose(lens[2] + lens[3], chart.volume, rtol=1e-12)
    t = np.where(in_a, r1 - s, d - r2 + s)
    points = chart.coordinates(t, b1 * b1 + b2 * b2, np.mod(np.arctan2(b2, b1), TWO_PI))
    return points, chart


@pytest.mark.parametrize("r1, r2, d", LENSES)
def test_lens_points_are_uniform(r1, r2, d):
    points, chart = lens_draws(r1, r2, d, 13)
    assert_chi2(points, chart.edges(), chart.pdf(uniform_lens_density(chart)))


# --- split points: midpoint uniform and bridge ------------------------------------------

def split_draws(n1, n2, d, midpoint, seed):
    r, dd = span(d)
    log_f, (y, rest), ok, _, _ = split_point(r, dd, n1 + n2 - dd, n1, n2, *uniforms(4, seed),
                                             midpoint=midpoint)
    np.testing.assert_allclose(y + rest, r, atol=1e-9)
    return y, log_f, ok


def check_claimed_density(y, log_f, density):
    """The factor the code returns is 1/g at its draw: g written here is the code's claim."""
    t = y @ AXIS
    rho2 = np.sum((y - t[:, None] * AXIS) ** 2, axis=1)
    np.testing.assert_allclose(density(t, rho2), np.exp(-log_f), rtol=1e-8)


@pytest.mark.parametrize("n1, n2, d", [(2, 2, 3.0), (3, 4, 6.2), (4, 4, 1.5)])
def test_uniform_midpoint_is_uniform_on_the_lens(n1, n2, d):
    y, log_f, ok = split_draws(n1, n2, d, "uniform", 21)
    chart = LensChart(n1, n2, d)
    check_claimed_density(y, log_f, uniform_lens_density(chart))
    assert ok.all()
    assert_chi2(chart.of_points(y, AXIS), chart.edges(), chart.pdf(uniform_lens_density(chart)))


@pytest.mark.parametrize("d", [2.0, 3.0, 3.9])
def test_four_step_bridge_is_the_lens_on_long_spans(d):
    """From d = 2 on the four-step mixture is all lens (weight min(0.2 + 0.4 d, 1))."""
    y, log_f, ok = split_draws(2, 2, d, "bridge", 22)
    chart = LensChart(2, 2, d)
    density = four_step_bridge_density(chart)
    check_claimed_density(y, log_f, density)
    points = chart.of_points(y, AXIS)
    assert ok.all() and chart.contains(points).all()
    assert_chi2(points, chart.edges(), chart.pdf(density))


@pytest.mark.parametrize("d", [0.3, 1.0, 1.5, 1.9])
def test_four_step_bridge_on_short_spans(d):
    """Below d = 2 the lens has weight 0.2 + 0.4 d, the rest is radial about each end
    (∝ 1/|y|², 1/|r - y|²); the ends lie inside the lens, so the draws are charted in the
    folded chart about the start. Radial draws off the lens (invalid, weight 0) fall in
    the overflow cell."""
    y, log_f, ok = split_draws(2, 2, d, "bridge", 23)
    density = four_step_bridge_density(LensChart(2, 2, d))
    check_claimed_density(y, log_f, density)
    folded = FoldedEndChart(d)
    points = folded.of_points(y, AXIS)
    assert np.mean(ok == folded.contains(points)) > 0.9999
    assert_chi2(points, folded.edges(), folded.pdf(density), nodes=6)


GAUSSIAN_SPANS = [(2, 3, 4.2), (2, 3, 2.0), (3, 3, 1.0), (4, 4, 7.0), (8, 8, 12.0), (8, 9, 16.5)]


@pytest.mark.parametrize("n1, n2, d", GAUSSIAN_SPANS)
def test_gaussian_bridge_follows_its_mixture(n1, n2, d):
    """Spans of five steps or more: the tilted-flight Gaussian bridge with a 2 % uniform
    lens part; Gaussian draws off the lens fall in the overflow cell."""
    y, log_f, ok = split_draws(n1, n2, d, "bridge", 24)
    chart = LensChart(n1, n2, d)
    density = gaussian_bridge_density(chart, n1, n2)
    check_claimed_density(y, log_f, density)
    points = chart.of_points(y, AXIS)
    assert np.mean(ok == chart.contains(points)) > 0.9999
    assert_chi2(points, gaussian_bridge_edges(chart, n1, n2), chart.pdf(density), nodes=6)


# --- the helper itself: calibrated, and each test can fail --------------------------------

def test_helper_p_values_are_uniform_for_exact_draws():
    """Draws from the density itself give uniform p-values (pooling and degrees of freedom
    right), here for a 2-d density whose cells expect 1.6 to 23 draws, so many are pooled."""
    from scipy.stats import kstest
    from tests.chi2 import chi2_test
    edges = [np.linspace(0.0, 1.0, 9), np.geomspace(1e-3, 1.0, 7)]
    pdf = lambda x: 2.0 * x[:, 0] / (x[:, 1] * math.log(1e3))      # 2a on [0,1], 1/b on [1e-3, 1]
    rng = np.random.default_rng(31)
    p_values = []
    for _ in range(200):
        a = np.sqrt(rng.random(600))
        b = np.exp(math.log(1e-3) * (1.0 - rng.random(600)))
        p_values.append(chi2_test(np.stack([a, b], axis=1), edges, pdf).p_value)
    assert kstest(p_values, "uniform").pvalue > 1e-3


# --- each test can fail: the same draws reject wrong densities ---------------------------

def test_wrong_densities_are_rejected():
    cap_points, cap_edges, cap_pdf = cap_draws(2.5, 12)
    assert_rejects(cap_points, cap_edges, tilted(cap_pdf, 1))
    # a cap of the wrong size: 2 % too narrow
    assert_rejects(cap_points, [np.linspace(cap_edges[0][0] + 0.02 * (1 - cap_edges[0][0]), 1.0, 11),
                                *cap_edges[1:]], lambda x: cap_pdf(x) / 0.98)

    points, chart = lens_draws(3, 5, 2.5, 13)
    assert_rejects(points, chart.edges(), tilted(chart.pdf(uniform_lens_density(chart)), 2))

    y, _, _ = split_draws(2, 2, 1.0, "bridge", 23)
    folded = FoldedEndChart(1.0)
    chart = LensChart(2, 2, 1.0)
    lens_only = folded.pdf(uniform_lens_density(chart))        # the radial part forgotten
    assert_rejects(folded.of_points(y, AXIS), folded.edges(), lens_only, nodes=6)

    y, _, _ = split_draws(4, 4, 7.0, "bridge", 24)
    chart = LensChart(4, 4, 7.0)
    wider = gaussian_bridge_density(chart, 4, 4, scale=1.05)  # variances 5 % off
    assert_rejects(chart.of_points(y, AXIS), gaussian_bridge_edges(chart, 4, 4), chart.pdf(wider),
                   nodes=6)
