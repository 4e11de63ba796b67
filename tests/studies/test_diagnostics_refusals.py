"""perturb-diagnostics refuses a config it cannot finish before it runs any part: with
M = 4 it used to write C.1/C.2 and the autocorrelation, then fail in C.3."""
from __future__ import annotations

from pathlib import Path

import yaml

from tests.cli.test_cli import assert_bad_input
from tests.helpers import invoke

REPO = Path(__file__).resolve().parents[2]


def test_too_few_segments_are_refused_up_front(tmp_path):
    data = yaml.safe_load((REPO / "configs" / "perturbation" / "appendix_c.yaml").read_text())
    data["segments"] = 4
    path = tmp_path / "m4.yaml"
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    assert_bad_input(invoke("perturb-diagnostics", path, "--quick", "--out", out),
                     "segments", "M >= 5", out=out)
    assert not out.exists()
