"""Local frames and vector helpers in numpy (vectorised over rows of (..., 3) arrays), the
mirror of kernels/frame.clh; used by the numpy solvers and the reference."""
from __future__ import annotations

import numpy as np


def frame_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    sign = np.copysign(1.0, n[..., 2])
    a = -1.0 / (sign + n[..., 2])
    b = n[..., 0] * n[..., 1] * a
    b1 = np.stack([1.0 + sign * n[..., 0] ** 2 * a, sign * b, -sign * n[..., 0]], axis=-1)
    b2 = np.stack([b, sign + n[..., 1] ** 2 * a, -n[..., 1]], axis=-1)
    return b1, b2


def axis_of(v: np.ndarray, d: np.ndarray, tiny: float = 1e-30) -> np.ndarray:
    safe = np.where(d > tiny, d, 1.0)[..., None]
    z = np.zeros_like(v)
    z[..., 2] = 1.0
    return np.where((d > tiny)[..., None], v / safe, z)


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)
