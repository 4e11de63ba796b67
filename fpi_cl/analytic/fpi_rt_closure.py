"""The FPI-RT joint kernel as a mixture of von Mises–Fisher kernels, the closed form of two
free steps closing a span with FPI-RT joints, and product integration of one joint kernel
on a ring (the building blocks of fpi_rt_reference.py).

**The mixture.** Per joint (docs/method.md §3.1, without e^{-σ_t Δs}) the Poisson–Gaussian
series is, with x² = |T' - T|² = 2 (1 - T·T'),

    K(T·T') = Σ_k c_k exp(-α_k (1 - T·T')),   c_k = λ^k/k! (2π a_k)^{-3/2},  α_k = 1/a_k,

a_k = ε² + kμ (the terms of fpi_cl.model.weights.log_term_coefficients). k = 0 is the
narrow term (α_0 = 1/ε² ≈ 178 at ε = 0.075), k ≥ 1 the broad ones (α_k ≤ 1/μ). The sum is
cut after the first n terms whose tail Σ_{k≥n} c_k is below `tol` K(x = 2): as K is
smallest at x = 2 and every term is at most c_k, the cut changes K by at most a relative
`tol` at every turn.

**Two steps in closed form.** β_1 + β_2 = s, |β_i| = 1 puts β_1 on the circle
β_1 = s/2 + ρ u(ψ), ρ = sqrt(1 - |s|²/4) (docs/method.md §2.1), where the middle joint
is constant, |β_1 - β_2|² = 4 - |s|², and each outer joint is a sum of exponentials of
u·(vector). So, for the span's joints a·β_1, β_1·β_2, β_2·b,

    H_2(s, a, b) = ∫ dψ/|s| K(a·β_1) K(β_1·β_2) K(β_2·b)
                 = (2π/|s|) K(|s|²/2 - 1) Σ_{k,l} c_k c_l e^{-α_k (1 - a·s/2) - α_l (1 - b·s/2)}
                   I_0(ρ |α_k a_⊥ - α_l b_⊥|),

⊥ the part perpendicular to s: the FPI-SW closed form (fpi_sw_recursion.log_h2) with one
Bessel function per pair of mixture terms, exact for any sharpness of the joints. Pairs
of broad terms have I_0 arguments of at most ρ(α_k + α_l) and are summed by their power
series; pairs with the narrow term through i0e (its large-argument asymptotic series
above Z_ASYMPTOTIC). `a_part` / `b_part` ('all', 'narrow', 'broad') keep only some of the
terms of the outer joints, which is how the reference splits the integrand by which end
joints are sharp.

**Product integration.** On a ring at polar angle θ about some axis, a joint kernel
K(β·p) with p at (θ_p, φ_p) is, term by term, a von Mises density in φ of concentration
κ_k = α_k sin θ sin θ_p. For g(φ) sampled at m equispaced φ_j (m odd, N = (m - 1)/2),

    ∫ dφ K(β·p) g(φ) ≈ Σ_j w_j g(φ_j),
    w_j = (2π/m) Σ_k c_k e^{-α_k (1 - cos(θ - θ_p))} [Ie_0(κ_k) + 2 Σ_{n=1..N} Ie_n(κ_k) cos n(φ_p - φ_j)],

Ie_n(κ) = I_n(κ) e^{-κ}; the rule is exact when g is a trigonometric polynomial of degree
≤ N, however sharp K is: the sharp factor is integrated exactly, only the smooth one is
sampled. The weights may be negative.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.special import i0e

from fpi_cl.model.weights import log_joint_series, log_term_coefficients

MIXTURE_TOL = 1e-9        # relative truncation of each joint kernel
Z_ASYMPTOTIC = 40.0       # I_0 e^{-z} by its asymptotic series above this argument
LOG_2PI = math.log(2.0 * math.pi)
# I_0(z) e^{-z} sqrt(2πz) ~ Σ_k ((2k-1)!!)² / (k! 8^k z^k); ten terms: < 1e-14 above Z_ASYMPTOTIC
_ASYMPTOTIC = tuple(math.prod((2 * j - 1) ** 2 for j in range(1, k + 1)) / (math.factorial(k) * 8.0 ** k)
                    for k in range(10))
_INV_FACT2 = tuple(1.0 / math.factorial(m) ** 2 for m in range(40))
PARTS = ("all", "narrow", "broad")


def _dot(x, y):
    return np.einsum("...i,...i->...", x, y)


def log_i0e(z: np.ndarray) -> np.ndarray:
    """log(I_0(z) e^{-z}) for z >= 0: scipy's i0e below Z_ASYMPTOTIC, above it the
    asymptotic series to z^-9 (relative error < 1e-14 there)."""
    z = np.asarray(z, dtype=np.float64)
    out = np.empty(z.shape)
    big = z > Z_ASYMPTOTIC
    if np.any(big):
        zb = z[big]
        inv = 1.0 / zb
        s = _ASYMPTOTIC[-1]
        for c in _ASYMPTOTIC[-2::-1]:
            s = s * inv + c
        out[big] = np.log(s) - 0.5 * np.log(2.0 * math.pi * zb)
    small = ~big
    if np.any(small):
        out[small] = np.log(i0e(z[small]))
    return out


def ive_orders(kappa: np.ndarray, n_max: int) -> np.ndarray:
    """I_n(κ) e^{-κ} for n = 0..n_max (last axis) at κ >= 0: the power series where
    κ <= 2, else Miller's backward recurrence normalised to i0e (relative accuracy
    ~1e-14)."""
    kappa = np.asarray(kappa, dtype=np.float64)
    out = np.zeros(kappa.shape + (n_max + 1,))
    if kappa.size == 0:
        return out
    if float(np.max(kappa)) <= 2.0:
        # I_n(κ) = (κ/2)^n Σ_j (κ²/4)^j / (j! (n+j)!); 20 terms: < 1e-20 relative at κ = 2
        x = 0.25 * kappa * kappa
        n = np.arange(n_max + 1)
        half = 0.5 * kappa[..., None]
        with np.errstate(divide="ignore", invalid="ignore"):
            lead = np.where(n == 0, 1.0, half ** n) / np.array([math.factorial(k) for k in n], dtype=np.float64)
        term = lead.copy()
        total = lead.copy()
        for j in range(1, 21):
            term = term * x[..., None] / (j * (n + j))
            total += term
        return total * np.exp(-kappa)[..., None]
    k_top = float(np.max(kappa))
    start = n_max + 30 + int(2.0 * math.sqrt(40.0 * (k_top + n_max + 30)))
    tiny = kappa < 1e-12
    k = np.where(tiny, 1.0, kappa)
    two_over_k = 2.0 / k
    f_up, f = np.zeros_like(k), np.full(k.shape, 1e-280)
    for n in range(start, 0, -1):
        f_up, f = f, f_up + n * two_over_k * f       # I_{n-1} = I_{n+1} + (2n/κ) I_n
        if n - 1 <= n_max:
            out[..., n - 1] = f
        big = np.abs(f) > 1e200
        if np.any(big):
            f = np.where(big, f * 1e-200, f)
            f_up = np.where(big, f_up * 1e-200, f_up)
            out[big] *= 1e-200
    out *= (i0e(kappa) / out[..., 0])[..., None]
    out[tiny] = 0.0
    out[tiny, 0] = 1.0
    return out


class JointMixture:
    """The truncated mixture of one medium and Δs (λ = σ_b Δs N_p); see the module text."""

    def __init__(self, lam: float, mu: float, eps: float, tol: float = MIXTURE_TOL):
        if lam < 0 or mu <= 0 or eps <= 0:
            raise ValueError("need λ >= 0, μ > 0, ε > 0")
        self.lam, self.mu, self.eps, self.tol = float(lam), float(mu), float(eps), tol
        self.log_k_min = float(log_joint_series(np.array([2.0]), lam, mu, eps)[0])
        if lam == 0.0:
            n = 1
            k = np.zeros(1)
        else:
            k = np.arange(0.0, lam + 60.0 * math.sqrt(lam + 1.0) + 80.0)
            logc_all, _ = log_term_coefficients(k, lam, mu, eps)
            tail = np.logaddexp.accumulate(logc_all[::-1])[::-1]
            below = np.flatnonzero(tail < math.log(tol) + self.log_k_min)
            n = int(below[0]) if below.size else k.size
            n = max(n, 1)
        self.logc, a = log_term_coefficients(np.arange(float(n)), lam, mu, eps)
        self.alpha = 1.0 / a
        self.c = np.exp(self.logc)
        self.n = n
        # Broad pairs (k, l >= 1) kept: c_k c_l >= (tol / n²) K(2)², so the dropped ones
        # change the circle sum (>= K(2)²) by at most a relative tol. Each gets a power
        # series of I_0 long enough for its largest argument, or None (use i0e).
        self.broad_pairs = []
        cut = math.log(tol / max(n * n, 1)) + 2.0 * self.log_k_min
        for kk in range(1, n):
            for ll in range(1, n):
                if self.logc[kk] + self.logc[ll] < cut:
                    continue
                w_max = 0.25 * (self.alpha[kk] + self.alpha[ll]) ** 2
                degree = None
                if w_max <= 4.0:
                    degree = 1
                    while w_max ** (degree + 1) * _INV_FACT2[degree + 1] > 1e-17:
                        degree += 1
                self.broad_pairs.append((kk, ll, degree))

    def terms(self, part: str):
        if part not in PARTS:
            raise ValueError(f"part must be one of {PARTS}")
        return {"all": range(self.n), "narrow": range(1), "broad": range(1, self.n)}[part]

    def log_joint(self, cos_turn, part: str = "all") -> np.ndarray:
        """log K (or of its narrow / broad part) at T·T' = cos_turn."""
        e = 1.0 - np.asarray(cos_turn, dtype=np.float64)
        narrow = self.logc[0] - self.alpha[0] * e
        if part == "narrow":
            return narrow
        if self.n == 1:
            return narrow if part == "all" else np.full(e.shape, -np.inf)
        broad = np.zeros(e.shape)
        for k in range(1, self.n):
            broad += self.c[k] * np.exp(-self.alpha[k] * e)
        with np.errstate(divide="ignore"):
            log_broad = np.log(broad)
        if part == "broad":
            return log_broad
        return np.logaddexp(narrow, log_broad)


