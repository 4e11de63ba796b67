"""The guided render sampler (kernels/guided.clh, docs/method.md §6.8) and its numpy mirror
(fpi_cl/reference/render_sampler.py):

- every sampler of the mirror against the density it claims (chi-square, and the same
  draws must reject a slightly wrong density): the walk step's five-component mixture, the
  closure's s and its ψ;
- the kernel's samples against the mirror's, one by one, on the same Philox uniforms (double
  precision): directions, arclengths and log contributions, in a homogeneous medium and
  with a sphere, for both integrations; so the kernel's draws follow the densities the
  mirror's chi-square tests check, and its weights are the mirror's exact series;
- its pixel values against the split generator's where that one is reliable (ε = 1,
  ESS in the thousands). W ≡ 1 against the random-flight quadrature is in test_render.py.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from fpi_cl.config.scene import ImagePlane, parse_render_config
from fpi_cl.reference import render_sampler as rs
from fpi_cl.render.renderer import Renderer
from tests.chi2 import assert_chi2, assert_rejects, tilted
from tests.proposal_densities import TWO_PI, angle_about, uniform_edges

AXIS = np.array([0.0, 0.0, 1.0])


def step_draws(n=60_000, eps=0.3, sigma_b=0.5, left=6.0):
    """One walk step's draws after tangent T = +z, aimed 50° off it, in the chart (cos of
    the angle to T, azimuth about T), with the density the step claims there."""
    def sigma(p):
        return np.zeros(p.shape[:-1]), np.full(p.shape[:-1], sigma_b)
    # a ray grazing the receiver (D̂·n = 0): the largest straight-on share
    gf = rs.GuideFrame(AXIS, 5.0, 1.0 / eps ** 2, 1.0 / (eps ** 2 + 1.0), eps ** 2, np.zeros(3), 0.6,
                       1.4, sigma, rs.guided.share_table(2.0, 1.0, eps),
                       rs.straight_late_share(0.0, 1.0 / eps ** 2))
    d1 = np.array([math.sin(0.87), 0.0, math.cos(0.87)])
    assert 0.05 < float(rs.broad_share_at(gf, np.zeros((1, 3)))[0][0]) < 0.9

    def step(m):
        return rs.guide_step(gf, np.tile(2.0 * AXIS, (m, 1)), np.tile(AXIS, (m, 1)),
                             np.tile(d1, (m, 1)), left)
    rng = np.random.default_rng(21)
    st = step(n)
    x = rs.guide_step_sample(gf, st, np.tile(AXIS, (n, 1)), rng.random(n), rng.random(n), rng.random(n))
    chart = np.stack([x[:, 2], angle_about(x, AXIS)], axis=1)

    def pdf(c):
        s = np.sqrt(np.clip(1.0 - c[:, 0] ** 2, 0.0, 1.0))
        pts = np.stack([s * np.cos(c[:, 1]), s * np.sin(c[:, 1]), c[:, 0]], axis=1)
        return np.exp(rs.guide_step_log_pdf(gf, step(len(c)), np.tile(AXIS, (len(c), 1)), pts))
    edges = [np.concatenate([np.linspace(-1.0, 0.5, 7), np.linspace(0.55, 1.0, 24)]),
             uniform_edges(0.0, TWO_PI, 16)]
    return chart, edges, pdf


@pytest.mark.parametrize("left", [3.0, 12.0], ids=["last-step", "early"])
def test_walk_step_draws_follow_its_mixture_density(left):
    """At the walk's last step (m = 3) the straight-on share is at its largest."""
    chart, edges, pdf = step_draws(left=left)
    assert_chi2(chart, edges, pdf)
    assert_rejects(chart, edges, tilted(pdf, 1))


def test_closure_u_draws_follow_their_density():
    rng = np.random.default_rng(4)
    n, width, rate, share = 80_000, 1.7, 9.0, 0.15
    u = rs.closure_u_sample(np.full(n, width), np.full(n, rate), share, rng.random(n), rng.random(n))
    pdf = lambda x: np.exp(rs.closure_u_log_pdf(x[:, 0], width, rate, share))     # noqa: E731
    edges = [np.concatenate([np.linspace(0.0, 0.5, 26), np.linspace(0.55, width, 12)])]
    assert_chi2(u[:, None], edges, pdf)
    assert_rejects(u[:, None], edges, lambda x: np.exp(rs.closure_u_log_pdf(x[:, 0], width, 1.2 * rate, share)))


@pytest.mark.parametrize("kappa", [178.0, 3.0])
def test_closure_psi_draws_follow_their_density(kappa):
    rng = np.random.default_rng(8)
    n = 80_000
    rho0, rho1 = rs.wrapped_cauchy_rho(np.full(n, kappa)), rs.wrapped_cauchy_rho(np.full(n, 0.4))
    dpsi = rs.psi_sample(rho0, rho1, rng.random(n), rng.random(n))
    pdf = lambda x: np.exp(rs.psi_log_pdf(x[:, 0], rho0[0], rho1[0]))     # noqa: E731
    spread = min(math.pi, 30.0 / math.sqrt(kappa))
    edges = [np.concatenate([[-math.pi], np.linspace(-spread, spread, 31)[1:-1], [math.pi]])
             if spread < math.pi else uniform_edges(-math.pi, math.pi, 30)]
    assert_chi2(dpsi[:, None], edges, pdf, nodes=8)
    assert_rejects(dpsi[:, None], edges, tilted(pdf, 0, amount=0.3), nodes=8)


