"""`fpi-cl validate` (validation studies): the config schema and its one-line errors, the
comparison arithmetic, the files a run writes (CSV in the dissertation's layout, JSON,
Markdown, PNG), Ctrl-C, and a CI-sized M = 5 study whose unbiased estimators must agree
with the FPI-SW quadrature within 4 standard errors in every feasible cell."""
from __future__ import annotations

import csv
import importlib
import json
import math
from pathlib import Path

import pytest
import yaml

from tests.helpers import invoke
from fpi_cl.errors import Interrupted, UserError
from fpi_cl.studies.validation.study import Cell, Study, agreement, planned_runs, ratio, run_study, z_score
from fpi_cl.config.validation import load_validation_config, parse_validation_config

REPO = Path(__file__).resolve().parents[2]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

SMALL = dict(
    segments=5, paths=4096, seed=3,
    medium=dict(sigma_a=0.004, sigma_b=0.1, mu=1.0, epsilon=0.075),
    source=dict(position=[0, 0, 0], direction=[1, 0, 0]),
    receiver=dict(position=[10, 0, 0], direction=[1, 0, 0]),
    # S = 11 at 135° is infeasible: an N/A cell.
    sweep=dict(arclength=[11, 16, 20], receiver_angle_deg=[0, 135]),
)


def write(tmp_path, filename="study.yaml", **changes) -> Path:
    data = {**SMALL, **changes}
    path = tmp_path / filename
    path.write_text(yaml.safe_dump(data))
    return path


# --- configs ----------------------------------------------------------------------------

def test_shipped_configs_are_valid():
    paths = sorted((REPO / "configs" / "validation").glob("*.yaml"))
    assert {p.name for p in paths} >= {"m5.yaml", "m6.yaml", "m66.yaml"}
    for p in paths:
        assert p.read_text().startswith("#"), p
        cfg = load_validation_config(p)
        assert cfg.name == p.stem
        # the validation grid (m66_smc.yaml: 15 of its cells)
        assert set(cfg.sweep.arclength) <= {11, 12, 13, 14, 15, 16, 17, 18, 19, 20}
        assert set(cfg.sweep.receiver_angle_deg) <= {0, 45, 90, 135, 180}
        if p.stem != "m66_smc":
            assert len(cfg.sweep.arclength) == 10 and len(cfg.sweep.receiver_angle_deg) == 5
        assert cfg.medium.sigma_b == 0.1 and cfg.medium.epsilon == 0.075
        for weight in cfg.weights:
            for method in cfg.methods:
                if method != "quadrature":
                    cfg.solve_config(weight, method)
    m66 = load_validation_config(REPO / "configs" / "validation" / "m66.yaml")
    assert m66.convergence.paths == [10 ** 6, 10 ** 7, 10 ** 8] and m66.convergence.full == [10 ** 9]
    counts = [n for section, _, _, n in planned_runs(m66, full=True) if section == "convergence"]
    assert 10 ** 9 in counts and 10 ** 9 not in [n for s, _, _, n in planned_runs(m66) if s == "convergence"]


@pytest.mark.parametrize("changes,key", [
    (dict(segments=3), "segments"),
    (dict(methods=["quadrature", "bogus"]), "methods"),
    (dict(weights=["unit"]), "weights"),
    (dict(paths=0), "paths"),
    (dict(colour="red"), "colour"),
    (dict(segments=7, methods=["quadrature"]), "quadrature"),
    (dict(weights=["fpi-rt"], methods=["quadrature"]), "quadrature"),
    (dict(sweep=dict(receiver_angle_deg=[0])), "arclength"),
    (dict(convergence=dict(paths=[])), "convergence.paths"),
    (dict(convergence=dict(paths=[100], methods=["quadrature"])), "convergence.methods"),
    (dict(name="a/b"), "name"),
])
def test_bad_config_is_one_line(tmp_path, changes, key):
    path = write(tmp_path, **changes)
    out = tmp_path / "out"
    result = invoke("validate", path, "--out", out)
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and str(path) in lines[0], result.stderr
    assert "Traceback" not in result.output
    assert not (out / "validation.md").exists()


