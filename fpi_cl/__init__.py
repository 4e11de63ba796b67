"""fpi-cl: radiative transfer with the Feynman path integral formulation, on OpenCL.

    import fpi_cl
    results = fpi_cl.solve("configs/solve/validation_m5.yaml")   # or a dict, or a SolveConfig
    for r in results:
        print(r.arclength, r.receiver_angle_deg, r.value, r.rel_stderr)
    results.log10, results.mantissa, results.exponent     # (arclength, angle) arrays
    results.to_xarray()                                    # with pip install 'fpi-cl[xarray]'
    images = fpi_cl.render("configs/render/demo.yaml", out=None)   # arrays; no files

See docs/api.md.

The names below load on first use, so `import fpi_cl` (and the `fpi-cl` command's start,
where a Ctrl-C must already be answered cleanly) does not wait for numpy, scipy and OpenCL.
"""
from fpi_cl.errors import Interrupted, NoDeviceError, UserError

__version__ = "0.1.0"
__all__ = ["solve", "render", "Result", "SolveResults", "RenderImages", "SolveConfig",
           "load_solve_config", "parse_solve_config", "UserError", "NoDeviceError", "Interrupted",
           "__version__"]

_LAZY = {"SolveConfig": "fpi_cl.config.solve", "load_solve_config": "fpi_cl.config.solve",
         "parse_solve_config": "fpi_cl.config.solve", "Result": "fpi_cl.solvers.result",
         "SolveResults": "fpi_cl.solvers.result", "solve": "fpi_cl.solvers.registry",
         "RenderImages": "fpi_cl.render.api"}


def __getattr__(name):
    if name == "render":        # the package fpi_cl.render, which is callable
        import importlib
        return importlib.import_module("fpi_cl.render")
    if name in _LAZY:
        import importlib
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'fpi_cl' has no attribute {name!r}")
