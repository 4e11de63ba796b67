"""Chi-square tests (tests/chi2.py) of the device's path generator (docs/method.md §2):
whole paths from the kernels (Probe.paths), their split point against the density the
split proposal claims, and the circle and cap steps after it against theirs, given the
split. M = 6 has the four-step split (two circles after it), M = 7 the Gaussian bridge
(a circle and a cap after it); a short span (|q| < 2) and a long one each. The factor the
kernel returns, log F, is checked to be the inverse of those densities."""
from __future__ import annotations

import numpy as np
import pytest

from tests.chi2 import assert_chi2, assert_rejects, tilted
from tests.helpers import first_bc, make_config
from tests.proposal_densities import (TWO_PI, FoldedEndChart, LensChart, angle_about,
                                      cap_one_minus_c0, four_step_bridge_density,
                                      gaussian_bridge_density, gaussian_bridge_edges,
                                      uniform_edges, unit)
from fpi_cl.solvers.generation import GenerationSolver
from fpi_cl.solvers.probes import Probe

pytestmark = pytest.mark.opencl

PATHS = 200_000
GEOMETRIES = {
    # |q| = 1.23 (M = 6), 1.20 (M = 7): the ends of the first split lie inside its lens
    "short": dict(source=dict(position=[0, 0, 0], direction=[0.96, 0.28, 0.0]),
                  receiver=dict(position=[1.0, 0.5, -0.3], direction=[0.0, 0.6, 0.8])),
    # |q| = 2.79 (M = 6), 3.33 (M = 7)
    "long": dict(source=dict(position=[0, 0, 0], direction=[0.96, 0.28, 0.0]),
                 receiver=dict(position=[6, 3, -2], direction=[0.0, 0.6, 0.8])),
}
CASES = [(m, g, p) for p in ("float", "double") for m in (6, 7) for g in GEOMETRIES]


@pytest.fixture(scope="module", params=CASES, ids=lambda c: f"M{c[0]}-{c[1]}-{c[2]}")
def device_paths(request, device):
    segments, geometry, precision = request.param
    if precision == "double" and not device.has_double:
        pytest.skip("device has no double precision")
    cfg = make_config(segments=segments, weight="unit", precision=precision, **GEOMETRIES[geometry])
    bc = first_bc(cfg)
    points, log_f, _, valid = Probe(GenerationSolver(cfg, device), bc).paths(0, PATHS, seed=17)
    return bc, points, log_f.astype(np.float64), valid


def split_density(bc):
    """(chart, edges, density) of the root split's proposal for this condition."""
    d, n2 = float(np.linalg.norm(bc.q)), bc.n_free - 2
    lens = LensChart(2, n2, d)
    if n2 == 2:
        density = four_step_bridge_density(lens)
        chart = FoldedEndChart(d) if d < 2.0 else lens
        return chart, chart.edges(), density
    return lens, gaussian_bridge_edges(lens, 2, n2), gaussian_bridge_density(lens, 2, n2)


def test_split_point_follows_the_claimed_density(device_paths):
    bc, points, log_f, valid = device_paths
    chart, edges, density = split_density(bc)
    axis = unit(bc.q)
    y = points[:, 2]
    draws = chart.of_points(y, axis)
    assert np.mean(valid == chart.contains(draws)) > 0.999
    assert_chi2(draws, edges, chart.pdf(density), nodes=6)


def test_log_factor_is_the_inverse_of_the_claimed_densities(device_paths):
    """log F = -log g(y) + the circles' log(2π/d) + the cap's log(Ω 2π/d)."""
    bc, points, log_f, valid = device_paths
    _, _, density = split_density(bc)
    q = np.asarray(bc.q, dtype=np.float64)
    axis = unit(q)
    y = points[valid, 2]
    t = y @ axis
    rho2 = np.sum((y - t[:, None] * axis) ** 2, axis=1)
    want = -np.log(density(t, rho2)) + np.log(TWO_PI / np.linalg.norm(y, axis=1))
    rest = q - y
    if bc.n_free == 4:
        want += np.log(TWO_PI / np.linalg.norm(rest, axis=1))
    else:
        d2 = np.linalg.norm(rest, axis=1)
        b1 = points[valid, 3] - points[valid, 2]
        want += (np.log(TWO_PI * cap_one_minus_c0(d2, 3.0 - d2))
                 + np.log(TWO_PI / np.linalg.norm(rest - b1, axis=1)))
    error = np.abs(log_f[valid] - want)
    # float: the points carry ~1e-6 of rounding; 1/|y|² near the ends amplifies it
    assert np.quantile(error, 0.999) <= 1e-3
    assert np.median(error) <= 1e-5


def test_steps_after_the_split_follow_their_densities(device_paths):
    """Given the split point, each circle's first step is uniform about its span and the
    cap's first step is uniform on the cap: in (1 - cos θ)/(1 - c0), which is uniform on
    [0, 1] for every span, and the azimuths."""
    bc, points, _, valid = device_paths
    p = points[valid]
    q = np.asarray(bc.q, dtype=np.float64)
    y = p[:, 2]
    first_circle = angle_about(p[:, 1] - p[:, 0], unit(y))
    rest = q - y
    if bc.n_free == 4:
        draws = np.stack([first_circle, angle_about(p[:, 3] - p[:, 2], unit(rest))], axis=1)
        edges = [uniform_edges(0.0, TWO_PI, 12)] * 2
        assert_chi2(draws, edges, lambda x: np.full(len(x), 1.0 / TWO_PI ** 2))
        return
    d2 = np.linalg.norm(rest, axis=1)
    b1, b2 = p[:, 3] - p[:, 2], p[:, 4] - p[:, 3]
    axis2 = unit(rest)
    cap_fraction = (1.0 - np.sum(b1 * axis2, axis=1)) / cap_one_minus_c0(d2, 3.0 - d2)
    draws = np.stack([np.clip(cap_fraction, 0.0, 1.0), angle_about(b1, axis2),
                      angle_about(b2, unit(rest - b1)), first_circle], axis=1)
    edges = [uniform_edges(0.0, 1.0, 5), uniform_edges(0.0, TWO_PI, 4), uniform_edges(0.0, TWO_PI, 4),
             uniform_edges(0.0, TWO_PI, 4)]
    assert_chi2(draws, edges, lambda x: np.full(len(x), 1.0 / TWO_PI ** 3))


def test_wrong_density_is_rejected(device_paths):
    """The same device draws reject the split density tilted by 10 % in its azimuth."""
    bc, points, _, _ = device_paths
    chart, edges, density = split_density(bc)
    assert_rejects(chart.of_points(points[:, 2], unit(bc.q)), edges,
                   tilted(chart.pdf(density), 2), nodes=6)
