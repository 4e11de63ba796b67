"""solver: perturbation (docs/method.md §5, dissertation ch. 4): crankshaft Markov chains on OpenCL.

Each lane of each work-item runs its own chain (kernels/perturb.cl): seeded with a
generated path, it makes `burn_in` crankshaft moves, then records `length` states, one
every `thinning` moves, re-projecting onto the constraints every `reproject_every` moves.
The moves leave the constrained measure μ_N^q invariant, so the chain mean of W
estimates G_M / K_M, with K_M = Δs^-3 (4π)^N p_N(|q|) the random-flight normaliser:
`value` is the chain mean × K_M (comparable with `generation` under `estimator: measure`),
and the raw chain mean is the extra key `chain_mean`.

Statistics: chains are independent, so the standard error comes from the spread of the
chains' means (each chain is one batch of batch means), which accounts for the
autocorrelation along chains. `ess` is the effective number of chains,
(Σ S_c)² / Σ S_c² over the chains' weight sums S_c; `state_ess` is the same over single
states (it ignores autocorrelation), and `tau_int` the integrated autocorrelation time of
W implied by the two spreads.

Reproducibility: chain c's draws are Philox counter (c, ·, ·, stream 1), its seed is
generated path c (stream 0); each chain's record sums its states in order and the host
merges the chain records along the canonical pairwise tree over chain indices, so the
numbers depend on the config and seed only, not on launch sizes or how chains are grouped.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from fpi_cl.model import records as logsum
from fpi_cl.analytic.random_flight import log_normaliser
from fpi_cl.config.solve import Chain, SolveConfig
from fpi_cl.errors import UserError
from fpi_cl.model.geometry import BoundaryCondition
from fpi_cl.device.host import AdaptiveSize
from fpi_cl.solvers.generation import SolverHost
from fpi_cl.solvers.result import Result, skip_infeasible
from fpi_cl.model.weights import WeightSetup, weight_setup

MAX_MOVES = (1 << 31) - 1          # a chain's draw blocks must fit the 32-bit counter word
MAX_SEGMENTS = 4096                # the block index is exact in float up to here
REFRESH_WITHOUT_REPROJECTION = 64  # log W recomputed from the geometry this often anyway
STATE_BYTES = 256 << 20            # chains held on the device at once (more run in groups)
FIRST_LAUNCH_MOVES = 16
MAX_LAUNCH_MOVES = 1 << 24


@dataclass(frozen=True)
class ChainPlan:
    chains: int
    states_per_chain: int
    burn_in: int
    thinning: int
    reproject_every: int

    @property
    def moves_per_chain(self) -> int:
        return self.burn_in + self.states_per_chain * self.thinning

    @property
    def record_end(self) -> int:
        return self.moves_per_chain

    @property
    def states(self) -> int:
        return self.chains * self.states_per_chain

    @property
    def refresh_every(self) -> int:
        return self.reproject_every or REFRESH_WITHOUT_REPROJECTION


def chain_plan(paths: int, chain: Optional[Chain]) -> ChainPlan:
    """`paths` chain states in ceil(paths / length) chains of equal length."""
    chain = chain or Chain()
    chains = -(-paths // chain.length)
    per_chain = -(-paths // chains)
    plan = ChainPlan(chains, per_chain, chain.burn_in, chain.thinning, chain.reproject_every)
    if plan.moves_per_chain > MAX_MOVES:
        raise UserError(f"chain: burn_in + length × thinning = {plan.moves_per_chain} moves "
                        f"per chain; at most {MAX_MOVES} fit the random-number counter")
    return plan


def attenuation_setup(config: SolveConfig, bc: BoundaryCondition) -> WeightSetup:
    """The weight build with only the path weight's constant factor (e^{-σ_t S} for
    FPI-RT) as log_scale: the chain estimates the mean of W, not of a measure estimate."""
    return weight_setup(config.model_copy(update={"estimator": "uniform"}), bc)


def chain_inputs(config: SolveConfig, chain: Optional[Chain], bc: BoundaryCondition,
                 paths: int) -> tuple[ChainPlan, WeightSetup]:
    """What a chain solver's run starts from: the plan of `paths` states and the weights."""
    return chain_plan(paths, chain), attenuation_setup(config, bc)


