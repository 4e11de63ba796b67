"""The analog truths of fpi_cl.crosscheck against densities and closed forms."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import binomtest

from fpi_cl.crosscheck import analog, coupled
from fpi_cl.crosscheck.analog import Medium, Region
from fpi_cl.errors import UserError
from tests.chi2 import assert_chi2, assert_rejects


def _rng(seed):
    return np.random.Generator(np.random.Philox(seed))


def _cos_edges():
    """Cells in cos θ that resolve a forward peak: linear below 0.5, geometric towards 1."""
    return np.concatenate([np.linspace(-1.0, 0.5, 16), 1.0 - np.geomspace(0.5, 1e-5, 30)[1:],
                           [1.0]])


@pytest.mark.parametrize("g", [0.9, 0.5, -0.3, 0.0])
def test_hg_sampler_follows_its_density(g):
    mu = analog.sample_hg(_rng(1), g, 200_000)
    pdf = lambda x: 2.0 * np.pi * analog.hg_pdf(x[:, 0], g)      # per unit cos θ
    assert_chi2(mu[:, None], [_cos_edges()], pdf)
    wrong = lambda x: 2.0 * np.pi * analog.hg_pdf(x[:, 0], g + 0.03)
    assert_rejects(mu[:, None], [_cos_edges()], wrong)


def test_hg_sampler_takes_a_parameter_per_draw():
    g = np.where(np.arange(100_000) % 2 == 0, 0.9, 0.81)
    mu = analog.sample_hg(_rng(2), g, g.size)
    for value in (0.9, 0.81):
        pdf = lambda x: 2.0 * np.pi * analog.hg_pdf(x[:, 0], value)
        assert_chi2(mu[g == value, None], [_cos_edges()], pdf)


@pytest.mark.parametrize("kappa", [2.0, 50.0, 1e4])
def test_vmf_sampler_follows_its_density(kappa):
    mu = analog.sample_vmf(_rng(3), kappa, 200_000)
    edges = np.concatenate([np.linspace(-1.0, 0.0, 5), 1.0 - np.geomspace(1.0, 1e-3 / kappa, 40)[1:],
                            [1.0]])
    pdf = lambda x: 2.0 * np.pi * analog.vmf_pdf(x[:, 0], kappa)
    assert_chi2(mu[:, None], [edges], pdf)
    assert_rejects(mu[:, None], [edges], lambda x: 2.0 * np.pi * analog.vmf_pdf(x[:, 0], 1.1 * kappa))


@pytest.mark.parametrize("lam", [0.05, 0.3, 2.0])
def test_positive_poisson_follows_its_law(lam):
    k = analog.sample_poisson_positive(_rng(4), lam, 100_000)
    pmf = lambda x: np.array([lam ** int(round(v)) * math.exp(-lam) / math.factorial(int(round(v)))
                              / -math.expm1(-lam) for v in x[:, 0]])
    edges = np.arange(0.5, 15.5)
    assert_chi2(k[:, None].astype(float), [edges], pmf, nodes=1)


def test_turn_keeps_the_cosine_and_unit_length():
    rng = _rng(5)
    d = rng.normal(size=(10_000, 3))
    d[:5] = [[0, 0, 1], [0, 0, -1], [1, 0, 0], [0, 1e-9, 1], [0, 0, 1]]
    d /= np.linalg.norm(d, axis=1)[:, None]
    mu = rng.uniform(-1, 1, d.shape[0])
    out = analog.turn(d, mu, rng.uniform(0, 2 * np.pi, d.shape[0]))
    assert np.allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-12)
    assert np.allclose(np.sum(out * d, axis=1), mu, atol=1e-9)


@pytest.mark.parametrize("placement", analog.PLACEMENTS)
def test_without_scattering_all_mass_is_at_the_ballistic_point(placement):
    """σ_b = 0: the end point is S ω_S exactly, n is e^{−σ_a S} over that voxel's volume."""
    medium = Medium(0.02, 0.0, 0.9)
    ends = analog.discrete_end_points(_rng(6), medium, 1000, 12.0, 8, placement)
    assert np.all(ends == [12.0, 0.0, 0.0])
    d = analog.discrete_density(medium, [Region((12, 0, 0), 0.0, 0.5)], 12.0, 8,
                                photons=1000, placement=placement)
    assert d.value[0, 0] == pytest.approx(math.exp(-0.24) / 0.125, rel=1e-14)
    assert d.stderr[0, 0] == 0.0
    c = analog.continuous_density(medium, [Region((12, 0, 0), 0.0, 0.5)], [12.0], photons=1000)
    assert c.value[0, 0] == pytest.approx(math.exp(-0.24) / 0.125, rel=1e-14)


