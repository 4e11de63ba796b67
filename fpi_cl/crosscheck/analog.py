"""Analog Monte Carlo truths for the physical walk of issue 12 (numpy, units: mm).

Two walks from a unit pencil impulse at `source` along `direction`, both stopped at path
length S, with the weight e^{−σ_a S}:

* the discrete walk: M segments; at each node the photon takes k ~ Poisson(λ) scatterings
  and turns by one Henyey–Greenstein deviate of parameter g^k (k HG scatterings compose to
  HG(g^k) exactly), or, when k = 0, keeps its direction (ε = 0) or turns by a von
  Mises–Fisher deviate of concentration 1/ε². Where the nodes sit and what λ they carry is
  the `placement` (placement_nodes); "joints" is the kernel of the issue.
* the continuous walk (the RTE): exponential free paths of rate σ_b, HG(g) scattering.

n(x_R, S), the density per unit volume of the end point (direction integrated), is the
mean of e^{−σ_a S} 1[x_S ∈ cell] / |cell| over photons, for a small cell (an axis-aligned
cube, the shape of an MCX voxel, or a ball) centred at x_R; the standard error is that of
the per-photon mean. A cell average differs from the point value by O(size²); both
crosscheck codes average over the same cell, so comparisons between them do not see it.

Randomness: chunk c of a run draws from Generator(Philox(SeedSequence([seed, stream, c]))),
so a run is reproducible for its seed and chunk size and memory stays bounded by the chunk.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from fpi_cl.errors import UserError

PLACEMENTS = ("joints", "joints-scaled", "midpoint", "trapezoid")
DEFAULT_CHUNK = 1 << 18


@dataclass(frozen=True)
class Medium:
    """μa = sigma_a, μs = sigma_b (1/mm), g the HG anisotropy, epsilon the width of the
    unscattered joint (0: kept exactly), refractive_index n (t = n S / c)."""
    sigma_a: float
    sigma_b: float
    g: float
    epsilon: float = 0.0
    refractive_index: float = 1.0

    def __post_init__(self):
        if self.sigma_a < 0 or self.sigma_b < 0:
            raise UserError("medium: sigma_a and sigma_b must be >= 0")
        if not -1.0 < self.g < 1.0:
            raise UserError(f"medium.g: {self.g} is not in (-1, 1)")
        if self.epsilon < 0:
            raise UserError("medium.epsilon: must be >= 0")
        if self.refractive_index <= 0:
            raise UserError("medium.refractive_index: must be > 0")


@dataclass
class Density:
    """n(x_R, S) per unit volume (1/mm³) at receivers × path lengths, with standard errors."""
    regions: list                  # (R,) Region
    path_lengths: np.ndarray       # (G,) mm
    value: np.ndarray              # (R, G)
    stderr: np.ndarray             # (R, G)
    photons: int
    label: str = ""
    seconds: float = 0.0
    extra: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------- samplers

def hg_pdf(mu, g):
    """Henyey–Greenstein density per steradian of the cosine mu to the incoming direction."""
    mu, g = np.asarray(mu, float), np.asarray(g, float)
    return (1.0 - g * g) / (4.0 * np.pi * (1.0 + g * g - 2.0 * g * mu) ** 1.5)


def vmf_pdf(mu, kappa):
    """von Mises–Fisher density per steradian, concentration kappa (stable for large kappa)."""
    mu = np.asarray(mu, float)
    return kappa / (2.0 * np.pi * -np.expm1(-2.0 * kappa)) * np.exp(kappa * (mu - 1.0))


def sample_hg(rng: np.random.Generator, g, n: int) -> np.ndarray:
    """Cosines of n HG deviates by inversion of the CDF; g a scalar or (n,) array."""
    xi = rng.random(n)
    g = np.broadcast_to(np.asarray(g, float), (n,))
    mu = 2.0 * xi - 1.0
    big = np.abs(g) > 1e-6          # below it HG is uniform to within 1e-6
    if big.any():
        gb, xb = g[big], xi[big]
        t = (1.0 - gb * gb) / (1.0 - gb + 2.0 * gb * xb)
        mu[big] = (1.0 + gb * gb - t * t) / (2.0 * gb)
    return np.clip(mu, -1.0, 1.0)


def sample_vmf(rng: np.random.Generator, kappa: float, n: int) -> np.ndarray:
    """Cosines of n vMF deviates: mu = 1 + log(u + (1 − u) e^{−2κ}) / κ, u in (0, 1]."""
    u = 1.0 - rng.random(n)
    return np.clip(1.0 + np.log(u + (1.0 - u) * math.exp(-2.0 * kappa)) / kappa, -1.0, 1.0)


def sample_poisson_positive(rng: np.random.Generator, lam: float, n: int) -> np.ndarray:
    """k ≥ 1 from Poisson(lam) conditioned on k ≥ 1, by inversion (k is small here)."""
    u = rng.random(n)
    k = np.ones(n, dtype=np.int64)
    p = lam * math.exp(-lam) / -math.expm1(-lam)
    cdf = p
    left = u > cdf
    j = 1
    while left.any() and j < 200:
        j += 1
        p *= lam / j
        cdf += p
        k[left] += 1
        left &= u > cdf
    return k


def turn(d: np.ndarray, mu: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Unit vectors at cosine mu to the unit vectors d (n, 3), azimuth phi about them."""
    ux, uy, uz = d[:, 0], d[:, 1], d[:, 2]
    st = np.sqrt(np.maximum(1.0 - mu * mu, 0.0))
    cp, sp = np.cos(phi), np.sin(phi)
    out = np.empty_like(d)
    w = np.sqrt(np.maximum(1.0 - uz * uz, 0.0))
    polar = w < 1e-6                 # the frame below is singular along ±z
    with np.errstate(invalid="ignore", divide="ignore"):
        out[:, 0] = st * (ux * uz * cp - uy * sp) / w + ux * mu
        out[:, 1] = st * (uy * uz * cp + ux * sp) / w + uy * mu
    out[:, 2] = -st * cp * w + uz * mu
    if polar.any():
        out[polar, 0] = st[polar] * cp[polar]
        out[polar, 1] = st[polar] * sp[polar]
        out[polar, 2] = np.sign(uz[polar]) * mu[polar]
    # renormalise so that rounding does not accumulate over hundreds of turns
    out /= np.linalg.norm(out, axis=1)[:, None]
    return out


