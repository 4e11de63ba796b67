"""FPI-RT G_5 and G_6 by deterministic quadrature (docs/method.md §5.5): the reference
`validate` compares the FPI-RT Monte Carlo estimators with at M = 5 and 6.

G_M = Δs^{-3} e^{-σ_t S} ∫ ∏_j K(T_j·T_{j+1}) dμ_N^q with the FPI-RT joint kernel K of
docs/method.md §3.1, written as its mixture of von Mises–Fisher terms (fpi_rt_closure.py:
one narrow term of width ε in the turn, broad ones of width ~sqrt(μ)). The last two free
steps always close in closed form (fpi_rt_closure.log_h2, the recursion's base with
FPI-RT joints), so G_5 is a 2-D integral over one free step and G_6 the recursion
eq. 5.8-5.9 with FPI-RT joints: a 2-D integral over a step of 2-D integrals over the next.

**Why a decomposition.** The narrow kernel makes the integrand sharp (width ε = 0.075)
along a dozen curves on the sphere of each peeled step. A ring rule about the span
(rings at fixed d = |r - β|, the FPI-SW recursion's coordinates) follows every such curve
that depends on β only through d: the middle joint's layer at d → 2, the ridge where the
closing circle runs straight into the peeled step, the threshold at |r| = 1 and, for G_6,
the ridges of the inner integral as a function of the outer step. The peeled step's own
kernel K(β·p), sharp about a point p, is integrated exactly in φ by product integration
(fpi_rt_closure.product_weights), and resolved in d by breakpoints at p's ring. What no
ring about the span follows is the closing circle running straight *out of the first
step*, i.e. the first joint ω_S·β_1 being narrow. So the integrand is split by which end
joints are sharp (j_0 = ω_S·β_1, j_e = β_N·ω_R):

  (i)   j_0 broad, j_e all: peel the last steps on rings (both levels for G_6);
  (ii)  j_0 narrow, j_e broad: the same on the reversed path (q, ω_S, ω_R) -> (-q, -ω_R, -ω_S),
        which has the same G_M;
  (iii) j_0 and j_e narrow. G_5: β_1 on a disc about ω_S (out to disc_radius, ~9.5ε),
        each ring's φ range split where the remaining sharp curves cross it and clipped
        to where the span can still close, the last two steps closed with j_e narrow.
        G_6: split once more by the closure's outer joints j_1 = β_1·β_2, j_3 = β_3·β_4:
        j_1 broad keeps every sharp curve of the inner integral (β_4 on rings about
        q - β_1) on its rings, and leaves one ridge outside, which rings about its axis
        follow (q - ω_R with j_3 broad, q - 2ω_R with j_3 narrow; β_1's narrow kernel by
        product integration); j_1 narrow, j_3 broad is that on the reversed path; both
        narrow (four narrow joints next to the ends) is only estimated and counted in
        full as error.

Every piece of d (or of the discs' radial variable) and of φ holds `n` Gauss–Legendre
nodes, φ on the rings `m` nodes (m odd). The conditions of `validate` have q, ω_S, ω_R in
one plane: the outer level is then mirror symmetric and evaluated on half of it, and on a
line (receiver angle 0 or 180 deg) it is independent of φ.

**Error.** The value comes from the fine rule; the stated error of log G is the change
to coarser rules (G_5: one rule, two nodes fewer per piece; G_6: the larger of the changes
over two steps of one node fewer, since a single step can be accidentally small), plus the
mixture's cut (MIXTURE_TOL per joint) and the part left unresolved (G_6, see
_log_integral). On the validation grids (configs/validation/m5.yaml, m6.yaml):

  G_5  stated ≤ 1.4e-6 (most cells 1e-8 .. 3e-7), 0.1-0.2 s per cell; log_g5_direct
       agrees to ~1e-9;
  G_6  stated ≤ 7e-3 (the 45 deg cells largest); against rules two steps finer the
       value moves by 1e-7 .. 2e-4 in most cells, 3e-3 in the worst seen (S = 14, 45 deg);
       1-20 s per cell on two cores, ~5 minutes for the 39 feasible cells.

The narrow disc and rings end where the narrow term is negligible against the broad ones
(disc_radius, RING_CUTOFF), which needs σ_b > 0; at σ_b = 0 the G_5 disc grows to the
whole sphere (still exact), while G_6 leaves everything in its unresolved part (stated
error 100 %). Independent checks (tests/analytic/test_fpi_rt.py): G_5 by the direct
quadrature log_g5_direct (β_1 on the sphere, the circle of the last two steps by the
trapezoid rule, the joints by the exact series of fpi_cl.model.weights: no mixture, no
closed form, no splitting) and, for σ_b = 0, by the FPI-SW quadrature (K is then one
Gaussian: FPI-SW with α = 1/ε², up to constants); path reversal, which changes every
split; refinement; and the generation solver.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import logsumexp

from fpi_cl.analytic.fpi_rt_closure import JointMixture, log_h2, product_weights
from fpi_cl.analytic.fpi_sw_reference import Reference
from fpi_cl.analytic.step_quadrature import Rule, _gauss, perpendicular_frame, step_nodes
from fpi_cl.model.weights import log_joint_series, series_lambda

# Feature windows, in units of ε (angles) or ε²/2 (the middle joint's layer in d).
LAYER = (0.5, 2.0, 6.0, 18.0)      # d = d_max - u ε²/2: the middle joint straight
POINT = (1.0, 3.0, 8.0)            # rings at these angles from a peeled kernel's point
RIDGE = (2.0, 6.0)                 # either side of a ridge
DISC = (1.0, 2.0, 3.5, 5.5, 8.0, 11.0, 15.0, 20.0, 28.0, 40.0)   # the narrow kernel's disc
DISC_TAIL = 1e-15                  # ... ends where narrow < DISC_TAIL x broad (or at θ = π)
POLE = 0.05                        # pole windows where ||r| - 1| < POLE (threshold at |r| = 1)
CHUNK = 1 << 16                    # nodes evaluated at once (memory, not accuracy)
RING_CUTOFF = 50.0                 # rings weighing less than e^-50 of a row's largest are left out


@dataclass(frozen=True)
class RuleRT:
    """Nodes per piece: n (radial pieces, φ pieces on discs), m (φ on rings, odd)."""
    n: int
    m: int

    def coarsened(self, step: int = 1) -> "RuleRT":
        return RuleRT(max(3, self.n - step), max(5, self.m - 2 * step))


# (fine rule, how much coarser the error's rules are, how many of them)
G5_RULE, G5_COARSEN, G5_LEVELS = RuleRT(10, 17), 2, 1
G6_RULE, G6_COARSEN, G6_LEVELS = RuleRT(5, 11), 1, 2


def _dot(x, y):
    return np.einsum("...i,...i->...", x, y)


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _circle_angle(f, radius):
    """Angular radius about f̂ of the circle {β: |f - β| = radius} on the unit sphere (nan
    where there is none); f (..., 3)."""
    fl = np.linalg.norm(f, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = (fl * fl + 1.0 - np.asarray(radius) ** 2) / (2.0 * fl)
    return np.where(np.abs(c) <= 1.0, np.arccos(np.clip(c, -1.0, 1.0)), np.nan)


def _windows(g, half_widths):
    """g and g ± w ε... for each w: (..., 1 + 2 len(half_widths))."""
    g = np.asarray(g, dtype=np.float64)[..., None]
    offsets = np.array([0.0] + [s * w for w in half_widths for s in (-1.0, 1.0)])
    return g + offsets


def _ring_angle_of_d(length, d):
    """Polar angle about r̂ of the ring at distance d from r (|r| = length)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        c = (length * length + 1.0 - d * d) / (2.0 * length)
    return np.where(np.abs(c) <= 1.0, np.arccos(np.clip(c, -1.0, 1.0)), np.nan)


