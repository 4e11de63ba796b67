"""Config files are read strictly and within bounds (fpi_cl/config/yaml_input.py): each
hostile input is one UserError line naming the file, found before anything is built."""
from __future__ import annotations

import time

import pytest

from fpi_cl.config.solve import MAX_PATHS, load_solve_config, parse_solve_config
from fpi_cl.config.yaml_input import MAX_DEPTH, load_yaml_text
from fpi_cl.errors import UserError

BASE = "arclength: 12\n"


def load(tmp_path, text, name="c.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return load_solve_config(path)


def one_line_error(tmp_path, text, *words):
    with pytest.raises(UserError) as err:
        load(tmp_path, text)
    message = str(err.value)
    assert "\n" not in message and len(message) < 300, message
    assert str(tmp_path / "c.yaml") in message
    for w in words:
        assert w in message, message
    return message


def test_a_valid_config_still_reads(tmp_path):
    cfg = load(tmp_path, BASE + "paths: 1e6\nseed: 010\nmedium: {sigma_a: 0.1, sigma_b: 1.5e-1}\n")
    assert cfg.paths == 1_000_000 and cfg.medium.sigma_b == pytest.approx(0.15)
    assert cfg.seed == 10                      # YAML 1.2: decimal, not octal eight


def test_duplicate_keys_are_errors(tmp_path):
    one_line_error(tmp_path, BASE + "paths: 10\npaths: 20\n", "duplicate key", "'paths'", "line 3")
    one_line_error(tmp_path, BASE + "medium: {sigma_a: 0.1, sigma_a: 0.2}\n", "duplicate key")


def test_yaml_1_1_forms_are_not_numbers_or_booleans(tmp_path):
    one_line_error(tmp_path, BASE + "seed: 1:30\n", "seed")           # 1.1: ninety
    one_line_error(tmp_path, BASE + "precision: yes\n", "precision")  # 1.1: true
    assert load_yaml_text("a: on\nb: 0x10\nc: .inf\nd: ~\n", "t") == {"a": "on", "b": 16,
                                                                    "c": float("inf"), "d": None}


def test_alias_bomb_is_refused_at_once(tmp_path):
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    for i in range(1, 10):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]")
    start = time.perf_counter()
    message = one_line_error(tmp_path, "\n".join(lines) + "\n", "values once aliases are expanded")
    assert time.perf_counter() - start < 5.0 and len(message) < 300


def test_deep_nesting_is_one_line(tmp_path):
    one_line_error(tmp_path, BASE + "medium: " + "[" * 3000 + "]" * 3000 + "\n", "nested", "deep")
    one_line_error(tmp_path, BASE + "medium: " + "[" * (MAX_DEPTH + 1) + "]" * (MAX_DEPTH + 1) + "\n",
                   "nested")


def test_oversized_and_binary_files(tmp_path):
    one_line_error(tmp_path, BASE + "#" * (2 << 20) + "\n", "KiB")
    one_line_error(tmp_path, BASE + "title: a\0b\n", "NUL")


def test_bad_values_are_quoted_briefly(tmp_path):
    message = one_line_error(tmp_path, BASE + "precision: " + "x" * 5000 + "\n", "precision")
    assert "x" * 100 not in message


@pytest.mark.parametrize("paths", [MAX_PATHS + 1, 1e19, 1e30, 10 ** 30])
def test_paths_have_a_stated_limit(paths):
    with pytest.raises(UserError, match=r"paths: must be <= 9007199254740992"):
        parse_solve_config({"arclength": 12, "paths": paths})
    assert parse_solve_config({"arclength": 12, "paths": MAX_PATHS}).paths == MAX_PATHS


@pytest.mark.parametrize("bad", [{"medium": {"sigma_a": True}}, {"medium": {"sigma_b": "0.1"}},
                                 {"arclength": "12"}, {"sweep": {"arclength": [True]}}])
def test_numbers_must_be_numbers(bad):
    with pytest.raises(UserError, match="must be a valid number"):
        parse_solve_config({"arclength": 12, **bad})


def test_render_numbers_must_be_numbers():
    from fpi_cl.config.scene import parse_render_config
    with pytest.raises(UserError, match="receiver.width: must be a valid number"):
        parse_render_config({"receiver": {"width": "4"}})


