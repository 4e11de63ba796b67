"""The generation solver (SPEC §2, §5): batching over path ranges, results per condition.

Paths are numbered 0..paths-1 per boundary condition; work-item i of a launch streams
over paths [(c + i) P, (c + i + 1) P) with P = CHUNK. Each launch covers an
aligned power-of-two block of items, so the device's work-group trees and the host's
PairwiseStream build one canonical tree: the numbers depend on the config and seed only.
"""
from __future__ import annotations

import importlib
import math
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from . import logsum
from .config import SolveConfig, load_solve_config, parse_solve_config
from .errors import Interrupted, UserError
from .geometry import BoundaryCondition, boundary_conditions
from .plan import build_defines
from .weights import CHEB_COEFFS, BroadChebyshev, build_broad_fit, narrow_c0, series_lambda, sw_alpha

# Paths per work-item (the leaves of the reduction tree). Part of the definition of the
# result: changing it changes the last bits of every number, so it is a constant, not a
# setting. A multiple of every lane count.
CHUNK = 16

WEIGHT_CODES = {"unit": 0, "fpi-rt": 1, "fpi-sw": 2}
ESTIMATOR_CODES = {"measure": 0, "uniform": 1}
MIDPOINT_CODES = {"bridge": 0, "uniform": 1, "dissertation": 2}

# Launch sizes adapt to keep each launch short (progress, Ctrl-C) but large enough to
# fill the device; the results do not depend on them.
FIRST_LAUNCH_ITEMS = 1 << 10
MAX_LAUNCH_ITEMS = 1 << 22
LAUNCH_SECONDS = (0.1, 0.8)
DEGENERATE_SPAN = 1e-6   # the kernels' SPAN_MIN in float (paths.clh)


@dataclass
class Result:
    arclength: float
    receiver_angle_deg: Optional[float]
    value: str
    log10: Optional[float]
    rel_stderr: Optional[float]
    ess: float
    paths: int
    valid_fraction: float
    feasible: bool
    seconds: float
    warning: Optional[str] = None
    paths_per_second: Optional[float] = None
    extra: dict = field(default_factory=dict)

    def to_dict(self, swept_angle: Optional[bool] = None) -> dict:
        d = {"arclength": self.arclength}
        if swept_angle or (swept_angle is None and self.receiver_angle_deg is not None):
            d["receiver_angle_deg"] = self.receiver_angle_deg
        d.update(value=self.value, log10=self.log10, rel_stderr=self.rel_stderr, ess=self.ess,
                 paths=self.paths, valid_fraction=self.valid_fraction, feasible=self.feasible,
                 seconds=self.seconds)
        if self.warning:
            d["warning"] = self.warning
        d["paths_per_second"] = self.paths_per_second
        d.update(self.extra)
        return d


@dataclass(frozen=True)
class WeightSetup:
    table: np.ndarray
    t_scale: float
    t_last: int
    c0: float
    inv_2eps2: float
    sw_alpha: float
    log_scale: float          # constant log factor the host applies (Δs^-3, e^{-σ_t S})
    table_error: Optional[float]
    chebyshev: bool = False   # broad part as a Chebyshev series (else a table)

    @property
    def defines(self) -> dict:
        return {"FPI_BROAD_CHEB": CHEB_COEFFS} if self.chebyshev else {}


def weight_setup(config: SolveConfig, bc: BoundaryCondition) -> WeightSetup:
    m, ds = config.medium, bc.ds
    log_scale = -3.0 * math.log(ds) if config.estimator == "measure" else 0.0
    table, t_scale, t_last, c0, inv, alpha, err = np.zeros(2, np.float32), 1.0, 1, 0.0, 0.0, 0.0, None
    cheb = False
    if config.weight == "fpi-rt":
        fit = build_broad_fit(series_lambda(m.sigma_b, ds, m.mu), m.mu, m.epsilon)
        table, err = fit.values, fit.max_error
        cheb = isinstance(fit, BroadChebyshev)
        if not cheb:
            t_scale, t_last = fit.t_scale, fit.t_last
        c0, inv = narrow_c0(m.epsilon), 1.0 / (2.0 * m.epsilon ** 2)
        log_scale -= m.sigma_t * bc.arclength      # e^{-σ_t Δs} on each of the M segments
    elif config.weight == "fpi-sw":
        alpha = sw_alpha(m.sigma_b, m.mu, ds)
    return WeightSetup(table, t_scale, t_last, c0, inv, alpha, log_scale, err, cheb)


def kernel_defines(config: SolveConfig, lanes: int) -> dict:
    d = build_defines(config.segments - 2)
    d.update(FPI_DOUBLE=int(config.precision == "double"),
             FPI_WEIGHT=WEIGHT_CODES[config.weight],
             FPI_ESTIMATOR=ESTIMATOR_CODES[config.estimator],
             FPI_MIDPOINT=MIDPOINT_CODES[config.midpoint],
             FPI_CHUNK=CHUNK, FPI_LANES=lanes)
    return d


