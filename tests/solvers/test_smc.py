"""solver: smc — the host steps (temperature search, systematic resampling) against their
definitions, the small-angle shared-block moves on the device against their numpy
mirror, a χ² test of the tempered moves' draws against W^β μ, the estimate against exact
answers (W ≡ 1 → K_M; FPI-SW at M = 5, 6 against quadrature) and reproducibility.

Standard errors of SMC come from the spread of independent runs' Ẑ; the comparisons
allow Z_MAX of them plus the reference's own error."""
import math

import numpy as np
import pytest

from tests.helpers import first_bc, make_config
from fpi_cl import solve
from fpi_cl.analytic.fpi_sw_reference import fpi_sw_reference
from fpi_cl.analytic.random_flight import log_normaliser
from fpi_cl.errors import UserError
from fpi_cl.model.weights import joint_log_weight_fn, sw_alpha
from fpi_cl.reference import perturb as ref
from fpi_cl.reference.paths import generate_paths
from fpi_cl.solvers import smc
from fpi_cl.solvers.perturbation import ChainPlan, PerturbationSolver, attenuation_setup

Z_MAX = 4.0
OBLIQUE = dict(source=dict(position=[0, 0, 0], direction=[0.96, 0.28, 0.0]),
               receiver=dict(position=[6, 3, -2], direction=[0.0, 0.6, 0.8]))
SMALL = dict(particles=256, runs=8, check_runs=0, moves_per_temperature=100, burn_in=200)


def smc_config(smc_keys=None, **keys):
    return make_config(solver="smc", smc={**SMALL, **(smc_keys or {})}, **keys)


# --- host steps ---------------------------------------------------------------------------

def test_next_temperature_meets_the_ess_fraction():
    rng = np.random.default_rng(3)
    lw = rng.normal(-50.0, 20.0, 4096)
    beta = smc.next_temperature(lw, 0.2, 0.7)
    assert 0.2 < beta < 1.0
    assert abs(smc.ess_fraction((beta - 0.2) * lw) - 0.7) < 1e-9
    # a flat weight goes straight to 1
    assert smc.next_temperature(np.full(100, -3.0), 0.5, 0.7) == 1.0


def test_systematic_resampling_counts_are_floor_or_ceil_of_the_expectation():
    rng = np.random.default_rng(8)
    log_w = rng.normal(0.0, 2.0, 1000)
    w = np.exp(log_w - log_w.max())
    expected = 1000 * w / w.sum()
    for u in (1e-9, 0.37, 0.999999):
        counts = np.bincount(smc.systematic_resample(log_w, u), minlength=1000)
        assert counts.sum() == 1000
        assert np.all(counts >= np.floor(expected) - 1) and np.all(counts <= np.ceil(expected) + 1)
        assert np.abs(counts - expected).max() < 1.0 + 1e-9


def test_resampling_uniform_is_fixed_by_seed_run_and_temperature():
    a = smc.resampling_uniform(5, 2, 7)
    assert a == smc.resampling_uniform(5, 2, 7)
    assert len({a, smc.resampling_uniform(6, 2, 7), smc.resampling_uniform(5, 3, 7),
                smc.resampling_uniform(5, 2, 8)}) == 4
    assert 0.0 <= a < 1.0


def test_runs_average_in_z_not_log_z():
    est = smc.runs_estimate([math.log(1.0), math.log(3.0)])
    assert abs(10 ** est.log10 - 2.0) < 1e-12
    assert abs(est.rel_stderr - (math.sqrt(2.0) / math.sqrt(2.0)) / 2.0) < 1e-12


# --- the device moves against their mirror ----------------------------------------------

