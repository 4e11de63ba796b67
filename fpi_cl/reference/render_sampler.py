"""The guided render sampler in numpy (docs/method.md §6.8): the mirror and oracle of
kernels/guided.clh and guided_render_sample in kernels/render.clh, function for function
and with the same Philox uniforms, so a test can compare the kernel's samples one by one.
The kernel's header has the derivation; in short, for a pixel x_p of a beam (x_S, ω_S),

    contribution = W (ω·n)⁺ 1[S ≤ f S_min(ω)] v M / (L |r| p(s) p(ψ) Π_j q_j(T_{j+1})),

with a forward walk T_1 … T_{M-3} from five-component vMF mixtures aimed at the pixel, a
closure (s, then S = M/v, then ψ on the circle T_{M-2} + ω = r), and W the FPI-RT weight of
the whole path at its world points. The joint weights here are the exact series (the
kernel's are fits to 1e-5), and the media are `Media.sigma_at`, the kernel's own mirror.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
from scipy.special import logsumexp

from fpi_cl.config.scene import arclength_roots
from fpi_cl.model.frame import axis_of, dot, frame_basis
from fpi_cl.model.weights import log_term_coefficients, phase_norm, series_window
from fpi_cl.reference.philox import DrawStream
from fpi_cl.render import guided

LOG_TWO_PI = math.log(2.0 * math.pi)
UNIFORM_SPHERE = 1.0 / (4.0 * math.pi)


def norm(a):
    return np.sqrt(dot(a, a))


def circle_dir(u, e1, e2):
    phi = 2.0 * math.pi * u
    return np.cos(phi)[..., None] * e1 + np.sin(phi)[..., None] * e2


# --- vMF on S² ----------------------------------------------------------------------------

def vmf_norm(kappa):
    kappa = np.asarray(kappa, float)
    tiny = kappa < 1e-6
    k = np.where(tiny, 1.0, kappa)
    return np.where(tiny, UNIFORM_SPHERE, k / (2.0 * math.pi * -np.expm1(-2.0 * k)))


def vmf_pdf(x, mean, kappa, norm_):
    e = x - mean
    return norm_ * np.exp(-0.5 * kappa * dot(e, e))


def vmf_sample(mean, kappa, u_w, u_phi):
    tiny = kappa < 1e-6
    k = np.where(tiny, 1.0, kappa)
    one_minus = -np.log(u_w + (1.0 - u_w) * np.exp(-2.0 * k)) / k
    one_minus = np.clip(np.where(tiny, 2.0 * (1.0 - u_w), one_minus), 0.0, 2.0)
    sin_t = np.sqrt(one_minus * (2.0 - one_minus))
    e1, e2 = frame_basis(mean)
    x = sin_t[:, None] * circle_dir(u_phi, e1, e2) + (1.0 - one_minus)[:, None] * mean
    return x / norm(x)[:, None]


# --- the walk -----------------------------------------------------------------------------

@dataclass
class GuideFrame:
    dhat: np.ndarray        # D̂ (3,)
    length: float           # L
    kappa0: float
    kappa1: float
    eps2: float
    xs: np.ndarray          # the emitter
    ds0: float              # L / (M − 2)
    lambda_per_sigma_b: float
    sigma: Callable         # world points -> (σ_a, σ_b)
    share: guided.ShareTable
    straight_late: float    # straight_late_share(D̂·n, κ_0)

    @property
    def uniform_share(self) -> float:
        return defensive_uniform_share(self.kappa0)


def defensive_uniform_share(kappa0: float) -> float:
    g = guided.knobs()
    back = math.exp(-kappa0)
    return g["DEFENSIVE_UNIFORM"] + g["DEFENSIVE_FLAT"] * back / (1.0 + back)


def broad_share_at(gf: GuideFrame, x):
    """(broad share, λ) at the walk's point x."""
    _, sb = gf.sigma(gf.xs + gf.ds0 * x)
    lam = sb * gf.ds0 * gf.lambda_per_sigma_b
    return gf.share.at(lam), lam


