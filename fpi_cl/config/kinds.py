"""The three kinds of config (solve, render, validation) side by side, for `fpi-cl config`:
a file's kind, its resolved form (every default filled in) and each kind's JSON schema."""
from __future__ import annotations

import json

from fpi_cl.config.yaml_input import apply_settings, read_yaml
from fpi_cl.errors import UserError

KINDS = ("solve", "render", "validation")


def _model(kind: str):
    if kind == "solve":
        from fpi_cl.config.solve import SolveConfig
        return SolveConfig
    if kind == "render":
        from fpi_cl.config.scene import RenderConfig
        return RenderConfig
    from fpi_cl.config.validation import ValidationConfig
    return ValidationConfig


def parse_as(kind: str, data, path):
    """The document `data` of the file at `path` checked as a `kind` config, exactly as the
    command that reads that kind checks it (render and validation names default to the
    file's stem)."""
    if kind == "solve":
        from fpi_cl.config.solve import parse_solve_config
        return parse_solve_config(data, str(path))
    if kind == "render":
        from fpi_cl.config.scene import render_config_of_file
        return render_config_of_file(data, path)
    from fpi_cl.config.validation import parse_validation_config
    return parse_validation_config(data, str(path))


def load_config(path, settings=(), kind: str | None = None):
    """(kind, config) of the file at `path` with the `--set` settings applied. Without
    `kind`, the one kind the file is valid as; valid as none, the error of the kind whose
    keys it uses most; valid as several (a few keys that all kinds have), UserError
    asking for --kind."""
    data = apply_settings(read_yaml(path), settings, str(path))
    if kind is not None:
        return kind, parse_as(kind, data, path)
    fits, errors = {}, {}
    for k in KINDS:
        try:
            fits[k] = parse_as(k, data, path)
        except UserError as err:
            errors[k] = err
    if len(fits) == 1:
        return next(iter(fits.items()))
    if fits:
        raise UserError(f"{path}: is a valid {' and a valid '.join(fits)} config; "
                        f"choose with --kind {'|'.join(fits)}")
    keys = set(data) if isinstance(data, dict) else set()
    best = max(KINDS, key=lambda k: len(keys & set(_model(k).model_fields)))   # first on a tie
    raise UserError(f"{errors[best]} (read as a {best} config; --kind chooses another)")


def resolved(kind: str, config) -> dict:
    """The config as plain data with every key present: defaults filled in, and the
    block of settings the run uses where the file leaves it out (a solver's `chain:` or
    `smc:`), as the run would take it."""
    data = config.model_dump(mode="json")
    if kind == "solve":
        from fpi_cl.config.solve import Chain, Smc
        if data.get("chain") is None and config.solver in ("perturbation", "frenet-root-solve"):
            data["chain"] = Chain().model_dump(mode="json")
        if data.get("smc") is None and config.solver == "smc":
            data["smc"] = Smc().model_dump(mode="json")
    elif kind == "validation":
        from fpi_cl.config.solve import Smc
        if data.get("smc") is None and "smc" in config.methods:
            data["smc"] = Smc().model_dump(mode="json")
    return data


def to_yaml(data: dict) -> str:
    """YAML that the configs' strict reader reads back to the same values (keys in the
    schema's order; short lists such as vectors on one line)."""
    import yaml
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, allow_unicode=True)


def schema(kind: str) -> str:
    """The JSON schema of a `kind` config, from its pydantic model."""
    return json.dumps(_model(kind).model_json_schema(), indent=2) + "\n"
