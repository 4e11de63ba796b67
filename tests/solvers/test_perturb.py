"""solver: perturbation — crankshaft chains on the device against their numpy mirror,
the constraints after 1e5 moves, invariance of the uniform measure (χ² of a tangent's
e_0 against the exact law), chain mean × K_M against generation (measure) for FPI-SW,
reproducibility, and the chain config block.

Standard errors of chain estimates come from the spread between independent chains
(each chain one batch of batch means), so autocorrelation along a chain is accounted
for; the comparisons below also require ≥ 100 effective chains and paths, so that both
error bars can be trusted."""
import math

import numpy as np
import pytest

from tests.helpers import first_bc, make_config
from fpi_cl import solve
from fpi_cl.analytic.random_flight import log_normaliser
from fpi_cl.errors import UserError
from fpi_cl.solvers.perturbation import ChainPlan, PerturbationSolver, attenuation_setup, chain_plan
from fpi_cl.studies.perturbation import chi_square, e0_axis, e0_bin_probabilities, smooth_seed_steps
from fpi_cl.reference import perturb as ref
from fpi_cl.model.weights import joint_log_weight_fn

Z_MAX = 4.0
OBLIQUE = dict(source=dict(position=[0, 0, 0], direction=[0.96, 0.28, 0.0]),
               receiver=dict(position=[6, 3, -2], direction=[0.0, 0.6, 0.8]))
C3 = dict(medium=dict(sigma_a=0.0, sigma_b=0.1, mu=1.0, epsilon=0.075))


def chain_config(**keys):
    return make_config(solver="perturbation", **keys)


def run_set(solver, bc, chains, plan, seed, launch=None):
    solver.launch_moves = launch
    cs = solver.chain_set(bc, 0, chains, seed)
    cs.seed_chains()
    solver.run_set(cs, plan)
    return cs


# --- the kernel against its numpy mirror ----------------------------------------------

@pytest.mark.opencl
@pytest.mark.parametrize("lanes", [None, 1], ids=["device-lanes", "one-lane"])
def test_kernel_chains_equal_reference_in_double(device, lanes):
    """Same draws, same blocks, same rotations, re-projection and records: after 320
    moves (odd launch sizes, so launches start at odd moves) states and log-weights agree
    to rounding. The one-lane build is what GPUs run; the lanes' blocks differ, so this
    also checks the per-lane masks."""
    cfg = chain_config(weight="fpi-rt", segments=10, precision="double", **OBLIQUE)
    bc = first_bc(cfg)
    plan = ChainPlan(40, 30, 20, 10, 50)
    solver = PerturbationSolver(cfg, device, lanes=lanes)
    cs = run_set(solver, bc, 40, plan, seed=5, launch=37)
    ws = attenuation_setup(cfg, bc)
    want = ref.run_chains(bc, np.arange(40), 5, plan.moves_per_chain, joint_log_weight_fn(cfg, ws),
                          burn_in=20, thinning=10, reproject_every=50,
                          refresh_every=plan.refresh_every, precision="double")
    assert cs.seed_ok().all() and want["seed_ok"].all()
    assert np.abs(cs.steps() - want["steps"]).max() <= 1e-10
    assert np.abs(cs.log_weights() - want["log_weight"]).max() <= 1e-9
    got = cs.records()
    assert np.array_equal(got[:, 0], want["records"][:, 0])          # exponents
    assert np.allclose(got[:, 1:], want["records"][:, 1:], rtol=1e-9, atol=0)


@pytest.mark.opencl
def test_tempered_moves_equal_reference(device):
    """The Metropolis variant (annealed importance sampling) keeps or rejects the same
    moves as its mirror."""
    cfg = chain_config(weight="fpi-rt", segments=9, precision="double", **OBLIQUE)
    bc = first_bc(cfg)
    solver = PerturbationSolver(cfg, device)
    plan = ChainPlan(24, 1, 1 << 40, 1, 0)
    cs = solver.chain_set(bc, 0, 24, 3)
    cs.seed_chains()
    cs.advance(13, plan, beta=0.3)
    cs.advance(50, plan, beta=0.3)
    want = ref.run_chains(bc, np.arange(24), 3, 63, joint_log_weight_fn(cfg, attenuation_setup(cfg, bc)),
                          burn_in=1 << 40, precision="double", beta=0.3)
    assert np.abs(cs.steps() - want["steps"]).max() <= 1e-10
    moved = np.abs(want["steps"] - ref.seed_chains(np.arange(24), bc.q, bc.n_free, 3, "double")[0]).max(axis=(1, 2))
    assert (moved > 0).all()


