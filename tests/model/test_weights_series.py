"""The series is summed a chunk of rows at a time (bounded memory for large tables and λ:
σ_b = 75 in a solve needed 19 GB): chunking changes no bit of the result."""
from __future__ import annotations

import numpy as np
from scipy.special import logsumexp

from fpi_cl.model import weights


def test_chunked_series_is_bit_identical(monkeypatch):
    t = np.linspace(0.0, 4.0, 1001)
    lam, mu, eps = 190.0, 1.0, 0.075
    coef, a = weights.log_term_coefficients(weights.series_window(lam, 1), lam, mu, eps)
    whole = logsumexp(coef[None, :] - t[:, None] / (2.0 * a[None, :]), axis=1)
    monkeypatch.setattr(weights, "SERIES_CHUNK", 7 * coef.size)      # 7 rows a chunk
    assert np.array_equal(weights.log_broad_series(t, lam, mu, eps), whole)
    joint = weights.log_joint_series(np.sqrt(t), lam, mu, eps)
    monkeypatch.setattr(weights, "SERIES_CHUNK", 1 << 30)
    assert np.array_equal(weights.log_joint_series(np.sqrt(t), lam, mu, eps), joint)
