"""--out never destroys what it should not: not the config it was given, not a link."""
from __future__ import annotations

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
