"""The numpy-first Python API (docs/api.md): fpi_cl.solve's SolveResults is the list of
Result it always was plus arrays on the sweep grid that hold exactly the list's numbers;
fpi_cl.render returns the bits `fpi-cl render` writes, and writes nothing without out=;
progress= reaches done == total; the example script runs."""
from __future__ import annotations

import json
import math
import runpy
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml

import fpi_cl
from fpi_cl.errors import Interrupted, UserError
from fpi_cl.solvers.result import Result, SolveResults, split_log10
from tests.helpers import VALIDATION, invoke, make_config

REPO = Path(__file__).resolve().parents[2]
LENGTHS, ANGLES = [11.0, 14.0], [0.0, 90.0]       # (11, 90°): no valid path, the value is 0
PATHS = 4096


def sweep_config(**keys):
    return make_config(segments=6, paths=PATHS, seed=3,
                       sweep=dict(arclength=LENGTHS, receiver_angle_deg=ANGLES), **keys)


@pytest.fixture(scope="module")
def swept(device):
    return fpi_cl.solve(sweep_config(), device=device)


def parse_value(text: str) -> tuple[float, int]:
    if text == "0":
        return 0.0, 0
    mantissa, exponent = text.split("e")
    return float(mantissa), int(exponent)


# --- fpi_cl.solve -------------------------------------------------------------------------

def test_results_are_still_the_list(swept):
    assert isinstance(swept, list) and isinstance(swept, SolveResults)
    assert len(swept) == 4 and swept == list(swept)
    assert [(r.arclength, r.receiver_angle_deg) for r in swept] == \
        [(s, a) for s in LENGTHS for a in ANGLES]
    assert all(isinstance(r, Result) for r in swept) and swept[-1] is list(swept)[3]


def test_grid_arrays_hold_the_lists_numbers_exactly(swept):
    assert swept.shape == (2, 2)
    assert swept.arclength.tolist() == LENGTHS and swept.receiver_angle_deg.tolist() == ANGLES
    assert swept[1].log10 is None         # the zero cell is there to be checked
    mantissa, exponent = swept.mantissa, swept.exponent
    for i, r in enumerate(swept):
        cell = divmod(i, 2)
        assert swept.log10[cell] == (-math.inf if r.log10 is None else r.log10)
        if r.rel_stderr is None:
            assert math.isnan(swept.rel_stderr[cell])
        else:
            assert swept.rel_stderr[cell] == r.rel_stderr
        assert swept.ess[cell] == r.ess
        assert swept.valid_fraction[cell] == r.valid_fraction
        assert swept.paths[cell] == r.paths and swept.feasible[cell] == r.feasible
        # the value string, from the mantissa and exponent: the same 5 digits ...
        m, e = parse_value(r.value)
        assert exponent[cell] == e and abs(mantissa[cell] - m) <= 5e-5 + 1e-12
        if r.log10 is not None:
            assert f"{mantissa[cell]:.4f}e{exponent[cell]:+d}" == r.value
            # ... at the precision of log10
            assert mantissa[cell] * 10.0 ** exponent[cell] == pytest.approx(10.0 ** r.log10, rel=1e-13)
        else:
            assert mantissa[cell] == 0.0 and exponent[cell] == 0
    assert swept.finished.all()


def test_split_log10_past_float64():
    mantissa, exponent = split_log10([318.30103, -400.5, -math.inf, math.nan, np.nextafter(1.0, 0.0)])
    assert exponent.tolist() == [318, -401, 0, 0, 0]
    assert mantissa[0] == pytest.approx(2.0, rel=1e-6)
    assert mantissa[1] == pytest.approx(10 ** 0.5, rel=1e-12)
    assert mantissa[2] == 0.0 and math.isnan(mantissa[3])
    assert 9.99 < mantissa[4] < 10.0


def test_plain_list_and_partial_results_on_the_grid(swept):
    again = SolveResults(list(swept))          # the grid read from the results themselves
    assert again.shape == (2, 2) and again.swept_angle
    assert np.array_equal(again.log10, swept.log10)
    part = SolveResults.for_config(sweep_config(), swept[:3])
    assert part.finished.tolist() == [[True, True], [True, False]]
    assert np.array_equal(part.log10[0], swept.log10[0]) and math.isnan(part.log10[1, 1])
    assert part.paths[1, 1] == 0 and math.isnan(part.mantissa[1, 1])
    with pytest.raises(ValueError, match="cell"):
        SolveResults.for_config(sweep_config(), [swept[1], swept[0]]).log10


