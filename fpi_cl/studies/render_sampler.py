"""The render's two samplers, `guided` and `generator`, pixel by pixel in one process
(docs/method.md §6.8):

    python -m fpi_cl.studies.render_sampler [--pixels 0,5,9.4] [--samples 20000] [--repeats 5]
                                            [--segments 18] [--reference]

The scene is configs/render/beam_spread.yaml's (ε = 0.075, σ_b 0.1, σ_a 0.04, a plane 10
units away, S ≤ 4 S_min, `segments` M); a pixel is given by its offset x from the axis on
the plane. For each: `repeats` renders of `samples` samples with each sampler (seeds 1 …),
each run's value, relative standard error and ESS, and the seconds to a 5 % relative error
(time × (error / 5 %)², meaningful only where the ESS is healthy).

--reference adds an independent value for the on-axis pixel: the quadrature
E = 2π ∫ sin θ cos θ ∫ G(S, θ) dS dθ over Gauss–Legendre nodes in θ (four panels) and in log u
(S = S_min (1 + 3u)), with G at each node from `fpi_cl.solve`'s tempered SMC solver (its
own weights, attenuation and standard errors; not a render). Minutes at M = 10.
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np

MEDIUM = dict(sigma_a=0.04, sigma_b=0.1, mu=1.0, epsilon=0.075)
DISTANCE, MAX_FACTOR = 10.0, 4.0


def pixel_keys(x: float, segments: int, samples: int, seed: int, sampler: str) -> dict:
    return dict(segments=segments, paths_per_pixel=samples, seed=seed, sampler=sampler,
                emitter=dict(position=[0, 0, 0], direction=[0, 0, 1]),
                receiver=dict(center=[x, 0.0, DISTANCE], normal=[0, 0, 1], up=[0, 1, 0],
                              width=0.01, height=0.01, pixels=[1, 1]),
                arclength=dict(max_factor=MAX_FACTOR, sampling="log"), medium=MEDIUM)


def render_pixel(device, keys: dict):
    from fpi_cl.config.scene import parse_render_config
    from fpi_cl.render.renderer import Renderer
    res = Renderer(parse_render_config(keys), device).run()
    return (10.0 ** float(res.log10[0, 0]), float(res.rel_stderr[0, 0]), float(res.ess[0, 0]),
            res.seconds["render"])


def on_axis_pixel_quadrature(solver, segments: int, distance: float, theta, w_theta, n_u: int,
                             u_min: float, max_factor: float, paths: int, seed: int = 7):
    """(E, variance) of the pixel on the axis of a beam along +z from the origin, the plane
    `distance` away: E = 2π ∫ sin θ cos θ ∫ G(S, θ) dS dθ on the θ nodes given and n_u
    Gauss–Legendre nodes in log u over [u_min, 1] (S = S_min (1 + (max_factor − 1) u)),
    with G and its standard error from `solver.run` at each node."""
    from numpy.polynomial.legendre import leggauss
    from fpi_cl.config.scene import arclength_min
    from fpi_cl.model.geometry import BoundaryCondition
    gu, wu = leggauss(n_u)
    log_lo = math.log(u_min)
    u = np.exp((gu + 1) / 2 * -log_lo + log_lo)
    w_u = wu / 2 * -log_lo * u
    total, var = 0.0, 0.0
    for a, wa in zip(theta, w_theta):
        wr = (math.sin(a), 0.0, math.cos(a))
        s_min = float(arclength_min([0, 0, 0], [0, 0, 1], [0, 0, distance], wr, segments))
        span = (max_factor - 1.0) * s_min
        for b, wb in zip(u, w_u):
            bc = BoundaryCondition(s_min + b * span, segments, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0),
                                   (0.0, 0.0, distance), wr)
            r = solver.run(bc, paths, seed)
            g = 10.0 ** r.log10 if r.log10 is not None else 0.0
            f = 2 * math.pi * math.sin(a) * math.cos(a) * span * wa * wb
            total += f * g
            var += (f * g * (r.rel_stderr or 0.0)) ** 2
    return total, var


def smc_reference(device, segments: int, n_theta: int = 6, n_u: int = 12, paths: int = 4096):
    """(E, standard error) of the on-axis pixel from SMC solves on a (θ, log u) grid."""
    from numpy.polynomial.legendre import leggauss
    from fpi_cl.config.solve import parse_solve_config
    from fpi_cl.solvers.smc import SmcSolver
    solver = SmcSolver(parse_solve_config(dict(segments=segments, solver="smc", medium=MEDIUM,
                                                arclength=2.0 * DISTANCE)), device)
    # θ panels: G is sharp near the axis (straight paths), broad beyond (one kink).
    gt, wt = leggauss(n_theta)
    edges = np.radians([0.0, 3.0, 12.0, 40.0, 90.0])
    theta = np.concatenate([lo + (gt + 1) * (hi - lo) / 2 for lo, hi in zip(edges, edges[1:])])
    w_theta = np.concatenate([wt * (hi - lo) / 2 for lo, hi in zip(edges, edges[1:])])
    total, var = on_axis_pixel_quadrature(solver, segments, DISTANCE, theta, w_theta, n_u, 1e-7,
                                          MAX_FACTOR, paths)
    return total, math.sqrt(var)


def main(argv=None):
    from fpi_cl.device.opencl import open_device
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pixels", default="0,5,9.4")
    ap.add_argument("--samples", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--segments", type=int, default=18)
    ap.add_argument("--reference", action="store_true")
    args = ap.parse_args(argv)
    device = open_device(None)
    print(f"M = {args.segments}, ε = {MEDIUM['epsilon']}, {args.samples} samples per run, "
          f"{args.repeats} runs, device {device.label}")
    print(f"{'x':>5} {'angle':>6} {'sampler':>9} {'value':>10} {'rel.err':>8} {'ESS':>7} "
          f"{'seconds':>8} {'s to 5%':>8}")
    for x in (float(v) for v in args.pixels.split(",")):
        angle = math.degrees(math.atan2(x, DISTANCE))
        for sampler in ("generator", "guided"):
            for seed in range(1, args.repeats + 1):
                v, rel, ess, sec = render_pixel(device, pixel_keys(x, args.segments, args.samples,
                                                                   seed, sampler))
                print(f"{x:5.1f} {angle:5.1f}° {sampler:>9} {v:10.4g} {rel:8.3f} {ess:7.0f} "
                      f"{sec:8.3f} {sec * (rel / 0.05) ** 2:8.2f}", flush=True)
    if args.reference:
        t0 = time.perf_counter()
        e, se = smc_reference(device, args.segments)
        print(f"on-axis SMC quadrature: {e:.5g} ± {se:.2g} ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
