"""A render set is checked whole before the first render: a scene whose weights cannot be
fitted (λ = σ_b Δs N_p beyond the table) is refused up front, and the error names the
key to change with its cause, not the objects when the medium or receiver is to blame."""
from __future__ import annotations

from tests.helpers import invoke
from tests.render.test_render_cli import assert_bad, write_scene


def test_lambda_ceiling_is_checked_before_any_render(tmp_path):
    good = write_scene(tmp_path, name="good.yaml")
    # σ_b 4000 in the background medium, 6 segments: λ ~ 1e4 and beyond.
    heavy = write_scene(tmp_path, {"medium": {"sigma_b": 4000.0}, "output": {"name": "heavy"}},
                        name="heavy.yaml")
    out = tmp_path / "out"
    result = invoke("render", good, heavy, "--out", out)
    assert_bad(result, "heavy.yaml", "segments", "from medium", "use more segments", out=out)
    assert "objects" not in result.stderr


def test_lambda_ceiling_blames_objects_when_they_cause_it(tmp_path):
    heavy = write_scene(tmp_path, {"objects": [dict(type="sphere", center=[0, 0, 4], radius=1.0,
                                                    sigma_a=0.0, sigma_b=4000.0)]})
    assert_bad(invoke("render", heavy, "--out", tmp_path / "out"), "segments", "from objects")