def test_a_config_without_sweep_is_a_one_cell_grid():
    cfg = make_config(segments=6)
    r = Result(12.0, None, "1.2500e+3", math.log10(1250.0), 0.1, 50.0, 10, 1.0, True, 0.1)
    one = SolveResults.for_config(cfg, [r])
    assert one.shape == (1, 1) and not one.swept_angle
    assert one.arclength.tolist() == [12.0] and one.receiver_angle_deg.tolist() == [0.0]
    assert one.mantissa[0, 0] == pytest.approx(1.25, rel=1e-14) and one.exponent[0, 0] == 3


def test_to_xarray(swept):
    xr = pytest.importorskip("xarray")
    ds = swept.to_xarray()
    assert isinstance(ds, xr.Dataset)
    assert ds["arclength"].values.tolist() == LENGTHS
    assert ds["receiver_angle_deg"].values.tolist() == ANGLES
    assert ds["log10"].dims == ("arclength", "receiver_angle_deg")
    for name in ("mantissa", "exponent", "log10", "rel_stderr", "ess", "valid_fraction", "paths"):
        assert np.array_equal(ds[name].values, getattr(swept, name), equal_nan=True), name
    r = swept[2]
    assert ds["log10"].sel(arclength=14.0, receiver_angle_deg=0.0).item() == r.log10
    assert ds.attrs["seed"] == 3 and json.loads(ds.attrs["config"])["paths"] == PATHS


def test_to_xarray_without_xarray_says_how_to_get_it(swept, monkeypatch):
    monkeypatch.setitem(sys.modules, "xarray", None)       # import xarray now fails
    with pytest.raises(ImportError, match=r"fpi-cl\[xarray\]"):
        swept.to_xarray()


@pytest.mark.opencl
def test_progress_callback_ends_at_total(device, swept):
    calls = []
    again = fpi_cl.solve(sweep_config(), device=device, progress=lambda d, t: calls.append((d, t)))
    assert calls[-1] == (4 * PATHS, 4 * PATHS)
    assert all(t == 4 * PATHS for _, t in calls)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)
    assert [r.log10 for r in again] == [r.log10 for r in swept]     # progress changes no bits


@pytest.mark.opencl
def test_progress_hooks(device, capsys):
    cfg = make_config(segments=6, paths=1024)
    increments = []
    fpi_cl.solve(cfg, device=device, progress=increments.append)   # the CLI's kind of hook
    assert sum(increments) == 1024
    pytest.importorskip("tqdm")
    fpi_cl.solve(cfg, device=device, progress=True)
    assert "1.02k/1.02k" in capsys.readouterr().err
    fpi_cl.solve(cfg, device=device, progress=False)
    with pytest.raises(UserError, match="progress"):
        fpi_cl.solve(cfg, device=device, progress="yes")


@pytest.mark.opencl
def test_interrupted_keeps_the_finished_cells(device, swept):
    def stop(done, total):
        if done > PATHS:              # the first launch of the second condition
            raise KeyboardInterrupt
    with pytest.raises(Interrupted) as info:
        fpi_cl.solve(sweep_config(), device=device, progress=stop)
    part = info.value.finished
    assert isinstance(part, SolveResults) and len(part) == 1
    assert part.finished.tolist() == [[True, False], [False, False]]
    assert part.log10[0, 0] == swept.log10[0, 0]


# --- fpi_cl.render ------------------------------------------------------------------------

SCENE = dict(segments=6, paths_per_pixel=256, seed=5,
             emitter=dict(position=[0, 0, 0], direction=[0, 0, 1]),
             receiver=dict(center=[0, 0, 4], normal=[0, 0, 1], up=[0, 1, 0], width=3, height=2,
                           pixels=[5, 3], integrate="irradiance"),
             arclength=dict(max_factor=4.0),
             medium=dict(sigma_a=0.04, sigma_b=0.5, mu=1.0, epsilon=0.3),
             objects=[dict(type="sphere", center=[0, 0, 3], radius=1.0, sigma_a=0.04, sigma_b=2.0)],
             output=dict(name="scene"))


