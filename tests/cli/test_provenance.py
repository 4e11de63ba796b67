"""Provenance in every output (fpi_cl/io/provenance.py): solve JSON and CSV, validation.json,
a render's NAME.json and EXR headers carry the version, the resolved config (which reads back
to the config that ran), the seed, the device and the run's start and wall time."""
from __future__ import annotations

import csv
import datetime
import io
import json

import pytest
import yaml

import fpi_cl
from fpi_cl.config.scene import parse_render_config
from fpi_cl.config.solve import load_solve_config, parse_solve_config
from fpi_cl.config.validation import parse_validation_config
from fpi_cl.io import output
from fpi_cl.solvers.result import Result
from tests.cli.test_cli import SWEEP, strict_json, write_config
from tests.helpers import invoke

KEYS = {"fpi_cl_version", "config_file", "config", "seed", "device", "started_utc",
        "wall_seconds", "host", "python"}


def _device_record():
    """The default device as `fpi-cl devices --format json` names it."""
    result = invoke("devices", "--format", "json")
    assert result.exit_code == 0, result.output
    (dev,) = [d for d in json.loads(result.stdout) if d["default"]]
    return {"name": dev["name"], "platform": dev["platform"], "type": dev["type"]}


def check_record(record, config_file, seed, before, after):
    assert KEYS <= set(record)
    assert record["fpi_cl_version"] == fpi_cl.__version__
    assert record["seed"] == seed and record["config"]["seed"] == seed
    assert record["config_file"] == str(config_file)
    assert record["device"] == _device_record()
    started = datetime.datetime.fromisoformat(record["started_utc"])
    assert started.utcoffset() == datetime.timedelta(0)
    # the record keeps milliseconds: a start within the same millisecond as `before` reads
    # up to 1 ms earlier than it
    assert before.replace(microsecond=before.microsecond // 1000 * 1000) <= started <= after
    assert 0 < record["wall_seconds"] <= (after - before).total_seconds()


def _now():
    return datetime.datetime.now(datetime.timezone.utc)


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("prov")
    path = write_config(tmp, sweep=SWEEP, seed=5)
    before = _now()
    runs = {fmt: invoke("solve", path, "--format", fmt, "--seed", 7, "--set", "paths=1500")
            for fmt in ("json", "csv")}
    after = _now()
    for result in runs.values():
        assert result.exit_code == 0, result.output
    return path, runs, before, after


@pytest.mark.opencl
def test_solve_json_results_carry_the_provenance(solved):
    path, runs, before, after = solved
    results = strict_json(runs["json"].stdout)
    assert isinstance(results, list) and len(results) == 6      # the list as before
    assert all(r["paths"] == 1500 for r in results if r["feasible"])   # --set paths=1500
    records = [r["provenance"] for r in results]
    assert all(rec == records[0] for rec in records)            # one run, one record
    check_record(records[0], path, 7, before, after)
    # the resolved config reads back to the config that ran (file, --set, --seed applied)
    ran = parse_solve_config({**yaml.safe_load(path.read_text()), "paths": 1500, "seed": 7})
    assert parse_solve_config(records[0]["config"]) == ran
    assert records[0]["config"]["paths"] == 1500 and records[0]["config"]["solver"] == "generation"


@pytest.mark.opencl
def test_solve_csv_starts_with_the_provenance(solved):
    path, runs, before, after = solved
    text = runs["csv"].stdout
    first, second, rest = text.split("\n", 2)
    assert first.startswith(f"# fpi-cl {fpi_cl.__version__}; seed 7; device ")
    record = output.read_csv_provenance(text)
    assert second == output.CSV_PROVENANCE + json.dumps(record)
    check_record(record, path, 7, before, after)
    assert parse_solve_config(record["config"]) == parse_solve_config(
        strict_json(runs["json"].stdout)[0]["provenance"]["config"])
    # the table below the comments reads as before; readers that skip '#' lines see only it
    rows = list(csv.DictReader(line for line in io.StringIO(text) if not line.startswith("#")))
    assert rows and list(csv.DictReader(io.StringIO(rest))) == rows
    assert [r["value"] for r in rows] == [d["value"] for d in strict_json(runs["json"].stdout)]


def _result(**kw):
    base = dict(arclength=12.0, receiver_angle_deg=None, value="1.0000e+0", log10=0.0,
                rel_stderr=0.1, ess=150.0, paths=100, valid_fraction=1.0, feasible=True, seconds=0.5)
    return Result(**{**base, **kw})


def test_json_with_provenance_is_the_list_plus_one_key():
    results = [_result(), _result(arclength=13.0, warning="a note")]
    plain = output.format_json(results, False)
    assert plain == json.dumps(output.result_dicts(results, False), indent=2) + "\n"
    record = {"fpi_cl_version": "x", "config": {"a": [1.0, 2.0]}, "seed": 2, "wall_seconds": float("nan")}
    with_prov = json.loads(output.format_json(results, False, record))
    assert with_prov == [{**d, "provenance": {**record, "wall_seconds": None}}
                         for d in json.loads(plain)]
    # the provenance is the last key, on one line
    lines = output.format_json(results, False, record).splitlines()
    assert sum(ln.lstrip().startswith('"provenance": {') for ln in lines) == 2
    assert output.format_json([], False, record) == "[]\n"


def test_csv_without_provenance_has_no_comments():
    text = output.format_csv([_result()], False)
    assert not text.startswith("#") and output.read_csv_provenance(text) is None


@pytest.mark.opencl
def test_validation_json_carries_each_studys_provenance(tmp_path):
    study = dict(segments=5, paths=256, seed=4, weights=["fpi-sw"],
                 methods=["quadrature", "generation-measure"],
                 sweep=dict(arclength=[12.0], receiver_angle_deg=[0.0]))
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(study))
    before = _now()
    result = invoke("validate", path, "--out", tmp_path / "report", "--set", "paths=512")
    after = _now()
    assert result.exit_code == 0, result.stderr
    (record,) = json.loads((tmp_path / "report" / "validation.json").read_text())
    prov = record["provenance"]
    check_record(prov, path, 4, before, after)
    assert prov["interrupted"] is False and "--set paths=512" in prov["command"]
    ran = parse_validation_config({**study, "paths": 512}, str(path))
    assert parse_validation_config(prov["config"], str(path)) == ran