# ----------------------------------------------------------------------------- placements

def placement_nodes(path_length: float, segments: int, sigma_b: float, placement: str):
    """(arclengths of the nodes, Poisson mean per node) of the discrete walk.

    joints        the issue's walk: M−1 joints at s = jΔs (Δs = S/M), mean σ_b Δs each;
                  they cover (M−1)Δs of S, the first and last half-segments get none.
    joints-scaled the same joints with mean σ_b S/(M−1): the right total count.
    midpoint      M−1 cells of h = S/(M−1), each cell's scatterings at its midpoint
                  (s = (j − ½)h, mean σ_b h): segments h/2, h, …, h, h/2 (a midpoint rule,
                  symmetric in each cell, so the lumping error is second order).
    trapezoid     M equal segments, nodes at s = jΔs for j = 0…M−1 with mean σ_b Δs and
                  σ_b Δs/2 at the source (j = 0) — the trapezoidal rule; its node at x_M
                  (σ_b Δs/2) is left out since it cannot move the end point.
    """
    if placement not in PLACEMENTS:
        raise UserError(f"placement: {placement!r} is not one of {', '.join(PLACEMENTS)}")
    m = int(segments)
    if m < 1 or (m < 2 and placement in ("joints-scaled", "midpoint")):
        raise UserError(f"segments: {segments} is too few for placement {placement}")
    s_total = float(path_length)
    ds = s_total / m
    if placement == "joints":
        return ds * np.arange(1, m), np.full(m - 1, sigma_b * ds)
    if placement == "joints-scaled":
        return ds * np.arange(1, m), np.full(m - 1, sigma_b * s_total / (m - 1))
    if placement == "midpoint":
        h = s_total / (m - 1)
        return h * (np.arange(1, m) - 0.5), np.full(m - 1, sigma_b * h)
    lam = np.full(m, sigma_b * ds)
    lam[0] *= 0.5
    return ds * np.arange(0, m), lam


