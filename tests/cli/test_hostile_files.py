"""Files as an adversarial user hands them over (found by a sweep of ~1000 hostile inputs):
each is one line on stderr and exit code 2, with nothing written."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from fpi_cl.errors import UserError
from fpi_cl.model.media import read_vdb_grid
from tests.helpers import invoke
from tests.render.test_render_cli import write_scene

CLOUD = Path(__file__).resolve().parents[2] / "configs" / "render" / "cloud.vdb"
TETRA = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"


def one_line(result, *words):
    assert result.exit_code == 2, (result.exit_code, result.output)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    for w in words:
        assert w in lines[0], lines[0]


def test_a_fifo_or_a_device_as_config_is_refused_without_reading_it(tmp_path):
    fifo = tmp_path / "f.yaml"
    os.mkfifo(fifo)                      # reading it would wait for a writer forever
    one_line(invoke("solve", fifo), "not a regular file")
    one_line(invoke("solve", "/dev/zero"), "not a regular file")


def test_make_vdb_refuses_to_write_over_its_mesh(tmp_path):
    mesh = tmp_path / "m.obj"
    mesh.write_text(TETRA)
    one_line(invoke("make-vdb", mesh, mesh), "OUT.vdb", "is the input file")
    assert mesh.read_text() == TETRA
    one_line(invoke("make-vdb", mesh, tmp_path / "a\nb.vdb"), "control characters")


def test_a_mesh_too_small_for_openvdb_is_one_line(tmp_path):
    mesh = tmp_path / "tiny.obj"
    mesh.write_text("v 0 0 0\nv 1e-30 0 0\nv 0 1e-30 0\nv 0 0 1e-30\n" + TETRA[TETRA.index("f"):])
    one_line(invoke("make-vdb", mesh, tmp_path / "g.vdb"), "--voxel-size", "too small")
    assert not (tmp_path / "g.vdb").exists()


@pytest.mark.parametrize("header, body", [
    ("element vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
     "element face 1\nproperty list float int vertex_indices\nend_header\n", "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"),
    ("element vertex 3\nend_header", ""),
])
def test_ply_headers_that_were_tracebacks(tmp_path, header, body):
    mesh = tmp_path / "m.ply"
    mesh.write_text("ply\nformat ascii 1.0\n" + header + body)
    one_line(invoke("make-vdb", mesh, tmp_path / "g.vdb"), "m.ply", "PLY")


@pytest.mark.parametrize("offset", [20000, 60000])
def test_corrupt_grid_data_is_one_line(tmp_path, offset):
    """Data blocks that do not decompress: OpenVDB raised RuntimeError (a traceback)."""
    data = bytearray(CLOUD.read_bytes())
    data[offset:offset + 64] = b"\xff" * 64
    bad = tmp_path / "bad.vdb"
    bad.write_bytes(bytes(data))
    with pytest.raises(UserError, match="grid 'density' cannot be read"):
        read_vdb_grid(bad, "density", "objects.0")


def test_an_os_refusal_is_one_line(tmp_path, monkeypatch):
    """What the system refuses on a named file (here a permission, which root would not
    see) is the user's input, not a bug."""
    import fpi_cl.io.vdb as vdb

    def refuse(path):
        raise PermissionError(13, "Permission denied", str(path))
    monkeypatch.setattr(vdb, "read_mesh", refuse)
    one_line(invoke("make-vdb", tmp_path / "m.obj", tmp_path / "g.vdb"), "m.obj: Permission denied")


def test_a_folder_where_a_render_file_goes_is_refused_before_rendering(tmp_path):
    scene = write_scene(tmp_path)
    out = tmp_path / "out"
    (out / "scene.png").mkdir(parents=True)
    one_line(invoke("render", scene, "--out", out), "scene.png is a directory")
    assert sorted(p.name for p in out.iterdir()) == ["scene.png"]


def test_a_folder_where_the_validation_report_goes_is_refused_before_running(tmp_path):
    from tests.studies.test_validate import write
    cfg = write(tmp_path)
    out = tmp_path / "vo"
    (out / "validation.md").mkdir(parents=True)
    one_line(invoke("validate", cfg, "--out", out), "validation.md: is a directory")
    assert not (out / "csv").exists() or not any((out / "csv").iterdir())


