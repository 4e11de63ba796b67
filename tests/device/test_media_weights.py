"""Joint weights for variable λ (docs/method.md §3, §6): the (u = log(1+λ), t) table and the
kernels' lookup against the exact series `fpi_cl.weights.log_joint_series`, to the
relative error of W_S docs/method.md §3 asks for (1e-5), and the series fallback for phase
functions too narrow for the table."""
from __future__ import annotations

import numpy as np
import pytest

from fpi_cl.model.media_weights import TABLE_TOLERANCE, build_media_weight_table
from fpi_cl.render.renderer import Renderer
from fpi_cl.config.scene import parse_render_config
from fpi_cl.model.weights import log_joint_series

LIMIT = 1e-5


def probe(lam_max, n=400, seed=0):
    """λ = 0, log-uniform λ over [1e-9, λ_max] and its top end; t uniform on [0, 4] and
    the end points."""
    rng = np.random.default_rng(seed)
    lam = np.concatenate([[0.0, 0.0, lam_max, lam_max],
                          np.exp(rng.uniform(np.log(1e-9), np.log(lam_max), n))])
    t = np.concatenate([[0.0, 4.0, 0.0, 4.0], rng.uniform(0.0, 4.0, n)])
    return lam, t


def exact(lam, t, mu, eps):
    return np.array([log_joint_series(np.sqrt(tt), float(l), mu, eps) for l, tt in zip(lam, t)])


@pytest.mark.parametrize("mu, eps, lam_max", [(1.0, 0.075, 150.0), (0.5, 0.15, 60.0),
                                              (2.0, 0.3, 10.0), (1.0, 0.075, 3000.0)])
def test_table_mirror_matches_the_series(mu, eps, lam_max):
    table = build_media_weight_table(mu, eps, lam_max)
    assert table.max_error <= TABLE_TOLERANCE
    assert table.lambda_max >= lam_max
    lam, t = probe(lam_max)
    err = np.abs(table.log_joint(lam, t) - exact(lam, t, mu, eps))
    assert err.max() <= LIMIT
    # λ = 0 is the narrow term alone
    np.testing.assert_allclose(table.log_joint(np.zeros(3), np.array([0.0, 1.0, 4.0])),
                               exact(np.zeros(3), np.array([0.0, 1.0, 4.0]), mu, eps), rtol=0, atol=1e-12)


def weight_renderer(device, precision, mu, eps, sigma_b):
    cfg = parse_render_config(dict(
        segments=10, precision=precision, receiver=dict(pixels=[1, 1]),
        medium=dict(mu=mu, epsilon=eps, sigma_b=0.1),
        objects=[dict(type="sphere", center=[0, 0, 5], radius=1.0, sigma_b=sigma_b)]))
    return Renderer(cfg, device)


@pytest.mark.parametrize("precision, mu, eps, sigma_b, method", [
    ("float", 1.0, 0.075, 10.0, "table"),
    ("double", 1.0, 0.075, 10.0, "table"),
    ("float", 0.5, 0.15, 3.0, "table"),
    ("float", 0.05, 0.075, 1.0, "series"),   # h(u, t) is not smooth enough for a table here
])
@pytest.mark.opencl
def test_device_weights_match_the_series(device, precision, mu, eps, sigma_b, method):
    if precision == "double" and not device.has_double:
        pytest.skip("no double precision on this device")
    r = weight_renderer(device, precision, mu, eps, sigma_b)
    assert r.weights["method"] == method
    lam, t = probe(r.lambda_max, n=2000, seed=1)
    # Compare at the inputs as the device holds them (rounding λ and t to float is an
    # error of the inputs), and where float resolves 1e-5 in log K (|log K| <= 64).
    lam, t = (np.asarray(a, r.real).astype(float) for a in (lam, t))
    want = exact(lam, t, mu, eps)
    got = r.joint_weights(lam, t)
    resolvable = np.abs(want) <= 64.0
    assert resolvable.mean() > 0.5
    err = np.abs(got - want)
    assert err[resolvable].max() <= LIMIT, f"max |Δ log K| {err[resolvable].max():.2e}"
    # beyond, the error is float's rounding of log K itself
    rounding = np.abs(want) * float(np.finfo(r.real).eps)
    assert np.all(err <= LIMIT + 4 * rounding)
    assert r.weights["max_error"] <= LIMIT
