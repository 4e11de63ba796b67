"""`fpi-cl render`, `make-vdb`, `make-cloud` (docs/method.md §6, §7): bad scenes give exit 2, one
stderr line and nothing written; a render writes NAME.exr (linear, with its log10 scale),
NAME.png (normalised log), NAME_error.exr and NAME.json atomically; Ctrl-C keeps the
renders that finished; mesh and cloud grids read back as fog volumes. Renders are tiny."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.helpers import invoke
from fpi_cl.io.images import SCALE_ATTRIBUTE, read_exr
from fpi_cl.render.renderer import Renderer

pyopenvdb = pytest.importorskip("pyopenvdb")
OpenImageIO = pytest.importorskip("OpenImageIO")

REPO = Path(__file__).resolve().parents[2]
BUNNY = REPO.parent / "shared" / "data" / "stanford-bunny.obj"

SCENE = dict(segments=6, paths_per_pixel=256, seed=1,
             emitter=dict(position=[0, 0, 0], direction=[0, 0, 1]),
             receiver=dict(center=[0, 0, 4], normal=[0, 0, 1], up=[0, 1, 0], width=3, height=2,
                           pixels=[5, 3], integrate="irradiance"),
             arclength=dict(max_factor=4.0),
             medium=dict(sigma_a=0.04, sigma_b=0.5, mu=1.0, epsilon=0.3),
             output=dict(name="scene"))


def merged(base, changes):
    out = dict(base)
    for k, v in changes.items():
        out[k] = merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def write_scene(tmp_path, changes=None, name="scene.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(merged(SCENE, changes or {})))
    return path


def write_grid(path, values, name="density", voxel=0.5, origin=(0, 0, 0), background=0.0):
    grid = pyopenvdb.FloatGrid(background)
    grid.copyFromArray(np.ascontiguousarray(values, np.float32), ijk=origin, tolerance=0.0)
    grid.transform = pyopenvdb.createLinearTransform(voxelSize=voxel)
    grid.name = name
    pyopenvdb.write(str(path), grids=[grid])
    return path


def assert_bad(result, *names, out: Path | None = None):
    assert result.exit_code == 2, (result.exit_code, result.output, result.exception)
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: ")
    for name in names:
        assert str(name) in lines[0], (name, lines[0])
    assert "Traceback" not in result.output
    if out is not None:
        assert not out.exists() or not any(out.iterdir())


def _vdb_object(tmp_path, **keys):
    path = write_grid(tmp_path / "cube.vdb", np.ones((4, 4, 4)))
    return dict(dict(type="vdb", file=str(path), grid="density", sigma_b=1.0), **keys)


BAD_SCENES = [
    ("missing VDB file", lambda tp: {"objects": [dict(type="vdb", file="nope.vdb")]},
     ["objects.0.file", "nope.vdb"]),
    ("unknown grid name", lambda tp: {"objects": [_vdb_object(tp, grid="smoke")]},
     ["objects.0.grid", "smoke", "density"]),
    ("plane facing away", lambda tp: {"receiver": {"normal": [0, 0, -1]}},
     ["receiver.normal", "faces away"]),
    ("zero pixels", lambda tp: {"receiver": {"pixels": [0, 3]}}, ["receiver.pixels"]),
    ("one pixel count", lambda tp: {"receiver": {"pixels": [3]}}, ["receiver.pixels"]),
    ("unknown key", lambda tp: {"receiver": {"colour": 1}}, ["receiver.colour", "unknown key"]),
    ("unknown object type", lambda tp: {"objects": [dict(type="cube")]}, ["objects.0.type"]),
    ("negative radius", lambda tp: {"objects": [dict(type="sphere", center=[0, 0, 2], radius=-1)]},
     ["objects.0.radius"]),
    ("M = 4", lambda tp: {"segments": 4}, ["segments", ">= 5"]),
    ("up along the normal", lambda tp: {"receiver": {"up": [0, 0, 3]}}, ["receiver.up"]),
    ("non-unit normal", lambda tp: {"receiver": {"normal": [0, 0, 2]}}, ["receiver.normal"]),
    ("bad integrate", lambda tp: {"receiver": {"integrate": "sum"}}, ["receiver.integrate"]),
    ("max_factor <= 1", lambda tp: {"arclength": {"max_factor": 1.0}}, ["arclength.max_factor"]),
    ("output name with a directory", lambda tp: {"output": {"name": "../x"}}, ["output.name"]),
]


@pytest.mark.parametrize("what, changes, names", BAD_SCENES, ids=[b[0] for b in BAD_SCENES])
def test_bad_scene(tmp_path, what, changes, names):
    path = write_scene(tmp_path, changes(tmp_path))
    out = tmp_path / "out"
    assert_bad(invoke("render", path, "--out", out), *names, out=out)


def test_bad_grids(tmp_path):
    out = tmp_path / "out"
    sdf = write_grid(tmp_path / "sdf.vdb", -np.ones((3, 3, 3)), background=0.3)
    neg = write_grid(tmp_path / "neg.vdb", -np.ones((3, 3, 3)))
    junk = tmp_path / "junk.vdb"
    junk.write_text("not a grid")
    for file, words in ((sdf, ["background"]), (neg, ["negative"]), (junk, ["OpenVDB"])):
        path = write_scene(tmp_path, {"objects": [dict(type="vdb", file=str(file))]})
        assert_bad(invoke("render", path, "--out", out), "objects.0", *words, out=out)


def test_every_config_is_checked_before_rendering(tmp_path):
    good = write_scene(tmp_path, name="good.yaml")
    bad = write_scene(tmp_path, {"objects": [dict(type="vdb", file="missing.vdb")],
                                 "output": {"name": "bad"}}, name="bad.yaml")
    out = tmp_path / "out"
    assert_bad(invoke("render", good, bad, "--out", out), "bad.yaml", "missing.vdb", out=out)
    same = write_scene(tmp_path, name="same.yaml")
    assert_bad(invoke("render", good, same, "--out", out), "output.name", out=out)


@pytest.mark.opencl
def test_set_overrides_config_keys(tmp_path):
    """--set KEY.SUB=VALUE (repeatable) sets keys of every config before it is checked;
    the sidecar has the resolved config and the sampler it used."""
    path = write_scene(tmp_path)
    out = tmp_path / "out"
    result = invoke("render", path, "--out", out, "--set", "receiver.pixels=[2, 4]",
                    "--set", "sampler=generator", "--set", "medium.epsilon=0.5")
    assert result.exit_code == 0, (result.output, result.stderr)
    side = json.loads((out / "scene.json").read_text())
    assert side["config"]["receiver"]["pixels"] == [2, 4] and side["sampler"] == "generator"
    assert side["config"]["receiver"]["width"] == 3 and side["config"]["medium"]["epsilon"] == 0.5
    assert read_exr(out / "scene.exr", "log10")[0].shape == (4, 2)


@pytest.mark.parametrize("setting, names", [
    ("sampler", ["--set sampler", "KEY=VALUE"]),
    ("receiver.pixels.x=3", ["receiver.pixels", "not a mapping"]),
    ("sampler=fast", ["sampler", "guided"]),
    ("segments=[1", ["--set segments=[1", "invalid YAML"]),
    ("a..b=1", ["KEY=VALUE"]),
])
def test_bad_settings(tmp_path, setting, names):
    out = tmp_path / "out"
    assert_bad(invoke("render", write_scene(tmp_path), "--out", out, "--set", setting), *names, out=out)


def test_fpi_sw_needs_a_scattering_background(tmp_path):
    out = tmp_path / "out"
    result = invoke("render", write_scene(tmp_path, {"weight": "fpi-sw", "medium": {"sigma_b": 0.0}}),
                    "--out", out)
    assert_bad(result, "medium.sigma_b", "fpi-sw", out=out)


def test_render_writes_images_and_sidecar(tmp_path):
    path = write_scene(tmp_path)
    out = tmp_path / "out"
    result = invoke("render", path, "--out", out, "--paths-per-pixel", 512, "--seed", 4)
    assert result.exit_code == 0, (result.output, result.stderr)
    assert "scene.png" in result.stdout and str(out) in result.stdout
    names = sorted(p.name for p in out.iterdir())
    assert names == ["scene.exr", "scene.json", "scene.png", "scene_error.exr"]
    side = json.loads((out / "scene.json").read_text(),
                      parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert side["seed"] == 4 and side["paths_per_pixel"] == 512
    assert side["paths"] == 5 * 3 * 512
    assert side["config"]["receiver"]["pixels"] == [5, 3]
    for key in ("device", "seconds", "error", "philox", "weights", "value", "exr"):
        assert key in side
    err = side["error"]
    assert set(err["ess_quantiles"]) == {"min", "p01", "p10", "p50", "p90", "max"}
    if err["pixels_ess_below_100"]:
        assert "effective sample size" in side["warning"]
    # the EXR holds value / 10^scale; its brightest pixel is the sidecar's maximum
    pixels, attrs = read_exr(out / "scene.exr")
    assert pixels.shape == (3, 5)
    scale = attrs[SCALE_ATTRIBUTE]
    assert scale == side["exr"]["log10_scale"]
    assert math.log10(float(pixels.max())) + scale == pytest.approx(side["value"]["log10_max"], abs=1e-6)
    log10, _ = read_exr(out / "scene.exr", "log10")
    np.testing.assert_allclose(log10, np.log10(pixels.astype(float)) + scale, rtol=0, atol=1e-5)
    error, _ = read_exr(out / "scene_error.exr")
    assert error.shape == (3, 5) and np.all((error > 0) & (error < 1))
    png = OpenImageIO.ImageInput.open(str(out / "scene.png"))
    img = png.read_image(OpenImageIO.UINT8)
    png.close()
    assert img.shape[:2] == (3, 5) and img.max() == 255 and img.min() == 0
    # PNG = normalised log value, EXR = linear: the same ordering of pixels
    log_exr = np.log10(pixels)
    norm = (log_exr - log_exr.min()) / (log_exr.max() - log_exr.min())
    np.testing.assert_allclose(img[:, :, 0] / 255.0, norm, atol=0.6 / 255 + 1e-6)


@pytest.mark.opencl
def test_values_beyond_float_range_survive(tmp_path, device):
    """M = 66 FPI-RT values are ~1e+30 and far beyond; the EXR's scale keeps them."""
    path = write_scene(tmp_path, {"segments": 66, "paths_per_pixel": 64,
                                  "medium": {"epsilon": 0.075, "sigma_b": 0.1}})
    out = tmp_path / "out"
    assert invoke("render", path, "--out", out).exit_code == 0
    side = json.loads((out / "scene.json").read_text())
    pixels, attrs = read_exr(out / "scene.exr")
    assert side["value"]["log10_max"] > 25
    assert np.all(np.isfinite(pixels)) and pixels.max() >= 1.0 and pixels.max() < 10.0
    assert attrs[SCALE_ATTRIBUTE] > 25
    log10, _ = read_exr(out / "scene.exr", "log10")
    assert float(log10.max()) == pytest.approx(side["value"]["log10_max"], abs=1e-4)


