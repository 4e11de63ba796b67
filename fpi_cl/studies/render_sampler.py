"""The weight-aware render sampler's design (fpi_cl/reference/render_sampler.py) against
today's render sampler, pixel by pixel (docs/method.md §6.8), in one process:

    python -m fpi_cl.studies.render_sampler [--pixels 0,5,9.4] [--samples 20000] [--repeats 5]

The scene is configs/render/beam_spread.yaml's (M = 18, ε = 0.075, σ_b 0.1, σ_a 0.04, a
plane 10 units away, S ≤ 4 S_min); a pixel is given by its offset x from the axis on the
plane. For each: `repeats` independent renders of `samples` samples with today's sampler
(the device) and with the new one (numpy), each run's value, relative standard error and
ESS, and the time per sample. Today's sampler is no reference at ε = 0.075 (its ESS is
1-10), so the table shows the spread of both, not a z-score.
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np

MEDIUM = dict(sigma_a=0.04, sigma_b=0.1, mu=1.0, epsilon=0.075)
SEGMENTS, DISTANCE = 18, 10.0
GUIDED = dict(drift=0.5, aim_conc=100.0, broad_floor=2.0, defensive=0.05)


def todays_pixel(device, x: float, samples: int, seed: int):
    from fpi_cl.config.scene import parse_render_config
    from fpi_cl.render.renderer import Renderer
    keys = dict(segments=SEGMENTS, paths_per_pixel=samples, seed=seed,
                emitter=dict(position=[0, 0, 0], direction=[0, 0, 1]),
                receiver=dict(center=[x, 0.0, DISTANCE], normal=[0, 0, 1], up=[0, 1, 0],
                              width=0.01, height=0.01, pixels=[1, 1]),
                arclength=dict(max_factor=4.0, sampling="log"), medium=MEDIUM)
    t0 = time.perf_counter()
    res = Renderer(parse_render_config(keys), device).run()
    seconds = time.perf_counter() - t0
    return (10.0 ** float(res.log10[0, 0]), float(res.rel_stderr[0, 0]), float(res.ess[0, 0]),
            seconds / samples)


def new_pixel(x: float, samples: int, seed: int):
    from fpi_cl.reference import render_sampler as rs
    px = rs.Pixel(SEGMENTS, [0, 0, 0], [0, 0, 1], [x, 0.0, DISTANCE], [0, 0, 1],
                  sigma_a=MEDIUM["sigma_a"], sigma_b=MEDIUM["sigma_b"], mu=MEDIUM["mu"],
                  eps=MEDIUM["epsilon"])
    t0 = time.perf_counter()
    value, rel, ess = rs.summarise(rs.run_pixel(px, samples, seed=seed, opt=rs.Options(**GUIDED)))
    return value, rel, ess, (time.perf_counter() - t0) / samples


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pixels", default="0,5,9.4", help="offsets from the axis on the plane")
    ap.add_argument("--samples", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--device", default=None)
    args = ap.parse_args(argv)
    from fpi_cl.device.opencl import open_device
    device = open_device(args.device)
    print(f"M = {SEGMENTS}, medium {MEDIUM}, {args.samples} samples per run, {args.repeats} runs")
    print("| pixel | sampler | values | rel. error | ESS | time per sample |")
    print("|---|---|---|---|---|---|")
    for x in (float(v) for v in args.pixels.split(",")):
        angle = math.degrees(math.atan2(x, DISTANCE))
        for name, run in (("today (device)", lambda s: todays_pixel(device, x, args.samples, s)),
                          ("weight-aware (numpy)", lambda s: new_pixel(x, args.samples, 100 + s))):
            rows = [run(seed) for seed in range(1, args.repeats + 1)]
            print(f"| x = {x:g} ({angle:.1f}°) | {name} | "
                  + " ".join(f"{r[0]:.3g}" for r in rows) + " | "
                  + " ".join(f"{r[1]:.2g}" for r in rows) + " | "
                  + " ".join(f"{r[2]:.0f}" for r in rows) + f" | {np.mean([r[3] for r in rows]) * 1e6:.3g} µs |",
                  flush=True)


if __name__ == "__main__":
    main()
