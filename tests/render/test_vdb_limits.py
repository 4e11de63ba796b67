"""make-vdb and make-cloud refuse, before allocating, grids they could not build or hold:
more than 256³ dense voxels, or densities beyond float32 (a grid of inf)."""
from __future__ import annotations

import pytest

from tests.helpers import invoke
from tests.render.test_render_cli import assert_bad, write_cube_obj

pytest.importorskip("pyopenvdb")


def test_make_cloud_limits(tmp_path):
    out = tmp_path / "c.vdb"
    assert_bad(invoke("make-cloud", out, "--density", "1e39"), "--density", "float32")
    assert_bad(invoke("make-cloud", out, "--resolution", "512"), "--resolution", "256")
    assert not out.exists()


def test_make_vdb_limits(tmp_path):
    mesh = tmp_path / "cube.obj"
    write_cube_obj(mesh)
    out = tmp_path / "cube.vdb"
    assert_bad(invoke("make-vdb", mesh, out, "--voxel-size", "1e-3"), "--voxel-size", "voxels")
    assert_bad(invoke("make-vdb", mesh, out, "--density", "1e39"), "--density")
    assert not out.exists()
