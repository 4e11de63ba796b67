"""Path weights (docs/method.md §3): the FPI-RT Poisson–Gaussian series, its kernel table, FPI-SW.

FPI-RT, per joint turn x (eq. 3.18 with the Gaussian Fourier phase function A.11-A.12):
    W_S(x) = e^{-σ_t Δs} Σ_k (λ^k / k!) (2π a_k)^{-3/2} exp(-x² / (2 a_k)),
    λ = σ_b Δs N_p,  a_k = ε² + k μ,  N_p = sqrt(π μ / 2) / (1 - e^{-2/μ}).
Each term of the power series of exp(σ_b Δs Z(p)) is a Gaussian integral, so the sum is
exact. The kernels split it as narrow (k = 0, analytic) + broad (k >= 1, smooth in
t = x²), and evaluate log broad(t) from a Chebyshev expansion in t (cheap in SIMD lanes)
or, where the medium makes it too wiggly for that, from a table. Both are fitted and
their accuracy measured here; the kernel's own accuracy is checked by the tests.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from numpy.polynomial import chebyshev
from scipy.special import gammaln, logsumexp

from fpi_cl.model.frame import dot

# Accuracy the kernel's table must meet, in log W per joint (relative error of W_S).
TABLE_TOLERANCE = 2e-6
TABLE_EMPTY = -1e30  # log broad where broad = 0 (σ_b = 0); finite so interpolation stays finite
T_MAX = 4.0          # x = |T' - T| <= 2
CHEB_COEFFS = 17     # degree 16; the kernel's Clenshaw loop has this many terms


def phase_norm(mu: float) -> float:
    """N_p = sqrt(π μ / 2) / (1 - e^{-2/μ}); inf where it leaves float range (huge μ)."""
    return math.sqrt(math.pi * mu / 2.0) / -math.expm1(-2.0 / mu)


def series_lambda(sigma_b: float, ds: float, mu: float) -> float:
    return sigma_b * ds * phase_norm(mu)


POISSON_WIDTH = 15.0  # terms kept: up to λ + 15 sqrt(λ + 1) + 40; the rest is < e^-100 of the sum


def series_window(lam: float, first: int = 0, trim_low: bool = False) -> np.ndarray:
    """Term indices k of the Poisson–Gaussian series worth summing at λ (float64): from
    `first` (or, with trim_low, from the Poisson window's low end) to λ + 15 sqrt(λ+1) + 40."""
    spread = POISSON_WIDTH * math.sqrt(lam + 1.0) + 40.0
    lo = max(first, int(lam - spread)) if trim_low else first
    return np.arange(lo, int(lam + spread) + 1, dtype=np.float64)


def log_term_coefficients(k: np.ndarray, lam: float, mu: float, eps: float):
    """(log(λ^k / k! (2π a_k)^{-3/2}), a_k) for term indices k, a_k = ε² + k μ: the one
    place the series terms are written (solves, media tables, the kernels' series).
    lam = None leaves out λ^k (the kernel multiplies it in per joint)."""
    a = eps * eps + k * mu
    if lam is None:
        k_log_lam = 0.0
    else:
        with np.errstate(divide="ignore"):
            log_lam = math.log(lam) if lam > 0 else -math.inf
        with np.errstate(invalid="ignore"):   # 0 * log 0 at k = 0 when λ = 0, discarded
            k_log_lam = np.where(k > 0, k * log_lam, 0.0)
    return k_log_lam - gammaln(k + 1.0) - 1.5 * np.log(2.0 * np.pi * a), a


SERIES_CHUNK = 1 << 22   # (t, k) terms held at once: ~32 MiB, whatever the table and λ


def _log_series_sum(t, lam: float, mu: float, eps: float, first: int) -> np.ndarray:
    """log Σ_{k >= first} of the series' terms at each t (rows of t summed independently,
    a chunk of rows at a time so that memory stays bounded for large tables and λ)."""
    t = np.asarray(t, dtype=np.float64).ravel()
    coef, a = log_term_coefficients(series_window(lam, first), lam, mu, eps)
    rows = max(1, SERIES_CHUNK // coef.size)
    out = np.empty(t.size)
    for s in range(0, t.size, rows):
        out[s:s + rows] = logsumexp(coef[None, :] - t[s:s + rows, None] / (2.0 * a[None, :]), axis=1)
    return out


def log_joint_series(x, lam: float, mu: float, eps: float) -> np.ndarray:
    """log K(x) = log Σ_{k>=0} (λ^k/k!) (2π a_k)^{-3/2} e^{-x²/(2 a_k)}, exact to double rounding."""
    x = np.asarray(x, dtype=np.float64)
    return _log_series_sum(x.ravel() ** 2, lam, mu, eps, 0).reshape(x.shape)


def log_broad_series(t, lam: float, mu: float, eps: float) -> np.ndarray:
    t = np.asarray(t, dtype=np.float64)
    if lam <= 0.0:
        return np.full(t.shape, -np.inf)
    return _log_series_sum(t, lam, mu, eps, 1).reshape(t.shape)


def narrow_c0(eps: float) -> float:
    """log of the k = 0 term at x = 0: -1.5 log(2π ε²)."""
    return -1.5 * math.log(2.0 * math.pi * eps * eps)


def sw_alpha(sigma_b: float, mu: float, ds: float) -> float:
    return 1.0 / (sigma_b * mu * ds)


@dataclass(frozen=True)
class BroadTable:
    """log broad(t) on t = i / t_scale, i = 0..t_last, as the kernels read it (float32)."""
    values: np.ndarray
    t_scale: float
    t_last: int
    max_error: float   # max |log K_table - log K_series| over interval midpoints and quarters

    def log_joint(self, t, c0: float, inv_2eps2: float) -> np.ndarray:
        """Mirror of joint_log_weight in kernels/weights.clh (double arithmetic)."""
        t = np.asarray(t, dtype=np.float64)
        pos = np.clip(t * self.t_scale, 0.0, self.t_last)
        i = np.minimum(pos.astype(np.int64), self.t_last - 1)
        f = pos - i
        v = self.values.astype(np.float64)
        broad = v[i] + f * (v[i + 1] - v[i])
        narrow = c0 - t * inv_2eps2
        m = np.maximum(narrow, broad)
        return m + np.log1p(np.exp(np.minimum(narrow, broad) - m))


def build_broad_table(lam: float, mu: float, eps: float, tolerance: float = TABLE_TOLERANCE,
                      max_size: int = 1 << 20) -> BroadTable:
    """The smallest power-of-two table whose interpolated log K meets `tolerance`, or, where
    the float32 rounding of the values (|log K| 2^-24) is above it, the table at which
    doubling stops helping: interpolation error falls 4x per doubling, rounding does not
    (at λ = 100 the tables went on doubling to 2^20 entries for 70 s at ~3e-6 throughout)."""
    size = 512
    c0, inv = narrow_c0(eps), 1.0 / (2.0 * eps * eps)
    previous = None
    while True:
        t = np.linspace(0.0, T_MAX, size + 1)
        values = log_broad_series(t, lam, mu, eps)
        values = np.where(np.isfinite(values), values, TABLE_EMPTY).astype(np.float32)
        table = BroadTable(values, size / T_MAX, size, 0.0)
        probe = np.concatenate([(np.arange(size) + 0.5), (np.arange(size) + 0.25)]) / table.t_scale
        err = float(np.max(np.abs(table.log_joint(probe, c0, inv)
                                  - log_joint_series(np.sqrt(probe), lam, mu, eps))))
        table = BroadTable(values, size / T_MAX, size, err)
        if previous is not None and err > 0.5 * previous.max_error:
            return previous if previous.max_error <= err else table
        if err <= tolerance or size >= max_size:
            return table
        previous = table
        size *= 2


def _log_add(a, b):
    m = np.maximum(a, b)
    return m + np.log1p(np.exp(np.minimum(a, b) - m))


@dataclass(frozen=True)
class BroadChebyshev:
    """log broad(t) = Σ c_k T_k(t/2 - 1) on [0, 4], float32 coefficients as the kernels use."""
    values: np.ndarray
    max_error: float

    def log_broad(self, t) -> np.ndarray:
        x = np.clip(np.asarray(t, dtype=np.float64), 0.0, T_MAX) * 0.5 - 1.0
        return chebyshev.chebval(x, self.values.astype(np.float64))

    def log_joint(self, t, c0: float, inv_2eps2: float) -> np.ndarray:
        """Mirror of joint_log_weight in kernels/weights.clh (double arithmetic)."""
        t = np.asarray(t, dtype=np.float64)
        return _log_add(c0 - t * inv_2eps2, self.log_broad(t))


def fit_broad_chebyshev(lam: float, mu: float, eps: float) -> BroadChebyshev:
    c0, inv = narrow_c0(eps), 1.0 / (2.0 * eps * eps)
    coef = chebyshev.chebinterpolate(lambda x: log_broad_series(2.0 * (x + 1.0), lam, mu, eps),
                                     CHEB_COEFFS - 1).astype(np.float32)
    fit = BroadChebyshev(coef, 0.0)
    probe = np.linspace(0.0, T_MAX, 8193)
    err = float(np.max(np.abs(fit.log_joint(probe, c0, inv)
                              - log_joint_series(np.sqrt(probe), lam, mu, eps))))
    return BroadChebyshev(coef, err)


def fit_joint_weights(mu: float, eps: float, lam: Optional[float] = None,
                      lambda_max: Optional[float] = None):
    """The one entry to the FPI-RT fits the kernels read (weights.clh): a homogeneous
    medium, one λ, gets build_broad_fit (joint_log_weight); media whose λ varies over
    [0, lambda_max] get media_weights.build_media_weight_fit (joint_log_weight_at)."""
    if (lam is None) == (lambda_max is None):
        raise ValueError("give one of lam (a homogeneous medium) or lambda_max (media)")
    if lam is not None:
        return build_broad_fit(lam, mu, eps)
    from fpi_cl.model.media_weights import build_media_weight_fit
    return build_media_weight_fit(mu, eps, lambda_max)


def build_broad_fit(lam: float, mu: float, eps: float, tolerance: float = TABLE_TOLERANCE):
    """The Chebyshev expansion where it meets `tolerance`, else the table. σ_b = 0 (no
    broad part) uses an empty table."""
    if lam > 0.0:
        fit = fit_broad_chebyshev(lam, mu, eps)
        if fit.max_error <= tolerance:
            return fit
    return build_broad_table(lam, mu, eps, tolerance)


@dataclass(frozen=True)
class WeightSetup:
    table: np.ndarray
    t_scale: float
    t_last: int
    c0: float
    inv_2eps2: float
    sw_alpha: float
    log_scale: float          # constant log factor the host applies (Δs^-3, e^{-σ_t S})
    table_error: Optional[float]
    chebyshev: bool = False   # broad part as a Chebyshev series (else a table)
    warp: float = 0.0         # > 0: the table is uniform in log(1 + t·warp) (weight: physical)

    @property
    def defines(self) -> dict:
        if self.chebyshev:
            return {"FPI_BROAD_CHEB": CHEB_COEFFS}
        return {"FPI_BROAD_WARP": 1} if self.warp > 0.0 else {}


def check_weight_range(config: SolveConfig, bcs) -> None:
    """Refuse, before the first condition runs, a solve whose FPI-RT joints no fit covers:
    λ = σ_b Δs N_p beyond LAMBDA_CEILING (the renders' bound; large λ, μ or S/M)."""
    from fpi_cl.errors import UserError
    from fpi_cl.model.media_weights import LAMBDA_CEILING
    if config.weight == "fpi-sw" and bcs:
        # α = 1/(σ_b μ Δs) goes to the kernels as a float: past 1e30 it overflows there
        m = config.medium
        alpha = sw_alpha(m.sigma_b, m.mu, min(bc.ds for bc in bcs)) if m.sigma_b > 0.0 else 0.0
        if alpha > 1e30:
            raise UserError(f"medium: FPI-SW's α = 1/(σ_b μ Δs) = {alpha:.3g} exceeds 1e30 "
                            f"(σ_b {m.sigma_b:g}, μ {m.mu:g}); use a larger σ_b")
    if config.weight == "physical" and bcs:
        from fpi_cl.model.physical import POISSON_MEAN_CEILING, poisson_mean
        m, ds = config.medium, max(bc.ds for bc in bcs)
        mean = poisson_mean(m.sigma_b, ds)
        if not mean <= POISSON_MEAN_CEILING:
            raise UserError(f"medium: σ_b Δs = {mean:.3g} scatterings per segment exceeds "
                            f"{POISSON_MEAN_CEILING:g} (σ_b {m.sigma_b:g}, Δs = S/M up to "
                            f"{ds:.3g}): use more segments")
    if config.weight != "fpi-rt" or not bcs:
        return
    m = config.medium
    norm = phase_norm(m.mu)
    ds = max(bc.ds for bc in bcs)
    lam = m.sigma_b * ds * norm
    if not lam <= LAMBDA_CEILING:
        raise UserError(f"medium: λ = σ_b Δs N_p = {lam:.3g} exceeds {LAMBDA_CEILING:g} (σ_b "
                        f"{m.sigma_b:g}, μ {m.mu:g}, Δs = S/M up to {ds:.3g}): use more segments, "
                        "a smaller arclength, σ_b or μ")


def weight_setup(config: SolveConfig, bc: BoundaryCondition) -> WeightSetup:
    m, ds = config.medium, bc.ds
    log_scale = -3.0 * math.log(ds) if config.estimator == "measure" else 0.0
    table, t_scale, t_last, c0, inv, alpha, err = np.zeros(2, np.float32), 1.0, 1, 0.0, 0.0, 0.0, None
    cheb = False
    if config.weight == "fpi-rt":
        fit = fit_joint_weights(m.mu, m.epsilon, lam=series_lambda(m.sigma_b, ds, m.mu))
        table, err = fit.values, fit.max_error
        cheb = isinstance(fit, BroadChebyshev)
        if not cheb:
            t_scale, t_last = fit.t_scale, fit.t_last
        c0, inv = narrow_c0(m.epsilon), 1.0 / (2.0 * m.epsilon ** 2)
        log_scale -= m.sigma_t * bc.arclength      # e^{-σ_t Δs} on each of the M segments
    elif config.weight == "fpi-sw":
        alpha = sw_alpha(m.sigma_b, m.mu, ds)
    elif config.weight == "physical":
        return physical_weight_setup(config, bc, log_scale)
    return WeightSetup(table, t_scale, t_last, c0, inv, alpha, log_scale, err, cheb)


def physical_weight_setup(config: SolveConfig, bc: BoundaryCondition, log_scale: float) -> WeightSetup:
    """weight: physical in the kernels' FPI-RT form (docs/method.md §3.5): narrow vMF(1/ε²)
    with the no-scattering probability in c0, broad from a table warped to HG's width; the
    segments' e^{−σ_a S} is the host's constant (σ_b is in the Poisson counts)."""
    from fpi_cl.model.physical import build_physical_table, narrow_constants, poisson_mean
    m = config.medium
    mean = poisson_mean(m.sigma_b, bc.ds)
    table = build_physical_table(mean, m.g, m.epsilon)
    nc = narrow_constants(mean, m.epsilon)
    # ε = 0 (forward solver only): no narrow density; exp(c0 - t·inv) with c0 = -inf
    c0, inv = nc if nc is not None else (-1e30, 0.0)
    return WeightSetup(table.values, table.v_scale, table.last, c0, inv, 0.0,
                       log_scale - m.sigma_a * bc.arclength, table.max_error, False, table.warp)


def joint_log_weight_fn(config, ws):
    """log W per joint as a function of t = |T' - T|², mirroring the kernel's build."""
    if config.weight == "physical":
        from fpi_cl.model.physical import PhysicalTable
        table = PhysicalTable(ws.table, ws.warp, ws.t_scale, ws.t_last, ws.table_error or 0.0)
        return lambda t: _log_add(ws.c0 - np.asarray(t) * ws.inv_2eps2, table.log_broad(t))
    if config.weight == "fpi-rt":
        fit = BroadChebyshev(ws.table, ws.table_error) if ws.chebyshev else \
            BroadTable(ws.table, ws.t_scale, ws.t_last, ws.table_error)
        return lambda t: fit.log_joint(t, ws.c0, ws.inv_2eps2)
    if config.weight == "fpi-sw":
        return lambda t: -ws.sw_alpha * 0.5 * t
    return None


def path_log_weight(beta: np.ndarray, omega_s, omega_r, joint_log_weight) -> np.ndarray:
    """Σ over the M-1 joints of joint_log_weight(|T_{j+1} - T_j|²); None means W ≡ 1."""
    if joint_log_weight is None:
        return np.zeros(beta.shape[0])
    count = beta.shape[0]
    tangents = np.concatenate([np.broadcast_to(np.asarray(omega_s, float), (count, 1, 3)), beta,
                               np.broadcast_to(np.asarray(omega_r, float), (count, 1, 3))], axis=1)
    turn = np.diff(tangents, axis=1)
    return joint_log_weight(dot(turn, turn)).sum(axis=1)
