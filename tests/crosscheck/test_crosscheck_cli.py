"""`fpi-cl crosscheck mcx`: a tiny case end to end (seconds), and its refusals."""
from __future__ import annotations

import importlib.util
import json
import math

import numpy as np
import pytest
import yaml

from fpi_cl.crosscheck import compare
from fpi_cl.errors import UserError
from tests.helpers import invoke

CASE = dict(weight="physical", segments=40, seed=3, paths=20000,
            medium=dict(sigma_a=0.01, sigma_b=2.0, g=0.5, epsilon=0.0, refractive_index=1.37),
            source=dict(position=[0, 0, 0], direction=[0, 0, 1]),
            receiver=dict(position=[0, 0, 3], direction="integrate"),
            sweep=dict(arclength=[6.0, 7.0]))


def write(tmp_path, cfg):
    path = tmp_path / "case.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_rotation_to_x_takes_the_source_direction_to_x():
    for d in ([0, 0, 1], [0, 1, 0], [-1, 0, 0], [0.6, 0.0, -0.8], [1, 0, 0]):
        r = compare.rotation_to_x(d)
        assert np.allclose(r @ np.asarray(d, float), [1, 0, 0])
        assert np.allclose(r @ r.T, np.eye(3))
        assert np.linalg.det(r) == pytest.approx(1.0)


def test_richardson_removes_a_first_order_error():
    exact, c = 2.0, 5.0
    values = {m: (exact + c / m, 0.01) for m in (66, 130, 258)}
    value, err = compare.richardson(values)
    assert value == pytest.approx(exact, rel=1e-12)
    assert err == pytest.approx(math.hypot(258 * 0.01, 130 * 0.01) / 128)


def test_richardson_of_order_two_removes_a_second_order_error_and_order_one_does_not():
    exact, c = 2.0, 500.0
    values = {m: (exact + c / m ** 2, 0.01) for m in (258, 516, 1032)}
    value, err = compare.richardson(values, 2)
    assert value == pytest.approx(exact, rel=1e-12)
    assert err == pytest.approx(math.hypot(1032 ** 2 * 0.01, 516 ** 2 * 0.01) / (1032 ** 2 - 516 ** 2))
    assert abs(compare.richardson(values, 1)[0] - exact) > 0.5 * c / 1032 ** 2


@pytest.mark.parametrize("changes, order", [({}, 1), ({"placement": "trapezoid"}, 2),
                                            ({"medium": {"g": 0.0}}, 2),
                                            ({"medium": {"g": 0.0, "epsilon": 0.05}}, 1)])
def test_the_extrapolation_order_follows_the_discretisation(changes, order):
    from fpi_cl.config.solve import parse_solve_config
    raw = {"weight": "physical", "solver": "forward", "segments": 130, "length_unit": "mm",
           "medium": {"sigma_a": 0.01, "sigma_b": 1.0, "g": 0.9, "epsilon": 0.0},
           "source": {"position": [0, 0, 0], "direction": [1, 0, 0]},
           "receiver": {"position": [5, 5, 0], "direction": "integrate"},
           "arclength": 20, "paths": 1000}
    for key, value in changes.items():
        raw[key] = {**raw[key], **value} if isinstance(value, dict) else value
    assert compare.discretisation_order(parse_solve_config(raw)) == order


@pytest.mark.opencl
def test_crosscheck_mcx_runs_a_tiny_case(tmp_path):
    # not imported here: MCX-CL in a process that runs PoCL breaks both (the command runs it
    # in a process of its own)
    if importlib.util.find_spec("pmcxcl") is None:
        pytest.skip("pmcxcl (the extra .[mcx]) is not installed")
    out = tmp_path / "out"
    r = invoke("crosscheck", "mcx", str(write(tmp_path, CASE)), "--segments", "20,40",
               "--photons", "100000", "--repeats", "3", "--voxel", "0.5", "--out", str(out))
    assert r.exit_code == 0, r.output
    for name in ("crosscheck.md", "crosscheck.json", "crosscheck.png"):
        assert (out / name).stat().st_size > 0
    data = json.loads((out / "crosscheck.json").read_text())
    # MCX's gates conserve the photons e^(−μa S) leaves (the conversion to n is right)
    assert all(abs(x - 1) < 0.01 for x in data["mcx_totals_ratio"])
    assert not data["warnings"]
    assert data["order"] == 1 and "M → ∞ (1/M)" in (out / "crosscheck.md").read_text()  # g 0.5
    assert data["fpi_receiver"] == "voxel"          # the source is along z: an axis
    assert data["delay_rule"] in ("law", "measured")
    for row in data["rows"]:
        # fpi-cl's walk at M = 40 is the discrete model, ≲ 10 % from the RTE here
        # (σ_b Δs = 0.35 per joint): a gross error in either code (a unit, a factor 4π,
        # a shifted gate) is far outside 4 SE + 10 %
        rel = row["relative"]["40"]
        assert abs(rel["value"]) < 0.10 + 4 * rel["stderr"], row
        assert row["time_ns"] == pytest.approx(1.37 * row["arclength"] / 299.792458)


def test_crosscheck_refuses_cases_it_cannot_compare(tmp_path):
    for change, key in [(dict(receiver=dict(position=[0, 0, 3], direction=[0, 0, 1]),
                              solver="forward"), "receiver.direction"),
                        (dict(sweep=dict(arclength=[6.0, 7.0, 9.0])), "sweep.arclength"),
                        (dict(length_unit="cm"), "length_unit"),
                        (dict(source=dict(position=[0, 0, 0], direction=[0.6, 0.8, 0.0]),
                              extra=["--fpi-receiver", "voxel"]), "--fpi-receiver voxel")]:
        extra = change.pop("extra", [])
        r = invoke("crosscheck", "mcx", str(write(tmp_path, {**CASE, **change})),
                   "--out", str(tmp_path / "o"), *extra)
        assert r.exit_code == 2, r.output
        assert key in r.stderr and "Traceback" not in r.output + r.stderr
        assert not (tmp_path / "o").exists()


def test_the_booking_delay_is_the_runs_own_where_its_gates_agree():
    agree = [0.76, 0.77, 0.75, 0.74]
    assert compare.booking_delay(agree, 1.0) == (pytest.approx(0.755), "measured")
    assert compare.booking_delay(agree, 1.0, "law") == (pytest.approx(0.455), "law")
    # spread wider than 0.1 voxel, or outside [0, voxel]: the law, unless asked
    for noisy in ([0.3, 0.6, 0.45], [0.5, 1.2], [-0.1, 0.0]):
        assert compare.booking_delay(noisy, 1.0) == (pytest.approx(0.455), "law")
    assert compare.booking_delay([0.3, 0.6, 0.5], 1.0, "measured") == (pytest.approx(0.5), "measured")
    assert compare.booking_delay([0.2, 0.25], 0.5) == (pytest.approx(0.225), "measured")
    with pytest.raises(UserError, match="--delay measured"):
        compare.booking_delay([math.nan], 1.0, "measured")
