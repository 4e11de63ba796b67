"""Chi-square tests (tests/chi2.py) of the render kernel's own samplers (docs/method.md §6,
kernels/proposals.clh, called from render.clh), from the device's draws (Renderer.samples): the arrival direction ω
against cos θ/π (irradiance) or 1/2π (average) on the receiving hemisphere, and
u = (S - S_min)/(S_max - S_min) against the arclength density p(u), uniform or the
defensive mixture of 10 % uniform and 90 % log-uniform on [1e-7, 1]. These are the
densities the contribution divides by (the π of irradiance, the log p(u) term)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tests.chi2 import assert_chi2, assert_rejects, tilted
from tests.proposal_densities import TWO_PI, angle_about, uniform_edges
from fpi_cl.config.scene import parse_render_config
from fpi_cl.render.renderer import Renderer

pytestmark = pytest.mark.opencl

SAMPLES = 200_000
MAX_FACTOR = 4.0
ARC_DEFENSIVE, ARC_U_MIN = 0.1, 1e-7
SAMPLERS = {
    # (integrate, arclength sampling, precision): double where u must be resolved near 1e-7
    "irradiance-log": ("irradiance", "log", "double"),
    "average-uniform": ("average", "uniform", "float"),
}


@pytest.fixture(scope="module", params=list(SAMPLERS))
def draws(request, device):
    integrate, sampling, precision = SAMPLERS[request.param]
    if precision == "double" and not device.has_double:
        pytest.skip("device has no double precision")
    cfg = parse_render_config(dict(
        segments=5, seed=9, precision=precision, sampler="generator",
        emitter=dict(position=[0.3, -0.2, 0.0], direction=[0.0, 0.6, 0.8]),
        receiver=dict(center=[6, 0, 8], normal=[0.6, 0, 0.8], pixels=[1, 1], integrate=integrate),
        arclength=dict(max_factor=MAX_FACTOR, sampling=sampling)))
    r = Renderer(cfg, device, unit_weight=True)
    d = r.samples(0, 0, SAMPLES)
    normal = np.asarray(r.plane.normal, dtype=np.float64)
    omega = d["omega"]
    directions = np.stack([omega @ normal, angle_about(omega, normal)], axis=1)
    u = (d["s"] - d["s_min"]) / ((MAX_FACTOR - 1.0) * d["s_min"])
    return integrate, sampling, directions, u[:, None]


def direction_pdf(integrate):
    if integrate == "irradiance":
        return lambda x: x[:, 0] / math.pi
    return lambda x: np.full(len(x), 1.0 / TWO_PI)


DIRECTION_EDGES = [uniform_edges(0.0, 1.0, 10), uniform_edges(0.0, TWO_PI, 12)]


def arclength_pdf(sampling, defensive=ARC_DEFENSIVE):
    if sampling == "uniform":
        return lambda x: np.ones(len(x))
    log_range = -math.log(ARC_U_MIN)

    def pdf(x):
        u = x[:, 0]
        return defensive + np.where(u >= ARC_U_MIN, (1.0 - defensive) / (log_range * u), 0.0)
    return pdf


def arclength_edges(sampling):
    if sampling == "uniform":
        return [uniform_edges(0.0, 1.0, 40)]
    return [np.concatenate([[0.0], np.geomspace(ARC_U_MIN, 1.0, 29)])]


def test_directions_follow_the_hemisphere_density(draws):
    integrate, _, directions, _ = draws
    assert np.all(directions[:, 0] > 0.0)
    assert_chi2(directions, DIRECTION_EDGES, direction_pdf(integrate))


def test_arclengths_follow_the_arclength_density(draws):
    _, sampling, _, u = draws
    assert_chi2(u, arclength_edges(sampling), arclength_pdf(sampling), nodes=8)


def test_wrong_densities_are_rejected(draws):
    integrate, sampling, directions, u = draws
    assert_rejects(directions, DIRECTION_EDGES, tilted(direction_pdf(integrate), 1))
    # the other hemisphere sampler's density
    other = "average" if integrate == "irradiance" else "irradiance"
    assert_rejects(directions, DIRECTION_EDGES, direction_pdf(other))
    if sampling == "log":       # the mixture with 12 % uniform instead of 10 %
        wrong = arclength_pdf("log", defensive=0.12)
    else:                       # a 5 % tilt along u, still normalised
        wrong = lambda x: 1.0 + 0.1 * (x[:, 0] - 0.5)
    assert_rejects(u, arclength_edges(sampling), wrong, nodes=8)
