"""Mirror of kernels/lens.clh: the lens B(0, r1) ∩ B(d axis, r2) and uniform points in it."""
from __future__ import annotations

import numpy as np

from .frame import dot  # noqa: F401  (re-exported for symmetry with the kernel headers)


def cap_volume(radius, h):
    return np.pi / 3.0 * h * h * (3.0 * radius - h)


def lens_make(r1, r2, d, tiny=1e-30):
    ds = np.maximum(d, tiny)
    ha = np.clip((r2 + r1 - ds) * (r2 - r1 + ds) / (2.0 * ds), 0.0, 2.0 * r1)
    hb = np.clip((r1 + r2 - ds) * (r1 - r2 + ds) / (2.0 * ds), 0.0, 2.0 * r2)
    return ha, hb, cap_volume(r1, ha), cap_volume(r2, hb)


def cap_depth(radius, h, u):
    r3 = radius ** 3
    c = u * h * h * (3.0 * radius - h) / r3
    a = np.clip(0.5 * c - 1.0, -1.0, 1.0)
    z = 2.0 * np.cos(2.0 * np.pi / 3.0 - np.arccos(a) / 3.0)
    s = radius * (1.0 - z)
    f = s * s * (3.0 * radius - s) - c * r3
    fp = 3.0 * s * (2.0 * radius - s)
    s = np.where(fp > 1e-30, s - f / np.where(fp > 1e-30, fp, 1.0), s)
    return np.clip(s, 0.0, h)


def lens_sample(lens, r1, r2, d, axis, e1, e2, u_cap, u_rad, u_phi, tiny=1e-30):
    ha, hb, va, vb = lens
    pa = va / np.maximum(va + vb, tiny)
    in_a = u_cap <= pa
    u_depth = np.where(in_a, u_cap / np.maximum(pa, tiny), (u_cap - pa) / np.maximum(1.0 - pa, tiny))
    radius = np.where(in_a, r1, r2)
    h = np.where(in_a, ha, hb)
    s = cap_depth(radius, h, np.minimum(u_depth, 1.0))
    t = np.where(in_a, r1 - s, d - r2 + s)
    rho = np.sqrt(u_rad * np.maximum(s * (2.0 * radius - s), 0.0))
    phi = 2.0 * np.pi * u_phi
    return (t[:, None] * axis + rho[:, None] * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2))