def test_segments_have_a_stated_limit():
    from fpi_cl.config.scene import parse_render_config
    from fpi_cl.config.solve import MAX_SEGMENTS
    for parse, base in ((parse_solve_config, {"arclength": 1e8}), (parse_render_config, {})):
        for too_many in (MAX_SEGMENTS + 1, 600, 10 ** 7):
            with pytest.raises(UserError, match=r"segments: must be <= 258 .*generator's weights degenerate"):
                parse({**base, "segments": too_many})
    assert parse_solve_config({"arclength": 1e5, "segments": MAX_SEGMENTS}).segments == MAX_SEGMENTS


def test_the_issue_large_m_case_is_refused_with_its_reason(tmp_path):
    """`weight: unit`, M = 1500, S = 3000 returned 0 with no valid path (the exact answer is
    ~1e+1640): now one line and exit 2, naming segments and why."""
    from tests.helpers import invoke
    cfg = tmp_path / "m1500.yaml"
    cfg.write_text("weight: unit\nsegments: 1500\narclength: 3000\nsolver: generation\n")
    result = invoke("solve", cfg, "--out", tmp_path / "out.json")
    assert result.exit_code == 2
    line = result.stderr.strip()
    assert "\n" not in line and "segments: must be <= 258" in line and "degenerate" in line
    assert not (tmp_path / "out.json").exists()


@pytest.mark.parametrize("key", ["segments", "paths", "seed"])
def test_integers_given_as_text_are_refused(key):
    """`segments: "6"` is a quoted string: refused like "0.1" for a float key (it was
    silently read as 6); an integral float such as 1e6 is a number and stays accepted."""
    with pytest.raises(UserError, match=rf"{key}: must be an integer, not text \('6'\)|{key}: must be an integer, not text \(got '6'\)"):
        parse_solve_config({"arclength": 12.0, key: "6"})
    assert getattr(parse_solve_config({"arclength": 12.0, key: 6e0}), key) == 6


@pytest.mark.parametrize("changes, words", [
    ({"receiver": {"width": 1e300}}, "receiver.width: must be <= 1e+30"),
    ({"receiver": {"center": [0, 0, 1e300]}}, "receiver.center: coordinates must be at most 1e+30"),
    ({"objects": [{"type": "sphere", "center": [0, 0, 10], "radius": 1e300, "sigma_b": 0.5}]},
     "radius: must be <= 1e+30"),
    ({"paths_per_pixel": 1}, "paths_per_pixel: must be >= 2"),
    ({"work_group_size": 1 << 40}, "work_group_size: must be <= 4096"),
    ({"batch_paths": 1e300}, "batch_paths: must be <= 9007199254740992"),
])
def test_render_sizes_have_stated_limits(changes, words):
    """Each was a traceback (radius 1e300), a numpy overflow warning above the error
    (width or centre 1e300), an error image of NaN (one path per pixel), or silently taken
    (a work-group of 2^40)."""
    from fpi_cl.config.scene import parse_render_config
    with pytest.raises(UserError) as err:
        parse_render_config(changes)
    assert words in str(err.value) and "\n" not in str(err.value), str(err.value)


@pytest.mark.parametrize("changes, words", [
    ({"source": {"position": [1e300, 0, 0], "direction": [1, 0, 0]}}, "source.position: coordinates must be at most 1e+30"),
    ({"work_group_size": 1 << 40}, "work_group_size: must be <= 4096"),
])
def test_solve_sizes_have_stated_limits(changes, words):
    with pytest.raises(UserError) as err:
        parse_solve_config({"arclength": 12.0, **changes})
    assert words in str(err.value), str(err.value)


@pytest.mark.parametrize("text, words", [
    ("paths: 2000\nseed: \x01\n", "character U+0001 at position"),
    ("paths: " + "1" * 5000 + "\n", "an integer of 5000 digits"),
    ("paths: !!int 1.5\n", "'1.5' is not an integer"),
    ("arclength: !!float twelve\n", "'twelve' is not a number"),
])
def test_yaml_scalars_that_were_tracebacks(text, words):
    with pytest.raises(UserError) as err:
        load_yaml_text(text, "c.yaml")
    assert str(err.value).startswith("c.yaml: invalid YAML") and words in str(err.value)
    assert "\n" not in str(err.value)


def test_chain_sizes_have_a_limit():
    """chain.length 1e300 was taken (a run with no chain at all)."""
    with pytest.raises(UserError, match=r"chain.length: must be <= 9007199254740992"):
        parse_solve_config({"arclength": 12.0, "solver": "perturbation", "chain": {"length": 1e300}})
