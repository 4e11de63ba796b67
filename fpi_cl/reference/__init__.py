"""numpy mirror of the OpenCL kernels, name for name.

It consumes the same Philox stream as the kernels and follows the same plan, so a
path index gives the same path here and on a device (up to rounding). Tests use it as
the oracle; the benchmark uses it as the baseline.
"""
from fpi_cl.reference.philox import DrawStream, philox4x32_10
from fpi_cl.reference.paths import generate_paths
from fpi_cl.model.weights import path_log_weight
from fpi_cl.reference.solver import reference_estimate

__all__ = ["DrawStream", "philox4x32_10", "generate_paths", "path_log_weight",
           "reference_estimate"]
