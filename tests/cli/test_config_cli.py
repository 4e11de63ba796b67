"""Config ergonomics: `fpi-cl config show` (the config as the commands read it, every default
filled in), `fpi-cl config schema`, `--set` on every command that reads a config, and
`fpi-cl devices --format json`."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from fpi_cl.config.kinds import KINDS, load_config, parse_as, resolved
from fpi_cl.config.scene import RenderConfig
from fpi_cl.config.solve import SolveConfig
from fpi_cl.config.validation import ValidationConfig
from fpi_cl.config.yaml_input import load_yaml_text
from tests.cli.test_cli import assert_bad_input, write_config
from tests.helpers import invoke

REPO = Path(__file__).resolve().parents[2]
SHIPPED = sorted((REPO / "configs").glob("*/*.yaml"))
EXPECTED_KIND = {"physical": "solve", "solve": "solve", "perturbation": "solve", "render": "render",
                 "validation": "validation"}


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_show_reads_back_to_the_same_config(path):
    result = invoke("config", "show", path)
    assert result.exit_code == 0, result.output
    kind = EXPECTED_KIND[path.parent.name]
    assert result.stdout.startswith(f"# {kind} config {path}")
    shown = load_yaml_text(result.stdout, "shown")
    again = parse_as(kind, shown, path)
    _, original = load_config(path, kind=kind)
    assert resolved(kind, again) == resolved(kind, original) == shown
    # every key of the schema is there, nested ones included
    model = {"solve": SolveConfig, "render": RenderConfig, "validation": ValidationConfig}[kind]
    assert list(shown) == list(model.model_fields)
    assert set(shown["medium"]) == set(type(original.medium).model_fields)


def test_show_fills_in_the_block_the_solver_uses(tmp_path):
    path = write_config(tmp_path, solver="perturbation")
    shown = yaml.safe_load(invoke("config", "show", path).stdout)
    assert shown["chain"]["length"] == 10_000 and shown["smc"] is None
    shown = yaml.safe_load(invoke("config", "show", path, "--set", "solver=smc").stdout)
    assert shown["smc"]["runs"] == 8 and shown["chain"] is None
    assert shown["paths"] == 2000            # the file's, not smc's default


def test_show_applies_settings(tmp_path):
    path = write_config(tmp_path)
    result = invoke("config", "show", path, "--set", "segments=7", "--set", "medium.sigma_b=0.25",
                    "--set", "sweep.receiver_angle_deg=[0, 45]")
    assert result.exit_code == 0, result.output
    shown = yaml.safe_load(result.stdout)
    assert shown["segments"] == 7 and shown["medium"]["sigma_b"] == 0.25
    assert shown["sweep"] == {"arclength": None, "receiver_angle_deg": [0.0, 45.0]}
    assert shown["paths"] == 2000                  # the rest from the file


def test_show_bad_input_is_one_line(tmp_path):
    path = write_config(tmp_path)
    assert_bad_input(invoke("config", "show", path, "--set", 'segments="6"'), "segments", "text")
    assert_bad_input(invoke("config", "show", path, "--set", "medium.bogus=1"), "medium.bogus", "unknown key")
    assert_bad_input(invoke("config", "show", path, "--set", "novalue"), "--set novalue")
    assert_bad_input(invoke("config", "show", tmp_path / "missing.yaml"), "missing.yaml", "no such file")
    # a render config read as a solve one: the solve error, and the way to choose
    scene = REPO / "configs" / "render" / "demo.yaml"
    assert_bad_input(invoke("config", "show", scene, "--kind", "solve"), "demo.yaml", "receiver.position")
    # valid as none: the error of the kind whose keys it uses most
    assert_bad_input(invoke("config", "show", path, "--set", "receiver.position=[1, 2]"),
                     "receiver.position", "read as a solve config")


def test_a_config_valid_as_two_kinds_needs_kind(tmp_path):
    path = tmp_path / "both.yaml"
    path.write_text(yaml.safe_dump({"segments": 5, "sweep": {"arclength": [12.0]}}))
    assert_bad_input(invoke("config", "show", path), "both.yaml", "solve", "validation", "--kind")
    for kind in ("solve", "validation"):
        result = invoke("config", "show", path, "--kind", kind)
        assert result.exit_code == 0, result.output
        assert result.stdout.startswith(f"# {kind} config")


@pytest.mark.parametrize("kind", KINDS)
def test_schema_is_the_models_json_schema(kind):
    result = invoke("config", "schema", kind)
    assert result.exit_code == 0, result.output
    schema = json.loads(result.stdout)
    model = {"solve": SolveConfig, "render": RenderConfig, "validation": ValidationConfig}[kind]
    assert schema == model.model_json_schema()
    assert set(schema["properties"]) == set(model.model_fields)
    assert schema.get("additionalProperties") is False        # unknown keys are errors


def test_schema_needs_a_known_kind():
    assert_bad_input(invoke("config", "schema", "scene"), "scene")
    assert_bad_input(invoke("config", "schema"), "KIND")


@pytest.mark.parametrize("command, key", [
    (["solve", "{solve}"], "segments"),
    (["validate", "{validation}"], "segments"),
    (["perturb-diagnostics", "{solve}"], "segments"),
    (["perturb-coiling", "{solve}"], "segments"),
    (["render", "{render}"], "segments"),
])
def test_every_command_that_reads_a_config_takes_set(tmp_path, command, key):
    files = {"solve": str(write_config(tmp_path)),
             "validation": str(REPO / "configs" / "validation" / "m5.yaml"),
             "render": str(REPO / "configs" / "render" / "demo.yaml")}
    args = [a.format(**files) for a in command] + ["--out", str(tmp_path / "out")]
    if command[0] == "solve":
        args[-2:] = ["--out", str(tmp_path / "out.json")]
    # a quoted number: refused naming the key, nothing written
    assert_bad_input(invoke(*args, "--set", f'{key}="6"'), key, "not text")
    assert_bad_input(invoke(*args, "--set", "medium.nokey=1"), "medium.nokey", "unknown key")
    assert not (tmp_path / "out").exists() and not (tmp_path / "out.json").exists()


def test_devices_json_lists_what_the_table_lists():
    text = invoke("devices")
    result = invoke("devices", "--format", "json")
    assert text.exit_code == result.exit_code
    if result.exit_code != 0:
        pytest.skip("no OpenCL device")
    found = json.loads(result.stdout)
    assert [d["index"] for d in found] == list(range(len(found)))
    assert sum(d["default"] for d in found) <= 1
    table = text.stdout.splitlines()
    for d in found:
        row = table[1 + d["index"]]
        assert row.startswith(f"{d['index']}{'*' if d['default'] else ''} ")
        assert d["name"] in row and d["platform"] in row and d["type"] in row
        assert isinstance(d["compute_units"], int) and isinstance(d["double"], bool)
        assert d["global_memory_bytes"] > 0