@pytest.mark.opencl
def test_interrupt_keeps_finished_renders(tmp_path, monkeypatch):
    first = write_scene(tmp_path, {"output": {"name": "first"}}, name="first.yaml")
    second = write_scene(tmp_path, {"output": {"name": "second"}}, name="second.yaml")
    real_run = Renderer.run
    calls = []

    def run(self, progress=None, time_limit=None):
        calls.append(self.config.output.name)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real_run(self, progress, time_limit)

    monkeypatch.setattr(Renderer, "run", run)
    out = tmp_path / "out"
    result = invoke("render", first, second, "--out", out)
    assert result.exit_code == 130
    assert "1 of 2 renders finished" in result.stderr
    assert sorted(p.name for p in out.iterdir()) == ["first.exr", "first.json", "first.png",
                                                     "first_error.exr"]


# --- making grids ------------------------------------------------------------------------

def write_cube_obj(path, half=1.0):
    v = [(x, y, z) for x in (-half, half) for y in (-half, half) for z in (-half, half)]
    quads = [(1, 2, 4, 3), (5, 7, 8, 6), (1, 5, 6, 2), (3, 4, 8, 7), (1, 3, 7, 5), (2, 6, 8, 4)]
    lines = [f"v {x} {y} {z}" for x, y, z in v] + [f"f {a}/1 {b}/1 {c}/1 {d}/1" for a, b, c, d in quads]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_cube_ply(path, half=1.0, binary=False):
    import struct
    v = [(x, y, z) for x in (-half, half) for y in (-half, half) for z in (-half, half)]
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    head = ("ply\nformat {} 1.0\nelement vertex 8\nproperty float x\nproperty float y\n"
            "property float z\nelement face 6\nproperty list uchar int vertex_indices\nend_header\n")
    if binary:
        body = b"".join(struct.pack("<fff", *p) for p in v)
        body += b"".join(struct.pack("<B4i", 4, *q) for q in quads)
        path.write_bytes(head.format("binary_little_endian").encode() + body)
    else:
        text = "".join(f"{x} {y} {z}\n" for x, y, z in v) + "".join(f"4 {a} {b} {c} {d}\n" for a, b, c, d in quads)
        path.write_text(head.format("ascii") + text)
    return path


