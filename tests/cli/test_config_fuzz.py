"""A seeded fuzz of mutated solve configs through `fpi-cl solve`: bad input is exit 2 with
one short stderr line, no traceback and no output file; valid input is exit 0 with finite
numbers (or an honest 0 for infeasible conditions). 300 cases, fixed seed."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from fpi_cl.errors import UserError
from fpi_cl.config.solve import parse_solve_config
from tests.fuzz import mutate
from tests.helpers import invoke

pytestmark = pytest.mark.opencl

BASE = {"solver": "generation", "weight": "fpi-rt", "estimator": "measure", "midpoint": "bridge",
        "segments": 6, "paths": 64, "seed": 1, "precision": "float",
        "medium": {"sigma_a": 0.004, "sigma_b": 0.1, "mu": 1.0, "epsilon": 0.075},
        "source": {"position": [0, 0, 0], "direction": [1, 0, 0]},
        "receiver": {"position": [10, 0, 0], "direction": [1, 0, 0]},
        "arclength": 12.0}
HOSTILE = [None, "", "x", -1, 0, 1, 3, 7, 0.5, 1e300, -1e300, float("nan"), float("inf"), True,
           [], {}, [1, 2], [1, 0, 0], "1:30", 1e19, 2 ** 70, "y" * 300, {"a": {"b": {"c": 1}}},
           "generation", "unit", "fpi-sw", "double", "uniform", "dissertation", 12.5, 1e-300]


def test_mutated_configs(tmp_path):
    rng = np.random.default_rng(2026)
    seen = {"bad": 0, "ran": 0, "valid_not_run": 0}
    for case in range(300):
        data = mutate(BASE, HOSTILE, rng)
        path = tmp_path / f"c{case}.yaml"
        path.write_text(yaml.safe_dump(data))
        out = tmp_path / f"r{case}.json"
        try:
            cfg = parse_solve_config(data)
            valid = True
        except UserError:
            valid = False
        if valid and (cfg.segments > 10 or cfg.solver == "frenet-root-solve"
                      or (cfg.sweep is not None)):
            seen["valid_not_run"] += 1          # costly to run; the schema accepted it
            continue
        result = invoke("solve", path, "--format", "json", "--out", out)
        assert "Traceback" not in result.output, (data, result.output)
        if result.exit_code == 2:
            lines = result.stderr.splitlines()
            assert len(lines) <= 2 and all(len(ln) < 400 for ln in lines), (data, result.stderr)
            assert lines and lines[0].startswith("error: "), (data, result.stderr)
            assert not out.exists(), data
            seen["bad"] += 1
            continue
        assert result.exit_code == 0, (data, result.exit_code, result.output, result.exception)
        for row in json.loads(out.read_text()):
            assert row["value"] == "0" or math.isfinite(row["log10"]), (data, row)
            assert row["rel_stderr"] is None or math.isfinite(row["rel_stderr"]), (data, row)
        seen["ran"] += 1
    assert seen["bad"] > 100 and seen["ran"] > 20, seen
