"""Reference FPI-RT joint kernel by direct quadrature of its Fourier integral (eq. 3.18).

Without its e^{-σ_t Δs} prefactor the per-joint kernel is the 3-D inverse Fourier
transform of the radial function exp(σ_b Δs Z(p) - ε² p²/2), Z(p) = N_p e^{-μ p²/2}:

    K(x) = ∫_0^∞ p / (2π²) · exp(λ e^{-μ p²/2} - ε² p²/2) · sin(p x) / x  dp,
    λ = σ_b Δs N_p,   K(0) = ∫_0^∞ p² / (2π²) · exp(...) dp.

This is what the closed-form Poisson–Gaussian series in fpi_cl/weights.py claims to
equal; here nothing is expanded, so it is an independent check of that series.

For large x the oscillating integrand cancels to a tiny result: the integrand is bounded
by that of K(0), so about log10(K(0)/K(x)) digits are lost. The working precision starts
at `dps` and is raised until at least 15 digits survive that loss; the quadrature's own
error estimate must then be below 1e-12 relative, else an ArithmeticError is raised.
"""
from __future__ import annotations

import math

import mpmath

# Relative accuracy the result must carry (the tests ask for 1e-8 in K).
QUAD_RELATIVE_ERROR = 1e-12
SAFETY_DIGITS = 15
MAX_DPS = 400


def _cutoff(lam: float, mu: float, eps: float, log_target: float) -> float:
    """A p beyond which the integral of the bound p² exp(λ e^{-μp²/2} - ε²p²/2)/(2π²)
    is below e^{log_target}: the tail ∫_P^∞ p² e^{-ε²p²/2} dp ≲ (P/ε² + 1/ε³) e^{-ε²P²/2}."""
    p = 1.0 / eps
    while True:
        log_tail = (math.log(p / eps ** 2 + 1.0 / eps ** 3) - 0.5 * (eps * p) ** 2
                    + lam * math.exp(-0.5 * mu * p * p) - math.log(2.0 * math.pi ** 2))
        if log_tail < log_target:
            return p
        p *= 1.05


def _breakpoints(x: float, lam: float, mu: float, eps: float, p_max: float) -> list:
    """Subintervals short against every scale of the integrand: the oscillation (π/x),
    the width of the dominant Gaussian terms near p = 0 (1/sqrt(ε² + μ max(λ, 1))) while
    λ e^{-μp²/2} is still significant, and the 1/ε decay further out."""
    oscillation = math.pi / x if x > 0 else math.inf
    inner_step = 0.5 * min(oscillation, 1.0 / math.sqrt(eps * eps + mu * max(lam, 1.0)))
    outer_step = 0.5 * min(oscillation, 1.0 / eps)
    # Beyond p_bump, λ e^{-μp²/2} < 1e-3: exp of it is within a gentle factor of 1.
    p_bump = math.sqrt(2.0 * max(math.log(max(lam, 1e-300) * 1e3), 0.0) / mu) + 4.0 / math.sqrt(mu + eps * eps)
    points, p = [0.0], 0.0
    while p < p_max:
        p = min(p + (inner_step if p < p_bump else outer_step), p_max)
        points.append(p)
    return points


def _integrate(x, lam, mu, eps, dps, log_scale, log_target):
    """∫ integrand · e^{-log_scale}: mpmath's subinterval tolerance is absolute (10^-dps),
    so the integrand is brought to the scale of K(0) first."""
    with mpmath.workdps(dps):
        two_pi2 = 2 * mpmath.pi ** 2
        mx, lam_m, mu_m, eps2 = mpmath.mpf(x), mpmath.mpf(lam), mpmath.mpf(mu), mpmath.mpf(eps) ** 2
        shift = mpmath.mpf(log_scale)

        def envelope(p):
            return mpmath.exp(lam_m * mpmath.exp(-mu_m * p * p / 2) - eps2 * p * p / 2 - shift)

        if x == 0:
            def integrand(p):
                return p * p * envelope(p) / two_pi2
        else:
            def integrand(p):
                return p * envelope(p) * mpmath.sin(p * mx) / (mx * two_pi2)

        points = _breakpoints(float(x), lam, mu, eps, _cutoff(lam, mu, eps, log_target))
        return mpmath.quad(integrand, [mpmath.mpf(p) for p in points],
                           method="gauss-legendre", error=True, maxdegree=10)


def log_joint_quadrature(x: float, lam: float, mu: float, eps: float, dps: int = 30) -> float:
    """log K(x) by quadrature of eq. 3.18 (without e^{-σ_t Δs}), to ~1e-12 relative."""
    if x < 0 or lam < 0 or mu <= 0 or eps <= 0:
        raise ValueError("need x >= 0, λ >= 0, μ > 0, ε > 0")
    ln10 = math.log(10.0)
    # K(0) lies between its k = 0 term (2π ε²)^{-3/2} and e^λ times that: scale by the
    # upper bound and truncate the tail far below the lower one.
    log_narrow = -1.5 * math.log(2.0 * math.pi * eps * eps)
    k0, k0_error = _integrate(0.0, lam, mu, eps, dps, lam + log_narrow,
                              log_narrow - (dps + 5) * ln10)
    if k0_error > QUAD_RELATIVE_ERROR * k0:
        raise ArithmeticError(f"K(0) quadrature error {k0_error} too large")
    log_k0 = float(mpmath.log(k0)) + lam + log_narrow
    if x == 0:
        return log_k0
    # K(0) bounds the integrand of K(x) in size: it sets the scale of the cancellation.
    work_dps = dps
    while True:
        value, error = _integrate(x, lam, mu, eps, work_dps, log_k0,
                                  log_k0 - (work_dps + 5) * ln10)
        lost_digits = float(-mpmath.log10(abs(value))) if value != 0 else work_dps
        if value > 0 and work_dps - lost_digits >= SAFETY_DIGITS:
            break
        if work_dps >= MAX_DPS:
            raise ArithmeticError(f"K({x}) cancels beyond {MAX_DPS} digits")
        work_dps = min(MAX_DPS, max(2 * work_dps, int(lost_digits) + SAFETY_DIGITS + 10))
    if error > QUAD_RELATIVE_ERROR * value:
        raise ArithmeticError(f"K({x}) quadrature error {error} exceeds {QUAD_RELATIVE_ERROR} relative")
    return float(mpmath.log(value)) + log_k0
