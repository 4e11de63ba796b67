"""Appendix-C diagnostics of the perturbation solver, and the ground truth they use.

`fpi-cl perturb-diagnostics CONFIG --out DIR` runs, on the C.3 environment (x_S = 0,
ω_S = ω_R = +x, x_R = (10, 0, 0), σ_a = 0; M, weights, precision and chain settings from
CONFIG):
  C.1  histograms of log slice weights (sums of W over 1000, 2000, 5000 consecutive
       states of a chain, at random places), with normal fits of their log;
  C.2  the running average against the number of paths (all chains, lock-step), beside
       the generation solver's estimate;
  C.3  the distribution of a tangent's component e_0 along q̂ for S = 12, 50, 100, 1000,
       against the exact distribution, with a χ² test on independent samples;
  and the integrated autocorrelation time of log W along the chains.
Each part writes a PNG (matplotlib, Agg) and a CSV; summary.json collects the numbers.

Ground truth of C.3 (eq. C.1–C.2). Under μ_N^q every step has the same law; integrating
out the others leaves p(β) ∝ p_{N-1}(|q - β|), with p_n the density of a sum of n unit
steps. So with e_0 = β·q̂ and ρ² = |q|² + 1 - 2|q| e_0,
    p(e_0) de_0 ∝ p_{N-1}(ρ) de_0 ∝ f_{N-1}(ρ) dρ,   f_n(r) = r p_n(r),
and f obeys the dissertation's recursion f_{n+1}(r) ∝ ∫_{|r-1|}^{r+1} f_n(r') dr' (eq. C.1).
Two corrections to the printed formulas: eq. C.2's ρ has +2 e_0 q where a step along q̂
must leave the shorter remainder (−2 e_0 q), and f_4's first term is (4 - r)²/2, not
(2 - r)²/2 (that is what the recursion gives from f_3). The exact CDF follows from the
closed form of f_n (Rayleigh–Treloar): f_n(r) ∝ Σ_k (−1)^k C(n, k) (n − r − 2k)_+^{n−2},
whose antiderivative is the same sum with power n − 1: bin probabilities are exact, so
the comparison needs no fitted scale (the dissertation scaled its curve to the data).
"""
from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import asdict, dataclass
from fractions import Fraction
from pathlib import Path
from typing import Callable, Optional

import mpmath
import numpy as np

from fpi_cl.config.solve import SolveConfig, parse_solve_config
from fpi_cl.model.geometry import boundary_conditions

C3_ARCLENGTHS = (12.0, 50.0, 100.0, 1000.0)
SLICE_LENGTHS = (1000, 2000, 5000)
E0_BINS = 40


# --- ground truth --------------------------------------------------------------------