def aim_direction(x, dhat, left):
    along = x @ dhat
    perp = x - along[:, None] * dhat
    p2 = dot(perp, perp)
    reach = p2 < left * left
    v = along + np.sqrt(np.maximum(left * left - p2, 0.0))
    d = np.where(reach[:, None], v[:, None] * dhat - x, -perp)
    return axis_of(d, norm(d))


@dataclass
class GuideStep:
    mean0: np.ndarray
    mean1: np.ndarray
    kappa0: np.ndarray
    kappa1: np.ndarray
    kappa2: np.ndarray
    share0: np.ndarray
    share1: np.ndarray
    share2: np.ndarray
    straight: float         # straight_share: the untilted narrow vMF(T, κ_0)'s share


def straight_late_share(ray_cos: float, kappa0: float) -> float:
    g = guided.knobs()
    return ((g["STRAIGHT_LATE"] + g["STRAIGHT_GRAZING"] * (1.0 - max(ray_cos, 0.0)))
            * -math.expm1(-kappa0 / g["STRAIGHT_KAPPA"]))


def straight_share(gf: GuideFrame, left: float) -> float:
    return guided.knobs()["DEFENSIVE_NARROW"] + gf.straight_late * min(1.0, 3.0 / left)


def guide_step(gf: GuideFrame, x, t, d, left: float) -> GuideStep:
    g = guided.knobs()
    delta = 2.0 * np.arcsin(np.minimum(0.5 * norm(t - d), 1.0))
    ratio2 = (delta / (3.0 * math.sqrt(gf.eps2 * left))) ** 2
    f = min(0.9, 3.0 * g["DRIFT"] / left)
    eta = gf.kappa0 * f / (1.0 - f) / (1.0 + g["TILT_FADE"] * ratio2)
    aim = min(gf.kappa0, g["AIM_GAIN"] * 3.0 * gf.kappa0 / left)
    v0 = gf.kappa0 * t + eta[:, None] * d
    v1 = gf.kappa1 * t + aim * d
    k0, k1 = norm(v0), norm(v1)
    natural, lam = broad_share_at(gf, x)
    want = g["BROAD_FLOOR"] * np.minimum(ratio2, 1.0) / left
    broad = np.minimum(np.maximum(natural, want), g["BROAD_MAX"])
    straight = straight_share(gf, left)
    kept = 1.0 - straight - g["DEFENSIVE_BROAD"] - gf.uniform_share
    with np.errstate(divide="ignore", invalid="ignore"):
        mean_k = np.where(lam > 1e-6, lam / -np.expm1(-lam), 1.0)
    k2 = 1.0 / (gf.eps2 + mean_k * (1.0 / gf.kappa1 - gf.eps2))
    share2 = kept * g["BROAD_NATURAL"] * np.minimum(natural, broad)
    return GuideStep(axis_of(v0, k0), axis_of(v1, k1), k0, k1, k2, kept * (1.0 - broad),
                     kept * broad - share2, share2, straight)


def guide_step_sample(gf: GuideFrame, st: GuideStep, t, u_c, u_w, u_phi):
    g = guided.knobs()
    c0 = st.share0
    c1 = c0 + st.share1
    c2 = c1 + st.share2
    c3 = c2 + st.straight
    c4 = c3 + g["DEFENSIVE_BROAD"]
    k0, k1, k2, k3, k4 = u_c <= c0, u_c <= c1, u_c <= c2, u_c <= c3, u_c <= c4
    mean = np.where(k1[:, None], np.where(k0[:, None], st.mean0, st.mean1), t)
    kappa = np.select([k0, k1, k2, k3, k4], [st.kappa0, st.kappa1, st.kappa2, gf.kappa0, gf.kappa1], 0.0)
    return vmf_sample(mean, kappa, u_w, u_phi)


