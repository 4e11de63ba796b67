"""Render geometry (docs/method.md §6): S_min of eq. 6.2 against a brute-force search of the
feasibility boundary |q| = M - 2, on the host and in the kernel; the image plane's pixel
layout; the arclength and direction samples the kernel draws."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fpi_cl.render.renderer import Renderer
from fpi_cl.config.scene import ImagePlane, arclength_bound, arclength_min, parse_render_config


def q_norm(s, xs, ws, xr, wr, m):
    ds = s / m
    return np.linalg.norm((np.asarray(xr) - xs) / ds - ws - wr)


def brute_force_s_min(xs, ws, xr, wr, m):
    """The first S (scanning up from 0) where |q(S)| drops to M - 2, refined by bisection."""
    n = m - 2
    d = np.linalg.norm(np.subtract(xr, xs))
    grid = np.linspace(1e-6 * d, 10.0 * d, 20001)
    f = np.linalg.norm((np.subtract(xr, xs))[None, :] * (m / grid[:, None]) - ws - wr, axis=1) - n
    k = int(np.argmax(f <= 0.0))
    assert f[k] <= 0.0 < f[k - 1]
    lo, hi = grid[k - 1], grid[k]
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if q_norm(mid, xs, ws, xr, wr, m) - n > 0.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def random_unit(rng):
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


@pytest.mark.parametrize("m", [5, 6, 10, 18, 66])
def test_s_min_is_the_feasibility_boundary(m):
    rng = np.random.default_rng(m)
    for _ in range(20):
        xs, xr = rng.normal(size=3) * 3, rng.normal(size=3) * 3 + [0, 0, 6]
        ws, wr = random_unit(rng), random_unit(rng)
        got = float(arclength_min(xs, ws, xr, wr, m))
        want = brute_force_s_min(xs, ws, xr, wr, m)
        assert got == pytest.approx(want, rel=1e-9)
        # feasible just above, not below
        assert q_norm(got * (1 + 1e-6), xs, ws, xr, wr, m) < m - 2
        assert q_norm(got * (1 - 1e-6), xs, ws, xr, wr, m) > m - 2
        assert got <= arclength_bound(xs, [xr], m) + 1e-12


def test_pixel_layout_row_zero_is_the_top():
    cfg = parse_render_config(dict(receiver=dict(center=[1, 2, 10], normal=[0, 0, 1], up=[0, 1, 0],
                                                 width=4.0, height=2.0, pixels=[4, 2])))
    plane = ImagePlane(cfg.receiver)
    c = plane.centres()
    assert c.shape == (2, 4, 3)
    # columns run along up × normal = +x, row 0 is the +y edge
    np.testing.assert_allclose(c[0, 0], [1 - 1.5, 2 + 0.5, 10])
    np.testing.assert_allclose(c[1, 3], [1 + 1.5, 2 - 0.5, 10])
    np.testing.assert_allclose(plane.centre(5), c[1, 1])
    # a tilted `up` is made perpendicular to the normal
    cfg = parse_render_config(dict(receiver=dict(up=[0, 1, 1], pixels=[3, 3])))
    np.testing.assert_allclose(ImagePlane(cfg.receiver).up, [0, 1, 0], atol=1e-12)


@pytest.fixture(scope="module", params=["generator", "guided"])
def renderer(device, request):
    cfg = parse_render_config(dict(
        segments=10, paths_per_pixel=64, seed=5, sampler=request.param,
        emitter=dict(position=[0.3, -0.2, 0.0], direction=[0.0, 0.6, 0.8]),
        receiver=dict(center=[0, 0, 6], normal=[0, 0, 1], width=3, height=3, pixels=[3, 3]),
        arclength=dict(max_factor=3.0, sampling="uniform")))
    return Renderer(cfg, device)


@pytest.mark.opencl
def test_kernel_s_min_and_samples(renderer):
    """The kernel's S_min for the directions it drew equals the brute-force boundary; S
    lies in [S_min, 3 S_min]; directions are unit vectors in the receiving hemisphere
    (for every sample that counts: the guided sampler's closure may miss the range)."""
    plane, cfg = renderer.plane, renderer.config
    pixel = 7
    d = renderer.samples(pixel, 0, 64)
    lit = np.isfinite(d["log_contribution"])
    assert lit.mean() > 0.5
    d = {k: v[lit] for k, v in d.items()}
    xr = plane.centre(pixel)
    xs, ws = np.array(cfg.emitter.position), np.array(cfg.emitter.direction)
    np.testing.assert_allclose(np.linalg.norm(d["omega"], axis=1), 1.0, atol=1e-5)
    assert np.all(d["omega"] @ plane.normal > 0.0)
    for omega, s_min in list(zip(d["omega"], d["s_min"]))[:16]:
        want = brute_force_s_min(xs, ws, xr, omega, cfg.segments)
        assert s_min == pytest.approx(want, rel=2e-5)
    assert np.all(d["s"] >= d["s_min"] * (1 - 1e-6))
    assert np.all(d["s"] <= 3.0 * d["s_min"] * (1 + 1e-6))


@pytest.mark.opencl
def test_cosine_directions_have_the_cosine_density(device):
    """Irradiance samples ω with density cos θ / π: cos²θ is uniform on [0, 1], so its
    mean is 1/2 and its variance 1/12 (here within 5 standard errors)."""
    cfg = parse_render_config(dict(segments=6, sampler="generator",
                                   receiver=dict(pixels=[1, 1], normal=[0.6, 0, 0.8], center=[6, 0, 8])))
    r = Renderer(cfg, device)
    d = r.samples(0, 0, 20000)
    c2 = (d["omega"] @ r.plane.normal) ** 2
    se = math.sqrt(1 / 12 / c2.size)
    assert abs(c2.mean() - 0.5) < 5 * se
    # and the azimuth about the normal is uniform: mean of e^{iφ} is 0
    e1 = np.cross(r.plane.normal, [0, 1, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(r.plane.normal, e1)
    z = (d["omega"] @ e1) + 1j * (d["omega"] @ e2)
    phase = z / np.maximum(np.abs(z), 1e-12)
    assert abs(phase.mean()) < 5 * math.sqrt(0.5 / c2.size)