def test_missing_config_and_bad_flags(tmp_path):
    result = invoke("validate", tmp_path / "nope.yaml")
    assert result.exit_code == 2 and "no such file" in result.stderr
    path = write(tmp_path)
    result = invoke("validate", path, "--convergence-paths", "1e3,x")
    assert result.exit_code == 2 and result.stderr.count("\n") == 1
    result = invoke("validate", path, "--convergence-paths", "1e3")
    assert result.exit_code == 2 and "no convergence study" in result.stderr
    (tmp_path / "file").write_text("")
    result = invoke("validate", path, "--out", tmp_path / "file")
    assert result.exit_code == 2


def test_config_errors_name_the_file():
    with pytest.raises(UserError, match=r"^x\.yaml: segments"):
        parse_validation_config({**SMALL, "segments": 2}, "x.yaml")


# --- comparison arithmetic ------------------------------------------------------------------

def cell(log10, rel, feasible=True, ess=1e6):
    return Cell(12.0, 0.0, feasible, log10, rel, "", ess=ess)


def test_z_score_is_scale_free():
    # 1.02e+300 ± 1 % against 1e+300 ± 0: two standard errors, far past double range too.
    for exponent in (-300.0, 0.0, 300.0, 900.0):
        z = z_score(cell(exponent + math.log10(1.02), 0.01), cell(exponent, 0.0))
        assert z == pytest.approx(0.02 / 0.0102, rel=1e-9)
    assert ratio(cell(302.0, 0.1), cell(300.0, 0.1)) == pytest.approx(100.0)
    # Quadrature error enters the denominator.
    assert z_score(cell(0.0, 0.0), cell(math.log10(1.0 / 1.01), 0.01)) == pytest.approx(1.0, rel=1e-2)
    assert z_score(cell(None, None), cell(0.0, 0.0)) is None
    assert z_score(cell(0.0, 0.1), cell(None, None, feasible=False)) is None


# --- a CI-sized study end to end --------------------------------------------------------------

@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("validate")
    path = write(tmp, filename="small.yaml", paths=1 << 16, sweep=dict(
        arclength=[11, 13, 15, 17, 19, 20], receiver_angle_deg=[0, 45, 90, 135, 180]))
    out = tmp / "report"
    result = invoke("validate", path, "--out", out)
    assert result.exit_code == 0, result.stderr
    return path, out, result


@pytest.mark.slow
@pytest.mark.opencl
def test_writes_report_csv_json_and_plots(small_run):
    path, out, result = small_run
    report = (out / "validation.md").read_text()
    assert f"fpi-cl validate {path}" in report
    for method in ("quadrature", "angles-measure", "generation-measure", "angles-uniform",
                   "generation-dissertation"):
        assert f"**{method}**" in report
        assert (out / "csv" / f"small_fpi-sw_{method}.csv").exists()
    assert "not G_M" in report and "agrees with quadrature" in report
    for png in ("small_fpi-sw.png", "small_fpi-sw_agreement.png", "small_fpi-rt.png"):
        data = (out / png).read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 10000
        assert f"]({png})" in report
    record = json.loads((out / "validation.json").read_text())
    assert record[0]["name"] == "small" and len(record[0]["tables"]) == 10   # + FPI-RT quadrature
    assert not list(out.glob(".*.tmp")) and not list((out / "csv").glob(".*.tmp"))


@pytest.mark.slow
@pytest.mark.opencl
def test_csv_is_the_dissertation_layout(small_run):
    _, out, _ = small_run
    rows = list(csv.reader((out / "csv" / "small_fpi-sw_generation-measure.csv").open()))
    assert rows[0] == ["S", "0 deg", "0 deg rel_stderr", "45 deg", "45 deg rel_stderr", "90 deg",
                       "90 deg rel_stderr", "135 deg", "135 deg rel_stderr", "180 deg",
                       "180 deg rel_stderr"]
    assert [r[0] for r in rows[1:]] == ["11", "13", "15", "17", "19", "20"]
    by_s = {r[0]: r for r in rows[1:]}
    assert by_s["11"][7] == "N/A" and by_s["11"][8] == "N/A"           # |q| > 3: no path
    assert by_s["20"][1].count("e") == 1 and float(by_s["20"][2]) < 0.05
    quad = list(csv.reader((out / "csv" / "small_fpi-sw_quadrature.csv").open()))
    assert quad[0][2] == "0 deg rel_error" and float(quad[-1][2]) < 1e-6