def guide_step_log_pdf(gf: GuideFrame, st: GuideStep, t, x):
    g = guided.knobs()
    p = (st.share0 * vmf_pdf(x, st.mean0, st.kappa0, vmf_norm(st.kappa0))
         + st.share1 * vmf_pdf(x, st.mean1, st.kappa1, vmf_norm(st.kappa1))
         + st.share2 * vmf_pdf(x, t, st.kappa2, vmf_norm(st.kappa2))
         + st.straight * vmf_pdf(x, t, gf.kappa0, vmf_norm(gf.kappa0))
         + g["DEFENSIVE_BROAD"] * vmf_pdf(x, t, gf.kappa1, vmf_norm(gf.kappa1))
         + gf.uniform_share * UNIFORM_SPHERE)
    return np.log(p)


# --- the closure --------------------------------------------------------------------------

def closure_uniform_share(kappa0: float) -> float:
    g = guided.knobs()
    back = math.exp(-kappa0)
    return g["CLOSE_UNIFORM"] + g["DEFENSIVE_FLAT"] * back / (1.0 + back)


def closure_u_sample(width, rate, uniform, u_c, u_v):
    trunc = -np.expm1(-rate * width)
    u = np.where(u_c <= uniform, u_v * width, -np.log1p(-u_v * trunc) / rate)
    return np.clip(u, 0.0, width)


def closure_u_log_pdf(u, width, rate, uniform):
    w = uniform
    trunc = -np.expm1(-rate * width)
    return np.log(w / width + (1.0 - w) * rate * np.exp(-rate * u) / trunc)


def wrapped_cauchy_rho(kappa):
    y = 2.0 * np.sqrt(kappa) / (1.0 + np.sqrt(1.0 + 4.0 * kappa))
    return y * y


def wrapped_cauchy_pdf(dpsi, rho):
    h = np.sin(0.5 * dpsi)
    one = 1.0 - rho
    return (1.0 - rho * rho) / (2.0 * math.pi * (one * one + 4.0 * rho * h * h))


def psi_sample(rho0, rho1, u_c, u_v):
    g = guided.knobs()
    rho = np.where(u_c <= g["PSI_UNIFORM"], 0.0,
                   np.where(u_c <= g["PSI_UNIFORM"] + g["PSI_BROAD"], rho1, rho0))
    return 2.0 * np.arctan((1.0 - rho) / (1.0 + rho) * np.tan(math.pi * (u_v - 0.5)))


def psi_log_pdf(dpsi, rho0, rho1):
    g = guided.knobs()
    narrow = 1.0 - g["PSI_UNIFORM"] - g["PSI_BROAD"]
    return np.log(narrow * wrapped_cauchy_pdf(dpsi, rho0) + g["PSI_BROAD"] * wrapped_cauchy_pdf(dpsi, rho1)
                  + g["PSI_UNIFORM"] / (2.0 * math.pi))


# --- the target ---------------------------------------------------------------------------

def log_joint_weight(t, lam, mu, eps):
    """log K_λ(t) = log Σ_k λ^k/k! (2π a_k)^{-3/2} e^{−t/(2 a_k)} per element (exact series;
    λ and t arrays of one shape)."""
    t = np.asarray(t, float)
    lam = np.broadcast_to(np.asarray(lam, float), t.shape)
    k = series_window(float(lam.max()) if lam.size else 0.0)
    coef, a = log_term_coefficients(k, None, mu, eps)        # λ^k per element, below
    with np.errstate(divide="ignore", invalid="ignore"):
        kl = np.where(k > 0, k * np.log(lam[..., None]), 0.0)
    return logsumexp(kl + coef - t[..., None] / (2.0 * a), axis=-1)


