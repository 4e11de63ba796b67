"""The `fpi-cl` command line (docs/method.md §7): bad input gives one stderr line and exit 2 with
nothing written; solve's json, csv and table output; --out; Ctrl-C; devices; bench
wiring. Runs are tiny (M = 5, a few thousand paths)."""
from __future__ import annotations

import csv
import importlib
import io
import json
import math
import os
import signal
import subprocess
import sys
import time
import types
from pathlib import Path

import pytest
import yaml

from tests.helpers import invoke
import fpi_cl
from fpi_cl.cli import app as cli
from fpi_cl.io import output as output
from fpi_cl.errors import Interrupted
from fpi_cl.solvers.result import Result

REPO = Path(__file__).resolve().parents[2]

BASE = dict(
    solver="generation", weight="fpi-rt", estimator="measure", midpoint="bridge",
    segments=5, paths=2000, seed=1, precision="float",
    medium=dict(sigma_a=0.004, sigma_b=0.1, mu=1.0, epsilon=0.075),
    source=dict(position=[0, 0, 0], direction=[1, 0, 0]),
    receiver=dict(position=[10, 0, 0], direction=[1, 0, 0]),
    arclength=12,
)
# Arclength 5 cannot reach a receiver 10 away: an infeasible condition in the sweep.
SWEEP = dict(arclength=[5, 12, 14], receiver_angle_deg=[0, 90])

SPEC_KEYS = {"arclength", "value", "log10", "rel_stderr", "ess", "paths", "valid_fraction",
             "feasible", "seconds"}
OPTIONAL_KEYS = {"warning", "paths_per_second"}


def merged(base, changes):
    out = dict(base)
    for k, v in changes.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merged(out[k], v)
        else:
            out[k] = v
    return out


def write_config(tmp_path, changes=None, name="run.yaml", **keys) -> Path:
    data = merged(BASE, {**(changes or {}), **keys})
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def strict_json(text):
    def no_constant(name):
        raise AssertionError(f"{name} in JSON output")
    return json.loads(text, parse_constant=no_constant)


def assert_bad_input(result, *names, out: Path | None = None):
    """Exit 2, one stderr line 'error: ...' naming each of `names`, no traceback, no
    stdout, and no output file (not even a temporary one)."""
    assert result.exit_code == 2, (result.exit_code, result.output, result.exception)
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: "), lines[0]
    for name in names:
        assert str(name) in lines[0], (name, lines[0])
    assert "Traceback" not in result.output
    assert result.stdout == ""
    if out is not None:
        assert not out.exists()
        assert not [p for p in out.parent.iterdir() if p.name.startswith("." + out.name)]


# --- bad input --------------------------------------------------------------------

BAD_CONFIGS = [
    ("unknown key", {"sigma_x": 1}, "sigma_x"),
    ("unknown nested key", {"medium": {"sigma_x": 1}}, "medium.sigma_x"),
    ("segments not a number", {"segments": "abc"}, "segments"),
    ("medium not a mapping", {"medium": 3}, "medium"),
    ("non-unit direction", {"source": {"direction": [1, 1, 0]}}, "source.direction"),
    ("zero direction", {"receiver": {"direction": [0, 0, 0]}}, "receiver.direction"),
    ("M < 4", {"segments": 3}, "segments"),
    ("negative sigma_a", {"medium": {"sigma_a": -1}}, "medium.sigma_a"),
    ("negative sigma_b", {"medium": {"sigma_b": -0.1}}, "medium.sigma_b"),
    ("dissertation midpoint with measure", {"midpoint": "dissertation", "estimator": "measure"},
     "midpoint"),
    ("bad choice", {"solver": "magic"}, "solver"),
    ("bad sweep", {"sweep": {"arclength": "long"}}, "sweep.arclength"),
]


@pytest.mark.parametrize("what, changes, key", BAD_CONFIGS, ids=[c[0] for c in BAD_CONFIGS])
def test_bad_config(tmp_path, what, changes, key):
    path = write_config(tmp_path, changes)
    out = tmp_path / "result.json"
    assert_bad_input(invoke("solve", path, "--out", out), path.name, key, out=out)


def test_missing_config_file(tmp_path):
    out = tmp_path / "r.json"
    assert_bad_input(invoke("solve", tmp_path / "nope.yaml", "--out", out), "nope.yaml", out=out)