class ChainSet:
    """`count` consecutive chains from `first_chain` (a multiple of the lanes) on the
    device: their steps, log-weights and records, advanced by launches of moves."""

    def __init__(self, solver: "PerturbationSolver", bc: BoundaryCondition, ws: WeightSetup,
                 first_chain: int, count: int, seed: int):
        cl = solver.cl
        self.solver, self.bc, self.ws, self.cl = solver, bc, ws, cl
        self.first_chain, self.count, self.seed = first_chain, count, seed
        lanes = solver.lanes
        self.items = -(-count // lanes)
        self.pad = self.items * lanes
        self.n_free = bc.n_free
        real = solver.real
        host = solver.host
        self.state = host.buffer(self.pad * self.n_free * 3 * np.dtype(real).itemsize)
        self.log_weight = host.buffer(self.pad * np.dtype(real).itemsize)
        self.records_buf = host.buffer(self.pad * logsum.WORDS * 8)
        self.ok_buf = host.buffer(self.pad * 4)
        self.weight_args = solver.weight_args(ws)
        self.moves_done = 0
        self._ok = None

    def _launch(self, name, **args):
        k = self.solver.kernel(self.ws, name)
        local = self.solver.local_size
        items = -(-self.items // local) * local     # kernels return early past the chains
        return k(items, local, chains_pad=self.pad, **self.weight_args, state=self.state,
                 log_weight=self.log_weight, records=self.records_buf, **args)

    def seed_chains(self) -> None:
        self._launch("perturb_seed", first_chain=self.first_chain,
                     **self.solver.bc_args(self.bc, self.seed), seed_ok=self.ok_buf).wait()
        self.moves_done = 0
        self._ok = None

    def load_steps(self, steps: np.ndarray) -> None:
        """Start every chain from the given free steps ((count, N, 3) or (N, 3), units of
        Δs; they must meet the constraints): custom seeds for diagnostics."""
        s, bc = self.solver, self.bc
        steps = np.broadcast_to(np.asarray(steps, dtype=np.float64), (self.count, self.n_free, 3))
        full = np.zeros((self.pad, self.n_free, 3))
        full[:self.count] = steps
        full[self.count:] = steps[0]
        lanes = s.lanes
        host = full.reshape(self.items, lanes, self.n_free, 3).transpose(0, 2, 3, 1)
        self.cl.enqueue_copy(s.device.queue, self.state, np.ascontiguousarray(host, dtype=s.real))
        self._launch("perturb_weigh", omega_s4=bc.source_direction,
                     omega_r4=bc.receiver_direction).wait()
        self.cl.enqueue_copy(s.device.queue, self.ok_buf, np.ones(self.pad, np.int32))
        self.moves_done = 0
        self._ok = None

    def advance(self, moves: int, plan: ChainPlan, trace: bool = False, beta: float = 0.0,
                turn_scale: float = 0.0, count_accepted: bool = False,
                shared_blocks: bool = False):
        """The next `moves` moves of every chain. With trace, returns the recorded
        log-weights (states, count) as float32. beta > 0: Metropolis moves for the
        tempered target W^beta μ instead (annealed importance sampling, smc);
        turn_scale > 0: small-angle moves (kernels/crankshaft.clh, move_angle). With
        count_accepted (and no trace), returns each chain's number of kept moves.
        shared_blocks: groups of 16 chains move the same blocks (kernels/perturb.cl)."""
        if trace and count_accepted:
            raise ValueError("trace and count_accepted are exclusive")
        if moves <= 0:
            if count_accepted:
                return np.zeros(self.count)
            return np.zeros((0, self.count), np.float32) if trace else None
        s, bc, cl = self.solver, self.bc, self.cl
        first = self.moves_done
        recorded = _recorded_between(first, first + moves, plan)
        trace_buf = accepted_buf = None
        if trace and recorded:
            trace_buf = s.host.buffer(recorded * self.pad * 4, write_only=True)
        if count_accepted:
            accepted_buf = s.host.buffer(self.pad * 4, write_only=True)
        evt = self._launch("perturb_run", first_chain=self.first_chain, first_move=first,
                           moves=moves, burn_in=plan.burn_in, thinning=plan.thinning,
                           record_end=plan.record_end, reproject_every=plan.reproject_every,
                           refresh_every=plan.refresh_every, beta=beta, turn_scale=turn_scale,
                           shared_blocks=int(shared_blocks),
                           **s.bc_args(bc, self.seed), trace=trace_buf, accepted=accepted_buf)
        evt.wait()
        s.kernel_ns += evt.profile.end - evt.profile.start
        self.moves_done += moves
        if count_accepted:
            kept = np.empty(self.pad, np.float32)
            cl.enqueue_copy(s.device.queue, kept, accepted_buf)
            return kept[:self.count].astype(np.float64)
        if not trace:
            return None
        out = np.empty((recorded, self.pad), np.float32)
        if recorded:
            cl.enqueue_copy(s.device.queue, out, trace_buf)
        return out[:, :self.count]

    def steps(self) -> np.ndarray:
        """(count, N, 3) current free steps, float64."""
        s = self.solver
        host = np.empty((self.items, self.n_free, 3, s.lanes), s.real)
        self.cl.enqueue_copy(s.device.queue, host, self.state)
        return host.transpose(0, 3, 1, 2).reshape(self.pad, self.n_free, 3)[:self.count].astype(np.float64)

    def resample(self, ancestors: np.ndarray) -> None:
        """Chain i takes the path and log-weight of chain ancestors[i] (bit for bit; the
        move counters and records stay each chain's own, so no draw is used twice)."""
        s, queue = self.solver, self.solver.device.queue
        anc = np.asarray(ancestors, dtype=np.int64)
        if anc.shape != (self.count,):
            raise ValueError("one ancestor per chain")
        lanes, n = s.lanes, self.n_free
        raw = np.empty((self.items, n, 3, lanes), s.real)
        self.cl.enqueue_copy(queue, raw, self.state)
        flat = raw.transpose(0, 3, 1, 2).reshape(self.pad, n, 3)
        flat[:self.count] = flat[anc].copy()
        back = flat.reshape(self.items, lanes, n, 3).transpose(0, 2, 3, 1)
        self.cl.enqueue_copy(queue, self.state, np.ascontiguousarray(back))
        lw = np.empty(self.pad, s.real)
        self.cl.enqueue_copy(queue, lw, self.log_weight)
        lw[:self.count] = lw[anc].copy()
        self.cl.enqueue_copy(queue, self.log_weight, lw)
        ok = self.seed_ok()
        self._ok = ok[anc].copy()

    def log_weights(self) -> np.ndarray:
        out = np.empty(self.pad, self.solver.real)
        self.cl.enqueue_copy(self.solver.device.queue, out, self.log_weight)
        return out[:self.count].astype(np.float64)

    def records(self) -> np.ndarray:
        """(count, 6) per-chain records of the recorded states' log-weights (the joints
        only: the host applies the constant factors)."""
        out = np.empty((logsum.WORDS, self.pad))
        self.cl.enqueue_copy(self.solver.device.queue, out, self.records_buf)
        return np.ascontiguousarray(out.T[:self.count])

    def seed_ok(self) -> np.ndarray:
        if self._ok is None:
            out = np.empty(self.pad, np.int32)
            self.cl.enqueue_copy(self.solver.device.queue, out, self.ok_buf)
            self._ok = out[:self.count].astype(bool)
        return self._ok


def _recorded_between(start: int, stop: int, plan: ChainPlan) -> int:
    """Recorded states among states start+1..stop."""
    def upto(t):
        t = min(t, plan.record_end)
        return max(0, (t - plan.burn_in) // plan.thinning)
    return upto(stop) - upto(start)


@dataclass(frozen=True)
class ChainEstimate:
    """Chain records reduced: the estimate of G_M and of the chain mean of W."""
    value: logsum.Estimate          # mean × K_M, error from the spread between chains
    chain_mean: logsum.Estimate     # mean of W over the states (its error ignores correlation)
    chains: int
    states_per_chain: int
    tau_int: Optional[float]
    log10_normaliser: float
    bad_seeds: int


def reduce_chains(records: np.ndarray, seed_ok: np.ndarray, states_per_chain: int,
                  log_scale_weight: float, log_normaliser_value: float) -> ChainEstimate:
    """Canonical-tree totals of per-chain state records (rows in chain order)."""
    recs = np.asarray(records, dtype=np.float64)[np.asarray(seed_ok, dtype=bool)]
    n_chains = recs.shape[0]
    size = 1 << max(0, (n_chains - 1).bit_length())
    # Each chain as one sample: its weight sum S_c = s 2^E, and S_c² = s² 2^{2E}.
    chain_level = np.column_stack([recs[:, 0], recs[:, 1], recs[:, 1] ** 2, np.ones(n_chains),
                                   (recs[:, 4] > 0).astype(float), (recs[:, 5] > 0).astype(float)])
    pad = logsum.empty(size - n_chains)
    total_chains = logsum.tree_reduce(np.concatenate([chain_level, pad]))
    total_states = logsum.tree_reduce(np.concatenate([recs, pad]))
    value = logsum.estimate(total_chains, log_scale_weight + log_normaliser_value
                            - math.log(states_per_chain))
    mean = logsum.estimate(total_states, log_scale_weight)
    tau = None
    e, s, s2, n = total_states[:4]
    ec, sc, sc2, nc = total_chains[:4]
    if s > 0 and n > 1 and nc > 1:
        rel_state = n * s2 / (s * s) - 1.0
        rel_chain = nc * sc2 / (sc * sc) - 1.0
        if rel_state > 0:
            tau = states_per_chain * rel_chain / rel_state
    return ChainEstimate(value, mean, n_chains, states_per_chain, tau,
                         log_normaliser_value / math.log(10), int(np.size(seed_ok) - n_chains))


class PerturbationSolver(SolverHost):
    """Runs crankshaft chains for one config on one device. `lanes` overrides the
    device's lane count (tests: the one-lane build is the GPUs')."""

    PROGRAM = "perturb.cl"

    def __init__(self, config: SolveConfig, device, lanes: Optional[int] = None):
        super().__init__(config, device, lanes)
        cl = self.cl
        if config.segments > MAX_SEGMENTS:
            raise UserError(f"segments: at most {MAX_SEGMENTS} for solver: perturbation "
                            f"(got {config.segments})")
        self.chain = config.chain or Chain()
        # One fixed work-group size, so PoCL compiles one launch specialisation: one chain
        # group per work-item on CPUs (the cores share out the groups), 64 on GPUs.
        self.local_size = 64 if device.device.type & cl.device_type.GPU else 1
        self.kernel_ns = 0
        self.launch_moves = None          # fixed moves per launch (tests); None adapts
        self.max_chains_per_set = None    # chains on the device at once; None from memory

    # --- kernels and arguments --------------------------------------------------------

    def chain_set(self, bc: BoundaryCondition, first_chain: int, count: int, seed: int,
                  ws: Optional[WeightSetup] = None) -> ChainSet:
        if first_chain % self.lanes:
            raise ValueError("first_chain must be a multiple of the lanes")
        return ChainSet(self, bc, ws or attenuation_setup(self.config, bc), first_chain, count, seed)

    def chains_per_set(self, bc: BoundaryCondition, chains: int) -> int:
        if self.max_chains_per_set:
            limit = self.max_chains_per_set
        else:
            per_chain = bc.n_free * 3 * np.dtype(self.real).itemsize + 64
            limit = max(self.lanes, STATE_BYTES // per_chain)
        limit = max(self.lanes, limit - limit % self.lanes)
        return min(chains, limit)

    def run_set(self, cs: ChainSet, plan: ChainPlan, progress=None, on_launch=None) -> None:
        """All moves of a seeded chain set, in launches of adaptive size."""
        moves = AdaptiveSize(self.launch_moves or FIRST_LAUNCH_MOVES, 2, MAX_LAUNCH_MOVES,
                             adaptive=self.launch_moves is None)
        total = plan.moves_per_chain
        while cs.moves_done < total:
            step = min(moves.value, total - cs.moves_done)
            t0 = time.perf_counter()
            cs.advance(step, plan)
            took = time.perf_counter() - t0
            if progress:
                progress(cs.count * step)
            if on_launch:
                on_launch(cs)
            moves.update(took)

    # --- a solve ------------------------------------------------------------------------

    def run(self, bc: BoundaryCondition, paths: int, seed: int,
            progress: Optional[Callable[[int], None]] = None) -> Result:
        skipped = skip_infeasible(bc, paths, progress)
        if skipped is not None:
            return skipped
        plan, ws = chain_inputs(self.config, self.chain, bc, paths)
        per_set = self.chains_per_set(bc, plan.chains)
        report = ProgressScale(progress, paths, plan.chains * plan.moves_per_chain)
        records, ok = [], []
        self.kernel_ns = 0
        start = time.perf_counter()
        for first in range(0, plan.chains, per_set):
            cs = self.chain_set(bc, first, min(per_set, plan.chains - first), seed, ws)
            cs.seed_chains()
            self.run_set(cs, plan, report)
            records.append(cs.records())
            ok.append(cs.seed_ok())
        seconds = time.perf_counter() - start
        self.last_kernel_seconds = self.kernel_ns * 1e-9
        est = reduce_chains(np.concatenate(records), np.concatenate(ok), plan.states_per_chain,
                            ws.log_scale, log_normaliser(bc))
        return chain_result(bc, est, plan, seconds, ws)


class ProgressScale:
    """Reports units of work (moves, particles) as a share of `total` paths, so the bar
    fills exactly."""

    def __init__(self, progress, total: int, moves: int):
        self.progress, self.total, self.moves = progress, total, max(moves, 1)
        self.done_moves, self.reported = 0, 0

    def __call__(self, moves: int) -> None:
        if not self.progress:
            return
        self.done_moves += moves
        now = min(self.total, self.total * self.done_moves // self.moves)
        if now > self.reported:
            self.progress(now - self.reported)
            self.reported = now


def chain_result(bc: BoundaryCondition, est: ChainEstimate, plan: ChainPlan, seconds: float,
                 ws: Optional[WeightSetup] = None) -> Result:
    v, mean = est.value, est.chain_mean
    states = est.chains * est.states_per_chain
    warnings = []
    if est.chains == 0:
        warnings.append("no chain found a valid seed path")
    elif est.chains < 2:
        warnings.append("one chain: no standard error (raise paths or lower chain.length)")
    elif v.ess < logsum.ESS_TRUSTED:
        warnings.append(f"effective number of chains {v.ess:.3g} < {logsum.ESS_TRUSTED:.0f}: "
                        "the standard error (from the spread between chains) is not reliable")
    if est.bad_seeds:
        warnings.append(f"{est.bad_seeds} chains found no valid seed path and were left out")
    if mean.bad:
        warnings.append(f"{mean.bad} chain states had NaN or +Inf weights and were dropped")
    if est.tau_int is not None and est.tau_int > 0.05 * est.states_per_chain:
        warnings.append(f"chains are short for their autocorrelation time (tau_int ≈ "
                        f"{est.tau_int:.3g} states of {est.states_per_chain})")
    if ws is not None and ws.table_error is not None and ws.table_error > 1e-5:
        warnings.append(f"weight table error {ws.table_error:.2g} > 1e-5")
    total_moves = est.chains * plan.moves_per_chain
    extra = {
        "chain_mean": mean.value, "chain_mean_log10": mean.log10,
        "log10_normaliser": est.log10_normaliser, "chains": est.chains,
        "states_per_chain": est.states_per_chain, "burn_in": plan.burn_in,
        "thinning": plan.thinning, "reproject_every": plan.reproject_every,
        "state_ess": mean.ess, "tau_int": est.tau_int,
        "moves_per_second": total_moves / seconds if seconds > 0 else None,
    }
    n_all = est.chains + est.bad_seeds
    return Result(bc.arclength, bc.receiver_angle_deg, v.value, v.log10, v.rel_stderr, v.ess,
                  states, est.chains / n_all if n_all else 0.0, True, seconds,
                  "; ".join(warnings) or None, states / seconds if seconds > 0 else None, extra)