def infeasible_result(bc: BoundaryCondition) -> Result:
    return Result(bc.arclength, bc.receiver_angle_deg, "0", None, None, 0.0, 0, 0.0, False, 0.0)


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
        target = max(group, _pow2_at_most(self.config.batch_paths // CHUNK)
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
            size = max(group, min(target, align, _pow2_at_least(remaining), MAX_LAUNCH_ITEMS))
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


# Solvers other than generation live in modules of their own; each class takes
# (config, device) and has run(bc, paths, seed, progress) -> Result.
OTHER_SOLVERS = {
    "angle-integration": ("angles", "AngleIntegrationSolver"),
    "perturbation": ("perturb", "PerturbationSolver"),
    "frenet-root-solve": ("frenet", "FrenetRootSolver"),
}


def solver_class(name: str):
    if name == "generation":
        return GenerationSolver
    module, cls = OTHER_SOLVERS[name]
    try:
        return getattr(importlib.import_module(f".{module}", __package__), cls)
    except (ImportError, AttributeError):
        raise UserError(f"solver: '{name}' is not available in this version (use generation)") from None


def _pow2_at_least(n: int) -> int:
    return 1 << max(0, (n - 1).bit_length())


def _pow2_at_most(n: int) -> int:
    return 1 << max(0, n.bit_length() - 1)


def as_config(config) -> SolveConfig:
    if isinstance(config, SolveConfig):
        return config
    if isinstance(config, dict):
        return parse_solve_config(config)
    return load_solve_config(config)


def solve(config, device=None, paths: Optional[int] = None, seed: Optional[int] = None,
          progress: Optional[Callable[[int], None]] = None) -> list[Result]:
    """Evaluate G_M for every boundary condition of `config` (a SolveConfig, a dict or a
    YAML path). `device`: a Device, or a --device spec. Raises Interrupted on Ctrl-C with
    the finished conditions' results."""
    from .device import Device, open_device
    cfg = as_config(config)
    updates = {k: v for k, v in (("paths", paths), ("seed", seed)) if v is not None}
    if updates:
        cfg = parse_solve_config({**cfg.model_dump(exclude_none=True), **updates})
    dev = device if isinstance(device, Device) else open_device(device)
    results: list[Result] = []
    try:
        solver = solver_class(cfg.solver)(cfg, dev)
        for bc in boundary_conditions(cfg):
            results.append(solver.run(bc, cfg.paths, cfg.seed, progress))
    except KeyboardInterrupt:
        raise Interrupted(results) from None
    return results


class Probe:
    """Diagnostic kernels of a GenerationSolver's build (tests and benchmarks): raw Philox
    blocks, the uniforms a path draws, and whole paths before reduction."""

    def __init__(self, solver: GenerationSolver, bc: BoundaryCondition):
        self.solver, self.bc = solver, bc
        self.ws = weight_setup(solver.config, bc)
        self.cl = solver.cl

    def _run(self, name, items, *args):
        # Small explicit work-groups: left to choose, PoCL may take hundreds of work-items
        # per group, each with a whole path in private memory.
        k = self.solver.kernel(self.ws, name)
        local = 8 if items % 8 == 0 else 1
        k(self.solver.device.queue, (items,), (local,), *args).wait()

    def _buf(self, nbytes):
        return self.cl.Buffer(self.solver.device.context, self.cl.mem_flags.READ_WRITE, size=max(nbytes, 4))

    def philox_blocks(self, words: np.ndarray, key_lo: int, key_hi: int) -> np.ndarray:
        """words: (items, 4) counter words; lane l of item i uses word 0 + l. Returns
        (items * lanes, 4) outputs."""
        cl, lanes = self.cl, self.solver.lanes
        words = np.ascontiguousarray(words, dtype=np.uint32)
        inp = cl.Buffer(self.solver.device.context, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR,
                        hostbuf=words)
        out = np.empty((words.shape[0] * lanes, 4), np.uint32)
        buf = self._buf(out.nbytes)
        self._run("philox_blocks", words.shape[0], inp, np.uint32(key_lo), np.uint32(key_hi), buf)
        cl.enqueue_copy(self.solver.device.queue, out, buf)
        return out

    def uniforms(self, first: int, count_paths: int, per_path: int, seed: int, stream: int = 0):
        cl, lanes = self.cl, self.solver.lanes
        items = -(-count_paths // lanes)
        out = np.empty((items * lanes, per_path), self.solver.real)
        buf = self._buf(out.nbytes)
        self._run("path_uniforms", items, np.uint64(first), np.uint32(seed & 0xFFFFFFFF),
                  np.uint32(seed >> 32), np.uint32(stream), np.uint32(per_path), buf)
        cl.enqueue_copy(self.solver.device.queue, out, buf)
        return out[:count_paths]

    def paths(self, first: int, count: int, seed: int):
        """(points (count, N+1, 3), log F, log W, valid) for paths first..first+count-1;
        points are the partial sums of the kernel's steps (the kernel keeps no points)."""
        cl, s = self.cl, self.solver
        lanes, n_free = s.lanes, self.bc.n_free
        items = -(-count // lanes)
        padded = items * lanes
        steps = np.empty((padded, n_free, 3), s.real)
        lf, lw = np.empty(padded, s.real), np.empty(padded, s.real)
        valid = np.empty(padded, np.int32)
        bufs = [self._buf(a.nbytes) for a in (steps, lf, lw, valid)]
        self._run("dump_paths", items, np.uint64(first), np.uint64(padded),
                  *s.bc_args(self.bc, seed), *s.weight_args(self.ws), *bufs)
        for a, b in zip((steps, lf, lw, valid), bufs):
            cl.enqueue_copy(s.device.queue, a, b)
        steps = steps[:count].astype(np.float64)
        points = np.concatenate([np.zeros((count, 1, 3)), np.cumsum(steps, axis=1)], axis=1)
        return points, lf[:count], lw[:count], valid[:count].astype(bool)