def test_invalid_yaml(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("segments: [5, 6\npaths: 10\n")
    out = tmp_path / "r.json"
    result = invoke("solve", path, "--out", out)
    assert_bad_input(result, "broken.yaml", "YAML", out=out)


def test_config_not_a_mapping(tmp_path):
    path = tmp_path / "list.yaml"
    path.write_text("- 1\n- 2\n")
    assert_bad_input(invoke("solve", path), "list.yaml")


@pytest.mark.opencl
@pytest.mark.parametrize("spec", ["99", "no-such-device-anywhere"])
def test_bad_device(tmp_path, spec):
    out = tmp_path / "r.json"
    assert_bad_input(invoke("solve", write_config(tmp_path), "--device", spec, "--out", out),
                     "--device", spec, out=out)


def test_no_opencl_device(tmp_path, monkeypatch):
    monkeypatch.setattr(importlib.import_module("fpi_cl.device.opencl"), "all_devices", lambda: [])
    out = tmp_path / "r.json"
    assert_bad_input(invoke("solve", write_config(tmp_path), "--out", out), "OpenCL device", out=out)
    assert_bad_input(invoke("devices"), "OpenCL device")


@pytest.mark.parametrize("args, name", [
    (["--format", "xml"], "--format"),
    (["--paths", "0"], "--paths"),
    (["--paths", "many"], "--paths"),
    (["--paths", "2.5"], "--paths"),
    (["--seed", "-1"], "--seed"),
    (["--bogus"], "--bogus"),
])
def test_bad_flags(tmp_path, args, name):
    out = tmp_path / "r.json"
    assert_bad_input(invoke("solve", write_config(tmp_path), "--out", out, *args), name, out=out)


def test_usage_errors_are_one_line():
    assert_bad_input(invoke("solve"), "CONFIG")
    assert_bad_input(invoke("no-such-command"), "no-such-command")


def test_out_directory_missing(tmp_path):
    out = tmp_path / "missing" / "r.json"
    assert_bad_input(invoke("solve", write_config(tmp_path), "--out", out), "--out", "missing")
    assert not out.parent.exists()


def test_error_leaves_existing_output_alone(tmp_path):
    out = tmp_path / "r.json"
    out.write_text("old results\n")
    result = invoke("solve", write_config(tmp_path, {"segments": 3}), "--out", out)
    assert result.exit_code == 2
    assert out.read_text() == "old results\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json", "run.yaml"]


@pytest.mark.opencl
def test_bugs_keep_their_traceback(tmp_path, monkeypatch):
    solve_module = importlib.import_module("fpi_cl.solvers.registry")

    def broken(*a, **k):
        raise RuntimeError("a bug")
    monkeypatch.setattr(solve_module, "solve", broken)
    result = invoke("solve", write_config(tmp_path))
    assert isinstance(result.exception, RuntimeError)
    assert result.exit_code == 1


def _script():
    # The console script beside this interpreter (the venv's), else the module.
    exe = Path(sys.executable).parent / "fpi-cl"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "fpi_cl.cli"]