def _pieces(edges, n, graded=None):
    """Gauss–Legendre nodes on consecutive pieces of sorted edges (..., E). graded (...,
    E-1) bool: those pieces through x = a + (b - a)(1 - cos πt)/2, which turns square-root
    behaviour at either end into smooth behaviour."""
    a, b = edges[..., :-1], edges[..., 1:]
    x, w = _gauss(n)
    half = 0.5 * (b - a)
    nodes = (0.5 * (a + b))[..., None] + half[..., None] * x
    weights = half[..., None] * w
    if graded is not None:
        t = 0.5 * (x + 1.0)
        g_nodes = a[..., None] + (b - a)[..., None] * (0.5 * (1.0 - np.cos(np.pi * t)))
        g_weights = (b - a)[..., None] * (0.25 * np.pi * np.sin(np.pi * t) * w)
        nodes = np.where(graded[..., None], g_nodes, nodes)
        weights = np.where(graded[..., None], g_weights, weights)
    shape = edges.shape[:-1] + (-1,)
    return nodes.reshape(shape), weights.reshape(shape)


def _frame(axis, normal=None):
    """e1, e2 ⊥ axis (..., 3); with the unit normal of a plane containing axis, e1 in that
    plane and e2 = normal."""
    if normal is None:
        return perpendicular_frame(axis)
    e1 = np.cross(np.broadcast_to(normal, np.shape(axis)), axis)
    e1 = e1 / np.linalg.norm(e1, axis=-1, keepdims=True)
    return e1, np.cross(axis, e1)


def _row_logsumexp(rows, log_values, weights, count):
    """log Σ_{k in row} weights_k e^{log_values_k} per row (weights may be negative)."""
    top = np.full(count, -np.inf)
    np.maximum.at(top, rows, log_values)
    safe = np.where(np.isfinite(top), top, 0.0)
    with np.errstate(invalid="ignore"):
        terms = np.where(np.isfinite(log_values), weights * np.exp(log_values - safe[rows]), 0.0)
    total = np.bincount(rows, weights=terms, minlength=count)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(total > 0, safe + np.log(np.where(total > 0, total, 1.0)), -np.inf)


