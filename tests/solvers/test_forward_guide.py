"""The forward solver's diffusion guide, `forward: {guide: diffusion}` (docs/method.md §5.8).

Truths: the guided direction sampler against the density it claims (chi-square), the
analog simulation of the discrete photon walk (tests/solvers/test_forward.py), the
unguided forward solver, and the numpy mirror of the guided kernel.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import fpi_cl
from fpi_cl.config.solve import parse_solve_config
from fpi_cl.errors import UserError
from fpi_cl.model.frame import frame_basis
from fpi_cl.model.geometry import boundary_conditions
from fpi_cl.model.physical import log_hg
from fpi_cl.reference.forward import ForwardCase, forward_log_contribution, guide_turn
from fpi_cl.reference.render_sampler import vmf_norm, vmf_pdf
from fpi_cl.solvers.forward import guide_pull
from tests.chi2 import chi2_test
from tests.solvers.test_forward import ARCLENGTH, RECEIVER, SEGMENTS, TILTED, analog_density, physical

GUIDED = dict(guide="diffusion", defensive=0.2)


# --- the sampler ---------------------------------------------------------------------------

def _guide_case(defensive):
    return ForwardCase(10, np.zeros(3), np.array([1.0, 0, 0]), None, 1.0, 0.5, 0.0,
                       guide_pull=guide_pull(1.0, 0.5), guide_defensive=defensive)


def _claimed_density(case, d, gk, to_target, left):
    """q per steradian as guide_turn states it, evaluated independently at chart points
    (cos θ, φ) about d."""
    dist = np.linalg.norm(to_target)
    kg = gk * (3 - gk * gk) / (1 - gk * gk)
    v = kg * d + case.guide_pull * dist / left * to_target / dist
    kv = np.linalg.norm(v)
    mean = v / kv
    e1, e2 = frame_basis(d[None, :])

    def pdf(p):
        c, phi = p[:, 0], p[:, 1]
        s = np.sqrt(np.maximum(0.0, 1 - c * c))
        x = c[:, None] * d + s[:, None] * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
        hg = np.exp(log_hg(2 * (1 - c), gk))
        vmf = vmf_pdf(x, np.broadcast_to(mean, x.shape), np.full(len(c), kv), vmf_norm(np.full(len(c), kv)))
        return case.guide_defensive * hg + (1 - case.guide_defensive) * vmf
    return pdf, e1, e2


@pytest.mark.parametrize("gk", [0.0, 0.5, 0.9])
def test_guided_turns_draw_the_density_they_claim(gk):
    rng = np.random.default_rng(17)
    n = 200_000
    case = _guide_case(0.2)
    d = np.array([1.0, 0.0, 0.0])
    to_target = np.array([3.0, 4.0, 1.0])         # 50° off the direction, strongly pulled
    left = 2.0
    u = rng.random((3, n))
    x, log_ratio = guide_turn(np.tile(d, (n, 1)), np.full(n, gk), np.tile(to_target, (n, 1)),
                              np.full(n, left), case, u[0], u[1], u[2])
    pdf, e1, e2 = _claimed_density(case, d, gk, to_target, left)
    c = x @ d
    phi = np.mod(np.arctan2(x @ e2[0], x @ e1[0]), 2 * math.pi)
    # cells follow the draws' scale in cos θ (fine near c = 1 for a forward HG)
    edges_c = np.unique(np.concatenate([[-1.0, 1.0], np.quantile(c, np.linspace(0, 1, 25)[1:-1])]))
    edges_phi = np.linspace(0, 2 * math.pi, 17)
    result = chi2_test(np.stack([c, phi], 1), [edges_c, edges_phi], pdf, nodes=6)
    assert result.p_value > 1e-3, str(result)
    # the weight it returns is p_HG/q at the draw, bounded by 1/defensive
    want = log_hg(2 * (1 - c), gk) - np.log(pdf(np.stack([c, phi], 1)))
    np.testing.assert_allclose(log_ratio, want, atol=1e-9)
    assert np.max(log_ratio) <= math.log(1 / 0.2) + 1e-12
    # a density with the wrong mixture share is seen
    wrong, _, _ = _claimed_density(_guide_case(0.3), d, gk, to_target, left)
    assert chi2_test(np.stack([c, phi], 1), [edges_c, edges_phi], wrong, nodes=6).p_value < 1e-6


# --- the solver ----------------------------------------------------------------------------

@pytest.mark.opencl
@pytest.mark.parametrize("eps, direction, placement", [
    (0.0, "integrate", "joints"), (0.0, TILTED, "joints"), (0.3, "integrate", "joints"),
    (0.0, TILTED, "trapezoid")])
def test_guided_kernel_equals_its_mirror(device, eps, direction, placement):
    cfg = parse_solve_config(physical(direction, eps, paths=4096, placement=placement, forward=GUIDED))
    got = fpi_cl.solve(cfg, device)[0]
    bc = boundary_conditions(cfg)[0]
    case = ForwardCase(SEGMENTS, np.asarray(RECEIVER) / bc.ds, np.array([1.0, 0, 0]),
                       None if direction == "integrate" else np.asarray(direction), bc.ds, 0.5, eps,
                       placement == "trapezoid", guide_pull(bc.ds, 0.5), 0.2)
    lw = forward_log_contribution(case, np.arange(4096), 7) - 3 * math.log(bc.ds) - 0.01 * ARCLENGTH
    w = np.exp(lw)
    tol = 1e-9 if eps == 0 else 1e-5          # ε > 0: the closing K is the kernel's table
    assert got.log10 == pytest.approx(math.log10(w.mean()), abs=tol)
    assert got.ess == pytest.approx(w.sum() ** 2 / (w * w).sum(), rel=10 * tol)
    assert got.valid_fraction == pytest.approx(np.mean(np.isfinite(lw)), abs=1e-12)


@pytest.mark.opencl
@pytest.mark.parametrize("g", [0.0, 0.5])
def test_bridge_kernel_equals_its_mirror(device, g):
    cfg = parse_solve_config(physical("integrate", 0.0, paths=4096, segments=20,
                                      medium=dict(sigma_a=0.01, sigma_b=2.0, g=g, epsilon=0.0),
                                      forward=dict(guide="bridge", defensive=0.2)))
    got = fpi_cl.solve(cfg, device)[0]
    bc = boundary_conditions(cfg)[0]
    case = ForwardCase(20, np.asarray(RECEIVER) / bc.ds, np.array([1.0, 0, 0]), None, 2.0 * bc.ds, g,
                       0.0, guide_defensive=0.2, bridge=True)
    lw = forward_log_contribution(case, np.arange(4096), 7) - 3 * math.log(bc.ds) - 0.01 * ARCLENGTH
    w = np.exp(lw)
    assert got.log10 == pytest.approx(math.log10(w.mean()), abs=1e-9)
    assert got.ess == pytest.approx(w.sum() ** 2 / (w * w).sum(), rel=1e-8)
    assert got.valid_fraction == pytest.approx(np.mean(np.isfinite(lw)), abs=1e-12)


DIFFUSIVE = dict(segments=40, arclength=14.0,
                 medium=dict(sigma_a=0.01, sigma_b=4.0, g=0.0, epsilon=0.0),
                 receiver=dict(position=[3.0, 1.5, 0.0], direction="integrate"))


@pytest.mark.opencl
def test_guided_solve_agrees_with_the_analog_walk_where_it_diffuses(device):
    """μs' S = 56 transport lengths, a receiver 3.4 away: the unguided walk rarely ends
    within reach of it, the guided one does, and both estimate the same n."""
    cfg = physical("integrate", 0.0, paths=100_000, **DIFFUSIVE, forward=GUIDED)
    got = fpi_cl.solve(cfg, device)[0]
    # a ball of radius 0.6 against n's diffusion scale of ~2.6: smoothing bias ~0.5 %,
    # below the analog's own 2.3 % standard error
    truth, truth_se = analog_density(parse_solve_config(cfg), 750_000, 0.6, seed=5)
    value, se = 10 ** got.log10, 10 ** got.log10 * got.rel_stderr
    z = (value - truth) / math.hypot(se, truth_se)
    assert abs(z) < 4, f"guided {value:.4g} ± {se:.2g}, analog {truth:.4g} ± {truth_se:.2g}, z = {z:.2f}"
    plain = fpi_cl.solve({**cfg, "forward": {"guide": "none"}}, device)[0]
    z_plain = (10 ** plain.log10 - value) / math.hypot(se, 10 ** plain.log10 * plain.rel_stderr)
    assert abs(z_plain) < 4
    assert got.ess > 5000 and got.ess > 5 * plain.ess, (got.ess, plain.ess)   # 12 000 vs 540
    bridge = fpi_cl.solve({**cfg, "forward": {"guide": "bridge"}}, device)[0]
    b_value, b_se = 10 ** bridge.log10, 10 ** bridge.log10 * bridge.rel_stderr
    z_bridge = (b_value - truth) / math.hypot(b_se, truth_se)
    assert abs(z_bridge) < 4, f"bridge {b_value:.4g} ± {b_se:.2g}, analog {truth:.4g}, z = {z_bridge:.2f}"
    assert bridge.ess > got.ess, (bridge.ess, got.ess)


@pytest.mark.opencl
@pytest.mark.parametrize("guide, placement", [("diffusion", "joints"), ("bridge", "joints"),
                                              ("diffusion", "trapezoid")])
def test_guided_forward_is_bit_identical_for_batch_and_work_group_sizes(device, guide, placement):
    cfg = physical("integrate", 0.0, paths=50_000, precision="float", **DIFFUSIVE,
                   placement=placement, forward=dict(GUIDED, guide=guide))
    a = fpi_cl.solve(cfg, device)[0]
    b = fpi_cl.solve({**cfg, "batch_paths": 4096, "work_group_size": 8}, device)[0]
    assert (a.value, a.rel_stderr, a.ess) == (b.value, b.rel_stderr, b.ess)


def test_forward_block_refusals():
    with pytest.raises(UserError, match="forward: is for solver: forward"):
        parse_solve_config(physical("integrate", 0.3, solver="generation", forward=GUIDED))
    with pytest.raises(UserError, match="forward.defensive"):
        parse_solve_config(physical("integrate", 0.0, forward=dict(guide="diffusion", defensive=0.0)))
    with pytest.raises(UserError, match="forward.guide"):
        parse_solve_config(physical("integrate", 0.0, forward=dict(guide="tunnel")))
    for over in (dict(medium=dict(sigma_a=0.01, sigma_b=1.0, g=0.5, epsilon=0.3)),
                 dict(receiver=dict(position=RECEIVER, direction=TILTED)), dict(placement="trapezoid")):
        with pytest.raises(UserError, match="forward.guide: bridge needs medium.epsilon: 0"):
            parse_solve_config({**physical("integrate", 0.0), **over, "forward": {"guide": "bridge"}})


@pytest.mark.opencl
def test_the_bridge_guide_prototype_agrees_with_the_guided_solver(device):
    """fpi_cl.studies.bridge_guide (numpy, its own random numbers) estimates the same n as
    the kernel's diffusion-guided walk: two independent samplers of one discrete walk."""
    from fpi_cl.studies.bridge_guide import bridge_walk
    cfg = parse_solve_config(physical("integrate", 0.0, paths=100_000, **DIFFUSIVE, forward=GUIDED))
    got = fpi_cl.solve(cfg, device)[0]
    bc = boundary_conditions(cfg)[0]
    w, _ = bridge_walk(cfg.segments, np.asarray(cfg.receiver.position) / bc.ds,
                       cfg.medium.sigma_b * bc.ds, 40_000, seed=3)
    scale = bc.ds ** -3 * math.exp(-cfg.medium.sigma_a * cfg.arclength)
    value, se = w.mean() * scale, w.std() / math.sqrt(w.size) * scale
    want, want_se = 10 ** got.log10, 10 ** got.log10 * got.rel_stderr
    z = (value - want) / math.hypot(se, want_se)
    assert abs(z) < 4, f"bridge {value:.4g} ± {se:.2g}, kernel {want:.4g} ± {want_se:.2g}, z = {z:.2f}"
    assert w.sum() ** 2 / (w * w).sum() > 0.2 * w.size      # ESS/n = 0.51 here (the kernel: 0.12)