@dataclass
class Scene:
    """One render's beam, plane and medium, as the kernel's Scene and media see them."""
    segments: int
    xs: np.ndarray
    ws: np.ndarray
    normal: np.ndarray
    span_factor: float
    mu: float
    eps: float
    sigma: Callable                 # world points (..., 3) -> (σ_a, σ_b)
    share: guided.ShareTable
    irradiance: bool = True
    unit_weight: bool = False
    weight: str = "fpi-rt"
    background_sigma_b: float = 0.0

    @classmethod
    def from_config(cls, config, lambda_max: float, media=None, unit_weight: bool = False) -> "Scene":
        """`lambda_max`: the renderer's (its broad-share table spans [0, λ_max])."""
        m = config.medium
        if media is None:
            def sigma(p):
                shape = np.shape(p)[:-1]
                return np.full(shape, m.sigma_a), np.full(shape, m.sigma_b)
        else:
            sigma = media.sigma_at
        n = np.asarray(config.receiver.normal, float)
        share = guided.scene_constants(config, lambda_max)["share"]
        return cls(config.segments, np.asarray(config.emitter.position, float),
                   np.asarray(config.emitter.direction, float), n / np.linalg.norm(n),
                   config.arclength.max_factor - 1.0, m.mu, m.epsilon, sigma,
                   share, config.receiver.integrate == "irradiance",
                   unit_weight, config.weight, m.sigma_b)


class RenderSink:
    """The kernel's RenderSink: weighs joint j at x_{j+1} and the segment ending there."""

    def __init__(self, scene: Scene, ds):
        self.scene, self.ds = scene, ds
        self.pos = scene.xs + ds[:, None] * scene.ws
        self.prev = np.broadcast_to(scene.ws, self.pos.shape)
        self.lambda_per_sigma = ds * phase_norm(scene.mu)
        self.log_weight = np.zeros(ds.shape)

    def weigh_point(self, nxt):
        if self.scene.unit_weight:
            return
        sa, sb = self.scene.sigma(self.pos)
        turn = nxt - self.prev
        t = dot(turn, turn)
        if self.scene.weight == "fpi-sw":      # −α t/2, α = 1/(σ_b μ Δs)
            joint = -t / (2.0 * np.maximum(sb, 1e-300) * self.scene.mu * self.ds)
        else:
            joint = log_joint_weight(t, sb * self.lambda_per_sigma, self.scene.mu, self.scene.eps)
        self.log_weight += joint - (sa + sb) * self.ds

    def step(self, nxt):
        self.weigh_point(nxt)
        self.pos = self.pos + self.ds[:, None] * nxt
        self.prev = nxt

    def last_segment(self, xr):
        if not self.scene.unit_weight:
            sa, sb = self.scene.sigma(np.broadcast_to(xr, self.pos.shape))
            self.log_weight -= (sa + sb) * self.ds


def guided_walk(draws, gf: GuideFrame, ws, n: int, segments: int, sink: Optional[RenderSink]):
    """P, T_{M-3}, Σ log q_j (0 with a sink, which then gets the steps)."""
    t = np.broadcast_to(ws, (n, 3)).copy()
    x = t.copy()
    log_q = np.zeros(n)
    for j in range(segments - 3):
        left = float(segments - 1 - j)
        d = aim_direction(x, gf.dhat, left)
        st = guide_step(gf, x, t, d, left)
        u_c, u_w, u_phi = draws.next(), draws.next(), draws.next()
        nxt = guide_step_sample(gf, st, t, u_c, u_w, u_phi)
        if sink is not None:
            sink.step(nxt)
        else:
            log_q += guide_step_log_pdf(gf, st, t, nxt)
        x = x + nxt
        t = nxt
    return x, t, log_q


