"""solver: frenet-root-solve — the prior work's Frenet–Serret root-solve perturbation
(dissertation §3.3, Algorithms 1 and 2), in numpy/scipy. It is the historical baseline of
every speed claim and is kept for throughput comparison only.

A path of M segments is a start frame F_0 (tangent ω_S) and one segment matrix per joint,
U_j(κ_j, τ_j) of eq. 3.13 (the rotation exp(Δs [[0, κ, 0], [-κ, 0, τ], [0, -τ, 0]]) of
the Frenet equations, eq. 3.11): F_{j+1} = U_j F_j, T_i = first row of F_i, and
x_{i+1} = x_i + Δs T_i (eq. 3.12). Segment lengths are exact by construction; the end
constraints x_M = x_R, T_{M-1} = ω_R are what the root solve restores.

A move (Algorithm 2): joints l < m < r drawn in turn as the algorithm does, κ_m drawn
uniformly in [-κ_max, κ_max], then a root solve (MINPACK's hybrid method, scipy
`root(method="hybr")`) over K = (κ_l, κ_r, τ_l, τ_m, τ_r) of five residuals: x_M - x_R
(three, in units of Δs) and T_{M-1} · e_1, T_{M-1} · e_2 for e_1, e_2 ⊥ ω_R. (Eq. 3.15
writes the last two as |T - ω_R|_1 and |T - ω_R|²_2, which are not independent and have a
zero derivative at the root; the two perpendicular components are the smooth equivalent.)
A solve that does not converge within MAX_EVALUATIONS residual evaluations, or lands on
T_{M-1} = -ω_R, is a failure: the move is discarded, counted, and the chain starts again
from its seed curve, as in §3.3.2; only successful moves give paths (Algorithm 1), so
paths/s counts the time of the failed solves too.

The seed curve: a generated path (the perturbation solver's seed, in double) converted exactly into
(κ_j, τ_j) joint by joint (each turn T_j → T_{j+1} is a rotation about an axis in the
T-B plane of frame j). The prior work's Bézier seed only had to be some valid path.

The estimate is the chain mean of W × K_M like `perturbation`'s, with the spread between
chains as its error; but restarts from the seed bias the chain, so it is not a validated
estimate of G_M, and the result says so.
"""
from __future__ import annotations

import math
import time
from typing import Callable, Optional

import numpy as np
from scipy.optimize import root

from fpi_cl.analytic.random_flight import log_normaliser
from fpi_cl.config.solve import SolveConfig
from fpi_cl.errors import UserError
from fpi_cl.model.geometry import BoundaryCondition
from fpi_cl.model.records import record_add
from fpi_cl.solvers.perturbation import (ProgressScale, attenuation_setup, chain_inputs, chain_result,
                                          reduce_chains)
from fpi_cl.model.frame import frame_basis
from fpi_cl.model.weights import joint_log_weight_fn
from fpi_cl.model.weights import path_log_weight
from fpi_cl.solvers.result import Result, skip_infeasible

MAX_EVALUATIONS = 100       # residual evaluations per root solve ("maxSteps")
KAPPA_MAX_DS = 0.5          # κ_m is drawn in [-κ_max, κ_max] with κ_max Δs = this (radians)
MAX_CONSECUTIVE_FAILURES = 10_000
TOLERANCE = 1e-9            # end constraints, in units of Δs (position) and of |T| (direction)
WARNING = ("frenet-root-solve is the prior work's solver, kept for throughput comparison: "
           "restarts from its seed bias the chain, so the value is not a validated estimate")


def segment_matrix(kappa, tau, ds: float) -> np.ndarray:
    """U(κ, τ) of eq. 3.13 (..., 3, 3); U = I where κ = τ = 0."""
    kappa, tau = np.broadcast_arrays(np.asarray(kappa, float), np.asarray(tau, float))
    ell = np.hypot(kappa, tau)
    safe = np.where(ell > 0, ell, 1.0)
    a, b = kappa / safe, tau / safe            # κ/l, τ/l (0 where l = 0)
    phi = ell * ds
    s, c = np.sin(phi), np.cos(phi)
    one_c = 2.0 * np.sin(0.5 * phi) ** 2
    u = np.empty(kappa.shape + (3, 3))
    u[..., 0, 0] = 1.0 - a * a * one_c
    u[..., 0, 1] = a * s
    u[..., 0, 2] = a * b * one_c
    u[..., 1, 0] = -a * s
    u[..., 1, 1] = c
    u[..., 1, 2] = b * s
    u[..., 2, 0] = a * b * one_c
    u[..., 2, 1] = -b * s
    u[..., 2, 2] = 1.0 - b * b * one_c
    return u


