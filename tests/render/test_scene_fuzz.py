"""A seeded fuzz of mutated render configs: `fpi-cl render` refuses bad ones with exit 2,
one short line and nothing written; for the ones the schema accepts, everything checked
before a render (media, the weight fit) either passes or is a one-line UserError."""
from __future__ import annotations

import json

import numpy as np
import yaml

from fpi_cl.config.scene import parse_render_config
from fpi_cl.errors import UserError
from fpi_cl.render.renderer import prepare_scene
from tests.cli.test_config_fuzz import HOSTILE, _paths
from tests.helpers import invoke
from tests.render.test_render_cli import SCENE

BASE = {**SCENE, "objects": [{"type": "sphere", "center": [0, 0, 4], "radius": 1.0,
                              "sigma_a": 0.04, "sigma_b": 0.5}]}


def mutate(rng):
    data = json.loads(json.dumps(BASE))
    for _ in range(int(rng.integers(1, 4))):
        keys = list(_paths(data))
        path = keys[int(rng.integers(len(keys)))]
        parent = data
        for k in path[:-1]:
            parent = parent[k]
        kind = rng.integers(4)
        if kind == 0:
            parent.pop(path[-1], None)
        elif kind == 1:
            parent["unknown"] = 1
        else:
            parent[path[-1]] = HOSTILE[int(rng.integers(len(HOSTILE)))]
    return data


def test_mutated_scenes(tmp_path):
    rng = np.random.default_rng(7)
    counts = {"refused": 0, "checked": 0}
    for case in range(200):
        data = mutate(rng)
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
