"""FPI-SW at M = 5 and 6 (docs/method.md §5, dissertation eq. 5.8-5.9): the recursion against the
direct 3-D quadrature, both against the random-flight normaliser at α = 0, and the
device's `measure` estimator against them, near-infeasible cells included."""
from __future__ import annotations

import math

import numpy as np
import pytest

import fpi_cl
from tests.helpers import make_config
from fpi_cl.analytic.fpi_sw import log_g4_closed_form
from fpi_cl.analytic.fpi_sw_m5 import log_g5_direct
from fpi_cl.analytic.fpi_sw_recursion import log_g5_recursion, log_g6_recursion, log_h2
from fpi_cl.analytic.fpi_sw_reference import fpi_sw_reference
from fpi_cl.analytic.random_flight import log_normaliser
from fpi_cl.model.geometry import boundary_conditions
from fpi_cl.model.weights import sw_alpha

VALIDATION_SWEEP = {"arclength": [11, 12, 13, 14, 15, 16, 17, 18, 19, 20],
                    "receiver_angle_deg": [0, 45, 90, 135, 180]}
Z_LIMIT = 4.0


def alpha_of(config, bc) -> float:
    return sw_alpha(config.medium.sigma_b, config.medium.mu, bc.ds)


def feasible_cells(segments, sweep=VALIDATION_SWEEP):
    config = make_config(weight="fpi-sw", segments=segments, sweep=sweep)
    return config, [bc for bc in boundary_conditions(config) if bc.feasible]


def test_vectorised_h2_is_the_g4_closed_form():
    # The recursion's base H_2(r, a, b) with a = ω_S, b = ω_R is G_4 Δs^3.
    config, cells = feasible_cells(4)
    cells = [bc for bc in cells if np.linalg.norm(bc.q) > 1e-9]
    for bc in cells:
        alpha = alpha_of(config, bc)
        h2 = float(log_h2(bc.q, bc.source_direction, bc.receiver_direction, alpha))
        assert h2 - 3 * math.log(bc.ds) == pytest.approx(log_g4_closed_form(bc, alpha), abs=1e-12)


def test_recursion_equals_direct_quadrature():
    """Two different quadratures of G_5: eq. 5.8 peels the last step and uses the Bessel
    closed form; the direct one peels the first and integrates the circle numerically."""
    config, cells = feasible_cells(5)
    assert len(cells) >= 30
    for bc in cells:
        alpha = alpha_of(config, bc)
        rec, rec_err = log_g5_recursion(bc, alpha)
        direct, direct_err = log_g5_direct(bc, alpha)
        assert rec_err < 1e-6 and direct_err < 1e-6
        assert abs(rec - direct) <= 1e-9, f"S={bc.arclength} angle={bc.receiver_angle_deg}"


@pytest.mark.parametrize("segments", [5, 6])
def test_unit_weight_gives_the_random_flight_normaliser(segments):
    # α = 0 makes W ≡ 1: every quadrature must then give K_M = Δs^-3 (4π)^N p_N(|q|),
    # known exactly (Treloar) — a check of the measure and of the integration limits.
    sweep = {"arclength": [11, 14, 17, 20], "receiver_angle_deg": [0, 90, 180]}
    config, cells = feasible_cells(segments, sweep)
    assert len(cells) >= 8
    for bc in cells:
        truth = log_normaliser(bc)
        if segments == 5:
            assert log_g5_recursion(bc, 0.0)[0] == pytest.approx(truth, abs=1e-10)
            assert log_g5_direct(bc, 0.0)[0] == pytest.approx(truth, abs=1e-10)
        else:
            assert log_g6_recursion(bc, 0.0)[0] == pytest.approx(truth, abs=1e-10)


def test_g6_refinement_error_is_small():
    sweep = {"arclength": [14, 20], "receiver_angle_deg": [0, 45, 135]}
    config, cells = feasible_cells(6, sweep)
    for bc in cells:
        value, err = log_g6_recursion(bc, alpha_of(config, bc))
        assert math.isfinite(value) and err < 1e-5


def test_reference_states_its_method_and_error():
    config, cells = feasible_cells(5, {"arclength": [15], "receiver_angle_deg": [45]})
    ref = fpi_sw_reference(cells[0], alpha_of(config, cells[0]))
    assert "5.8" in ref.method and 0.0 <= ref.log_error < 1e-6
    config, cells = feasible_cells(6, {"arclength": [15], "receiver_angle_deg": [45]})
    assert "5.9" in fpi_sw_reference(cells[0], alpha_of(config, cells[0])).method
    with pytest.raises(ValueError):
        fpi_sw_reference(boundary_conditions(make_config(segments=7, arclength=15.0))[0], 1.0)


# Cells for the device: the validation grid's near-edge cells (|q| = 2.919 at S = 16,
# 135°; 2.925 at S = 11, 45°; 2.941 at S = 17, 180°), S = 10.05 at 0° (|q| = 2.975:
# nearly infeasible, the cap of valid first steps is 1/200 of the sphere) and ordinary ones.
DEVICE_SWEEP = {"arclength": [10.05, 11, 14, 16, 17, 20], "receiver_angle_deg": [0, 45, 135, 180]}
DEVICE_PATHS = 1 << 17


@pytest.fixture(scope="module")
def m5_run(device):
    config = make_config(weight="fpi-sw", segments=5, estimator="measure", paths=DEVICE_PATHS,
                         seed=5005, sweep=DEVICE_SWEEP)
    return config, list(zip(boundary_conditions(config), fpi_cl.solve(config, device=device)))


@pytest.mark.opencl
def test_measure_estimator_matches_quadrature_m5(m5_run):
    config, runs = m5_run
    compared, near_edge, worst = 0, 0, 0.0
    for bc, result in runs:
        assert result.feasible == bc.feasible
        if not bc.feasible:
            continue
        truth = math.exp(fpi_sw_reference(bc, alpha_of(config, bc)).log_value)
        estimate = 10.0 ** result.log10
        se = result.rel_stderr * estimate
        z = (estimate - truth) / se
        worst = max(worst, abs(z))
        # Cells share the draws of each path index, so their errors are correlated: the
        # run is close to one draw of z; |z| > 4 has probability ~1e-4 (fixed seed).
        assert abs(z) <= Z_LIMIT, (f"S={bc.arclength} angle={bc.receiver_angle_deg} "
                                   f"|q|={np.linalg.norm(bc.q):.4f}: {estimate:.6e} vs {truth:.6e}, z={z:.2f}")
        compared += 1
        near_edge += float(np.linalg.norm(bc.q)) > 2.9
    assert compared >= 6 and near_edge >= 3
    print(f"worst |z| = {worst:.2f} over {compared} cells")
