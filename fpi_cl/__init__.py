"""fpi-cl: radiative transfer with the Feynman path integral formulation, on OpenCL.

    import fpi_cl
    results = fpi_cl.solve("configs/solve/validation_m5.yaml")   # or a dict, or a SolveConfig
    for r in results:
        print(r.arclength, r.receiver_angle_deg, r.value, r.rel_stderr)
"""
from fpi_cl.config.solve import SolveConfig, load_solve_config, parse_solve_config
from fpi_cl.errors import Interrupted, NoDeviceError, UserError
from fpi_cl.solvers.result import Result
from fpi_cl.solvers.registry import solve

__version__ = "0.1.0"
__all__ = ["solve", "Result", "SolveConfig", "load_solve_config", "parse_solve_config",
           "UserError", "NoDeviceError", "Interrupted", "__version__"]
