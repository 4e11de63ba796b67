"""The random-flight normaliser (docs/method.md §2, appendix B), exact with mpmath.

p_N(r) is the density in R³ of the sum of N independent uniform unit vectors
(Rayleigh–Treloar). The total mass of the constrained measure μ_N^q is
F_N(|q|) = (4π)^N p_N(|q|), and K_M = Δs^{-3} F_N(|q|) is G_M for W ≡ 1.
"""
from __future__ import annotations

import mpmath


def treloar_density(n: int, r, dps: int = 60) -> mpmath.mpf:
    """p_N(r) for N >= 2 and 0 <= r < N, from the alternating sum in exact-enough arithmetic.

    At r = 0 the sum over k < N/2 of (-1)^k C(N, k) (N - r - 2k)^{N-2} vanishes with r (the
    terms of k and N - k cancel), so p_N(0) is its derivative's limit, finite for N >= 3:
    p_N(0) = -(N - 2) Σ_{k < N/2} (-1)^k C(N, k) (N - 2k)^{N-3} / (2^{N+1} π (N - 2)!)
    (1/(8π) for N = 3 and 4). p_2(r) = 1/(8π r) diverges there."""
    if n < 2:
        raise ValueError("p_N needs N >= 2")
    with mpmath.workdps(dps + 2 * n):
        r = mpmath.mpf(r)
        if r == 0:
            if n == 2:
                return mpmath.inf
            total = mpmath.mpf(0)
            for k in range((n - 1) // 2 + 1):
                total += (-1) ** k * mpmath.binomial(n, k) * mpmath.mpf(n - 2 * k) ** (n - 3)
            return +(-(n - 2) * total / (2 ** (n + 1) * mpmath.pi * mpmath.factorial(n - 2)))
        if r < 0 or r >= n:
            return mpmath.mpf(0)
        total = mpmath.mpf(0)
        for k in range(int(mpmath.floor((n - r) / 2)) + 1):
            total += (-1) ** k * mpmath.binomial(n, k) * (n - r - 2 * k) ** (n - 2)
        return +(total / (2 ** (n + 1) * mpmath.pi * mpmath.factorial(n - 2) * r))


def log_flight_mass(n: int, r) -> float:
    """log F_N(r) = log((4π)^N p_N(r))."""
    with mpmath.workdps(60 + 2 * n):
        p = treloar_density(n, r)
        if p <= 0:
            return float("-inf")
        if mpmath.isinf(p):
            return float("inf")
        return float(n * mpmath.log(4 * mpmath.pi) + mpmath.log(p))


def log_normaliser(bc) -> float:
    """log K_M = log(Δs^{-3} F_N(|q|)) for a BoundaryCondition."""
    import numpy as np
    return log_flight_mass(bc.n_free, float(np.linalg.norm(bc.q))) - 3.0 * float(mpmath.log(bc.ds))