def start_frame(omega_s) -> np.ndarray:
    t = np.asarray(omega_s, float)
    n, b = frame_basis(t)
    return np.stack([t, n, b])


def frames(f0: np.ndarray, matrices: np.ndarray) -> np.ndarray:
    """(M, 3, 3) frames F_0..F_{M-1} from F_0 and the M-1 joint matrices."""
    out = np.empty((matrices.shape[0] + 1, 3, 3))
    out[0] = f0
    for j, u in enumerate(matrices):
        out[j + 1] = u @ out[j]
    return out


def params_from_tangents(tangents: np.ndarray, f0: np.ndarray, ds: float):
    """(κ, τ) per joint reproducing the tangents T_0..T_{M-1} (T_0 = first row of f0)."""
    joints = tangents.shape[0] - 1
    kappa, tau = np.zeros(joints), np.zeros(joints)
    f = f0.copy()
    for j in range(joints):
        t = f @ tangents[j + 1]                       # T_{j+1} in frame j: (a, b, c)
        t = t / np.linalg.norm(t)
        axis = np.array([t[2], 0.0, 1.0 - t[0]])      # equidistant from e_T and t, in T-B
        norm = np.linalg.norm(axis)
        if norm < 1e-300:
            f = segment_matrix(0.0, 0.0, ds) @ f
            continue
        d = axis / norm
        e_perp = np.array([1.0, 0.0, 0.0]) - d[0] * d
        t_perp = t - (d @ t) * d
        phi = math.atan2(d @ np.cross(e_perp, t_perp), e_perp @ t_perp)
        if phi < 0:
            d, phi = -d, -phi
        ell = phi / ds
        kappa[j], tau[j] = d[2] * ell, d[0] * ell      # d = (τ/l, 0, κ/l)
        f = segment_matrix(kappa[j], tau[j], ds) @ f
    return kappa, tau


class FrenetChain:
    """One root-solve chain: its joint parameters, frames and tangents, and its seed."""

    def __init__(self, bc: BoundaryCondition, seed_steps: np.ndarray, rng: np.random.Generator):
        self.bc, self.rng = bc, rng
        self.ds = bc.ds
        self.f0 = start_frame(bc.source_direction)
        tangents = np.concatenate([[bc.source_direction], seed_steps, [bc.receiver_direction]])
        self.seed_params = params_from_tangents(tangents, self.f0, self.ds)
        wr = np.asarray(bc.receiver_direction, float)
        e1, e2 = frame_basis(wr)
        self.perp = np.stack([e1, e2])
        self.omega_r = wr
        self.target = np.asarray(bc.receiver_position, float)
        self.start = np.asarray(bc.source_position, float)
        self.failures = 0
        self.attempts = 0
        self.reset()

    def reset(self) -> None:
        self.kappa, self.tau = (p.copy() for p in self.seed_params)
        self._refresh()

    def _refresh(self) -> None:
        self.matrices = segment_matrix(self.kappa, self.tau, self.ds)
        self.frames = frames(self.f0, self.matrices)

    @property
    def tangents(self) -> np.ndarray:
        return self.frames[:, 0, :]

    def points(self) -> np.ndarray:
        return np.concatenate([[self.start], self.start + self.ds * np.cumsum(self.tangents, axis=0)])

    def constraint_error(self) -> tuple[float, float]:
        """(|x_M - x_R| / Δs, |T_{M-1} - ω_R|)."""
        end = self.start + self.ds * self.tangents.sum(axis=0)
        return (float(np.linalg.norm(end - self.target)) / self.ds,
                float(np.linalg.norm(self.tangents[-1] - self.omega_r)))

    def perturb(self) -> bool:
        """One move of Algorithm 2; False (and back to the seed) when the solve fails."""
        joints = self.kappa.shape[0]
        rng = self.rng
        l = int(rng.integers(0, joints - 2))
        m = int(rng.integers(l + 1, joints - 1))
        r = int(rng.integers(m + 1, joints))
        kappa, tau = self.kappa.copy(), self.tau.copy()
        kappa[m] = rng.uniform(-KAPPA_MAX_DS, KAPPA_MAX_DS) / self.ds
        f_l = self.frames[l]
        prefix = self.tangents[: l + 1].sum(axis=0)
        rest = segment_matrix(kappa[l:], tau[l:], self.ds)
        rest[m - l] = segment_matrix(kappa[m], tau[m], self.ds)
        ds, start, target, perp = self.ds, self.start, self.target, self.perp

        def residual(p):
            rest[0] = segment_matrix(p[0], p[2], ds)
            rest[m - l] = segment_matrix(kappa[m], p[3], ds)
            rest[r - l] = segment_matrix(p[1], p[4], ds)
            f, total = f_l, prefix.copy()
            for u in rest:
                f = u @ f
                total += f[0]
            end = start + ds * total
            return np.concatenate([(end - target) / ds, perp @ f[0]])

        self.attempts += 1
        x0 = np.array([kappa[l], kappa[r], tau[l], tau[m], tau[r]])
        sol = root(residual, x0, method="hybr", options={"maxfev": MAX_EVALUATIONS, "xtol": 1e-13})
        res = residual(sol.x)
        ok = bool(np.all(np.isfinite(res)) and np.max(np.abs(res)) <= TOLERANCE)
        if ok:
            kappa[l], kappa[r], tau[l], tau[m], tau[r] = sol.x
            self.kappa, self.tau = kappa, tau
            self._refresh()
            ok = self.tangents[-1] @ self.omega_r > 0.0
        if not ok:
            self.failures += 1
            self.reset()
        return ok

    def step(self) -> None:
        """The next path: moves until one succeeds (Algorithm 1 keeps only those)."""
        for _ in range(MAX_CONSECUTIVE_FAILURES):
            if self.perturb():
                return
        raise UserError(f"frenet-root-solve: {MAX_CONSECUTIVE_FAILURES} root solves in a row "
                        "failed; this boundary condition is out of its reach")


