"""Mirror of kernels/paths.clh: the free-step generator, vectorised over paths."""
from __future__ import annotations

import numpy as np

from ..plan import generator_plan
from .frame import axis_of, dot, frame_basis
from .lens import lens_make, lens_sample
from .philox import DrawStream

BRIDGE_DEFENSIVE_WEIGHT = 0.02
MIDPOINTS = ("bridge", "uniform", "dissertation")


def span_min(precision: str) -> float:
    return 1e-12 if precision == "double" else 1e-6


def log_add(a, b):
    m = np.maximum(a, b)
    with np.errstate(invalid="ignore"):
        return m + np.log1p(np.exp(np.minimum(a, b) - m))


def _frame(r):
    d = np.sqrt(dot(r, r))
    axis = axis_of(r, d)
    e1, e2 = frame_basis(axis)
    return d, axis, e1, e2


def circle_steps(r, u, precision="float"):
    d, axis, e1, e2 = _frame(r)
    h = 0.5 * d
    rho = np.sqrt(np.maximum(1.0 - h * h, 0.0))
    phi = 2.0 * np.pi * u
    perp = rho[:, None] * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
    b1 = h[:, None] * axis + perp
    b2 = h[:, None] * axis - perp
    return np.log(2.0 * np.pi / np.maximum(d, span_min(precision))), b1, b2


def cap_steps(r, u0, u1, u2, precision="float"):
    d, axis, e1, e2 = _frame(r)
    c0 = np.where(d >= 1.0, (d * d - 3.0) / (2.0 * np.maximum(d, 1.0)), -1.0)
    ct = 1.0 - u0 * (1.0 - c0)
    st = np.sqrt(np.maximum(1.0 - ct * ct, 0.0))
    phi = 2.0 * np.pi * u1
    b1 = ct[:, None] * axis + st[:, None] * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
    with np.errstate(divide="ignore", invalid="ignore"):
        log_omega = np.log(2.0 * np.pi * (1.0 - c0))
    log_circle, b2, b3 = circle_steps(r - b1, u2, precision)
    return log_omega + log_circle, b1, b2, b3


def tilted_step_variances(kappa):
    k2 = kappa * kappa
    small_par = 1.0 / 3.0 - k2 / 15.0 + 2.0 * k2 * k2 / 189.0
    small_perp = 1.0 / 3.0 - k2 / 45.0 + 2.0 * k2 * k2 / 945.0
    ks = np.maximum(kappa, 0.3)
    with np.errstate(over="ignore"):
        sh = np.sinh(ks)
        big_par = 1.0 / (ks * ks) - 1.0 / (sh * sh)
    big_perp = (1.0 / np.tanh(ks) - 1.0 / ks) / ks
    small = kappa < 0.3
    return np.where(small, small_par, big_par), np.where(small, small_perp, big_perp)


