"""Helpers the tests share: configs in the dissertation's validation environment and a
CLI runner."""
from __future__ import annotations

from click.testing import CliRunner

from fpi_cl.cli import app as cli
from fpi_cl.config.solve import parse_solve_config
from fpi_cl.model.geometry import boundary_conditions

# The dissertation's validation environment (Table 5.1, figure 5.14).
VALIDATION = dict(
    medium=dict(sigma_a=0.004, sigma_b=0.1, mu=1.0, epsilon=0.075),
    source=dict(position=[0, 0, 0], direction=[1, 0, 0]),
    receiver=dict(position=[10, 0, 0], direction=[1, 0, 0]),
)


def make_config(**keys):
    """A validated SolveConfig: the validation environment updated with `keys`, solver
    generation unless given (the default rule is tested on its own)."""
    data = {**VALIDATION, "solver": "generation", "arclength": 12.0, "paths": 10000, "seed": 1}
    data.update(keys)
    return parse_solve_config(data)


def first_bc(config):
    return boundary_conditions(config)[0]


def runner():
    # click < 8.2 mixes stderr into stdout unless told not to; 8.2 keeps them apart.
    try:
        return CliRunner(mix_stderr=False)
    except TypeError:
        return CliRunner()


def invoke(*args):
    return runner().invoke(cli.main, [str(a) for a in args])


def assert_axis_pixel_matches_solve(value: float, se: float, solver, segments: int, distance: float,
                                    paths: int = 20000) -> None:
    """A render's on-axis pixel (value ± se) against `solver`'s G integrated over θ (10
    Gauss–Legendre nodes on [0, π/2]) and S (16 in log u over [1e-6, 1], S up to 4 S_min):
    within 4 combined standard errors, with the quadrature's own 1 % (its node-count
    comparison) added."""
    import math
    import numpy as np
    from numpy.polynomial.legendre import leggauss
    from fpi_cl.studies.render_sampler import on_axis_pixel_quadrature
    gt, wt = leggauss(10)
    theta, w_theta = (gt + 1) * np.pi / 4, wt * np.pi / 4
    total, var = on_axis_pixel_quadrature(solver, segments, distance, theta, w_theta, 16, 1e-6, 4.0, paths)
    tol = 4.0 * math.sqrt(se ** 2 + var + (0.01 * total) ** 2)
    assert abs(value - total) < tol, f"render {value:.5g} ± {se:.2g} vs solve quadrature {total:.5g}"
