"""Generated paths: the kernels against the numpy reference, and the path constraints."""
import numpy as np
import pytest

from tests.helpers import first_bc, make_config
from fpi_cl.reference import generate_paths
from fpi_cl.reference.solver import reference_log_contributions
from fpi_cl.solvers.generation import GenerationSolver
from fpi_cl.solvers.probes import Probe

pytestmark = pytest.mark.opencl

SEGMENTS = [4, 5, 6, 7, 9, 18, 66]
# Point agreement in units of Δs (docs/method.md §2: 1e-4 in float, 1e-9 in double); segment lengths
# to 1e-5 relative in float.
POINT_TOL = {"float": 1e-4, "double": 1e-9}
LENGTH_TOL = {"float": 1e-5, "double": 1e-12}
PATHS = 2048


def oblique_config(segments, precision, **keys):
    """Directions off the axes, so frames are exercised; |q|/N about 0.6-0.9."""
    return make_config(segments=segments, precision=precision, weight="fpi-rt", arclength=12.0,
                       source=dict(position=[0, 0, 0], direction=[0.96, 0.28, 0.0]),
                       receiver=dict(position=[6, 3, -2], direction=[0.0, 0.6, 0.8]), **keys)


@pytest.fixture(scope="module", params=[(m, p) for p in ("float", "double") for m in SEGMENTS],
                ids=lambda mp: f"M{mp[0]}-{mp[1]}")
def paths_both(request, device):
    segments, precision = request.param
    cfg = oblique_config(segments, precision)
    bc = first_bc(cfg)
    kernel = Probe(GenerationSolver(cfg, device), bc).paths(0, PATHS, seed=7)
    reference = generate_paths(np.arange(PATHS), bc.q, bc.n_free, 7, 0, precision)
    return cfg, bc, kernel, reference


def test_kernel_paths_equal_reference(paths_both):
    cfg, bc, (pts, log_f, log_w, valid), (y, beta, log_f_ref, valid_ref) = paths_both
    tol = POINT_TOL[cfg.precision]
    assert np.mean(valid == valid_ref) >= 0.999
    both = valid & valid_ref
    assert both.sum() >= 0.7 * PATHS      # Gaussian bridge samples outside the lens are invalid
    assert np.abs(pts[both].astype(np.float64) - y[both]).max() <= tol
    # log mass factors: 1/g is smooth in the point, so they agree to the points' accuracy
    assert np.abs(log_f[both] - log_f_ref[both]).max() <= 50 * tol


def test_kernel_weights_equal_reference(paths_both):
    """Per-path log-weights (the kernel's Chebyshev FPI-RT weights against the reference's
    mirror of them), relative to the path's number of joints."""
    cfg, bc, (pts, log_f, log_w, valid), (y, beta, log_f_ref, valid_ref) = paths_both
    both = valid & valid_ref
    ref = reference_log_contributions(cfg.model_copy(update={"estimator": "uniform"}), bc, 0, PATHS, 7)
    per_joint = np.abs(log_w[both] - ref[both]) / (cfg.segments - 1)
    # float: a joint's log-weight is ~x²/(2ε²) with x from float tangents
    assert per_joint.max() <= (1e-3 if cfg.precision == "float" else 1e-9)


def test_segments_have_length_ds_and_meet_the_end_constraints(paths_both):
    cfg, bc, (pts, log_f, log_w, valid), _ = paths_both
    world = bc.world_points(pts[valid].astype(np.float64))
    lengths = np.linalg.norm(np.diff(world, axis=1), axis=2)
    assert np.abs(lengths / bc.ds - 1.0).max() <= LENGTH_TOL[cfg.precision]
    xs, ws = np.array(bc.source_position), np.array(bc.source_direction)
    xr, wr = np.array(bc.receiver_position), np.array(bc.receiver_direction)
    tol = 1e-6 if cfg.precision == "float" else 1e-12
    scale = tol * (1.0 + np.abs(xr).max())
    assert np.abs(world[:, 0] - xs).max() <= scale
    assert np.abs(world[:, 1] - (xs + bc.ds * ws)).max() <= scale
    assert np.abs(world[:, -2] - (xr - bc.ds * wr)).max() <= scale * bc.n_free
    assert np.abs(world[:, -1] - xr).max() <= scale
    # first and last tangents are the boundary directions
    t0 = (world[:, 1] - world[:, 0]) / bc.ds
    t_last = (world[:, -1] - world[:, -2]) / bc.ds
    assert np.abs(t0 - ws).max() <= 1e-5 and np.abs(t_last - wr).max() <= 1e-5 * bc.n_free


@pytest.mark.parametrize("midpoint", ["uniform", "dissertation"])
def test_other_midpoints_match_reference(device, midpoint):
    cfg = oblique_config(18, "double", midpoint=midpoint, estimator="uniform")
    bc = first_bc(cfg)
    pts, log_f, _, valid = Probe(GenerationSolver(cfg, device), bc).paths(0, 512, seed=3)
    y, _, log_f_ref, valid_ref = generate_paths(np.arange(512), bc.q, bc.n_free, 3, 0, "double", midpoint)
    assert np.array_equal(valid, valid_ref)
    assert np.abs(pts[valid] - y[valid]).max() <= POINT_TOL["double"]
    assert np.abs(log_f[valid] - log_f_ref[valid]).max() <= 1e-8
