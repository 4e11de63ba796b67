"""The numpy prototype of the forward solver's bridge guide (`forward: {guide: bridge}`,
docs/method.md §5.8, docs/physical.md §7), kept as a second, independent sampler of it
(numpy's generator, not Philox; the runs drawn at their start rather than their end).

    python -m fpi_cl.studies.bridge_guide [--paths N] [--segments 258,1032] [--arclength 24,40]

Case: configs/physical/tof_isotropic.yaml (g = 0, μs 5/mm, μa 0.01/mm, receiver (5, 5, 0)
mm, ε = 0, direction integrated). With ε = 0 and g = 0 a walk is a chain of runs of n_c
segments in isotropic directions T_c, and the scattering counts of every joint are drawn
before the walk, so every run's length is known when its direction is drawn. What is left
to go after run c, Σ_{c' > c} n_{c'} T_{c'}, has mean 0 and covariance V_c I with V_c =
Σ_{c' > c} n_{c'}² / 3: approximated as Gaussian, the direction of run c given the end
point is ∝ exp(n_c T_c·D / V_c), a vMF of concentration κ = n_c |D| / V_c about D̂ (D the
span still to go, in segments). The prototype draws the runs before the closing pair from
a·uniform + (1 − a)·vMF(κ), weighs uniform/q, and closes on the receiver as the kernel
does. It prints its estimate and ESS beside the kernel's `none` and `diffusion` guides on
the same case (`fpi_cl.solve`).
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np

from fpi_cl.model.frame import frame_basis
from fpi_cl.reference.render_sampler import circle_dir, vmf_sample

CONFIG = "configs/physical/tof_isotropic.yaml"
LOG_4PI = math.log(4.0 * math.pi)


def _about(axis, cos_t, u_phi):
    """Unit vectors at cos θ = cos_t from `axis`, azimuth 2π u_phi."""
    e1, e2 = frame_basis(axis)
    s = np.sqrt(np.maximum(0.0, 1.0 - cos_t * cos_t))
    v = cos_t[:, None] * axis + s[:, None] * circle_dir(u_phi, e1, e2)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _log_vmf(c, kappa):
    k = np.maximum(kappa, 1e-12)
    return np.log(k / (2.0 * math.pi)) - np.log(-np.expm1(-2.0 * k)) + k * (c - 1.0)


def bridge_walk(segments: int, target, mean: float, paths: int, seed: int, defensive: float = 0.1):
    """Weights (units of Δs, without Δs^{-3} e^{-σ_a S}) of `paths` bridge-guided walks,
    g = 0, ε = 0, direction integrated, source along +x."""
    rng = np.random.default_rng(seed)
    m, n = segments, paths
    target = np.asarray(target, dtype=np.float64)
    change = rng.poisson(mean, size=(n, m - 1)) > 0          # joints 1 .. M−1
    a_index = change.sum(1) - 1                              # the closing pair's first change
    joints = np.arange(1, m)
    # the run after each joint: the next change's joint (or M) minus this one
    next_change = np.full((n, m), m)
    upcoming = np.full(n, m)
    for j in range(m - 1, 0, -1):
        next_change[:, j] = upcoming
        upcoming = np.where(change[:, j - 1], j, upcoming)
    run = next_change[:, 1:] - joints[None, :]
    # Σ n² over the runs that start after joint j
    later = np.zeros((n, m))
    acc = np.zeros(n)
    for j in range(m - 1, 0, -1):
        later[:, j] = acc
        acc = acc + np.where(change[:, j - 1], run[:, j - 1].astype(np.float64) ** 2, 0.0)
    d = np.tile([1.0, 0.0, 0.0], (n, 1))
    x = np.zeros((n, 3))
    log_w = np.zeros(n)
    seen = np.zeros(n, dtype=np.int64)
    known, n_a, n_b = np.zeros((n, 3)), np.zeros(n), np.zeros(n)
    for i in range(m):
        phase = np.where(seen < a_index, 0, np.where(seen == a_index, 1, np.where(seen == a_index + 1, 2, 3)))
        known += np.where((phase == 0)[:, None], d, 0.0)
        n_a += phase == 1
        n_b += phase == 2
        x = x + d
        if i == m - 1:
            break
        ch = change[:, i]
        seen_new = seen + ch
        forward = ch & (seen_new < a_index)
        u = rng.random((3, n))
        to_go = target - x
        dist = np.linalg.norm(to_go, axis=1)
        kappa = run[:, i] * dist / np.maximum(later[:, i + 1] / 3.0, 1e-9)
        axis = to_go / np.maximum(dist, 1e-12)[:, None]
        uniform = _about(d, 2.0 * u[0] - 1.0, u[1])
        steered = vmf_sample(axis, kappa, u[0], u[1])
        new = np.where((u[2] < defensive)[:, None], uniform, steered)
        log_q = np.logaddexp(math.log(defensive) - LOG_4PI,
                             math.log1p(-defensive) + _log_vmf(np.sum(new * axis, 1), kappa))
        log_w += np.where(forward, -LOG_4PI - log_q, 0.0)
        d = np.where(forward[:, None], new, d)
        seen = seen_new
    # the closure (fpi_cl/reference/forward.py): two uniform turns, 2π/(n_a n_b |r|)
    r = target - known
    length = np.linalg.norm(r, axis=1)
    na, nb = np.maximum(n_a, 1.0), np.maximum(n_b, 1.0)
    cos_a = (length ** 2 + na ** 2 - nb ** 2) / (2.0 * na * np.maximum(length, 1e-300))
    feasible = (a_index >= 1) & (n_a > 0) & (n_b > 0) & (np.abs(cos_a) < 1.0) & (length > 0)
    log_w = log_w - 2.0 * LOG_4PI + math.log(2.0 * math.pi) - np.log(na * nb * np.maximum(length, 1e-300))
    return np.where(feasible, np.exp(log_w), 0.0), float(np.mean(feasible))


def run(paths: int, segments, arclengths, seed: int = 2) -> list:
    from fpi_cl.config.solve import load_solve_config
    import fpi_cl
    base = load_solve_config(CONFIG)
    m = base.medium
    rows = []
    for count in segments:
        for s in arclengths:
            ds = s / count
            t0 = time.perf_counter()
            w, feasible = bridge_walk(count, np.asarray(base.receiver.position) / ds, m.sigma_b * ds,
                                      paths, seed)
            seconds = time.perf_counter() - t0
            scale = ds ** -3 * math.exp(-m.sigma_a * s)
            value = float(w.mean() * scale)
            row = {"segments": count, "arclength": s, "bridge": value,
                   "bridge_rel_stderr": float(w.std() / math.sqrt(paths) * scale / value) if value > 0 else None,
                   "bridge_ess": float(w.sum() ** 2 / max((w * w).sum(), 1e-300)),
                   "bridge_feasible": feasible, "bridge_seconds": seconds}
            for guide in ("none", "diffusion"):
                cfg = {**base.model_dump(exclude_none=True), "segments": count, "arclength": s,
                       "paths": paths, "forward": {"guide": guide}}
                cfg.pop("sweep", None)
                r = fpi_cl.solve(cfg)[0]
                row.update({guide: float(10 ** r.log10) if r.log10 is not None else 0.0,
                            f"{guide}_ess": r.ess, f"{guide}_seconds": r.seconds})
            rows.append(row)
            print(row, flush=True)
    return rows


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--paths", type=int, default=20000)
    p.add_argument("--segments", default="258,1032")
    p.add_argument("--arclength", default="24,40")
    args = p.parse_args(argv)
    run(args.paths, [int(v) for v in args.segments.split(",")],
        [float(v) for v in args.arclength.split(",")])


if __name__ == "__main__":
    main()