def flight_antiderivative(n: int, r) -> mpmath.mpf:
    """G_n(r) = ∫ f_n with f_n(r) = Σ_k (−1)^k C(n,k) (n − r − 2k)_+^{n−2} (∝ r p_n(r)):
    G_n(r) = −Σ_k (−1)^k C(n,k) (n − r − 2k)_+^{n−1} / (n − 1), exact in mpmath."""
    with mpmath.workdps(40 + 2 * n):
        r = mpmath.mpf(r)
        total = mpmath.mpf(0)
        for k in range(n // 2 + 1):
            x = n - r - 2 * k
            if x <= 0:
                break
            total += (-1) ** k * mpmath.binomial(n, k) * x ** (n - 1)
        return -total / (n - 1)


def e0_cdf(n_free: int, q_len: float, x) -> np.ndarray:
    """P(e_0 <= x) for one free step of N = n_free (needs N >= 3), |q| = q_len; e_0 is
    uniform when q = 0."""
    x = np.atleast_1d(np.asarray(x, dtype=np.float64))
    if q_len <= 0.0:
        return (np.clip(x, -1, 1) + 1.0) / 2.0
    n = n_free - 1
    if n < 2:
        raise ValueError("the e_0 distribution needs N >= 3 free steps")

    def rho(e):
        return math.sqrt(max(q_len * q_len + 1.0 - 2.0 * q_len * e, 0.0))
    with mpmath.workdps(40 + 2 * n):
        g_lo = flight_antiderivative(n, rho(-1.0))
        g_hi = flight_antiderivative(n, rho(1.0))
        span = g_hi - g_lo      # ρ falls as e_0 rises, G rises as ρ falls
        out = [float((flight_antiderivative(n, rho(float(min(max(e, -1.0), 1.0)))) - g_lo) / span)
               for e in x]
    return np.array(out)


def e0_bin_probabilities(n_free: int, q_len: float, edges) -> np.ndarray:
    return np.diff(e0_cdf(n_free, q_len, edges))


def e0_density(n_free: int, q_len: float, x) -> np.ndarray:
    """p(e_0), normalised on [-1, 1]."""
    x = np.atleast_1d(np.asarray(x, dtype=np.float64))
    if q_len <= 0.0:
        return np.full(x.shape, 0.5)
    n = n_free - 1
    with mpmath.workdps(40 + 2 * n):
        def f(r):
            total = mpmath.mpf(0)
            for k in range(n // 2 + 1):
                t = n - r - 2 * k
                if t <= 0:
                    break
                total += (-1) ** k * mpmath.binomial(n, k) * t ** (n - 2)
            return total
        rho = lambda e: mpmath.sqrt(max(q_len * q_len + 1.0 - 2.0 * q_len * e, 0.0))  # noqa: E731
        span = flight_antiderivative(n, rho(-1.0)) - flight_antiderivative(n, rho(1.0))
        # p(e_0) = f(ρ) |dρ/de_0| / span, dρ/de_0 = -|q|/ρ, G rising with ρ
        out = []
        for e in x:
            r = rho(float(e))
            out.append(float(f(r) * q_len / r / span) if r > 0 else 0.0)
    return np.array(out)


def f_recursion(order: int) -> list[list[Fraction]]:
    """The dissertation's f_n (eq. C.1) as exact piecewise polynomials, built by its
    recursion f_{n+1}(r) = ∫_{|r-1|}^{r+1} f_n from f_3(r) = (3 − r)_+ − 3 (1 − r)_+.
    Piece k (r in [k, k+1], k = 0..n-1) lists the coefficients of 1, r, r², ..."""
    pieces = [[Fraction(0), Fraction(2)], [Fraction(3), Fraction(-1)], [Fraction(3), Fraction(-1)]]
    for n in range(3, order):
        pieces = _recursion_step(pieces)
    return pieces


def f_recursion_eval(pieces: list[list[Fraction]], r: float) -> float:
    k = int(math.floor(r))
    if r < 0 or k >= len(pieces):
        return 0.0
    return float(_poly_eval(pieces[k], Fraction(r)))


def _poly_eval(c, x):
    out = Fraction(0)
    for a in reversed(c):
        out = out * x + a
    return out


def _poly_compose_linear(c, shift, sign=1):
    """Coefficients of p(shift + sign·r) = Σ a_i Σ_j C(i, j) (sign r)^j shift^(i-j)."""
    out = [Fraction(0)] * len(c)
    for i, a in enumerate(c):
        binom = 1
        for j in range(i + 1):
            out[j] += a * binom * Fraction(sign) ** j * Fraction(shift) ** (i - j)
            binom = binom * (i - j) // (j + 1)
    return out


def _poly_sub(a, b):
    n = max(len(a), len(b))
    a = list(a) + [Fraction(0)] * (n - len(a))
    b = list(b) + [Fraction(0)] * (n - len(b))
    return [x - y for x, y in zip(a, b)]


def _recursion_step(pieces):
    """f_{n+1} = F(r + 1) − F(|r − 1|) piece by piece, F(x) = ∫_0^x f_n."""
    n = len(pieces)
    anti = [[Fraction(0)] + [a / (i + 1) for i, a in enumerate(p)] for p in pieces]
    big_f, offset = [], Fraction(0)
    for k, a in enumerate(anti):
        big_f.append(_poly_sub(a, [_poly_eval(a, k) - offset]))    # F on [k, k+1]
        offset = _poly_eval(big_f[-1], k + 1)
    big_f.append([offset])                                           # F = total beyond n

    def piece(k):
        return big_f[min(k, n)]
    out = []
    for k in range(n + 1):
        upper = _poly_compose_linear(piece(k + 1), 1)                # r + 1 in [k+1, k+2]
        lower = (_poly_compose_linear(piece(0), 1, -1) if k == 0      # 1 - r in [0, 1]
                 else _poly_compose_linear(piece(k - 1), -1))         # r - 1 in [k-1, k]
        out.append(_poly_sub(upper, lower))
    return out


# --- the C.3 environment and chains ----------------------------------------------------

C3_ENVIRONMENT = dict(source=dict(position=[0.0, 0.0, 0.0], direction=[1.0, 0.0, 0.0]),
                      receiver=dict(position=[10.0, 0.0, 0.0], direction=[1.0, 0.0, 0.0]))


def c3_config(config: SolveConfig, arclength: float, **changes) -> SolveConfig:
    """CONFIG's M, weights, medium (σ_a = 0), precision and chain settings on the C.3
    environment, one arclength, solver perturbation."""
    data = config.model_dump(exclude_none=True)
    data.pop("sweep", None)
    medium = dict(data.get("medium", {}), sigma_a=0.0)
    data.update(C3_ENVIRONMENT, solver="perturbation", arclength=float(arclength), medium=medium)
    data.update(changes)
    return parse_solve_config(data, "diagnostics")


def c3_overrides(config: SolveConfig) -> list[str]:
    """What the C.3 environment changes in CONFIG (for the command's note)."""
    notes = []
    if config.medium.sigma_a != 0.0:
        notes.append(f"medium.sigma_a {config.medium.sigma_a:g} -> 0")
    for key in ("source", "receiver"):
        mine = getattr(config, key)
        want = C3_ENVIRONMENT[key]
        if tuple(mine.position) != tuple(want["position"]) or tuple(mine.direction) != tuple(want["direction"]):
            notes.append(f"{key} -> {want}")
    if config.sweep is not None:
        notes.append("sweep ignored")
    return notes


@dataclass(frozen=True)
class Sizes:
    """How much each part runs (the defaults take a few minutes on a 2-core CPU)."""
    trace_chains: int = 64
    trace_states: int = 1 << 19        # recorded states per chain for C.1, C.2 and τ
    slices: int = 100_000
    e0_chains: int = 2048
    e0_snapshots: int = 8
    e0_spacing: int = 256              # moves between snapshots
    generation_paths: int = 1 << 23
    max_lag: int = 2000


QUICK = Sizes(trace_chains=16, trace_states=6000, slices=2000, e0_chains=64, e0_snapshots=2,
              e0_spacing=32, generation_paths=1 << 14, max_lag=200)


def _chain_settings(config: SolveConfig):
    from fpi_cl.config.solve import Chain
    return config.chain or Chain()


def trace_chains(solver, bc, chains: int, states: int, seed: int, progress=None):
    """Recorded log-weights (states, chains) of `chains` chains after burn-in, and the
    chain set (for its final states)."""
    from fpi_cl.solvers.perturbation import ChainPlan
    ch = _chain_settings(solver.config)
    plan = ChainPlan(chains, states, ch.burn_in, ch.thinning, ch.reproject_every)
    cs = solver.chain_set(bc, 0, chains, seed)
    cs.seed_chains()
    parts = []
    launch = max(1, min(plan.moves_per_chain, (1 << 22) // max(chains, 1)))
    while cs.moves_done < plan.moves_per_chain:
        step = min(launch, plan.moves_per_chain - cs.moves_done)
        parts.append(cs.advance(step, plan, trace=True))
        if progress:
            progress(step / plan.moves_per_chain)
    return np.concatenate(parts, axis=0), cs


def slice_log_weights(trace: np.ndarray, length: int, count: int, rng, log_scale: float = 0.0):
    """log Σ W over `count` random windows of `length` consecutive states (C.1)."""
    from scipy.special import logsumexp
    from numpy.lib.stride_tricks import sliding_window_view
    states, chains = trace.shape
    if length > states:
        return np.zeros(0)
    which = rng.integers(0, chains, count)
    starts = rng.integers(0, states - length + 1, count)
    out = np.empty(count)
    for c in np.unique(which):
        sel = np.flatnonzero(which == c)
        windows = sliding_window_view(trace[:, c].astype(np.float64), length)
        for lo in range(0, sel.size, 256):
            part = sel[lo: lo + 256]
            out[part] = logsumexp(windows[starts[part]], axis=1)
    return out + log_scale


def running_log_mean(trace: np.ndarray) -> np.ndarray:
    """log of the mean of W over the first t states of every chain, t = 1..T (C.2)."""
    from scipy.special import logsumexp
    per_step = logsumexp(trace.astype(np.float64), axis=1)
    cumulative = np.logaddexp.accumulate(per_step)
    return cumulative - np.log(trace.shape[1] * np.arange(1, trace.shape[0] + 1))


def autocorrelation(series: np.ndarray, max_lag: int) -> np.ndarray:
    """Normalised autocorrelation ρ(0..max_lag) of a (T, chains) array, averaged over
    chains (deviations from the overall mean: the chains share one stationary law)."""
    series = np.asarray(series)
    mean = float(np.mean(series, dtype=np.float64))
    t = series.shape[0]
    size = 1 << (2 * t - 1).bit_length()
    acov = np.zeros(max_lag + 1)
    for c in range(series.shape[1]):          # chain by chain: memory O(T)
        spec = np.fft.rfft(series[:, c].astype(np.float64) - mean, n=size)
        acov += np.fft.irfft(spec * np.conj(spec), n=size)[: max_lag + 1]
    acov /= series.shape[1] * (t - np.arange(max_lag + 1))
    return acov / acov[0] if acov[0] > 0 else np.zeros(max_lag + 1)


def integrated_time(rho: np.ndarray, window_factor: float = 5.0) -> tuple[float, int]:
    """τ_int = 1 + 2 Σ_{t=1}^{W} ρ(t) with Sokal's window: the smallest W >= c τ(W)."""
    tau = 1.0
    for w in range(1, rho.shape[0]):
        tau = 1.0 + 2.0 * float(np.sum(rho[1: w + 1]))
        if w >= window_factor * tau:
            return tau, w
    return tau, rho.shape[0] - 1


def e0_axis(bc) -> np.ndarray:
    q = np.asarray(bc.q, dtype=np.float64)
    norm = float(np.linalg.norm(q))
    return q / norm if norm > 0 else np.array([1.0, 0.0, 0.0])


def chi_square(counts: np.ndarray, probs: np.ndarray, min_expected: float = 5.0):
    """(χ², dof, p) after merging neighbouring bins until each expects >= min_expected."""
    from scipy.stats import chi2
    n = counts.sum()
    merged_c, merged_e, acc_c, acc_e = [], [], 0.0, 0.0
    for c, p in zip(counts, probs):
        acc_c += c
        acc_e += n * p
        if acc_e >= min_expected:
            merged_c.append(acc_c)
            merged_e.append(acc_e)
            acc_c = acc_e = 0.0
    if acc_e > 0 and merged_e:
        merged_c[-1] += acc_c
        merged_e[-1] += acc_e
    c, e = np.array(merged_c), np.array(merged_e)
    stat = float(np.sum((c - e) ** 2 / e))
    dof = max(len(c) - 1, 1)
    return stat, dof, float(chi2.sf(stat, dof))


def e0_samples(solver, bc, chains: int, burn_in: int, snapshots: int, spacing: int, seed: int,
               progress=None):
    """(pooled e_0 of every step of every chain at each snapshot, one independent e_0
    per chain: step c mod N of chain c at the last snapshot)."""
    from fpi_cl.solvers.perturbation import ChainPlan
    ch = _chain_settings(solver.config)
    plan = ChainPlan(chains, 1, burn_in + snapshots * spacing, 1, ch.reproject_every)
    cs = solver.chain_set(bc, 0, chains, seed)
    cs.seed_chains()
    axis = e0_axis(bc)
    ok = cs.seed_ok()
    cs.advance(burn_in, plan)
    pooled = []
    steps = None
    for k in range(snapshots):
        cs.advance(spacing, plan)
        steps = cs.steps()[ok]
        pooled.append((steps @ axis).ravel())
        if progress:
            progress((k + 1) / snapshots)
    independent = (steps @ axis)[np.arange(steps.shape[0]), np.arange(steps.shape[0]) % bc.n_free]
    return np.concatenate(pooled), independent


# --- plots and files -------------------------------------------------------------------

def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def save_figure(fig, path: Path) -> None:
    """savefig to a temporary name beside `path`, then rename (no half-written PNG)."""
    from fpi_cl.io.output import write_atomic_with
    try:
        write_atomic_with(path, lambda tmp: fig.savefig(tmp, dpi=120, bbox_inches="tight", format="png"),
                          suffix=".png")
    finally:
        _pyplot().close(fig)


def write_csv(path: Path, header: list[str], rows) -> None:
    import io
    from fpi_cl.io.output import write_atomic
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([repr(float(x)) if isinstance(x, (float, np.floating)) else x for x in r])
    write_atomic(path, buf.getvalue())


# --- the command ------------------------------------------------------------------------

MIN_DIAGNOSTIC_SEGMENTS = 5    # C.3's e_0 law needs N = M - 2 >= 3 free steps


def check_diagnostics_config(config: SolveConfig, source: str = "config") -> None:
    """What run_diagnostics needs of a config, checked before any of its parts runs."""
    from fpi_cl.errors import UserError
    if config.segments < MIN_DIAGNOSTIC_SEGMENTS:
        raise UserError(f"{source}: segments: perturb-diagnostics needs M >= {MIN_DIAGNOSTIC_SEGMENTS} "
                        f"(C.3's e_0 distribution needs N >= 3 free steps; got M = {config.segments})")


def run_diagnostics(config: SolveConfig, device, out_dir, sizes: Sizes = Sizes(),
                    echo: Callable[[str], None] = print, config_file=None) -> dict:
    """Appendix C (C.1, C.2, C.3) and τ_int of log W; returns the summary (also written,
    with its provenance)."""
    from fpi_cl.io.provenance import RunClock, provenance
    clock = RunClock()
    check_diagnostics_config(config)
    from fpi_cl.analytic.random_flight import log_normaliser
    from fpi_cl.io.output import write_atomic
    from fpi_cl.solvers.perturbation import PerturbationSolver, attenuation_setup
    from fpi_cl.solvers.generation import GenerationSolver

    out = Path(out_dir)
    rng = np.random.default_rng(config.seed)
    base = c3_config(config, C3_ARCLENGTHS[0])
    bc = boundary_conditions(base)[0]
    ws = attenuation_setup(base, bc)
    log_k = log_normaliser(bc)
    ch = _chain_settings(base)
    summary = {"environment": "C.3: x_S = 0, omega_S = omega_R = +x, x_R = (10, 0, 0), sigma_a = 0",
               "segments": base.segments, "weight": base.weight, "precision": base.precision,
               "medium": base.medium.model_dump(), "seed": base.seed, "chain": ch.model_dump(),
               "sizes": asdict(sizes), "device": device.label}
    solver = PerturbationSolver(base, device)
    plt = _pyplot()

    # C.1, C.2, autocorrelation: one set of chains at S = 12
    t0 = time.perf_counter()
    echo(f"C.1/C.2: {sizes.trace_chains} chains x {sizes.trace_states} states, M = {base.segments}, S = 12")
    trace, _ = trace_chains(solver, bc, sizes.trace_chains, sizes.trace_states, base.seed)
    summary["trace_seconds"] = time.perf_counter() - t0
    c1 = {}
    fig, axes = plt.subplots(1, len(SLICE_LENGTHS), figsize=(5 * len(SLICE_LENGTHS), 3.6))
    hist_rows = []
    for ax, length in zip(np.atleast_1d(axes), SLICE_LENGTHS):
        logs = slice_log_weights(trace, length, sizes.slices, rng, ws.log_scale)
        if logs.size == 0:
            ax.set_title(f"L = {length}: chains too short")
            continue
        finite = logs[np.isfinite(logs)]
        mean, sd = float(finite.mean()), float(finite.std(ddof=1))
        c1[str(length)] = {"slices": int(logs.size), "mean_log": mean, "sd_log": sd}
        counts, edges = np.histogram(finite, bins=60)
        hist_rows += [(length, edges[i], edges[i + 1], int(counts[i])) for i in range(counts.size)]
        ax.hist(finite, bins=edges, color="tab:blue", alpha=0.75)
        xs = np.linspace(edges[0], edges[-1], 200)
        width = edges[1] - edges[0]
        ax.plot(xs, finite.size * width * np.exp(-0.5 * ((xs - mean) / sd) ** 2) / (sd * math.sqrt(2 * math.pi)),
                color="tab:red", lw=1.2, label=f"normal fit, sd {sd:.3g}")
        ax.set_title(f"{logs.size} slices of {length} consecutive states")
        ax.set_xlabel("ln(slice weight)")
        ax.legend(fontsize=8)
    fig.suptitle(f"C.1: log slice weights (M = {base.segments}, {base.weight}, {base.precision})", y=1.03)
    save_figure(fig, out / "c1_slice_histograms.png")
    write_csv(out / "c1_slice_histograms.csv", ["slice_length", "bin_lo", "bin_hi", "count"], hist_rows)
    summary["c1"] = c1

    # C.2: running average, beside generation
    run_log = running_log_mean(trace) + ws.log_scale + log_k
    count = trace.shape[1] * np.arange(1, trace.shape[0] + 1)
    gen_cfg = base.model_copy(update={"solver": "generation", "estimator": "measure",
                                      "midpoint": "bridge" if base.midpoint == "dissertation" else base.midpoint})
    gen = GenerationSolver(gen_cfg, device).run(bc, sizes.generation_paths, base.seed)
    summary["c2"] = {"chain_value_log10": float(run_log[-1] / math.log(10)), "chain_states": int(count[-1]),
                     "generation_log10": gen.log10, "generation_rel_stderr": gen.rel_stderr,
                     "generation_ess": gen.ess, "generation_paths": gen.paths}
    pick = np.unique(np.geomspace(1, count.size, 2000).astype(int) - 1)
    write_csv(out / "c2_running_average.csv", ["paths", "log10_value"],
              [(int(count[i]), float(run_log[i] / math.log(10))) for i in pick])
    fig, ax = plt.subplots(figsize=(6.4, 4))
    ax.plot(count[pick], run_log[pick] / math.log(10), label="chains: running mean x K_M")
    if gen.log10 is not None:
        ax.axhline(gen.log10, color="tab:red", label=f"generation ({gen.paths:.2g} paths)")
        if gen.rel_stderr:
            lo = gen.log10 + math.log10(max(1e-300, 1 - min(gen.rel_stderr, 0.999)))
            hi = gen.log10 + math.log10(1 + gen.rel_stderr)
            ax.axhspan(lo, hi, color="tab:red", alpha=0.2)
    ax.set_xscale("log")
    ax.set_xlabel("paths (chain states, all chains)")
    ax.set_ylabel("log10 G_M")
    ax.set_title(f"C.2: running average (M = {base.segments}, S = 12)")
    ax.legend(fontsize=8)
    save_figure(fig, out / "c2_running_average.png")

    # autocorrelation of log W
    lag = min(sizes.max_lag, trace.shape[0] - 1)
    rho = autocorrelation(trace, lag)
    tau, window = integrated_time(rho)
    summary["autocorrelation"] = {"tau_int_log_w": tau, "window": window,
                                  "reliable": bool(window < lag), "states_per_chain": int(trace.shape[0])}
    write_csv(out / "autocorrelation.csv", ["lag", "rho_log_w"], [(k, float(rho[k])) for k in range(lag + 1)])
    fig, ax = plt.subplots(figsize=(6.4, 4))
    ax.plot(np.arange(lag + 1), rho)
    ax.axvline(window, color="gray", ls=":", label=f"window {window}")
    ax.set_xlabel("lag (states)")
    ax.set_ylabel("autocorrelation of log W")
    ax.set_title(f"tau_int(log W) = {tau:.3g} states (M = {base.segments})")
    ax.legend(fontsize=8)
    save_figure(fig, out / "autocorrelation.png")
    echo(f"  tau_int(log W) = {tau:.4g} states; chain log10 G = {summary['c2']['chain_value_log10']:.4g}, "
         f"generation {gen.log10}")

    # C.3: e_0 against the exact law, for each arclength
    c3 = {}
    rows = []
    fig, axes = plt.subplots(1, len(C3_ARCLENGTHS), figsize=(4.2 * len(C3_ARCLENGTHS), 3.6))
    for ax, s in zip(np.atleast_1d(axes), C3_ARCLENGTHS):
        cfg_s = c3_config(config, s)
        bc_s = boundary_conditions(cfg_s)[0]
        if not bc_s.feasible:
            c3[str(s)] = {"feasible": False}
            continue
        q_len = float(np.linalg.norm(bc_s.q))
        echo(f"C.3: S = {s:g}, |q| = {q_len:.4g}, {sizes.e0_chains} chains")
        pooled, independent = e0_samples(PerturbationSolver(cfg_s, device), bc_s, sizes.e0_chains,
                                         ch.burn_in, sizes.e0_snapshots, sizes.e0_spacing, cfg_s.seed)
        edges = np.linspace(-1.0, 1.0, E0_BINS + 1)
        probs = e0_bin_probabilities(bc_s.n_free, q_len, edges)
        width = edges[1] - edges[0]
        dens, _ = np.histogram(np.clip(pooled, -1, 1), bins=edges)
        dens = dens / (pooled.size * width)
        counts, _ = np.histogram(np.clip(independent, -1, 1), bins=edges)
        stat, dof, p = chi_square(counts, probs)
        c3[str(s)] = {"q": q_len, "samples_pooled": int(pooled.size), "samples_independent": int(independent.size),
                      "chi2": stat, "dof": dof, "p_value": p}
        rows += [(s, edges[i], edges[i + 1], dens[i], probs[i] / width, int(counts[i]),
                  probs[i] * counts.sum()) for i in range(E0_BINS)]
        xs = np.linspace(-1.0, 1.0, 101)
        truth = e0_density(bc_s.n_free, q_len, xs)
        centers = 0.5 * (edges[1:] + edges[:-1])
        ax.step(centers, np.where(dens > 0, dens, np.nan), where="mid", color="tab:blue", label="chains")
        ax.plot(xs, np.where(truth > 0, truth, np.nan), color="tab:red", lw=1, label="exact (C.1-C.2)")
        ax.set_yscale("log")
        ax.set_xlabel("e_0 = T . q-hat")
        ax.set_title(f"S = {s:g}: chi2/dof = {stat:.3g}/{dof}, p = {p:.2g}", fontsize=9)
        ax.legend(fontsize=7)
    fig.suptitle(f"C.3: tangent component along q (M = {base.segments})", y=1.03)
    save_figure(fig, out / "c3_e0_distribution.png")
    write_csv(out / "c3_e0_distribution.csv",
              ["arclength", "bin_lo", "bin_hi", "density_chains", "density_exact",
               "count_independent", "expected_independent"], rows)
    summary["c3"] = c3
    summary["seconds"] = time.perf_counter() - t0
    summary["provenance"] = provenance(config, device, clock, config_file)
    write_atomic(out / "summary.json", json.dumps(_jsonable(summary), indent=2, allow_nan=False) + "\n")
    return summary


def _jsonable(x):
    from fpi_cl.io.output import jsonable
    return jsonable(x)


# --- the coiling study ------------------------------------------------------------------

COILING_CHECKPOINTS = (10 ** 6, 3 * 10 ** 6, 10 ** 7, 3 * 10 ** 7, 10 ** 8)
COILING_CHAINS = 256
ANNEAL_CHAINS = 2048
ANNEAL_TEMPERATURES_PER_STEP = 600     # temperatures per segment (M = 66: 39600)
ANNEAL_MOVES = 10
ANNEAL_POWER = 2.0


def smooth_seed_steps(bc) -> np.ndarray:
    """A smooth planar S-curve of free steps meeting the constraints, like the prior
    work's Bézier seed: β_k at angle φ_k = A sin(2π (k + ½)/N) from q̂ (antisymmetric, so
    the sideways parts cancel), A by bisection so that Σ cos φ_k = |q|."""
    n = bc.n_free
    q = np.asarray(bc.q, dtype=np.float64)
    q_len = float(np.linalg.norm(q))
    axis = e0_axis(bc)
    side = np.cross(axis, [0.0, 0.0, 1.0])
    if np.linalg.norm(side) < 1e-6:
        side = np.cross(axis, [0.0, 1.0, 0.0])
    side /= np.linalg.norm(side)
    shape = np.sin(2.0 * np.pi * (np.arange(n) + 0.5) / n)
    lo, hi = 0.0, math.pi
    if np.cos(hi * shape).sum() > q_len:
        raise ValueError("the S-curve cannot be that short; use a generated seed")
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if np.cos(mid * shape).sum() > q_len else (lo, mid)
    phi = 0.5 * (lo + hi) * shape
    return np.cos(phi)[:, None] * axis + np.sin(phi)[:, None] * side


def constraint_drift(steps: np.ndarray, bc) -> dict:
    """Worst unit-length and end-constraint errors of chain states (units of Δs)."""
    lengths = np.linalg.norm(steps, axis=2)
    ends = steps.sum(axis=1) - np.asarray(bc.q)[None, :]
    return {"max_length_error": float(np.abs(lengths - 1.0).max()),
            "max_end_error": float(np.linalg.norm(ends, axis=1).max())}


def coiling_chains(config: SolveConfig, device, checkpoints, chains: int, seed_kind: str,
                   reproject_every: int, burn_in: int, echo=print) -> list[dict]:
    """Running chain estimates at each checkpoint (total states) for one variant."""
    from fpi_cl.analytic.random_flight import log_normaliser
    from fpi_cl.solvers.perturbation import ChainPlan, PerturbationSolver, attenuation_setup, reduce_chains
    solver = PerturbationSolver(config, device)
    bc = boundary_conditions(config)[0]
    ws = attenuation_setup(config, bc)
    log_k = log_normaliser(bc)
    per_chain = [max(1, n // chains) for n in checkpoints]
    plan = ChainPlan(chains, per_chain[-1], burn_in, 1, reproject_every)
    cs = solver.chain_set(bc, 0, chains, config.seed, ws)
    if seed_kind == "smooth":
        cs.load_steps(smooth_seed_steps(bc))
    else:
        cs.seed_chains()
    rows = []
    start = time.perf_counter()
    launch = 1 << 14
    for n_states, t in zip(checkpoints, per_chain):
        target = burn_in + t
        while cs.moves_done < target:
            cs.advance(min(launch, target - cs.moves_done), plan)
        est = reduce_chains(cs.records(), cs.seed_ok(), t, ws.log_scale, log_k)
        drift = constraint_drift(cs.steps()[cs.seed_ok()], bc)
        row = {"segments": config.segments, "weight": config.weight, "precision": config.precision,
               "solver": "perturbation", "seed_kind": seed_kind, "burn_in": burn_in,
               "reproject_every": reproject_every, "paths": est.chains * t,
               "value": est.value.value, "log10": est.value.log10, "rel_stderr": est.value.rel_stderr,
               "ess": est.value.ess, "chain_mean_log10": est.chain_mean.log10, "tau_int": est.tau_int,
               "seconds": time.perf_counter() - start, **drift}
        rows.append(row)
        echo(f"  M = {config.segments} {config.precision} {seed_kind} reproject {reproject_every}: "
             f"{row['paths']:.3g} states  log10 G = {row['log10']}  ±{row['rel_stderr'] or 0:.2g}  "
             f"ess {row['ess']:.3g}  drift {drift['max_end_error']:.2g}")
    return rows


def coiling_generation(config: SolveConfig, device, checkpoints, echo=print) -> list[dict]:
    from fpi_cl.solvers.generation import GenerationSolver
    cfg = config.model_copy(update={"solver": "generation", "estimator": "measure"})
    solver = GenerationSolver(cfg, device)
    bc = boundary_conditions(cfg)[0]
    rows = []
    for n in checkpoints:
        r = solver.run(bc, n, cfg.seed)
        rows.append({"segments": cfg.segments, "weight": cfg.weight, "precision": cfg.precision,
                     "solver": "generation", "seed_kind": "", "burn_in": "", "reproject_every": "",
                     "paths": r.paths, "value": r.value, "log10": r.log10, "rel_stderr": r.rel_stderr,
                     "ess": r.ess, "chain_mean_log10": "", "tau_int": "", "seconds": r.seconds,
                     "max_length_error": "", "max_end_error": ""})
        echo(f"  M = {cfg.segments} {cfg.precision} generation: {r.paths:.3g} paths  log10 G = {r.log10}"
             f"  ±{r.rel_stderr or 0:.2g}  ess {r.ess:.3g}")
    return rows


COILING_COLUMNS = ["segments", "weight", "precision", "solver", "seed_kind", "burn_in",
                   "reproject_every", "paths", "value", "log10", "rel_stderr", "ess",
                   "chain_mean_log10", "tau_int", "seconds", "max_length_error", "max_end_error"]


def coiling_study(config: SolveConfig, device, out_dir, segments=(18, 66),
                  precisions=("float", "double"), checkpoints=COILING_CHECKPOINTS,
                  chains: int = COILING_CHAINS, generation_checkpoints=None,
                  annealing: bool = True, echo: Callable[[str], None] = print,
                  config_file=None) -> list[dict]:
    """Chains against generation as paths grow: for each M and precision, generation and
    chains from generated seeds with and without re-projection, and (first precision)
    chains from one smooth seed without burn-in, the prior work's set-up, and the
    annealed-importance-sampling reference (`annealed_estimate`). Writes
    coiling[_PRECISION].csv, .json and .png (the suffix when one precision is run)."""
    from fpi_cl.io.output import write_atomic
    from fpi_cl.io.provenance import RunClock, provenance
    clock = RunClock()
    ch = _chain_settings(config)
    reproject = ch.reproject_every or 100
    rows: list[dict] = []
    out = Path(out_dir)
    stem = "coiling" + (f"_{precisions[0]}" if len(precisions) == 1 else "")
    generation_checkpoints = checkpoints if generation_checkpoints is None else generation_checkpoints

    def save():
        write_csv(out / f"{stem}.csv", COILING_COLUMNS, [[r.get(k, "") for k in COILING_COLUMNS] for r in rows])
    for m in segments:
        for precision in precisions:
            cfg = c3_config(config, C3_ARCLENGTHS[0], segments=m, precision=precision)
            echo(f"M = {m}, {precision}")
            rows += coiling_generation(cfg, device, generation_checkpoints, echo)
            save()
            for rep in (reproject, 0):
                rows += coiling_chains(cfg, device, checkpoints, chains, "generated", rep, ch.burn_in, echo)
                save()
            if precision == precisions[0]:
                rows += coiling_chains(cfg, device, checkpoints, chains, "smooth", reproject, 0, echo)
                save()
                if annealing:
                    a = annealed_estimate(cfg, device, ANNEAL_CHAINS, ANNEAL_TEMPERATURES_PER_STEP * cfg.segments,
                                          ANNEAL_MOVES, ANNEAL_POWER, echo=echo)
                    echo(f"  M = {m} {precision} annealed importance sampling: log10 G = {a['log10']:.4g}"
                         f"  ±{a['rel_stderr'] or 0:.2g}  ess {a['ess']:.3g}")
                    rows.append({**{k: "" for k in COILING_COLUMNS}, "segments": m, "weight": cfg.weight,
                                 "precision": precision, "solver": "annealed",
                                 "paths": a["chains"] * a["temperatures"] * a["moves_per_temperature"],
                                 "value": "", "log10": a["log10"], "rel_stderr": a["rel_stderr"],
                                 "ess": a["ess"], "seconds": a["seconds"]})
                    save()
    for m in segments:
        cfg = c3_config(config, C3_ARCLENGTHS[0], segments=m, precision=precisions[0])
        relaxation(cfg, device, out / f"{stem}_relaxation_m{m}", echo=echo)
    plot_coiling(rows, out / f"{stem}.png")
    record = provenance(config, device, clock, config_file)
    write_atomic(out / f"{stem}.json", json.dumps(_jsonable([{**r, "provenance": record} for r in rows]),
                                                  indent=2, allow_nan=False) + "\n")
    return rows


def plot_coiling(rows: list[dict], path: Path) -> None:
    plt = _pyplot()
    ms = sorted({r["segments"] for r in rows})
    fig, axes = plt.subplots(1, len(ms), figsize=(6.2 * len(ms), 4.4), squeeze=False)
    styles = {"float": "-", "double": "--"}
    for ax, m in zip(axes[0], ms):
        groups = {}
        for r in rows:
            if r["segments"] != m or r["log10"] is None:
                continue
            key = (r["solver"], r["precision"], r["seed_kind"], r["reproject_every"])
            groups.setdefault(key, []).append(r)
        for (solver, precision, seed_kind, rep), rs in sorted(groups.items(), key=str):
            xs = [r["paths"] for r in rs]
            ys = [r["log10"] for r in rs]
            if solver == "annealed":
                r = rs[0]
                ax.axhline(r["log10"], color="tab:purple", lw=1.5,
                           label=f"annealed importance sampling (ess {r['ess']:.3g})")
                if r["rel_stderr"]:
                    ax.axhspan(r["log10"] + math.log10(max(1e-300, 1 - min(r["rel_stderr"], 0.999))),
                               r["log10"] + math.log10(1 + r["rel_stderr"]), color="tab:purple", alpha=0.2)
                continue
            if solver == "generation":
                label, color = f"generation ({precision})", "black"
            elif seed_kind == "smooth":
                label, color = f"chains, smooth seed, no burn-in ({precision})", "tab:red"
            else:
                label = f"chains, generated seeds, {'re-projection' if rep else 'no re-projection'} ({precision})"
                color = "tab:blue" if rep else "tab:green"
            err = [abs(r["rel_stderr"] or 0) / math.log(10) for r in rs]
            ax.errorbar(xs, ys, yerr=err, ls=styles.get(precision, "-"), marker="o", ms=3,
                        color=color, label=label, capsize=2)
        ax.set_xscale("log")
        ax.set_xlabel("paths (states)")
        ax.set_ylabel("log10 G_M")
        ax.set_title(f"M = {m}")
        ax.legend(fontsize=6)
    save_figure(fig, path)


def relaxation(config: SolveConfig, device, stem: Path, chains: int = 64, states: int = 1 << 16,
               echo: Callable[[str], None] = print) -> dict:
    """log W along chains from one smooth seed (no burn-in) and from generated seeds:
    quantiles over chains against the move count. Writes STEM.csv and STEM.png."""
    from fpi_cl.solvers.perturbation import PerturbationSolver, ChainPlan
    solver = PerturbationSolver(config, device)
    bc = boundary_conditions(config)[0]
    ch = _chain_settings(config)
    out = {}
    for kind in ("smooth", "generated"):
        plan = ChainPlan(chains, states, 0, 1, ch.reproject_every)
        cs = solver.chain_set(bc, 0, chains, config.seed)
        if kind == "smooth":
            cs.load_steps(smooth_seed_steps(bc))
        else:
            cs.seed_chains()
        start_lw = cs.log_weights()
        trace = cs.advance(states, plan, trace=True).astype(np.float64)
        out[kind] = np.vstack([start_lw[None, :], trace])
    t = np.arange(states + 1)
    pick = np.unique(np.concatenate([[0], np.geomspace(1, states, 400).astype(int)]))
    ln10 = math.log(10)
    rows = []
    for i in pick:
        row = [int(t[i])]
        for kind in ("smooth", "generated"):
            row += list(np.percentile(out[kind][i], [10, 50, 90]) / ln10)
        rows.append(row)
    write_csv(Path(f"{stem}.csv"), ["moves", "smooth_p10_log10_w", "smooth_median_log10_w",
                                    "smooth_p90_log10_w", "generated_p10_log10_w",
                                    "generated_median_log10_w", "generated_p90_log10_w"], rows)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4))
    arr = np.array(rows)
    x = np.maximum(arr[:, 0], 0.5)
    for j, (kind, color) in enumerate((("one smooth seed, no burn-in", "tab:red"),
                                       ("generated seeds", "tab:blue"))):
        ax.plot(x, arr[:, 2 + 3 * j], color=color, label=f"{kind}: median over {chains} chains")
        ax.fill_between(x, arr[:, 1 + 3 * j], arr[:, 3 + 3 * j], color=color, alpha=0.2)
    ax.set_xscale("log")
    ax.set_xlabel("crankshaft moves")
    ax.set_ylabel("log10 W (joints)")
    ax.set_title(f"log W along chains (M = {config.segments}, {config.weight}, 10-90 % band)")
    ax.legend(fontsize=8)
    save_figure(fig, Path(f"{stem}.png"))
    summary = {k: {"start_median_log10_w": float(np.median(v[0]) / ln10),
                   "end_median_log10_w": float(np.median(v[-1]) / ln10)} for k, v in out.items()}
    echo(f"  relaxation M = {config.segments}: " + ", ".join(
        f"{k} {v['start_median_log10_w']:.4g} -> {v['end_median_log10_w']:.4g}" for k, v in summary.items()))
    return summary


# --- an independent reference: annealed importance sampling ---------------------------

def annealed_estimate(config: SolveConfig, device, chains: int = 1024, temperatures: int = 10_000,
                      moves: int = 2, schedule_power: float = 4.0, burn_in: Optional[int] = None,
                      echo: Optional[Callable[[str], None]] = None) -> dict:
    """G_M by annealed importance sampling (Neal 2001) with tempered crankshaft moves:
    each chain starts from μ (a burned-in plain chain), then for β_k = (k/K)^p, k = 1..K,
    adds (β_k − β_{k−1}) log W to its log-weight and makes `moves` Metropolis moves for
    W^{β_k} μ. The mean of the weights estimates E_μ[W] without bias; × K_M it is G_M.
    Unlike plain chains it follows the weight into the region that carries the integral,
    so it is the reference the coiling study measures chains and generation against.
    Returns log10 value, rel_stderr and the weights' effective sample size."""
    from scipy.special import logsumexp
    from fpi_cl.analytic.random_flight import log_normaliser
    from fpi_cl.solvers.perturbation import ChainPlan, PerturbationSolver, attenuation_setup
    solver = PerturbationSolver(config, device)
    bc = boundary_conditions(config)[0]
    ws = attenuation_setup(config, bc)
    ch = _chain_settings(config)
    burn = ch.burn_in if burn_in is None else burn_in
    plan = ChainPlan(chains, 1, 1 << 60, 1, ch.reproject_every or 100)
    cs = solver.chain_set(bc, 0, chains, config.seed, ws)
    cs.seed_chains()
    ok = cs.seed_ok()
    start = time.perf_counter()
    cs.advance(burn, plan)
    betas = np.linspace(0.0, 1.0, temperatures + 1) ** schedule_power
    log_w = np.zeros(chains)
    lw = cs.log_weights()
    for k in range(temperatures):
        log_w += (betas[k + 1] - betas[k]) * lw
        cs.advance(moves, plan, beta=float(betas[k + 1]))
        lw = cs.log_weights()
        if echo and (k + 1) % max(1, temperatures // 5) == 0:
            echo(f"  annealing M = {config.segments}: beta {betas[k + 1]:.3g}, "
                 f"median log10 W {np.median(lw[ok]) / math.log(10):.4g}")
    log_w = log_w[ok]
    n = log_w.size
    log_sum = logsumexp(log_w)
    log_sum2 = logsumexp(2.0 * log_w)
    ess = math.exp(2.0 * log_sum - log_sum2)
    rel = math.sqrt(max(n * math.exp(log_sum2 - 2.0 * log_sum) - 1.0, 0.0) / (n - 1)) if n > 1 else None
    log_value = log_sum - math.log(n) + ws.log_scale + log_normaliser(bc)
    return {"segments": config.segments, "weight": config.weight, "precision": config.precision,
            "solver": "annealed", "chains": n, "temperatures": temperatures,
            "moves_per_temperature": moves, "schedule_power": schedule_power,
            "log10": log_value / math.log(10), "rel_stderr": rel, "ess": ess,
            "final_median_log10_w": float(np.median(lw[ok]) / math.log(10)),
            "seconds": time.perf_counter() - start}
