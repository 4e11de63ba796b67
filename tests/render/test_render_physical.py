"""`weight: physical` in renders (docs/method.md §3.5, docs/physical.md "Renders in physical
units"): the device's per-joint physical weights against the exact Poisson–HG series and
against their host mirror; a homogeneous on-axis pixel against fpi_cl.solve's physical G
integrated over (θ, S), for both samplers; a heterogeneous scene's bits for any batch or
work-group size; and the refusals (ε = 0, g without physical, physical without g)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tests.helpers import assert_axis_pixel_matches_solve, invoke
from fpi_cl.config.scene import parse_render_config
from fpi_cl.config.solve import parse_solve_config
from fpi_cl.model.physical import log_joint_physical
from fpi_cl.render.renderer import Renderer
from fpi_cl.solvers.generation import GenerationSolver
from tests.render.test_render_cli import assert_bad, write_scene

# Wide enough that both samplers and the solve converge at M = 6 (ESS in the thousands).
MEDIUM = dict(sigma_a=0.04, sigma_b=0.8, g=0.5, epsilon=0.4)
AXIS = dict(center=[0, 0, 3], normal=[0, 0, 1], width=1, height=1, pixels=[1, 1])


def scene(**keys):
    base = dict(segments=6, paths_per_pixel=4096, seed=3, weight="physical", medium=MEDIUM,
                receiver=AXIS)
    return parse_render_config({**base, **keys})


def value_and_se(res):
    v = 10.0 ** res.log10
    return v, v * res.rel_stderr


# --- the weights -------------------------------------------------------------------------

@pytest.mark.opencl
@pytest.mark.parametrize("g, eps, sigma_b", [(0.9, 0.1, 3.0), (0.5, 0.4, 0.8), (-0.3, 0.3, 1.0)])
def test_device_weights_equal_the_exact_series(device, g, eps, sigma_b):
    """log K(λ, t) from the kernel against the exact series (log-sum-exp over the Poisson
    window) on a grid over [0, λ_max] × [0, 4], dense near t = 0 where HG peaks; and the
    host mirror (double arithmetic) against the kernel."""
    cfg = scene(medium=dict(sigma_a=0.01, sigma_b=sigma_b, g=g, epsilon=eps), segments=8,
                receiver=dict(AXIS, center=[0, 0, 6]))
    r = Renderer(cfg, device)
    assert r.weights["max_error"] <= 1e-5
    assert r.lambda_max > 1.0
    lam = np.concatenate([[0.0], np.geomspace(1e-7, r.lambda_max, 29), [0.37, 1.0]])
    t = np.unique(np.concatenate([np.linspace(0.0, 4.0, 41), np.geomspace(1e-6, 4.0, 60)]))
    lam, t = (np.asarray(a, np.float32).astype(np.float64) for a in (lam, t))
    lam_g, t_g = (a.ravel() for a in np.meshgrid(lam, t, indexing="ij"))
    got = r.joint_weights(lam_g, t_g)
    exact = np.concatenate([log_joint_physical(t, float(x), g, eps) for x in lam])
    # Float holds log K to |log K| 2^-24: 1e-5 is resolvable where |log K| <= 64 (the
    # renderer's own check); beyond, relative to |log K|.
    held = np.abs(exact) <= 64.0
    scale = np.maximum(1.0, np.abs(exact))
    err = np.abs(got - exact)
    worst = np.argmax(np.where(held, err, 0.0))
    assert err[held].max() <= 1e-5, f"|Δ log K| {err[worst]:.2g} at λ {lam_g[worst]:.3g}, t {t_g[worst]:.3g}"
    assert np.max(err / scale) <= 1e-6
    mirror = r.table.log_joint(lam_g, t_g)
    assert np.max(np.abs(mirror - exact)) <= 1e-5     # the mirror, in double arithmetic
    assert np.max(np.abs(mirror - got)[held]) <= 4e-6      # the kernel's float arithmetic
    assert np.max(np.abs(mirror - got) / scale) <= 5e-7


# --- against the solve -------------------------------------------------------------------

@pytest.mark.opencl
@pytest.mark.parametrize("sampler", ["guided", "generator"])
def test_homogeneous_pixel_equals_physical_solve_quadrature(device, sampler):
    """E = 2π ∫ sin θ cos θ dθ ∫ G(S, θ) dS with G from the generation solver's physical
    weights (its own e^{−σ_a S} and per-joint e^{−σ_b Δs}), Gauss–Legendre in θ and in log u;
    the quadrature's own error (10 × 16 against 12 × 20 and 16 × 28 nodes: within 0.2 %) is
    below 1 % and added."""
    m, d = 6, 3.0
    res = Renderer(scene(sampler=sampler, paths_per_pixel=1 << 16,
                         arclength=dict(sampling="log") if sampler == "generator" else {}),
                   device).run()
    value, se = (x[0, 0] for x in value_and_se(res))
    assert res.ess[0, 0] > 1000
    solver = GenerationSolver(parse_solve_config(dict(segments=m, paths=20000, weight="physical",
                                                      solver="generation", medium=MEDIUM,
                                                      arclength=5.0)), device)
    assert_axis_pixel_matches_solve(value, se, solver, m, d)


# --- heterogeneous media, reproducibility -------------------------------------------------

SPHERE = dict(type="sphere", center=[0, 0, 2.5], radius=1.2, sigma_a=0.1, sigma_b=3.0)


@pytest.mark.opencl
def test_heterogeneous_scene_is_finite_and_bit_reproducible(device):
    base = dict(segments=8, paths_per_pixel=1500, seed=5, objects=[SPHERE],
                medium=dict(sigma_a=0.02, sigma_b=0.3, g=0.8, epsilon=0.2),
                receiver=dict(center=[0, 0, 5], normal=[0, 0, 1], width=3, height=2, pixels=[3, 2]))
    ref = Renderer(scene(**base), device).run()
    assert np.all(np.isfinite(ref.log10)) and ref.estimates.bad == 0
    assert ref.weights["model"] == "physical" and ref.weights["max_error"] <= 1e-5
    for tuning in (dict(batch_paths=16), dict(batch_paths=5000, work_group_size=4)):
        np.testing.assert_array_equal(Renderer(scene(**base, **tuning), device).run().records,
                                      ref.records)
    gen = Renderer(scene(**base, sampler="generator"), device).run()
    assert np.all(np.isfinite(gen.log10))
    # the sphere's σ_b changes the image (the weights see the local λ)
    clear = Renderer(scene(**dict(base, objects=[])), device).run()
    assert not np.array_equal(clear.records, ref.records)


# --- refusals ------------------------------------------------------------------------------

PHYSICAL = {"weight": "physical", "medium": {"g": 0.9, "epsilon": 0.1, "mu": 1.0}}


@pytest.mark.parametrize("what, changes, names", [
    ("epsilon 0", {"weight": "physical", "medium": {"g": 0.9, "epsilon": 0.0}},
     ["medium.epsilon", "physical", "delta"]),
    ("g without physical", {"medium": {"g": 0.9}}, ["medium.g", "physical"]),
    ("physical without g", {"weight": "physical"}, ["medium.g", "required"]),
    ("g too backward for the table", {"weight": "physical", "medium": {"g": -0.9, "epsilon": 0.1}},
     ["medium.g", "-0.9", "table"]),
    ("too few segments for σ_b Δs", {**PHYSICAL, "segments": 5,
                                     "medium": {"g": 0.9, "epsilon": 0.1, "sigma_b": 200.0}},
     ["segments", "σ_b Δs"]),
], ids=lambda x: x if isinstance(x, str) else None)
def test_physical_refusals(tmp_path, what, changes, names):
    path = write_scene(tmp_path, changes)
    out = tmp_path / "out"
    assert_bad(invoke("render", path, "--out", out), *names, out=out)


@pytest.mark.opencl
def test_cli_renders_physical(tmp_path):
    """`fpi-cl render` with weight: physical writes its files; the sidecar names the model,
    HG's g and the measured weight error."""
    path = write_scene(tmp_path, {**PHYSICAL, "medium": {"g": 0.8, "epsilon": 0.2}})
    out = tmp_path / "out"
    result = invoke("render", path, "--out", out)
    assert result.exit_code == 0, (result.output, result.stderr)
    side = json.loads((out / "scene.json").read_text())
    assert side["weights"]["model"] == "physical" and side["weights"]["g"] == 0.8
    assert side["weights"]["max_error"] <= 1e-5
    assert side["config"]["weight"] == "physical" and "time-integrated radiance" in side["quantity"]
    assert (out / "scene.exr").exists()
