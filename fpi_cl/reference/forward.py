"""The forward solver in numpy (docs/method.md §5.8): the mirror and oracle of
kernels/forward.cl, function for function and with the same Philox uniforms.

`weight: physical` makes the joint kernel K a normalised transition density, so a walk
drawn forward from K is the discrete photon walk itself and its K factors cancel. Only the
end must be forced onto the receiver: the two last direction changes are not drawn but
solved for. If the two closing directions a, b are held for n_a and n_b segments and must
carry the rest of the span r (in units of Δs), then

    ∫ dΩ_a dΩ_b δ³(r − n_a a − n_b b) f(a, b) = ∫_0^{2π} dψ f(a(ψ), b(ψ)) / (n_a n_b |r|),

with a on the circle a·r̂ = (|r|² + n_a² − n_b²)/(2 n_a |r|) (feasible for
|n_a − n_b| < |r| < n_a + n_b) and b = (r − n_a a)/n_b. ψ is uniform, so one path gives

    Δs^{−3} e^{−σ_a S} · 2π/(n_a n_b |r|) · Π_{closing joints} K,

an unbiased estimate of G_M (a fixed receiver direction) or of its angle integral n(x_R, S)
(`receiver.direction: integrate`). With `receiver.voxel` each path closes on its own
uniform point of the cube about x_R (path_targets), so the mean is n averaged over it. Two ways to choose the closing pair:

- ε = 0 (`closure: scatterings`): K's narrow part is a delta, so directions change only at
  joints that scatter. The scattering counts k_j ~ Poisson(σ_b Δs) of all joints are drawn
  first (stream `stream`), then the walk replays them (the same uniforms) and draws the
  directions of the scatterings before the closing pair from HG(g^{k_j}) (stream + 1, two
  uniforms per joint, then ψ). The closing joints weigh p_HG(g^{k}) at their drawn k (the
  Poisson factors cancel). A fixed receiver direction pins the last scattering's output
  to ω_R (it weighs p_HG(b·ω_R)), and the pair is the two before it. Paths with fewer
  scatterings (2 with direction integrated, 3 with it fixed) have no density at a point
  receiver: their end points lie on a point or a surface, and they count 0.
- ε > 0 (`closure: joints`): every joint turns (vMF(1/ε²) when k = 0), so the closing pair
  is the last two tangents, weighed with the full K (narrow + broad).

`forward: {guide: diffusion}` (guide_turn): the scatterings before the closing pair draw
their direction from q = a HG(g^k) + (1 − a) vMF(κ_g d + κ_t D̂) instead of HG(g^k), and
the path weighs Π p_HG/q over them. D is the span still to go from the joint and s the
segments after it; κ_t = pull |D|/s is the tilt exp(T'·D ℓ/(2 𝒟 s)) of the diffusion
approximation's end-point density exp(−|D|²/(4 𝒟 s)) a mean free run ℓ ahead (𝒟 = 1/(3
μs' Δs) per segment, so pull = 3 μs'Δs ℓ / 2), and κ_g ≈ ḡ(3 − ḡ²)/(1 − ḡ²) is the vMF of
HG(ḡ)'s mean cosine (Banerjee, Dhillon, Ghosh and Sra 2005). One more uniform per joint
picks the mixture's component. Any q gives an unbiased estimate; this one makes walks in a
diffusive medium arrive at the receiver instead of wandering off.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fpi_cl.model.frame import axis_of, dot, frame_basis
from fpi_cl.model.physical import log_hg, log_joint_physical
from fpi_cl.reference.philox import DrawStream
from fpi_cl.reference.render_sampler import circle_dir, norm, vmf_norm, vmf_pdf, vmf_sample

LOG_2PI = math.log(2.0 * math.pi)


@dataclass(frozen=True)
class ForwardCase:
    """One boundary condition in units of Δs: target = (x_R − x_S)/Δs."""
    segments: int
    target: np.ndarray
    omega_s: np.ndarray
    omega_r: np.ndarray | None     # None: direction integrated
    mean: float                    # σ_b Δs
    g: float
    eps: float
    trapezoid: bool = False        # placement: trapezoid (half-strength end joints)
    guide_pull: float | None = None     # forward.guide: diffusion (solvers.forward.guide_pull); None: none
    guide_defensive: float = 0.1
    bridge: bool = False           # forward.guide: bridge (ε = 0, direction integrated)
    voxel: float = 0.0             # receiver.voxel in units of Δs (0: the point)


def path_targets(case: ForwardCase, paths, seed: int, stream: int, precision: str):
    """Each path's end point (the kernel's `end`): the receiver, or with receiver.voxel a
    uniform point of the cube about it (three uniforms of stream + 2)."""
    target = np.broadcast_to(np.asarray(case.target, float), (np.asarray(paths).size, 3))
    if case.voxel <= 0.0:
        return target
    spot = DrawStream(paths, seed, stream + 2, precision)
    offset = np.stack([spot.next() - 0.5 for _ in range(3)], axis=1)
    return target + case.voxel * offset



def hg_sample_cos(g, u):
    """cos θ of an HG(g) deviate by inversion, from ξ = 2u − 1, in a form without the
    1/g cancellation of the textbook inverse (exact algebra, valid for g in [0, 1)):
    cos θ = (ξ + g (3 + ξ² + 2 g ξ + g² (ξ² − 1)) / 2) / (1 + g ξ)²."""
    g = np.asarray(g, dtype=np.float64)
    xi = 2.0 * np.asarray(u, dtype=np.float64) - 1.0
    c = (xi + 0.5 * g * (3.0 + xi * xi + 2.0 * g * xi + g * g * (xi * xi - 1.0))) / (1.0 + g * xi) ** 2
    return np.clip(c, -1.0, 1.0)


def poisson_sample(mean: float, u, eps_real: float):
    """The kernel's poisson_sample: k = #{j : CDF(j) < u}, one CDF sequence for all lanes,
    stopped where a term no longer changes the CDF in the working precision."""
    u = np.asarray(u, dtype=np.float64)
    p = math.exp(-mean)
    cdf = p
    k = np.zeros(u.shape, dtype=np.int64)
    j = 0
    while np.any(u > cdf):
        k += u > cdf
        j += 1
        p = p * mean / j
        if p < cdf * eps_real:
            break
        cdf = cdf + p
    return k


def hg_sample(d, gk, u_c, u_phi):
    """An HG(gk) deviate about d (the kernel's hg_sample)."""
    c = hg_sample_cos(gk, u_c)
    s = np.sqrt(np.maximum(0.0, 1.0 - c * c))
    e1, e2 = frame_basis(d)
    hg = c[:, None] * d + s[:, None] * circle_dir(u_phi, e1, e2)
    return hg / norm(hg)[:, None]


def turn(d, k, case: ForwardCase, u_c, u_phi):
    """The direction after a joint with k scatterings: HG(g^k) for k ≥ 1, vMF(1/ε²) (or kept,
    ε = 0) for k = 0."""
    hg = hg_sample(d, np.power(case.g, np.maximum(k, 1).astype(np.float64)), u_c, u_phi)
    if case.eps > 0.0:
        narrow = vmf_sample(d, np.full(d.shape[0], 1.0 / case.eps ** 2), u_c, u_phi)
    else:
        narrow = d
    return np.where((k > 0)[:, None], hg, narrow)


def guide_turn(d, gk, to_target, left, case: ForwardCase, u_c, u_phi, u_m):
    """The guided direction of a scattering and log p_HG/q (the kernel's guide_turn): the
    diffusion guide's tilt κ_t = guide_pull |D|/s."""
    dist = norm(to_target)
    return guide_draw(d, gk, to_target, dist, case.guide_pull * dist / np.maximum(left, 1.0),
                      case, u_c, u_phi, u_m)


def guide_draw(d, gk, to_target, dist, pull, case: ForwardCase, u_c, u_phi, u_m):
    """The mixture a HG(gk) about d + (1 − a) vMF(κ_g d + pull D̂), a = guide_defensive:
    the draw and log p_HG/q at it."""
    kg = gk * (3.0 - gk * gk) / (1.0 - gk * gk)
    v = kg[:, None] * d + (pull / np.maximum(dist, 1e-300))[:, None] * to_target
    kv = norm(v)
    mean = np.where((kv > 1e-12)[:, None], v / np.maximum(kv, 1e-300)[:, None], d)
    take_hg = u_m < case.guide_defensive
    x = np.where(take_hg[:, None], hg_sample(d, gk, u_c, u_phi), vmf_sample(mean, kv, u_c, u_phi))
    e = x - d
    log_p = log_hg(dot(e, e), gk)
    q = case.guide_defensive * np.exp(log_p) + (1.0 - case.guide_defensive) * vmf_pdf(x, mean, kv, vmf_norm(kv))
    return x, log_p - np.log(q)


def log_closing_factor(x, y, k, case: ForwardCase):
    """log of a closing joint's factor from x to y: p_HG(g^k) (ε = 0) or the full K (ε > 0)."""
    e = y - x
    t = dot(e, e)
    if case.eps > 0.0:
        return log_joint_physical(t, case.mean, case.g, case.eps)
    return log_hg(t, np.power(case.g, np.maximum(k, 1).astype(np.float64)))


class WalkState:
    """The walk between joints (pass 2), as the kernel's WalkState."""

    def __init__(self, d, n):
        self.d = d
        self.before_a = d.copy()
        self.seen = np.zeros(n, dtype=np.int64)
        self.k_a = np.zeros(n, dtype=np.int64)
        self.k_b = np.zeros(n, dtype=np.int64)
        self.k_p = np.zeros(n, dtype=np.int64)
        self.log_guide = np.zeros(n)


def walk_joint(w: WalkState, mean: float, counts, dirs, a_index, b_index, case, eps_real,
               to_target=None, left=0.0):
    """One joint of pass 2: replay its count, draw its direction if it is a change before
    the closing pair, note the closing joints' counts. to_target (target − x at the joint)
    and left (segments after it) steer the guided scatterings."""
    k = poisson_sample(mean, counts.next(), eps_real)
    u_c, u_phi = dirs.next(), dirs.next()
    change = np.ones(k.shape, bool) if case.eps > 0.0 else k > 0
    seen_new = w.seen + change
    forward = change & (seen_new < a_index)
    if case.guide_pull is not None:
        u_m = dirs.next()
        gk = np.power(case.g, np.maximum(k, 1).astype(np.float64))
        guided, log_ratio = guide_turn(w.d, gk, to_target, left, case, u_c, u_phi, u_m)
        steer = forward & (k > 0)
        w.log_guide = w.log_guide + np.where(steer, log_ratio, 0.0)
        w.d = np.where(steer[:, None], guided,
                       np.where(forward[:, None], turn(w.d, k, case, u_c, u_phi), w.d))
    else:
        w.d = np.where(forward[:, None], turn(w.d, k, case, u_c, u_phi), w.d)
    note_change(w, change, k, a_index, b_index)


def note_change(w: WalkState, change, k, a_index, b_index):
    """Count a joint's direction change, and note the closing joints' counts and the
    direction into the pair (the kernel's note_change)."""
    seen_new = w.seen + change
    at_a = change & (seen_new == a_index)
    w.before_a = np.where(at_a[:, None], w.d, w.before_a)
    w.k_a = np.where(at_a, k, w.k_a)
    w.k_b = np.where(change & (seen_new == b_index), k, w.k_b)
    w.k_p = np.where(change & (seen_new == b_index + 1), k, w.k_p)
    w.seen = seen_new


def forward_log_contribution(case: ForwardCase, paths, seed: int, stream: int = 0,
                             precision: str = "double"):
    """log of each path's contribution without the constant Δs^{−3} e^{−σ_a S}; −inf for 0."""
    if case.bridge:
        return bridge_log_contribution(case, paths, seed, stream, precision)
    paths = np.asarray(paths)
    n = paths.size
    m = case.segments
    eps_real = 2.0 ** -53 if precision == "double" else 2.0 ** -24
    integrate = case.omega_r is None
    joints_closure = case.eps > 0.0
    # joints in draw order, by Poisson mean: the source's and receiver's half-strength
    # ones with `placement: trapezoid` (the receiver's only with ω_R fixed)
    half = 0.5 * case.mean
    lead = [half] if case.trapezoid else []
    tail = [half] if case.trapezoid and not integrate else []
    # pass 1: how many direction changes each path has
    counts = DrawStream(paths, seed, stream, precision)
    changes = np.zeros(n, dtype=np.int64)
    for mean in lead + [case.mean] * (m - 1) + tail:
        k = poisson_sample(mean, counts.next(), eps_real)
        changes += 1 if joints_closure else (k > 0)
    # the closing pair's indices among the changes (1-based), and the pinned one
    a_index = changes - 1 if integrate else changes - 2
    b_index = a_index + 1
    # pass 2: the walk
    counts = DrawStream(paths, seed, stream, precision)
    dirs = DrawStream(paths, seed, stream + 1, precision)
    w = WalkState(np.broadcast_to(np.asarray(case.omega_s, float), (n, 3)).copy(), n)
    known = np.zeros((n, 3))
    n_a = np.zeros(n)
    n_b = np.zeros(n)
    n_p = np.zeros(n)
    target = path_targets(case, paths, seed, stream, precision)
    for mean in lead:
        walk_joint(w, mean, counts, dirs, a_index, b_index, case, eps_real, target, float(m))
    for i in range(m):
        seen = w.seen
        phase = np.where(seen < a_index, 0, np.where(seen == a_index, 1, np.where(seen == b_index, 2, 3)))
        known += np.where((phase == 0)[:, None], w.d, 0.0)
        n_a += phase == 1
        n_b += phase == 2
        n_p += phase == 3
        if i < m - 1:       # before the closing pair `known` is the joint's position
            walk_joint(w, case.mean, counts, dirs, a_index, b_index, case, eps_real,
                       target - known, float(m - 1 - i))
    for mean in tail:
        walk_joint(w, mean, counts, dirs, a_index, b_index, case, eps_real, target - known, 0.0)
    before_a, k_a, k_b, k_p = w.before_a, w.k_a, w.k_b, w.k_p
    u_psi = dirs.next()
    r = target - known
    if not integrate:
        r = r - n_p[:, None] * np.asarray(case.omega_r, float)
    lw, feasible, b = closing_log_weight(r, n_a, n_b, a_index, before_a, k_a, k_b, u_psi, case)
    if not integrate:
        lw = lw + log_closing_factor(b, np.broadcast_to(case.omega_r, b.shape), k_p, case)
    lw = lw + w.log_guide
    return np.where(feasible, lw, -np.inf)


def closing_log_weight(r, n_a, n_b, a_index, before_a, k_a, k_b, u_psi, case: ForwardCase):
    """The kernel's closing_log_weight: (log weight, feasible, b) of the closing pair that
    carries the span r."""
    length = norm(r)
    na, nb = np.maximum(n_a, 1.0), np.maximum(n_b, 1.0)
    cos_a = (length * length + na * na - nb * nb) / (2.0 * na * np.maximum(length, 1e-300))
    feasible = (a_index >= 1) & (n_a > 0) & (n_b > 0) & (np.abs(cos_a) < 1.0) & (length > 0)
    cos_a = np.clip(cos_a, -1.0, 1.0)
    axis = axis_of(r, length)
    e1, e2 = frame_basis(axis)
    a = cos_a[:, None] * axis + np.sqrt(1.0 - cos_a * cos_a)[:, None] * circle_dir(u_psi, e1, e2)
    b = r - na[:, None] * a
    b = b / np.maximum(norm(b), 1e-300)[:, None]
    lw = (LOG_2PI - np.log(na * nb * np.maximum(length, 1e-300))
          + log_closing_factor(before_a, a, k_a, case) + log_closing_factor(a, b, k_b, case))
    return lw, feasible, b


def bridge_log_contribution(case: ForwardCase, paths, seed: int, stream: int = 0,
                            precision: str = "double"):
    """`forward: {guide: bridge}` (the kernel's bridge_log_contribution): ε = 0, direction
    integrated. Pass 1 counts the changes and Q = Σ n_c² over their runs; pass 2 draws each
    run's direction when the run ends (with that joint's three uniforms) from the mixture
    tilted by κ_t = n_c |D| / V_c, V_c = (Q − the runs so far)/3."""
    paths = np.asarray(paths)
    n = paths.size
    m = case.segments
    eps_real = 2.0 ** -53 if precision == "double" else 2.0 ** -24
    target = path_targets(case, paths, seed, stream, precision)
    counts = DrawStream(paths, seed, stream, precision)
    changes, q_total, last = np.zeros(n), np.zeros(n), np.zeros(n)
    for j in range(1, m):
        change = poisson_sample(case.mean, counts.next(), eps_real) > 0
        run = j - last
        q_total += np.where(change & (changes > 0), run * run, 0.0)
        last = np.where(change, float(j), last)
        changes += change
    end_run = m - last
    q_total += np.where(changes > 0, end_run * end_run, 0.0)
    a_index, b_index = changes - 1.0, changes
    counts = DrawStream(paths, seed, stream, precision)
    dirs = DrawStream(paths, seed, stream + 1, precision)
    w = WalkState(np.broadcast_to(np.asarray(case.omega_s, float), (n, 3)).copy(), n)
    known = np.zeros((n, 3))
    prev, prev_k, done_sq, n_a = (np.zeros(n) for _ in range(4))
    for j in range(1, m):
        k = poisson_sample(case.mean, counts.next(), eps_real)
        u_c, u_phi, u_m = dirs.next(), dirs.next(), dirs.next()
        change = k > 0
        run = j - prev
        # the run ending here is change number `seen`'s (0: the source's)
        ends_source = change & (w.seen == 0)
        ends_forward = change & (w.seen >= 1) & (w.seen < a_index)
        to_go = target - known
        dist = norm(to_go)
        later = np.maximum(q_total - done_sq - run * run, 1e-9) * (1.0 / 3.0)
        t, log_ratio = guide_draw(w.d, np.power(case.g, np.maximum(prev_k, 1.0)), to_go, dist,
                                  run * dist / later, case, u_c, u_phi, u_m)
        w.log_guide = w.log_guide + np.where(ends_forward, log_ratio, 0.0)
        w.d = np.where(ends_forward[:, None], t, w.d)
        known = known + np.where((ends_source | ends_forward)[:, None], run[:, None] * w.d, 0.0)
        done_sq = done_sq + np.where(ends_forward, run * run, 0.0)
        n_a = np.where(change & (w.seen == a_index), run, n_a)
        note_change(w, change, k, a_index, b_index)
        prev = np.where(change, float(j), prev)
        prev_k = np.where(change, k, prev_k)
    n_b = m - prev
    u_psi = dirs.next()
    lw, feasible, _ = closing_log_weight(target - known, n_a, n_b, a_index, w.before_a, w.k_a, w.k_b,
                                         u_psi, case)
    return np.where(feasible, lw + w.log_guide, -np.inf)
