"""The FPI-RT references for M = 5 and 6 (fpi_cl/analytic/fpi_rt_reference.py, docs/method.md
§5.5): their building blocks against direct evaluation, G_5 against an independent direct
quadrature and, for σ_b = 0, against FPI-SW, both under refinement and path reversal, and
the device's generation solver against them."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import logsumexp

import fpi_cl
from tests.helpers import make_config
from fpi_cl.analytic import fpi_rt_reference as rt
from fpi_cl.analytic.fpi_rt_closure import JointMixture, ive_orders, log_h2, product_weights
from fpi_cl.analytic.fpi_sw_m5 import log_g5_direct as sw_g5_direct
from fpi_cl.analytic.step_quadrature import Rule, perpendicular_frame
from fpi_cl.model.geometry import boundary_conditions
from fpi_cl.model.weights import log_joint_series, series_lambda

EPS, MU = 0.075, 1.0
Z_LIMIT = 4.0


def cells(segments, arclength, angles, **medium):
    config = make_config(weight="fpi-rt", segments=segments,
                         sweep={"arclength": arclength, "receiver_angle_deg": angles})
    if medium:
        config = make_config(weight="fpi-rt", segments=segments,
                             medium={**config.medium.model_dump(), **medium},
                             sweep={"arclength": arclength, "receiver_angle_deg": angles})
    return config, [bc for bc in boundary_conditions(config) if bc.feasible]


def unit_rows(rng, count):
    v = rng.normal(size=(count, 3))
    return v / np.linalg.norm(v, axis=1)[:, None]


# --- building blocks ---------------------------------------------------------------------

@pytest.mark.parametrize("lam", [0.0, 1e-3, 0.35, 0.58, 4.0])
def test_mixture_is_the_poisson_gaussian_series(lam):
    mix = JointMixture(lam, MU, EPS)
    x = np.linspace(0.0, 2.0, 2001)
    want = log_joint_series(x, lam, MU, EPS)
    got = mix.log_joint(1.0 - 0.5 * x * x)
    assert np.max(np.abs(got - want)) <= 2.0 * mix.tol
    if lam > 0:
        parts = np.logaddexp(mix.log_joint(1.0 - 0.5 * x * x, "narrow"), mix.log_joint(1.0 - 0.5 * x * x, "broad"))
        assert np.max(np.abs(parts - got)) < 1e-12


def test_bessel_orders_match_scipy():
    from scipy.special import ive
    kappa = np.array([0.0, 1e-9, 0.3, 1.99, 2.5, 40.0, 178.0, 356.0])
    got = ive_orders(kappa, 9)
    want = np.array([[ive(n, k) for n in range(10)] for k in kappa])
    assert np.max(np.abs(got - want) / np.maximum(want, 1e-300)) < 1e-12


def circle_h2(s, a, b, lam, nodes=4096):
    """H_2 by the trapezoid rule on the circle with the exact series (no mixture)."""
    length = np.linalg.norm(s)
    e1, e2 = perpendicular_frame((s / length)[None, :])
    psi = 2.0 * np.pi * (np.arange(nodes) + 0.5) / nodes
    rho = math.sqrt(1.0 - length * length / 4.0)
    b1 = s / 2 + rho * (np.cos(psi)[:, None] * e1 + np.sin(psi)[:, None] * e2)
    b2 = s - b1

    def k(t, u):
        return log_joint_series(np.linalg.norm(u - t, axis=-1), lam, MU, EPS)

    return float(logsumexp(k(a, b1) + k(b1, b2) + k(b2, b)) + math.log(2 * np.pi / nodes) - math.log(length))


def test_closed_form_of_two_steps_against_the_circle():
    """log_h2 sums one Bessel function per pair of mixture terms: the trapezoid rule on the
    circle with the exact series must agree, sharp joints (a on the circle) included, and
    the narrow / broad parts of an outer joint must add up."""
    rng = np.random.default_rng(7)
    lam = series_lambda(0.1, 2.4, MU)
    mix = JointMixture(lam, MU, EPS)
    s = unit_rows(rng, 12) * rng.uniform(0.05, 1.98, 12)[:, None]
    a, b = unit_rows(rng, 12), unit_rows(rng, 12)
    # a straight into the circle, b nearly so, the middle joint nearly straight
    a[0] = s[0] / 2 + math.sqrt(1 - np.dot(s[0], s[0]) / 4) * perpendicular_frame(s[:1] / np.linalg.norm(s[0]))[0][0]
    b[1] = s[1] / np.linalg.norm(s[1])
    s[2] *= 1.99 / np.linalg.norm(s[2])
    got = log_h2(s, a, b, mix)
    want = np.array([circle_h2(s[i], a[i], b[i], lam) for i in range(12)])
    assert np.max(np.abs(got - want)) < 1e-8
    for part in ("a", "b"):
        kw = [dict(a_part=p) if part == "a" else dict(b_part=p) for p in ("narrow", "broad")]
        split = np.logaddexp(log_h2(s, a, b, mix, **kw[0]), log_h2(s, a, b, mix, **kw[1]))
        assert np.max(np.abs(split - got)) < 1e-12
    assert np.all(np.isneginf(log_h2(np.array([[2.0, 0, 0], [0, 2.5, 0]]), a[:2], b[:2], mix)))


def test_product_integration_is_exact_for_band_limited_functions():
    """∫ dφ K(β·p) g(φ) with K sharp (ε = 0.075) and g a trigonometric polynomial of degree
    N = (m - 1)/2: the product rule on m nodes against a 20000-point trapezoid rule."""
    rng = np.random.default_rng(3)
    mix = JointMixture(0.4, MU, EPS)
    m = 11
    cos_t, cos_p = rng.uniform(-0.95, 0.95, 6), rng.uniform(-0.95, 0.95, 6)
    cos_t[0] = cos_p[0]                                 # p on the ring: the sharpest case
    sin_t, sin_p = np.sqrt(1 - cos_t ** 2), np.sqrt(1 - cos_p ** 2)
    phi_p = rng.uniform(0, 2 * np.pi, 6)
    coef = rng.normal(size=(6, 2 * 5 + 1))

    def g(phi, i):
        return coef[i, 0] + 2 + sum(coef[i, n] * np.cos(n * phi) + coef[i, 5 + n] * np.sin(n * phi) * 0.3
                                    for n in range(1, 6)) * 0.1

    for part in ("all", "narrow", "broad"):
        log_scale, w = product_weights(cos_t[:, None], sin_t[:, None], cos_p, sin_p, phi_p, m, mix, part)
        nodes = 2 * np.pi * np.arange(m) / m
        fine = 2 * np.pi * (np.arange(20000) + 0.5) / 20000
        for i in range(6):
            got = float(np.sum(w[i, 0] * g(nodes, i))) * math.exp(log_scale[i, 0])
            cosb = cos_t[i] * cos_p[i] + sin_t[i] * sin_p[i] * np.cos(fine - phi_p[i])
            want = float(np.sum(np.exp(mix.log_joint(cosb, part)) * g(fine, i))) * 2 * np.pi / 20000
            assert got == pytest.approx(want, rel=1e-10), (part, i)


# --- G_5 -----------------------------------------------------------------------------------

def test_g5_equals_the_direct_quadrature():
    """Two different quadratures of G_5: the reference (a split by which end joints are
    sharp, the last two steps in closed form, product integration of the peeled joint)
    and log_g5_direct (β_1 on a plain step rule, the circle by the trapezoid rule, the
    exact series at every joint): they share nothing but the definition."""
    config, bcs = cells(5, [12, 20], [0, 45])
    for bc in [b for b in bcs if (b.arclength, b.receiver_angle_deg) in ((12, 45), (20, 0))]:
        value, error = rt.log_g5(bc, config.medium)
        direct = rt.log_g5_direct(bc, config.medium, Rule(32, 64), 128)
        assert error < 2e-6
        assert abs(value - direct) < 1e-7, (bc.arclength, bc.receiver_angle_deg, value, direct)


def test_g5_converges_under_refinement_within_its_stated_error():
    config, bcs = cells(5, [11, 14, 17, 20], [0, 45, 90, 135, 180])
    assert len(bcs) >= 14
    for bc in bcs:
        value, error = rt.log_g5(bc, config.medium)
        finer, _ = rt.log_g5(bc, config.medium, rt.RuleRT(14, 25))
        assert 0 < error < 2e-6
        assert abs(value - finer) <= max(error, 1e-9), (bc.arclength, bc.receiver_angle_deg)


@pytest.mark.parametrize("epsilon", [0.075, 0.2])
def test_g5_without_scattering_is_fpi_sw(epsilon):
    """σ_b = 0 leaves the narrow term alone: K = (2πε²)^{-3/2} e^{-(1 - T·T')/ε²}, the
    FPI-SW joint with α = 1/ε², so G_5^RT = e^{-σ_a S} (2πε²)^{-6} G_5^SW(α = 1/ε²)."""
    config, bcs = cells(5, [12, 16, 19], [0, 45, 135], sigma_b=0.0, epsilon=epsilon)
    alpha = 1.0 / epsilon ** 2
    rule = Rule(96, 96) if epsilon < 0.1 else Rule(48, 48)       # FPI-SW's rule resolving α
    assert len(bcs) == 8
    for bc in bcs:
        value, error = rt.log_g5(bc, config.medium)
        sw, sw_error = sw_g5_direct(bc, alpha, rule)
        want = sw - config.medium.sigma_a * bc.arclength - 6.0 * math.log(2 * math.pi * epsilon ** 2)
        # G is e^-35 .. e^-700 here (every bend costs e^{-α(1 - cos)}): relative errors.
        assert error < 1e-3
        assert abs(value - want) <= error + sw_error + 1e-9, (bc.arclength, bc.receiver_angle_deg, value, want)


def test_path_reversal_is_a_symmetry_of_the_splits():
    """G(q, ω_S, ω_R) = G(-q, -ω_R, -ω_S), but the split by end joints is not symmetric: the
    two evaluations integrate each piece differently."""
    config, bcs = cells(5, [13, 18], [45, 90])
    for bc in bcs:
        mix, _, (q, ws, wr) = rt._setup(bc, config.medium, 5)
        a = rt._log_integral(5, q, ws, wr, mix, rt.G5_RULE)[0]
        b = rt._log_integral(5, -q, -wr, -ws, mix, rt.G5_RULE)[0]
        assert abs(a - b) < 1e-7


# --- G_6 -----------------------------------------------------------------------------------

def test_g6_converges_under_refinement_within_its_stated_error():
    """Cells on the axis (receiver angle 0 or 180 deg: the outer integral is one ring
    deep) and one in the plane."""
    config, bcs = cells(6, [15, 19], [0, 180])
    for bc in bcs:
        value, error = rt.log_g6(bc, config.medium)
        finer, _ = rt.log_g6(bc, config.medium, rt.RuleRT(7, 15))
        assert 0 < error < 5e-3
        assert abs(value - finer) <= error, (bc.arclength, bc.receiver_angle_deg, value, finer, error)


@pytest.mark.slow
@pytest.mark.study
def test_g6_off_axis_converges_and_is_reversal_symmetric():
    config, bcs = cells(6, [16], [90])
    bc = bcs[0]
    value, error = rt.log_g6(bc, config.medium)
    finer, _ = rt.log_g6(bc, config.medium, rt.RuleRT(6, 13))
    assert error < 5e-3 and abs(value - finer) <= error
    mix, _, (q, ws, wr) = rt._setup(bc, config.medium, 6)
    reverse = rt._log_integral(6, -q, -wr, -ws, mix, rt.G6_RULE)[0]
    assert abs(reverse - rt._log_integral(6, q, ws, wr, mix, rt.G6_RULE)[0]) <= error


def test_g6_on_the_axis_matches_a_plain_recursion():
    """At 16, 0 deg (axial: the outer integral reduces to one dimension) a plain recursion
    with uniform rules at both levels (β_4 on 2 x 64 rings, β_3 on 48 x 96 nodes, the
    closure in closed form) gave log G_6 = -11.94511141 (its 32 -> 48 inner change: 3e-8)."""
    config, bcs = cells(6, [16], [0])
    value, error = rt.log_g6(bcs[0], config.medium)
    assert abs(value - (-11.94511141)) < max(error, 1e-6)


# --- the reference object ------------------------------------------------------------------

def test_reference_states_method_error_and_infeasible_cells():
    config, bcs = cells(5, [15], [45])
    ref = rt.fpi_rt_reference(bcs[0], config.medium)
    assert math.isfinite(ref.log_value) and 0 < ref.log_error < 1e-6 and "FPI-RT" in ref.method
    config = make_config(weight="fpi-rt", segments=6, arclength=11.0,
                         receiver=dict(position=[10, 0, 0], direction=[-1, 0, 0]))
    bc = boundary_conditions(config)[0]
    assert not bc.feasible
    ref = rt.fpi_rt_reference(bc, config.medium)
    assert ref.log_value == -math.inf and ref.log_error == 0.0
    with pytest.raises(ValueError):
        rt.fpi_rt_reference(boundary_conditions(make_config(weight="fpi-rt", segments=7))[0], config.medium)


# --- the generation solver against the references -------------------------------------------

# M = 6: generation's ESS is below 100 at 2^20 paths in most cells off the axis (at 1e7
# paths too, in many); those are skipped, as validate skips them.
MC_CELLS = {5: {"arclength": [12, 16, 20], "receiver_angle_deg": [0, 45, 135]},
            6: {"arclength": [12, 14, 16, 20], "receiver_angle_deg": [0, 135]}}


@pytest.mark.opencl
@pytest.mark.parametrize("segments", [5, 6])
def test_generation_matches_the_reference(device, segments):
    config = make_config(weight="fpi-rt", segments=segments, estimator="measure", paths=1 << 20,
                         seed=8080 + segments, sweep=MC_CELLS[segments])
    compared = 0
    for bc, result in zip(boundary_conditions(config), fpi_cl.solve(config, device=device)):
        assert result.feasible == bc.feasible
        if not bc.feasible or result.warning:
            continue
        ref = rt.fpi_rt_reference(bc, config.medium)
        ratio = 10.0 ** (result.log10 - ref.log_value / math.log(10.0))
        z = (ratio - 1.0) / math.hypot(ratio * result.rel_stderr, math.expm1(ref.log_error))
        assert abs(z) <= Z_LIMIT, (bc.arclength, bc.receiver_angle_deg, result.value, ref.log_value, z)
        compared += 1
    assert compared >= (6 if segments == 5 else 3)
