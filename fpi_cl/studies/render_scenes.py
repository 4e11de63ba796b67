"""Every render scene with both samplers, in one process (docs/method.md §6.8):

    python -m fpi_cl.studies.render_scenes [CONFIG ...]     (default: configs/render/*.yaml)

For each config at its own size and paths per pixel: the wall time of set-up and render,
the median relative error, the share of pixels with ESS >= 100 and the median ESS, with
`sampler: generator` and then `sampler: guided`; one JSON line per render, then a table.
About 25 minutes for the 24 shipped scenes on a 2-core CPU.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

SAMPLERS = ("generator", "guided")


def measure(path, device, sampler: str) -> dict:
    from fpi_cl.config.scene import parse_render_config
    from fpi_cl.render.renderer import Renderer, prepare_scene
    scene = prepare_scene(path)
    cfg = parse_render_config({**scene.config.model_dump(exclude_none=True), "sampler": sampler},
                              str(path))
    t0 = time.perf_counter()
    res = Renderer(cfg, device, media=scene.media).run()
    wall = time.perf_counter() - t0
    summary = res.error_summary()
    ess = res.ess.ravel()
    lit = np.isfinite(res.log10)
    return {"scene": Path(path).stem, "sampler": sampler, "seconds": round(wall, 2),
            "rel_stderr_median": summary["rel_stderr_median"],
            "ess_at_least_100": float(np.mean(ess >= 100)), "ess_median": float(np.median(ess)),
            "zero_pixels": summary["zero_pixels"],
            "log10_range": [float(res.log10[lit].min()), float(res.log10[lit].max())] if lit.any() else None}


def main(argv=None):
    from fpi_cl.device.opencl import open_device
    args = sys.argv[1:] if argv is None else argv
    repo = Path(__file__).resolve().parents[2]
    configs = args or sorted(str(p) for p in (repo / "configs" / "render").glob("*.yaml"))
    device = open_device(None)
    rows = {}
    for path in configs:
        for sampler in SAMPLERS:
            row = measure(path, device, sampler)
            rows.setdefault(row["scene"], {})[sampler] = row
            print(json.dumps(row), flush=True)
    print(f"\n{'scene':22} {'generator s':>11} {'rel':>6} {'ESS>=100':>8}   {'guided s':>8} {'x':>5} "
          f"{'rel':>6} {'ESS>=100':>8} {'ESS med':>8}")
    for name, r in rows.items():
        g, n = r["generator"], r["guided"]
        print(f"{name:22} {g['seconds']:11.1f} {g['rel_stderr_median']:6.3f} {g['ess_at_least_100']:8.1%}   "
              f"{n['seconds']:8.1f} {n['seconds'] / g['seconds']:5.1f} {n['rel_stderr_median']:6.3f} "
              f"{n['ess_at_least_100']:8.1%} {n['ess_median']:8.0f}")


if __name__ == "__main__":
    main()
