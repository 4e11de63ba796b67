"""A numpy prototype for the forward solver's hard case, quasi-ballistic tissue (g = 0.9,
μs 1/mm; docs/physical.md §5, docs/method.md §5.8): not a kernel yet, kept so that its
numbers can be re-measured and as the mirror a kernel would start from.

    python -m fpi_cl.studies.tissue_guide [--paths N] [--segments 130] [--arclength 12,28]

The walk is the forward solver's (ε = 0, direction integrated, `placement: joints`): the
scattering counts of all joints are drawn first, so every run (a straight stretch of n_c
segments between scatterings) is known, and the closing pair is the last two runs. Two
changes against the kernel's bridge guide (kernels/forward.cl):

1. **The look-ahead uses the exact moments of the HG walk.** With γ_c = g^{k_c} the mean
   cosine across the scatterings that start run c, what is left after run c given its
   direction T has mean m_c T, m_c = Σ_{i>c} n_i Π_{l=c+1..i} γ_l, and second moment
   Σ_{i>c} n_i (n_i + 2 m_i) E[T_i T_iᵀ]. HG's second Legendre moment is the square of its
   first (g^2 = (g)^2), and that makes the covariance exactly isotropic:
   σ_c² I, σ_c² = (T_c − m_c²)/3 with T_c = Σ_{i>c} n_i (n_i + 2 m_i) (both by one backward
   recursion, `remaining_moments`). The Gaussian look-ahead of run c's direction is then
   ψ(T) ∝ exp((n_c + m_c) T·D / σ_c²), D the span still to go; for g = 0 it is the
   kernel's bridge tilt.
2. **The proposal is HG(g^k) itself, tilted on a grid** (`tilted_hg_grid`): cells of equal
   HG probability, N_u in the HG's inverse-CDF coordinate and N_φ in azimuth, weighed by ψ
   at their centres; a cell is picked by its weight and the direction drawn uniformly in its
   (u, φ), so q = p_HG · N w_cell / Σ w exactly and p_HG/q = Σ w / (N w_cell). No vMF
   stand-in for HG's sharp forward peak, which the kernel's mixture needs.
   The closing pair's azimuth ψ on its circle is drawn the same way, from a grid weighed by
   the two closing joints' HG factors.

It prints the estimate and ESS beside the kernel's `none` and `bridge` guides (`fpi_cl.solve`)
and the variance of each guided run's log p/q by its place from the end of the walk, which
is where the weight's variance builds.
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np

from fpi_cl.model.frame import frame_basis
from fpi_cl.reference.forward import ForwardCase, closing_log_weight, hg_sample, hg_sample_cos

CASE = dict(weight="physical", solver="forward", length_unit="mm",
            medium=dict(sigma_a=0.01, sigma_b=1.0, g=0.9, epsilon=0.0),
            source=dict(position=[0, 0, 0], direction=[1, 0, 0]))
RECEIVERS = ([10.5, 0.0, 0.0], [5.0, 5.0, 0.0])


def grid_directions(d, gk, nu: int, nphi: int) -> np.ndarray:
    """The cell centres of tilted_hg_grid: (P, nu·nphi, 3), u-major."""
    e1, e2 = frame_basis(d)
    c = hg_sample_cos(gk[:, None], ((np.arange(nu) + 0.5) / nu)[None, :])
    s = np.sqrt(np.maximum(0.0, 1.0 - c * c))
    ang = 2.0 * np.pi * (np.arange(nphi) + 0.5) / nphi
    ring = (np.cos(ang)[None, None, :, None] * e1[:, None, None, :]
            + np.sin(ang)[None, None, :, None] * e2[:, None, None, :])
    t = c[:, :, None, None] * d[:, None, None, :] + s[:, :, None, None] * ring
    return t.reshape(d.shape[0], nu * nphi, 3)


def tilted_hg_grid(rng, d, gk, log_psi, nu: int = 16, nphi: int = 16):
    """A direction from q = p_HG(·|d; gk) · N w_cell / Σ w, w = exp(log_psi) at the cell
    centres (cells of equal HG probability), and log p_HG/q at it."""
    p = d.shape[0]
    lw = log_psi(grid_directions(d, gk, nu, nphi))
    w = np.exp(lw - lw.max(axis=1, keepdims=True))
    cdf = np.cumsum(w, axis=1)
    total = cdf[:, -1]
    cell = np.minimum((cdf < (rng.random(p) * total)[:, None]).sum(axis=1), nu * nphi - 1)
    u = (cell // nphi + rng.random(p)) / nu
    phi = (cell % nphi + rng.random(p)) / nphi
    return hg_sample(d, gk, u, phi), np.log(total / (nu * nphi)) - np.log(w[np.arange(p), cell])


def remaining_moments(n, gam):
    """(m, T) per run: m_c = Σ_{i>c} n_i Π_{l=c+1..i} γ_l and T_c = Σ_{i>c} n_i (n_i + 2 m_i),
    by the backward recursion m_c = γ_{c+1}(n_{c+1} + m_{c+1}), T_c = T_{c+1} + n_{c+1}(n_{c+1} + 2 m_{c+1})."""
    m = np.zeros((n.shape[0], n.shape[1] + 1))
    t = np.zeros_like(m)
    for c in range(n.shape[1] - 2, -1, -1):
        n1 = n[:, c + 1]
        m[:, c] = gam[:, c + 1] * (n1 + m[:, c + 1])
        t[:, c] = t[:, c + 1] + n1 * (n1 + 2.0 * m[:, c + 1])
    return m, t


def walk(segments: int, arclength: float, receiver, medium: dict, paths: int, seed: int,
         nu: int = 16, nphi: int = 16, ncircle: int = 64):
    """Weights of `paths` walks (n(x_R, S) per path: their mean is the estimate), and per
    guided run (its place from the end, its log p/q)."""
    rng = np.random.default_rng(seed)
    g = medium["g"]
    ds = arclength / segments
    target = np.asarray(receiver, float) / ds
    k = rng.poisson(medium["sigma_b"] * ds, size=(paths, segments - 1))    # joints 1..M−1
    change = k > 0
    runs = change.sum(axis=1)                  # changes C; runs 0..C, the pair is C−1, C
    width = runs.max() + 2
    start = np.full((paths, width), segments)
    count = np.zeros((paths, width), dtype=np.int64)
    start[:, 0] = 0
    rows, cols = np.nonzero(change)
    index = np.cumsum(change, axis=1)[rows, cols]
    start[rows, index] = cols + 1
    count[rows, index] = k[rows, cols]
    n = np.diff(start, axis=1).astype(float)
    live = np.arange(width - 1)[None, :] <= runs[:, None]
    n = np.where(live, n, 0.0)
    gam = np.where(live, np.power(g, np.maximum(count[:, :-1], 1).astype(float)), 0.0)
    m, second = remaining_moments(n, gam)
    var = np.maximum(second - m * m, 0.75) / 3.0           # floor: a quarter segment², per axis
    d = np.tile(np.asarray(CASE["source"]["direction"], float), (paths, 1))
    x = n[:, :1] * d
    log_w = np.zeros(paths)
    steps = []
    for c in range(1, runs.max() - 1):
        guided = c <= runs - 2
        span = target - x
        pull = (n[:, c] + m[:, c]) / var[:, c]
        t, ratio = tilted_hg_grid(rng, d, gam[:, c],
                                  lambda dirs: pull[:, None] * np.einsum("pnk,pk->pn", dirs, span),
                                  nu, nphi)
        log_w += np.where(guided, ratio, 0.0)
        steps.append((runs - 2 - c, np.where(guided, ratio, np.nan)))
        d = np.where(guided[:, None], t, d)
        x = x + np.where(guided[:, None], n[:, c:c + 1] * t, 0.0)
    # the closing pair on its circle (reference.forward.closing_log_weight), ψ from a grid
    # weighed by the pair's own log weight
    ar = np.arange(paths)
    a_run = np.maximum(runs - 1, 0)
    closing_case = ForwardCase(segments, target, d[0], None, medium["sigma_b"] * ds, g, 0.0)

    def closing(psi):                          # log weight of the pair at ψ, and feasible
        lw, feasible, _ = closing_log_weight(target - x, n[ar, a_run], n[ar, runs],
                                             (runs - 1).astype(float), d, count[ar, a_run],
                                             count[ar, runs], psi, closing_case)
        return lw, feasible

    grid = np.stack([closing(np.full(paths, (j + 0.5) / ncircle))[0] for j in range(ncircle)], axis=1)
    w = np.exp(grid - grid.max(axis=1, keepdims=True))
    cdf = np.cumsum(w, axis=1)
    cell = np.minimum((cdf < (rng.random(paths) * cdf[:, -1])[:, None]).sum(axis=1), ncircle - 1)
    psi = (cell + rng.random(paths)) / ncircle
    log_q = np.log(w[ar, cell]) - np.log(cdf[:, -1] / ncircle)          # density of ψ on [0, 1)
    lw, feasible = closing(psi)
    log_w += lw - log_q
    scale = ds ** -3 * math.exp(-medium["sigma_a"] * arclength)
    return np.where(feasible, np.exp(log_w), 0.0) * scale, steps


def summary(w) -> tuple:
    mean = float(w.mean())
    ess = float(w.sum() ** 2 / max((w * w).sum(), 1e-300))
    return mean, (float(w.std() / math.sqrt(w.size)) / mean if mean > 0 else math.nan), ess


def run(paths: int, segments: int, arclengths, kernel_paths: int, seed: int = 7) -> list:
    import fpi_cl
    rows = []
    for receiver in RECEIVERS:
        for s in arclengths:
            t0 = time.perf_counter()
            w, steps = walk(segments, s, receiver, CASE["medium"], paths, seed)
            seconds = time.perf_counter() - t0
            value, rel, ess = summary(w)
            row = {"receiver": receiver, "arclength": s, "study": value, "study_rel_stderr": rel,
                   "study_ess": ess, "study_paths": paths, "study_seconds": seconds}
            by_place = {}
            for place, ratio in steps:
                for p in range(6):
                    v = ratio[(place == p) & np.isfinite(ratio)]
                    by_place.setdefault(p, []).append(v)
            row["log_ratio_variance_from_end"] = [float(np.var(np.concatenate(by_place[p])))
                                                  for p in range(6)]
            for guide in ("none", "bridge"):
                cfg = {**CASE, "segments": segments, "arclength": s, "paths": kernel_paths,
                       "seed": 1, "receiver": dict(position=receiver, direction="integrate"),
                       "forward": {"guide": guide}}
                r = fpi_cl.solve(cfg)[0]
                row.update({guide: 10 ** r.log10 if r.log10 is not None else 0.0,
                            f"{guide}_ess": r.ess, f"{guide}_paths": kernel_paths,
                            f"{guide}_seconds": r.seconds})
            rows.append(row)
            print(f"receiver {receiver} S {s:g}: study {value:.4g} (±{100 * rel:.0f} %, ESS {ess:.1f} "
                  f"of {paths}, {seconds:.1f} s) | kernel none ESS {row['none_ess']:.1f}, bridge ESS "
                  f"{row['bridge_ess']:.1f} of {kernel_paths} | var log p/q by run from the end: "
                  + " ".join(f"{v:.2f}" for v in row["log_ratio_variance_from_end"]), flush=True)
    return rows


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--paths", type=int, default=4000)
    p.add_argument("--kernel-paths", type=int, default=100_000)
    p.add_argument("--segments", type=int, default=130)
    p.add_argument("--arclength", default="12,28")
    args = p.parse_args(argv)
    run(args.paths, args.segments, [float(v) for v in args.arclength.split(",")], args.kernel_paths)


if __name__ == "__main__":
    main()