# --- rings about a span, with product integration of the peeled joint -------------------

def _ring_product(r, d_max, angles, peel, mix, part, n, m, symmetry=None, normal=None, about_axis=False):
    """Nodes for  ∫ dΩ(β) K_part(β·peel) g(β)  over {|r - β| < d_max}, per row of r (P, 3):
    rings about r̂ at d = |r - β| (Gauss–Legendre on pieces split at the rings of polar
    angles `angles` (P, nb), nan ignored, and of the peel point ± POINT ε), φ by product
    integration of K_part on m nodes. symmetry: None, 'mirror' (r, peel and g symmetric
    about the plane with unit normal `normal`: half the nodes) or 'axial' (g independent
    of φ).
    about_axis: rings about the unit vectors r over the whole sphere, at polar angle θ
    (d_max unused). Returns rows, beta (K, 3), log_scale (K,), w (K,): the integral of
    row p is Σ_{rows = p} w e^{log_scale} g(beta)."""
    r = np.asarray(r, dtype=np.float64)
    count = r.shape[0]
    length = np.linalg.norm(r, axis=1)
    axis = r / length[:, None]
    if about_axis:
        return _axis_product(axis, angles, peel, mix, part, n, m, symmetry, normal)
    e1, e2 = _frame(axis, normal)
    cos_p = np.clip(_dot(peel, axis), -1.0, 1.0)
    theta_p = np.arccos(cos_p)
    phi_p = np.arctan2(_dot(peel, e2), _dot(peel, e1))
    eps = mix.eps
    point = np.abs(_windows(theta_p, [w * eps for w in POINT]))
    lo = np.abs(length - 1.0)
    hi = np.maximum(np.minimum(length + 1.0, d_max), lo)
    ring_angles = np.concatenate([np.asarray(angles, dtype=np.float64).reshape(count, -1), point], axis=1)
    d_breaks = np.sqrt(np.maximum(length[:, None] ** 2 + 1.0 - 2.0 * length[:, None] * np.cos(ring_angles), 0.0))
    d_breaks = np.where(np.isnan(ring_angles), lo[:, None], d_breaks)
    d_breaks = np.clip(d_breaks, lo[:, None], hi[:, None])
    edges = np.sort(np.concatenate([lo[:, None], d_breaks, hi[:, None]], axis=1), axis=1)
    d, wd = _pieces(edges, n)
    keep = wd > 0.0
    ring_row, _ = np.nonzero(keep)
    d, wd = d[keep], wd[keep]
    ln = length[ring_row]
    cos_t = np.clip((ln * ln + 1.0 - d * d) / (2.0 * ln), -1.0, 1.0)
    sin_t = np.sqrt(np.maximum(1.0 - cos_t * cos_t, 0.0))
    log_scale, w = product_weights(cos_t[:, None], sin_t[:, None], cos_p[ring_row], np.sin(theta_p[ring_row]),
                                   phi_p[ring_row], m, mix, part)
    log_scale = log_scale[:, 0] + np.log(wd) + np.log(d) - np.log(ln)
    return _ring_nodes(ring_row, cos_t, sin_t, log_scale, w[:, 0], axis, e1, e2, m, symmetry)


def _axis_product(axis, angles, peel, mix, part, n, m, symmetry, normal):
    """_ring_product's rings about unit axes at polar angle θ in [0, π] (dΩ = sin θ dθ dφ)."""
    count = axis.shape[0]
    e1, e2 = _frame(axis, normal)
    cos_p = np.clip(_dot(peel, axis), -1.0, 1.0)
    theta_p = np.arccos(cos_p)
    phi_p = np.arctan2(_dot(peel, e2), _dot(peel, e1))
    point = _windows(theta_p, [w * mix.eps for w in POINT])
    ring_angles = np.concatenate([np.asarray(angles, dtype=np.float64).reshape(count, -1), point], axis=1)
    ring_angles = np.clip(np.where(np.isnan(ring_angles), 0.0, ring_angles), 0.0, np.pi)
    edges = np.sort(np.concatenate([np.zeros((count, 1)), ring_angles, np.full((count, 1), np.pi)], axis=1), axis=1)
    th, wth = _pieces(edges, n)
    keep = wth > 0.0
    ring_row, _ = np.nonzero(keep)
    th, wth = th[keep], wth[keep]
    cos_t, sin_t = np.cos(th), np.sin(th)
    log_scale, w = product_weights(cos_t[:, None], sin_t[:, None], cos_p[ring_row], np.sin(theta_p[ring_row]),
                                   phi_p[ring_row], m, mix, part)
    with np.errstate(divide="ignore"):
        log_scale = log_scale[:, 0] + np.log(wth * sin_t)
    return _ring_nodes(ring_row, cos_t, sin_t, log_scale, w[:, 0], axis, e1, e2, m, symmetry)