class FrenetRootSolver:
    """Runs root-solve chains on the host; the device generates their seed paths."""

    chains_default = 4

    def __init__(self, config: SolveConfig, device=None):
        self.config = config
        self.device = device
        self.chain = config.chain

    def make_chains(self, bc: BoundaryCondition, count: int, seed: int) -> list[FrenetChain]:
        # Seeds as the perturbation solver's chains have them: generated paths (double).
        from fpi_cl.device.opencl import Device, open_device
        from fpi_cl.solvers.perturbation import PerturbationSolver
        if not isinstance(self.device, Device):
            self.device = open_device(self.device)
        seeder = PerturbationSolver(self.config.model_copy(update={"precision": "double"}), self.device)
        chains = seeder.chain_set(bc, 0, count, seed, attenuation_setup(self.config, bc))
        chains.seed_chains()
        steps, ok = chains.steps(), chains.seed_ok()
        if not ok.all():
            raise UserError("frenet-root-solve: no valid seed path found for a chain")
        return [FrenetChain(bc, steps[c], np.random.default_rng([seed, c])) for c in range(count)]

    def run(self, bc: BoundaryCondition, paths: int, seed: int,
            progress: Optional[Callable[[int], None]] = None) -> Result:
        skipped = skip_infeasible(bc, paths, progress)
        if skipped is not None:
            return skipped
        plan, ws = chain_inputs(self.config, self.chain, bc, paths)
        joint = joint_log_weight_fn(self.config, ws)
        start = time.perf_counter()
        chains = self.make_chains(bc, plan.chains, seed)
        records = np.zeros((plan.chains, 6))
        records[:, 0] = -1.0e300
        attempts = failures = 0
        # Burn-in moves count too: with few paths they are most of the run.
        report = ProgressScale(progress, paths, plan.chains * plan.moves_per_chain)
        for c, ch in enumerate(chains):
            rec = records[c: c + 1]
            for t in range(1, plan.moves_per_chain + 1):
                ch.step()
                report(1)
                if plan.burn_in < t and (t - plan.burn_in) % plan.thinning == 0:
                    lw = path_log_weight(ch.tangents[None, 1:-1], bc.source_direction,
                                         bc.receiver_direction, joint)
                    record_add(rec, lw)
            attempts += ch.attempts
            failures += ch.failures
        seconds = time.perf_counter() - start
        est = reduce_chains(records, np.ones(plan.chains, bool), plan.states_per_chain,
                            ws.log_scale, log_normaliser(bc))
        result = chain_result(bc, est, plan, seconds, ws)
        result.warning = "; ".join(filter(None, [WARNING, result.warning]))
        result.extra.update(failure_rate=failures / attempts if attempts else None,
                            failures=failures, attempts=attempts)
        return result