def node_mean_cosine(lam: float, g: float, epsilon: float) -> float:
    """E[T·T'] over one node: e^{−λ} A(1/ε²) + Σ_{k≥1} Poisson(k; λ) g^k, A the vMF mean."""
    if epsilon > 0:
        kappa = 1.0 / epsilon ** 2
        a = 1.0 / math.tanh(kappa) - 1.0 / kappa
    else:
        a = 1.0
    return math.exp(-lam) * a + math.exp(-lam * (1.0 - g)) - math.exp(-lam)


def discrete_mean_projection(medium: Medium, path_length, segments, placement="joints") -> float:
    """E[(x_M − x_0)·ω_S] of the discrete walk, closed form (mean cosines multiply)."""
    s_nodes, lam = placement_nodes(path_length, segments, medium.sigma_b, placement)
    edges = np.concatenate([[0.0], s_nodes, [float(path_length)]])
    lengths = np.diff(edges)
    cos = np.cumprod([1.0] + [node_mean_cosine(x, medium.g, medium.epsilon) for x in lam])
    return float(np.sum(lengths * cos))


def continuous_mean_projection(medium: Medium, path_length) -> float:
    """E[(x_S − x_0)·ω_S] of the RTE walk: (1 − e^{−μs(1−g)S}) / (μs(1−g))."""
    rate = medium.sigma_b * (1.0 - medium.g)
    s = float(path_length)
    return s if rate == 0 else -math.expm1(-rate * s) / rate


# ----------------------------------------------------------------------------- walks
# The walks keep positions and directions as separate 1-D arrays (x, y, z, u, v, w):
# numpy's passes over them are contiguous, and a finished photon is dropped from them only
# when a quarter of the chunk has finished (compacting every step costs more than it saves).

def _generator(seed: int, stream: int, chunk: int) -> np.random.Generator:
    return np.random.Generator(np.random.Philox(np.random.SeedSequence([seed, stream, chunk])))


def turn_soa(u, v, w, mu, phi):
    """turn() on separate components, without the renormalisation."""
    st = np.sqrt(np.maximum(1.0 - mu * mu, 0.0))
    cp, sp = np.cos(phi), np.sin(phi)
    r = np.sqrt(np.maximum(1.0 - w * w, 0.0))
    polar = r < 1e-6
    r_safe = np.where(polar, 1.0, r)
    a = st / r_safe
    nu = a * (u * w * cp - v * sp) + u * mu
    nv = a * (v * w * cp + u * sp) + v * mu
    nw = -st * cp * r + w * mu
    if polar.any():
        nu[polar] = st[polar] * cp[polar]
        nv[polar] = st[polar] * sp[polar]
        nw[polar] = np.sign(w[polar]) * mu[polar]
    return nu, nv, nw


def _renormalise(u, v, w):
    norm = np.sqrt(u * u + v * v + w * w)
    return u / norm, v / norm, w / norm


def _scatter(rng, u, v, w, g_par):
    n = u.size
    mu = sample_hg(rng, g_par, n)
    phi = (2.0 * np.pi) * rng.random(n, dtype=np.float32)      # azimuth: float32 is plenty
    return turn_soa(u, v, w, mu, phi.astype(np.float64))


def _compact(mask, *arrays):
    """The arrays restricted to the photons still walking (once a quarter have stopped, so
    the vector work shrinks with them)."""
    keep = np.flatnonzero(mask)
    return tuple(a[keep] for a in arrays)


def _start(n, direction):
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    return (np.zeros(n), np.zeros(n), np.zeros(n), np.full(n, d[0]), np.full(n, d[1]),
            np.full(n, d[2]))


