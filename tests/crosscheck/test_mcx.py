"""MCX-CL on a tiny crosscheck case: its converted density against the continuous analog."""
from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest

from fpi_cl.crosscheck import mcx
from fpi_cl.crosscheck.compare import run_mcx_isolated
from fpi_cl.crosscheck.analog import Medium, Region, continuous_density
from fpi_cl.errors import UserError


def test_missing_pmcxcl_is_one_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "pmcxcl", None)        # import pmcxcl raises ImportError
    with pytest.raises(UserError, match=r"pmcxcl is not installed.*\[mcx\]"):
        mcx.load_pmcxcl()


def test_gate_average_attenuation():
    s, w, a = 20.0, 1.0, 0.05
    grid = np.linspace(s - w / 2, s + w / 2, 100001)
    assert mcx.gate_average_attenuation(a, s, w) == pytest.approx(np.exp(-a * grid).mean(), rel=1e-8)


VOXEL = 0.5


def need_pmcxcl():
    # Never imported into the test process: MCX-CL loaded beside PoCL breaks both (and the
    # suite's other tests use PoCL), so every run goes through run_mcx_isolated.
    if importlib.util.find_spec("pmcxcl") is None:
        pytest.skip("pmcxcl (the extra .[mcx]) is not installed")


@pytest.fixture(scope="module")
def small_case():
    need_pmcxcl()
    # a short, well-scattering case: a few seconds of MCX on a 2-core CPU
    medium = Medium(0.01, 5.0, 0.5)
    regions = [Region((1.5, 1.0, 0.0), 1.0, VOXEL), Region((2.0, 0.0, 0.0), 1.0, VOXEL)]
    result = run_mcx_isolated(medium, regions, 4.0, 5.0, gate_width=1.0, photons=60_000,
                              repeats=3, seed=5, voxel=VOXEL, half_width=6.0)
    # MCX books each step to the gate its step ends in, so its gate S holds the photons of
    # about S − h/2 (docs/physical.md): read the RTE there
    analog = continuous_density(medium, regions, result.path_lengths - 0.5 * VOXEL,
                                photons=60_000, seed=5, gate_width=1.0)
    return result, analog


def test_mcx_conserves_photons_per_gate(small_case):
    """Σ n dV = gate average of e^{−μa S}: the conversion flux / (c/n) is right (MCX's
    booking moves under 1 % between gates here)."""
    result, _ = small_case
    assert np.allclose(result.totals / result.expected_totals, 1.0, atol=0.01)


def test_mcx_books_photons_half_a_voxel_late(small_case):
    """E|x|² of MCX's gate matches the RTE's half a voxel earlier in path length."""
    result, _ = small_case
    assert np.all(np.abs(result.extra["delay"] - 0.5 * VOXEL) < 0.15)


def test_mcx_agrees_with_the_continuous_analog(small_case):
    result, analog = small_case
    rel = result.value / analog.value - 1.0
    err = np.hypot(result.stderr / result.value, analog.stderr / analog.value)
    assert np.all(np.abs(rel) < 4.0 * err), (rel, err)


def test_a_cube_too_small_is_refused():
    need_pmcxcl()
    with pytest.raises(UserError, match="half_width"):
        run_mcx_isolated(Medium(0.0, 1.0, 0.9), [Region((9, 0, 0), 0.0, 1.0)], 20.0, 20.0,
                    half_width=10.0)
