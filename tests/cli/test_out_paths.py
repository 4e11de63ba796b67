"""--out never destroys what it should not: not the config it was given, not a link."""
from __future__ import annotations

from pathlib import Path

from tests.cli.test_cli import assert_bad_input, write_config
from tests.helpers import invoke

import pytest


def test_out_onto_the_config_is_refused(tmp_path):
    path = write_config(tmp_path)
    before = path.read_text()
    assert_bad_input(invoke("solve", path, "--out", path), "--out", "input file")
    assert path.read_text() == before


@pytest.mark.opencl
def test_out_onto_a_link_writes_through_it(tmp_path):
    path = write_config(tmp_path, {"paths": 1000})
    target = tmp_path / "results" / "r.json"
    target.parent.mkdir()
    target.write_text("old\n")
    link = tmp_path / "latest.json"
    link.symlink_to(target)
    result = invoke("solve", path, "--out", link, "--format", "json")
    assert result.exit_code == 0, result.output
    assert link.is_symlink() and link.resolve() == target
    assert '"value"' in target.read_text()


def test_names_a_file_system_cannot_hold(tmp_path):
    path = write_config(tmp_path)
    long = tmp_path / ("a" * 300 + ".json")
    assert_bad_input(invoke("solve", path, "--out", long), "--out", "200 bytes")
    study = Path(__file__).resolve().parents[2] / "configs" / "validation" / "m5.yaml"
    assert_bad_input(invoke("validate", study, "--out", tmp_path / ("d" * 300)), "--out", "200 bytes")
    assert_bad_input(invoke("solve", path, "--out", tmp_path / "a\nb.json"), "--out", "control")


def test_render_output_names_are_bounded(tmp_path):
    from tests.render.test_render_cli import write_scene
    for name, words in (("b" * 300, ("output.name", "200 bytes")), ("a\x00b", ("output.name", "control"))):
        scene = write_scene(tmp_path, {"output": {"name": name}})
        out = tmp_path / "out"
        assert_bad_input(invoke("render", scene, "--out", out), *words)
        assert not out.exists()
