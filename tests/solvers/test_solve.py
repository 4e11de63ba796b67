"""End-to-end solves: device against the numpy reference, reproducibility, reporting."""
import numpy as np
import pytest

from tests.helpers import first_bc, make_config
from fpi_cl import solve
from fpi_cl.reference import reference_estimate

pytestmark = pytest.mark.opencl


@pytest.mark.parametrize("weight", ["fpi-rt", "fpi-sw", "unit"])
def test_device_estimate_equals_reference_in_double(device, weight):
    """Same seed, same paths, same reduction tree: the numbers agree to rounding."""
    cfg = make_config(weight=weight, segments=18, paths=20000, precision="double", seed=4)
    got = solve(cfg, device=device)[0]
    want = reference_estimate(cfg, first_bc(cfg), cfg.paths, cfg.seed)
    assert abs(got.log10 - want.log10) <= 1e-9 * max(1.0, abs(want.log10))
    assert abs(got.rel_stderr - want.rel_stderr) <= 1e-7
    assert got.value == want.value


def test_values_far_past_double_range(device):
    """M = 258, the most segments allowed, W ≡ 1: the mean is Δs^-3 (4π)^256 p_256(|q|), and
    with Δs = 1e-14 that is ~1e+318, past 1e+308; device and reference agree on it."""
    ds = 1e-14
    cfg = make_config(weight="unit", segments=258, arclength=258 * ds, paths=4096,
                      precision="double", seed=2,
                      receiver=dict(position=[22 * ds, 0, 0], direction=[1, 0, 0]))
    got = solve(cfg, device=device)[0]
    want = reference_estimate(cfg, first_bc(cfg), cfg.paths, cfg.seed)
    assert got.log10 > 310
    assert abs(got.log10 - want.log10) <= 1e-10 * got.log10
    assert got.value == want.value and got.value.endswith(f"e+{int(got.log10)}")


def test_identical_bits_for_any_batch_and_work_group_size(device):
    runs = []
    for batch, group in [(None, None), (1 << 12, 8), (1 << 14, 32), (1 << 16, 64), (1 << 13, 1)]:
        cfg = make_config(weight="fpi-rt", segments=18, paths=100_003, seed=9,
                          batch_paths=batch, work_group_size=group)
        r = solve(cfg, device=device)[0]
        runs.append((r.value, r.log10, r.rel_stderr, r.ess, r.valid_fraction, r.paths))
    assert all(run == runs[0] for run in runs[1:])


def test_seed_changes_the_numbers(device):
    a = solve(make_config(segments=9, paths=5000, seed=1), device=device)[0]
    b = solve(make_config(segments=9, paths=5000, seed=2), device=device)[0]
    assert a.log10 != b.log10


def test_low_ess_carries_the_warning(device):
    """FPI-RT at M = 66: a handful of paths carry the sum (docs/method.md §4)."""
    r = solve(make_config(weight="fpi-rt", segments=66, paths=20000), device=device)[0]
    assert r.ess < 100
    assert r.warning and "effective sample size" in r.warning


def test_healthy_ess_has_no_warning(device):
    r = solve(make_config(weight="unit", segments=18, paths=20000), device=device)[0]
    assert r.ess > 1000 and r.warning is None


def test_infeasible_condition_is_zero_not_an_error(device):
    results = solve(make_config(sweep=dict(arclength=[5.0, 12.0]), segments=6, paths=2000),
                    device=device)
    short, ok = results
    assert not short.feasible and short.value == "0" and short.log10 is None
    assert ok.feasible and ok.log10 is not None


def test_uniform_estimator_is_the_mean_over_valid_paths(device):
    """With W ≡ 1 the dissertation's estimator is exactly 1 whatever the proposal."""
    for midpoint in ("bridge", "uniform", "dissertation"):
        r = solve(make_config(weight="unit", estimator="uniform", midpoint=midpoint,
                              segments=18, paths=4000), device=device)[0]
        assert r.value == "1.0000e+0"
        assert 0.0 < r.valid_fraction <= 1.0


def test_m4_at_q_zero_warns(device):
    """q = 0 with M = 4: G_4 ∝ 1/|q| diverges; the result says so instead of passing a
    floored number off as an estimate."""
    cfg = make_config(segments=4, arclength=20.0, weight="unit", paths=1000,
                      receiver=dict(position=[10, 0, 0], direction=[1, 0, 0]))
    assert np.linalg.norm(first_bc(cfg).q) < 1e-12
    r = solve(cfg, device=device)[0]
    assert "diverges" in r.warning
