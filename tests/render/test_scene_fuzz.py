"""A seeded fuzz of mutated render configs: `fpi-cl render` refuses bad ones with exit 2,
one short line and nothing written; for the ones the schema accepts, everything checked
before a render (media, the weight fit) either passes or is a one-line UserError."""
from __future__ import annotations

import numpy as np
import yaml

from fpi_cl.config.scene import parse_render_config
from fpi_cl.errors import UserError
from fpi_cl.render.renderer import prepare_scene
from tests.cli.test_config_fuzz import HOSTILE
from tests.fuzz import mutate
from tests.helpers import invoke
from tests.render.test_render_cli import SCENE

BASE = {**SCENE, "objects": [{"type": "sphere", "center": [0, 0, 4], "radius": 1.0,
                              "sigma_a": 0.04, "sigma_b": 0.5}]}


def test_mutated_scenes(tmp_path):
    rng = np.random.default_rng(7)
    counts = {"refused": 0, "checked": 0}
    for case in range(200):
        data = mutate(BASE, HOSTILE, rng)
        path = tmp_path / f"s{case}.yaml"
        path.write_text(yaml.safe_dump(data))
        try:
            parse_render_config(data)
        except UserError:
            out = tmp_path / f"out{case}"
            result = invoke("render", path, "--out", out)
            assert result.exit_code == 2 and "Traceback" not in result.output, (data, result.output)
            lines = result.stderr.splitlines()
            assert len(lines) == 1 and len(lines[0]) < 400, (data, result.stderr)
            assert not out.exists() or not any(out.iterdir()), data
            counts["refused"] += 1
            continue
        try:
            prepare_scene(path)
        except UserError as err:
            assert "\n" not in str(err), err
        counts["checked"] += 1
    assert counts["refused"] > 80 and counts["checked"] > 20, counts
