"""The angle-integration solver (docs/method.md §5; dissertation §5.3-5.4).

Each sample places the first N - 2 free steps uniformly on the whole sphere, in path
order, and closes the last two on the circle of what is left of the span, when that is
at most 2 long (else the sample is not a path). Under `estimator: measure` a sample
contributes Δs^-3 (4π)^{N-2} (2π/|r|) W (0 when it cannot close), averaged over all
samples: an unbiased estimator of G_M independent of the generator's recursive splits.
Under `uniform` it is the mean of W over the samples that close, the dissertation's
estimator (at M = 5 the same conditional distribution as `generation` with `uniform`).
The result's valid_fraction is the fraction of samples that close.

The kernel (kernels/angles.cl) has the signature of generate.cl's, so batching,
reproducibility and reporting are GenerationSolver's; only the program differs.
"""
from __future__ import annotations

from fpi_cl.solvers.generation import GenerationSolver


class AngleIntegrationSolver(GenerationSolver):
    """Runs the angle-integration `generate` kernel for one config on one device."""

    PROGRAM = "angles.cl"
