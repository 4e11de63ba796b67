"""The densities the path generator's proposals claim (docs/method.md §2), written as
functions of a point so that tests/chi2.py can integrate them over cells, and the
charts that map draws to boxes. Shared by the numpy-mirror and the device chi-square
tests; every formula here is checked against the factor the code returns for its own
draws (exp(-log factor) = g at the draw), so these are the code's claims, not new ones.

Frames are built here independently of frame.clh: a density that is uniform about an
axis is uniform in any frame around it, so a wrong frame in the code shows up as a
non-uniform angle.
"""
from __future__ import annotations

import math

import numpy as np

from fpi_cl.reference.paths import BRIDGE_DEFENSIVE_WEIGHT, tilted_step_variances

TWO_PI = 2.0 * math.pi


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def frame_about(axis):
    """(e1, e2) perpendicular to each unit axis (n, 3), by Gram–Schmidt on a fixed
    helper vector."""
    axis = np.asarray(axis, dtype=np.float64)
    helper = np.where((np.abs(axis[..., :1]) < 0.9), [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    helper = np.broadcast_to(helper, axis.shape)
    e1 = unit(helper - np.sum(helper * axis, axis=-1, keepdims=True) * axis)
    return e1, np.cross(axis, e1)


def angle_about(v, axis):
    """The azimuth in [0, 2π) of vectors v (n, 3) about unit axes (n, 3) or (3,)."""
    e1, e2 = frame_about(np.broadcast_to(axis, np.shape(v)))
    return np.mod(np.arctan2(np.sum(v * e2, axis=-1), np.sum(v * e1, axis=-1)), TWO_PI)


def uniform_edges(lo, hi, cells):
    return np.linspace(lo, hi, cells + 1)


ANGLE_EDGES = uniform_edges(0.0, TWO_PI, 6)


# --- the lens B(0, r1) ∩ B(d axis, r2) and its chart (t, u = ρ²/ρ_max(t)², φ) ------------

class LensChart:
    """Points of the lens in coordinates t (along the axis), u = ρ²/ρ_max(t)² in [0, 1]
    and φ; dV = (ρ_max(t)²/2) dt du dφ. The box is [t_lo, t_hi] × [0, 1] × [0, 2π)."""

    def __init__(self, r1: float, r2: float, d: float):
        self.r1, self.r2, self.d = float(r1), float(r2), float(d)
        self.t_lo = max(-self.r1, self.d - self.r2)
        self.t_hi = min(self.r1, self.d + self.r2)
        # where the spheres meet: ρ_max follows ball 2 below, ball 1 above (a kink)
        self.t_meet = (self.d ** 2 + self.r1 ** 2 - self.r2 ** 2) / (2.0 * self.d)
        # |L| = π ∫ ρ_max² dt, exact: ρ_max² is quadratic on each side of the kink
        x, w = np.polynomial.legendre.leggauss(4)
        volume = 0.0
        for lo, hi in self._pieces():
            t = 0.5 * (lo + hi) + 0.5 * (hi - lo) * x
            volume += math.pi * 0.5 * (hi - lo) * float(np.sum(w * self.rho2_max(t)))
        self.volume = volume

    def _pieces(self):
        cuts = [self.t_lo] + ([self.t_meet] if self.t_lo < self.t_meet < self.t_hi else []) + [self.t_hi]
        return list(zip(cuts[:-1], cuts[1:]))

    def rho2_max(self, t):
        t = np.asarray(t, dtype=np.float64)
        return np.maximum(np.minimum(self.r1 ** 2 - t * t, self.r2 ** 2 - (t - self.d) ** 2), 0.0)

    def coordinates(self, t, rho2, phi):
        """Chart coordinates (n, 3); points off the lens get u > 1 (outside the box)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.where(self.rho2_max(t) > 0.0, rho2 / self.rho2_max(t), np.inf)
        return np.stack([t, u, phi], axis=1)

    def of_points(self, y, axis):
        """Chart coordinates of points y (n, 3) relative to the span's start, span along
        the unit vector `axis`."""
        axis = np.broadcast_to(np.asarray(axis, dtype=np.float64), y.shape)
        e1, e2 = frame_about(axis)
        t = np.sum(y * axis, axis=1)
        p1, p2 = np.sum(y * e1, axis=1), np.sum(y * e2, axis=1)
        return self.coordinates(t, p1 * p1 + p2 * p2, np.mod(np.arctan2(p2, p1), TWO_PI))

    def contains(self, x):
        """Which chart coordinates (n, 3) lie on the lens."""
        return np.all(np.isfinite(x), axis=1) & (x[:, 1] <= 1.0)

    def pdf(self, density):
        """The chart density of a point density density(t, ρ²) symmetric about the axis."""
        def chart_pdf(x):
            t, u = x[:, 0], x[:, 1]
            r2 = self.rho2_max(t)
            return density(t, u * r2) * 0.5 * r2
        return chart_pdf

    def edges(self, t_inner=(), u_edges=None, t_cells: int = 8, phi_cells: int = 6):
        """Cells: t uniform on each side of the kink plus the `t_inner` cuts, u by
        `u_edges` (default 8 uniform cells), φ uniform."""
        cuts = [np.linspace(lo, hi, t_cells + 1) for lo, hi in self._pieces()]
        inner = [c for c in np.asarray(t_inner, dtype=np.float64) if self.t_lo < c < self.t_hi]
        t_edges = np.unique(np.concatenate(cuts + [np.array(inner)]))
        u = uniform_edges(0.0, 1.0, 8) if u_edges is None else np.asarray(u_edges, dtype=np.float64)
        return [t_edges, u, uniform_edges(0.0, TWO_PI, phi_cells)]


class FoldedEndChart:
    """The lens of a short four-step span (r1 = r2 = 2, d < 2) seen from its start: the
    four-step density is symmetric under y -> r - y, so draws past the midplane are
    folded back (doubling the density), and the half lens {t <= d/2, |y - r| <= 2} is
    charted as (v = |y|/R(c), c = cos of the angle to the axis, φ), R(c) the distance
    to its boundary. dV = R(c)³ v² dv dc dφ makes the 1/|y|² term smooth, where the
    (t, u, φ) chart would put its singularity inside cells. R(c) follows ball 2 for
    c < d/4 and the midplane above, where both meet |y| = 2."""

    def __init__(self, d: float):
        assert 0.0 < d < 2.0
        self.d = float(d)
        self.c_meet = self.d / 4.0

    def reach(self, c):
        d = self.d
        c = np.asarray(c, dtype=np.float64)
        sphere = d * c + np.sqrt(np.maximum(d * d * c * c - d * d + 4.0, 0.0))
        with np.errstate(divide="ignore"):
            plane = np.where(c > 0.0, 0.5 * d / np.where(c > 0.0, c, 1.0), np.inf)
        return np.minimum(sphere, plane)

    def of_points(self, y, axis):
        axis = np.broadcast_to(np.asarray(axis, dtype=np.float64), y.shape)
        t = np.sum(y * axis, axis=1)
        far = t > 0.5 * self.d
        y = np.where(far[:, None], self.d * axis - y, y)      # fold onto the start's half
        t = np.where(far, self.d - t, t)
        length = np.linalg.norm(y, axis=1)
        c = np.clip(t / np.maximum(length, 1e-300), -1.0, 1.0)
        return np.stack([length / self.reach(c), c, angle_about(y, axis[0])], axis=1)

    def contains(self, x):
        """Which chart coordinates (n, 3) lie on the lens."""
        return np.all(np.isfinite(x), axis=1) & (x[:, 0] <= 1.0)

    def pdf(self, density):
        """Chart density of the folded point density density(t, ρ²)."""
        def chart_pdf(x):
            v, c = x[:, 0], x[:, 1]
            big_r = self.reach(c)
            length = v * big_r
            t, rho2 = length * c, length * length * (1.0 - c * c)
            return 2.0 * density(t, rho2) * big_r ** 3 * v * v
        return chart_pdf

    def edges(self, v_cells: int = 8, c_cells: int = 6, phi_cells: int = 6):
        c = np.unique(np.concatenate([np.linspace(-1.0, self.c_meet, c_cells + 1),
                                      np.linspace(self.c_meet, 1.0, c_cells + 1)]))
        return [uniform_edges(0.0, 1.0, v_cells), c, uniform_edges(0.0, TWO_PI, phi_cells)]


# --- the split-point proposals of paths.clh:split_point ------------------------------

def uniform_lens_density(chart: LensChart):
    """midpoint: uniform, and the lens part of every mixture: 1/|L| on the lens."""
    return lambda t, rho2: np.full(np.shape(t), 1.0 / chart.volume)


def four_step_bridge_density(chart: LensChart):
    """midpoint: bridge, n1 = n2 = 2: w/|L| + (1 - w)/2 · (1/(8π|y|²) + 1/(8π|r - y|²))
    within distance 2 of each end, w = min(0.2 + 0.4 d, 1)."""
    d = chart.d
    w_lens = min(0.2 + 0.4 * d, 1.0)
    near = 0.5 * (1.0 - w_lens) / (8.0 * math.pi)

    def density(t, rho2):
        len1, len2 = t * t + rho2, (d - t) ** 2 + rho2
        with np.errstate(divide="ignore"):
            ends = np.where(len1 <= 4.0, 1.0 / len1, 0.0) + np.where(len2 <= 4.0, 1.0 / len2, 0.0)
        return w_lens / chart.volume + near * ends
    return density


def bridge_covariance(n1: int, n2: int, d: float):
    """(mean along the axis, axial variance, transverse variance) of the Gaussian bridge."""
    n = n1 + n2
    rho = min(d / n, 1.0 - 1e-6)
    kappa = rho * (3.0 - rho * rho) / (1.0 - rho * rho)
    var_par, var_perp = (float(v) for v in tilted_step_variances(np.float64(kappa)))
    bridge = n1 * n2 / (n - 1.0)
    return n1 / n * d, bridge * var_par, bridge * var_perp


def gaussian_bridge_density(chart: LensChart, n1: int, n2: int, scale: float = 1.0):
    """midpoint: bridge, n1 or n2 > 2: (1 - w) N(mean, diag(cov_par, cov_perp, cov_perp))
    + w/|L|, w = BRIDGE_DEFENSIVE_WEIGHT. `scale` multiplies both variances (a wrong
    density for the sanity checks)."""
    mean, cov_par, cov_perp = bridge_covariance(n1, n2, chart.d)
    cov_par, cov_perp = scale * cov_par, scale * cov_perp
    w = BRIDGE_DEFENSIVE_WEIGHT
    norm = (2.0 * math.pi) ** -1.5 / (math.sqrt(cov_par) * cov_perp)

    def density(t, rho2):
        a = t - mean
        return (1.0 - w) * norm * np.exp(-0.5 * (a * a / cov_par + rho2 / cov_perp)) + w / chart.volume
    return density


def gaussian_bridge_edges(chart: LensChart, n1: int, n2: int):
    """Cells that resolve the Gaussian: t cuts every half standard deviation within 4 of
    the mean, u cuts on the transverse variance's scale at the mean."""
    mean, cov_par, cov_perp = bridge_covariance(n1, n2, chart.d)
    t_inner = mean + math.sqrt(cov_par) * np.arange(-4.0, 4.01, 0.5)
    scale = 2.0 * cov_perp / max(float(chart.rho2_max(mean)), 1e-300)
    u = scale * np.array([0.1, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 9.0])
    u_edges = np.unique(np.concatenate([[0.0], u[u < 0.95], np.linspace(0.0, 1.0, 5)[1:]]))
    return chart.edges(t_inner=t_inner, u_edges=u_edges, t_cells=4, phi_cells=4)


# --- the cap and the circle -----------------------------------------------------------

def cap_one_minus_c0(d, slack):
    """1 - cos of the cap's half-angle: σ(1 + d)/(2d) for d >= 1, the whole sphere below."""
    d = np.asarray(d, dtype=np.float64)
    return np.where(d >= 1.0, slack * (1.0 + d) / (2.0 * np.maximum(d, 1.0)), 2.0)