def _ring_nodes(ring_row, cos_t, sin_t, log_scale, w, axis, e1, e2, m, symmetry):
    """Flat nodes of product-integrated rings (see _ring_product), folded by symmetry."""
    phi = 2.0 * np.pi * np.arange(m) / m
    if symmetry == "axial":
        w = w.sum(axis=1, keepdims=True)
        phi = phi[:1]
    elif symmetry == "mirror":
        half = (m - 1) // 2
        w = np.concatenate([w[:, :1], w[:, 1:half + 1] + w[:, m - half:][:, ::-1]], axis=1)
        phi = phi[:half + 1]
    # Rings whose weight is below e^{-RING_CUTOFF} of their row's largest are dropped (a
    # narrow peeled kernel leaves only the rings near its point).
    with np.errstate(divide="ignore"):
        size = log_scale + np.log(np.max(np.abs(w), axis=1))
    top = np.full(axis.shape[0], -np.inf)
    np.maximum.at(top, ring_row, size)
    live = np.isfinite(size) & (size > top[ring_row] - RING_CUTOFF)
    ring_row, cos_t, sin_t, log_scale, w = ring_row[live], cos_t[live], sin_t[live], log_scale[live], w[live]
    ring = (np.cos(phi)[None, :, None] * e1[ring_row][:, None, :]
            + np.sin(phi)[None, :, None] * e2[ring_row][:, None, :])
    beta = cos_t[:, None, None] * axis[ring_row][:, None, :] + sin_t[:, None, None] * ring
    k = phi.size
    return (np.repeat(ring_row, k), beta.reshape(-1, 3), np.repeat(log_scale, k), w.reshape(-1))


