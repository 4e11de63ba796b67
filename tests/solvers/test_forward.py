"""weight: physical and solver: forward (docs/method.md §3.5, §5.8).

Truths: the kernel's definition (K integrates to 1; its device form against the exact
series), an analog simulation of the discrete photon walk (the walk drawn step by step,
end points counted in a small ball: a second, independent method), the geometry-only
generator with the same weights, and the numpy mirror of the forward kernel.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import integrate, stats

import fpi_cl
from fpi_cl.config.solve import parse_solve_config
from fpi_cl.errors import UserError
from fpi_cl.model.frame import frame_basis
from fpi_cl.model.geometry import boundary_conditions
from fpi_cl.model.physical import build_physical_table, log_hg, log_joint_physical
from fpi_cl.model.weights import TABLE_TOLERANCE, weight_setup
from fpi_cl.reference.forward import ForwardCase, forward_log_contribution, hg_sample_cos, poisson_sample
from fpi_cl.reference.render_sampler import vmf_sample
from fpi_cl.solvers.generation import GenerationSolver
from tests.chi2 import chi2_test

SEGMENTS, ARCLENGTH = 10, 10.0
RECEIVER = [5.0, 1.0, 0.0]
TILTED = [0.6, 0.8, 0.0]


def physical(direction, eps, **over):
    cfg = dict(weight="physical", solver="forward", segments=SEGMENTS, arclength=ARCLENGTH,
               paths=20000, seed=7, precision="double",
               medium=dict(sigma_a=0.01, sigma_b=1.0, g=0.5, epsilon=eps),
               source=dict(position=[0, 0, 0], direction=[1, 0, 0]),
               receiver=dict(position=RECEIVER, direction=direction))
    cfg.update(over)
    return cfg


# --- the kernel K ------------------------------------------------------------------------

@pytest.mark.parametrize("mean, g, eps", [(0.3, 0.9, 0.1), (2.0, 0.5, 0.3), (0.05, 0.0, 0.05),
                                          (1.0, -0.4, 0.2), (8.0, 0.95, 0.02)])
def test_the_joint_kernel_is_a_density_on_the_sphere(mean, g, eps):
    # ∫ K dΩ = 2π ∫ K(t(c)) dc over c = cos θ, t = 2(1 - c); the narrow peak at c = 1 is
    # integrated on its own scale.
    f = lambda c: 2 * math.pi * math.exp(float(log_joint_physical(2 * (1 - c), mean, g, eps)))
    edge = max(-1.0, 1 - 50 * eps * eps)
    pieces = [(-1, min(edge, 0.0)), (min(edge, 0.0), edge), (edge, 1)]
    total = sum(integrate.quad(f, a, b, limit=400, epsabs=0, epsrel=1e-10)[0] for a, b in pieces if b > a)
    assert total == pytest.approx(1.0, rel=1e-6)


def test_hg_density_is_normalised_and_has_mean_cosine_g():
    for g in (-0.6, 0.0, 0.3, 0.9, 0.99):
        p = lambda c: 2 * math.pi * math.exp(float(log_hg(2 * (1 - c), g)))
        assert integrate.quad(p, -1, 1, points=[1 - 1e-3], limit=200)[0] == pytest.approx(1.0, rel=1e-8)
        mean = integrate.quad(lambda c: c * p(c), -1, 1, points=[1 - 1e-3], limit=200)[0]
        assert mean == pytest.approx(g, abs=1e-8)


@pytest.mark.parametrize("mean, g, eps", [(0.3, 0.9, 0.1), (0.3, 0.99, 0.1), (3.0, 0.5, 0.05),
                                          (0.01, 0.2, 1.0)])
def test_the_broad_table_meets_its_tolerance_against_the_series(mean, g, eps):
    table = build_physical_table(mean, g, eps)
    assert table.max_error <= TABLE_TOLERANCE
    t = np.concatenate([np.linspace(0, 4, 2001), np.geomspace(1e-7, 1e-2, 500)])
    exact = log_joint_physical(t, mean, g, eps)
    from fpi_cl.model.physical import narrow_constants
    c0, inv = narrow_constants(mean, eps)
    fit = np.logaddexp(c0 - t * inv, table.log_broad(t))
    assert np.max(np.abs(fit - exact)) <= 2 * TABLE_TOLERANCE


@pytest.mark.opencl
def test_device_physical_joint_weights_match_the_series(device):
    from tests.device.test_weights import device_log_joint
    config = parse_solve_config(physical(TILTED, 0.1, solver="generation",
                                         medium=dict(sigma_a=0.01, sigma_b=1.0, g=0.9, epsilon=0.1)))
    bc = boundary_conditions(config)[0]
    ws = weight_setup(config, bc)
    assert ws.warp > 0.0, "g = 0.9 should take the warped table"
    solver = GenerationSolver(config, device)
    t = np.concatenate([np.linspace(0, 4, 513), np.geomspace(1e-6, 1e-1, 200)])
    log_device, t_seen = device_log_joint(solver, ws, t)
    exact = log_joint_physical(t_seen, config.medium.sigma_b * bc.ds, 0.9, 0.1)
    assert np.max(np.abs(log_device - exact)) <= 1e-5


# --- the samplers the walk draws from ------------------------------------------------------

def test_hg_sampler_draws_its_density():
    u = np.random.default_rng(3).random(200000)
    for g in (0.0, 0.5, 0.9, -0.3):
        c = hg_sample_cos(np.full(u.size, g), u)
        # cells follow the draws' own scale (fine near c = 1 for g = 0.9)
        edges = np.unique(np.concatenate([[-1.0, 1.0], np.quantile(c, np.linspace(0, 1, 41)[1:-1])]))
        pdf = lambda x, g=g: 2 * math.pi * np.exp(log_hg(2 * (1 - x[:, 0]), g))
        result = chi2_test(c[:, None], [edges], pdf, nodes=8)
        assert result.p_value > 1e-3, (g, str(result))
        if g == 0.9:       # a slightly wrong g is seen
            wrong = lambda x: 2 * math.pi * np.exp(log_hg(2 * (1 - x[:, 0]), 0.89))
            assert chi2_test(c[:, None], [edges], wrong, nodes=8).p_value < 1e-6


def test_poisson_sampler_draws_poisson_counts():
    u = np.random.default_rng(5).random(100000)
    for mean in (0.05, 0.3, 4.0, 30.0):
        k = poisson_sample(mean, u, 2.0 ** -53)
        top = int(mean + 6 * math.sqrt(mean) + 3)
        observed = np.bincount(np.minimum(k, top), minlength=top + 1).astype(float)
        expected = stats.poisson.pmf(np.arange(top + 1), mean) * u.size
        expected[-1] = stats.poisson.sf(top - 1, mean) * u.size
        keep = expected > 5
        obs = np.append(observed[keep], observed[~keep].sum())
        exp = np.append(expected[keep], expected[~keep].sum())
        if exp[-1] < 5:                      # nothing left to pool
            obs, exp = obs[:-1], exp[:-1]
            exp *= obs.sum() / exp.sum()
        assert stats.chisquare(obs, exp).pvalue > 1e-3, mean
        # a mean off by 2 % is seen
        wrong = stats.poisson.pmf(np.arange(top + 1), 1.02 * mean) * u.size
        assert mean < 1 or stats.chisquare(observed[keep], wrong[keep] * observed[keep].sum()
                                           / wrong[keep].sum()).pvalue < 1e-3, mean


# --- an analog walk: the independent truth --------------------------------------------------

def analog_density(config, count, radius, seed):
    """n (or G, with the final direction in a cone) at the receiver from the discrete walk
    drawn step by step: the fraction of end points in a ball of `radius` (and cone), per
    volume (and solid angle), times e^{-σ_a S}; with its standard error."""
    rng = np.random.default_rng(seed)
    m, ds = config.medium, config.arclength / config.segments
    xr = np.asarray(config.receiver.position)
    cone = None if config.receiver.integrate else 0.4
    hits, batch = 0, 250_000
    trapezoid = config.placement == "trapezoid"

    def turn(d, mean):
        k = rng.poisson(mean, batch)
        c = hg_sample_cos(m.g ** np.maximum(k, 1), rng.random(batch))
        e1, e2 = frame_basis(d)
        phi = 2 * math.pi * rng.random(batch)
        turned = c[:, None] * d + np.sqrt(1 - c * c)[:, None] * (
            np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
        d = np.where((k > 0)[:, None], turned, d)
        return d / np.linalg.norm(d, axis=1)[:, None]

    for _ in range(count // batch):
        d = np.tile(np.asarray(config.source.direction, float), (batch, 1))
        if trapezoid:                                   # the half-strength source joint
            d = turn(d, 0.5 * m.sigma_b * ds)
        x = ds * d
        for _ in range(config.segments - 1):
            k = rng.poisson(m.sigma_b * ds, batch)
            c = hg_sample_cos(m.g ** np.maximum(k, 1), rng.random(batch))
            e1, e2 = frame_basis(d)
            phi = 2 * math.pi * rng.random(batch)
            turned = c[:, None] * d + np.sqrt(1 - c * c)[:, None] * (
                np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
            narrow = d if m.epsilon == 0 else vmf_sample(d, np.full(batch, m.epsilon ** -2),
                                                         rng.random(batch), rng.random(batch))
            d = np.where((k > 0)[:, None], turned, narrow)
            d /= np.linalg.norm(d, axis=1)[:, None]
            x = x + ds * d
        if trapezoid and cone is not None:              # and the receiver's
            d = turn(d, 0.5 * m.sigma_b * ds)
        inside = np.linalg.norm(x - xr, axis=1) < radius
        if cone is not None:
            inside &= d @ np.asarray(config.receiver.direction) > math.cos(cone)
        hits += int(inside.sum())
    volume = 4 / 3 * math.pi * radius ** 3
    if cone is not None:
        volume *= 2 * math.pi * (1 - math.cos(cone))
    n = count // batch * batch
    scale = math.exp(-m.sigma_a * config.arclength) / (n * volume)
    return hits * scale, math.sqrt(hits) * scale


@pytest.mark.opencl
@pytest.mark.parametrize("eps, direction, placement", [
    (0.0, "integrate", "joints"), (0.0, TILTED, "joints"), (0.0, "integrate", "trapezoid"),
    pytest.param(0.0, TILTED, "trapezoid", marks=pytest.mark.study),
    pytest.param(0.3, "integrate", "joints", marks=pytest.mark.study)],
    ids=["eps0-integrate", "eps0-fixed", "trapezoid-integrate", "trapezoid-fixed", "eps0.3-integrate"])
def test_forward_solve_agrees_with_the_analog_walk(device, eps, direction, placement):
    cfg = physical(direction, eps, paths=100_000, placement=placement)
    got = fpi_cl.solve(cfg, device)[0]
    # a ball of radius 0.5 against n's scale of ~3: its smoothing bias is ~0.3 %, below the
    # analog's own ~4 % standard error
    truth, truth_se = analog_density(parse_solve_config(cfg), 1_000_000, 0.5, seed=11)
    value, se = 10 ** got.log10, 10 ** got.log10 * got.rel_stderr
    z = (value - truth) / math.hypot(se, truth_se)
    assert abs(z) < 4, f"forward {value:.4g} ± {se:.2g}, analog {truth:.4g} ± {truth_se:.2g}, z = {z:.2f}"
    assert got.ess > 500


@pytest.mark.opencl
@pytest.mark.parametrize("eps, direction, placement", [
    (0.0, "integrate", "joints"), (0.0, TILTED, "joints"), (0.3, "integrate", "joints"),
    (0.3, TILTED, "joints"), (0.0, "integrate", "trapezoid"), (0.0, TILTED, "trapezoid")])
def test_forward_kernel_equals_its_mirror(device, eps, direction, placement):
    cfg = parse_solve_config(physical(direction, eps, paths=4096, placement=placement))
    got = fpi_cl.solve(cfg, device)[0]
    bc = boundary_conditions(cfg)[0]
    case = ForwardCase(SEGMENTS, np.asarray(RECEIVER) / bc.ds, np.array([1.0, 0, 0]),
                       None if direction == "integrate" else np.asarray(direction), bc.ds, 0.5, eps,
                       placement == "trapezoid")
    lw = forward_log_contribution(case, np.arange(4096), 7) - 3 * math.log(bc.ds) - 0.01 * ARCLENGTH
    w = np.exp(lw)
    # ε > 0: the closing joints' K is the kernel's table (≤ 2e-6 in log K per joint), the
    # mirror's the exact series; ε = 0: both evaluate HG in closed form.
    tol = 1e-9 if eps == 0 else 1e-5
    assert got.log10 == pytest.approx(math.log10(w.mean()), abs=tol)
    assert got.ess == pytest.approx(w.sum() ** 2 / (w * w).sum(), rel=10 * tol)
    assert got.valid_fraction == pytest.approx(np.mean(np.isfinite(lw)), abs=1e-12)


@pytest.mark.opencl
def test_generation_with_physical_weights_agrees_with_forward(device):
    # An independent method: geometry-only paths weighed by the physical K (ε > 0).
    cfg = physical(TILTED, 0.3, segments=6, arclength=8.0,
                   receiver=dict(position=[4.0, 1.5, 0.0], direction=TILTED))
    fwd = fpi_cl.solve({**cfg, "paths": 200_000}, device)[0]
    gen = fpi_cl.solve({**cfg, "solver": "generation", "paths": 200_000}, device)[0]
    z = (10 ** fwd.log10 - 10 ** gen.log10) / math.hypot(10 ** fwd.log10 * fwd.rel_stderr,
                                                         10 ** gen.log10 * gen.rel_stderr)
    assert abs(z) < 4, (fwd.value, fwd.rel_stderr, gen.value, gen.rel_stderr)


@pytest.mark.opencl
def test_forward_is_bit_identical_for_batch_and_work_group_sizes(device):
    cfg = physical("integrate", 0.0, paths=50_000, precision="float")
    a = fpi_cl.solve(cfg, device)[0]
    b = fpi_cl.solve({**cfg, "batch_paths": 4096, "work_group_size": 8}, device)[0]
    assert (a.log10, a.rel_stderr, a.ess) == (b.log10, b.rel_stderr, b.ess)
    c = fpi_cl.solve({**cfg, "seed": 8}, device)[0]
    assert c.log10 != a.log10


@pytest.mark.opencl
def test_time_of_flight_and_unreachable_receivers(device):
    cfg = physical("integrate", 0.0, paths=2048, medium=dict(sigma_a=0.01, sigma_b=1.0, g=0.9,
                                                              epsilon=0.0, refractive_index=1.4),
                   sweep=dict(arclength=[4.0, 10.0]))
    cfg.pop("arclength")
    far, near = fpi_cl.solve(cfg, device)
    assert not far.feasible and far.value == "0"          # |x_R - x_1| > (M - 1) Δs
    assert near.extra["time_ns"] == pytest.approx(1.4 * 10.0 / 299.792458)
    assert far.extra["time_ns"] == pytest.approx(1.4 * 4.0 / 299.792458)
    assert json.loads(json.dumps(near.to_dict()))["time_ns"] > 0


@pytest.mark.parametrize("change, message", [
    (dict(medium=dict(sigma_b=1.0, epsilon=0.1)), "medium.g: required for weight: physical"),
    (dict(solver="generation", medium=dict(sigma_b=1.0, g=0.9, epsilon=0.0)), "medium.epsilon: 0 needs solver: forward"),
    (dict(solver="generation", medium=dict(sigma_b=1.0, g=0.9, epsilon=0.1)), "receiver.direction: integrate needs solver: forward"),
    (dict(weight="fpi-rt", medium=dict(sigma_b=1.0, epsilon=0.1)), "solver: forward needs weight: physical"),
    (dict(solver="perturbation"), "does not take weight: physical"),
    (dict(sweep=dict(receiver_angle_deg=[0.0, 90.0])), "sweep.receiver_angle_deg"),
    (dict(medium=dict(sigma_b=1.0, g=1.0)), "medium.g: must be < 1"),
    (dict(placement="trapezoid", medium=dict(sigma_b=1.0, g=0.9, epsilon=0.1)), "placement: trapezoid"),
])
def test_physical_configs_refuse_what_they_cannot_mean(change, message):
    cfg = physical("integrate", 0.0)
    cfg.update(change)
    with pytest.raises(UserError, match=message.replace("(", r"\(").replace(")", r"\)")):
        parse_solve_config(cfg)


def test_other_weights_refuse_physical_keys_and_epsilon_zero():
    with pytest.raises(UserError, match="medium.g: is for weight: physical"):
        parse_solve_config(dict(arclength=12.0, medium=dict(g=0.9)))
    with pytest.raises(UserError, match="medium.epsilon: must be >= 1e-05"):
        parse_solve_config(dict(arclength=12.0, medium=dict(epsilon=0.0)))
    assert parse_solve_config(dict(weight="physical", arclength=12.0,
                                   medium=dict(g=0.9, epsilon=0.0))).solver == "forward"
