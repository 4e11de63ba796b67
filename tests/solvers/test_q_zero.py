"""A receiver at the source, arriving along -ω_S (q = 0), with an even number of free
steps: the root span has length 0 and its even split meets two concentric equal balls,
whose lens formulas are 0/0. The random-flight identity must hold there as anywhere
(K_M = Δs^-3 (4π)^N p_N(0), finite for N >= 3), and every weight must give a value."""
from __future__ import annotations

import math

import mpmath
import pytest

from fpi_cl import solve
from fpi_cl.analytic.random_flight import log_normaliser, treloar_density
from tests.helpers import first_bc, make_config

AT_SOURCE = dict(source=dict(position=[0, 0, 0], direction=[1, 0, 0]),
                 receiver=dict(position=[0, 0, 0], direction=[-1, 0, 0]))


def q_zero_config(segments, **keys):
    return make_config(**{**AT_SOURCE, "segments": segments, "arclength": float(segments),
                          "paths": 100_000, "seed": 3, **keys})


def test_treloar_density_at_the_origin_is_its_limit():
    for n in range(3, 12):
        at_zero, near = treloar_density(n, 0), treloar_density(n, mpmath.mpf("1e-30"))
        assert at_zero > 0 and abs(at_zero / near - 1) < 1e-20, n
    assert treloar_density(3, 0) == pytest.approx(1 / (8 * math.pi), rel=1e-15)
    assert treloar_density(4, 0) == pytest.approx(1 / (8 * math.pi), rel=1e-15)
    assert mpmath.isinf(treloar_density(2, 0))


@pytest.mark.opencl
@pytest.mark.parametrize("segments", [6, 8])
@pytest.mark.parametrize("precision", ["float", "double"])
@pytest.mark.parametrize("midpoint", ["bridge", "uniform"])
def test_random_flight_identity_at_q_zero(device, segments, precision, midpoint):
    cfg = q_zero_config(segments, weight="unit", precision=precision, midpoint=midpoint)
    bc = first_bc(cfg)
    assert max(abs(c) for c in bc.q) == 0.0
    r = solve(cfg, device=device)[0]
    assert r.log10 is not None and r.valid_fraction > 0.9
    exact = log_normaliser(bc) / math.log(10)
    z = (10 ** (r.log10 - exact) - 1) / r.rel_stderr
    assert abs(z) < 4, f"{10 ** r.log10:.6g} vs K_M {10 ** exact:.6g} (z = {z:.2f})"


@pytest.mark.opencl
@pytest.mark.parametrize("keys", [dict(weight="fpi-rt"), dict(weight="fpi-sw"),
                                  dict(weight="fpi-rt", midpoint="dissertation", estimator="uniform"),
                                  dict(weight="fpi-rt", solver="angle-integration")])
def test_every_weight_has_a_value_at_q_zero(device, keys):
    r = solve(q_zero_config(6, **keys), device=device)[0]
    assert r.log10 is not None and math.isfinite(r.log10) and r.valid_fraction > 0.5, r
