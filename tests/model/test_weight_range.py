"""FPI-RT solves whose joints no fit can cover (λ = σ_b Δs N_p beyond the ceiling the renders
use, from a huge σ_b, μ or S/M) are refused with the reason before any condition runs;
narrow joints beyond float resolution are refused by the schema."""
from __future__ import annotations

import pytest

from fpi_cl.errors import UserError
from fpi_cl.model.geometry import boundary_conditions
from fpi_cl.model.weights import check_weight_range
from tests.helpers import make_config


@pytest.mark.parametrize("keys", [dict(arclength=1e300), dict(medium=dict(mu=1e308)),
                                  dict(medium=dict(sigma_b=1e20)), dict(medium=dict(mu=1e5))])
def test_lambda_beyond_the_fits_is_refused(keys):
    medium = {"sigma_a": 0.004, "sigma_b": 0.1, "mu": 1.0, "epsilon": 0.075, **keys.pop("medium", {})}
    cfg = make_config(segments=6, medium=medium, **keys)
    with pytest.raises(UserError, match="λ = σ_b Δs N_p"):
        check_weight_range(cfg, boundary_conditions(cfg))


def test_ordinary_media_pass_and_other_weights_are_not_checked():
    cfg = make_config(segments=6)
    check_weight_range(cfg, boundary_conditions(cfg))
    sw = make_config(segments=6, weight="fpi-sw", arclength=1e300)
    check_weight_range(sw, boundary_conditions(sw))


def test_epsilon_has_a_floor():
    with pytest.raises(UserError, match="medium.epsilon: must be >= 1e-05"):
        make_config(medium=dict(sigma_a=0.0, sigma_b=0.1, mu=1.0, epsilon=1e-300))