def read_dense(path, name="density"):
    grid = pyopenvdb.read(str(path), name)
    lo, hi = grid.evalActiveVoxelBoundingBox()
    values = np.zeros(tuple(h - l + 1 for l, h in zip(lo, hi)), np.float32)
    grid.copyToArray(values, ijk=lo)
    return grid, values, lo


@pytest.mark.parametrize("maker", ["obj", "ply", "ply-binary"])
def test_make_vdb_from_a_cube(tmp_path, maker):
    mesh = (write_cube_obj(tmp_path / "cube.obj") if maker == "obj"
            else write_cube_ply(tmp_path / "cube.ply", binary=maker == "ply-binary"))
    out = tmp_path / "cube.vdb"
    result = invoke("make-vdb", mesh, out, "--voxel-size", 0.1, "--density", 2.0)
    assert result.exit_code == 0, (result.output, result.stderr)
    grid, values, lo = read_dense(out)
    assert grid.background == 0.0 and values.min() >= 0.0
    assert values.max() == pytest.approx(2.0)
    # density 2 deep inside, 0 outside: a point at world (0.5, 0.2, -0.3) and one at 1.5
    inside = np.round(np.array(grid.transform.worldToIndex((0.5, 0.2, -0.3)))).astype(int) - lo
    assert values[tuple(inside)] == pytest.approx(2.0)
    ijk = np.array(grid.transform.worldToIndex((1.5, 0.0, 0.0))).round().astype(int)
    assert np.any(ijk > np.array(lo) + np.array(values.shape) - 1) or values[tuple(ijk - lo)] == 0.0
    # the fog fills the cube's volume (2³ at density 2) within the band's blur
    volume = values.sum() * 0.1 ** 3 / 2.0
    assert volume == pytest.approx(8.0, rel=0.1)


