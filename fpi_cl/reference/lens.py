"""Mirror of kernels/lens.clh: the lens B(0, r1) ∩ B(d axis, r2) and uniform points in it."""
from __future__ import annotations

import numpy as np


def cap_volume(radius, h):
    return np.pi / 3.0 * h * h * (3.0 * radius - h)


def lens_make(r1, r2, d, slack, tiny=1e-30):
    inv = 0.5 / np.maximum(d, tiny)
    ha = np.clip(slack * (r2 - r1 + d) * inv, 0.0, 2.0 * r1)
    hb = np.clip(slack * (r1 - r2 + d) * inv, 0.0, 2.0 * r2)
    if r1 == r2:    # concentric equal balls: the limit d -> 0, each cap half the ball
        concentric = d <= tiny
        ha = np.where(concentric, 0.5 * slack, ha)
        hb = np.where(concentric, 0.5 * slack, hb)
    return ha, hb, cap_volume(r1, ha), cap_volume(r2, hb)


def cap_depth(radius, h, u):
    r3 = radius ** 3
    c = np.clip(u * h * h * (3.0 * radius - h) / r3, 0.0, 4.0)
    x = (2.0 / 3.0) * np.arcsin(np.minimum(0.5 * np.sqrt(c), 1.0))
    sh, ch = np.sin(0.5 * x), np.cos(0.5 * x)
    s = 2.0 * radius * sh * (sh + np.sqrt(3.0) * ch)
    f = s * s * (3.0 * radius - s) - c * r3
    fp = 3.0 * s * (2.0 * radius - s)
    s = np.where(fp > 1e-30, s - f / np.where(fp > 1e-30, fp, 1.0), s)
    return np.clip(s, 0.0, h)


def lens_sample(lens, r1, r2, u_cap, u_rad, u_phi, tiny=1e-30):
    """(in_a, s, b1, b2): the cap, the depth below its apex, the offset across the axis."""
    ha, hb, va, vb = lens
    pa = va / np.maximum(va + vb, tiny)
    in_a = u_cap <= pa
    u_depth = np.where(in_a, u_cap / np.maximum(pa, tiny), (u_cap - pa) / np.maximum(1.0 - pa, tiny))
    radius = np.where(in_a, r1, r2)
    h = np.where(in_a, ha, hb)
    s = cap_depth(radius, h, np.minimum(u_depth, 1.0))
    rho = np.sqrt(u_rad * np.maximum(s * (2.0 * radius - s), 0.0))
    phi = 2.0 * np.pi * u_phi
    return in_a, s, rho * np.cos(phi), rho * np.sin(phi)
