"""Mirror of kernels/paths.clh: the free-step generator, vectorised over paths."""
from __future__ import annotations

import numpy as np

from fpi_cl.model.plan import generator_plan
from fpi_cl.model.frame import axis_of, dot, frame_basis
from fpi_cl.reference.lens import lens_make, lens_sample
from fpi_cl.reference.philox import DrawStream

BRIDGE_DEFENSIVE_WEIGHT = 0.02
MIDPOINTS = ("bridge", "uniform", "dissertation")


def span_min(precision: str) -> float:
    return 1e-12 if precision == "double" else 1e-6


def _frame(r):
    d = np.sqrt(dot(r, r))
    axis = axis_of(r, d)
    e1, e2 = frame_basis(axis)
    return axis, e1, e2


def _dir(u, e1, e2):
    phi = 2.0 * np.pi * u
    return np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2


def circle_steps(r, d, slack, u, precision="float"):
    axis, e1, e2 = _frame(r)
    h = 0.5 * d
    rho = np.sqrt(np.maximum(0.5 * slack * (1.0 + h), 0.0))
    perp = rho[:, None] * _dir(u, e1, e2)
    along = h[:, None] * axis
    return np.log(2.0 * np.pi / np.maximum(d, span_min(precision))), along + perp, along - perp


def cap_steps(r, d, slack, u0, u1, u2, precision="float"):
    axis, e1, e2 = _frame(r)
    far = d >= 1.0
    one_c0 = np.where(far, slack * (1.0 + d) / (2.0 * np.maximum(d, 1.0)), 2.0)
    one_ct = u0 * one_c0
    ct = 1.0 - one_ct
    st = np.sqrt(np.maximum(one_ct * (2.0 - one_ct), 0.0))
    b1 = ct[:, None] * axis + st[:, None] * _dir(u1, e1, e2)
    dd = d * d + 1.0 - 2.0 * d * ct
    d2 = np.sqrt(np.maximum(dd, 0.0))
    room = np.where(far, slack * (1.0 + d) * (1.0 - u0), 4.0 - dd)
    slack2 = np.maximum(room, 0.0) / (2.0 + d2)
    with np.errstate(divide="ignore"):
        log_omega = np.log(2.0 * np.pi * one_c0)
    log_circle, b2, b3 = circle_steps(r - b1, d2, slack2, u2, precision)
    return log_omega + log_circle, b1, b2, b3


def tilted_step_variances(kappa):
    k2 = kappa * kappa
    small_par = 1.0 / 3.0 - k2 / 15.0 + 2.0 * k2 * k2 / 189.0
    small_perp = 1.0 / 3.0 - k2 / 45.0 + 2.0 * k2 * k2 / 945.0
    ks = np.maximum(kappa, 0.3)
    t = np.exp(-2.0 * ks)
    one_t = 1.0 - t
    inv_k = 1.0 / ks
    big_par = inv_k * inv_k - 4.0 * t / (one_t * one_t)
    big_perp = ((1.0 + t) / one_t - inv_k) * inv_k
    small = kappa < 0.3
    return np.where(small, small_par, big_par), np.where(small, small_perp, big_perp)


def split_children(r1, r2, t1, t2, g1, g2, rho2):
    q1 = g1 * (2.0 * r1 - g1) - rho2
    q2 = g2 * (2.0 * r2 - g2) - rho2
    d1 = np.sqrt(t1 * t1 + rho2)
    d2 = np.sqrt(t2 * t2 + rho2)
    return (q1 >= 0.0) & (q2 >= 0.0), d1, np.maximum(q1, 0.0) / (r1 + d1), d2, np.maximum(q2, 0.0) / (r2 + d2)