def continuous_end_points(rng, medium: Medium, targets: np.ndarray,
                          direction=(1, 0, 0)) -> np.ndarray:
    """Positions (n, G, 3) of n RTE photons from the origin at the path lengths targets
    (n, G), each row increasing: one trajectory is read at all its G path lengths."""
    targets = np.asarray(targets, float)
    n, n_gates = targets.shape
    ends = np.empty((n, n_gates, 3))
    x, y, z, u, v, w = _start(n, direction)
    s = np.zeros(n)
    gate = np.zeros(n, dtype=np.int64)          # the next path length to read, per photon
    ident = np.arange(n)
    t = targets
    rows = np.arange(n)
    step = 0
    while ident.size:
        m = ident.size
        if medium.sigma_b > 0:
            ell = rng.standard_exponential(m) / medium.sigma_b
        else:
            ell = np.full(m, np.inf)
        s1 = s + ell
        open_ = gate < n_gates
        tn = t[rows, np.minimum(gate, n_gates - 1)]
        hit = np.flatnonzero(open_ & (tn < s1))
        while hit.size:                         # a free path may pass several path lengths
            dt = tn[hit] - s[hit]
            k = ident[hit]
            gk = gate[hit]
            ends[k, gk, 0] = x[hit] + dt * u[hit]
            ends[k, gk, 1] = y[hit] + dt * v[hit]
            ends[k, gk, 2] = z[hit] + dt * w[hit]
            gate[hit] += 1
            hit = hit[gate[hit] < n_gates]
            tn[hit] = t[rows[hit], gate[hit]]
            hit = hit[tn[hit] < s1[hit]]
        alive = gate < n_gates
        if not alive.any():
            break
        if np.count_nonzero(alive) < 0.75 * m:
            x, y, z, u, v, w, s, s1, ell, gate, ident, rows = _compact(
                alive, x, y, z, u, v, w, s, s1, ell, gate, ident, rows)
        x += ell * u
        y += ell * v
        z += ell * w
        s = s1
        u, v, w = _scatter(rng, u, v, w, medium.g)
        step += 1
        if step % 8 == 0:
            u, v, w = _renormalise(u, v, w)
    return ends


def discrete_end_points(rng, medium: Medium, n: int, path_length: float, segments: int,
                        placement: str = "joints", direction=(1, 0, 0)) -> np.ndarray:
    """End points (n, 3) of n discrete walks from the origin. With ε = 0 the walk is
    straight between the nodes that scatter, so it jumps from one to the next by a
    geometric count of nodes (its cost is the number of scatterings, not M); with ε > 0 it
    visits every node."""
    s_nodes, lam = placement_nodes(path_length, segments, medium.sigma_b, placement)
    s_total = float(path_length)
    x, y, z, u, v, w = _start(n, direction)
    if medium.epsilon > 0:
        kappa = 1.0 / medium.epsilon ** 2
        s_prev = 0.0
        for step, (s_j, lam_j) in enumerate(zip(s_nodes, lam)):
            ds = s_j - s_prev
            x, y, z = x + ds * u, y + ds * v, z + ds * w
            s_prev = s_j
            k = rng.poisson(lam_j, n)
            mu = np.empty(n)
            zero = k == 0
            mu[zero] = sample_vmf(rng, kappa, int(zero.sum()))
            mu[~zero] = sample_hg(rng, medium.g ** k[~zero], int((~zero).sum()))
            u, v, w = turn_soa(u, v, w, mu, 2.0 * np.pi * rng.random(n))
            if step % 8 == 7:
                u, v, w = _renormalise(u, v, w)
        ds = s_total - s_prev
        return np.stack([x + ds * u, y + ds * v, z + ds * w], axis=1)
    n_nodes = s_nodes.size
    if n_nodes == 0 or medium.sigma_b == 0:
        return np.stack([x + s_total * u, y + s_total * v, z + s_total * w], axis=1)
    # runs of nodes with one λ: a geometric jump stays inside its run
    change = np.flatnonzero(np.diff(lam) != 0) + 1
    starts = np.concatenate([[0], change])
    ends_run = np.concatenate([change, [n_nodes]])
    run_end = np.repeat(ends_run, ends_run - starts)      # per node: the end of its run
    p_node = -np.expm1(-lam)
    uniform = np.all(lam == lam[0])
    out = np.empty((n, 3))
    s = np.zeros(n)
    j = np.zeros(n, dtype=np.int64)        # the next node that may scatter; n_nodes: done
    ident = np.arange(n)
    step = 0
    while ident.size:
        m = ident.size
        live = j < n_nodes
        jc = np.minimum(j, n_nodes - 1)
        jump = rng.geometric(p_node[0], m) if uniform else rng.geometric(p_node[jc])
        cand = j + jump - 1
        stop = run_end[jc]
        hit = live & (cand < stop)
        # a photon with no more scatterings in its run moves on to the next run
        j = np.where(hit, cand + 1, np.where(live, stop, j))
        c = np.minimum(cand, n_nodes - 1)
        ds = np.where(hit, s_nodes[c] - s, 0.0)
        x += ds * u
        y += ds * v
        z += ds * w
        s = s + ds
        if uniform:
            k = sample_poisson_positive(rng, float(lam[0]), m)
        else:
            k = np.empty(m, dtype=np.int64)
            lam_c = lam[c]
            for value in np.unique(lam_c):
                sel = lam_c == value
                k[sel] = sample_poisson_positive(rng, float(value), int(sel.sum()))
        nu, nv, nw = _scatter(rng, u, v, w, medium.g ** k)
        u = np.where(hit, nu, u)          # the others did not scatter: they keep theirs
        v = np.where(hit, nv, v)
        w = np.where(hit, nw, w)
        step += 1
        if step % 8 == 0:
            u, v, w = _renormalise(u, v, w)
        new = np.flatnonzero(live & (j >= n_nodes))
        if new.size:
            rest = s_total - s[new]
            out[ident[new], 0] = x[new] + rest * u[new]
            out[ident[new], 1] = y[new] + rest * v[new]
            out[ident[new], 2] = z[new] + rest * w[new]
        waiting = j < n_nodes
        if not waiting.any():
            break
        if np.count_nonzero(waiting) < 0.75 * m:
            x, y, z, u, v, w, s, j, ident = _compact(waiting, x, y, z, u, v, w, s, j, ident)
    return out


