"""The generation solver (docs/method.md §2, §5): batching over path ranges, results per condition.

Paths are numbered 0..paths-1 per boundary condition; work-item i of a launch streams
over paths [(c + i) P, (c + i + 1) P) with P = CHUNK. The launch loop is the kernel
host's (fpi_cl/device/host.py): one reduction row per boundary condition.
"""
from __future__ import annotations

from typing import Callable, Optional

import numpy as np

from fpi_cl.config.solve import SolveConfig
from fpi_cl.device.host import KernelHost, first_launch_items, reduce_rows
from fpi_cl.model import records as logsum
from fpi_cl.model.geometry import BoundaryCondition
from fpi_cl.model.plan import build_defines
from fpi_cl.model.records import CHUNK, pow2_at_least
from fpi_cl.model.weights import WeightSetup, weight_setup
from fpi_cl.solvers.result import Result, skip_infeasible


# physical has the kernels' FPI-RT form (narrow vMF + a broad table), other constants
WEIGHT_CODES = {"unit": 0, "fpi-rt": 1, "fpi-sw": 2, "physical": 1}
ESTIMATOR_CODES = {"measure": 0, "uniform": 1}
MIDPOINT_CODES = {"bridge": 0, "uniform": 1, "dissertation": 2}
DEGENERATE_SPAN = 1e-6   # the kernels' SPAN_MIN in float (proposals.clh)


def generator_defines(segments: int, precision: str, midpoint: str, lanes: int) -> dict:
    """Build options of the path generator (paths.clh), shared by solves and renders."""
    d = build_defines(segments - 2)
    d.update(FPI_DOUBLE=int(precision == "double"), FPI_MIDPOINT=MIDPOINT_CODES[midpoint],
             FPI_CHUNK=CHUNK, FPI_LANES=lanes)
    return d


def kernel_defines(config: SolveConfig, lanes: int) -> dict:
    d = generator_defines(config.segments, config.precision, config.midpoint, lanes)
    d.update(FPI_WEIGHT=WEIGHT_CODES[config.weight], FPI_ESTIMATOR=ESTIMATOR_CODES[config.estimator])
    return d


def seed_args(seed: int) -> dict:
    """The Philox key (docs/method.md §4)."""
    return {"key_lo": seed & 0xFFFFFFFF, "key_hi": seed >> 32}


class SolverHost:
    """What the OpenCL solvers share for one config on one device: the kernel host, the
    build options of the config, and the boundary-condition and weight arguments."""

    PROGRAM = "generate.cl"

    def __init__(self, config: SolveConfig, device, lanes: Optional[int] = None):
        self.config = config
        self.device = device
        self.host = KernelHost(device, config.precision, lanes)
        self.cl = self.host.cl
        self.lanes, self.real = self.host.lanes, self.host.real
        self.last_kernel_seconds = 0.0

    def defines(self, ws: WeightSetup) -> dict:
        return {**kernel_defines(self.config, self.lanes), **ws.defines}

    def kernel(self, ws: WeightSetup, name: str, program: Optional[str] = None):
        return self.host.kernel(program or self.PROGRAM, self.defines(ws), name)

    def vec(self, v, w: float = 0.0):
        return self.host.vec(v, w)

    def bc_args(self, bc: BoundaryCondition, seed: Optional[int] = None, stream: Optional[int] = None) -> dict:
        """q4 = (q, N - |q|): the free steps' span and its slack; the end directions."""
        args = {"q4": (bc.q, bc.slack), "omega_s4": bc.source_direction,
                "omega_r4": bc.receiver_direction}
        if seed is not None:
            args.update(seed_args(seed))
        if stream is not None:
            args["stream"] = stream
        return args

    def weight_args(self, ws: WeightSetup) -> dict:
        return self.host.weight_args(ws.table, u_scale=ws.warp, t_scale=ws.t_scale,
                                     t_last=ws.t_last, c0=ws.c0, inv_2eps2=ws.inv_2eps2,
                                     sw_alpha=ws.sw_alpha)


