"""Mirror of kernels/crankshaft.clh and kernels/perturb.cl: crankshaft chains in numpy.

Chains are rows of (C, N, 3) arrays of free steps. The draws, the block choice (exact
integer arithmetic), the rotation, re-projection and records follow the kernels line for
line, so chain c after t moves is the kernel's chain c after t moves, up to rounding.
"""
from __future__ import annotations


import numpy as np

from fpi_cl.model import records as logsum
from fpi_cl.model.frame import axis_of, dot
from fpi_cl.reference.paths import generate_paths
from fpi_cl.reference.philox import DrawStream

SEED_STREAM = 0
CHAIN_STREAM = 1
ACCEPT_STREAM = 2
BLOCK_STREAM = 3
BLOCK_GROUP = 16
SEED_ATTEMPTS = 32
REPROJECT_ITERATIONS = 2
REPROJECT_RIDGE = 1e-6


def pair_count(n_free: int) -> int:
    return n_free * (n_free - 1) // 2


def move_block(u: np.ndarray, n_free: int, precision: str = "float"):
    """(first, end): the block of steps first..end-1 a move rotates, from its uniform."""
    u = np.asarray(u, dtype=np.float64)
    if precision == "double":
        top = np.floor((u * 2.0 ** 53 - 1.0) * 2.0 ** -21).astype(np.uint64)
    else:
        top = (u * 2.0 ** 24 - 1.0).astype(np.uint64) << np.uint64(8)
    k = (top * np.uint64(pair_count(n_free))) >> np.uint64(32)
    k = k.astype(np.int64)
    b = ((1.0 + np.sqrt(1.0 + 8.0 * k)) * 0.5).astype(np.int64)      # within one of it
    b = np.where(b * (b - 1) // 2 > k, b - 1, b)
    b = np.where(b * (b + 1) // 2 <= k, b + 1, b)
    return k - b * (b - 1) // 2, b + 1


def rotations(axis: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(C, 3, 3) rotations by 2π u about the unit axes (rows of axis)."""
    sh, ch = np.sin(np.pi * u), np.cos(np.pi * u)
    s, one_c = 2.0 * sh * ch, 2.0 * sh * sh
    c = 1.0 - one_c
    x, y, z = axis[:, 0], axis[:, 1], axis[:, 2]
    return np.stack([
        np.stack([c + one_c * x * x, one_c * x * y - s * z, one_c * x * z + s * y], -1),
        np.stack([one_c * x * y + s * z, c + one_c * y * y, one_c * y * z - s * x], -1),
        np.stack([one_c * x * z - s * y, one_c * y * z + s * x, c + one_c * z * z], -1),
    ], axis=1)


def _turns(steps, omega_s, omega_r):
    count = steps.shape[0]
    tangents = np.concatenate([np.broadcast_to(np.asarray(omega_s, float), (count, 1, 3)), steps,
                               np.broadcast_to(np.asarray(omega_r, float), (count, 1, 3))], axis=1)
    turn = np.diff(tangents, axis=1)
    return dot(turn, turn)


def chain_log_weight(steps, omega_s, omega_r, joint_log_weight) -> np.ndarray:
    if joint_log_weight is None:
        return np.zeros(steps.shape[0])
    return joint_log_weight(_turns(steps, omega_s, omega_r)).sum(axis=1)


def move_angle(u_angle, axis_unit, head, tail, turn_scale: float) -> np.ndarray:
    """The rotation's u (θ = 2π u): u itself, or θ uniform in (-Θ, Θ) with
    Θ = min(π, turn_scale / max(|head × a|, |tail × a|)) for turn_scale > 0."""
    if turn_scale <= 0.0:
        return u_angle
    hc, tc = np.cross(head, axis_unit), np.cross(tail, axis_unit)
    s = np.sqrt(np.maximum(dot(hc, hc), dot(tc, tc)))
    half_range = np.minimum(0.5, turn_scale / (2.0 * np.pi * np.maximum(s, 1e-300)))
    return 2.0 * half_range * (np.asarray(u_angle) - 0.5)


def crankshaft_move(steps, u_block, u_angle, omega_s, omega_r, joint_log_weight,
                    precision: str = "float", beta: float = 0.0, u_accept=None,
                    turn_scale: float = 0.0):
    """One move per chain, in place; returns (change of each chain's log-weight, kept).
    beta > 0: kept only where log u_accept < beta · change (Metropolis for W^beta μ)."""
    count, n_free, _ = steps.shape
    first, end = move_block(u_block, n_free, precision)
    k = np.arange(n_free)[None, :]
    inside = (k >= first[:, None]) & (k < end[:, None])
    axis = np.where(inside[..., None], steps, 0.0).sum(axis=1)
    rows = np.arange(count)
    padded = np.concatenate([np.broadcast_to(np.asarray(omega_s, float), (count, 1, 3)), steps,
                             np.broadcast_to(np.asarray(omega_r, float), (count, 1, 3))], axis=1)
    before, head = padded[rows, first], padded[rows, first + 1]
    tail, after = padded[rows, end], padded[rows, end + 1]
    axis_unit = axis_of(axis, np.sqrt(dot(axis, axis)))
    rot = rotations(axis_unit, move_angle(u_angle, axis_unit, head, tail, turn_scale))
    head_new = np.einsum("cij,cj->ci", rot, head)
    tail_new = np.einsum("cij,cj->ci", rot, tail)
    change = np.zeros(count)
    if joint_log_weight is not None:
        def w(a, b):
            d = b - a
            return joint_log_weight(dot(d, d))
        change = w(before, head_new) + w(tail_new, after) - w(before, head) - w(tail, after)
    accept = np.ones(count, dtype=bool)
    if beta > 0.0:
        accept = np.log(u_accept) < beta * change
        inside &= accept[:, None]
        change = np.where(accept, change, 0.0)
    rotated = steps @ rot.transpose(0, 2, 1)
    steps[...] = np.where(inside[..., None], rotated, steps)
    return change, accept


def reproject(steps: np.ndarray, q) -> None:
    """In place: unit steps and Σβ = q (the kernel's two tangential Newton corrections)."""
    q = np.asarray(q, dtype=np.float64)
    n = float(steps.shape[1])
    for it in range(REPROJECT_ITERATIONS + 1):
        steps /= np.sqrt(dot(steps, steps))[..., None]
        if it == REPROJECT_ITERATIONS:
            break
        e = q[None, :] - steps.sum(axis=1)
        a = n * (1.0 + REPROJECT_RIDGE) * np.eye(3)[None] - np.einsum("cki,ckj->cij", steps, steps)
        lam = np.linalg.solve(a, e[..., None])[..., 0]
        steps += lam[:, None, :] - steps * dot(steps, lam[:, None, :])[..., None]


def seed_chains(chains, q, n_free: int, seed: int, precision: str = "float",
                midpoint: str = "bridge"):
    """(steps (C, N, 3), ok (C,)): each chain's first valid generated path."""
    chains = np.asarray(chains, dtype=np.uint64)
    steps = np.zeros((chains.shape[0], n_free, 3))
    found = np.zeros(chains.shape[0], dtype=bool)
    for attempt in range(SEED_ATTEMPTS):
        if found.all():
            break
        idx = chains + (np.uint64(attempt) << np.uint64(40))
        _, beta, _, valid = generate_paths(idx, q, n_free, seed, SEED_STREAM, precision, midpoint)
        take = valid & ~found
        steps[take] = beta[take]
        found |= valid
    return steps, found


def run_chains(bc, chains, seed: int, moves: int, joint_log_weight, burn_in: int = 0,
               thinning: int = 1, record_end: int | None = None, reproject_every: int = 0,
               refresh_every: int = 64, precision: str = "float", midpoint: str = "bridge",
               steps: np.ndarray | None = None, beta: float = 0.0, turn_scale: float = 0.0,
               shared_blocks: bool = False, first_move: int = 0, log_weight=None):
    """Chains `chains` (indices) from their seeds (or from `steps`) through `moves` moves
    (Metropolis moves for W^beta μ when beta > 0, small angles for turn_scale > 0, one
    block per group of BLOCK_GROUP chains with shared_blocks), from move `first_move` on
    (steps and log_weight then give the state reached). Returns dict(steps, log_weight,
    records, seed_ok, trace (recorded states, C), accepted (C,))."""
    chains = np.asarray(chains, dtype=np.uint64)
    if steps is None:
        steps, ok = seed_chains(chains, bc.q, bc.n_free, seed, precision, midpoint)
    else:
        steps, ok = np.array(steps, dtype=np.float64), np.ones(chains.shape[0], dtype=bool)
    omega_s, omega_r = bc.source_direction, bc.receiver_direction
    lw = chain_log_weight(steps, omega_s, omega_r, joint_log_weight)
    if log_weight is not None:
        lw = np.array(log_weight, dtype=np.float64)
    lw = np.where(ok, lw, -np.inf)
    records = logsum.empty(chains.shape[0])
    record_end = burn_in + first_move + moves if record_end is None else record_end
    ds = DrawStream(chains, seed, CHAIN_STREAM, precision)
    acc = DrawStream(chains, seed, ACCEPT_STREAM, precision)
    blk = DrawStream(chains - chains % np.uint64(BLOCK_GROUP), seed, BLOCK_STREAM, precision)
    for _ in range(first_move):
        ds.next(), ds.next()
        if beta > 0:
            acc.next()
        if shared_blocks:
            blk.next()
    trace = []
    kept = np.zeros(chains.shape[0])
    for t in range(first_move + 1, first_move + moves + 1):
        u_block, u_angle = ds.next(), ds.next()
        u_accept = acc.next() if beta > 0 else None
        if shared_blocks:
            u_block = blk.next()
        change, accepted = crankshaft_move(steps, u_block, u_angle, omega_s, omega_r,
                                           joint_log_weight, precision, beta, u_accept,
                                           turn_scale)
        lw = lw + change
        kept += accepted
        if reproject_every and t % reproject_every == 0:
            reproject(steps, bc.q)
        if t % refresh_every == 0:
            lw = chain_log_weight(steps, omega_s, omega_r, joint_log_weight)
        if burn_in < t <= record_end and (t - burn_in) % thinning == 0:
            logsum.record_add(records, lw)
            trace.append(lw.copy())
    return dict(steps=steps, log_weight=lw, records=records, seed_ok=ok,
                trace=np.array(trace).reshape(len(trace), chains.shape[0]), accepted=kept)
