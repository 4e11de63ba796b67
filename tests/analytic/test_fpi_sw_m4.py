"""FPI-SW at M = 4 (docs/method.md §5, dissertation eq. 5.7 / appendix D): the corrected closed
form against direct quadrature of the discrete integral, the printed eq. 5.7 shown wrong,
and the device's `measure` estimator against the quadrature."""
from __future__ import annotations

import math

import numpy as np
import pytest

import fpi_cl
from tests.helpers import make_config
from fpi_cl.analytic.fpi_sw import (log_g4_closed_form, log_g4_dissertation_literal,
                                    log_g4_quadrature)
from fpi_cl.analytic.random_flight import log_normaliser
from fpi_cl.model.geometry import boundary_conditions
from fpi_cl.model.weights import sw_alpha

VALIDATION_SWEEP = {"arclength": [11, 12, 13, 14, 15, 16, 17, 18, 19, 20],
                    "receiver_angle_deg": [0, 45, 90, 135, 180]}


def alpha_of(config, bc) -> float:
    return sw_alpha(config.medium.sigma_b, config.medium.mu, bc.ds)


def q_length(bc) -> float:
    return float(np.linalg.norm(bc.q))


def regular_cells(sweep):
    """(config, bc) for the feasible cells with q != 0 (at q = 0, S = 20 and angle 0
    here, the circle degenerates and G_4 = Δs^-3 (2π/q) ... is infinite)."""
    config = make_config(weight="fpi-sw", segments=4, sweep=sweep)
    return config, [bc for bc in boundary_conditions(config) if bc.feasible and q_length(bc) > 1e-9]


def perpendicular_part(bc) -> float:
    d = np.asarray(bc.source_direction) - np.asarray(bc.receiver_direction)
    q = bc.q
    return float(np.linalg.norm(d - (d @ q) / (q @ q) * q))


def test_closed_form_equals_quadrature():
    config, cells = regular_cells(VALIDATION_SWEEP)
    assert len(cells) >= 10
    for bc in cells:
        alpha = alpha_of(config, bc)
        log_quad, log_err = log_g4_quadrature(bc, alpha)
        assert log_err < 1e-12, "quadrature not converged"
        rel = math.expm1(log_g4_closed_form(bc, alpha) - log_quad)
        assert abs(rel) <= 1e-10, f"S={bc.arclength} angle={bc.receiver_angle_deg}: {rel:.2e}"


def test_quadrature_measure_is_the_random_flight_mass():
    # With α = 0 (W ≡ 1) the quadrature's Δs^-3 (1/q) ∫ dψ must be Δs^-3 F_2(|q|) from
    # the Rayleigh–Treloar density: an independent check of the measure's normalisation.
    config, cells = regular_cells(VALIDATION_SWEEP)
    for bc in cells:
        assert abs(log_g4_quadrature(bc, 0.0)[0] - log_normaliser(bc)) <= 1e-12


def test_printed_eq_5_7_is_wrong_off_the_perpendicular():
    config, cells = regular_cells(VALIDATION_SWEEP)
    checked = 0
    for bc in cells:
        alpha = alpha_of(config, bc)
        log_quad, _ = log_g4_quadrature(bc, alpha)
        diff = abs(log_g4_dissertation_literal(bc, alpha) - log_quad)
        d = np.asarray(bc.source_direction) - np.asarray(bc.receiver_direction)
        along_q = abs(d @ bc.q) / q_length(bc)
        if along_q < 1e-12:
            # ω_S - ω_R ⊥ q (here ω_S = ω_R): the projection changes nothing.
            assert diff <= 1e-12
        elif along_q > 0.3:
            # A sizeable part of ω_S - ω_R along q: the printed form is off by > 10 %.
            assert diff > 0.1, f"S={bc.arclength} angle={bc.receiver_angle_deg}"
            checked += 1
    assert checked >= 5
    # The plainest case: S = 20, angle 90, where ω_S - ω_R is parallel to q, so the true
    # Bessel argument is 0 but the printed one is α sqrt(1 - q²/4) sqrt(2) = 2: I_0(2) ≈ 2.28.
    bc = next(b for b in cells if b.arclength == 20 and b.receiver_angle_deg == 90)
    assert perpendicular_part(bc) < 1e-12
    alpha = alpha_of(config, bc)
    ratio = math.exp(log_g4_dissertation_literal(bc, alpha) - log_g4_quadrature(bc, alpha)[0])
    assert ratio == pytest.approx(2.2795853, rel=1e-6)