@pytest.mark.opencl
@pytest.mark.parametrize("lanes", [None, 1], ids=["device-lanes", "one-lane"])
def test_small_angle_shared_block_moves_equal_reference(device, lanes):
    """Tempered small-angle moves with shared blocks, in two launches (the second starts
    at an odd move): same blocks, angles, acceptances and states as the numpy mirror."""
    cfg = make_config(solver="smc", weight="fpi-rt", segments=10, precision="double", **OBLIQUE)
    bc = first_bc(cfg)
    solver = PerturbationSolver(cfg, device, lanes=lanes)
    ws = attenuation_setup(cfg, bc)
    plan = ChainPlan(40, 1, 1 << 40, 1, 0)
    cs = solver.chain_set(bc, 16, 40, 3, ws)
    cs.seed_chains()
    k1 = cs.advance(13, plan, beta=0.4, turn_scale=0.2, count_accepted=True, shared_blocks=True)
    k2 = cs.advance(50, plan, beta=0.4, turn_scale=0.2, count_accepted=True, shared_blocks=True)
    want = ref.run_chains(bc, np.arange(16, 56), 3, 63, joint_log_weight_fn(cfg, ws),
                          burn_in=1 << 40, precision="double", beta=0.4, turn_scale=0.2,
                          shared_blocks=True)
    assert np.abs(cs.steps() - want["steps"]).max() <= 1e-10
    assert np.abs(cs.log_weights() - want["log_weight"]).max() <= 1e-9
    assert np.array_equal(k1 + k2, want["accepted"])
    assert 0 < want["accepted"].sum() < 40 * 63        # some moves kept, some refused


@pytest.mark.opencl
def test_resample_copies_paths_and_weights_bit_for_bit(device):
    cfg = make_config(solver="smc", weight="fpi-rt", segments=9, **OBLIQUE)
    bc = first_bc(cfg)
    cs = PerturbationSolver(cfg, device).chain_set(bc, 0, 20, 1)
    cs.seed_chains()
    steps, lw = cs.steps(), cs.log_weights()
    anc = np.array([3] * 10 + list(range(10)))
    cs.resample(anc)
    assert np.array_equal(cs.steps(), steps[anc])
    assert np.array_equal(cs.log_weights(), lw[anc])


# --- χ² of the tempered sampler's draws against W^β μ ------------------------------------

def _first_turn_cos(steps, omega_s):
    return steps[:, 0, :] @ np.asarray(omega_s)


def _target_bin_masses(cfg, bc, beta, edges, samples=400_000):
    """Bin masses of cos(first turn) under W^β μ from generated paths weighted by
    F W^β (F = μ density / proposal density): an importance-sampling truth independent of
    the chains, with its own variance per bin."""
    _, steps, log_f, valid = generate_paths(np.arange(samples), bc.q, bc.n_free, 11, 0, "double")
    lw = ref.chain_log_weight(steps, bc.source_direction, bc.receiver_direction,
                              joint_log_weight_fn(cfg, attenuation_setup(cfg, bc)))
    log_iw = np.where(valid, log_f + beta * lw, -np.inf)
    w = np.exp(log_iw - log_iw.max())
    idx = np.clip(np.digitize(_first_turn_cos(steps, bc.source_direction), edges) - 1, 0, len(edges) - 2)
    per_bin = np.bincount(idx, weights=w, minlength=len(edges) - 1)
    total = w.sum()
    p = per_bin / total
    # delta-method variance of a ratio estimate per bin
    var = np.array([np.sum((w * ((idx == b) - p[b])) ** 2) for b in range(len(p))]) / total ** 2
    return p, var


@pytest.mark.opencl
def test_tempered_moves_sample_the_tempered_target(device):
    """2048 chains, 3000 tempered small-angle moves at β = 0.5 after 500 plain ones
    (M = 6, FPI-RT with ε = 0.3): the chains' final cos(ω_S·β_0) against its law under
    W^β μ (χ², the truth's own variance included); the law at β = 0.1 is rejected."""
    from scipy.stats import chi2
    cfg = make_config(solver="smc", weight="fpi-rt", segments=6, precision="double", arclength=12.0,
                      medium=dict(sigma_a=0.004, sigma_b=0.5, mu=1.0, epsilon=0.3))
    bc = first_bc(cfg)
    solver = PerturbationSolver(cfg, device)
    cs = solver.chain_set(bc, 0, 2048, 7)
    cs.seed_chains()
    plan = ChainPlan(2048, 1, 1 << 40, 1, 100)
    cs.advance(500, plan)
    cs.advance(3000, plan, beta=0.5, turn_scale=0.5, shared_blocks=True)
    x = _first_turn_cos(cs.steps(), bc.source_direction)
    edges = np.quantile(x, np.linspace(0.0, 1.0, 13))
    edges[0], edges[-1] = -1.0, 1.0
    counts = np.histogram(x, edges)[0]
    n = counts.sum()
    for beta, should_pass in ((0.5, True), (0.1, False)):
        p, var = _target_bin_masses(cfg, bc, beta, edges)
        stat = float(np.sum((counts - n * p) ** 2 / (n * p + n * n * var)))
        p_value = chi2.sf(stat, len(p) - 1)
        assert (p_value > 1e-3) == should_pass, (beta, stat, p_value)