class GenerationSolver(SolverHost):
    """Runs the `generate` kernel for one config on one device."""

    KERNEL = "generate"     # the program's reduction kernel (generate_kernel.clh's layout)

    def __init__(self, config: SolveConfig, device, lanes: Optional[int] = None):
        super().__init__(config, device, lanes)
        self.group = None

    def generate_kernel(self, ws: WeightSetup):
        k = self.kernel(ws, self.KERNEL)
        if self.group is None:
            self.group = self.host.work_group(k, self.config.work_group_size)
        return k

    def run(self, bc: BoundaryCondition, paths: int, seed: int,
            progress: Optional[Callable[[int], None]] = None) -> Result:
        skipped = skip_infeasible(bc, paths, progress)
        if skipped is not None:
            return skipped
        ws = weight_setup(self.config, bc)
        run = self.reduce(bc, ws, paths, seed, progress=progress)
        self.last_kernel_seconds = run.kernel_seconds
        return generation_result(self.config, bc, ws, run.records[0], paths, run.seconds)

    def condition_args(self, bc: BoundaryCondition, seed: int) -> dict:
        """The kernel's arguments for one condition (besides the weights')."""
        return self.bc_args(bc, seed, 0)

    def reduce(self, bc: BoundaryCondition, ws: WeightSetup, paths: int, seed: int,
               block_items: Optional[int] = None, block: int = 0,
               progress: Optional[Callable[[int], None]] = None):
        """The reduction of the condition's paths: its one record, or with `block_items`
        (a power of two, at least the work group) the record of block `block` alone, the
        subtree over work-items [block B, (block + 1) B) of the canonical tree; blocks
        merged in order (records.PairwiseStream at level log2 B) give the whole record's
        bits (a split over devices or workers)."""
        kernel = self.generate_kernel(ws)
        group = self.group
        items = -(-paths // CHUNK)
        row_items, first, count = max(group, pow2_at_least(items)), 0, items
        if block_items is not None:
            if block_items < group or block_items & (block_items - 1):
                raise ValueError(f"block of {block_items} items: needs a power of two >= {group}")
            row_items, first = block_items, block
            count = min(block_items, items - block * block_items)
        samples = min(paths - first * row_items * CHUNK, row_items * CHUNK)
        return reduce_rows(self.host, kernel, {"n_paths": paths, **self.condition_args(bc, seed),
                                               **self.weight_args(ws)},
                           rows=1, row_items=row_items, row_samples=samples, total_items=count,
                           group=group, first_arg="first_chunk", first_row=first,
                           size=first_launch_items(self.config.batch_paths, group), progress=progress)


def generation_result(config: SolveConfig, bc: BoundaryCondition, ws: WeightSetup,
                      record: np.ndarray, paths: int, seconds: float) -> Result:
    """A condition's Result from the record of all its paths."""
    est = logsum.estimate(record, ws.log_scale, per_valid=config.estimator == "uniform")
    warning = est.warning
    if bc.n_free == 2 and float(np.linalg.norm(bc.q)) < DEGENERATE_SPAN:
        # G_4 = Δs^-3 ∫ W dψ / |q| diverges at q = 0; the circle's span is floored.
        warning = "; ".join(filter(None, [warning, "|q| = 0 with M = 4: G_4 diverges here "
                                          "(the value uses |q| floored at the span guard)"]))
    if ws.table_error is not None and ws.table_error > 1e-5:
        warning = "; ".join(filter(None, [warning, f"weight table error {ws.table_error:.2g} > 1e-5"]))
    return Result(bc.arclength, bc.receiver_angle_deg, est.value, est.log10, est.rel_stderr,
                  est.ess, est.paths, est.valid_fraction, True, seconds, warning,
                  paths / seconds if seconds > 0 else None)