def split_point(r, d, slack, n1, n2, u0, u1, u2, u3, midpoint="bridge"):
    """Returns (log 1/g(y), (y, r - y), ok, (d1, slack1), (d2, slack2))."""
    axis, e1, e2 = _frame(r)
    r1, r2, n = float(n1), float(n2), float(n1 + n2)
    lens = lens_make(r1, r2, d, slack)
    volume = lens[2] + lens[3]
    mean_par = (r1 / n) * d
    room1, room2 = (r1 / n) * slack, (r2 / n) * slack
    with np.errstate(divide="ignore"):
        log_volume = np.log(volume)

    if midpoint == "dissertation":
        big_r = 0.5 * n
        cos_max = np.minimum(0.5 * d / big_r, 1.0)
        from_end = u0 <= 0.5
        cphi = cos_max + u1 * (1.0 - cos_max)
        sphi = np.sqrt(np.maximum(1.0 - cphi * cphi, 0.0))
        m = np.minimum(0.5 * d / np.maximum(cphi, 1e-30) / big_r, 1.0)
        rr = big_r * np.cbrt(m + (1.0 - m) * u3)
        phi = 2.0 * np.pi * u2
        a = np.where(from_end, d - rr * cphi, rr * cphi) - mean_par
        b1, b2 = rr * sphi * np.cos(phi), rr * sphi * np.sin(phi)
        g1, g2 = room1 - a, room2 + a
        lens_point = np.zeros(d.shape, dtype=bool)
        log_factor = log_volume
    else:
        w = 1.0 if midpoint == "uniform" or (n1 <= 2 and n2 <= 2) else BRIDGE_DEFENSIVE_WEIGHT
        lens_point = u0 <= w
        in_a, s, b1_l, b2_l = lens_sample(lens, r1, r2, u1, u2, u3)
        a_l = np.where(in_a, room1 - s, s - room2)
        g1_l = np.where(in_a, s, slack - s)
        g2_l = np.where(in_a, slack - s, s)
        if w >= 1.0:
            a, b1, b2, g1, g2 = a_l, b1_l, b2_l, g1_l, g2_l
            log_factor = log_volume
            if midpoint == "bridge" and n1 == 2 and n2 == 2:
                w_lens = np.minimum(0.2 + 0.4 * d, 1.0)
                radial = u0 > w_lens
                u0r = (u0 - w_lens) / np.maximum(1.0 - w_lens, 1e-30)
                from_end = u0r > 0.5
                rr = 2.0 * u1
                ct = 1.0 - 2.0 * u2
                st = np.sqrt(np.maximum(1.0 - ct * ct, 0.0))
                phi = 2.0 * np.pi * u3
                a_r = np.where(from_end, d, 0.0) + rr * ct - mean_par
                a = np.where(radial, a_r, a)
                b1 = np.where(radial, rr * st * np.cos(phi), b1)
                b2 = np.where(radial, rr * st * np.sin(phi), b2)
                g1 = np.where(radial, room1 - a_r, g1)
                g2 = np.where(radial, room2 + a_r, g2)
                rho2 = b1 * b1 + b2 * b2
                len1 = (2.0 - g1) ** 2 + rho2
                len2 = (2.0 - g2) ** 2 + rho2
                near = 0.5 * (1.0 - w_lens) / (8.0 * np.pi)
                density = (w_lens / volume + near * (np.where(len1 <= 4.0, 1.0 / len1, 0.0)
                                                     + np.where(len2 <= 4.0, 1.0 / len2, 0.0)))
                lens_point = lens_point & ~radial
                log_factor = -np.log(density)
        else:
            rho = np.minimum(d / n, 1.0 - 1e-6)
            kappa = rho * (3.0 - rho * rho) / (1.0 - rho * rho)
            var_par, var_perp = tilted_step_variances(kappa)
            bridge = r1 * r2 / (n - 1.0)
            cov_par, cov_perp = bridge * var_par, bridge * var_perp
            u0g = np.maximum((u0 - w) / (1.0 - w), 1e-30)
            rad12 = np.sqrt(-2.0 * np.log(u1))
            z3 = np.sqrt(-2.0 * np.log(u3)) * np.cos(2.0 * np.pi * u0g)
            a_g = np.sqrt(cov_par) * rad12 * np.cos(2.0 * np.pi * u2)
            sd_perp = np.sqrt(cov_perp)
            a = np.where(lens_point, a_l, a_g)
            b1 = np.where(lens_point, b1_l, sd_perp * rad12 * np.sin(2.0 * np.pi * u2))
            b2 = np.where(lens_point, b2_l, sd_perp * z3)
            g1 = np.where(lens_point, g1_l, room1 - a_g)
            g2 = np.where(lens_point, g2_l, room2 + a_g)
            quad = a * a / cov_par + (b1 * b1 + b2 * b2) / cov_perp
            normal = (2.0 * np.pi) ** -1.5 / (np.sqrt(cov_par) * cov_perp) * np.exp(-0.5 * quad)
            log_factor = -np.log((1.0 - w) * normal + w / volume)
    t1, t2 = mean_par + a, (r2 / n) * d - a
    y = t1[:, None] * axis + b1[:, None] * e1 + b2[:, None] * e2
    rest = t2[:, None] * axis - b1[:, None] * e1 - b2[:, None] * e2
    inside, d1, s1, d2, s2 = split_children(r1, r2, t1, t2, g1, g2, b1 * b1 + b2 * b2)
    ok = (lens_point | inside) & (volume > 0.0)
    return log_factor, (y, rest), ok, (d1, s1), (d2, s2)


def generate_paths(paths, q, n_free: int, seed: int, stream: int = 0,
                   precision: str = "float", midpoint: str = "bridge"):
    """Paths for the given indices, in the kernel's depth-first order:
    (points (P, N+1, 3) = partial sums of the steps, steps (P, N, 3), log F (P,), valid (P,))."""
    paths = np.asarray(paths, dtype=np.uint64)
    count = paths.shape[0]
    q = np.asarray(q, dtype=np.float64)
    ds = DrawStream(paths, seed, stream, precision)
    beta = np.zeros((count, n_free, 3))
    q_len = float(np.linalg.norm(q))
    slots = {0: (np.broadcast_to(q, (count, 3)), np.full(count, q_len), np.full(count, n_free - q_len))}
    log_factor = np.zeros(count)
    valid = np.ones(count, dtype=bool)
    with np.errstate(invalid="ignore", divide="ignore"):
        for lo, hi, slot in generator_plan(n_free):
            n = hi - lo
            r, d, slack = slots[slot]
            if n == 2:
                lf, beta[:, lo], beta[:, lo + 1] = circle_steps(r, d, slack, ds.next(), precision)
            elif n == 3:
                u0, u1, u2 = ds.next(), ds.next(), ds.next()
                lf, beta[:, lo], beta[:, lo + 1], beta[:, lo + 2] = cap_steps(r, d, slack, u0, u1, u2, precision)
            else:
                u0, u1, u2, u3 = ds.next(), ds.next(), ds.next(), ds.next()
                n1 = n // 2
                lf, (first_vec, second_vec), ok, first, second = split_point(
                    r, d, slack, n1, n - n1, u0, u1, u2, u3, midpoint)
                slots[slot], slots[slot + 1] = (second_vec, *second), (first_vec, *first)
                valid &= ok
            log_factor = log_factor + lf
    points = np.concatenate([np.zeros((count, 1, 3)), np.cumsum(beta, axis=1)], axis=1)
    return points, beta, log_factor, valid