@pytest.mark.opencl
def test_render_sidecar_and_exr_headers_carry_the_provenance(tmp_path):
    pytest.importorskip("OpenImageIO")
    from fpi_cl.io.images import PROVENANCE_ATTRIBUTE, read_exr
    from tests.render.test_render_cli import write_scene
    path = write_scene(tmp_path, {"paths_per_pixel": 8, "receiver": {"pixels": [3, 2]}})
    before = _now()
    result = invoke("render", path, "--out", tmp_path / "out", "--seed", 9)
    after = _now()
    assert result.exit_code == 0, result.stderr
    sidecar = json.loads((tmp_path / "out" / "scene.json").read_text())
    prov = sidecar["provenance"]
    check_record(prov, path, 9, before, after)
    ran = parse_render_config({**yaml.safe_load(path.read_text()), "seed": 9})
    assert parse_render_config(prov["config"]) == ran
    for name in ("scene.exr", "scene_error.exr"):
        _, attrs = read_exr(tmp_path / "out" / name)
        assert json.loads(attrs[PROVENANCE_ATTRIBUTE]) == prov
        assert attrs["fpi_cl:version"] == fpi_cl.__version__ and attrs["fpi_cl:seed"] == "9"
        assert attrs["fpi_cl:started_utc"] == prov["started_utc"]
        assert attrs["fpi_cl:device"].startswith(prov["device"]["name"])
        assert json.loads(attrs["fpi_cl:config"]) == prov["config"]


def test_shipped_configs_read_back_from_their_provenance_form():
    """The record's config (model_dump) parses to the same config for every shipped solve config."""
    from pathlib import Path
    root = Path(__file__).resolve().parents[2] / "configs"
    for p in sorted((root / "solve").glob("*.yaml")) + sorted((root / "perturbation").glob("*.yaml")):
        cfg = load_solve_config(p)
        assert parse_solve_config(json.loads(json.dumps(cfg.model_dump(mode="json")))) == cfg, p
