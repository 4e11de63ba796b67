"""Mirror of kernels/angles.cl: the angle-integration solver in numpy (the oracle of the
device tests; same Philox draws, same circle, same reduction)."""
from __future__ import annotations

import math

import numpy as np

from fpi_cl.model import records as logsum
from fpi_cl.reference.paths import circle_steps
from fpi_cl.reference.philox import DrawStream
from fpi_cl.model.weights import joint_log_weight_fn
from fpi_cl.reference.solver import reference_estimate
from fpi_cl.model.weights import path_log_weight


def sphere_dir(u0, u1):
    ct = 1.0 - 2.0 * u0
    st = np.sqrt(np.maximum(1.0 - ct * ct, 0.0))
    phi = 2.0 * np.pi * u1
    return np.stack([st * np.cos(phi), st * np.sin(phi), ct], axis=-1)


def angle_samples(paths, q, n_free: int, seed: int, stream: int = 0, precision: str = "float"):
    """(steps (P, N, 3), log circle factor (P,), closes (P,)) for the given sample indices."""
    paths = np.asarray(paths, dtype=np.uint64)
    ds = DrawStream(paths, seed, stream, precision)
    count = paths.shape[0]
    beta = np.zeros((count, n_free, 3))
    rest = np.broadcast_to(np.asarray(q, dtype=np.float64), (count, 3)).copy()
    for i in range(n_free - 2):
        u0, u1 = ds.next(), ds.next()
        beta[:, i] = sphere_dir(u0, u1)
        rest -= beta[:, i]
    d = np.linalg.norm(rest, axis=1)
    log_circle, beta[:, -2], beta[:, -1] = circle_steps(rest, d, 2.0 - d, ds.next(), precision)
    return beta, log_circle, d <= 2.0


def reference_angle_log_contributions(config, bc, first: int, count: int, seed: int, ws=None):
    """Per-sample log contributions, as the kernel's angle_log_contribution, in float64."""
    from fpi_cl.model.weights import weight_setup
    ws = ws or weight_setup(config, bc)
    n_free = bc.n_free
    beta, log_circle, closes = angle_samples(np.arange(first, first + count, dtype=np.uint64),
                                             bc.q, n_free, seed, 0, config.precision)
    lw = path_log_weight(beta, bc.source_direction, bc.receiver_direction,
                         joint_log_weight_fn(config, ws))
    if config.estimator == "measure":
        lw = lw + (n_free - 2) * math.log(4.0 * math.pi) + log_circle
    return np.where(closes, lw, -np.inf)


def reference_angle_estimate(config, bc, paths: int, seed: int, batch: int = 1 << 14) -> logsum.Estimate:
    """The numpy estimate of G_M for one condition, reduced like the device's."""
    return reference_estimate(config, bc, paths, seed, batch, reference_angle_log_contributions)
