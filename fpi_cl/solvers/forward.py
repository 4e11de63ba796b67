"""The forward solver (`solver: forward`, docs/method.md §5.8) for `weight: physical`.

Paths are the discrete photon walk drawn from the normalised joint kernel itself, closed
on the receiver by their last two direction changes (kernels/forward.cl; the derivation is
in its numpy mirror, fpi_cl/reference/forward.py). Paths are numbered per condition and
reduced as the generation solver's (the same launch loop and canonical tree), so a result
is bit-identical for any batch or work-group size.
"""
from __future__ import annotations

import math
from typing import Callable, Optional

import numpy as np

from fpi_cl.config.solve import LENGTH_UNITS, Forward, SolveConfig
from fpi_cl.model import records as logsum
from fpi_cl.model.geometry import BoundaryCondition
from fpi_cl.model.physical import poisson_mean
from fpi_cl.model.records import CHUNK
from fpi_cl.model.weights import WeightSetup, weight_setup
from fpi_cl.solvers.generation import GenerationSolver, seed_args
from fpi_cl.solvers.result import Result, infeasible_result


def time_of_flight_ns(config: SolveConfig, arclength: float) -> Optional[float]:
    """t = n S / c in ns, where the medium gives a refractive index (else None)."""
    n = config.medium.refractive_index
    return None if n is None else n * arclength / LENGTH_UNITS[config.length_unit]


GUIDE_CODES = {"none": 0, "diffusion": 1, "bridge": 2}      # FPI_PHYS_GUIDE (forward.cl)


def guide_settings(config: SolveConfig) -> Forward:
    return config.forward if config.forward is not None else Forward()


def guide_pull(mean: float, g: float) -> float:
    """The diffusion guide's tilt κ_t per unit |D|/s (docs/method.md §5.8): 3 μs'Δs ℓ / 2,
    μs'Δs = σ_b Δs (1 − g), ℓ = 1/(1 − e^{−σ_b Δs}) segments from one scattering joint to
    the next. (The numpy mirror takes the value: ForwardCase.guide_pull.)"""
    return 1.5 * mean * (1.0 - g) / -math.expm1(-mean) if mean > 0.0 else 0.0


def reachable(config: SolveConfig, bc: BoundaryCondition) -> bool:
    """Whether walks of this condition can end at the receiver: the M − 1 segments after
    the fixed first must span x_R − x_1 (with ω_R fixed, the last is fixed too)."""
    xs, xr = np.asarray(bc.source_position), np.asarray(bc.receiver_position)
    x1 = xs + bc.ds * np.asarray(bc.source_direction)
    if config.receiver.integrate:
        # with receiver.voxel, the cube's nearest corner
        near = 0.5 * math.sqrt(3.0) * (config.receiver.voxel or 0.0)
        return float(np.linalg.norm(xr - x1)) - near < (bc.segments - 1) * bc.ds
    return bc.feasible


class ForwardSolver(GenerationSolver):
    """Runs the `forward` kernel for one config on one device: the generation solver's
    launch and reduction (GenerationSolver.reduce), with the forward walk's arguments."""

    PROGRAM = "forward.cl"
    KERNEL = "forward"

    def defines(self, ws: WeightSetup) -> dict:
        c = self.config
        return {"FPI_DOUBLE": int(c.precision == "double"), "FPI_CHUNK": CHUNK,
                "FPI_LANES": self.lanes, "FPI_SEGMENTS": c.segments, "FPI_WEIGHT": 1,
                "FPI_PHYS_CLOSURE": int(c.medium.epsilon > 0.0),
                "FPI_PHYS_INTEGRATE": int(c.receiver.integrate),
                "FPI_PHYS_TRAPEZOID": int(c.placement == "trapezoid"),
                "FPI_PHYS_GUIDE": GUIDE_CODES[guide_settings(c).guide],
                "FPI_PHYS_VOXEL": int(c.receiver.voxel is not None), **ws.defines}

    def condition_args(self, bc: BoundaryCondition, seed: int) -> dict:
        m = self.config.medium
        target = (np.asarray(bc.receiver_position) - np.asarray(bc.source_position)) / bc.ds
        omega_r = (0.0, 0.0, 1.0) if self.config.receiver.integrate else bc.receiver_direction
        kappa = 1.0 / m.epsilon ** 2 if m.epsilon > 0.0 else 0.0
        mean = poisson_mean(m.sigma_b, bc.ds)
        fw = guide_settings(self.config)
        pull = guide_pull(mean, m.g) if fw.guide == "diffusion" else 0.0
        return {"target4": target, "omega_s4": bc.source_direction, "omega_r4": omega_r,
                "phys_mean": mean, "phys_g": m.g, "phys_kappa": kappa,
                "guide_pull": pull, "guide_defensive": fw.defensive,
                "receiver_side": (self.config.receiver.voxel or 0.0) / bc.ds,
                "stream": 0, **seed_args(seed)}

    def run(self, bc: BoundaryCondition, paths: int, seed: int,
            progress: Optional[Callable[[int], None]] = None) -> Result:
        extra = {}
        tof = time_of_flight_ns(self.config, bc.arclength)
        if tof is not None:
            extra["time_ns"] = tof
        if not reachable(self.config, bc):
            if progress:
                progress(paths)
            r = infeasible_result(bc)
            r.extra.update(extra)
            return r
        ws = weight_setup(self.config, bc)
        run = self.reduce(bc, ws, paths, seed, progress=progress)
        self.last_kernel_seconds = run.kernel_seconds
        est = logsum.estimate(run.records[0], ws.log_scale)
        warning = est.warning
        if self.config.medium.epsilon > 0.0 and ws.table_error is not None and ws.table_error > 1e-5:
            warning = "; ".join(filter(None, [warning, f"weight table error {ws.table_error:.2g} > 1e-5"]))
        seconds = run.seconds
        extra["scatterings_per_segment"] = poisson_mean(self.config.medium.sigma_b, bc.ds)
        return Result(bc.arclength, bc.receiver_angle_deg, est.value, est.log10, est.rel_stderr,
                      est.ess, est.paths, est.valid_fraction, True, seconds, warning,
                      paths / seconds if seconds > 0 else None, extra)
