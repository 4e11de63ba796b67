"""The guided render sampler's host side (kernels/guided.clh, docs/method.md §6.8): its
knobs, read from the kernel header so that the numpy mirror uses the very same numbers,
and the per-scene constants the kernel takes as arguments."""
from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass

import numpy as np

from fpi_cl.device.opencl import KERNEL_DIR
from fpi_cl.model.weights import log_term_coefficients, series_window

_DEFINE = re.compile(r"^#define GUIDE_(\w+) R\(([-+0-9.eE]+)\)", re.M)


@functools.lru_cache(maxsize=1)
def knobs() -> dict:
    """{"DRIFT": 0.5, ...}: the GUIDE_* constants of guided.clh."""
    text = (KERNEL_DIR / "guided.clh").read_text()
    return {name: float(value) for name, value in _DEFINE.findall(text)}


def natural_broad_share(lam: float, mu: float, eps: float) -> float:
    """The share of the broad terms (k ≥ 1) in the mass of the FPI-RT kernel K_λ on the
    sphere, Σ_k m_k with m_k = λ^k/k! (2π a_k)^{-3/2} · 2π a_k (1 − e^{−2/a_k}), a_k = ε² + kμ."""
    if lam <= 0.0:
        return 0.0
    coef, a = log_term_coefficients(series_window(lam), lam, mu, eps)
    log_m = coef + np.log(2.0 * math.pi * a * -np.expm1(-2.0 / a))
    top = log_m.max()
    w = np.exp(log_m - top)
    return float(w[1:].sum() / w.sum())


SHARE_TABLE_SIZE = 65


@dataclass(frozen=True)
class ShareTable:
    """The broad share of K_λ at u = log(1 + λ) = i / scale, i = 0 … size − 1, as float32
    (the kernel interpolates it linearly; the mirror reads the same numbers)."""
    values: np.ndarray
    scale: float

    @property
    def last(self) -> int:
        return self.values.size - 1

    def at(self, lam) -> np.ndarray:
        """The kernel's broad_share_at lookup, in numpy."""
        pos = np.clip(np.log1p(np.asarray(lam, float)) * self.scale, 0.0, float(self.last))
        i = np.minimum(pos.astype(int), self.last - 1)
        f = pos - i
        a, b = self.values[i].astype(float), self.values[i + 1].astype(float)
        return a + f * (b - a)


def share_table(lambda_max: float, mu: float, eps: float) -> ShareTable:
    top = math.log1p(max(lambda_max, 1e-6))
    u = np.linspace(0.0, top, SHARE_TABLE_SIZE)
    values = np.array([natural_broad_share(math.expm1(x), mu, eps) for x in u], np.float32)
    return ShareTable(values, (SHARE_TABLE_SIZE - 1) / top)


def vmf_mean_cosine_kappa(mean_cos: float) -> float:
    """κ of the vMF density whose mean cosine coth κ − 1/κ is mean_cos (0 for mean_cos ≤ 0)."""
    if mean_cos <= 0.0:
        return 0.0
    if mean_cos >= 0.999:               # coth κ − 1/κ = 1 − 1/κ to double precision there
        return 1.0 / (1.0 - mean_cos)
    lo, hi = 0.0, 1.0 / (1.0 - mean_cos)  # the mean cosine rises with κ; 1/(1 − c) is above
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        value = mid / 3.0 if mid < 1e-4 else 1.0 / math.tanh(mid) - 1.0 / mid
        lo, hi = (mid, hi) if value < mean_cos else (lo, mid)
    return 0.5 * (lo + hi)


# weight: physical: the broad proposals stand for one HG(g) scattering by the vMF of HG's
# mean cosine g, widened by this factor in μ_equiv = 1/κ (HG's tail is heavier than a vMF's;
# the uniform and defensive components cover the rest). Unbiased whatever it is.
PHYSICAL_WIDTH = 1.0


def physical_mu_equiv(g: float) -> float:
    """μ_equiv = PHYSICAL_WIDTH / κ(g), the FPI-RT μ whose first broad term the guided
    proposals use for HG(g); g below 0.01 (backward or isotropic) as 0.01: κ ≈ 0.03, nearly
    uniform, and finite in the kernel's 1/κ_1."""
    return PHYSICAL_WIDTH / vmf_mean_cosine_kappa(max(g, 0.01))


def physical_share_table(lambda_max: float) -> ShareTable:
    """weight: physical's broad share, 1 − e^{−λ}: K's terms are each normalised on the sphere."""
    top = math.log1p(max(lambda_max, 1e-6))
    u = np.linspace(0.0, top, SHARE_TABLE_SIZE)
    return ShareTable((-np.expm1(-np.expm1(u))).astype(np.float32), (SHARE_TABLE_SIZE - 1) / top)


def scene_constants(config, lambda_max: float) -> dict:
    """κ_0 = 1/ε², κ_1 = 1/(ε² + μ) and the broad-share table over [0, λ_max]. For FPI-SW
    the kernel sets κ_0 = α per pixel and the table is 0 (no broad terms). For physical,
    μ is physical_mu_equiv(g) and the share 1 − e^{−λ}."""
    m = config.medium
    eps2 = m.epsilon ** 2
    if config.weight == "physical":
        return {"kappa0": 1.0 / eps2, "kappa1": 1.0 / (eps2 + physical_mu_equiv(m.g)),
                "share": physical_share_table(lambda_max)}
    if config.weight == "fpi-sw":
        table = ShareTable(np.zeros(SHARE_TABLE_SIZE, np.float32), 1.0)
    else:
        table = share_table(lambda_max, m.mu, m.epsilon)
    return {"kappa0": 1.0 / eps2, "kappa1": 1.0 / (eps2 + m.mu), "share": table}
