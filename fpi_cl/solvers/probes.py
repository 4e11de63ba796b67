"""Diagnostic kernels of the generation solver (tests and benchmarks): raw Philox blocks,
the uniforms a path draws, per-joint weights and whole paths before reduction. They are a
program of their own (PROBE_PROGRAM), built with the solver's production options."""
from __future__ import annotations

import numpy as np

from fpi_cl.model.geometry import BoundaryCondition
from fpi_cl.model.weights import weight_setup
from fpi_cl.solvers.generation import GenerationSolver, seed_args

PROBE_PROGRAM = "diagnostics/generate_probes.cl"


class Probe:
    """Diagnostic kernels of a GenerationSolver's build (tests and benchmarks): raw Philox
    blocks, the uniforms a path draws, and whole paths before reduction."""

    def __init__(self, solver: GenerationSolver, bc: BoundaryCondition):
        self.solver, self.bc = solver, bc
        self.ws = weight_setup(solver.config, bc)
        self.cl = solver.cl

    def _run(self, name, items, **args):
        # Small explicit work-groups: left to choose, PoCL may take hundreds of work-items
        # per group, each with a whole path in private memory.
        k = self.solver.kernel(self.ws, name, PROBE_PROGRAM)
        local = 8 if items % 8 == 0 else 1
        k(items, local, **args).wait()

    def _buf(self, nbytes):
        return self.solver.host.buffer(nbytes)

    def philox_blocks(self, words: np.ndarray, key_lo: int, key_hi: int) -> np.ndarray:
        """words: (items, 4) counter words; lane l of item i uses word 0 + l. Returns
        (items * lanes, 4) outputs."""
        cl, lanes = self.cl, self.solver.lanes
        words = np.ascontiguousarray(words, dtype=np.uint32)
        inp = self.solver.host.read_only(words)
        out = np.empty((words.shape[0] * lanes, 4), np.uint32)
        buf = self._buf(out.nbytes)
        self._run("philox_blocks", words.shape[0], words=inp, key_lo=key_lo, key_hi=key_hi, out=buf)
        cl.enqueue_copy(self.solver.device.queue, out, buf)
        return out

    def uniforms(self, first: int, count_paths: int, per_path: int, seed: int, stream: int = 0):
        cl, lanes = self.cl, self.solver.lanes
        items = -(-count_paths // lanes)
        out = np.empty((items * lanes, per_path), self.solver.real)
        buf = self._buf(out.nbytes)
        self._run("path_uniforms", items, first_path=first, **seed_args(seed), stream=stream,
                  count=per_path, out=buf)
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
        self._run("dump_paths", items, first_path=first, n_paths=padded, **s.bc_args(self.bc, seed, 0),
                  **s.weight_args(self.ws), steps=bufs[0], log_factors=bufs[1], log_weights=bufs[2],
                  valid_out=bufs[3])
        for a, b in zip((steps, lf, lw, valid), bufs):
            cl.enqueue_copy(s.device.queue, a, b)
        steps = steps[:count].astype(np.float64)
        points = np.concatenate([np.zeros((count, 1, 3)), np.cumsum(steps, axis=1)], axis=1)
        return points, lf[:count], lw[:count], valid[:count].astype(bool)