@pytest.mark.parametrize("epsilon", [0.0, 0.3])
def test_one_joint_spreads_the_end_over_a_sphere_by_the_kernel(epsilon):
    """M = 2: x_1 = Δs ω_S, x_2 = x_1 + Δs T_1 with T_1 ~ K(ω_S → ·), so
    n(x) = e^{−σ_a S} δ(|x − x_1| − Δs) / Δs² · K(ω_S · (x − x_1)/Δs), with
    K(μ) = e^{−λ} δ_ε(μ) + Σ_{k≥1} Poisson(k; λ) p_HG(μ; g^k), λ = σ_b Δs: the end point
    lies on the sphere of radius Δs about x_1, its cosine to ω_S follows K."""
    g, lam, ds = 0.7, 1.5, 2.0
    medium = Medium(0.0, lam / ds, g, epsilon)
    n = 100_000
    ends = analog.discrete_end_points(_rng(7), medium, n, 2 * ds, 2, "joints")
    off = ends - [ds, 0.0, 0.0]
    assert np.allclose(np.linalg.norm(off, axis=1), ds, rtol=1e-12)
    mu = off[:, 0] / ds
    kmax = 40
    p_k = [math.exp(-lam) * lam ** k / math.factorial(k) for k in range(kmax)]

    def mixture(x, with_zero):
        out = sum(p_k[k] * 2 * np.pi * analog.hg_pdf(x[:, 0], g ** k) for k in range(1, kmax))
        if with_zero:
            out = out + p_k[0] * 2 * np.pi * analog.vmf_pdf(x[:, 0], 1 / epsilon ** 2)
        return out

    if epsilon == 0:
        straight = np.count_nonzero(mu == 1.0)
        assert binomtest(straight, n, p_k[0]).pvalue > 1e-3
        rest = mu[mu < 1.0]
        assert_chi2(rest[:, None], [_cos_edges()],
                    lambda x: mixture(x, False) / (1 - p_k[0]))
    else:
        assert_chi2(mu[:, None], [_cos_edges()], lambda x: mixture(x, True))
        assert_rejects(mu[:, None], [_cos_edges()],
                       lambda x: mixture(x, False) / (1 - p_k[0]))


@pytest.mark.parametrize("placement", analog.PLACEMENTS)
@pytest.mark.parametrize("epsilon", [0.0, 0.2])
def test_discrete_mean_displacement_matches_its_closed_form(placement, epsilon):
    """E[x_M · ω_S] = Σ_j Δ_j Π_{nodes before j} E[T·T'] (mean cosines multiply)."""
    medium = Medium(0.0, 1.0, 0.9, epsilon)
    s, m, n = 10.0, 20, 40_000
    ends = analog.discrete_end_points(_rng(8), medium, n, s, m, placement)
    exact = analog.discrete_mean_projection(medium, s, m, placement)
    err = ends[:, 0].std() / math.sqrt(n)
    assert abs(ends[:, 0].mean() - exact) < 4 * err


def test_placements_bracket_the_continuous_mean():
    """The closed forms alone: joints loses σ_b Δs of scatterings (first order in 1/M), the
    midpoint and trapezoid placements are second order."""
    medium = Medium(0.0, 1.0, 0.9)
    exact = analog.continuous_mean_projection(medium, 20.0)
    err = {p: [abs(analog.discrete_mean_projection(medium, 20.0, m, p) - exact) for m in (66, 132)]
           for p in analog.PLACEMENTS}
    assert 1.8 < err["joints"][0] / err["joints"][1] < 2.2
    assert 3.6 < err["midpoint"][0] / err["midpoint"][1] < 4.4
    assert 3.6 < err["trapezoid"][0] / err["trapezoid"][1] < 4.4


def test_continuous_moments_match_the_rte():
    """E[x·ω_S] = (1 − e^{−aS})/a and E[|x|²] = 2/a (S − (1 − e^{−aS})/a), a = μs(1 − g)."""
    medium = Medium(0.0, 1.0, 0.9)
    s = np.array([5.0, 15.0])
    n = 40_000
    ends = analog.continuous_end_points(_rng(9), medium, np.tile(s, (n, 1)))
    a = 0.1
    for k, sk in enumerate(s):
        proj, r2 = ends[:, k, 0], np.sum(ends[:, k] ** 2, axis=1)
        assert abs(proj.mean() - analog.continuous_mean_projection(medium, sk)) < 4 * proj.std() / math.sqrt(n)
        exact = 2 / a * (sk - (1 - math.exp(-a * sk)) / a)
        assert abs(r2.mean() - exact) < 4 * r2.std() / math.sqrt(n)
    assert np.all(np.linalg.norm(ends, axis=2) <= s + 1e-9)