def _span_angles(length, eps):
    """Polar angles about r̂ of the features of β -> H_2(r - β, a, β) that depend on β only
    through d = |r - β| (rows of |r|): the middle joint's layer at d -> 2, the ridge
    |r - 2β| = 1 (the closing circle straight into β) and, near |r| = 1 where that ridge is
    born at the pole, pole windows."""
    length = np.asarray(length, dtype=np.float64)
    layer = _ring_angle_of_d(length[:, None], 2.0 - np.array(LAYER) * eps * eps / 2.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        ridge = np.where(length > 1.0, np.arccos(np.clip((length ** 2 + 3.0) / (4.0 * length), -1.0, 1.0)), np.nan)
    near = np.abs(length - 1.0) < POLE
    pole = np.where(near[:, None], np.array(POINT) * eps, np.nan)
    return np.concatenate([layer, _windows(ridge, [w * eps for w in RIDGE]), pole], axis=1)


def _log_h3_rows(r, a, peel, mix, rule, peel_part="all", a_part="all", b_part="all"):
    """log ∫ dΩ(β) K_{peel_part}(peel_p·β) H_2(r_p - β, a_p, β) per row: r (P, 3), a and
    peel (P, 3) or (3,); the closure's first joint (with a) keeps a_part of its kernel, its
    last (with β) b_part. -inf where |r_p| >= 3."""
    count = r.shape[0]
    a = np.broadcast_to(np.asarray(a, dtype=np.float64), r.shape)
    peel = np.broadcast_to(np.asarray(peel, dtype=np.float64), r.shape)
    out = np.full(count, -np.inf)
    length = np.linalg.norm(r, axis=1)
    todo = np.flatnonzero((length < 3.0) & (length > 0.0))
    per_row = 40 * rule.n * rule.m
    step = max(1, CHUNK // per_row)
    for start in range(0, todo.size, step):
        idx = todo[start:start + step]
        rows, beta, log_scale, w = _ring_product(r[idx], 2.0, _span_angles(length[idx], mix.eps),
                                                 peel[idx], mix, peel_part, rule.n, rule.m)
        if rows.size == 0:
            continue
        log_g = log_h2(r[idx][rows] - beta, a[idx][rows], beta, mix, a_part, b_part)
        out[idx] = _row_logsumexp(rows, log_scale + log_g, w, idx.size)
    return out


def _outer_angles(q, eps):
    """Polar angles about q̂ of the sharp features of the inner integral β_4 -> H_3(q - β_4,
    ω_S, β_4) with the first joint broad: the ridges |q - 3β| = 1 and |q - 2β| = 2 (two
    narrow joints straight at once), the edge layer at d -> 3 and the threshold at d = 1."""
    length = float(np.linalg.norm(q))
    ridges = [_windows(_circle_angle(q / 3.0, 1.0 / 3.0), [w * eps for w in RIDGE]),
              _windows(_circle_angle(q / 2.0, 1.0), [w * eps for w in RIDGE])]
    d = [3.0 - u * eps * eps / 2.0 for u in LAYER] + [1.0] + [1.0 + s * u * eps * eps / 2.0
                                                          for u in LAYER for s in (-1.0, 1.0)]
    layers = _ring_angle_of_d(length, np.array(d))
    return np.concatenate([np.concatenate(ridges), layers])[None, :]


def _symmetry(q, omega_s, omega_r):
    """('axial', None) when q, ω_S, ω_R lie on one line, ('mirror', unit normal) when in
    one plane, else (None, None)."""
    qh = _unit(q)
    off_s, off_r = np.cross(qh, omega_s), np.cross(qh, omega_r)
    if np.linalg.norm(off_s) < 1e-12 and np.linalg.norm(off_r) < 1e-12:
        return "axial", None
    normal = _unit(off_s if np.linalg.norm(off_s) >= np.linalg.norm(off_r) else off_r)
    if abs(float(np.dot(normal, omega_s))) < 1e-12 and abs(float(np.dot(normal, omega_r))) < 1e-12:
        return "mirror", normal
    return None, None


# --- discs about a narrow end joint ------------------------------------------------------

def _tangent_angles(axis, centre, gamma):
    """Polar angles about axis of the extreme rings of the circles about centre (unit)
    with angular radii gamma (P, k)."""
    tc = np.arccos(np.clip(_dot(axis, centre), -1.0, 1.0))[:, None]
    return [np.abs(tc - gamma), np.minimum(tc + gamma, 2.0 * np.pi - tc - gamma)]


def disc_radius(mix: JointMixture) -> float:
    """Where the narrow term falls below DISC_TAIL times the broad ones at the same turn:
    beyond, leaving it out changes the joint kernel by less than that (relative), whatever
    the rest of the integrand does. θ = π without a broad part (σ_b = 0)."""
    theta = np.linspace(0.0, np.pi, 4097)[1:]
    c = np.cos(theta)
    ok = mix.log_joint(c, "narrow") < math.log(DISC_TAIL) + mix.log_joint(c, "broad")
    return float(theta[np.argmax(ok)]) if np.any(ok) else math.pi


def _disc(axis, n, eps, radius, circles=(), clip=None, normal=None, half=False):
    """Nodes for ∫ dΩ(β) f(β) over the disc θ <= radius about `axis` (P, 3): rings in
    θ (Gauss–Legendre on the pieces between the DISC radii and the rings where a circle or
    the clip boundary is tangent, those pieces graded), each ring's φ range
    restricted to clip = (centre (P, 3), d_max): |centre - β| < d_max, split into 4 (2 on
    the half disc) and where the circles [(unit axis (P, 3), angular radii (P, k))] cross
    it, n nodes per piece. half: φ in [0, π] with doubled weights (e1 in the mirror plane
    of unit normal `normal`, which must hold axis, the circles' axes and the clip centre).
    Returns rows, beta (K, 3), log_w (K,)."""
    axis = np.asarray(axis, dtype=np.float64)
    count = axis.shape[0]
    e1, e2 = _frame(axis, normal)
    radii = [0.0] + [c * eps for c in DISC if c * eps < radius] + [radius]
    base = np.broadcast_to(np.array(radii), (count, len(radii)))
    extra = []
    all_circles = [(np.asarray(c, dtype=np.float64), np.asarray(g, dtype=np.float64).reshape(count, -1))
                   for c, g in circles]
    if clip is not None:
        centre = np.asarray(clip[0], dtype=np.float64)
        cl = np.linalg.norm(centre, axis=1)
        # {|centre - β| < d_max} = {centrê·β > cos γ}: γ = π holds the whole sphere, 0 none
        clip_gamma = np.arccos(np.clip((cl * cl + 1.0 - clip[1] ** 2) / (2.0 * cl), -1.0, 1.0))[:, None]
        clip_axis = _unit(centre)
        extra += _tangent_angles(axis, clip_axis, clip_gamma)
    for c, g in all_circles:
        extra += _tangent_angles(axis, c, g)
    top = base[:, -1:]
    if extra:
        tang = np.concatenate(extra, axis=1)
        tang = np.where(np.isnan(tang) | (tang <= 0.0) | (tang >= top), np.nan, tang)
    else:
        tang = np.full((count, 0), np.nan)
    theta = np.concatenate([base, np.where(np.isnan(tang), 0.0, tang)], axis=1)
    is_tangent = np.concatenate([np.zeros(base.shape, bool), ~np.isnan(tang)], axis=1)
    order = np.argsort(theta, axis=1)
    theta = np.take_along_axis(theta, order, axis=1)
    is_tangent = np.take_along_axis(is_tangent, order, axis=1)
    graded = is_tangent[:, :-1] | is_tangent[:, 1:]
    th, wth = _pieces(theta, n, graded)
    keep = wth > 0.0
    ring_row, _ = np.nonzero(keep)
    th = th[keep]
    cos_t, sin_t = np.cos(th), np.sin(th)
    wu = wth[keep] * sin_t
    ax, f1, f2 = axis[ring_row], e1[ring_row], e2[ring_row]
    full = 2.0 * np.pi if not half else np.pi
    start = np.zeros(ring_row.size)
    length = np.full(ring_row.size, full)
    if clip is not None:
        ca = _dot(clip_axis[ring_row], ax)
        c1, c2 = _dot(clip_axis[ring_row], f1), _dot(clip_axis[ring_row], f2)
        cp, phc = np.hypot(c1, c2), np.arctan2(c2, c1)
        need = np.cos(clip_gamma[ring_row, 0])         # clip_axis·β > need inside
        with np.errstate(invalid="ignore", divide="ignore"):
            kappa = (need - cos_t * ca) / (sin_t * cp)
        inside_all = ~(kappa > -1.0)
        empty = kappa >= 1.0
        arc = np.arccos(np.clip(np.nan_to_num(kappa, nan=-1.0), -1.0, 1.0))
        degenerate = ~np.isfinite(kappa)
        on_axis_inside = cos_t * ca > need
        if half:
            # a half disc with the clip centre in the plane (φ_c = 0 or π): [0, π] ∩ arc
            lo = np.where(np.cos(phc) > 0, 0.0, np.pi - arc)
            hi = np.where(np.cos(phc) > 0, arc, np.pi)
            start = np.where(inside_all, 0.0, lo)
            length = np.where(inside_all, np.pi, hi - lo)
        else:
            start = np.where(inside_all, 0.0, phc - arc)
            length = np.where(inside_all, 2.0 * np.pi, 2.0 * arc)
        length = np.where(degenerate, np.where(on_axis_inside, full, 0.0), length)
        length = np.where(empty & ~degenerate, 0.0, length)
    pieces = 2 if half else 4
    breaks = [np.broadcast_to(full * np.arange(pieces) / pieces, (ring_row.size, pieces))]
    for c, g in all_circles:
        cc, gg = c[ring_row], g[ring_row]
        fa, g1, g2 = _dot(cc, ax), _dot(cc, f1), _dot(cc, f2)
        fp, phf = np.hypot(g1, g2), np.arctan2(g2, g1)
        with np.errstate(invalid="ignore", divide="ignore"):
            cosd = (np.cos(gg) - (cos_t * fa)[:, None]) / (sin_t * fp)[:, None]
        ok = np.abs(cosd) <= 1.0
        delta = np.arccos(np.clip(np.nan_to_num(cosd), -1.0, 1.0))
        breaks += [np.where(ok, phf[:, None] + delta, np.nan), np.where(ok, phf[:, None] - delta, np.nan)]
    breaks = np.concatenate(breaks, axis=1)
    rel = np.mod(breaks - start[:, None], 2.0 * np.pi)
    rel = np.where(np.isnan(rel) | (rel >= length[:, None]), 0.0, rel)
    edges = np.sort(np.concatenate([np.zeros((ring_row.size, 1)), rel, length[:, None]], axis=1), axis=1)
    t, wt = _pieces(edges, n)
    phi = start[:, None] + t
    beta = (cos_t[:, None, None] * ax[:, None, :]
            + sin_t[:, None, None] * (np.cos(phi)[..., None] * f1[:, None, :] + np.sin(phi)[..., None] * f2[:, None, :]))
    with np.errstate(divide="ignore"):
        log_w = np.log(wu)[:, None] + np.log(wt) + (math.log(2.0) if half else 0.0)
    live = wt > 0.0
    rows = np.broadcast_to(ring_row[:, None], wt.shape)
    return rows[live], beta[live], log_w[live]


# --- the groups ---------------------------------------------------------------------------

def _last_peeled(q, omega_s, omega_r, mix, rule, last_part, levels, symmetry, normal):
    """Group (i) (and (ii) on the reversed path): j_0 broad, j_e = last_part.
    levels 1: G_5 (one ring level over H_2); 2: G_6 (rings over the inner H_3)."""
    q = np.asarray(q, dtype=np.float64)
    length = np.array([np.linalg.norm(q)])
    if levels == 1:
        angles = _span_angles(length, mix.eps)
        d_max = 2.0
    else:
        angles = _outer_angles(q, mix.eps)
        d_max = 3.0
    rows, beta, log_scale, w = _ring_product(q[None, :], d_max, angles, omega_r[None, :], mix,
                                             last_part, rule.n, rule.m, symmetry, normal)
    if beta.shape[0] == 0:
        return -math.inf
    if levels == 1:
        log_g = log_h2(q[None, :] - beta, omega_s, beta, mix, "broad", "all")
    else:
        log_g = _log_h3_rows(q[None, :] - beta, omega_s, beta, mix, rule, "all", "broad", "all")
    return float(_row_logsumexp(rows, log_scale + log_g, w, 1)[0])


def _both_narrow_g5(q, omega_s, omega_r, mix, rule, normal, half):
    """Group (iii) of G_5: β_1 on the disc about ω_S, the last two steps closed with the
    last joint narrow."""
    eps = mix.eps
    length = np.array([np.linalg.norm(q)])
    c3 = q - omega_r
    circles = [(_unit(q)[None, :], _span_angles(length, eps)),
               (_unit(c3)[None, :], _windows(_circle_angle(c3[None, :], 1.0), [w * eps for w in RIDGE]))]
    _, beta, log_w = _disc(omega_s[None, :], rule.n, eps, disc_radius(mix), circles, clip=(q[None, :], 2.0),
                           normal=normal, half=half)
    if beta.shape[0] == 0:
        return -math.inf
    t = (log_w + mix.log_joint(beta @ omega_s, "narrow")
         + log_h2(q[None, :] - beta, beta, omega_r, mix, "all", "narrow"))
    return float(logsumexp(t))


def _both_narrow_g6(q, omega_s, omega_r, mix, rule, symmetry, normal, j1, j3):
    """A part of group (iii) of G_6 (j_0 and j_e narrow): the closure's outer joints
    β_1·β_2 and β_3·β_4 keep parts j1 and j3 of their kernels. β_1 (kernel about ω_S,
    narrow) on rings about the axis of the outer ridge the part has, β_4 (about ω_R,
    narrow) on rings about q - β_1: j1 broad keeps every sharp curve of the inner
    integrand on those rings; j3 narrow adds the ridge |q - 2ω_R - β_1| = 1 outside,
    j3 broad the layer |q - ω_R - β_1| = 2."""
    eps = mix.eps
    if j3 == "narrow":
        centre, radius = q - 2.0 * omega_r, 1.0
    else:
        centre, radius = q - omega_r, 2.0
    if np.linalg.norm(centre) < 1e-12:
        axis, angles = omega_s, np.full((1, 1), np.nan)
    else:
        axis = _unit(centre)
        angles = _windows(_circle_angle(centre[None, :], radius), [w * eps for w in RIDGE])
    if symmetry == "axial" and np.linalg.norm(np.cross(axis, omega_s)) > 1e-12:
        symmetry = None
    rows, beta1, log_scale, w = _ring_product(axis[None, :], 0.0, angles, omega_s[None, :], mix, "narrow",
                                              rule.n, rule.m, symmetry, normal, about_axis=True)
    if beta1.shape[0] == 0:
        return -math.inf
    log_g = _log_h3_rows(q[None, :] - beta1, beta1, omega_r, mix, rule, "narrow", j1, j3)
    return float(_row_logsumexp(rows, log_scale + log_g, w, 1)[0])


def _log_integral(m_segments, q, omega_s, omega_r, mix, rule):
    """(log ∫ ∏ K dμ_N^q without Δs^-3 e^{-σ_t S}, the logs of its resolved parts, the log
    of the part only estimated)."""
    symmetry, normal = _symmetry(q, omega_s, omega_r)
    levels = m_segments - 4
    parts = [_last_peeled(q, omega_s, omega_r, mix, rule, "all", levels, symmetry, normal),
             _last_peeled(-q, -omega_r, -omega_s, mix, rule, "narrow", levels, symmetry, normal)]
    if levels == 1:
        parts.append(_both_narrow_g5(q, omega_s, omega_r, mix, rule, normal, symmetry is not None))
        return float(logsumexp(parts)), parts, -math.inf
    reverse = (-q, -omega_r, -omega_s)
    parts += [_both_narrow_g6(q, omega_s, omega_r, mix, rule, symmetry, normal, "broad", "broad"),
              _both_narrow_g6(q, omega_s, omega_r, mix, rule, symmetry, normal, "broad", "narrow"),
              _both_narrow_g6(*reverse, mix, rule, symmetry, normal, "broad", "narrow")]
    # All four joints at the ends narrow: no ring family follows both closure ridges, so
    # this part is only estimated (with j1 off its rings); it counts in full as error.
    rough = _both_narrow_g6(q, omega_s, omega_r, mix, rule, symmetry, normal, "narrow", "narrow")
    return float(logsumexp(parts + [rough])), parts, rough


def _setup(bc, medium, segments):
    if bc.segments != segments:
        raise ValueError(f"G_{segments} needs segments = {segments}, not {bc.segments}")
    mix = JointMixture(series_lambda(medium.sigma_b, bc.ds, medium.mu), medium.mu, medium.epsilon)
    const = -3.0 * math.log(bc.ds) - (medium.sigma_a + medium.sigma_b) * bc.arclength
    ends = (np.asarray(bc.q, dtype=np.float64), np.asarray(bc.source_direction, dtype=np.float64),
            np.asarray(bc.receiver_direction, dtype=np.float64))
    return mix, const, ends


def _reference_log(bc, medium, segments, rule, coarsen, levels=1):
    """(value, error, detail): the error is the largest change between successive rules
    (fine, then `levels` rules each `coarsen` coarser), plus the mixture's truncation and
    the part left unresolved."""
    mix, const, (q, omega_s, omega_r) = _setup(bc, medium, segments)
    if not np.linalg.norm(q) < segments - 2:
        return -math.inf, 0.0, {}
    fine, parts, rough = _log_integral(segments, q, omega_s, omega_r, mix, rule)
    values = [fine]
    for _ in range(levels):
        rule = rule.coarsened(coarsen)
        values.append(_log_integral(segments, q, omega_s, omega_r, mix, rule)[0])
    change = max(abs(a - b) for a, b in zip(values[:-1], values[1:]))
    error = change + 3.0 * (segments - 1) * mix.tol + math.exp(rough - fine)
    return fine + const, error, {"groups": [p + const for p in parts],
                                 "coarse": [v + const for v in values[1:]],
                                 "unresolved": rough + const, "mixture_terms": mix.n}


def log_g5(bc, medium, rule: RuleRT = G5_RULE, coarsen: int = G5_COARSEN, levels: int = G5_LEVELS):
    """(log G_5, error estimate of that log) for FPI-RT; -inf (error 0) when infeasible."""
    value, error, _ = _reference_log(bc, medium, 5, rule, coarsen, levels)
    return value, error


def log_g6(bc, medium, rule: RuleRT = G6_RULE, coarsen: int = G6_COARSEN, levels: int = G6_LEVELS):
    """(log G_6, error estimate of that log) for FPI-RT; -inf (error 0) when infeasible."""
    value, error, _ = _reference_log(bc, medium, 6, rule, coarsen, levels)
    return value, error


def log_g5_direct(bc, medium, rule: Rule = Rule(64, 128), circle: int = 256) -> float:
    """log G_5 by direct quadrature of the discrete integral, independent of the mixture and
    of the closed form: β_1 over the sphere (step_quadrature, d = |q - β_1| < 2, split at
    the ridge and layer rings), the last two steps on the circle of q - β_1 by the
    `circle`-point trapezoid rule, every joint from fpi_cl.model.weights.log_joint_series."""
    if bc.segments != 5:
        raise ValueError(f"G_5 needs segments = 5, not {bc.segments}")
    q = np.asarray(bc.q, dtype=np.float64)
    omega_s = np.asarray(bc.source_direction, dtype=np.float64)
    omega_r = np.asarray(bc.receiver_direction, dtype=np.float64)
    if not np.linalg.norm(q) < 3.0:
        return -math.inf
    lam = series_lambda(medium.sigma_b, bc.ds, medium.mu)

    def log_k(t1, t2):
        x = np.linalg.norm(t2 - t1, axis=-1)
        return log_joint_series(x, lam, medium.mu, medium.epsilon)

    length = float(np.linalg.norm(q))
    eps = medium.epsilon
    breaks = [2.0 - u * eps * eps / 2.0 for u in LAYER]
    if length > 1.0:
        breaks.append(math.sqrt((length * length - 1.0) / 2.0))
    beta1, log_w, _ = step_nodes(q[None, :], rule, d_max=2.0, breaks=tuple(breaks))
    beta1, log_w = beta1[0], log_w[0]
    live = np.isfinite(log_w)
    beta1, log_w = beta1[live], log_w[live]
    total = []
    psi = 2.0 * np.pi * (np.arange(circle) + 0.5) / circle
    step = max(1, CHUNK // circle)
    for start in range(0, beta1.shape[0], step):
        b1 = beta1[start:start + step]
        lw = log_w[start:start + step]
        s = q[None, :] - b1
        d = np.linalg.norm(s, axis=1)
        axis = s / d[:, None]
        e1, e2 = perpendicular_frame(axis)
        radius = np.sqrt(np.maximum(1.0 - d * d / 4.0, 0.0))
        u = np.cos(psi)[None, :, None] * e1[:, None, :] + np.sin(psi)[None, :, None] * e2[:, None, :]
        b2 = 0.5 * s[:, None, :] + radius[:, None, None] * u
        b3 = s[:, None, :] - b2
        b1b = np.broadcast_to(b1[:, None, :], b2.shape)
        path = (log_k(omega_s, b1b) + log_k(b1b, b2) + log_k(b2, b3) + log_k(b3, omega_r))
        total.append(lw[:, None] - np.log(d)[:, None] + math.log(2.0 * np.pi / circle) + path)
    value = float(logsumexp(np.concatenate([t.ravel() for t in total])))
    return value - 3.0 * math.log(bc.ds) - (medium.sigma_a + medium.sigma_b) * bc.arclength


def fpi_rt_reference(bc, medium) -> Reference:
    """The FPI-RT reference for M = 5 or 6 with its stated error (of the natural log)."""
    m = bc.segments
    if m not in (5, 6):
        raise ValueError(f"no FPI-RT reference for M = {m} (M = 5 or 6)")
    settings = (G5_RULE, G5_COARSEN, G5_LEVELS) if m == 5 else (G6_RULE, G6_COARSEN, G6_LEVELS)
    value, error, detail = _reference_log(bc, medium, m, *settings)
    method = ("quadrature over one free step, last two closed (FPI-RT joints)" if m == 5 else
              "recursion eq. 5.9 with FPI-RT joints (two free steps, last two closed)")
    return Reference(value, error, method, detail)
