"""The angle-integration solver (docs/method.md §5): device = numpy reference, the random-flight
identity under `measure` with W ≡ 1, agreement with path generation and with the FPI-SW
quadrature at M = 5 and 6, the dissertation's `uniform` variant at M = 5, and its valid
fraction against the exact probability that a sample closes."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tests.helpers import first_bc, make_config
from fpi_cl import solve
from fpi_cl.analytic.fpi_sw_reference import fpi_sw_reference
from fpi_cl.analytic.random_flight import log_normaliser
from fpi_cl.solvers.angles import AngleIntegrationSolver
from fpi_cl.model.geometry import boundary_conditions
from fpi_cl.reference.angles import reference_angle_estimate
from fpi_cl.solvers.registry import solver_class
from fpi_cl.model.weights import sw_alpha

Z_LIMIT = 4.0
FLOAT_FLOOR = 1e-6      # relative rounding of float geometry (M = 4 has zero variance)
AXIS = np.array([1.0, 2.0, 2.0]) / 3.0


def test_solver_is_selected_by_config():
    assert solver_class("angle-integration") is AngleIntegrationSolver


@pytest.mark.opencl
@pytest.mark.parametrize("weight", ["fpi-rt", "fpi-sw", "unit"])
@pytest.mark.parametrize("estimator", ["measure", "uniform"])
def test_device_equals_reference_in_double(device, weight, estimator):
    cfg = make_config(solver="angle-integration", weight=weight, estimator=estimator, segments=7,
                      arclength=14.0, paths=20000, precision="double", seed=4)
    got = solve(cfg, device=device)[0]
    want = reference_angle_estimate(cfg, first_bc(cfg), cfg.paths, cfg.seed)
    assert abs(got.log10 - want.log10) <= 1e-9 * max(1.0, abs(want.log10))
    assert abs(got.rel_stderr - want.rel_stderr) <= 1e-7
    assert got.valid_fraction == want.valid_fraction and 0.0 < got.valid_fraction < 1.0


def flight_config(n_free, ratio, paths, seed=21):
    """Δs = 1 and ω_S = ω_R = AXIS, so q = ratio * N * AXIS."""
    reach = ratio * n_free + 2.0
    return make_config(solver="angle-integration", weight="unit", segments=n_free + 2,
                       arclength=float(n_free + 2), paths=paths, seed=seed,
                       source=dict(position=[0, 0, 0], direction=AXIS.tolist()),
                       receiver=dict(position=(reach * AXIS).tolist(), direction=AXIS.tolist()))


CASES = [(n, r) for n in (2, 3, 4, 5, 6) for r in (0.1, 0.5, 0.9)]


@pytest.mark.opencl
@pytest.mark.parametrize("n_free,ratio", CASES, ids=[f"N{n}-{r}" for n, r in CASES])
def test_unit_weight_gives_the_random_flight_normaliser(device, n_free, ratio):
    cfg = flight_config(n_free, ratio, 1 << 17)
    result = solve(cfg, device=device)[0]
    truth = math.exp(log_normaliser(first_bc(cfg)))
    value = 10.0 ** result.log10
    z = (value - truth) / math.hypot(result.rel_stderr * value, FLOAT_FLOOR * truth)
    assert abs(z) <= Z_LIMIT, f"{result.value} vs {truth:.6e}: z = {z:.2f}"
    assert 0.0 < result.valid_fraction <= 1.0


def cap_probability(bc) -> float:
    """M = 5: one uniform step β, closes iff |q - β| <= 2, i.e. on the cap cos∠(β, q) >=
    (|q|² - 3)/(2|q|): probability (1 - c0)/2."""
    q = float(np.linalg.norm(bc.q))
    c0 = max(-1.0, (q * q - 3.0) / (2.0 * q))
    return (1.0 - c0) / 2.0


@pytest.mark.opencl
def test_valid_fraction_is_the_closing_probability(device):
    sweep = {"arclength": [11, 14, 17, 20], "receiver_angle_deg": [0, 90, 180]}
    cfg = make_config(solver="angle-integration", weight="fpi-sw", segments=5, paths=1 << 16,
                      seed=8, sweep=sweep)
    checked = 0
    for bc, r in zip(boundary_conditions(cfg), solve(cfg, device=device)):
        if not bc.feasible:
            assert not r.feasible and r.value == "0"
            continue
        p = cap_probability(bc)
        sd = math.sqrt(p * (1.0 - p) / r.paths)
        assert 0.0 < r.valid_fraction <= 1.0
        assert abs(r.valid_fraction - p) <= Z_LIMIT * sd + 1e-12, (bc.arclength, bc.receiver_angle_deg)
        checked += 1
    assert checked >= 6


# Cells where both solvers and the quadrature are compared; S = 11 at 0° is nearly
# infeasible at M = 6 (|q| = 3.45 of 4).
SWEEP = {"arclength": [11, 13, 16, 20], "receiver_angle_deg": [0, 45, 135]}
PATHS = {5: 1 << 17, 6: 1 << 17}


def run_pair(device, segments, estimator, seed_angles=31, seed_generation=32):
    common = dict(weight="fpi-sw", segments=segments, estimator=estimator, paths=PATHS[segments],
                  sweep=SWEEP)
    if estimator == "uniform":
        common["midpoint"] = "dissertation"
    angles_cfg = make_config(solver="angle-integration", seed=seed_angles, **common)
    generation_cfg = make_config(solver="generation", seed=seed_generation, **common)
    bcs = boundary_conditions(angles_cfg)
    return angles_cfg, bcs, solve(angles_cfg, device=device), solve(generation_cfg, device=device)


def z_between(a, b) -> float:
    """(a - b) / sqrt(SE_a² + SE_b²) for independent estimates (different seeds)."""
    rho = 10.0 ** (a.log10 - b.log10)
    return (rho - 1.0) / math.hypot(rho * a.rel_stderr, b.rel_stderr)


def z_truth(r, truth_log) -> float:
    rho = 10.0 ** (r.log10 - truth_log / math.log(10.0))
    return (rho - 1.0) / (rho * r.rel_stderr)


@pytest.mark.slow
@pytest.mark.opencl
@pytest.mark.parametrize("segments", [5, pytest.param(6, marks=pytest.mark.study)])
def test_measure_agrees_with_generation_and_quadrature(device, segments):
    cfg, bcs, angles, generation = run_pair(device, segments, "measure")
    compared = 0
    for bc, a, g in zip(bcs, angles, generation):
        assert a.feasible == g.feasible == bc.feasible
        if not bc.feasible:
            continue
        assert 0.0 < a.valid_fraction <= 1.0 and 0.0 < g.valid_fraction <= 1.0
        assert a.ess > 100 and g.ess > 100
        truth = fpi_sw_reference(bc, sw_alpha(cfg.medium.sigma_b, cfg.medium.mu, bc.ds)).log_value
        where = f"M={segments} S={bc.arclength} angle={bc.receiver_angle_deg}"
        assert abs(z_between(a, g)) <= Z_LIMIT, where
        assert abs(z_truth(a, truth)) <= Z_LIMIT, where
        assert abs(z_truth(g, truth)) <= Z_LIMIT, where
        compared += 1
    assert compared >= 6


@pytest.mark.opencl
def test_uniform_agrees_with_generation_at_m5(device):
    """At M = 5 the angle integration's closing samples (β_1 uniform on the cap, then the
    circle) have the distribution of the generator's cap-and-circle: the dissertation's
    uniform estimator is the same number for both."""
    cfg, bcs, angles, generation = run_pair(device, 5, "uniform")
    compared = 0
    for bc, a, g in zip(bcs, angles, generation):
        if not bc.feasible:
            continue
        assert abs(z_between(a, g)) <= Z_LIMIT, (bc.arclength, bc.receiver_angle_deg)
        assert 0.0 < a.valid_fraction <= 1.0
        compared += 1
    assert compared >= 6