# ----------------------------------------------------------------------------- tallies

@dataclass(frozen=True)
class Region:
    """A tally region made of voxels, as MCX sees space: a grid of cubes of side `voxel`
    (mm) with one cube centred on the source (the origin, direction +x). The region holds
    the voxels whose centres c lie within `radius` of the receiver in the half-plane of the
    symmetry axis, (c_x − x_R)² + (ρ_c − ρ_R)² ≤ radius² (ρ: the distance from the x axis):
    a ball of voxels for a receiver on the axis, a ring of voxels about it otherwise, which
    collects every voxel that sees the same density. radius 0 with a receiver at a voxel
    centre on the axis is that one voxel. n over the region is the mean of n over it."""
    position: tuple
    radius: float = 0.0
    voxel: float = 1.0

    def __post_init__(self):
        p = tuple(float(c) for c in self.position)
        if len(p) != 3:
            raise UserError("receivers: a position is [x, y, z] in mm")
        object.__setattr__(self, "position", p)
        if not self.voxel > 0 or self.radius < 0:
            raise UserError("receivers: voxel must be > 0 and radius >= 0 (mm)")

    @property
    def axial(self) -> tuple[float, float]:
        x, y, z = self.position
        return x, math.hypot(y, z)

    def _member(self, ix, iy, iz):
        h = self.voxel
        xr, rr = self.axial
        rho = h * np.sqrt(iy * iy + iz * iz)
        return (h * ix - xr) ** 2 + (rho - rr) ** 2 <= self.radius ** 2 + 1e-9 * h * h

    def offsets(self) -> np.ndarray:
        """Integer indices (K, 3) of the region's voxels, relative to the source's voxel."""
        h = self.voxel
        xr, rr = self.axial
        lo, hi = math.floor((xr - self.radius) / h) - 1, math.ceil((xr + self.radius) / h) + 1
        q = math.ceil((rr + self.radius) / h) + 1
        ix, iy, iz = np.meshgrid(np.arange(lo, hi + 1), np.arange(-q, q + 1),
                                 np.arange(-q, q + 1), indexing="ij")
        keep = self._member(ix, iy, iz)
        return np.stack([ix[keep], iy[keep], iz[keep]], axis=1)

    @property
    def volume(self) -> float:
        k = len(self.offsets())
        if k == 0:
            raise UserError(f"receivers: the region at {list(self.position)} with radius "
                            f"{self.radius} holds no voxel centre; make the radius larger")
        return k * self.voxel ** 3

    def contains(self, points: np.ndarray) -> np.ndarray:
        i = np.rint(np.asarray(points, float) / self.voxel)
        return self._member(i[..., 0], i[..., 1], i[..., 2])


def _regions(receivers, photons) -> list[Region]:
    regions = [r if isinstance(r, Region) else Region(tuple(r)) for r in receivers]
    if not regions:
        raise UserError("receivers: none given")
    if photons < 1:
        raise UserError("photons: must be >= 1")
    return regions


def _finish(sums, squares, photons, volumes):
    mean = sums / photons
    var = np.maximum(squares / photons - mean * mean, 0.0)
    vol = np.asarray(volumes)[:, None]
    return mean / vol, np.sqrt(var / max(photons - 1, 1)) / vol


