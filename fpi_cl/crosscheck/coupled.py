"""The discrete walks and the continuous walk driven by the same photons.

One Poisson process of scatterings (rate σ_b on [0, S_max]) with its HG turns (μ_e, φ_e)
is drawn per photon. The continuous (RTE) photon turns at the event times τ_e. The discrete
walk of a placement lumps the events of one interval to each node (node_of_events): the
events of an interval are a Poisson count of mean σ_b × (its length), independent between
intervals, and k HG(g) turns at one point are one HG(g^k) turn, so the lumped photon is, in
law, exactly the discrete walk of analog.discrete_end_points; the directions it takes are
the continuous photon's, only the arclengths at which it takes them move (by less than a
cell). So both end points come from one trajectory, and the difference of their tallies
has a smaller variance than either (a paired estimate).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from fpi_cl.crosscheck.analog import (DEFAULT_CHUNK, Medium, PLACEMENTS, _generator, _regions,
                                      sample_hg, turn_soa, _renormalise)
from fpi_cl.errors import UserError


U0 = np.array([1.0, 0.0, 0.0])


def _directions(u0, mu, phi):
    """Directions as 3 arrays (n, E + 1): d_0 = u0, d_e = d_{e−1} turned by (μ_e, φ_e)."""
    n, n_events = mu.shape
    out = np.empty((3, n, n_events + 1))
    u, v, w = np.full(n, u0[0]), np.full(n, u0[1]), np.full(n, u0[2])
    out[:, :, 0] = np.asarray(u0)[:, None]
    for e in range(n_events):
        u, v, w = turn_soa(u, v, w, mu[:, e], phi[:, e])
        if e % 8 == 7:
            u, v, w = _renormalise(u, v, w)
        out[0, :, e + 1], out[1, :, e + 1], out[2, :, e + 1] = u, v, w
    return out


def node_of_events(tau, path_length, segments, placement):
    """Arclength of the node each event time is lumped to (S where a turn cannot move the
    end point). Any map that sends the events of disjoint intervals of the right lengths
    to the nodes gives the discrete walk's law; this one moves every event by less than a
    cell, so the paired end points stay close:
    joints         [(j − 1)Δs, jΔs) → jΔs for j = 1…M−1 (mean σ_b Δs each), the last
                   segment's events → S;
    joints-scaled  [(j − 1)h, jh) → jΔs, h = S/(M − 1);
    midpoint       [(j − 1)h, jh) → (j − ½)h;
    trapezoid      [0, Δs/2) → 0, [(j − ½)Δs, (j + ½)Δs) → jΔs, the rest → S."""
    s_total, m = float(path_length), int(segments)
    ds = s_total / m
    with np.errstate(invalid="ignore"):
        if placement == "joints":
            j = np.floor(tau / ds) + 1.0
            node = np.where(j <= m - 1, j * ds, s_total)
        elif placement == "trapezoid":
            j = np.floor(tau / ds + 0.5)
            node = np.where(j <= m - 1, j * ds, s_total)
        elif placement == "joints-scaled":
            h = s_total / (m - 1)
            node = (np.floor(tau / h) + 1.0) * ds
        elif placement == "midpoint":
            h = s_total / (m - 1)
            node = (np.floor(tau / h) + 0.5) * h
        else:
            raise UserError(f"placement: {placement!r} is not one of {', '.join(PLACEMENTS)}")
    node = np.where(tau < s_total, node, s_total)
    return np.minimum(node, s_total)


def _end(times, directions, s_total):
    """End point of a photon that takes directions[k][:, e] from times[e−1] to times[e]."""
    n = times.shape[0]
    t = np.empty((n, times.shape[1] + 2))
    t[:, 0] = 0.0
    np.minimum(times, s_total, out=t[:, 1:-1])
    t[:, -1] = s_total
    lengths = t[:, 1:] - t[:, :-1]
    return np.stack([(lengths * d).sum(axis=1) for d in directions], axis=1)


def draw_events(rng, medium: Medium, n: int, s_max: float):
    """The scattering events of n photons on [0, s_max]: sorted times (n, E), padded with
    inf, their HG cosines and azimuths, and the directions they give (3, n, E + 1)."""
    counts = rng.poisson(medium.sigma_b * s_max, n)
    n_events = max(int(counts.max()), 1)
    tau = rng.random((n, n_events)) * s_max
    # iid times, the first `count` kept: sorted, they are the events of the process
    tau[np.arange(n_events)[None, :] >= counts[:, None]] = np.inf
    tau = np.sort(tau, axis=1)
    mu = sample_hg(rng, medium.g, n * n_events).reshape(n, n_events)
    phi = 2.0 * np.pi * rng.random((n, n_events))
    return tau, mu, phi, _directions(U0, mu, phi)


def end_points(events, s_total: float, walks):
    """End points (n, 3) at path length s_total: the continuous photon's, then those of the
    discrete walks [(M, placement), ...] driven by the same events."""
    tau, _, _, dirs = events
    ends = [_end(tau, dirs, s_total)]
    for m, placement in walks:
        ends.append(_end(node_of_events(tau, s_total, m, placement), dirs, s_total))
    return ends


def biweight(points, region) -> np.ndarray:
    """(1 − d²/R²)² for d < R, d the distance from the receiver in the (x, ρ) half-plane
    (R = region.radius): a smooth tally. A discrete end point that moves by δ then changes
    its score by O(δ), where a voxel tally flips 0 ↔ 1, so the paired differences of
    discrete and continuous walks are far less noisy; n averaged with this weight is as
    good a functional of n for measuring the discretisation error."""
    xr, rr = region.axial
    p = np.asarray(points, float)
    rho = np.hypot(p[..., 1], p[..., 2])
    q = ((p[..., 0] - xr) ** 2 + (rho - rr) ** 2) / region.radius ** 2
    return np.where(q < 1.0, (1.0 - q) ** 2, 0.0)


def biweight_volume(region) -> float:
    """∫ biweight dV: 4πR³·8/105 on the axis, 2πρ_R · πR²/3 (Pappus) for a ring with
    ρ_R ≥ R."""
    xr, rr = region.axial
    r = region.radius
    if rr == 0.0:
        return 4.0 * math.pi * r ** 3 * 8.0 / 105.0
    if rr < r:
        raise UserError("receivers: a biweight ring needs its distance from the axis >= radius")
    return 2.0 * math.pi * rr * math.pi * r * r / 3.0


@dataclass
class Coupled:
    """Per region r, path length i and walk c (0: continuous, then `walks` in order):
    value[r, i, c] = n (1/mm³) with stderr; diff[r, i, c] = n_c − n_continuous with the
    standard error of the paired difference."""
    regions: list
    path_lengths: np.ndarray
    walks: list                     # [(segments, placement)]
    value: np.ndarray
    stderr: np.ndarray
    diff: np.ndarray
    diff_stderr: np.ndarray
    photons: int
    seconds: float


def coupled_density(medium: Medium, receivers, path_lengths, walks, *, photons: int,
                    seed: int = 0, chunk: int = DEFAULT_CHUNK // 16,
                    kernel: str = "voxels") -> Coupled:
    """n over the receiver regions for the continuous walk and the discrete walks
    `walks` = [(M, placement), ...] at every path length, from the same photons.
    kernel "voxels": the region's voxels (as MCX sees it); "biweight": n weighted by
    biweight() about the receiver, of the region's radius."""
    if kernel not in ("voxels", "biweight"):
        raise UserError(f"kernel: {kernel!r} is not voxels or biweight")
    if medium.epsilon != 0:
        raise UserError("coupled walks need epsilon 0 (an unscattered joint keeps its direction)")
    regions = _regions(receivers, photons)
    path_lengths = np.sort(np.atleast_1d(np.asarray(path_lengths, float)))
    s_max = float(path_lengths[-1])
    n_walks = 1 + len(walks)
    shape = (len(regions), path_lengths.size, n_walks)
    sums, squares = np.zeros(shape), np.zeros(shape)
    dsum, dsq = np.zeros(shape), np.zeros(shape)
    start = time.perf_counter()
    done = c = 0
    while done < photons:
        n = min(chunk, photons - done)
        rng = _generator(seed, 100, c)
        events = draw_events(rng, medium, n, s_max)
        for i, s_total in enumerate(path_lengths):
            ends = end_points(events, s_total, walks)
            for r, region in enumerate(regions):
                if kernel == "voxels":
                    hits = np.stack([region.contains(e) for e in ends], axis=1).astype(np.float64)
                else:
                    hits = np.stack([biweight(e, region) for e in ends], axis=1)
                sums[r, i] += hits.sum(axis=0)
                squares[r, i] += (hits * hits).sum(axis=0)
                dh = hits - hits[:, :1]
                dsum[r, i] += dh.sum(axis=0)
                dsq[r, i] += (dh * dh).sum(axis=0)
        done += n
        c += 1
    weight = np.exp(-medium.sigma_a * path_lengths)[None, :, None]
    vol = np.array([r.volume if kernel == "voxels" else biweight_volume(r)
                    for r in regions])[:, None, None]

    def finish(s, q):
        mean = s / photons
        var = np.maximum(q / photons - mean * mean, 0.0)
        return mean * weight / vol, np.sqrt(var / max(photons - 1, 1)) * weight / vol

    value, err = finish(sums, squares)
    diff, derr = finish(dsum, dsq)
    return Coupled(regions, path_lengths, list(walks), value, err, diff, derr, photons,
                   time.perf_counter() - start)
