"""fpi-cl from Python: a small solve sweep as arrays, and a tiny render (docs/api.md).

    python docs/examples/api_example.py          # prints; writes nothing
    python docs/examples/api_example.py OUT      # also writes the render's files into OUT/

Seconds on a 2-core CPU: 2 arclengths x 2 receiver angles at M = 6 with 4096 paths each,
and the demo scene at 4 x 3 pixels, 256 paths per pixel. The numbers are not converged;
they show the shapes and names.
"""
import sys
from pathlib import Path

import fpi_cl

REPO = Path(__file__).resolve().parents[2]

# The dissertation's validation environment (Table 5.1), as a dict instead of a file.
config = {
    "solver": "generation", "weight": "fpi-rt", "segments": 6, "paths": 4096, "seed": 1,
    "medium": {"sigma_a": 0.004, "sigma_b": 0.1, "mu": 1.0, "epsilon": 0.075},
    "source": {"position": [0, 0, 0], "direction": [1, 0, 0]},
    "receiver": {"position": [10, 0, 0], "direction": [1, 0, 0]},
    "sweep": {"arclength": [11.0, 14.0], "receiver_angle_deg": [0.0, 45.0]},
}

done = []
results = fpi_cl.solve(config, progress=lambda paths, total: done.append(paths))   # or True
print(f"{len(results)} conditions, {done[-1]} of {results.paths.sum()} paths reported")

# Still the list of Result it always was ...
for r in results:
    print(f"S = {r.arclength:g}, angle = {r.receiver_angle_deg:g}: {r.value} ± {r.rel_stderr:.2g}")

# ... and arrays on the grid: axis 0 arclength, axis 1 receiver angle.
print("arclength", results.arclength, "receiver_angle_deg", results.receiver_angle_deg)
print("mantissa\n", results.mantissa.round(4), "\nexponent\n", results.exponent)
print("log10\n", results.log10, "\nrel_stderr\n", results.rel_stderr, "\ness\n", results.ess)

try:
    ds = results.to_xarray()            # pip install 'fpi-cl[xarray]'
    print(ds["log10"].sel(arclength=14.0, receiver_angle_deg=45.0).item())
except ImportError as err:
    print(err)

# A render: arrays back, files only with out=.
out = sys.argv[1] if len(sys.argv) > 1 else None
images = fpi_cl.render(REPO / "configs" / "render" / "demo.yaml", out=out, paths_per_pixel=256,
                       settings=["receiver.pixels=[4,3]", "segments=6"])
print("render", images.log10.shape, "log10 max", images.statistics["value"]["log10_max"],
      "median rel. error", images.statistics["error"]["rel_stderr_median"])
print("ESS min", images.ess.min(), "files", {k: str(v) for k, v in images.files.items()})
