"""The weight-aware render sampler's numpy design (fpi_cl/reference/render_sampler.py,
docs/method.md §6.8): each of its samplers against the density it claims (chi-square),
and its pixel estimate against independent answers — the deterministic quadrature of the
exact random-flight density for W ≡ 1, and today's render where that one is reliable
(ε = 1, ESS in the tens of thousands)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fpi_cl.config.scene import ImagePlane, parse_render_config
from fpi_cl.reference import render_sampler as rs
from fpi_cl.render.renderer import Renderer
from tests.chi2 import assert_chi2, assert_rejects, tilted
from tests.proposal_densities import TWO_PI, angle_about, uniform_edges
from tests.render.test_render import unit_weight_quadrature

# The guided walk with its knobs turned well up (tilts, aimed broad terms, a raised broad
# share and a defensive share), so every part of the mixture is exercised.
GUIDED = rs.Options(drift=1.0, aim_conc=5.0, broad_floor=0.5, defensive=0.3)
SCENE = dict(segments=6, emitter=dict(position=[0, 0, 0], direction=[0, 0, 1]),
             receiver=dict(center=[0, 0, 3], normal=[0, 0, 1], width=2, height=2, pixels=[3, 3]))


def pixel(xp, **medium):
    return rs.Pixel(6, [0, 0, 0], [0, 0, 1], xp, [0, 0, 1], **{"sigma_b": 1.0, "eps": 1.0, **medium})


@pytest.mark.parametrize("options", [rs.Options(unit_weight=True),
                                     rs.Options(unit_weight=True, **{k: getattr(GUIDED, k) for k in
                                                ("drift", "aim_conc", "broad_floor", "defensive")})],
                         ids=["plain-walk", "guided-walk"])
def test_unit_weight_equals_random_flight_quadrature(options):
    cfg = parse_render_config(SCENE)
    plane = ImagePlane(cfg.receiver)
    for index in (4, 1):                     # the centre and an edge pixel
        xp = plane.centre(index)
        want = unit_weight_quadrature(cfg, xp)
        value, rel, ess = rs.summarise(rs.run_pixel(pixel(xp), 20_000, seed=11 + index, opt=options))
        z = (value - want) / (value * rel)
        assert abs(z) < 4.0 and ess > 200, (index, value, want, z, ess)


@pytest.mark.opencl
def test_fpi_rt_equals_todays_render_where_it_is_reliable(device):
    """ε = 1, σ_b = 1, M = 6: today's sampler has ESS > 1000 here, so it is a reference."""
    medium = dict(sigma_a=0.04, sigma_b=1.0, mu=1.0, epsilon=1.0)
    for xp in ([0.8, 0.0, 3.0],):
        keys = dict(SCENE, paths_per_pixel=1 << 16, seed=3, medium=medium,
                    receiver=dict(center=xp, normal=[0, 0, 1], width=0.01, height=0.01, pixels=[1, 1]),
                    arclength=dict(max_factor=4.0, sampling="log"))
        res = Renderer(parse_render_config(keys), device).run()
        today, today_rel = 10.0 ** float(res.log10[0, 0]), float(res.rel_stderr[0, 0])
        assert res.ess[0, 0] > 1000
        px = rs.Pixel(6, [0, 0, 0], [0, 0, 1], xp, [0, 0, 1], sigma_a=0.04, sigma_b=1.0, mu=1.0, eps=1.0)
        value, rel, _ = rs.summarise(rs.run_pixel(px, 20_000, seed=5, opt=GUIDED))
        z = (value - today) / math.hypot(value * rel, today * today_rel)
        assert abs(z) < 4.0, (xp, value, today, z)


def walk_draws(n=60_000, eps=0.5):
    """One step's draws after tangent T along +z, aimed 50° off it, in the chart
    (cos of the angle to T, azimuth about T), with the density the step claims there."""
    kern = rs.Kernel(1.0, eps, rs.Kernel.terms_for(0.4))
    log_mass0 = kern.log_mass(0.4)
    T = np.tile([0.0, 0.0, 1.0], (n, 1))
    d = np.tile([math.sin(0.87), 0.0, math.cos(0.87)], (n, 1))
    mix = rs.step_mixture(kern, log_mass0, T, d, 6.0, GUIDED)
    x = mix.sample(np.random.default_rng(21))
    chart = np.stack([x[:, 2], angle_about(x, np.array([0.0, 0.0, 1.0]))], axis=1)

    def pdf(c):
        st = np.sqrt(np.clip(1.0 - c[:, 0] ** 2, 0.0, 1.0))
        pts = np.stack([st * np.cos(c[:, 1]), st * np.sin(c[:, 1]), c[:, 0]], axis=1)
        one = rs.step_mixture(kern, log_mass0, np.tile([0.0, 0.0, 1.0], (len(c), 1)),
                              np.tile(d[0], (len(c), 1)), 6.0, GUIDED)
        return np.exp(one.log_pdf(pts))
    edges = [np.concatenate([np.linspace(-1.0, 0.6, 5), np.linspace(0.62, 1.0, 20)]),
             uniform_edges(0.0, TWO_PI, 16)]
    return chart, edges, pdf


def test_walk_step_draws_follow_its_mixture_density():
    chart, edges, pdf = walk_draws()
    assert_chi2(chart, edges, pdf)
    assert_rejects(chart, edges, tilted(pdf, 1))


def test_closure_s_draws_follow_their_density():
    rng = np.random.default_rng(4)
    n, width, rate, share = 80_000, 1.7, 9.0, 0.1
    u = rs.s_sample(rng, np.full(n, width), np.full(n, rate), share)
    pdf = lambda x: np.exp(rs.s_log_pdf(x[:, 0], width, rate, share))     # noqa: E731
    edges = [np.concatenate([np.linspace(0.0, 0.5, 26), np.linspace(0.55, width, 12)])]
    assert_chi2(u[:, None], edges, pdf)
    assert_rejects(u[:, None], edges, lambda x: np.exp(rs.s_log_pdf(x[:, 0], width, 1.2 * rate, share)))


@pytest.mark.parametrize("eps", [1.0, 0.075])
def test_closure_psi_draws_follow_the_joint_weight(eps):
    """ψ's von Mises mixture is exactly ∝ the next-to-last joint's weight K_λ on the circle."""
    kern = rs.Kernel(1.0, eps, rs.Kernel.terms_for(0.3))
    n = 80_000
    lam, A, B = np.full(n, 0.3), np.full(n, 0.55), np.full(n, 0.44)
    log_share, log_I, conc = rs.psi_log_weights(kern, lam, A, B)
    dpsi = rs.psi_sample(np.random.default_rng(8), log_share, conc)

    def pdf(x):
        m = len(x)
        return np.exp(rs.psi_log_pdf(kern, np.full(m, 0.3), np.full(m, 0.55), np.full(m, 0.44),
                                     x[:, 0], np.full(m, log_I[0])))
    spread = min(math.pi, 12.0 * eps)
    edges = [np.concatenate([[-math.pi], np.linspace(-spread, spread, 31)[1:-1], [math.pi]])
             if spread < math.pi else uniform_edges(-math.pi, math.pi, 30)]
    assert_chi2(dpsi[:, None], edges, pdf, nodes=8)
    assert_rejects(dpsi[:, None], edges, tilted(pdf, 0, amount=0.3), nodes=8)