@pytest.mark.opencl
def test_float_chains_track_reference(device):
    cfg = chain_config(weight="fpi-rt", segments=12, precision="float", **OBLIQUE)
    bc = first_bc(cfg)
    plan = ChainPlan(32, 20, 0, 5, 25)
    cs = run_set(PerturbationSolver(cfg, device), bc, 32, plan, seed=2)
    want = ref.run_chains(bc, np.arange(32), 2, plan.moves_per_chain,
                          joint_log_weight_fn(cfg, attenuation_setup(cfg, bc)), thinning=5,
                          reproject_every=25, refresh_every=25, precision="float")
    assert np.abs(cs.steps() - want["steps"]).max() <= 1e-3
    assert np.abs(cs.log_weights() - want["log_weight"]).max() <= 1e-2 * bc.segments


def test_block_choice_covers_every_pair_uniformly():
    """The block index is floor(top · P / 2^32): every pair a < b appears, equally often."""
    n_free = 7
    u = (np.arange(1, 1 << 16) * (1 << 8) + 1) * 2.0 ** -24          # float draws, evenly spread
    first, end = ref.move_block(u, n_free, "float")
    assert (first >= 0).all() and (end <= n_free).all() and (end - first >= 2).all()
    pairs = np.unique(first * 100 + end, return_counts=True)[1]
    assert pairs.size == n_free * (n_free - 1) // 2
    assert pairs.max() - pairs.min() <= 1


# --- constraints -------------------------------------------------------------------------

@pytest.mark.opencl
@pytest.mark.parametrize("precision, length_tol, end_tol", [("float", 1e-5, 2e-5), ("double", 1e-12, 1e-11)])
def test_every_chain_state_meets_the_constraints_after_1e5_moves(device, precision, length_tol, end_tol):
    """1e5 + 37 moves (the last re-projection 37 moves back): every chain's segments have
    length Δs and its ends are x_S, x_S + Δs ω_S, x_R - Δs ω_R, x_R, to float precision."""
    cfg = chain_config(weight="fpi-rt", segments=18, precision=precision, **OBLIQUE)
    bc = first_bc(cfg)
    moves = 100_037
    plan = ChainPlan(64, 1, moves, 1, 100)
    solver = PerturbationSolver(cfg, device)
    cs = solver.chain_set(bc, 0, 64, 11)
    cs.seed_chains()
    for target in (20_011, 50_000, moves):          # states along the way, too
        cs.advance(target - cs.moves_done, plan)
        steps = cs.steps()
        assert cs.seed_ok().all()
        assert np.abs(np.linalg.norm(steps, axis=2) - 1.0).max() <= length_tol
        assert np.linalg.norm(steps.sum(axis=1) - bc.q, axis=1).max() <= end_tol * bc.n_free
    world = bc.world_points(np.concatenate([np.zeros((64, 1, 3)), np.cumsum(steps, axis=1)], axis=1))
    lengths = np.linalg.norm(np.diff(world, axis=1), axis=2)
    assert np.abs(lengths / bc.ds - 1.0).max() <= length_tol * bc.n_free
    xr, wr = np.array(bc.receiver_position), np.array(bc.receiver_direction)
    assert np.abs(world[:, -2] - (xr - bc.ds * wr)).max() <= end_tol * bc.n_free * bc.ds
    assert np.isfinite(cs.log_weights()).all()