# --- estimates against exact answers ------------------------------------------------------

@pytest.mark.opencl
def test_unit_weight_gives_the_random_flight_normaliser_exactly(device):
    cfg = smc_config(weight="unit", segments=12, **OBLIQUE)
    r = solve(cfg, device=device)[0]
    want = log_normaliser(first_bc(cfg)) / math.log(10)
    assert abs(r.log10 - want) < 1e-9
    assert r.rel_stderr == 0.0
    assert all(t == [1.0] for t in r.extra["betas"])


@pytest.mark.opencl
@pytest.mark.parametrize("segments,arclength,angle", [(5, 12.0, 0.0), (5, 15.0, 90.0),
                                                      (6, 12.0, 45.0), (6, 18.0, 135.0)])
def test_fpi_sw_agrees_with_quadrature(device, segments, arclength, angle):
    cfg = smc_config(weight="fpi-sw", segments=segments, precision="double",
                     arclength=None, sweep=dict(arclength=[arclength], receiver_angle_deg=[angle]))
    bc = first_bc(cfg)
    truth = fpi_sw_reference(bc, sw_alpha(cfg.medium.sigma_b, cfg.medium.mu, bc.ds))
    r = solve(cfg, device=device)[0]
    assert r.warning is None, r.warning
    diff = (r.log10 * math.log(10) - truth.log_value)
    se = math.hypot(r.rel_stderr, truth.log_error)
    assert abs(math.expm1(diff)) < Z_MAX * se + 1e-12, (r.log10, truth.log_value / math.log(10), r.rel_stderr)
    assert r.rel_stderr < 0.1


@pytest.mark.opencl
def test_the_same_bits_for_any_lane_count_and_run_order(device):
    cfg = smc_config(weight="fpi-rt", segments=8, smc_keys=dict(runs=3, check_runs=1, particles=64))
    a = solve(cfg, device=device)[0]
    b = smc.SmcSolver(cfg, device, lanes=1).run(first_bc(cfg), cfg.paths, cfg.seed)
    assert a.value == b.value and a.extra["run_log10"] == b.extra["run_log10"]
    assert a.extra["betas"] == b.extra["betas"]
    assert a.extra["check_run_log10"] == b.extra["check_run_log10"]
    c = solve(cfg.model_copy(update={"seed": 2}), device=device)[0]
    assert c.extra["run_log10"] != a.extra["run_log10"]


@pytest.mark.opencl
def test_result_reports_runs_temperatures_and_stability(device):
    cfg = smc_config(weight="fpi-rt", segments=8, smc_keys=dict(runs=4, check_runs=1, particles=64))
    ticks = []
    r = solve(cfg, device=device, progress=ticks.append)[0]
    assert sum(ticks) == cfg.paths and len(ticks) > 1        # the bar fills, run by run
    assert r.paths == 4 * 64
    assert len(r.extra["run_log10"]) == 4 and len(r.extra["check_run_log10"]) == 1
    assert r.extra["check_particles"] == 256
    assert all(b[-1] == 1.0 and all(np.diff(b) > 0) for b in r.extra["betas"])
    assert r.extra["stability_z"] is not None
    assert 0.0 < r.extra["mean_acceptance"] < 1.0


def test_smc_config_block_is_checked():
    with pytest.raises(UserError, match="smc.cess"):
        from fpi_cl.config.solve import parse_solve_config
        parse_solve_config({"solver": "smc", "arclength": 12, "smc": {"cess": 1.5}})
    with pytest.raises(UserError, match="smc.bogus"):
        from fpi_cl.config.solve import parse_solve_config
        parse_solve_config({"solver": "smc", "arclength": 12, "smc": {"bogus": 1}})


