"""`receiver.voxel`: the forward solver's n(x_R, S) averaged over a cube about the receiver,
as one voxel of a grid code (MCX-CL) reads it.

Truths: the numpy mirror (the same Philox uniforms), and an independent one: the average
of point solves over the cube by Gauss-Legendre quadrature, in a case where the cube's
average and its centre's value differ by many standard errors.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import fpi_cl
from fpi_cl.config.solve import parse_solve_config
from fpi_cl.errors import UserError
from fpi_cl.model.geometry import boundary_conditions
from fpi_cl.reference.forward import ForwardCase, forward_log_contribution
from tests.solvers.test_forward import ARCLENGTH, RECEIVER, TILTED, physical
from tests.solvers.test_forward_guide import DIFFUSIVE

BRIDGE = dict(guide="bridge", defensive=0.2)


@pytest.mark.opencl
@pytest.mark.parametrize("guide", ["none", "bridge"])
def test_voxel_kernel_equals_its_mirror(device, guide):
    side = 0.8
    cfg = parse_solve_config(physical("integrate", 0.0, paths=4096, segments=20,
                                      medium=dict(sigma_a=0.01, sigma_b=2.0, g=0.5, epsilon=0.0),
                                      receiver=dict(position=RECEIVER, direction="integrate", voxel=side),
                                      forward=dict(BRIDGE, guide=guide)))
    got = fpi_cl.solve(cfg, device)[0]
    bc = boundary_conditions(cfg)[0]
    case = ForwardCase(20, np.asarray(RECEIVER) / bc.ds, np.array([1.0, 0, 0]), None, 2.0 * bc.ds, 0.5,
                       0.0, guide_defensive=0.2, bridge=guide == "bridge", voxel=side / bc.ds)
    lw = forward_log_contribution(case, np.arange(4096), 7) - 3 * math.log(bc.ds) - 0.01 * ARCLENGTH
    w = np.exp(lw)
    assert got.log10 == pytest.approx(math.log10(w.mean()), abs=1e-9)
    assert got.ess == pytest.approx(w.sum() ** 2 / (w * w).sum(), rel=1e-8)
    point = fpi_cl.solve({**cfg.model_dump(exclude_none=True),
                          "receiver": dict(position=RECEIVER, direction="integrate")}, device)[0]
    assert point.log10 != got.log10          # the cube's points are not the centre


def _solve(cfg, device):
    r = fpi_cl.solve(cfg, device)[0]
    return 10 ** r.log10, 10 ** r.log10 * r.rel_stderr


@pytest.mark.opencl
def test_the_voxel_average_equals_the_quadrature_of_point_values(device):
    """DIFFUSIVE (μs 4, g 0, the receiver 3.4 from the source) at S = 8, early: n falls by
    ~e^5 across a cube of side 2 about the receiver, so its average is well above the
    centre's value. The three-point Gauss-Legendre rule per axis integrates the point
    values (27 solves)."""
    side = 2.0
    base = dict(physical("integrate", 0.0, paths=40_000, **DIFFUSIVE, forward=BRIDGE), seed=11,
                arclength=8.0)
    centre = np.asarray(DIFFUSIVE["receiver"]["position"], float)
    cube, cube_se = _solve({**base, "receiver": dict(DIFFUSIVE["receiver"], voxel=side)}, device)
    nodes, weights = np.polynomial.legendre.leggauss(3)
    total, var = 0.0, 0.0
    for i, (xi, wi) in enumerate(zip(nodes, weights)):
        for j, (yj, wj) in enumerate(zip(nodes, weights)):
            for k, (zk, wk) in enumerate(zip(nodes, weights)):
                at = centre + 0.5 * side * np.array([xi, yj, zk])
                v, se = _solve({**base, "seed": 100 + 9 * i + 3 * j + k,
                                "receiver": dict(position=at.tolist(), direction="integrate")}, device)
                total += wi * wj * wk / 8.0 * v
                var += (wi * wj * wk / 8.0 * se) ** 2
    z = (cube - total) / math.hypot(cube_se, math.sqrt(var))
    assert abs(z) < 4, f"cube {cube:.4g} ± {cube_se:.2g}, quadrature {total:.4g} ± {math.sqrt(var):.2g}"
    mid, mid_se = _solve({**base, "receiver": DIFFUSIVE["receiver"]}, device)
    # the test can fail: the centre's value is far from the cube's average here
    assert abs(cube - mid) > 6 * math.hypot(cube_se, mid_se), (cube, mid)


@pytest.mark.opencl
def test_voxel_forward_is_bit_identical_for_batch_and_work_group_sizes(device):
    cfg = physical("integrate", 0.0, paths=50_000, precision="float", **DIFFUSIVE, forward=BRIDGE)
    cfg["receiver"] = dict(DIFFUSIVE["receiver"], voxel=1.0)
    a = fpi_cl.solve(cfg, device)[0]
    b = fpi_cl.solve({**cfg, "batch_paths": 4096, "work_group_size": 8}, device)[0]
    assert (a.value, a.rel_stderr, a.ess) == (b.value, b.rel_stderr, b.ess)


def test_voxel_refusals():
    with pytest.raises(UserError, match="receiver.voxel: averages"):
        parse_solve_config(physical(TILTED, 0.0, receiver=dict(position=RECEIVER, direction=TILTED, voxel=1.0)))
    with pytest.raises(UserError, match="receiver.voxel"):
        parse_solve_config(physical("integrate", 0.0,
                                    receiver=dict(position=RECEIVER, direction="integrate", voxel=0.0)))
    with pytest.raises(UserError, match="receiver.voxel"):
        parse_solve_config(physical("integrate", 0.0,
                                    receiver=dict(position=RECEIVER, direction="integrate", voxel=float("nan"))))
