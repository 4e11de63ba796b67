"""The random-flight identity (docs/method.md §2; the study is `fpi-cl random-flight`, fpi_cl/studies/random_flight.py): with W ≡ 1 the measure estimator converges to
Δs^{-3} (4π)^N p_N(|q|), p_N the Rayleigh–Treloar density, evaluated exactly (mpmath).
This is the strongest test of the generator: any error in a mass factor, a proposal
density or a sampling formula shifts the estimate."""
import pytest

from fpi_cl import solve
from fpi_cl.studies.random_flight import CASES, flight_config, flight_paths, z_score
from fpi_cl.model.geometry import boundary_conditions

pytestmark = pytest.mark.opencl

Z_MAX = 4.0              # standard errors


@pytest.mark.parametrize("n_free,ratio,midpoint", CASES,
                         ids=[f"N{n}-{r}-{m}" for n, r, m in CASES])
def test_measure_estimator_equals_treloar(device, n_free, ratio, midpoint):
    cfg = flight_config(n_free, ratio, midpoint, flight_paths(n_free))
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