@pytest.mark.skipif(not BUNNY.is_file(), reason="no stanford-bunny.obj in shared/data")
def test_make_vdb_from_the_bunny(tmp_path):
    out = tmp_path / "bunny.vdb"
    result = invoke("make-vdb", BUNNY, out, "--voxel-size", 0.004)
    assert result.exit_code == 0, (result.output, result.stderr)
    assert "capped 5 holes" in result.stdout
    _, values, _ = read_dense(out)
    # The bunny's holes are capped, so its inside is filled: most of the fog is at 1.
    assert values.max() == pytest.approx(1.0)
    assert (values >= 0.999).sum() > 0.5 * (values > 0.0).sum()


def test_make_vdb_bad_input(tmp_path):
    assert_bad(invoke("make-vdb", tmp_path / "none.obj", tmp_path / "o.vdb"), "none.obj")
    odd = tmp_path / "mesh.stl"
    odd.write_text("solid")
    assert_bad(invoke("make-vdb", odd, tmp_path / "o.vdb"), ".obj or .ply")
    cube = write_cube_obj(tmp_path / "cube.obj")
    assert_bad(invoke("make-vdb", cube, tmp_path / "o.vdb", "--voxel-size", -1), "--voxel-size")
    assert not (tmp_path / "o.vdb").exists()


@pytest.mark.opencl
def test_make_cloud_renders(tmp_path):
    out = tmp_path / "cloud.vdb"
    result = invoke("make-cloud", out, "--resolution", 24, "--seed", 2)
    assert result.exit_code == 0, (result.output, result.stderr)
    grid, values, _ = read_dense(out)
    assert values.min() >= 0.0 and values.max() <= 1.0 and values.max() > 0.9
    # reproducible from its seed
    again = tmp_path / "again.vdb"
    invoke("make-cloud", again, "--resolution", 24, "--seed", 2)
    np.testing.assert_array_equal(read_dense(again)[1], values)
    scene = write_scene(tmp_path, {"objects": [dict(type="vdb", file="cloud.vdb", sigma_b=2.0,
                                                    transform=dict(scale=1.5, translate=[0, 0, 2]))]})
    result = invoke("render", scene, "--out", tmp_path / "r")
    assert result.exit_code == 0, (result.output, result.stderr)
    side = json.loads((tmp_path / "r" / "scene.json").read_text())
    assert side["weights"]["lambda_max"] > 2.0 * side["weights"]["ds_max"]


def test_shipped_configs_are_valid():
    from fpi_cl.render.renderer import prepare_scene
    configs = sorted((REPO / "configs" / "render").glob("*.yaml"))
    assert len(configs) >= 14
    names = set()
    for path in configs:
        scene = prepare_scene(path)
        names.add(scene.config.output.name)
    assert len(names) == len(configs)