@pytest.mark.slow
@pytest.mark.opencl
def test_measure_estimators_agree_with_quadrature_in_every_cell(small_run):
    """The issue's acceptance criterion, CI-sized: each unbiased estimator within 4 SE of
    the quadrature in every feasible cell, and the biased ones visibly off."""
    _, out, _ = small_run
    record = json.loads((out / "validation.json").read_text())[0]
    tables = {(t["weight"], t["method"]): t for t in record["tables"]}
    for method in ("angles-measure", "generation-measure"):
        cells = [c for c in tables[("fpi-sw", method)]["cells"] if c["feasible"]]
        assert len(cells) >= 20
        for c in cells:
            assert abs(c["z"]) <= 4.0, (method, c["arclength"], c["receiver_angle_deg"], c["z"])
            assert 0.0 < c["valid_fraction"] <= 1.0
    ratios = [c["ratio_to_reference"] for c in tables[("fpi-sw", "generation-dissertation")]["cells"]
              if c["feasible"]]
    assert max(ratios) > 2.0 and min(ratios) < 0.8


@pytest.mark.opencl
def test_interrupt_writes_what_finished(tmp_path, monkeypatch):
    validate = importlib.import_module("fpi_cl.studies.validation.study")
    calls = []
    real = validate.monte_carlo_table

    def interrupted(cfg, weight, method, paths, device, progress=None):
        calls.append(method)
        if len(calls) == 2:
            table = validate.Table(weight, method, paths)
            raise Interrupted(table)
        return real(cfg, weight, method, paths, device, progress)
    monkeypatch.setattr(validate, "monte_carlo_table", interrupted)
    out = tmp_path / "out"
    result = invoke("validate", write(tmp_path, paths=1024), "--out", out)
    assert result.exit_code == 130
    assert "interrupted" in result.stderr and "Traceback" not in result.output
    report = (out / "validation.md").read_text()
    assert "**Interrupted**" in report and "**angles-measure**" in report
    assert "did not run" in report
    assert len(calls) == 2


@pytest.mark.opencl
def test_convergence_study_writes_its_tables_and_figures(tmp_path):
    path = write(tmp_path, filename="conv.yaml", weights=["fpi-sw"], methods=["generation-measure"],
                 paths=2048, convergence=dict(paths=[512, 2048, 8192], full=[16384]))
    out = tmp_path / "out"
    result = invoke("validate", path, "--out", out, "--full")
    assert result.exit_code == 0, result.stderr
    for n in ("512", "8192", "16384"):
        assert (out / "csv" / f"conv_fpi-sw_generation-measure_{n}.csv").exists()
    for png in ("conv_fpi-sw_generation-measure_convergence.png", "conv_fpi-sw_generation-measure_paths.png"):
        assert (out / png).read_bytes().startswith(PNG_MAGIC)
    report = (out / "validation.md").read_text()
    assert "Convergence of FPI-SW generation-measure over 512, 2,048, 8,192, 16,384 paths" in report
    # The comparison run at 2048 paths is reused, not run twice.
    record = json.loads((out / "validation.json").read_text())[0]
    assert [t["paths"] for t in record["convergence"]] == [512, 2048, 8192, 16384]
    assert len(record["tables"]) == 1


@pytest.mark.opencl
def test_study_api_without_the_cli(device, tmp_path):
    cfg = parse_validation_config({**SMALL, "weights": ["fpi-sw"], "paths": 4096,
                                   "methods": ["quadrature", "generation-measure"]}, "api")
    study = run_study(cfg, "api", device)
    assert isinstance(study, Study) and not study.interrupted
    ag = agreement(study, "fpi-sw", "generation-measure")
    assert ag.compared == 5 and ag.within == 5 and ag.worst is not None
