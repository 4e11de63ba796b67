"""A truncated or mangled .vdb file is refused from its header and grid byte ranges before
OpenVDB reads it (OpenVDB took lengths from a short file as data and allocated up to 11 GB
before its own error); whole files with several grids and file metadata still read."""
from __future__ import annotations

import resource

import numpy as np
import pytest

from fpi_cl.errors import UserError
from fpi_cl.model.media import read_vdb_grid

pyopenvdb = pytest.importorskip("pyopenvdb")


def two_grid_file(path):
    grids = []
    for name, value in (("smoke", 0.25), ("density", 0.5)):
        grid = pyopenvdb.FloatGrid()
        grid.copyFromArray(np.full((12, 10, 8), value, np.float32))
        grid.name = name
        grids.append(grid)
    pyopenvdb.write(str(path), grids=grids, metadata={"creator": "a test", "step": 3})
    return path


def test_whole_files_read(tmp_path):
    path = two_grid_file(tmp_path / "two.vdb")
    values, lo, _, _ = read_vdb_grid(path, "density", "objects.0")
    assert values.shape == (12, 10, 8) and np.all(values == 0.5) and tuple(lo) == (0, 0, 0)


@pytest.mark.parametrize("fraction", [0.0002, 0.004, 0.01, 0.05, 0.3, 0.6, 0.9, 0.999])
def test_truncated_files_are_one_line_without_a_large_allocation(tmp_path, fraction):
    data = two_grid_file(tmp_path / "two.vdb").read_bytes()
    cut = tmp_path / "cut.vdb"
    cut.write_bytes(data[:max(1, int(len(data) * fraction))])
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(UserError) as err:
        read_vdb_grid(cut, "density", "objects.0")
    grown_mib = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
    message = str(err.value)
    assert message.startswith("objects.0.file: ") and "\n" not in message and len(message) < 220
    assert "truncated" in message or "no OpenVDB header" in message, message
    assert grown_mib < 64, grown_mib


def test_offsets_out_of_order_are_refused(tmp_path):
    data = bytearray(two_grid_file(tmp_path / "two.vdb").read_bytes())
    at = data.index(b"Tree_float_5_4_3") + len(b"Tree_float_5_4_3") + 4   # after the parent name
    data[at + 8:at + 16] = (1).to_bytes(8, "little")       # block offset before the grid's
    bad = tmp_path / "bad.vdb"
    bad.write_bytes(bytes(data))
    with pytest.raises(UserError, match="out of order"):
        read_vdb_grid(bad, "smoke", "objects.0")
