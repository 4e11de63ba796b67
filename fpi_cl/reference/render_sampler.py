"""A weight-aware sampler for one render pixel (docs/method.md §6.8): the numpy design and
oracle of the kernel to come. The render kernel does not use it yet; tests check it against
the random-flight quadrature and today's render, and `python -m fpi_cl.studies.render_sampler`
measures it against today's sampler.

The pixel integral (eq. 6.1, irradiance, homogeneous medium) written on tangents:

    E(x_p) = ∫ dS ∫ ∏_{i=1}^{M-1} dΩ(T_i) δ³(D − Δs Σ_{i=0}^{M-1} T_i) W(T) (ω·n)⁺ 1[S ≤ f S_min(ω)],

with T_0 = ω_S, T_{M-1} = ω, Δs = S/M, D = x_p − x_S, and
W = e^{−σ_t S} ∏_{j=0}^{M-2} K_λ(|T_{j+1} − T_j|²),  λ = σ_b Δs N_p (§3.1).
(The Δs^{-3} of G_M and the δ³ in units of Δs combine into this δ³ in physical units.)

Sampler ("guided forward walk + (s, ψ) closure"):

1. Forward walk T_1 … T_{M-3}: step j draws T_{j+1} from a finite vMF mixture
       q_j(T') = (1−δ) Σ_k π_k vMF(T'; V_k/|V_k|, |V_k|) + δ Σ_k (m_k/Z_0) vMF(T'; T_j, κ_k),
       V_k = κ_k T_j + η_k d_j,  κ_k = 1/a_k,
   i.e. each Gaussian term of the FPI-RT kernel (exactly a vMF of concentration 1/a_k on the
   sphere, mass m_k) tilted by exp(η_k d_j·T') towards an aim direction d_j: from the current
   point to the point of the emitter→pixel ray that the remaining steps can reach. A tilted
   vMF is again a vMF. δ is a defensive share of the untilted kernel (without it the weights'
   variance is infinite). Every q_j is evaluated as the full mixture; the aim, tilts and
   shares depend only on the past, so the estimator stays unbiased (sequential importance
   sampling). Options() with drift = aim_conc = broad_floor = 0 is the plain kernel walk.
2. Closure: with P = Σ_{i=0}^{M-3} T_i (units of Δs) the remaining condition is
       T_{M-2} + ω = r(v) = v D − P,   v = 1/Δs = M/S,
   two unit vectors with a given sum: |r| ≤ 2, a circle. Write P = P_∥ D̂ + P_⊥,
   s = v L − P_∥ ∈ [−h, h], h = sqrt(4 − |P_⊥|²); then r = s D̂ − P_⊥, and the last joint's
   turn t = |ω − T_{M-2}|² = 4 − |r|² = h² − s² depends on s only. s is drawn from a
   defensive mixture of a uniform on [s_lo, h] and a truncated exponential in u = h − s
   (rate h/ε², the narrow term's shape near t = 0); then ψ on the circle from the mixture of
   von Mises laws that is exactly ∝ K_λ(S)(T_{M-3}·T_{M-2}(ψ)) (T_{M-3}·T_{M-2}(ψ) =
   A + B cos(ψ − ψ0), so each term integrates to 2π e^{(A−1+B)/a_k} I0e(B/a_k)).
   The change of variables:  dS = M/(v² L) ds,  δ³ → v³,  dμ_2^r = dψ/|r|.

   contribution = W (ω·n)⁺ 1[S ≤ f S_min(ω)] · v³ · M/(v²L) / (|r| p(s) p(ψ|s) ∏_j q_j(T_{j+1})).

Random numbers come from numpy's Generator here; the kernel will draw them from Philox.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.special import gammaln, i0e, logsumexp

from fpi_cl.model.frame import dot, frame_basis as frame   # Duff et al. (2017) basis
from fpi_cl.model.weights import phase_norm

LOG2PI = math.log(2.0 * math.pi)


# ----------------------------------------------------------------------------------------
# vector helpers

def norm(a):
    return np.sqrt(dot(a, a))


def vmf_log_norm(r):
    """log C(r) of the vMF density C(r) exp(r (μ·x − 1)) on S²: log(r / (2π (1 − e^{−2r})))."""
    r = np.asarray(r, float)
    small = r < 1e-8
    rs = np.where(small, 1.0, r)
    val = np.log(rs) - LOG2PI - np.log(-np.expm1(-2.0 * rs))
    return np.where(small, -math.log(4.0 * math.pi), val)


def vmf_sample(rng, mean, conc):
    """Rows of vMF(mean, conc) draws (Wood 1994 in 3-D: w = 1 + log(u + (1−u)e^{−2κ})/κ)."""
    n = mean.shape[0]
    u = rng.random(n)
    cs = np.maximum(conc, 1e-12)
    w = 1.0 + np.log(u + (1.0 - u) * np.exp(-2.0 * cs)) / cs
    w = np.where(conc < 1e-8, 2.0 * u - 1.0, w)
    w = np.clip(w, -1.0, 1.0)
    phi = 2.0 * math.pi * rng.random(n)
    e1, e2 = frame(mean)
    st = np.sqrt(np.maximum(0.0, 1.0 - w * w))
    out = w[:, None] * mean + st[:, None] * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
    return out / norm(out)[:, None]


# ----------------------------------------------------------------------------------------
# the FPI-RT joint kernel as a vMF mixture

@dataclass
class Kernel:
    """K_λ(t) = Σ_k g_k e^{−t/(2a_k)},  g_k = λ^k/k! (2π a_k)^{−3/2},  a_k = ε² + kμ, t = |T'−T|².
    λ may be an array (one per sample): coefficients broadcast as (..., k)."""
    mu: float
    eps: float
    kmax: int

    def __post_init__(self):
        self.k = np.arange(self.kmax + 1, dtype=float)
        self.a = self.eps ** 2 + self.k * self.mu
        self.kappa = 1.0 / self.a

    @staticmethod
    def terms_for(lam_max):
        return int(lam_max + 15.0 * math.sqrt(lam_max + 1.0) + 40.0)

    def log_g(self, lam):
        """log g_k, shape lam.shape + (K,)."""
        lam = np.asarray(lam, float)[..., None]
        with np.errstate(divide="ignore", invalid="ignore"):
            kl = np.where(self.k > 0, self.k * np.log(lam), 0.0)
        return kl - gammaln(self.k + 1.0) - 1.5 * np.log(2.0 * math.pi * self.a)

    def log_mass(self, lam):
        """log of ∫_{S²} g_k e^{κ_k(c−1)} dΩ = log g_k + log(2π a_k (1 − e^{−2/a_k}))."""
        return self.log_g(lam) + np.log(2.0 * math.pi * self.a * -np.expm1(-2.0 * self.kappa))

    def log_K(self, t, lam):
        """log K_λ(t); t (...,), lam broadcastable to t."""
        t = np.asarray(t, float)
        lam = np.broadcast_to(np.asarray(lam, float), t.shape)
        return logsumexp(self.log_g(lam) - t[..., None] * (0.5 * self.kappa), axis=-1)


# ----------------------------------------------------------------------------------------
# the scene of one pixel

@dataclass
class Pixel:
    segments: int
    xs: np.ndarray
    ws: np.ndarray
    xp: np.ndarray
    normal: np.ndarray
    max_factor: float = 4.0
    sigma_a: float = 0.04
    sigma_b: float = 0.1
    mu: float = 1.0
    eps: float = 0.075

    def __post_init__(self):
        self.xs, self.ws, self.xp, self.normal = (np.asarray(v, float) for v in
                                                   (self.xs, self.ws, self.xp, self.normal))
        self.D = self.xp - self.xs
        self.L = float(norm(self.D))
        self.Dhat = self.D / self.L
        self.np_ = phase_norm(self.mu)
        self.sigma_t = self.sigma_a + self.sigma_b

    def lam(self, S):
        return self.sigma_b * (np.asarray(S) / self.segments) * self.np_

    def s_min(self, omega):
        """S_min(ω): positive root of eq. 6.2 (as fpi_cl.config.scene.arclength_roots)."""
        m, n = float(self.segments), float(self.segments - 2)
        w = self.ws + omega
        a = dot(w, w) - n * n
        b = -2.0 * m * dot(w, self.D)
        c = m * m * dot(self.D, self.D)
        root = np.sqrt(np.maximum(b * b - 4.0 * a * c, 0.0))
        q = -0.5 * (b + np.copysign(root, b))
        with np.errstate(divide="ignore", invalid="ignore"):
            r1, r2 = q / a, c / q
        return np.maximum(r1, r2)


@dataclass
class Options:
    """Knobs of the proposal (none affects unbiasedness)."""
    lam0_factor: float = 1.0     # walk kernel λ0 = σ_b (L/M) N_p · factor
    drift: float = 0.0           # narrow term's bridge drift: turns a fraction drift·3/m of the aim error
    aim_conc: float = 0.0        # broad terms tilted by η_b = aim_conc towards d (0: untilted)
    broad_floor: float = 0.0     # extra probability of a broad term when the aim error is large
    s_uniform: float = 0.1       # defensive uniform weight of the s proposal
    defensive: float = 0.05      # share of each step drawn from the untilted kernel (tails)
    unit_weight: bool = False    # W ≡ 1 (the random-flight check)


# ----------------------------------------------------------------------------------------
# forward walk

def aim_direction(X, Dhat, steps_left):
    """Unit direction from X (units of Δs) to the point of the ray {v D̂, v>0} at distance
    steps_left (straight there in the remaining steps); towards the ray if it is out of reach."""
    xpar = X @ Dhat
    xperp = X - xpar[:, None] * Dhat
    p = norm(xperp)
    reach = p < steps_left
    v = xpar + np.sqrt(np.maximum(steps_left ** 2 - p * p, 0.0))
    d = v[:, None] * Dhat - X
    d_far = -xperp
    d = np.where(reach[:, None], d, d_far)
    return d / np.maximum(norm(d), 1e-300)[:, None]


@dataclass
class StepMixture:
    """One walk step's proposal: per row, log shares g (n, K'), mean directions (n, K', 3)
    and concentrations (n, K') of its vMF components."""
    log_share: np.ndarray
    mean: np.ndarray
    conc: np.ndarray

    def log_pdf(self, x):
        """log q(x) per row, x (n, 3) unit vectors (w.r.t. solid angle)."""
        c = np.einsum("nki,ni->nk", self.mean, x)
        return logsumexp(self.log_share + vmf_log_norm(self.conc) + self.conc * (c - 1.0), axis=1)

    def sample(self, rng):
        n, count = self.log_share.shape
        cum = np.cumsum(np.exp(self.log_share), axis=1)
        k = np.minimum((rng.random(n)[:, None] > cum).sum(axis=1), count - 1)
        idx = np.arange(n)
        return vmf_sample(rng, self.mean[idx, k], self.conc[idx, k])


def step_mixture(kern, log_mass0, T, d, m_left, opt) -> StepMixture:
    """The proposal of the step after tangent T, aimed along d with m_left tangents to come."""
    n = T.shape[0]
    K = kern.kmax + 1
    kap = kern.kappa
    # component probabilities: the untilted term masses, broad share raised when the aim is off
    logpi = np.broadcast_to(log_mass0 - logsumexp(log_mass0), (n, K)).copy()
    if opt.broad_floor > 0.0:
        cosd = np.clip(dot(T, d), -1.0, 1.0)
        delta = np.arccos(cosd)
        reach = kern.eps * math.sqrt(max(m_left, 1.0))      # what narrow jitter turns in m_left steps
        want = opt.broad_floor * np.clip((delta / (3.0 * reach)) ** 2, 0.0, 1.0) / max(m_left, 1.0)
        pb_nat = -np.expm1(logpi[:, 0])
        pb = np.maximum(pb_nat, want)
        logpi[:, 1:] += (np.log(pb) - np.log(pb_nat))[:, None]
        logpi[:, 0] = np.log1p(-pb)
    # tilts: narrow term turns a fraction f of the aim error, broad terms aim at d
    f = np.clip(opt.drift * 3.0 / max(m_left, 1.0), 0.0, 0.9)
    eta = np.empty(K)
    eta[0] = kap[0] * f / (1.0 - f)
    eta[1:] = opt.aim_conc
    V = kap[None, :, None] * T[:, None, :] + eta[None, :, None] * d[:, None, :]     # (n, K, 3)
    g = logpi - logsumexp(logpi, axis=1, keepdims=True)
    if opt.defensive > 0.0 and (opt.drift > 0.0 or opt.aim_conc > 0.0 or opt.broad_floor > 0.0):
        # defensive share: the untilted kernel itself, weight `defensive`
        V = np.concatenate([V, kap[None, :, None] * T[:, None, :]], axis=1)
        g0 = np.broadcast_to(log_mass0 - logsumexp(log_mass0), (n, K))
        g = np.concatenate([g + math.log1p(-opt.defensive), g0 + math.log(opt.defensive)], axis=1)
    R = norm(V)
    mean = V / np.maximum(R, 1e-300)[..., None]
    return StepMixture(g, mean, R)


def walk_step(rng, kern, log_mass0, T, d, m_left, opt):
    """Draw T' from the step mixture and return (T', log q(T'))."""
    mix = step_mixture(kern, log_mass0, T, d, m_left, opt)
    Tn = mix.sample(rng)
    return Tn, mix.log_pdf(Tn)


def psi_log_weights(kern, lam, A, B):
    """The ψ mixture of the closure: (log of each von Mises term's share (n, K), log I (n,),
    concentrations (n, K)); p(ψ) = K_λ(2(1 − A − B cos(ψ − ψ0))) / I exactly."""
    lg = kern.log_g(lam)
    conc = B[:, None] * kern.kappa[None, :]
    log_int = lg + (A - 1.0 + B)[:, None] * kern.kappa[None, :] + LOG2PI + np.log(i0e(conc))
    log_I = logsumexp(log_int, axis=1)
    return log_int - log_I[:, None], log_I, conc


def psi_sample(rng, log_share, conc):
    """ψ − ψ0 from the von Mises mixture of psi_log_weights, in (−π, π]."""
    n, count = log_share.shape
    k = np.minimum((rng.random(n)[:, None] > np.cumsum(np.exp(log_share), axis=1)).sum(axis=1), count - 1)
    ck = conc[np.arange(n), k]
    return np.where(ck > 1e-8, rng.vonmises(0.0, np.maximum(ck, 1e-8)), rng.uniform(-np.pi, np.pi, n))


def psi_log_pdf(kern, lam, A, B, dpsi, log_I):
    """log p(ψ) of psi_sample: log K_λ(2(1 − A − B cos(ψ − ψ0))) − log I."""
    return kern.log_K(2.0 * (1.0 - (A + B * np.cos(dpsi))), lam) - log_I


def s_sample(rng, width, rate, uniform_share):
    """u = h − s on [0, width]: uniform with weight `uniform_share`, else the truncated
    exponential of `rate` (by inversion)."""
    n = np.shape(width)[0]
    pick_u = rng.random(n) < uniform_share
    u1 = rng.random(n)
    trunc = -np.expm1(-rate * width)
    u = np.where(pick_u, u1 * width, -np.log1p(-u1 * trunc) / rate)
    return np.clip(u, 0.0, width)


def s_log_pdf(u, width, rate, uniform_share):
    """log p(s) of the closure's s = h − u: uniform on [0, width] in u with weight
    `uniform_share`, else the exponential of `rate` truncated to it."""
    trunc = -np.expm1(-rate * width)
    return np.log(uniform_share / width + (1.0 - uniform_share) * rate * np.exp(-rate * u) / trunc)


# ----------------------------------------------------------------------------------------
# the estimator

def sample_pixel(px: Pixel, n: int, rng, opt: Options = Options(), return_paths=False):
    """n samples of the pixel estimator: (log contributions (−inf for 0), diagnostics)."""
    M = px.segments
    lam0 = px.sigma_b * (px.L / M) * px.np_ * opt.lam0_factor
    # enough terms for the λ of every S the closure can pick (S ≤ f S_min ≤ f·M L/(M−4))
    lam_max = px.sigma_b * px.max_factor * px.L / (M - 4) * px.np_
    kern = Kernel(px.mu, px.eps, Kernel.terms_for(max(lam0, lam_max)))
    log_mass0 = kern.log_mass(lam0)
    T = np.broadcast_to(px.ws, (n, 3)).copy()
    X = T.copy()                    # position after the tangents so far (units of Δs, from x_S)
    tangents = [T]
    logq = np.zeros(n)
    for j in range(M - 3):          # draws T_1 … T_{M-3}
        m_left = float(M - 1 - j)    # tangents T_{j+1} … T_{M-1} still to come
        d = aim_direction(X, px.Dhat, m_left)
        T, lq = walk_step(rng, kern, log_mass0, T, d, m_left, opt)
        logq += lq
        X = X + T
        tangents.append(T)
    P, Ta = X, T

    # --- closure over (s, ψ) -------------------------------------------------------------
    Ppar = P @ px.Dhat
    Pperp = P - Ppar[:, None] * px.Dhat
    p2 = dot(Pperp, Pperp)
    ok = p2 < 4.0
    h = np.sqrt(np.maximum(4.0 - p2, 0.0))
    s_lo = np.maximum(-h, -Ppar + 1e-12)
    ok &= s_lo < h
    width = np.where(ok, h - s_lo, 1.0)
    rate = np.maximum(h / px.eps ** 2, 1e-12)
    # draw s: defensive uniform or truncated exponential in u = h − s on [0, width]
    w_u = opt.s_uniform
    u = s_sample(rng, width, rate, w_u)
    s = h - u
    log_ps = s_log_pdf(u, width, rate, w_u)
    v = (s + Ppar) / px.L
    ok &= v > 0
    v = np.where(ok, v, 1.0)
    S = M / v
    lam = px.lam(S)
    t_last = u * (h + s)                       # 4 − |r|² = (h − s)(h + s), no cancellation
    r = s[:, None] * px.Dhat - Pperp
    rn = np.maximum(norm(r), 1e-300)
    rhat = r / rn[:, None]
    cos_a = np.clip(rn / 2.0, 0.0, 1.0)
    sin_a = np.sqrt(np.clip(t_last, 0.0, 4.0)) / 2.0
    e1, e2 = frame(rhat)
    A = cos_a * dot(Ta, rhat)
    b1, b2 = dot(Ta, e1), dot(Ta, e2)
    B = sin_a * np.sqrt(b1 * b1 + b2 * b2)
    psi0 = np.arctan2(b2, b1)
    # ψ ~ Σ_k w_k vM(ψ0, B/a_k), w_k ∝ ∫ g_k(λ(S)) e^{(c(ψ)−1)/a_k} dψ  (exactly ∝ K(c(ψ)))
    log_share, log_I, conc = psi_log_weights(kern, lam, A, B)
    dpsi = psi_sample(rng, log_share, conc)
    psi = psi0 + dpsi
    cdir = np.cos(psi)[:, None] * e1 + np.sin(psi)[:, None] * e2
    Tb = cos_a[:, None] * rhat + sin_a[:, None] * cdir              # T_{M-2}
    omega = cos_a[:, None] * rhat - sin_a[:, None] * cdir           # T_{M-1} = ω
    c_psi = A + B * np.cos(dpsi)
    # log p(ψ) = log K_λ(S)(c(ψ)) − log I  (von Mises mixture normalised by construction)
    log_Kpen = kern.log_K(2.0 * (1.0 - c_psi), lam)
    log_ppsi = log_Kpen - log_I
    cos_th = omega @ px.normal
    ok &= cos_th > 0
    ok &= S <= px.max_factor * px.s_min(omega)

    # --- target weight ----------------------------------------------------------------
    if opt.unit_weight:
        logW = np.zeros(n)
    else:
        tang = np.stack(tangents[:-1] + [Ta], axis=1)                 # T_0 … T_{M-3}
        tj = dot(np.diff(tang, axis=1), np.diff(tang, axis=1))        # joints 0 … M-4
        logW = (-px.sigma_t * S + kern.log_K(tj, lam[:, None]).sum(axis=1)
                + log_Kpen + kern.log_K(t_last, lam))
    with np.errstate(divide="ignore", invalid="ignore"):
        logc = (logW - logq + 3.0 * np.log(v) + math.log(M) - 2.0 * np.log(v) - math.log(px.L)
                - log_ps - np.log(rn) - log_ppsi + np.log(np.where(cos_th > 0, cos_th, 1.0)))
    logc = np.where(ok, logc, -np.inf)
    diag = {"feasible": float(np.mean(p2 < 4.0)), "S": S, "omega": omega}
    if return_paths:
        diag["tangents"] = np.stack(tangents[:-1] + [Ta, Tb, omega], axis=1)
    return logc, diag


# ----------------------------------------------------------------------------------------
# summaries

def summarise(logc):
    """(mean, relative standard error, ESS) of samples given by their log contributions."""
    logc = np.asarray(logc, float)
    n = logc.size
    fin = np.isfinite(logc)
    if not fin.any():
        return 0.0, math.inf, 0.0
    mx = logc[fin].max()
    w = np.where(fin, np.exp(logc - mx), 0.0)
    s1, s2 = w.sum(), (w * w).sum()
    mean = s1 / n
    var = (s2 / n - mean * mean) / (n - 1)
    return math.exp(mx) * mean, math.sqrt(max(var, 0.0)) / mean, s1 * s1 / s2


def run_pixel(px, n, seed=1, opt=Options(), chunk=20000):
    """All n samples' log contributions, in chunks (memory)."""
    rng = np.random.default_rng(seed)
    out = []
    for s in range(0, n, chunk):
        lc, _ = sample_pixel(px, min(chunk, n - s), rng, opt)
        out.append(lc)
    return np.concatenate(out)