# Cells for the device: 15 feasible ones with q != 0, among them S = 14.7 at 90°
# (|q| = 1.990, nearly infeasible: the circle of solutions has radius 0.098) and the
# validation grid's own near-edge cells S = 15 at 90° and S = 19 at 135° (|q| ~ 1.94).
DEVICE_SWEEP = {"arclength": [12, 14.7, 15, 19, 20], "receiver_angle_deg": [0, 45, 90, 135]}
DEVICE_PATHS = 1 << 15
Z_LIMIT = 4.0
# Where W is (nearly) constant on the circle (ω_S - ω_R ∥ q or = 0) the standard error
# collapses to rounding noise, and what remains is the deterministic rounding of the
# float path geometry and weight (measured ~8e-7 in float): compare such cells to this
# relative floor instead. It is far below every sampled cell's standard error.
PRECISION_FLOOR = {"float": 5e-6, "double": 1e-12}


@pytest.fixture(scope="module", params=["float", "double"])
def device_run(request, device):
    precision = request.param
    if precision == "double" and not device.has_double:
        pytest.skip("device has no double precision")
    config = make_config(weight="fpi-sw", segments=4, estimator="measure", paths=DEVICE_PATHS,
                         seed=20231, precision=precision, sweep=DEVICE_SWEEP)
    results = fpi_cl.solve(config, device=device)
    return precision, config, list(zip(boundary_conditions(config), results))


@pytest.mark.opencl
def test_measure_estimator_matches_quadrature(device_run):
    precision, config, runs = device_run
    near_edge, compared, worst = 0, 0, 0.0
    for bc, result in runs:
        assert result.feasible == bc.feasible
        if not bc.feasible or q_length(bc) < 1e-9:
            continue
        log_quad, _ = log_g4_quadrature(bc, alpha_of(config, bc))
        truth = math.exp(log_quad)
        estimate = 10.0 ** result.log10      # log10 is float64; `value` is rounded to 5 digits
        # 4σ threshold. Every cell reuses the same draws per path index, so the cells'
        # errors are strongly correlated: a run is close to one draw of z, and |z| > 4
        # by chance has probability ~1e-4 (fixed seed: the outcome is reproducible).
        tolerance = Z_LIMIT * result.rel_stderr * estimate + PRECISION_FLOOR[precision] * truth
        standard_error = result.rel_stderr * estimate
        z = (estimate - truth) / standard_error if standard_error > 0 else math.inf
        if standard_error > PRECISION_FLOOR[precision] * truth:
            worst = max(worst, abs(z))
        assert abs(estimate - truth) <= tolerance, (
            f"{precision} S={bc.arclength} angle={bc.receiver_angle_deg} |q|={q_length(bc):.4f}: "
            f"device {estimate:.8e} vs quadrature {truth:.8e}, z = {z:.2f}")
        compared += 1
        near_edge += q_length(bc) > 1.98
    assert compared >= 6 and near_edge >= 1
    print(f"{precision}: worst |z| over sampled cells = {worst:.2f}")


@pytest.mark.opencl
def test_measure_estimator_rejects_printed_form(device_run):
    # The same comparison has the power to tell eq. 5.7 as printed from the truth: at
    # S = 20, 90° the printed form is 2.28 times too large, hundreds of σ away.
    precision, config, runs = device_run
    bc, result = next((b, r) for b, r in runs if b.arclength == 20 and b.receiver_angle_deg == 90)
    printed = math.exp(log_g4_dissertation_literal(bc, alpha_of(config, bc)))
    estimate = 10.0 ** result.log10
    assert abs(estimate - printed) > 100 * Z_LIMIT * result.rel_stderr * estimate
