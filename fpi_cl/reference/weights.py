"""Mirror of kernels/weights.clh: per-joint and per-path log-weights."""
from __future__ import annotations

import numpy as np

from fpi_cl.reference.frame import dot


def path_log_weight(beta: np.ndarray, omega_s, omega_r, joint_log_weight) -> np.ndarray:
    """Σ over the M-1 joints of joint_log_weight(|T_{j+1} - T_j|²); None means W ≡ 1."""
    if joint_log_weight is None:
        return np.zeros(beta.shape[0])
    count = beta.shape[0]
    tangents = np.concatenate([np.broadcast_to(np.asarray(omega_s, float), (count, 1, 3)), beta,
                               np.broadcast_to(np.asarray(omega_r, float), (count, 1, 3))], axis=1)
    turn = np.diff(tangents, axis=1)
    return joint_log_weight(dot(turn, turn)).sum(axis=1)