def test_render_is_the_callable_package():
    import fpi_cl.render.renderer as renderer
    assert callable(fpi_cl.render) and fpi_cl.render.render is renderer.render
    assert fpi_cl.render.Renderer is renderer.Renderer


@pytest.mark.opencl
def test_render_returns_what_the_cli_writes_and_writes_nothing_itself(tmp_path, monkeypatch, device):
    read_exr = pytest.importorskip("fpi_cl.io.images").read_exr
    pytest.importorskip("OpenImageIO")
    config = tmp_path / "scene.yaml"
    config.write_text(yaml.safe_dump(SCENE))
    cli_out = tmp_path / "cli"
    done = invoke("render", config, "--out", cli_out)
    assert done.exit_code == 0, done.output

    cwd, tmp = tmp_path / "cwd", tmp_path / "tmp"
    cwd.mkdir(), tmp.mkdir()
    monkeypatch.chdir(cwd)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    calls = []
    images = fpi_cl.render(config, device=device, progress=lambda d, t: calls.append((d, t)))
    assert not any(cwd.iterdir()) and not any(tmp.iterdir()) and images.files == {}
    assert calls[-1] == (15 * 256, 15 * 256)

    side = json.loads((cli_out / "scene.json").read_text())
    scale = side["exr"]["log10_scale"]
    y, attrs = read_exr(cli_out / "scene.exr", "Y")
    log10, _ = read_exr(cli_out / "scene.exr", "log10")
    error, _ = read_exr(cli_out / "scene_error.exr")
    assert images.log10.shape == (3, 5) and np.isfinite(images.log10).all()
    assert np.array_equal(log10, images.log10.astype(np.float32))
    assert np.array_equal(error, images.error.astype(np.float32), equal_nan=True)
    # Y = value · 10^-scale in float32, from the mantissa and exponent
    assert np.array_equal(y, (images.mantissa * 10.0 ** (images.exponent - scale)).astype(np.float32))
    for key in ("value", "error", "weights", "passes", "paths", "config", "seed", "pixels"):
        assert images.statistics[key] == side[key], key
    assert images.ess.shape == (3, 5)
    assert images.statistics["error"]["ess_quantiles"]["min"] == images.ess.min()
    # the record the sidecar would carry: same keys as the CLI's, this run's seed and config
    record = images.statistics["provenance"]
    assert set(record) == set(side["provenance"]) and record["seed"] == side["provenance"]["seed"]
    assert record["config"] == side["provenance"]["config"] and record["wall_seconds"] > 0

    written = fpi_cl.render(config, device=device, out=tmp_path / "api")
    assert sorted(p.name for p in (tmp_path / "api").iterdir()) == \
        ["scene.exr", "scene.json", "scene.png", "scene_error.exr"]
    assert written.files["sidecar"] == tmp_path / "api" / "scene.json"
    assert written.statistics["exr"] == side["exr"]
    assert np.array_equal(read_exr(tmp_path / "api" / "scene.exr", "Y")[0], y)
    assert np.array_equal(written.log10, images.log10)


# --- the example --------------------------------------------------------------------------

@pytest.mark.opencl
def test_example_script_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["api_example.py"])
    runpy.run_path(str(REPO / "docs" / "examples" / "api_example.py"), run_name="__main__")
    out = capsys.readouterr().out
    assert "4 conditions, 16384 of 16384 paths reported" in out
    assert "render (3, 4)" in out and "files {}" in out
    assert not any(tmp_path.iterdir())


@pytest.mark.opencl
def test_solve_results_carry_the_runs_provenance(device):
    cfg = dict(weight="fpi-sw", segments=5, arclength=8.0, paths=2048, seed=9,
               medium=dict(sigma_b=0.5), receiver=dict(position=[4, 1, 0], direction=[1, 0, 0]))
    results = fpi_cl.solve(cfg, device)
    record = results.provenance
    assert record["fpi_cl_version"] == fpi_cl.__version__ and record["seed"] == 9
    assert record["config_file"] is None and record["wall_seconds"] > 0
    assert fpi_cl.parse_solve_config(record["config"]) == fpi_cl.parse_solve_config(cfg)