def log_h2(s, a, b, mix: JointMixture, a_part: str = "all", b_part: str = "all") -> np.ndarray:
    """log H_2(s, a, b) for flat (K, 3) arrays (a, b unit vectors): the two steps closing
    s with joints a·β_1 (a_part of its kernel), β_1·β_2 (all of it), β_2·b (b_part);
    -inf where |s| >= 2."""
    s = np.asarray(s, dtype=np.float64)
    a = np.broadcast_to(np.asarray(a, dtype=np.float64), s.shape)
    b = np.broadcast_to(np.asarray(b, dtype=np.float64), s.shape)
    l2 = _dot(s, s)
    out = np.full(l2.shape, -np.inf)
    ok = (l2 < 4.0) & (l2 > 0.0)
    if not np.any(ok):
        return out
    s, a, b, l2 = s[ok], a[ok], b[ok], l2[ok]
    inv = 1.0 / l2
    sa, sb = _dot(a, s), _dot(b, s)
    perp_a = np.maximum(1.0 - sa * sa * inv, 0.0)         # |a_⊥|²
    perp_b = np.maximum(1.0 - sb * sb * inv, 0.0)
    cross = _dot(a, b) - sa * sb * inv                     # a_⊥·b_⊥
    rho2 = np.maximum(1.0 - 0.25 * l2, 0.0)
    ea, eb = 1.0 - 0.5 * sa, 1.0 - 0.5 * sb                # in [0, 2]
    al, lc, c = mix.alpha, mix.logc, mix.c
    ka, kb = mix.terms(a_part), mix.terms(b_part)
    logs = []
    if mix.n > 1 and a_part != "narrow" and b_part != "narrow":
        # Broad pairs in linear scale: u_k >= c_k e^{-2 α_k}, so nothing underflows unless
        # c_k does; the sum is rescaled by its largest factors.
        lu = np.stack([lc[k] - al[k] * ea for k in range(1, mix.n)])
        lv = np.stack([lc[k] - al[k] * eb for k in range(1, mix.n)])
        mu_, mv_ = lu.max(0), lv.max(0)
        u, v = np.exp(lu - mu_), np.exp(lv - mv_)
        q = 0.25 * rho2
        qa, qb, qx = q * perp_a, q * perp_b, -2.0 * q * cross
        total = np.zeros(l2.shape)
        for k, l, degree in mix.broad_pairs:
            w = (al[k] * al[k]) * qa + (al[l] * al[l]) * qb + (al[k] * al[l]) * qx   # z²/4
            if degree is None:
                z = 2.0 * np.sqrt(np.maximum(w, 0.0))
                series = np.exp(z + log_i0e(z))
            else:
                series = _INV_FACT2[degree]
                for m in range(degree - 1, -1, -1):
                    series = series * w + _INV_FACT2[m]
            total += u[k - 1] * v[l - 1] * series
        with np.errstate(divide="ignore"):
            logs.append(np.log(total) + mu_ + mv_)
    for k in ka:
        for l in kb:
            if k != 0 and l != 0:
                continue
            z = np.sqrt(np.maximum(rho2 * (al[k] * al[k] * perp_a + al[l] * al[l] * perp_b
                                           - 2.0 * al[k] * al[l] * cross), 0.0))
            logs.append(lc[k] + lc[l] - al[k] * ea - al[l] * eb + z + log_i0e(z))
    if not logs:
        return out
    stacked = np.stack(logs)
    top = stacked.max(0)
    with np.errstate(divide="ignore", invalid="ignore"):
        circle = top + np.log(np.exp(stacked - top).sum(0))
    circle = np.where(np.isfinite(top), circle, -np.inf)
    out[ok] = LOG_2PI - 0.5 * np.log(l2) + mix.log_joint(0.5 * l2 - 1.0) + circle
    return out