def test_reprojection_restores_unit_steps_and_their_sum():
    bc = first_bc(chain_config(segments=30, **OBLIQUE))
    steps, _ = ref.seed_chains(np.arange(8), bc.q, bc.n_free, 1, "double")
    rng = np.random.default_rng(0)
    noisy = steps + 1e-4 * rng.standard_normal(steps.shape)
    ref.reproject(noisy, bc.q)
    assert np.abs(np.linalg.norm(noisy, axis=2) - 1.0).max() <= 1e-14
    assert np.abs(noisy.sum(axis=1) - bc.q).max() <= 1e-11
    assert np.abs(noisy - steps).max() <= 1e-3                      # a small correction


# --- the uniform measure is invariant ---------------------------------------------------

def _e0_chi_square(steps, bc, edges):
    axis = e0_axis(bc)
    count = steps.shape[0]
    e0 = (steps @ axis)[np.arange(count), np.arange(count) % bc.n_free]   # one step per chain
    counts, _ = np.histogram(e0, bins=edges)
    return chi_square(counts, e0_bin_probabilities(bc.n_free, float(np.linalg.norm(bc.q)), edges))


@pytest.mark.opencl
def test_chains_reach_and_keep_the_uniform_measure(device):
    """Seeds from the dissertation's midpoint recipe are far from uniform (the χ² test
    rejects them: it has power); after 2000 crankshaft moves the e_0 of one step per chain
    (4096 independent chains) follows the exact law of eq. C.1-C.2."""
    cfg = chain_config(weight="unit", segments=10, estimator="uniform", midpoint="dissertation",
                       precision="float", **C3)
    bc = first_bc(cfg)
    edges = np.linspace(-1.0, 1.0, 21)
    cs = PerturbationSolver(cfg, device).chain_set(bc, 0, 4096, 3)
    cs.seed_chains()
    assert cs.seed_ok().all()
    _, _, p_seed = _e0_chi_square(cs.steps(), bc, edges)
    assert p_seed < 1e-6
    cs.advance(2000, ChainPlan(4096, 1, 1 << 40, 1, 100))
    stat, dof, p = _e0_chi_square(cs.steps(), bc, edges)
    assert p > 1e-3, f"chi2 {stat:.1f} on {dof} dof"


def test_mirror_from_one_smooth_path_reaches_the_uniform_measure():
    """The numpy mirror, every chain from the same smooth S-curve: after 400 moves one
    step per chain follows the exact e_0 law (the move alone does it, no seed helps)."""
    bc = first_bc(chain_config(weight="unit", segments=8, **C3))
    chains = 2000
    out = ref.run_chains(bc, np.arange(chains), 7, 400, None, reproject_every=100,
                         precision="double", steps=np.broadcast_to(smooth_seed_steps(bc), (chains, bc.n_free, 3)))
    stat, dof, p = _e0_chi_square(out["steps"], bc, np.linspace(-1.0, 1.0, 21))
    assert p > 1e-3, f"chi2 {stat:.1f} on {dof} dof"


# --- estimates ----------------------------------------------------------------------------

@pytest.mark.opencl
@pytest.mark.parametrize("segments", [6, 10])
def test_chain_mean_times_normaliser_agrees_with_generation_fpi_sw(device, segments):
    gen = solve(make_config(weight="fpi-sw", segments=segments, paths=1 << 19, seed=3), device=device)[0]
    cfg = chain_config(weight="fpi-sw", segments=segments, paths=1 << 20, seed=4,
                       chain=dict(length=512, burn_in=500))
    r = solve(cfg, device=device)[0]
    assert gen.ess >= 100 and r.ess >= 100, (gen.ess, r.ess)
    assert r.extra["chains"] == 2048 and r.paths == 1 << 20
    v_gen, v_chain = 10.0 ** gen.log10, 10.0 ** r.log10
    z = (v_chain - v_gen) / math.hypot(r.rel_stderr * v_chain, gen.rel_stderr * v_gen)
    assert abs(z) <= Z_MAX, f"z = {z:.2f}: chain {r.value} ± {r.rel_stderr:.2%}, generation {gen.value}"


