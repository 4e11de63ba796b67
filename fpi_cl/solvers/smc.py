"""solver: smc (docs/method.md §5.7): adaptive-tempering sequential Monte Carlo on OpenCL.

G_M = K_M · E_μ[W]: μ is the uniform measure of the constrained path space, whose mass is
the exact random-flight normaliser K_M, and W the path weight. One run carries P particles
(paths) from β = 0 (μ) to β = 1 (W μ) through targets π_β ∝ W^β μ (Del Moral, Doucet &
Jasra 2006, "Sequential Monte Carlo samplers", JRSS B 68:411; adaptive temperatures as in
Jasra, Stephens, Doucet & Tsagaris 2011, Scand. J. Stat. 38:1; Zhou, Johansen & Aston
2016, JCGS 25:701 for the conditional ESS):

1. Particles start as generated paths (the generation solver's draws), made exact samples
   of μ by `burn_in` plain crankshaft moves (which leave μ invariant).
2. At temperature β the next β' is found by bisection so that the effective sample size
   of the incremental weights w_i = W_i^{β'-β} is `cess` · P (all particles weigh the same
   after resampling, so this is the conditional ESS); log Ẑ += log mean(w).
3. Systematic resampling (one uniform from numpy's Philox, keyed by the seed, counter
   (run, temperature)), then `moves_per_temperature` Metropolis crankshaft moves for W^β' μ
   on the device (kernels/crankshaft.clh). The moves are small-angle rotations whose scale
   is adapted between temperatures towards `acceptance` (a deterministic function of
   the run's own history, so reproducibility holds).

Ẑ = K_M · e^{log_scale} · Π_t mean(w_t) is an unbiased estimate of G_M for a fixed schedule
(and fixed move kernels); with the adaptive schedule it is only consistent. So by default
(`schedule: pilot`) one pilot run adapts the temperatures and the move-angle scales, and
every counted run replays them unchanged. `runs` independent runs give the value as the
mean of their Ẑ (averaged in Ẑ, not log Ẑ) and its standard error from their spread.
`check_runs` further runs with 4P particles test that the answer is stable from P to 4P:
Ẑ is right-skewed, and too few particles or moves show as a low P estimate against 4P.

`paths` in the result counts the samples of the target: particles × runs at β = 1 (main
runs only). Draws: run r's particle i is chain (r · 2^24 + i) of the perturbation solver's
Philox streams; its move counter runs on across temperatures and resamplings, so no draw
is used twice, and the numbers depend on the config and seed only.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from fpi_cl.analytic.random_flight import log_normaliser
from fpi_cl.config.solve import Smc, SolveConfig
from fpi_cl.errors import UserError
from fpi_cl.model import records as logsum
from fpi_cl.model.geometry import BoundaryCondition
from fpi_cl.solvers.perturbation import ChainPlan, PerturbationSolver, ProgressScale, attenuation_setup
from fpi_cl.solvers.result import Result, skip_infeasible

PARTICLE_QUANTUM = 16          # particles per run: a multiple of the chains sharing blocks
RUN_STRIDE = 1 << 24            # chain ids of run r: r · 2^24 + particle
MAX_STATE_BYTES = 1 << 30       # the largest run's paths on the device
MAX_TEMPERATURES = 10_000
BISECTION_STEPS = 60
TURN_SCALE_RANGE = (1e-6, 2.0 * math.pi)
ADAPT_LAUNCHES = 4             # angle-scale updates per temperature
STABILITY_Z = 3.0               # P-to-4P check: |Ẑ_4P − Ẑ_P| within this many SE


# --- host-side steps (pure numpy, the oracle of tests) -----------------------------------

def log_mean_exp(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=np.float64)
    top = float(np.max(x))
    if not math.isfinite(top):
        return top
    return top + math.log(float(np.mean(np.exp(x - top))))


def ess_fraction(log_w: np.ndarray) -> float:
    """(Σ w)² / (P Σ w²) of the weights e^log_w, in (0, 1]."""
    x = np.asarray(log_w, dtype=np.float64)
    top = float(np.max(x))
    if not math.isfinite(top):
        return 0.0
    w = np.exp(x - top)
    return float(w.sum() ** 2 / (x.size * (w * w).sum()))


def next_temperature(log_weight: np.ndarray, beta: float, cess: float) -> float:
    """The β' in (β, 1] whose incremental weights W^{β'-β} have ESS fraction `cess`
    (1 when even β' = 1 keeps more). The ESS fraction falls monotonically with β'."""
    lw = np.asarray(log_weight, dtype=np.float64)
    if ess_fraction((1.0 - beta) * lw) >= cess:
        return 1.0
    lo, hi = 0.0, 1.0 - beta
    for _ in range(BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        if ess_fraction(mid * lw) >= cess:
            lo = mid
        else:
            hi = mid
    return beta + (lo if lo > 0 else hi)     # hi: the smallest step tried


def systematic_resample(log_w: np.ndarray, u: float) -> np.ndarray:
    """Ancestor indices by systematic resampling (Carpenter, Clifford & Fearnhead 1999):
    particle i takes the j whose cumulative weight interval holds (i + u) / P."""
    x = np.asarray(log_w, dtype=np.float64)
    w = np.exp(x - np.max(x))
    cdf = np.cumsum(w)
    cdf /= cdf[-1]
    points = (np.arange(x.size) + u) / x.size
    return np.minimum(np.searchsorted(cdf, points, side="right"), x.size - 1)


def resampling_uniform(seed: int, run: int, temperature: int) -> float:
    """The systematic-resampling uniform of (run, temperature): Philox-4x64 keyed by the
    seed, counter (run, temperature, 0, 0), first double."""
    bits = np.random.Philox(key=seed, counter=[run, temperature, 0, 0])
    return float(np.random.Generator(bits).random())


def adapted_turn_scale(scale: float, acceptance: float, target: float) -> float:
    """Robbins–Monro style step on log(scale) towards the target acceptance."""
    new = scale * math.exp(2.0 * (acceptance - target))
    return min(max(new, TURN_SCALE_RANGE[0]), TURN_SCALE_RANGE[1])


def _move_launches(moves: int, parts: int = ADAPT_LAUNCHES) -> list[int]:
    """A temperature's moves in `parts` launches (the angle scale adapts after each)."""
    base, extra = divmod(moves, parts)
    return [base + (i < extra) for i in range(parts) if base + (i < extra) > 0]


# --- one run -----------------------------------------------------------------------------

@dataclass
class RunRecord:
    """One SMC run: log Ẑ (natural log, with K_M and the constant factor) and its path."""
    particles: int
    log_z: float
    betas: list = field(default_factory=list)
    acceptance: list = field(default_factory=list)
    turn_scales: list = field(default_factory=list)
    valid_seeds: int = 0
    bad_weights: int = 0
    reached_one: bool = True
    seconds: float = 0.0

    @property
    def temperatures(self) -> int:
        return len(self.betas)


class SmcSolver(PerturbationSolver):
    """Tempered SMC runs of crankshaft moves for one config on one device."""

    def __init__(self, config: SolveConfig, device, lanes: Optional[int] = None):
        super().__init__(config, device, lanes)
        self.smc = config.smc or Smc()

    def particles(self, paths: int) -> int:
        """Particles per main run: smc.particles, else paths / runs (paths counts samples;
        its default for smc is 1024 × runs), rounded up to a multiple of the block group."""
        s = self.smc
        p = s.particles if s.particles is not None else -(-paths // s.runs)
        return -(-p // PARTICLE_QUANTUM) * PARTICLE_QUANTUM

    def run_once(self, bc: BoundaryCondition, ws, run: int, particles: int, seed: int,
                 log_k: float, schedule: Optional[RunRecord] = None) -> RunRecord:
        """One run. schedule: a pilot run whose temperatures and move-angle scales are
        used as they are (nothing adapts: Ẑ is then unbiased); None adapts both."""
        s = self.smc
        start = time.perf_counter()
        plan = ChainPlan(particles, 1, 1 << 60, 1, s.reproject_every)
        cs = self.chain_set(bc, run * RUN_STRIDE, particles, seed, ws)
        cs.seed_chains()
        ok = cs.seed_ok()
        rec = RunRecord(particles, -math.inf, valid_seeds=int(ok.sum()))
        if not ok.any():
            rec.reached_one = False
            return rec
        if not ok.all():    # start from the valid seeds only, evenly
            cs.resample(systematic_resample(np.where(ok, 0.0, -np.inf), 0.5))
        cs.advance(s.burn_in, plan)
        beta, log_z, scale, t = 0.0, log_k + ws.log_scale, s.initial_turn_scale, 0
        while beta < 1.0:
            if schedule is not None and t >= schedule.temperatures:
                rec.reached_one = False        # the pilot stopped short of 1
                break
            if t >= MAX_TEMPERATURES:
                rec.reached_one = False
                break
            lw = cs.log_weights()
            bad = ~np.isfinite(lw) & ~(lw == -np.inf)
            rec.bad_weights += int(bad.sum())
            lw = np.where(bad, -np.inf, lw)
            if not np.isfinite(lw).any():
                log_z = -math.inf
                rec.reached_one = False
                break
            if schedule is None:
                new_beta = next_temperature(lw, beta, s.cess)
            else:
                new_beta = schedule.betas[t]
            incr = (new_beta - beta) * lw
            log_z += log_mean_exp(incr)
            cs.resample(systematic_resample(incr, resampling_uniform(seed, run, t)))
            scales = []
            kept_total = 0.0
            for i, moves in enumerate(_move_launches(s.moves_per_temperature)):
                if schedule is not None:
                    scale = schedule.turn_scales[t][i]
                scales.append(scale)
                kept = cs.advance(moves, plan, beta=new_beta, turn_scale=scale,
                                  count_accepted=True, shared_blocks=True)
                acc = float(kept.sum()) / (particles * moves)
                kept_total += float(kept.sum())
                scale = adapted_turn_scale(scale, acc, s.acceptance)
            rec.turn_scales.append(scales)
            rec.betas.append(new_beta)
            rec.acceptance.append(kept_total / (particles * s.moves_per_temperature))
            beta, t = new_beta, t + 1
        rec.log_z = log_z
        rec.seconds = time.perf_counter() - start
        self.last_chain_set, self.last_turn_scale = cs, scale   # for move studies
        return rec

    def run(self, bc: BoundaryCondition, paths: int, seed: int,
            progress: Optional[Callable[[int], None]] = None) -> Result:
        skipped = skip_infeasible(bc, paths, progress)
        if skipped is not None:
            return skipped
        s = self.smc
        p = self.particles(paths)
        check_memory(p, s, bc, np.dtype(self.real).itemsize)
        ws = attenuation_setup(self.config, bc)
        log_k = log_normaliser(bc)
        pilot_runs = 1 if s.schedule == "pilot" else 0
        report = ProgressScale(progress, paths, (s.runs + pilot_runs) * p + s.check_runs * 4 * p)
        self.kernel_ns = 0
        start = time.perf_counter()
        pilot = None
        if pilot_runs:      # chain ids after the main and check runs'
            pilot = self.run_once(bc, ws, s.runs + s.check_runs, p, seed, log_k)
            report(p)
        main, check = [], []
        for r in range(s.runs):
            main.append(self.run_once(bc, ws, r, p, seed, log_k, pilot))
            report(p)
        for r in range(s.check_runs):
            check.append(self.run_once(bc, ws, s.runs + r, 4 * p, seed, log_k, pilot))
            report(4 * p)
        seconds = time.perf_counter() - start
        self.last_kernel_seconds = self.kernel_ns * 1e-9
        return smc_result(bc, main, check, seconds, ws, log_k, pilot)


def check_memory(particles: int, s: Smc, bc: BoundaryCondition, itemsize: int) -> None:
    """Refuse sizes the chain ids or the device cannot hold, before allocating."""
    largest = 4 * particles if s.check_runs else particles
    if largest > RUN_STRIDE:
        raise UserError(f"smc.particles: at most {RUN_STRIDE // 4} per run (got {particles}; "
                        "check runs use 4 ×)")
    need = largest * bc.n_free * 3 * itemsize
    if need > MAX_STATE_BYTES:
        raise UserError(f"smc.particles: {particles} particles of {bc.n_free} free steps need "
                        f"{need / 2 ** 30:.1f} GiB of paths on the device (at most "
                        f"{MAX_STATE_BYTES / 2 ** 30:.0f} GiB)")


@dataclass(frozen=True)
class RunsEstimate:
    """Mean of the runs' Ẑ in linear space, with the standard error of their spread."""
    log10: Optional[float]
    rel_stderr: Optional[float]
    runs_ess: float           # (Σ Ẑ)² / Σ Ẑ²: how many runs carry the mean

    @property
    def value(self) -> str:
        return logsum.format_value(self.log10)


def runs_estimate(log_z: list[float]) -> RunsEstimate:
    x = np.asarray(log_z, dtype=np.float64)
    if x.size == 0 or not np.isfinite(x).any():
        return RunsEstimate(None, None, 0.0)
    top = float(np.max(x))
    z = np.exp(x - top)
    mean = float(z.mean())
    log10 = (top + math.log(mean)) / math.log(10)
    ess = float(z.sum() ** 2 / (z * z).sum())
    rel = float(z.std(ddof=1) / math.sqrt(z.size) / mean) if z.size > 1 else None
    return RunsEstimate(log10, rel, ess)


def stability_z(main: RunsEstimate, check: RunsEstimate, check_runs: int, runs: int) -> Optional[float]:
    """(Ẑ_4P − Ẑ_P) / SE: the P-run spread gives both errors (a 4P run's variance is
    about a quarter of a P run's), so the check needs no spread of its own."""
    if main.log10 is None or check.log10 is None or main.rel_stderr is None:
        return None
    se_main = main.rel_stderr
    se_check = main.rel_stderr * math.sqrt(runs / (4.0 * check_runs))
    ratio = 10.0 ** (check.log10 - main.log10)
    se = math.hypot(se_main, se_check * ratio)
    return (ratio - 1.0) / se if se > 0 else None


def smc_result(bc: BoundaryCondition, main: list[RunRecord], check: list[RunRecord],
               seconds: float, ws=None, log_k: Optional[float] = None,
               pilot: Optional[RunRecord] = None) -> Result:
    est = runs_estimate([r.log_z for r in main])
    check_est = runs_estimate([r.log_z for r in check]) if check else None
    warnings = []
    runs = len(main)
    if any(not r.reached_one for r in main + check + ([pilot] if pilot else [])):
        warnings.append("a run did not reach beta = 1 (no valid particles or too many temperatures)")
    if runs < 2:
        warnings.append("one run: no standard error (raise smc.runs)")
    elif est.runs_ess < 0.5 * runs:
        warnings.append(f"one run carries the mean (runs' ESS {est.runs_ess:.2g} of {runs}): "
                        "the spread of the runs is not reliable; raise smc.particles or "
                        "smc.moves_per_temperature")
    z = None
    if check_est is not None:
        z = stability_z(est, check_est, len(check), runs)
        if z is not None and abs(z) > STABILITY_Z:
            warnings.append(f"not stable from P to 4P particles (z = {z:.2g}): raise "
                            "smc.particles or smc.moves_per_temperature")
    bad = sum(r.bad_weights for r in main + check)
    if bad:
        warnings.append(f"{bad} particle weights were NaN or +Inf and were dropped")
    if ws is not None and ws.table_error is not None and ws.table_error > 1e-5:
        warnings.append(f"weight table error {ws.table_error:.2g} > 1e-5")
    ln10 = math.log(10)
    samples = sum(r.particles for r in main)
    valid = sum(r.valid_seeds for r in main)
    extra = {
        "runs": runs, "particles": main[0].particles if main else 0,
        "run_log10": [r.log_z / ln10 for r in main],
        "temperatures": [r.temperatures for r in main],
        "betas": [r.betas for r in main],
        "acceptance": [r.acceptance for r in main],
        "mean_acceptance": float(np.mean([a for r in main for a in r.acceptance])) if main and any(r.acceptance for r in main) else None,
        "runs_ess": est.runs_ess,
        "check_particles": check[0].particles if check else None,
        "check_run_log10": [r.log_z / ln10 for r in check],
        "check_log10": check_est.log10 if check_est else None,
        "stability_z": z,
        "log10_normaliser": None if log_k is None else log_k / ln10,
        "schedule": "pilot" if pilot is not None else "adaptive",
        "pilot_log10": pilot.log_z / ln10 if pilot is not None else None,
    }
    # ess: the effective sample size an importance sampler would need for this error,
    # 1 / rel_stderr² (runs_ess in extra says how many runs carry the mean).
    if est.rel_stderr:
        ess = 1.0 / est.rel_stderr ** 2
    else:
        ess = float(samples) if est.rel_stderr == 0.0 else 0.0
    return Result(bc.arclength, bc.receiver_angle_deg, est.value, est.log10, est.rel_stderr,
                  ess, samples, valid / samples if samples else 0.0, True, seconds,
                  "; ".join(warnings) or None, samples / seconds if seconds > 0 else None, extra)