def guided_render_sample(scene: Scene, xr, first: int, count: int, seed: int, pixel: int,
                         precision: str = "double") -> dict:
    """Samples first … first+count−1 of `pixel` at receiver point xr: ω, S, S_min and the
    log contribution (−inf for 0), as the kernel's render_samples writes them."""
    m = scene.segments
    idx = np.arange(first, first + count, dtype=np.uint64)
    xr = np.asarray(xr, float)
    dvec = xr - scene.xs
    length = float(np.linalg.norm(dvec))
    eps2 = scene.eps ** 2
    if scene.weight == "fpi-sw":            # the walk's narrow term is vMF(α) at the background
        eps2 = scene.background_sigma_b * scene.mu * length / (m - 2.0)
    gf = GuideFrame(dvec / length, length, 1.0 / eps2, 1.0 / (eps2 + scene.mu), eps2, scene.xs,
                    length / (m - 2.0), phase_norm(scene.mu), scene.sigma, scene.share,
                    straight_late_share(float(dvec @ scene.normal) / length, 1.0 / eps2))
    draws = DrawStream(idx, seed, pixel, precision)
    p, t_last, log_q = guided_walk(draws, gf, scene.ws, count, m, None)   # then the closure's

    p_par = p @ gf.dhat
    p_perp = p - p_par[:, None] * gf.dhat
    p2 = dot(p_perp, p_perp)
    h = np.sqrt(np.maximum(4.0 - p2, 0.0))
    s_lo = np.maximum(-h, -p_par)
    ok = (p2 < 4.0) & (s_lo < h)
    width = np.where(ok, h - s_lo, 1.0)
    rate = np.maximum(h / gf.eps2, 1e-300)
    u_sc, u_sv, u_pc, u_pv = draws.next(), draws.next(), draws.next(), draws.next()
    close_uniform = closure_uniform_share(gf.kappa0)
    u = closure_u_sample(width, rate, close_uniform, u_sc, u_sv)
    log_ps = closure_u_log_pdf(u, width, rate, close_uniform)
    s_c = h - u
    v = (s_c + p_par) / length
    ok &= v > 0.0
    v = np.where(ok, v, 1.0)
    ds = 1.0 / v
    r = s_c[:, None] * gf.dhat - p_perp
    rn = np.maximum(norm(r), 1e-300)
    rhat = r / rn[:, None]
    cos_a = np.minimum(0.5 * rn, 1.0)
    sin_a = 0.5 * np.sqrt(np.clip(u * (h + s_c), 0.0, 4.0))
    e1, e2 = frame_basis(rhat)
    b1, b2 = dot(t_last, e1), dot(t_last, e2)
    bb = sin_a * np.sqrt(b1 * b1 + b2 * b2)
    rho0, rho1 = wrapped_cauchy_rho(bb * gf.kappa0), wrapped_cauchy_rho(bb * gf.kappa1)
    dpsi = psi_sample(rho0, rho1, u_pc, u_pv)
    log_pp = psi_log_pdf(dpsi, rho0, rho1)
    psi = np.arctan2(b2, b1) + dpsi
    ring = np.cos(psi)[:, None] * e1 + np.sin(psi)[:, None] * e2
    t_pen = cos_a[:, None] * rhat + sin_a[:, None] * ring
    omega = cos_a[:, None] * rhat - sin_a[:, None] * ring
    cos_t = omega @ scene.normal
    with np.errstate(divide="ignore", invalid="ignore"):
        s_min, _ = arclength_roots(scene.xs, scene.ws, xr, omega, m)
    ok &= (cos_t > 0.0) & (m * ds <= (1.0 + scene.span_factor) * s_min)

    sink = RenderSink(scene, np.where(ok, ds, 1.0))   # no weights for lanes that do not count
    guided_walk(DrawStream(idx, seed, pixel, precision), gf, scene.ws, count, m, sink)
    sink.step(t_pen)
    sink.weigh_point(omega)
    sink.last_segment(xr)
    log_dir = np.log(np.where(cos_t > 0.0, cos_t, 1.0)) if scene.irradiance else -LOG_TWO_PI
    with np.errstate(divide="ignore", invalid="ignore"):
        lc = (sink.log_weight - log_q - log_ps - log_pp + np.log(v) + math.log(m) - math.log(length)
              - np.log(rn) + log_dir)
    return {"omega": omega, "s": m * ds, "s_min": s_min, "log_contribution": np.where(ok, lc, -np.inf),
            # the factors, for studies of where a pixel's variance comes from
            "log_weight": sink.log_weight, "log_q": log_q, "log_p_s": log_ps, "log_p_psi": log_pp,
            "log_jacobian": np.log(v) + math.log(m) - math.log(length) - np.log(rn)}


# --- summaries ----------------------------------------------------------------------------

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
