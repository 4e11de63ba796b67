"""The generation solver (docs/method.md §2, §5): batching over path ranges, results per condition.

Paths are numbered 0..paths-1 per boundary condition; work-item i of a launch streams
over paths [(c + i) P, (c + i + 1) P) with P = CHUNK. Each launch covers an
aligned power-of-two block of items, so the device's work-group trees and the host's
PairwiseStream build one canonical tree: the numbers depend on the config and seed only.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from fpi_cl.model import records as logsum
from fpi_cl.model.records import pow2_at_least, pow2_at_most
from fpi_cl.config.solve import SolveConfig, load_solve_config, parse_solve_config
from fpi_cl.errors import Interrupted, UserError
from fpi_cl.model.geometry import BoundaryCondition, boundary_conditions
from fpi_cl.model.plan import build_defines
from fpi_cl.solvers.result import Result, infeasible_result
from fpi_cl.model.records import CHUNK
from fpi_cl.model.weights import WeightSetup, weight_setup


WEIGHT_CODES = {"unit": 0, "fpi-rt": 1, "fpi-sw": 2}
ESTIMATOR_CODES = {"measure": 0, "uniform": 1}
MIDPOINT_CODES = {"bridge": 0, "uniform": 1, "dissertation": 2}

# Launch sizes adapt to keep each launch short (progress, Ctrl-C) but large enough to
# fill the device; the results do not depend on them.
FIRST_LAUNCH_ITEMS = 1 << 10
MAX_LAUNCH_ITEMS = 1 << 22
LAUNCH_SECONDS = (0.1, 0.8)
DEGENERATE_SPAN = 1e-6   # the kernels' SPAN_MIN in float (paths.clh)


def kernel_defines(config: SolveConfig, lanes: int) -> dict:
    d = build_defines(config.segments - 2)
    d.update(FPI_DOUBLE=int(config.precision == "double"),
             FPI_WEIGHT=WEIGHT_CODES[config.weight],
             FPI_ESTIMATOR=ESTIMATOR_CODES[config.estimator],
             FPI_MIDPOINT=MIDPOINT_CODES[config.midpoint],
             FPI_CHUNK=CHUNK, FPI_LANES=lanes)
    return d


def pack_real4(dtype, v, w: float = 0.0):
    """A host value for a real4 kernel argument: (x, y, z) of v and w."""
    out = np.zeros(1, dtype)
    out[0]["x"], out[0]["y"], out[0]["z"] = v
    out[0]["w"] = w
    return out[0]


class KernelHost:
    """What every solver that runs kernels for one config on one device shares: the
    precision's host types, built kernels cached per (name, weight fit), and the packing
    of vectors and FPI weight parameters into kernel arguments."""

    def __init__(self, config: SolveConfig, device):
        import pyopencl as cl
        self.cl = cl
        self.config = config
        self.device = device
        if config.precision == "double" and not device.has_double:
            raise UserError(f"precision: 'double' is not supported by {device.label}")
        self.real = np.float64 if config.precision == "double" else np.float32
        self.real4 = cl.cltypes.double4 if config.precision == "double" else cl.cltypes.float4
        self._kernels = {}
        self.last_kernel_seconds = 0.0

    def program(self, ws: WeightSetup):
        raise NotImplementedError

    def kernel(self, ws: WeightSetup, name: str):
        key = (name, ws.chebyshev)
        k = self._kernels.get(key)
        if k is None:
            k = self._kernels[key] = self.cl.Kernel(self.program(ws), name)
        return k

    def vec(self, v, w: float = 0.0):
        return pack_real4(self.real4, v, w)

    def weight_args(self, ws: WeightSetup):
        cl = self.cl
        table = cl.Buffer(self.device.context, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR,
                          hostbuf=np.ascontiguousarray(ws.table, dtype=np.float32))
        r = self.real
        return [table, r(ws.t_scale), np.int32(ws.t_last), r(ws.c0), r(ws.inv_2eps2), r(ws.sw_alpha)]


class GenerationSolver(KernelHost):
    """Runs the `generate` kernel for one config on one device."""

    def __init__(self, config: SolveConfig, device):
        super().__init__(config, device)
        self.lanes = device.lanes(config.precision)
        self.group = None

    def program(self, ws: WeightSetup):
        return self.device.build("generate.cl", {**kernel_defines(self.config, self.lanes), **ws.defines})

    def kernel(self, ws: WeightSetup, name: str = "generate"):
        k = super().kernel(ws, name)
        if name == "generate" and self.group is None:
            self.group = self.device.work_group_size(k, self.config.work_group_size)
        return k

    def bc_args(self, bc: BoundaryCondition, seed: int, stream: int = 0):
        return [np.uint32(seed & 0xFFFFFFFF), np.uint32(seed >> 32), np.uint32(stream),
                self.vec(bc.q, bc.slack), self.vec(bc.source_direction),
                self.vec(bc.receiver_direction)]

    def run(self, bc: BoundaryCondition, paths: int, seed: int,
            progress: Optional[Callable[[int], None]] = None) -> Result:
        if not bc.feasible:
            if progress:
                progress(paths)
            return infeasible_result(bc)
        cl = self.cl
        ws = weight_setup(self.config, bc)
        kernel = self.kernel(ws)
        fixed = self.bc_args(bc, seed) + self.weight_args(ws)
        group = self.group
        items_total = -(-paths // CHUNK)
        target = max(group, pow2_at_most(self.config.batch_paths // CHUNK)
                     if self.config.batch_paths else FIRST_LAUNCH_ITEMS)
        adaptive = self.config.batch_paths is None
        out = cl.Buffer(self.device.context, cl.mem_flags.WRITE_ONLY,
                        size=8 * logsum.WORDS * max(1, MAX_LAUNCH_ITEMS // group))
        scratch = cl.LocalMemory(8 * logsum.WORDS * group)
        stream = logsum.PairwiseStream()
        start, kernel_ns, pos = time.perf_counter(), 0, 0
        while pos < items_total:
            remaining = items_total - pos
            align = pos & -pos if pos else MAX_LAUNCH_ITEMS
            size = max(group, min(target, align, pow2_at_least(remaining), MAX_LAUNCH_ITEMS))
            t0 = time.perf_counter()
            evt = kernel(self.device.queue, (size,), (group,), np.uint64(pos), np.uint64(paths),
                              *fixed, out, scratch)
            groups = np.empty((size // group, logsum.WORDS))
            cl.enqueue_copy(self.device.queue, groups, out, wait_for=[evt])
            kernel_ns += evt.profile.end - evt.profile.start
            stream.push(logsum.tree_reduce(groups), int(math.log2(size)))
            done = min(paths, (pos + size) * CHUNK) - pos * CHUNK
            pos += size
            if progress:
                progress(done)
            took = time.perf_counter() - t0
            if adaptive:
                if took < LAUNCH_SECONDS[0] and target < MAX_LAUNCH_ITEMS:
                    target *= 2
                elif took > LAUNCH_SECONDS[1] and target > group:
                    target //= 2
        seconds = time.perf_counter() - start
        self.last_kernel_seconds = kernel_ns * 1e-9
        est = logsum.estimate(stream.total(), ws.log_scale, per_valid=self.config.estimator == "uniform")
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