@pytest.mark.opencl
def test_value_is_chain_mean_times_the_normaliser(device):
    cfg = chain_config(weight="fpi-rt", segments=8, paths=40_000, chain=dict(length=1000, burn_in=100))
    r = solve(cfg, device=device)[0]
    bc = first_bc(cfg)
    assert abs(r.log10 - (r.extra["chain_mean_log10"] + r.extra["log10_normaliser"])) <= 1e-9
    assert abs(r.extra["log10_normaliser"] - log_normaliser(bc) / math.log(10)) <= 1e-12
    assert r.paths == r.extra["chains"] * r.extra["states_per_chain"] == 40_000
    assert r.valid_fraction == 1.0 and r.feasible


@pytest.mark.opencl
def test_unit_weight_gives_the_normaliser_exactly(device):
    """W ≡ 1: every state weighs 1, so the value is K_M itself with zero spread."""
    cfg = chain_config(weight="unit", segments=12, paths=8192, chain=dict(length=256, burn_in=10))
    r = solve(cfg, device=device)[0]
    assert abs(r.log10 - log_normaliser(first_bc(cfg)) / math.log(10)) <= 1e-12
    assert r.rel_stderr == 0.0 and r.extra["chain_mean"] == "1.0000e+0"


@pytest.mark.opencl
def test_identical_bits_for_any_launch_size_and_grouping(device):
    cfg = chain_config(weight="fpi-rt", segments=14, paths=30_000, seed=8,
                       chain=dict(length=700, burn_in=33, thinning=3, reproject_every=40))
    bc = first_bc(cfg)
    runs = []
    for launch, per_set in [(None, None), (5, 16), (64, 32), (1001, None)]:
        solver = PerturbationSolver(cfg, device)
        solver.launch_moves, solver.max_chains_per_set = launch, per_set
        r = solver.run(bc, cfg.paths, cfg.seed)
        runs.append((r.value, r.log10, r.rel_stderr, r.ess, r.paths, r.extra["state_ess"]))
    assert all(run == runs[0] for run in runs[1:])


@pytest.mark.opencl
def test_seed_changes_the_numbers_and_repeats_them(device):
    cfg = chain_config(weight="fpi-rt", segments=9, paths=5000, chain=dict(length=500, burn_in=20))
    a, b = solve(cfg, device=device, seed=1)[0], solve(cfg, device=device, seed=2)[0]
    again = solve(cfg, device=device, seed=1)[0]
    assert a.log10 != b.log10 and a.log10 == again.log10


@pytest.mark.opencl
def test_infeasible_condition_is_zero(device):
    r = solve(chain_config(segments=8, arclength=5.0, paths=1000), device=device)[0]
    assert not r.feasible and r.value == "0"


@pytest.mark.opencl
def test_short_runs_warn(device):
    r = solve(chain_config(weight="fpi-sw", segments=8, paths=300, chain=dict(length=1000)), device=device)[0]
    assert r.extra["chains"] == 1 and "one chain" in r.warning


# --- the chain block ----------------------------------------------------------------------

def test_chain_block_defaults_and_plan():
    cfg = chain_config(chain=dict(length=1e3, burn_in=0))
    assert (cfg.chain.length, cfg.chain.burn_in, cfg.chain.thinning, cfg.chain.reproject_every) == (1000, 0, 1, 100)
    plan = chain_plan(2500, cfg.chain)
    assert (plan.chains, plan.states_per_chain, plan.moves_per_chain) == (3, 834, 834)
    assert chain_config().chain is None and chain_plan(10, None).burn_in == 1000


@pytest.mark.parametrize("chain, words", [
    (dict(length=0), "chain.length"), (dict(burn_in=-1), "chain.burn_in"),
    (dict(thinning=1.5), "chain.thinning"), (dict(lenght=10), "unknown key"),
    (dict(length="1e3"), "chain.length: must be an integer, not text"),
])
def test_bad_chain_block_names_the_key(chain, words):
    with pytest.raises(UserError, match=words.replace(".", r"\.")):
        chain_config(chain=chain)


def test_too_many_moves_per_chain_is_a_clear_error():
    cfg = chain_config(chain=dict(length=10, thinning=1 << 30, burn_in=1 << 30))
    with pytest.raises(UserError, match="random-number counter"):
        chain_plan(100, cfg.chain)