def continuous_density(medium: Medium, receivers, path_lengths, *, photons: int,
                       seed: int = 0, gate_width: float = 0.0,
                       chunk: int = DEFAULT_CHUNK) -> Density:
    """n over each receiver region at the path lengths, for the RTE. gate_width > 0 reads
    each photon at a path length drawn uniformly in [S − w/2, S + w/2] (what a time gate
    of MCX averages over), independently for every S (the gates may overlap)."""
    import time
    regions = _regions(receivers, photons)
    path_lengths = np.atleast_1d(np.asarray(path_lengths, float))
    sums = np.zeros((len(regions), path_lengths.size))
    squares = np.zeros_like(sums)
    start = time.perf_counter()
    done = c = 0
    while done < photons:
        n = min(chunk, photons - done)
        rng = _generator(seed, 0, c)
        t = np.tile(path_lengths, (n, 1))
        if gate_width > 0:
            t = t + gate_width * (rng.random(t.shape) - 0.5)
        # the walk reads a trajectory at increasing path lengths: sort each row, and put
        # the end points back in the order of path_lengths (gates may overlap)
        order = np.argsort(t, axis=1, kind="stable")
        ends_sorted = continuous_end_points(rng, medium, np.take_along_axis(t, order, axis=1))
        ends = np.empty_like(ends_sorted)
        np.put_along_axis(ends, order[:, :, None], ends_sorted, axis=1)
        wgt = np.exp(-medium.sigma_a * t)
        for r, region in enumerate(regions):
            score = np.where(region.contains(ends), wgt, 0.0)
            sums[r] += score.sum(axis=0)
            squares[r] += (score * score).sum(axis=0)
        done += n
        c += 1
    value, err = _finish(sums, squares, photons, [r.volume for r in regions])
    return Density(regions, path_lengths, value, err, photons, "continuous",
                   time.perf_counter() - start, {"gate_width": gate_width})


def discrete_density(medium: Medium, receivers, path_lengths, segments: int, *,
                     photons: int, placement: str = "joints", seed: int = 0,
                     chunk: int = DEFAULT_CHUNK) -> Density:
    """n over each receiver region for the discrete walk with M = segments, at each path
    length S (an independent run per S: Δs = S/M changes with S)."""
    import time
    regions = _regions(receivers, photons)
    path_lengths = np.atleast_1d(np.asarray(path_lengths, float))
    placement_nodes(path_lengths[0], segments, medium.sigma_b, placement)     # validates
    sums = np.zeros((len(regions), path_lengths.size))
    squares = np.zeros_like(sums)
    start = time.perf_counter()
    for i, s_total in enumerate(path_lengths):
        wgt = math.exp(-medium.sigma_a * s_total)
        done = c = 0
        while done < photons:
            n = min(chunk, photons - done)
            rng = _generator(seed, 1 + i, c)
            ends = discrete_end_points(rng, medium, n, s_total, segments, placement)
            for r, region in enumerate(regions):
                hits = np.count_nonzero(region.contains(ends))
                sums[r, i] += wgt * hits
                squares[r, i] += wgt * wgt * hits
            done += n
            c += 1
    value, err = _finish(sums, squares, photons, [r.volume for r in regions])
    return Density(regions, path_lengths, value, err, photons, f"{placement} M={segments}",
                   time.perf_counter() - start, {"segments": segments, "placement": placement})


def richardson(values: Sequence[float], errors: Sequence[float], segments: Sequence[int],
               order: int = 1):
    """Extrapolation to M → ∞ of values at M (errors independent), fitting
    v(M) = v∞ + Σ_{p=order}^{order+len−2} c_p M^{−p} exactly through the points;
    returns (v∞, its standard error) by the linear weights of the fit."""
    m = np.asarray(segments, float)
    v = np.asarray(values, float)
    e = np.asarray(errors, float)
    powers = [0] + list(range(order, order + len(m) - 1))
    a = np.stack([m ** (-p) for p in powers], axis=1)
    weights = np.linalg.solve(a.T, np.eye(len(m))[:, 0])    # v∞ = weights · v
    return float(weights @ v), float(np.sqrt(np.sum((weights * e) ** 2)))