def product_weights(cos_t, sin_t, cos_p, sin_p, phi_p, m: int, mix: JointMixture,
                    part: str = "all", cutoff: float = 60.0):
    """Weights of  ∫ dφ K(β·p) g(φ) ≈ Σ_j w_j g(φ_j),  φ_j = 2πj/m (m odd), on rings
    (cos_t, sin_t) of shape (..., R) about an axis, p at polar angle (cos_p, sin_p) and
    azimuth phi_p (shape (...)). Returns (log_scale (..., R), w (..., R, m)): the weights
    are w e^{log_scale}. Terms whose factor e^{-α_k (1 - cos(θ - θ_p))} is below
    e^{-cutoff} of the ring's largest are left out."""
    if m % 2 == 0:
        raise ValueError("product integration needs an odd number of nodes")
    n_max = (m - 1) // 2
    cos_t, sin_t = np.asarray(cos_t, dtype=np.float64), np.asarray(sin_t, dtype=np.float64)
    cos_p, sin_p = np.asarray(cos_p, dtype=np.float64)[..., None], np.asarray(sin_p, dtype=np.float64)[..., None]
    one_minus = np.maximum(1.0 - (cos_t * cos_p + sin_t * sin_p), 0.0)      # 1 - cos(θ - θ_p)
    ss = sin_t * sin_p
    phi = 2.0 * np.pi * np.arange(m) / m
    harmonics = np.cos(np.arange(1, n_max + 1)[:, None] * (np.asarray(phi_p)[..., None, None] - phi))
    ks = list(mix.terms(part))
    logs = np.stack([mix.logc[k] - mix.alpha[k] * one_minus for k in ks])   # (T, ..., R)
    scale = logs.max(0)
    w = np.zeros(cos_t.shape + (m,))
    harmonics = np.broadcast_to(harmonics[..., None, :, :], cos_t.shape + harmonics.shape[-2:])
    # The narrow term's concentration reaches 1/ε², the broad ones' 1/μ: one backward
    # recurrence for each group.
    for group in ([i for i, k in enumerate(ks) if k == 0], [i for i, k in enumerate(ks) if k != 0]):
        picks = []
        for i in group:
            factor = np.exp(logs[i] - scale)
            live = factor > math.exp(-cutoff)
            if np.any(live):
                picks.append((i, live, factor[live]))
        if not picks:
            continue
        kappa = np.concatenate([mix.alpha[ks[i]] * ss[live] for i, live, _ in picks])
        orders = ive_orders(kappa, n_max)
        at = 0
        for i, live, factor in picks:
            o = orders[at:at + factor.size]
            at += factor.size
            core = o[:, :1] + 2.0 * np.einsum("ln,lnm->lm", o[:, 1:], harmonics[live])
            w[live] += factor[:, None] * core
    return scale + math.log(2.0 * np.pi / m), w
