"""Appendix-C diagnostics: the ground truth of C.3 (the f_M recursion of eq. C.1 against
the Rayleigh–Treloar closed form, and the e_0 law against the generation solver's
weighted paths), the autocorrelation estimator on a process with a known answer, the
annealed-importance-sampling reference against generation, and the commands."""
import json
import math

import numpy as np
import pytest

from tests.helpers import first_bc, invoke, make_config
from fpi_cl import solve
from fpi_cl.analytic.random_flight import treloar_density
from fpi_cl.studies.perturbation import (annealed_estimate, autocorrelation, chi_square, e0_axis,
                                        e0_bin_probabilities, e0_cdf, e0_density, f_recursion,
                                        f_recursion_eval, integrated_time, running_log_mean,
                                        slice_log_weights, smooth_seed_steps)
from fpi_cl.reference import generate_paths

CONFIG = "configs/perturbation/appendix_c.yaml"


@pytest.mark.parametrize("order", [3, 4, 5, 7, 10])
def test_f_recursion_is_r_times_the_treloar_density(order):
    """Eq. C.1's recursion from f_3, in exact rationals, is r p_n(r) up to a constant."""
    pieces = f_recursion(order)
    r = np.linspace(0.03, order - 0.03, 29)
    ratio = np.array([f_recursion_eval(pieces, x) / float(x * treloar_density(order, x)) for x in r])
    assert np.ptp(ratio) <= 1e-12 * ratio.mean()


def test_f4_is_not_as_printed():
    """The recursion gives f_4 = (4 - r)²/2 on [2, 4] (eq. C.1 prints (2 - r)²/2)."""
    pieces = f_recursion(4)
    for r in (2.3, 3.1, 3.9):
        assert f_recursion_eval(pieces, r) == pytest.approx((4 - r) ** 2 / 2, rel=1e-14)


def test_e0_law_is_a_distribution():
    from scipy.integrate import simpson
    for n_free, q in [(8, 3.0), (64, 53.0), (20, 0.4)]:
        x = np.linspace(-1, 1, 801)
        dens = e0_density(n_free, q, x)
        assert (dens >= 0).all() and simpson(dens, x=x) == pytest.approx(1.0, abs=1e-6)
        cdf = e0_cdf(n_free, q, x[::100])
        assert cdf[0] == 0.0 and cdf[-1] == pytest.approx(1.0) and (np.diff(cdf) > 0).all()
        pieces = [simpson(dens[i:i + 101], x=x[i:i + 101]) for i in range(0, 800, 100)]
        assert np.allclose(np.diff(cdf), pieces, atol=1e-6)
    assert np.allclose(e0_density(10, 0.0, [-1, 0, 1]), 0.5)


def test_e0_law_matches_generated_paths_weighted_by_their_mass_factor():
    """The generator with weights ∏F is an unbiased sampler of μ_N^q (tested against the
    random-flight identity): its weighted e_0 histogram must follow the exact law."""
    cfg = make_config(segments=10, medium=dict(sigma_a=0.0, sigma_b=0.1, mu=1.0, epsilon=0.075))
    bc = first_bc(cfg)
    _, beta, log_f, valid = generate_paths(np.arange(200_000), bc.q, bc.n_free, 9, 0, "double")
    w = np.where(valid, np.exp(log_f - log_f[valid].max()), 0.0)
    e0 = beta[:, 3] @ e0_axis(bc)
    edges = np.linspace(-1, 1, 11)
    probs = e0_bin_probabilities(bc.n_free, float(np.linalg.norm(bc.q)), edges)
    idx = np.clip(np.digitize(e0, edges) - 1, 0, 9)
    for b in range(10):
        x = w * (idx == b)
        est = x.sum() / w.sum()
        # ratio estimator's standard error
        se = math.sqrt(np.sum((x - est * w) ** 2)) / w.sum()
        assert abs(est - probs[b]) <= 4 * se + 1e-6, (b, est, probs[b], se)
    assert (probs > 0.05).sum() >= 3        # the test sees the shape, not one bin


def test_chi_square_merges_sparse_bins():
    probs = np.array([0.001, 0.002, 0.5, 0.497])
    stat, dof, p = chi_square(np.array([0, 1, 499, 500]), probs)
    assert dof == 1 and 0.0 < p <= 1.0
    stat, dof, p = chi_square(np.array([0, 0, 1000, 0]), probs)
    assert p < 1e-100


