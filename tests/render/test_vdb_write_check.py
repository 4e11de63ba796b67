"""A grid file is read back before it replaces anything: a short write (a full disk, which
OpenVDB does not report) is an error, and no zero-byte file is left behind."""
from __future__ import annotations

import pytest

from tests.helpers import invoke
from tests.render.test_render_cli import assert_bad

pyopenvdb = pytest.importorskip("pyopenvdb")


def test_a_short_write_is_an_error(tmp_path, monkeypatch):
    def write_nothing(path, grids):
        open(path, "wb").close()            # what a full disk leaves
    monkeypatch.setattr(pyopenvdb, "write", write_nothing)
    out = tmp_path / "c.vdb"
    assert_bad(invoke("make-cloud", out, "--resolution", "8"), "c.vdb", "read back")
    assert not out.exists() and not list(tmp_path.iterdir())


def test_a_good_write_reads_back(tmp_path):
    out = tmp_path / "c.vdb"
    result = invoke("make-cloud", out, "--resolution", "8")
    assert result.exit_code == 0, result.output
    assert len(pyopenvdb.readAll(str(out))[0]) == 1