def test_grid_data_that_crash_openvdb_are_one_line(tmp_path):
    """300 random bytes in the data blocks: OpenVDB crashed the process (SIGSEGV, no
    message) for half of such files; it parses in a child process now, so each file either
    reads or is one line naming it."""
    import numpy as np
    source = CLOUD.read_bytes()
    outcomes = []
    for seed in range(1, 7):
        rng = np.random.default_rng(seed)
        data = bytearray(source)
        at = int(rng.integers(400, len(data) - 300))
        data[at:at + 300] = rng.integers(0, 256, 300, dtype=np.uint8).tobytes()
        bad = tmp_path / f"g{seed}.vdb"
        bad.write_bytes(bytes(data))
        try:
            values, *_ = read_vdb_grid(bad, "density", "objects.0")
            outcomes.append("read")
        except UserError as err:
            message = str(err)
            assert message.startswith("objects.0.file: ") and str(bad) in message and "\n" not in message
            outcomes.append("crashed" if "crashed" in message else "refused")
    assert "crashed" in outcomes, outcomes     # the case this guards against did occur


@pytest.mark.parametrize("far", ["1e39", "1e300"])
def test_mesh_coordinates_past_float32_are_one_line(tmp_path, far):
    """A vertex at 1e39 (past float32) made the level set run without end; one at 1e300,
    even unused, overflowed numpy (a warning above the error)."""
    mesh = tmp_path / "m.obj"
    mesh.write_text(TETRA + f"v {far} 0 0\n")
    one_line(invoke("make-vdb", mesh, tmp_path / "g.vdb"), "at most 1e+30")


@pytest.mark.parametrize("out", ["", "newdir/"])
def test_solve_out_must_name_a_file(tmp_path, out):
    """'' sent the results to stdout and 'newdir/' wrote a file named newdir, silently."""
    cfg = tmp_path / "c.yaml"
    cfg.write_text("solver: generation\nsegments: 6\npaths: 100\narclength: 12\n")
    one_line(invoke("solve", cfg, "--out", out), "--out", "names no file")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.yaml"]


def test_validation_sizes_are_checked_before_the_study(tmp_path):
    """convergence.paths 1e30 and a 300-character name were refused only after the study
    had run (and the name after everything was computed)."""
    from tests.studies.test_validate import SMALL
    from fpi_cl.config.validation import parse_validation_config
    with pytest.raises(UserError, match=r"convergence.paths: must hold counts <= 9007199254740992"):
        parse_validation_config({**SMALL, "convergence": {"paths": [1e30]}})
    with pytest.raises(UserError, match="name"):
        parse_validation_config({**SMALL, "name": "n" * 300})


def test_tiny_fpi_sw_scattering_and_huge_coefficients_are_refused(tmp_path):
    """σ_b 1e-300 with FPI-SW overflowed α in float (a numpy warning, then value 0 where
    double gives 1e-2.9e299); coefficients past 1e30 and scales below 1e-30 likewise."""
    cfg = tmp_path / "c.yaml"
    cfg.write_text("weight: fpi-sw\nsolver: generation\nsegments: 6\npaths: 100\narclength: 12\n"
                   "medium: {sigma_b: 1e-300}\n")
    one_line(invoke("solve", cfg), "α = 1/(σ_b μ Δs)", "exceeds 1e30")
    from fpi_cl.config.scene import parse_render_config
    for bad, key in (({"medium": {"sigma_a": 1e300}}, "medium.sigma_a"),
                     ({"objects": [{"type": "sphere", "center": [0, 0, 10], "radius": 1.0,
                                    "sigma_a": 1e300}]}, "sigma_a")):
        with pytest.raises(UserError, match=key):
            parse_render_config(bad)


def test_perturb_coiling_chains_have_a_limit(tmp_path):
    result = invoke("perturb-coiling", "x.yaml", "--chains", "1e30")
    assert result.exit_code == 2 and "--chains" in result.stderr


@pytest.mark.parametrize("text", [
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 1 1\n",                         # repeated index
    "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n",                         # a line
    "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n",       # a flat sheet
])
def test_meshes_that_enclose_nothing_are_refused(tmp_path, text):
    """They gave a grid of one voxel, a line or a sheet of voxels, with exit 0."""
    mesh = tmp_path / "m.obj"
    mesh.write_text(text)
    one_line(invoke("make-vdb", mesh, tmp_path / "g.vdb"), "encloses no volume")
    assert not (tmp_path / "g.vdb").exists()


@pytest.mark.parametrize("face", ["-3 0 2 1", "3 0.5 2.7 1.2"])
def test_ply_face_lists_must_be_counts_and_integers(tmp_path, face):
    """A negative list length gave a garbage grid; float indices were truncated silently."""
    kind = "float" if "." in face else "int"
    mesh = tmp_path / "m.ply"
    mesh.write_text("ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
                    f"property float z\nelement face 1\nproperty list uchar {kind} vertex_indices\n"
                    "end_header\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n" + face + "\n")
    one_line(invoke("make-vdb", mesh, tmp_path / "g.vdb"), "m.ply")


@pytest.mark.parametrize("name", ["", "a\nb"])
def test_grid_names_a_render_can_use(tmp_path, name):
    one_line(invoke("make-cloud", tmp_path / "c.vdb", "--resolution", "8", "--grid", name), "--grid")