def test_continuous_total_is_the_attenuation():
    """A region holding every end point: n V = e^{−σ_a S}; with gates, its gate average."""
    medium = Medium(0.05, 1.0, 0.9)
    region = Region((0, 0, 0), 9.0, 1.0)
    d = analog.continuous_density(medium, [region], [3.0, 6.0], photons=5000, seed=2)
    assert np.allclose(d.value[0] * region.volume, np.exp(-0.05 * np.array([3.0, 6.0])), rtol=1e-12)
    w = analog.continuous_density(medium, [region], [3.0, 6.0], photons=5000, seed=2, gate_width=2.0)
    from fpi_cl.crosscheck.mcx import gate_average_attenuation
    for k, s in enumerate((3.0, 6.0)):
        assert abs(w.value[0, k] * region.volume - gate_average_attenuation(0.05, s, 2.0)) \
            < 4 * w.stderr[0, k] * region.volume


def test_regions_are_voxel_sets_of_one_axial_distance():
    one = Region((9, 0, 0), 0.0, 0.5)
    assert one.volume == 0.125 and one.offsets().tolist() == [[18, 0, 0]]
    ring = Region((5, 5, 0), 0.0, 1.0)
    off = ring.offsets()
    assert len(off) == 12 and np.all(off[:, 0] == 5)
    assert np.allclose(off[:, 1] ** 2 + off[:, 2] ** 2, 25)       # ρ = 5: (±5, 0), (±3, ±4), …
    pts = off * 1.0 + 0.3
    assert ring.contains(pts).all() and not ring.contains(np.array([[5.0, 5.0, 1.0]])).any()
    with pytest.raises(UserError):
        Region((5.2, 5.3, 0.1), 0.0, 1.0).volume


@pytest.mark.parametrize("placement", analog.PLACEMENTS)
def test_coupled_walks_have_the_discrete_law(placement):
    """The paired walks (one Poisson process lumped to the nodes) have the mean
    displacement of the discrete walk, and the continuous photon that of the RTE."""
    medium = Medium(0.0, 1.0, 0.9)
    n, s = 40_000, 10.0
    events = coupled.draw_events(_rng(10), medium, n, 12.0)
    ends = coupled.end_points(events, s, [(20, placement), (7, placement)])
    for e, exact in zip(ends, [analog.continuous_mean_projection(medium, s),
                               analog.discrete_mean_projection(medium, s, 20, placement),
                               analog.discrete_mean_projection(medium, s, 7, placement)]):
        assert abs(e[:, 0].mean() - exact) < 4 * e[:, 0].std() / math.sqrt(n)
        assert np.all(np.linalg.norm(e, axis=1) <= s + 1e-9)


def test_richardson_recovers_a_polynomial_in_one_over_m():
    m = [66, 130, 258]
    v = [1.0 + 2.0 / x - 5.0 / x ** 2 for x in m]
    assert analog.richardson(v, [0, 0, 0], m, 1)[0] == pytest.approx(1.0, abs=1e-12)
    v2 = [1.0 + 3.0 / x ** 2 + 7.0 / x ** 3 for x in m]
    assert analog.richardson(v2, [0, 0, 0], m, 2)[0] == pytest.approx(1.0, abs=1e-12)


def test_bad_input_is_one_clear_error():
    with pytest.raises(UserError, match="placement"):
        analog.placement_nodes(10.0, 4, 1.0, "random")
    with pytest.raises(UserError, match="medium.g"):
        Medium(0.0, 1.0, 1.0)
    with pytest.raises(UserError, match="segments"):
        analog.placement_nodes(10.0, 1, 1.0, "midpoint")


@pytest.mark.parametrize("position", [(9.0, 0.0, 0.0), (5.0, 3.0, 4.0)])
def test_biweight_volume_is_its_integral(position):
    region = Region(position, 2.0, 0.5)
    h = 0.1
    x = np.arange(-2.2, 2.2, h) + h / 2
    yz = np.arange(-7.6, 7.6, h) + h / 2
    y, z = np.meshgrid(yz, yz, indexing="ij")
    rows = []
    for xi in x + position[0]:           # slab by slab, to keep memory small
        pts = np.stack([np.full(y.shape, xi), y, z], axis=-1)
        rows.append(coupled.biweight(pts, region).sum())
    assert sum(rows) * h ** 3 == pytest.approx(coupled.biweight_volume(region), rel=3e-3)
