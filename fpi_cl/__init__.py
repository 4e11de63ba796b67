"""fpi-cl: radiative transfer with the Feynman path integral formulation, on OpenCL.

    import fpi_cl
    results = fpi_cl.solve("configs/solve/validation_m5.yaml")   # or a dict, or a SolveConfig
    for r in results:
        print(r.arclength, r.receiver_angle_deg, r.value, r.rel_stderr)

The names below load on first use, so `import fpi_cl` (and the `fpi-cl` command's start,
where a Ctrl-C must already be answered cleanly) does not wait for numpy, scipy and OpenCL.
"""
from fpi_cl.errors import Interrupted, NoDeviceError, UserError

__version__ = "0.1.0"
__all__ = ["solve", "Result", "SolveConfig", "load_solve_config", "parse_solve_config",
           "UserError", "NoDeviceError", "Interrupted", "__version__"]

_LAZY = {"SolveConfig": "fpi_cl.config.solve", "load_solve_config": "fpi_cl.config.solve",
         "parse_solve_config": "fpi_cl.config.solve", "Result": "fpi_cl.solvers.result",
         "solve": "fpi_cl.solvers.registry"}


def __getattr__(name):
    if name in _LAZY:
        import importlib
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'fpi_cl' has no attribute {name!r}")