def test_subprocess_bad_input_has_no_traceback(tmp_path):
    path = write_config(tmp_path, {"medium": {"sigma_x": 1}})
    out = tmp_path / "r.json"
    p = subprocess.run(_script() + ["solve", str(path), "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert p.stderr.count("\n") == 1 and p.stderr.startswith("error: "), p.stderr
    assert "medium.sigma_x" in p.stderr and "Traceback" not in p.stderr
    assert p.stdout == "" and not out.exists()


def test_subprocess_without_opencl(tmp_path):
    # An empty vendor directory hides every ICD from the OpenCL loader.
    empty = tmp_path / "vendors"
    empty.mkdir()
    env = {**os.environ, "OCL_ICD_VENDORS": str(empty)}
    env.pop("PYOPENCL_CTX", None)
    for args in (["devices"], ["solve", str(write_config(tmp_path))]):
        p = subprocess.run(_script() + args, capture_output=True, text=True, timeout=120, env=env)
        assert p.returncode == 2, (args, p.stderr)
        assert p.stderr.count("\n") == 1 and "no OpenCL device" in p.stderr, p.stderr
        assert "Traceback" not in p.stderr


# --- solve output -------------------------------------------------------------------

@pytest.fixture(scope="module")
def sweep_json(tmp_path_factory):
    path = write_config(tmp_path_factory.mktemp("sweep"), sweep=SWEEP)
    result = invoke("solve", path, "--format", "json")
    assert result.exit_code == 0, result.output
    return strict_json(result.stdout)


@pytest.mark.opencl
def test_json_keys_and_types(sweep_json):
    assert len(sweep_json) == len(SWEEP["arclength"]) * len(SWEEP["receiver_angle_deg"])
    for d in sweep_json:
        # the command adds each result's provenance (tests/cli/test_provenance.py)
        assert SPEC_KEYS | {"receiver_angle_deg", "provenance"} <= set(d)
        assert set(d) - SPEC_KEYS - {"receiver_angle_deg", "provenance"} <= OPTIONAL_KEYS
        assert isinstance(d["value"], str) and isinstance(d["feasible"], bool)
        assert isinstance(d["paths"], int)
        if "warning" in d:
            assert isinstance(d["warning"], str) and d["warning"]
        if d["feasible"]:
            assert d["paths"] == BASE["paths"]
            assert math.isclose(float(d["value"]), 10 ** d["log10"], rel_tol=1e-4)
    # Arclength major, angle minor, as the sweep lists them.
    assert [(d["arclength"], d["receiver_angle_deg"]) for d in sweep_json] == [
        (s, a) for s in SWEEP["arclength"] for a in SWEEP["receiver_angle_deg"]]
    assert any(d["feasible"] for d in sweep_json)


@pytest.mark.opencl
def test_infeasible_condition(sweep_json):
    short = [d for d in sweep_json if d["arclength"] == 5]
    assert short and all(d["feasible"] is False and d["value"] == "0" and d["log10"] is None
                         for d in short)


@pytest.mark.opencl
def test_json_without_sweep_has_no_angle(tmp_path):
    result = invoke("solve", write_config(tmp_path), "--format", "json")
    assert result.exit_code == 0, result.output
    (d,) = strict_json(result.stdout)
    assert "receiver_angle_deg" not in d and d["feasible"] is True and d["arclength"] == 12


@pytest.mark.opencl
def test_table(tmp_path):
    result = invoke("solve", write_config(tmp_path, sweep=SWEEP))
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert "FPI-RT" in lines[0] and "M = 5" in lines[0] and "2,000 paths" in lines[0]
    assert "measure" in lines[0]
    rows = {ln.split("|")[0].strip(): ln for ln in lines if "|" in ln}
    for s in SWEEP["arclength"]:
        assert str(s) in rows
    assert rows["5"].count("N/A") == 2                 # infeasible at every angle
    header = next(ln for ln in lines if "0 deg" in ln)
    assert "90 deg" in header
    feasible = rows["12"].split("|")[1]
    assert "±" in feasible and "%" in feasible
    assert max(map(len, lines)) <= 120


@pytest.mark.opencl
def test_table_marks_uniform_as_biased(tmp_path):
    path = write_config(tmp_path, estimator="uniform", midpoint="uniform")
    result = invoke("solve", path)
    assert result.exit_code == 0, result.output
    assert "biased: the dissertation's estimator" in result.stdout.splitlines()[0]


@pytest.mark.opencl
def test_csv(tmp_path, sweep_json):
    result = invoke("solve", write_config(tmp_path, sweep=SWEEP), "--format", "csv")
    assert result.exit_code == 0, result.output
    # the provenance comes first, as two comment lines (tests/cli/test_provenance.py)
    comments = [ln for ln in result.stdout.splitlines() if ln.startswith("#")]
    assert len(comments) == 2 and result.stdout.startswith(comments[0] + "\n" + comments[1] + "\n")
    table = result.stdout.split("\n", 2)[2]
    rows = list(csv.DictReader(io.StringIO(table)))
    header = table.splitlines()[0].split(",")
    json_keys = {k for d in sweep_json for k in d} - {"provenance"}
    assert json_keys <= set(header) and set(header) - json_keys <= {"warning"}
    assert header[:2] == ["arclength", "receiver_angle_deg"]
    assert len(rows) == len(sweep_json)
    assert {r["feasible"] for r in rows} == {"true", "false"}
    assert [r["value"] for r in rows] == [d["value"] for d in sweep_json]


@pytest.mark.opencl
def test_out_writes_file(tmp_path):
    out = tmp_path / "results.json"
    result = invoke("solve", write_config(tmp_path, sweep=SWEEP), "--format", "json", "--out", out)
    assert result.exit_code == 0, result.output
    assert result.stdout == ""
    assert str(out) in result.stderr
    assert len(strict_json(out.read_text())) == 6
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.json", "run.yaml"]


@pytest.mark.opencl
def test_paths_and_seed_override(tmp_path):
    path = write_config(tmp_path)
    runs = {}
    for seed in (3, 3, 4):
        result = invoke("solve", path, "--format", "json", "--paths", "1e3", "--seed", seed)
        assert result.exit_code == 0, result.output
        (d,) = strict_json(result.stdout)
        assert d["paths"] == 1000
        runs.setdefault(seed, []).append(
            (d["value"], d["log10"], d["rel_stderr"], d["ess"], d["valid_fraction"]))
    assert runs[3][0] == runs[3][1]          # same seed: identical numbers
    assert runs[3][0] != runs[4][0]          # another seed: other draws


@pytest.mark.opencl
def test_devices_lists_one():
    result = invoke("devices")
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert lines[0].split()[:3] == ["#", "device", "platform"]
    assert lines[1].split()[0].rstrip("*") == "0"


# --- Ctrl-C -------------------------------------------------------------------------

def fake_result(s, angle, feasible=True):
    if not feasible:
        return Result(s, angle, "0", None, None, 0.0, 0, 0.0, False, 0.0)
    return Result(s, angle, "1.2345e-6", -5.9085, 0.031, 5000.0, 2000, 1.0, True, 0.1, None, 2e4)


@pytest.mark.opencl
@pytest.mark.parametrize("fmt", ["table", "json"])
def test_interrupt_keeps_finished(tmp_path, monkeypatch, fmt):
    solve_module = importlib.import_module("fpi_cl.solvers.registry")
    finished = [fake_result(5, 0, False), fake_result(5, 90, False), fake_result(12, 0)]

    def interrupted(*a, **k):
        raise Interrupted(finished)
    monkeypatch.setattr(solve_module, "solve", interrupted)
    path = write_config(tmp_path, sweep=SWEEP)

    result = invoke("solve", path, "--format", fmt)
    assert result.exit_code == 130
    assert result.stderr.count("\n") == 1 and "3 of 6" in result.stderr
    if fmt == "json":
        assert [d["arclength"] for d in strict_json(result.stdout)] == [5, 5, 12]
    else:
        rows = {ln.split("|")[0].strip(): ln for ln in result.stdout.splitlines() if "|" in ln}
        assert "1.2345e-6 ±3.1%" in rows["12"] and rows["14"].count("-") >= 2

    out = tmp_path / "partial.json"
    result = invoke("solve", path, "--format", fmt, "--out", out)
    assert result.exit_code == 130 and result.stdout == "" and str(out) in result.stderr
    assert "1.2345e-6" in out.read_text()


@pytest.mark.opencl
def test_interrupt_before_anything_finished(tmp_path, monkeypatch):
    solve_module = importlib.import_module("fpi_cl.solvers.registry")

    def interrupted(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(solve_module, "solve", interrupted)
    out = tmp_path / "r.json"
    result = invoke("solve", write_config(tmp_path), "--out", out)
    assert result.exit_code == 130 and not out.exists()
    assert "Traceback" not in result.output


@pytest.mark.opencl
def test_sigint_subprocess(tmp_path):
    # The infeasible conditions finish at once; the last one would run for hours.
    path = write_config(tmp_path, sweep={"arclength": [5, 6, 12]})
    out = tmp_path / "r.json"
    p = subprocess.Popen(_script() + ["solve", str(path), "--paths", "1e11", "--format", "json",
                                      "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(6)
    p.send_signal(signal.SIGINT)
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == 130, stderr
    assert "Traceback" not in stderr and "2 of 3" in stderr
    assert [d["arclength"] for d in strict_json(out.read_text())] == [5, 6]


# --- bench wiring -------------------------------------------------------------------

@pytest.fixture
def fake_bench(monkeypatch):
    calls = []

    def run(device=None, segments=(6, 18, 66, 258), paths=None, precisions=("float", "double"),
            echo=print):
        calls.append(dict(device=device, segments=segments, paths=paths, precisions=precisions))
        echo("measuring")
        return [{"segments": m, "precision": p, "paths_per_second": 1.5e6, "ratio": float("nan")}
                for m in segments for p in precisions]
    def time_to_error(device=None, echo=print):
        calls.append(dict(time_to_error=device))
        return [{"solver": "smc", "segments": 66, "seconds_to_5_percent": 90.0}]
    module = types.ModuleType("fpi_cl.studies.bench")
    module.run = run
    module.time_to_error = time_to_error
    monkeypatch.setitem(sys.modules, "fpi_cl.studies.bench", module)
    monkeypatch.setattr(importlib.import_module("fpi_cl.studies"), "bench", module, raising=False)
    return calls


def test_bench_wiring(fake_bench):
    result = invoke("bench", "--segments", "6,18", "--paths", "1e4", "--precision", "float",
                    "--format", "json", "--device", "0")
    assert result.exit_code == 0, result.output
    assert fake_bench == [dict(device="0", segments=(6, 18), paths=10000, precisions=("float",)),
                          dict(time_to_error="0")]
    rows = strict_json(result.stdout)                  # NaN became null
    assert [r["segments"] for r in rows] == [6, 18, 66] and rows[0]["ratio"] is None
    assert rows[-1]["seconds_to_5_percent"] == 90.0
    assert "measuring" in result.stderr
    # each JSON row carries the run's record (bench has no config, so no config or seed)
    record = rows[0]["provenance"]
    assert all(r["provenance"] == record for r in rows)
    assert record["fpi_cl_version"] == fpi_cl.__version__ and record["command"] == "bench"
    assert record["device"]["name"] and record["wall_seconds"] > 0

    result = invoke("bench", "--precision", "both", "--no-time-to-error")
    assert result.exit_code == 0, result.output
    assert fake_bench[-1]["precisions"] == ("float", "double")
    assert fake_bench[-1]["segments"] == (6, 18, 66, 258)
    assert "paths_per_second" in result.stdout.splitlines()[0]


@pytest.mark.parametrize("args, name", [(["--segments", "3,6"], "--segments"),
                                        (["--segments", "six"], "--segments"),
                                        (["--precision", "half"], "--precision"),
                                        (["--format", "csv"], "--format")])
def test_bench_bad_flags(fake_bench, args, name):
    assert_bad_input(invoke("bench", *args), name)
    assert fake_bench == []


# --- output helpers -----------------------------------------------------------------

def test_json_never_has_nan():
    r = fake_result(12, None)
    r.rel_stderr, r.paths_per_second = float("nan"), float("inf")
    d = strict_json(output.format_json([r], False))[0]
    assert d["rel_stderr"] is None and d["paths_per_second"] is None


def test_table_marker_and_percent():
    from fpi_cl.config.solve import parse_solve_config
    cfg = parse_solve_config(merged(BASE, {"sweep": {"arclength": [12, 13]}}))
    low = fake_result(13, None)
    low.ess, low.warning = 12.0, "effective sample size 12 < 100: the standard error is not reliable"
    text = output.format_table([fake_result(12, None), low], cfg)
    rows = {ln.split("|")[0].strip(): ln for ln in text.splitlines() if "|" in ln}
    assert rows["12"].rstrip().endswith("±3.1%") and rows["13"].rstrip().endswith("±3.1%*")
    assert any(ln.startswith("* ") for ln in text.splitlines())
    assert [output.percent_text(x) for x in (0.031, 0.25, 0.0012, 2.5)] == ["3.1%", "25%", "0.12%", "250%"]


def test_write_atomic_replaces(tmp_path):
    target = tmp_path / "a.txt"
    output.write_atomic(target, "one\n")
    output.write_atomic(target, "two\n")
    assert target.read_text() == "two\n"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]
    assert target.stat().st_mode & 0o644 == 0o644


def test_shipped_configs_are_valid():
    from fpi_cl.config.solve import load_solve_config
    paths = sorted((REPO / "configs" / "solve").glob("*.yaml"))
    names = {p.name for p in paths}
    assert {"demo_sweep.yaml", "single.yaml", "validation_m5.yaml", "validation_m6.yaml",
            "validation_m66.yaml"} <= names
    for p in paths:
        assert p.read_text().startswith("#"), p
        load_solve_config(p)
