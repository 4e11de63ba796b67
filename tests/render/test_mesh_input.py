"""Malformed meshes end as one line naming the file, never a traceback or a hang: known
cases through `make-vdb`, and a seeded fuzz of mutated OBJ and PLY files through the
reader (every outcome is a valid mesh or a UserError)."""
from __future__ import annotations

import numpy as np
import pytest

from fpi_cl.errors import UserError
from fpi_cl.io.vdb import read_mesh
from tests.helpers import invoke
from tests.render.test_render_cli import assert_bad, write_cube_obj, write_cube_ply

pytest.importorskip("pyopenvdb")

BAD = {
    "short_vertex.obj": b"v 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    "count_word.ply": b"ply\nformat ascii 1.0\nelement vertex two\nend_header\n",
    "huge_count.ply": (b"ply\nformat ascii 1.0\nelement vertex 99999999999\nproperty float x\n"
                       b"property float y\nproperty float z\nend_header\n0 0 0\n"),
    "bad_type.ply": b"ply\nformat ascii 1.0\nelement vertex 3\nproperty quad x\nend_header\n0 0 0\n",
    "short_list.ply": (b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar\nend_header\n3 0 1 2\n"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_malformed_meshes_are_one_line(tmp_path, name):
    mesh = tmp_path / name
    mesh.write_bytes(BAD[name])
    out = tmp_path / "out.vdb"
    assert_bad(invoke("make-vdb", mesh, out), name)
    assert not out.exists()


def _mutations(data: bytes, rng, count: int):
    tokens = data.split(b" ")
    for _ in range(count):
        t = list(tokens)
        for _ in range(rng.integers(1, 4)):
            i = int(rng.integers(len(t)))
            kind = rng.integers(4)
            if kind == 0:
                del t[i]
            elif kind == 1:
                t[i] = rng.choice([b"x", b"-1", b"1e999", b"nan", b"99999999", b"", b"\n", b"0.5"])
            elif kind == 2:
                t.insert(i, t[int(rng.integers(len(t)))])
            else:
                t[i] = t[i][: int(rng.integers(len(t[i]) + 1))]
        yield b" ".join(t)


@pytest.mark.parametrize("writer, suffix", [(write_cube_obj, ".obj"), (write_cube_ply, ".ply"),
                                            (lambda p: write_cube_ply(p, binary=True), ".ply")])
def test_fuzzed_meshes_read_or_fail_cleanly(tmp_path, writer, suffix):
    data = writer(tmp_path / ("cube" + suffix)).read_bytes()
    rng = np.random.default_rng(11)
    outcomes = {"mesh": 0, "error": 0}
    for k, mutated in enumerate(_mutations(data, rng, 120)):
        path = tmp_path / f"m{k}{suffix}"
        path.write_bytes(mutated)
        try:
            points, tris = read_mesh(path)
        except UserError as err:
            assert "\n" not in str(err) and str(path) in str(err), err
            outcomes["error"] += 1
            continue
        assert points.ndim == 2 and points.shape[1] == 3 and np.all(np.isfinite(points))
        assert tris.ndim == 2 and tris.shape[1] == 3 and 0 <= tris.min() and tris.max() < len(points)
        outcomes["mesh"] += 1
    assert outcomes["error"] > 10      # the mutations do break files


@pytest.mark.parametrize("index", [str(2 ** 70), str(-2 ** 70)])
def test_face_indices_past_int64_are_one_line(tmp_path, index):
    """A face index of 2^70 overflowed numpy's int64 (a traceback); it is a missing vertex."""
    path = tmp_path / "m.obj"
    path.write_text(f"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 {index}\n")
    with pytest.raises(UserError, match="a face refers to a vertex that does not exist"):
        read_mesh(path)
