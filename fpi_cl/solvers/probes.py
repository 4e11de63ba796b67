"""Diagnostic kernels of the generation solver's build (tests and benchmarks): raw Philox
blocks, the uniforms a path draws, and whole paths before reduction."""
from __future__ import annotations

import numpy as np

from fpi_cl.model.geometry import BoundaryCondition
from fpi_cl.model.weights import weight_setup
from fpi_cl.solvers.generation import GenerationSolver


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