def test_default_solver_rule():
    """No `solver:` key: smc for FPI-RT (unbiased estimator) from SMC_DEFAULT_FROM_SEGMENTS
    on, generation otherwise; paths then counts smc's samples (particles × runs)."""
    from fpi_cl.config.solve import SMC_DEFAULT_FROM_SEGMENTS, parse_solve_config
    base = {"arclength": 12}
    m = SMC_DEFAULT_FROM_SEGMENTS
    assert parse_solve_config({**base, "segments": m}).solver == "smc"
    assert parse_solve_config({**base, "segments": m - 1}).solver == "generation"
    assert parse_solve_config({**base, "segments": 66, "weight": "fpi-sw"}).solver == "generation"
    assert parse_solve_config({**base, "segments": 66, "estimator": "uniform"}).solver == "generation"
    assert parse_solve_config({**base, "segments": 66, "solver": "generation"}).solver == "generation"
    cfg = parse_solve_config({**base, "segments": 66, "smc": {"runs": 4}})
    assert cfg.paths == 4 * 1024
    assert parse_solve_config({**base, "segments": 66, "paths": 4096}).paths == 4096


@pytest.mark.slow
@pytest.mark.study
@pytest.mark.opencl
def test_m18_agrees_with_the_annealing_reference(device):
    """M = 18, FPI-RT, where generation is already decades low: smc against annealed
    importance sampling (a different estimator on the same moves: one long fixed schedule,
    no resampling) within 4 standard errors."""
    from fpi_cl.studies.perturbation import annealed_estimate
    cfg = make_config(solver="smc", weight="fpi-rt", segments=18, seed=3,
                      medium=dict(sigma_a=0.0, sigma_b=0.1, mu=1.0, epsilon=0.075),
                      smc=dict(particles=512, runs=8, check_runs=0, moves_per_temperature=300, cess=0.9))
    r = solve(cfg, device=device)[0]
    a = annealed_estimate(cfg.model_copy(update={"solver": "perturbation"}), device, chains=2048,
                          temperatures=600 * 18, moves=2)
    assert r.warning is None, r.warning
    v, v_a = 10 ** r.log10, 10 ** a["log10"]
    z = (v - v_a) / math.hypot(r.rel_stderr * v, a["rel_stderr"] * v_a)
    assert abs(z) <= Z_MAX, (z, r.log10, r.rel_stderr, a)
    assert r.rel_stderr < 0.1


@pytest.mark.opencl
def test_pilot_schedule_is_replayed_by_every_run(device):
    """schedule: pilot — the counted runs use the pilot's temperatures (unbiased Ẑ for a
    fixed schedule); adaptive — each run finds its own."""
    keys = dict(runs=3, check_runs=1, particles=64)
    r = solve(smc_config(weight="fpi-rt", segments=8, smc_keys=keys), device=device)[0]
    assert r.extra["schedule"] == "pilot" and r.extra["pilot_log10"] is not None
    assert all(b == r.extra["betas"][0] for b in r.extra["betas"])
    a = solve(smc_config(weight="fpi-rt", segments=8, smc_keys={**keys, "schedule": "adaptive"}),
              device=device)[0]
    assert a.extra["schedule"] == "adaptive" and a.extra["pilot_log10"] is None
    assert len({tuple(b) for b in a.extra["betas"]}) > 1


@pytest.mark.opencl
@pytest.mark.parametrize("segments,arclength,angle", [(5, 12.0, 0.0), (5, 16.0, 90.0), (6, 12.0, 0.0)])
def test_fpi_rt_agrees_with_quadrature(device, segments, arclength, angle):
    """FPI-RT with the dissertation's ε = 0.075 against the deterministic quadrature of
    fpi_cl/analytic/fpi_rt_reference.py."""
    from fpi_cl.analytic.fpi_rt_reference import fpi_rt_reference
    cfg = smc_config(weight="fpi-rt", segments=segments, precision="double", arclength=None,
                     sweep=dict(arclength=[arclength], receiver_angle_deg=[angle]),
                     smc_keys=dict(moves_per_temperature=300, cess=0.9))
    bc = first_bc(cfg)
    truth = fpi_rt_reference(bc, cfg.medium)
    r = solve(cfg, device=device)[0]
    assert r.warning is None, r.warning
    diff = r.log10 * math.log(10) - truth.log_value
    se = math.hypot(r.rel_stderr, truth.log_error)
    assert abs(math.expm1(diff)) < Z_MAX * se, (r.log10, truth.log_value / math.log(10), r.rel_stderr)
    assert r.rel_stderr < 0.15