def split_point(r, n1, n2, u0, u1, u2, u3, midpoint="bridge"):
    """Returns (log 1/g(y), y, inside)."""
    d, axis, e1, e2 = _frame(r)
    r1, r2, n = float(n1), float(n2), float(n1 + n2)
    lens = lens_make(r1, r2, d)
    volume = lens[2] + lens[3]
    with np.errstate(divide="ignore"):
        log_volume = np.log(volume)

    if midpoint == "dissertation":
        big_r = 0.5 * n
        half = 0.5 * d
        cmax = np.sqrt(np.maximum(big_r * big_r - half * half, 0.0)) / big_r
        cos_max = np.sqrt(np.maximum(1.0 - cmax * cmax, 0.0))
        from_end = u0 <= 0.5
        cphi = cos_max + u1 * (1.0 - cos_max)
        sphi = np.sqrt(np.maximum(1.0 - cphi * cphi, 0.0))
        m = np.minimum(half / np.maximum(cphi, 1e-30) / big_r, 1.0)
        rr = big_r * np.cbrt(m + (1.0 - m) * u3)
        phi = 2.0 * np.pi * u2
        dir_axis = np.where(from_end[:, None], -axis, axis)
        direction = (cphi[:, None] * dir_axis
                     + sphi[:, None] * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2))
        y = np.where(from_end[:, None], r, 0.0) + rr[:, None] * direction
        inside = (dot(y, y) <= r1 * r1) & (dot(r - y, r - y) <= r2 * r2)
        return log_volume, y, inside

    if midpoint == "uniform" or (n1 <= 2 and n2 <= 2):
        w = 1.0
    else:
        w = BRIDGE_DEFENSIVE_WEIGHT
    use_lens = u0 <= w
    y_lens = lens_sample(lens, r1, r2, d, axis, e1, e2, u1, u2, u3)

    rho = np.minimum(d / n, 1.0 - 1e-6)
    kappa = rho * (3.0 - rho * rho) / (1.0 - rho * rho)
    var_par, var_perp = tilted_step_variances(kappa)
    bridge = r1 * r2 / n
    sd_par, sd_perp = np.sqrt(bridge * var_par), np.sqrt(bridge * var_perp)
    mean = (r1 / n) * r
    u0g = np.maximum((u0 - w) / (1.0 - w), 1e-30) if w < 1.0 else np.ones_like(u0)
    rad12 = np.sqrt(-2.0 * np.log(u1))
    z1 = rad12 * np.cos(2.0 * np.pi * u2)
    z2 = rad12 * np.sin(2.0 * np.pi * u2)
    z3 = np.sqrt(-2.0 * np.log(u3)) * np.cos(2.0 * np.pi * u0g)
    y_gauss = mean + (sd_par * z1)[:, None] * axis + (sd_perp * z2)[:, None] * e1 + (sd_perp * z3)[:, None] * e2

    y = np.where(use_lens[:, None], y_lens, y_gauss)
    dev = y - mean
    dpar = dot(dev, axis)
    dperp2 = np.maximum(dot(dev, dev) - dpar * dpar, 0.0)
    log_normal = (-1.5 * np.log(2.0 * np.pi) - np.log(sd_par) - 2.0 * np.log(sd_perp)
                  - 0.5 * (dpar * dpar / (sd_par * sd_par) + dperp2 / (sd_perp * sd_perp)))
    with np.errstate(divide="ignore"):
        log_g = log_add(np.log(1.0 - w) + log_normal, np.log(w) - log_volume)
    inside = (dot(y, y) <= r1 * r1) & (dot(r - y, r - y) <= r2 * r2)
    ok = (use_lens | inside) & (volume > 0.0)
    return -log_g, y, ok


def generate_paths(paths, q, n_free: int, seed: int, stream: int = 0,
                   precision: str = "float", midpoint: str = "bridge"):
    """Paths for the given indices: (points (P, N+1, 3), steps (P, N, 3), log F (P,), valid (P,))."""
    paths = np.asarray(paths, dtype=np.uint64)
    count = paths.shape[0]
    ds = DrawStream(paths, seed, stream, precision)
    y = np.zeros((count, n_free + 1, 3))
    beta = np.zeros((count, n_free, 3))
    y[:, n_free] = np.asarray(q, dtype=np.float64)
    log_factor = np.zeros(count)
    valid = np.ones(count, dtype=bool)
    with np.errstate(invalid="ignore", divide="ignore"):
        for lo, hi in generator_plan(n_free):
            n = hi - lo
            r = y[:, hi] - y[:, lo]
            if n == 2:
                lf, beta[:, lo], beta[:, lo + 1] = circle_steps(r, ds.next(), precision)
                y[:, lo + 1] = y[:, lo] + beta[:, lo]
            elif n == 3:
                u0, u1, u2 = ds.next(), ds.next(), ds.next()
                lf, beta[:, lo], beta[:, lo + 1], beta[:, lo + 2] = cap_steps(r, u0, u1, u2, precision)
                y[:, lo + 1] = y[:, lo] + beta[:, lo]
                y[:, lo + 2] = y[:, lo + 1] + beta[:, lo + 1]
            else:
                u0, u1, u2, u3 = ds.next(), ds.next(), ds.next(), ds.next()
                n1 = n // 2
                lf, rel, ok = split_point(r, n1, n - n1, u0, u1, u2, u3, midpoint)
                valid &= ok
                y[:, lo + n1] = y[:, lo] + rel
            log_factor = log_factor + lf
    return y, beta, log_factor, valid
