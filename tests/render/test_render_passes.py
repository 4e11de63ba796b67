"""Progressive passes (docs/method.md §6.4): samples are added to every pixel pass by pass;
the passes merge into the same bits as one pass, an image cut short after k passes has the
bits of a render of those passes' samples, and Ctrl-C or --time-limit writes it, marked
`interrupted` in the sidecar."""
from __future__ import annotations

import json

import numpy as np
import pytest

import fpi_cl.render.renderer as renderer_module
from fpi_cl.config.scene import parse_render_config
from fpi_cl.render.renderer import Renderer
from tests.helpers import invoke
from tests.render.test_render_cli import SCENE, merged, write_scene

pytestmark = pytest.mark.opencl

# 2048 samples per pixel: 128 items, 16 passes of 8 items (128 samples).
SPP = 2048


def scene(spp=SPP, **changes):
    return parse_render_config(merged(SCENE, {"paths_per_pixel": spp, **changes}))


def test_passes_merge_into_the_bits_of_one_pass(device, monkeypatch):
    many = Renderer(scene(), device).run()
    assert many.extra["passes"] == {"done": 16, "planned": 16, "paths_per_pixel_done": SPP}
    monkeypatch.setattr(renderer_module, "PASSES", 1)
    one = Renderer(scene(), device).run()
    assert one.extra["passes"]["planned"] == 1
    assert np.array_equal(many.records, one.records)
    assert many.extra["interrupted"] is None


def test_a_sample_count_off_the_pass_grid_keeps_its_bits(device, monkeypatch):
    # 600 samples: 64 items per pixel, passes of 4 items (64 samples); the tenth pass is
    # partly empty and the six past it hold no sample, so they are not run.
    many = Renderer(scene(spp=600), device).run()
    assert many.extra["passes"]["planned"] == 10 and many.paths == 600 * 15
    monkeypatch.setattr(renderer_module, "PASSES", 1)
    assert np.array_equal(many.records, Renderer(scene(spp=600), device).run().records)


def interrupt_at_pass(monkeypatch, stop_at: int):
    real = renderer_module.reduce_rows
    calls = []

    def reduce_rows(*args, **kwargs):
        calls.append(kwargs["row_items"])
        if len(calls) == stop_at + 1:
            raise KeyboardInterrupt
        return real(*args, **kwargs)
    monkeypatch.setattr(renderer_module, "reduce_rows", reduce_rows)


def test_ctrl_c_keeps_the_passes_done_with_their_bits(device, monkeypatch):
    quarter = Renderer(scene(spp=SPP // 4), device).run()
    interrupt_at_pass(monkeypatch, 4)
    cut = Renderer(scene(), device).run()
    assert cut.extra["interrupted"] == "ctrl-c"
    assert cut.extra["passes"] == {"done": 4, "planned": 16, "paths_per_pixel_done": SPP // 4}
    assert np.array_equal(cut.records, quarter.records)
    assert any("interrupted (ctrl-c) after 4 of 16 passes" in w for w in cut.warnings())


def test_ctrl_c_before_the_first_pass_raises(device, monkeypatch):
    interrupt_at_pass(monkeypatch, 0)
    with pytest.raises(KeyboardInterrupt):
        Renderer(scene(), device).run()


def test_cli_writes_the_interrupted_render_and_exits_130(tmp_path, monkeypatch):
    path = write_scene(tmp_path, {"paths_per_pixel": SPP})
    interrupt_at_pass(monkeypatch, 3)
    out = tmp_path / "out"
    result = invoke("render", path, "--out", out)
    assert result.exit_code == 130, result.output
    assert "scene written from 3 of 16 passes" in result.stderr
    assert len(result.stderr.splitlines()) == 1
    side = json.loads((out / "scene.json").read_text())
    assert side["interrupted"] == "ctrl-c" and side["passes"]["done"] == 3
    assert side["paths"] == 3 * 128 * 15 and "interrupted" in side["warning"]
    assert sorted(p.name for p in out.iterdir()) == ["scene.exr", "scene.json", "scene.png",
                                                     "scene_error.exr"]


def test_time_limit_stops_between_passes(tmp_path):
    path = write_scene(tmp_path, {"paths_per_pixel": SPP})
    out = tmp_path / "out"
    result = invoke("render", path, "--out", out, "--time-limit", "1e-6")
    assert result.exit_code == 0, result.output
    assert "cut short by the time limit: 1 of 16 passes" in result.output
    side = json.loads((out / "scene.json").read_text())
    assert side["interrupted"] == "time limit" and side["passes"]["done"] == 1
    assert side["passes"]["paths_per_pixel_done"] == 128


@pytest.mark.parametrize("bad", ["0", "-1", "nan", "abc"])
def test_time_limit_must_be_a_positive_number(tmp_path, bad):
    path = write_scene(tmp_path)
    result = invoke("render", path, "--out", tmp_path / "out", "--time-limit", bad)
    assert result.exit_code == 2 and "time-limit" in result.stderr
    assert not (tmp_path / "out").exists()
