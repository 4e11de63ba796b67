"""The random-flight identity (SPEC §2): with W ≡ 1 the measure estimator converges to
Δs^{-3} (4π)^N p_N(|q|), p_N the Rayleigh–Treloar density, evaluated exactly (mpmath).
This is the strongest test of the generator: any error in a mass factor, a proposal
density or a sampling formula shifts the estimate."""
import math

import numpy as np
import pytest

from conftest import make_config
from fpi_cl import solve
from fpi_cl.analytic.random_flight import log_normaliser
from fpi_cl.geometry import boundary_conditions

Z_MAX = 4.0              # standard errors
FLOAT_FLOOR = 1e-6       # relative: N = 2 has zero variance, float factors are ~1e-7 exact
FREE_STEPS = [2, 3, 4, 5, 7, 8, 16, 64]
RATIOS = [0.05, 0.5, 0.95]
AXIS = np.array([1.0, 2.0, 2.0]) / 3.0   # off the coordinate axes, so frames are exercised


def flight_config(n_free, ratio, midpoint, paths, precision="float", seed=11):
    """Δs = 1 and ω_S = ω_R = AXIS, so q = ratio * N * AXIS."""
    reach = ratio * n_free + 2.0
    return make_config(weight="unit", segments=n_free + 2, arclength=float(n_free + 2),
                       paths=paths, seed=seed, midpoint=midpoint, precision=precision,
                       source=dict(position=[0, 0, 0], direction=AXIS.tolist()),
                       receiver=dict(position=(reach * AXIS).tolist(), direction=AXIS.tolist()))


def z_score(result, bc):
    truth = math.exp(log_normaliser(bc))
    value = 10.0 ** result.log10
    se = math.hypot(result.rel_stderr * value, FLOAT_FLOOR * truth)
    return (value - truth) / se


CASES = [(n, r, "bridge") for n in FREE_STEPS for r in RATIOS] + \
        [(n, r, "uniform") for n in FREE_STEPS if n <= 8 for r in RATIOS]


@pytest.mark.parametrize("n_free,ratio,midpoint", CASES,
                         ids=[f"N{n}-{r}-{m}" for n, r, m in CASES])
def test_measure_estimator_equals_treloar(device, n_free, ratio, midpoint):
    paths = 1 << 18 if n_free >= 16 else 1 << 16
    cfg = flight_config(n_free, ratio, midpoint, paths)
    result = solve(cfg, device=device)[0]
    z = z_score(result, boundary_conditions(cfg)[0])
    assert abs(z) <= Z_MAX, f"z = {z:.2f}, value {result.value}"
    if n_free == 64 and midpoint == "bridge":
        assert result.ess / result.paths >= 0.005


@pytest.mark.parametrize("n_free", [5, 16])
def test_double_precision_agrees_too(device, n_free):
    cfg = flight_config(n_free, 0.5, "bridge", 1 << 16, precision="double")
    result = solve(cfg, device=device)[0]
    assert abs(z_score(result, boundary_conditions(cfg)[0])) <= Z_MAX
