"""The render studies run end to end on tiny inputs and report both samplers (their
numbers are docs/method.md §6.8's; here only that they run and say what they measured)."""
from __future__ import annotations

import json

import pytest
import yaml

pytestmark = pytest.mark.opencl


def test_render_scenes_reports_both_samplers(tmp_path, capsys):
    from fpi_cl.studies import render_scenes
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(dict(
        segments=6, paths_per_pixel=64, receiver=dict(center=[0, 0, 3], width=1, height=1, pixels=[2, 2]),
        medium=dict(epsilon=0.3))))
    render_scenes.main([str(path)])
    lines = [json.loads(l) for l in capsys.readouterr().out.splitlines() if l.startswith("{")]
    assert [r["sampler"] for r in lines] == ["generator", "guided"]
    for r in lines:
        assert r["scene"] == "tiny" and 0.0 <= r["ess_at_least_100"] <= 1.0 and r["seconds"] > 0


def test_render_sampler_study_runs(capsys):
    from fpi_cl.studies import render_sampler
    render_sampler.main(["--pixels", "0", "--samples", "64", "--repeats", "1", "--segments", "6"])
    out = capsys.readouterr().out
    assert "generator" in out and "guided" in out
