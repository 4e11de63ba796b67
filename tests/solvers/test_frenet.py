"""solver: frenet-root-solve (the prior work's baseline): the segment matrices of eq. 3.13
are the Frenet rotation exp(Δs K), a polyline converts to (κ, τ) and back exactly, every
accepted path meets the end constraints within the solver's tolerance, failures are
counted; and the benchmark prints all three solvers in one run."""
import numpy as np
import pytest
from scipy.linalg import expm

from tests.helpers import first_bc, make_config
from fpi_cl.studies import bench as bench
from fpi_cl import solve
from fpi_cl.solvers.frenet import (TOLERANCE, FrenetChain, FrenetRootSolver, frames, params_from_tangents,
                           segment_matrix, start_frame)
from fpi_cl.reference import perturb as ref


@pytest.mark.parametrize("kappa, tau, ds", [(1.3, -0.7, 0.4), (0.0, 2.0, 0.3), (5.0, 0.0, 0.18),
                                            (0.0, 0.0, 1.0), (-2.0, 3.0, 0.25)])
def test_segment_matrix_is_the_frenet_rotation(kappa, tau, ds):
    k = np.array([[0, kappa, 0], [-kappa, 0, tau], [0, -tau, 0]])
    u = segment_matrix(kappa, tau, ds)
    assert np.abs(u - expm(ds * k)).max() <= 1e-14
    assert np.abs(u @ u.T - np.eye(3)).max() <= 1e-14 and np.linalg.det(u) == pytest.approx(1.0)


def test_polyline_to_frenet_parameters_and_back():
    bc = first_bc(make_config(segments=30, source=dict(position=[0, 0, 0], direction=[0.6, 0.8, 0.0])))
    steps, ok = ref.seed_chains(np.arange(3), bc.q, bc.n_free, 2, "double")
    f0 = start_frame(bc.source_direction)
    for s in steps[ok]:
        tangents = np.concatenate([[bc.source_direction], s, [bc.receiver_direction]])
        kappa, tau = params_from_tangents(tangents, f0, bc.ds)
        back = frames(f0, segment_matrix(kappa, tau, bc.ds))[:, 0, :]
        assert np.abs(back - tangents).max() <= 1e-12


@pytest.mark.opencl      # the chains' seed paths come from the device
@pytest.mark.parametrize("segments", [8, 20])
def test_accepted_paths_meet_the_end_constraints(segments):
    cfg = make_config(solver="frenet-root-solve", segments=segments)
    bc = first_bc(cfg)
    chain = FrenetRootSolver(cfg).make_chains(bc, 1, seed=3)[0]
    xs, xr = np.array(bc.source_position), np.array(bc.receiver_position)
    for _ in range(25):
        chain.step()
        pts = chain.points()
        assert np.abs(np.linalg.norm(np.diff(pts, axis=0), axis=1) - bc.ds).max() <= 1e-12
        assert np.abs(pts[0] - xs).max() == 0.0
        assert np.abs(pts[1] - (xs + bc.ds * np.array(bc.source_direction))).max() <= 1e-12
        pos_err, dir_err = chain.constraint_error()
        assert pos_err <= 10 * TOLERANCE and dir_err <= 10 * TOLERANCE
        assert np.abs(pts[-1] - xr).max() <= 10 * TOLERANCE * bc.ds
    assert chain.attempts >= 25 and 0 <= chain.failures < chain.attempts


@pytest.mark.opencl
def test_a_failed_solve_restarts_from_the_seed():
    cfg = make_config(solver="frenet-root-solve", segments=10)
    bc = first_bc(cfg)
    chain = FrenetRootSolver(cfg).make_chains(bc, 1, seed=1)[0]
    seed = chain.kappa.copy()
    for _ in range(200):
        before = chain.failures
        chain.perturb()
        if chain.failures > before:
            assert np.array_equal(chain.kappa, seed)
            return
    pytest.fail("no root solve failed in 200 moves")


@pytest.mark.opencl
def test_solve_reports_failure_rate_and_the_caveat():
    cfg = make_config(solver="frenet-root-solve", segments=12, paths=24, weight="fpi-rt",
                      chain=dict(length=12, burn_in=0))
    r = solve(cfg)[0]
    assert r.paths == 24 and r.extra["chains"] == 2
    assert 0.0 <= r.extra["failure_rate"] < 1.0
    assert r.extra["failures"] == round(r.extra["failure_rate"] * r.extra["attempts"])
    assert r.extra["attempts"] >= 24 and "throughput comparison" in r.warning
    assert r.log10 is not None and r.paths_per_second > 0
    again = solve(cfg)[0]
    assert again.value == r.value and again.extra["failures"] == r.extra["failures"]


@pytest.mark.opencl
def test_bench_prints_all_three_solvers_in_one_run(device):
    lines = []
    rows = bench.run(device=device, segments=(12,), paths=24, precisions=("float",), echo=lines.append)
    assert [r["solver"] for r in rows] == ["generation", "perturbation", "frenet-root-solve"]
    assert all(r["paths_per_second"] > 0 for r in rows)
    assert rows[1]["vs_generation"] > 0 and 0 <= rows[2]["failure_rate"] < 1
    assert any("frenet-root-solve" in ln for ln in lines)
    only = bench.run(device=device, segments=(12,), paths=24, precisions=("float",), echo=lines.append,
                     solvers=("generation",))
    assert [r["solver"] for r in only] == ["generation"]


def test_progress_counts_the_burn_in_and_fills_exactly(monkeypatch):
    """With few paths the burn-in is most of the run: the bar moves through it (it stood
    still for minutes at `paths: 4` and the default burn-in) and ends at `paths`."""
    cfg = make_config(solver="frenet-root-solve", segments=12, paths=8, weight="fpi-rt",
                      chain=dict(length=4, burn_in=12))
    moves, seen = [], []
    real_step = FrenetChain.step

    def step(self):
        moves.append(1)
        real_step(self)
    monkeypatch.setattr(FrenetChain, "step", step)
    steps = []
    solve(cfg, progress=lambda n: (steps.append(n), seen.append(len(moves))))
    assert sum(steps) == 8
    assert seen[0] <= 12, seen       # reported during the first chain's burn-in