def test_the_mirror_reads_the_kernels_knobs():
    k = rs.guided.knobs()
    assert {"DRIFT", "AIM_GAIN", "BROAD_FLOOR", "DEFENSIVE_UNIFORM", "CLOSE_UNIFORM", "PSI_BROAD"} <= set(k)
    assert 0.0 < k["DEFENSIVE_NARROW"] + k["DEFENSIVE_BROAD"] + k["DEFENSIVE_UNIFORM"] < 1.0
    # the walk's fixed shares at their largest (last step, grazing ray, sharp kernel, the
    # uniform's flat part at its ε ~ 1 most) leave room for the tilted and aimed terms
    most = (k["DEFENSIVE_NARROW"] + k["STRAIGHT_LATE"] + k["STRAIGHT_GRAZING"] + k["DEFENSIVE_BROAD"]
            + k["DEFENSIVE_UNIFORM"] + 0.5 * k["DEFENSIVE_FLAT"])
    assert most < 1.0


# --- the kernel against the mirror -------------------------------------------------------

MIRROR_SCENE = dict(segments=10, paths_per_pixel=2048, seed=5, precision="double",
                    emitter=dict(position=[0, 0, 0], direction=[0, 0, 1]),
                    receiver=dict(center=[0, 0, 6], normal=[0, 0, 1], width=6, height=6, pixels=[3, 3]),
                    medium=dict(sigma_a=0.04, sigma_b=0.3, mu=1.0, epsilon=0.2))
SPHERE = [dict(type="sphere", center=[0.4, 0.0, 3.0], radius=1.5, sigma_a=0.2, sigma_b=2.0)]


@pytest.mark.opencl
@pytest.mark.parametrize("extra", [{}, {"objects": SPHERE},
                                   {"receiver": dict(MIRROR_SCENE["receiver"], integrate="average")},
                                   {"weight": "fpi-sw"}, {"weight": "fpi-sw", "objects": SPHERE},
                                   {"emitter": dict(position=[6, 0, 6], direction=[-1, 0, 0])}],
                         ids=["homogeneous", "sphere", "average", "fpi-sw", "fpi-sw-sphere",
                              "emitter-in-plane"])
def test_kernel_samples_equal_the_mirror(device, extra):
    cfg = parse_render_config({**MIRROR_SCENE, **extra})
    renderer = Renderer(cfg, device)
    plane = ImagePlane(cfg.receiver)
    scene = rs.Scene.from_config(cfg, renderer.lambda_max, renderer.media)
    for pixel in (4, 0, 5):
        got = renderer.samples(pixel, 0, 2048)
        want = rs.guided_render_sample(scene, plane.centre(pixel), 0, 2048, cfg.seed, pixel)
        a, b = got["log_contribution"], want["log_contribution"]
        assert np.array_equal(np.isfinite(a), np.isfinite(b))
        assert np.isfinite(a).mean() > 0.4
        lit = np.isfinite(a)
        # The kernel's joint weights are fits to 1e-5 per joint; the mirror's the exact series.
        assert np.max(np.abs(a[lit] - b[lit])) < 1e-3
        assert np.max(np.abs(got["omega"] - want["omega"])) < 1e-9
        assert np.max(np.abs(got["s"] - want["s"]) / want["s"]) < 1e-11


# --- against the split generator where that is reliable -------------------------------------

@pytest.mark.opencl
@pytest.mark.parametrize("segments, weight", [(6, "fpi-rt"), (10, "fpi-rt"), (8, "fpi-sw")])
def test_guided_equals_the_generator_where_that_is_reliable(device, segments, weight):
    """ε = 1, σ_b = 1 (FPI-SW: α = 1/(σ_b μ Δs) ≈ 1): wide joints, where the split generator
    has ESS in the thousands, so it is a reference."""
    keys = dict(segments=segments, paths_per_pixel=1 << 15, seed=3, weight=weight,
                medium=dict(sigma_a=0.04, sigma_b=1.0, mu=1.0, epsilon=1.0),
                emitter=dict(position=[0, 0, 0], direction=[0, 0, 1]),
                receiver=dict(center=[0, 0, 3], normal=[0, 0, 1], width=3, height=3, pixels=[3, 3]),
                arclength=dict(max_factor=4.0, sampling="log"))
    res = {s: Renderer(parse_render_config(dict(keys, sampler=s)), device).run()
           for s in ("generator", "guided")}
    value = {s: 10.0 ** r.log10 for s, r in res.items()}
    se = {s: value[s] * r.rel_stderr for s, r in res.items()}
    for r in res.values():
        assert r.ess.min() > 500
    z = (value["guided"] - value["generator"]) / np.hypot(se["guided"], se["generator"])
    assert np.all(np.abs(z) < 4.0), z
