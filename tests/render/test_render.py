"""Renders (docs/method.md §6) against independent truths, within stated standard errors (fixed
seeds). The scenes use few segments and a wide ε so that per-pixel effective sample sizes
are healthy (thousands) and the standard errors mean something.

- W ≡ 1: every pixel equals a deterministic quadrature of the exact random-flight
  density over (direction, arclength): tests the direction and arclength densities, S_min,
  q, the slack and the normalisation, for both integrations and both arclength samplings.
- FPI-RT in a homogeneous medium: the on-axis pixel equals a quadrature over (θ, log u)
  of G from `fpi_cl.solve`'s generation solver (its own weights and attenuation).
- Symmetry: the beam-spread image is invariant under 90° rotations and mirrors.
- Four side emitters around a sphere give images that are 90° rotations of each other.
- A VDB grid of constant density is the homogeneous medium; a VDB sphere is the analytic
  sphere; the kernels' media lookups equal the numpy mirror.
- Records are bit-identical for any batch or work-group size.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.polynomial.legendre import leggauss

from fpi_cl.model import records as logsum
from fpi_cl.config.solve import parse_solve_config
from fpi_cl.render.renderer import Renderer
from fpi_cl.config.scene import ImagePlane, arclength_roots, parse_render_config
from fpi_cl.solvers.generation import GenerationSolver
from tests.helpers import assert_axis_pixel_matches_solve

pyopenvdb = pytest.importorskip("pyopenvdb")

pytestmark = pytest.mark.opencl

WIDE = dict(sigma_a=0.04, sigma_b=1.0, mu=1.0, epsilon=1.0)   # ESS/n ~ 0.05-0.2 at M <= 10


def run(device, unit_weight=False, **keys):
    cfg = parse_render_config(keys)
    return Renderer(cfg, device, unit_weight=unit_weight).run()


def value_and_se(res):
    v = 10.0 ** res.log10
    return v, v * res.rel_stderr


def z_scores(a, b):
    va, sa = value_and_se(a)
    vb, sb = value_and_se(b)
    return (va - vb) / np.sqrt(sa ** 2 + sb ** 2)


# --- W ≡ 1 against the random-flight density -------------------------------------------

def treloar_p4(r):
    """p_4(r) (docs/method.md §2) for 0 < r < 4: a piecewise quadratic over r, no cancellation."""
    r = np.asarray(r, float)
    total = np.zeros_like(r)
    for k in range(3):
        a = 4.0 - r - 2.0 * k
        total += np.where(a >= 0.0, (-1) ** k * math.comb(4, k) * a * a, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where((r > 0) & (r < 4), total / (2 ** 5 * math.pi * 2 * r), 0.0)


def unit_weight_quadrature(cfg, xr, n_theta=32, n_phi=32, n_u=48):
    """∫ dω (cos θ | 1/2π) ∫ dS Δs^-3 (4π)^4 p_4(|q|) by Gauss–Legendre in θ, φ, u."""
    m, n = cfg.segments, cfg.segments - 2
    normal = np.array(cfg.receiver.normal)
    e1 = np.cross(normal, [0.3, 0.5, 0.7])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    xs, ws = np.array(cfg.emitter.position), np.array(cfg.emitter.direction)
    gt, wt = leggauss(n_theta)
    gp, wp = leggauss(n_phi)
    gu, wu = leggauss(n_u)
    th, ph, u = np.meshgrid((gt + 1) * np.pi / 4, (gp + 1) * np.pi, (gu + 1) / 2, indexing="ij")
    w = (wt * np.pi / 4)[:, None, None] * (wp * np.pi)[None, :, None] * (wu / 2)[None, None, :]
    omega = ((np.sin(th) * np.cos(ph))[..., None] * e1 + (np.sin(th) * np.sin(ph))[..., None] * e2
             + np.cos(th)[..., None] * normal)
    s_min, _ = arclength_roots(xs, ws, xr, omega, m)
    span = (cfg.arclength.max_factor - 1.0) * s_min
    ds = (s_min + u * span) / m
    q = (np.asarray(xr) - xs) / ds[..., None] - ws - omega
    g = ds ** -3 * (4 * np.pi) ** n * treloar_p4(np.linalg.norm(q, axis=-1))
    f = g * span * np.sin(th)
    f = f * np.cos(th) if cfg.receiver.integrate == "irradiance" else f / (2 * np.pi)
    return float(np.sum(w * f))


# The guided sampler's proposal takes its widths from ε: at ε = 1 it is broad enough for
# the flat W ≡ 1 target (at small ε it is built for FPI-RT's narrow joints, and W ≡ 1 sees
# mostly its 1 % uniform share: unbiased, but ESS ~ 10).
@pytest.mark.parametrize("sampler, integrate, sampling, ess_min", [
    ("generator", "irradiance", "uniform", 5000), ("generator", "irradiance", "log", 5000),
    ("generator", "average", "uniform", 5000), ("generator", "average", "log", 5000),
    ("guided", "irradiance", "uniform", 1500), ("guided", "average", "uniform", 1500)])
def test_unit_weight_equals_random_flight_quadrature(device, sampler, integrate, sampling, ess_min):
    keys = dict(segments=6, paths_per_pixel=1 << 16, seed=3, arclength=dict(sampling=sampling),
                sampler=sampler, medium=dict(epsilon=1.0 if sampler == "guided" else 0.075),
                emitter=dict(position=[0, 0, 0], direction=[0, 0, 1]),
                receiver=dict(center=[0, 0, 3], normal=[0, 0, 1], width=2, height=2, pixels=[3, 3],
                              integrate=integrate))
    res = run(device, unit_weight=True, **keys)
    cfg = parse_render_config(keys)
    plane = ImagePlane(cfg.receiver)
    value, se = value_and_se(res)
    for pixel in (4, 0, 1, 5):          # the axis, a corner, two edges
        row, col = divmod(pixel, 3)
        assert res.ess[row, col] > ess_min
        want = unit_weight_quadrature(cfg, plane.centre(pixel))
        z = (value[row, col] - want) / se[row, col]
        assert abs(z) < 4.0, f"pixel {pixel}: {value[row, col]:.5g} vs quadrature {want:.5g} (z = {z:.2f})"


# --- FPI-RT against the solver ---------------------------------------------------------

def test_homogeneous_pixel_equals_solve_quadrature(device):
    """On the axis, E = 2π ∫ sin θ cos θ dθ ∫ (S_max - S_min) G(S_min + u span, θ) du with G
    from the generation solver at each node (Gauss–Legendre in θ and in log u over
    [1e-6, 1]: G rises steeply from S_min). The quadrature's own error, from comparing
    node counts, is below 1%; it is added to the statistical errors."""
    m, d = 6, 3.0
    res = run(device, segments=m, paths_per_pixel=1 << 17, seed=3, medium=WIDE,
              receiver=dict(center=[0, 0, d], normal=[0, 0, 1], width=1, height=1, pixels=[1, 1]))
    value, se = (x[0, 0] for x in value_and_se(res))
    assert res.ess[0, 0] > 1000
    solver = GenerationSolver(parse_solve_config(dict(segments=m, paths=20000, medium=WIDE,
                                                      arclength=5.0)), device)
    assert_axis_pixel_matches_solve(value, se, solver, m, d)


# --- symmetries -------------------------------------------------------------------------

def test_beam_spread_is_symmetric_under_rotations(device):
    res = run(device, segments=10, paths_per_pixel=8192, seed=11, medium=WIDE,
              arclength=dict(sampling="log"),
              receiver=dict(center=[0, 0, 5], normal=[0, 0, 1], width=8, height=8, pixels=[7, 7]))
    assert res.ess.min() > 100
    value, se = value_and_se(res)
    # not flat: the axis is brighter than the corners by many standard errors
    assert value[3, 3] - value[0, 0] > 10 * math.hypot(se[3, 3], se[0, 0])
    for k in (1, 2, 3):
        z = (value - np.rot90(value, k)) / np.sqrt(se ** 2 + np.rot90(se, k) ** 2)
        off = ~np.eye(7, dtype=bool) if k == 2 else np.ones((7, 7), bool)   # rot180 maps the
        z = z[off & (np.abs(z) > 0)]                                        # centre onto itself
        assert np.mean(np.abs(z)) < 1.5, f"rotation by {90 * k}°: mean |z| {np.mean(np.abs(z)):.2f}"
        assert np.max(np.abs(z)) < 5.0
    z = (value - value.T) / np.sqrt(se ** 2 + se.T ** 2)
    assert np.mean(np.abs(z[~np.eye(7, dtype=bool)])) < 1.5


SPHERE = dict(type="sphere", center=[0, 0, 5], radius=2.0, sigma_a=0.1, sigma_b=3.0)


def side_emitter(device, position):
    c = np.array(SPHERE["center"], float)
    direction = (c - position) / np.linalg.norm(c - position)
    return run(device, segments=8, paths_per_pixel=16384, seed=21,
               medium=dict(WIDE, sigma_b=0.2), objects=[SPHERE], arclength=dict(sampling="log"),
               emitter=dict(position=list(position), direction=list(direction)),
               receiver=dict(center=[0, 0, 5], normal=[0, 0, 1], width=6, height=6, pixels=[5, 5]))


def test_side_emitters_give_rotated_images(device):
    """Emitters 4 units from the sphere's centre on +y, +x, -y, -x, facing it. Rotating
    the scene by -90° about z takes +y to +x: the image turns clockwise (np.rot90(k=-1))."""
    images = [side_emitter(device, np.array(p, float)) for p in
              ([0, 4, 5], [4, 0, 5], [0, -4, 5], [-4, 0, 5])]
    for res in images:
        assert res.ess.min() > 100
    v0, _ = value_and_se(images[0])
    # the emitter's side (+y: row 0) is brighter than the far side
    assert v0[0].mean() > 1.5 * v0[-1].mean()
    for k in range(1, 4):
        a, b = images[0], images[k]
        va, sa = value_and_se(a)
        vb, sb = value_and_se(b)
        z = (np.rot90(va, -k) - vb) / np.sqrt(np.rot90(sa, -k) ** 2 + sb ** 2)
        assert np.mean(np.abs(z)) < 1.5, f"emitter {k}: mean |z| {np.mean(np.abs(z)):.2f}"
        assert np.max(np.abs(z)) < 5.0


# --- VDB media --------------------------------------------------------------------------

def write_vdb(path, values, voxel, origin_index=(0, 0, 0), name="density"):
    grid = pyopenvdb.FloatGrid()
    grid.copyFromArray(np.ascontiguousarray(values, np.float32), ijk=origin_index, tolerance=0.0)
    grid.transform = pyopenvdb.createLinearTransform(voxelSize=voxel)
    grid.name = name
    pyopenvdb.write(str(path), grids=[grid])
    return path


@pytest.mark.parametrize("mixing", ["replace", "add"])
def test_media_lookup_matches_mirror_and_placement(device, tmp_path, mixing):
    """σ at random points from the kernel equals Media.sigma_at; a single voxel lands
    where the grid transform and the config transform put it, with the background
    replaced by the object there (replace) or added to it (add)."""
    values = np.zeros((6, 5, 4), np.float32)
    values[2, 3, 1] = 1.0
    values[1:4, 1:3, 1:3] += np.random.default_rng(0).uniform(0, 1, (3, 2, 2)).astype(np.float32)
    path = write_vdb(tmp_path / "g.vdb", values, voxel=0.5, origin_index=(-3, 1, 2))
    cfg = parse_render_config(dict(
        segments=6, receiver=dict(pixels=[1, 1]), medium=dict(sigma_a=0.01, sigma_b=0.02),
        media_mixing=mixing,
        objects=[dict(type="vdb", file=str(path), grid="density",
                      transform=dict(scale=2.0, translate=[1, -1, 3]), sigma_a=0.5, sigma_b=4.0),
                 dict(type="sphere", center=[0, 0, 4], radius=1.5, sigma_a=0.3, sigma_b=0.7)]))
    r = Renderer(cfg, device)
    rng = np.random.default_rng(1)
    pts = rng.uniform([-4, -1, 2], [4, 8, 12], size=(4000, 3))
    sa, sb = r.sigma(pts)
    ma, mb = r.media.sigma_at(pts)
    np.testing.assert_allclose(sa, ma, atol=2e-6)
    np.testing.assert_allclose(sb, mb, atol=2e-5)
    assert np.ptp(mb) > 1.0           # the probe saw the objects
    # voxel (-3+2, 1+3, 2+1) = (-1, 4, 3): grid world 0.5 * ijk, then x 2, + (1, -1, 3)
    ijk = np.array([-1, 4, 3])
    world = 2.0 * 0.5 * ijk + np.array([1, -1, 3])
    density = values[2, 3, 1]
    _, sb_at = r.sigma(world[None, :])
    background = 0.02 * (max(1.0 - density, 0.0) if mixing == "replace" else 1.0)
    assert density == 1.0 and sb_at[0] == pytest.approx(background + 4.0 * density, rel=1e-5)
    outside = np.array([[0.0, 0.0, 100.0]])
    assert r.sigma(outside)[1][0] == pytest.approx(0.02, rel=1e-6)


@pytest.mark.slow
def test_replace_object_like_its_background_changes_nothing(device):
    """Under `replace` a sphere with the background's own coefficients is no object: the
    split generator's image is bit-identical to the empty scene's, the guided sampler's (the
    same paths, its densities compiled into another program) equal to float rounding; under
    `add` it doubles σ inside and the image changes."""
    base = dict(segments=6, paths_per_pixel=256, seed=3, arclength=dict(sampling="log"),
                medium=dict(WIDE, sigma_a=0.04, sigma_b=0.3),
                receiver=dict(center=[0, 0, 4], normal=[0, 0, 1], width=4, height=4, pixels=[3, 3]))
    same = dict(type="sphere", center=[0, 0, 2], radius=1.5, sigma_a=0.04, sigma_b=0.3)
    generator = dict(base, sampler="generator")
    np.testing.assert_array_equal(run(device, objects=[same], **generator).log10,
                                  run(device, **generator).log10)
    empty = run(device, **base)
    replaced = run(device, objects=[same], **base)
    added = run(device, objects=[same], media_mixing="add", **base)
    np.testing.assert_allclose(replaced.log10, empty.log10, rtol=0, atol=1e-5)
    assert np.max(np.abs(added.log10 - empty.log10)) > 1e-3


@pytest.mark.parametrize("mixing, object_sigma_b", [("replace", 1.8), ("add", 1.6)])
def test_constant_vdb_equals_the_homogeneous_medium(device, tmp_path, mixing, object_sigma_b):
    """A grid of density 0.5 around every path gives 0.5 × its σ plus the background's
    (replace: half of it; add: all of it): with the same seed (the same paths) the image
    equals that homogeneous medium's to float rounding (the split generator, whose paths
    do not depend on the medium); with the guided sampler, whose proposal reads σ_b, within
    the standard errors."""
    path = write_vdb(tmp_path / "const.vdb", np.full((40, 40, 40), 0.5, np.float32), voxel=1.0,
                     origin_index=(-20, -20, -15))
    base = dict(segments=8, paths_per_pixel=4096, seed=5, arclength=dict(sampling="log"),
                receiver=dict(center=[0, 0, 4], normal=[0, 0, 1], width=4, height=4, pixels=[5, 5]))
    vdb = dict(type="vdb", file=str(path), grid="density", sigma_a=0.08, sigma_b=object_sigma_b)
    generator = dict(base, sampler="generator")
    with_grid = run(device, medium=dict(WIDE, sigma_a=0.0, sigma_b=0.2), objects=[vdb],
                    media_mixing=mixing, **generator)
    homogeneous = run(device, medium=dict(WIDE, sigma_a=0.04, sigma_b=1.0), **generator)
    np.testing.assert_allclose(with_grid.log10, homogeneous.log10, rtol=0, atol=2e-5)
    with_grid = run(device, medium=dict(WIDE, sigma_a=0.0, sigma_b=0.2), objects=[vdb],
                    media_mixing=mixing, **base)
    other = run(device, medium=dict(WIDE, sigma_a=0.04, sigma_b=1.0), **dict(base, seed=6))
    z = z_scores(with_grid, other)
    assert np.mean(np.abs(z)) < 1.5 and np.max(np.abs(z)) < 5.0


def test_vdb_sphere_equals_the_analytic_sphere(device, tmp_path):
    """A voxelised ball (density 1 inside, anti-aliased over one voxel) against the
    analytic sphere, with different seeds: equal within the standard errors, while both
    differ clearly from the scene without the sphere."""
    radius, voxel = 2.0, 0.1
    n = int(2 * radius / voxel) + 6
    idx = np.arange(n) - n // 2
    x, y, z = np.meshgrid(idx * voxel, idx * voxel, idx * voxel, indexing="ij")
    values = np.clip(0.5 - (np.sqrt(x * x + y * y + z * z) - radius) / voxel, 0.0, 1.0)
    path = write_vdb(tmp_path / "ball.vdb", values, voxel, origin_index=(-(n // 2),) * 3)
    sphere = dict(type="sphere", center=[0, 0, 3], radius=radius, sigma_a=0.1, sigma_b=3.0)
    ball = dict(type="vdb", file=str(path), grid="density", sigma_a=0.1, sigma_b=3.0,
                transform=dict(translate=[0, 0, 3]))
    base = dict(segments=8, paths_per_pixel=8192, medium=dict(WIDE, sigma_b=0.2),
                arclength=dict(sampling="log"),
                receiver=dict(center=[0, 0, 3], normal=[0, 0, 1], width=6, height=6, pixels=[5, 5]))
    analytic = run(device, objects=[sphere], seed=31, **base)
    voxels = run(device, objects=[ball], seed=32, **base)
    empty = run(device, seed=33, **base)
    assert analytic.ess.min() > 100 and voxels.ess.min() > 100
    z = z_scores(voxels, analytic)
    assert np.mean(np.abs(z)) < 1.5 and np.max(np.abs(z)) < 5.0
    assert np.max(np.abs(z_scores(empty, analytic))) > 10.0


# --- reproducibility -------------------------------------------------------------------

def test_records_do_not_depend_on_batch_or_work_group_size(device):
    base = dict(segments=6, paths_per_pixel=3000, seed=9, medium=WIDE,
                receiver=dict(center=[0, 0, 3], normal=[0, 0, 1], width=2, height=2, pixels=[3, 2]))
    ref = run(device, **base).records
    for tuning in (dict(batch_paths=16), dict(batch_paths=5000, work_group_size=4),
                   dict(batch_paths=100000, work_group_size=1)):
        np.testing.assert_array_equal(run(device, **base, **tuning).records, ref)
    assert not np.array_equal(run(device, **dict(base, seed=10)).records, ref)


def test_pixel_estimates_equal_logsum_estimate(device):
    """The vectorised per-pixel estimates are logsum.estimate's, pixel by pixel."""
    res = run(device, segments=6, paths_per_pixel=500, seed=2, medium=WIDE,
              receiver=dict(center=[0, 0, 3], normal=[0, 0, 1], width=2, height=2, pixels=[4, 3]))
    for pixel, record in enumerate(res.records):
        row, col = divmod(pixel, 4)
        est = logsum.estimate(record)
        assert res.log10[row, col] == pytest.approx(est.log10, abs=1e-9)
        assert res.rel_stderr[row, col] == pytest.approx(est.rel_stderr, rel=1e-9)
        assert res.ess[row, col] == pytest.approx(est.ess, rel=1e-12)
        assert est.paths == 500


def test_one_lane_build_agrees(device, monkeypatch):
    """GPUs run one path per work-item (FPI_LANES = 1): the same draws give the same
    per-pixel values, to float rounding."""
    keys = dict(segments=8, paths_per_pixel=512, seed=4, medium=WIDE, arclength=dict(sampling="log"),
                objects=[dict(SPHERE, center=[0, 0, 3])],
                receiver=dict(center=[0, 0, 3], normal=[0, 0, 1], width=4, height=4, pixels=[3, 2]))
    lanes = run(device, **keys)
    monkeypatch.setattr(type(device), "lanes", lambda self, precision: 1)
    one = run(device, **keys)
    np.testing.assert_allclose(one.log10, lanes.log10, rtol=0, atol=1e-3)
    np.testing.assert_array_equal(one.records[:, 3:], lanes.records[:, 3:])