def test_integrated_time_of_an_ar1_process():
    """AR(1) with coefficient φ has τ_int = (1 + φ)/(1 − φ) = 9 for φ = 0.8."""
    rng = np.random.default_rng(4)
    phi, steps, chains = 0.8, 20_000, 32
    x = np.zeros((steps, chains))
    noise = rng.standard_normal((steps, chains))
    for t in range(1, steps):
        x[t] = phi * x[t - 1] + noise[t]
    tau, window = integrated_time(autocorrelation(x, 200))
    assert tau == pytest.approx(9.0, rel=0.1) and window < 200


def test_slice_and_running_means():
    trace = np.log(np.arange(1, 13, dtype=float)).reshape(6, 2)   # W = 1..12, states x chains
    assert running_log_mean(trace)[-1] == pytest.approx(math.log(6.5))
    assert running_log_mean(trace)[0] == pytest.approx(math.log(1.5))
    slices = slice_log_weights(trace, 6, 10, np.random.default_rng(0))
    assert set(np.round(np.exp(slices))) <= {36.0, 42.0}             # 1+3+..+11, 2+4+..+12


def test_smooth_seed_meets_the_constraints():
    bc = first_bc(make_config(segments=66))
    steps = smooth_seed_steps(bc)
    assert np.abs(np.linalg.norm(steps, axis=1) - 1).max() <= 1e-12
    assert np.abs(steps.sum(axis=0) - bc.q).max() <= 1e-9


@pytest.mark.opencl
@pytest.mark.parametrize("weight, segments", [("fpi-sw", 10), ("fpi-rt", 6)])
def test_annealed_estimate_agrees_with_generation(device, weight, segments):
    """Where generation is healthy, the annealing reference agrees with it: it is an
    unbiased estimator that the coiling study can lean on where generation is not."""
    cfg = make_config(solver="perturbation", weight=weight, segments=segments, seed=5)
    gen = solve(cfg.model_copy(update={"solver": "generation"}), device=device, paths=1 << 21)[0]
    a = annealed_estimate(cfg, device, chains=1024, temperatures=1500, moves=4, schedule_power=2.0)
    assert gen.ess >= 100 and a["ess"] >= 100
    v_gen, v_a = 10 ** gen.log10, 10 ** a["log10"]
    z = (v_a - v_gen) / math.hypot(a["rel_stderr"] * v_a, gen.rel_stderr * v_gen)
    assert abs(z) <= 4.0, (z, a, gen.value)


@pytest.mark.slow
@pytest.mark.opencl
def test_perturb_diagnostics_command_writes_every_part(tmp_path):
    out = tmp_path / "diag"
    result = invoke("perturb-diagnostics", CONFIG, "--out", out, "--quick")
    assert result.exit_code == 0, result.output
    for stem in ("c1_slice_histograms", "c2_running_average", "c3_e0_distribution", "autocorrelation"):
        assert (out / f"{stem}.png").stat().st_size > 1000
        assert (out / f"{stem}.csv").read_text().count("\n") > 3
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["c3"]) == {"12.0", "50.0", "100.0", "1000.0"}
    assert all(v["p_value"] > 1e-4 for v in summary["c3"].values())
    assert summary["autocorrelation"]["tau_int_log_w"] >= 1.0
    assert set(summary["c1"]) == {"1000", "2000", "5000"}
    assert summary["provenance"]["config_file"] == str(CONFIG)
    assert summary["provenance"]["seed"] == summary["provenance"]["config"]["seed"]
    assert "tau_int(log W)" in result.stdout


@pytest.mark.opencl
def test_perturb_coiling_command_small(tmp_path):
    result = invoke("perturb-coiling", CONFIG, "--out", tmp_path, "--segments", "6",
                     "--precision", "float", "--max-paths", "4e4", "--chains", "16", "--no-annealing")
    assert result.exit_code == 0, result.output
    rows = json.loads((tmp_path / "coiling_float.json").read_text())
    record = rows[0]["provenance"]
    assert record["config_file"] == str(CONFIG) and record["fpi_cl_version"]
    assert all(r["provenance"] == record for r in rows)
    kinds = {(r["solver"], r["seed_kind"], r["reproject_every"]) for r in rows}
    assert kinds == {("generation", "", ""), ("perturbation", "generated", 100),
                     ("perturbation", "generated", 0), ("perturbation", "smooth", 100)}
    assert (tmp_path / "coiling_float.png").exists() and (tmp_path / "coiling_float_relaxation_m6.png").exists()


def test_diagnostics_bad_input_is_one_line(tmp_path):
    result = invoke("perturb-diagnostics", tmp_path / "missing.yaml", "--out", tmp_path)
    assert result.exit_code == 2 and "missing.yaml" in result.stderr and "Traceback" not in result.stderr
    (tmp_path / "file").write_text("x")
    result = invoke("perturb-diagnostics", CONFIG, "--out", tmp_path / "file")
    assert result.exit_code == 2 and "--out" in result.stderr
