"""Renders take the generator's options as solves do: `midpoint: uniform` draws other
paths than the default bridge but estimates the same integral (W ≡ 1 against the
random-flight quadrature); `midpoint: dissertation`, whose density is not known, is
refused."""
from __future__ import annotations

import numpy as np
import pytest

from fpi_cl.config.scene import ImagePlane, parse_render_config
from fpi_cl.errors import UserError
from tests.render.test_render import run, unit_weight_quadrature, value_and_se

pytestmark = pytest.mark.opencl

SCENE = dict(segments=6, paths_per_pixel=1 << 15, seed=5, sampler="generator",
             emitter=dict(position=[0, 0, 0], direction=[0, 0, 1]),
             receiver=dict(center=[0, 0, 3], normal=[0, 0, 1], width=2, height=2, pixels=[3, 3],
                           integrate="irradiance"))


def test_uniform_midpoint_equals_random_flight_quadrature(device):
    res = run(device, unit_weight=True, midpoint="uniform", **SCENE)
    bridge = run(device, unit_weight=True, **SCENE)
    assert not np.array_equal(res.records, bridge.records)     # other paths were drawn
    cfg = parse_render_config(SCENE)
    plane = ImagePlane(cfg.receiver)
    value, se = value_and_se(res)
    for pixel in (4, 0, 1):
        row, col = divmod(pixel, 3)
        want = unit_weight_quadrature(cfg, plane.centre(pixel))
        z = (value[row, col] - want) / se[row, col]
        assert abs(z) < 4.0, f"pixel {pixel}: {value[row, col]:.5g} vs quadrature {want:.5g} (z = {z:.2f})"


def test_dissertation_midpoint_is_refused():
    with pytest.raises(UserError, match="midpoint"):
        parse_render_config({**SCENE, "midpoint": "dissertation"})
