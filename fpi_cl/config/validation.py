"""Validation-study configs (`fpi-cl validate`): schema, defaults and one-line errors.

A study runs several methods over one sweep of boundary conditions, for each weight
model, and compares them. Methods (METHODS below):
  quadrature              FPI-SW only, M <= 6: closed form (M = 4), recursion eq. 5.8
                          with a direct 3-D quadrature beside it (M = 5), recursion
                          eq. 5.9 (M = 6)
  angles-measure          angle-integration solver, estimator measure (unbiased)
  generation-measure      generation solver, estimator measure, midpoint bridge (unbiased)
  angles-uniform          angle-integration solver, estimator uniform (the dissertation's)
  generation-dissertation generation solver, estimator uniform, midpoint dissertation
                          (the method behind the dissertation's published tables)
  smc                     tempered sequential Monte Carlo (unbiased for a fixed schedule;
                          sized by the study's `smc:` block, not by `paths`)
Unknown keys are errors; `load_validation_config` raises UserError("FILE: key: problem").
"""
from __future__ import annotations

from pathlib import Path
from typing import Literal, Optional

from pydantic import Field, field_validator, model_validator

from fpi_cl.config.solve import (check_epsilon, check_physical_medium, MAX_PATHS, MAX_SEGMENTS, Endpoint, Medium, Smc, Strict, Sweep, _integer,
                                 config_mapping, parse_solve_config, read_yaml, validate_config)
from fpi_cl.errors import UserError

# name -> (solver, estimator, midpoint); quadrature has no solve config.
METHODS = {
    "quadrature": None,
    "angles-measure": ("angle-integration", "measure", "bridge"),
    "generation-measure": ("generation", "measure", "bridge"),
    "angles-uniform": ("angle-integration", "uniform", "bridge"),
    "generation-dissertation": ("generation", "uniform", "dissertation"),
    "smc": ("smc", "measure", "bridge"),
}
MethodName = Literal["quadrature", "angles-measure", "generation-measure", "angles-uniform",
                     "generation-dissertation", "smc"]
WeightName = Literal["fpi-sw", "fpi-rt"]
UNBIASED = ("angles-measure", "generation-measure", "smc")
QUADRATURE_MAX_SEGMENTS = 6


def _counts(v):
    if not isinstance(v, (list, tuple)) or not v:
        raise ValueError("must be a non-empty list of path counts")
    out = [_integer(x) for x in v]
    for n in out:
        if not isinstance(n, int) or n < 1:
            raise ValueError(f"must hold integers >= 1 (got {n!r})")
        if n > MAX_PATHS:      # checked here, not when the study reaches that count
            raise ValueError(f"must hold counts <= {MAX_PATHS} (got {n:.3g})")
    return sorted(set(out))


class Convergence(Strict):
    paths: list[int]
    full: list[int] = []                      # added by --full (1e9 in m66.yaml)
    methods: list[MethodName] = ["generation-measure"]
    weights: Optional[list[WeightName]] = None   # default: the study's weights

    _paths = field_validator("paths", mode="before")(lambda cls, v: _counts(v))
    _full = field_validator("full", mode="before")(lambda cls, v: [] if v in (None, []) else _counts(v))

    @field_validator("methods")
    @classmethod
    def _no_quadrature(cls, v):
        if not v:
            raise ValueError("must not be empty")
        if "quadrature" in v:
            raise ValueError("quadrature has no path count to converge in")
        return list(dict.fromkeys(v))


class ValidationConfig(Strict):
    name: Optional[str] = Field(None, pattern=r"^[A-Za-z0-9_.-]+$", max_length=100)   # file prefix; default: the file's stem
    title: Optional[str] = None
    segments: int = Field(ge=4, le=MAX_SEGMENTS)
    paths: int = Field(1_000_000, ge=1, le=MAX_PATHS)
    seed: int = Field(1, ge=0, lt=2 ** 64)
    precision: Literal["float", "double"] = "float"
    medium: Medium = Medium()
    source: Endpoint = Endpoint(position=(0, 0, 0), direction=(1, 0, 0))
    receiver: Endpoint = Endpoint(position=(10, 0, 0), direction=(1, 0, 0))
    sweep: Sweep
    weights: list[WeightName] = ["fpi-sw", "fpi-rt"]
    methods: list[MethodName] = [m for m in METHODS if m != "smc"]   # smc when asked
    convergence: Optional[Convergence] = None
    smc: Optional[Smc] = None      # settings of the smc method; defaults when absent

    _ints = field_validator("segments", "paths", "seed", mode="before")(lambda cls, v: _integer(v))

    @field_validator("weights", "methods")
    @classmethod
    def _unique(cls, v):
        if not v:
            raise ValueError("must not be empty")
        return list(dict.fromkeys(v))

    @model_validator(mode="after")
    def _consistent(self):
        if self.sweep.arclength is None:
            raise ValueError("sweep.arclength: required")
        if "quadrature" in self.methods and self.segments > QUADRATURE_MAX_SEGMENTS:
            raise ValueError(f"methods: quadrature needs segments <= {QUADRATURE_MAX_SEGMENTS} "
                             f"(got {self.segments}); drop it for longer paths")
        if "quadrature" in self.methods and "fpi-sw" not in self.weights:
            raise ValueError("methods: quadrature is for FPI-SW only: add fpi-sw to weights")
        if "fpi-sw" in self.weights and self.medium.sigma_b <= 0.0:
            raise ValueError("medium.sigma_b: must be > 0 for weight: fpi-sw (α = 1/(σ_b μ Δs))")
        check_epsilon(self.medium, "fpi-rt")
        check_physical_medium(self.medium, "fpi-rt")
        if self.convergence and self.convergence.weights:
            extra = set(self.convergence.weights) - set(self.weights)
            if extra:
                raise ValueError(f"convergence.weights: {sorted(extra)} not in weights")
        return self

    def convergence_weights(self) -> list[str]:
        if not self.convergence:
            return []
        return list(self.convergence.weights or self.weights)

    def solve_data(self, weight: str, method: str, paths: Optional[int] = None) -> dict:
        """The solve-config mapping for one (weight, method) run over the sweep."""
        solver, estimator, midpoint = METHODS[method]
        data = {"solver": solver, "weight": weight, "estimator": estimator, "midpoint": midpoint,
                "segments": self.segments, "paths": paths or self.paths, "seed": self.seed,
                "precision": self.precision, "medium": self.medium.model_dump(),
                "source": self.source.model_dump(), "receiver": self.receiver.model_dump(),
                "sweep": self.sweep.model_dump(exclude_none=True)}
        if solver == "smc":
            del data["paths"]           # sized by smc.particles and smc.runs
            if self.smc is not None:
                data["smc"] = self.smc.model_dump(exclude_none=True)
        return data

    def solve_config(self, weight: str, method: str, paths: Optional[int] = None):
        return parse_solve_config(self.solve_data(weight, method, paths), f"{self.name}: {weight} {method}")


def parse_validation_config(data, source: str = "config") -> ValidationConfig:
    data = config_mapping(data, source)
    if "name" not in data and source != "config":
        data = {**data, "name": Path(source).stem}
    cfg = validate_config(ValidationConfig, data, source)
    if cfg.name is None:
        cfg = cfg.model_copy(update={"name": "validation"})
    return cfg


def load_validation_config(path, settings=()) -> ValidationConfig:
    """The config in the file at `path`, with the `--set` KEY=VALUE `settings` applied."""
    from fpi_cl.config.yaml_input import apply_settings
    return parse_validation_config(apply_settings(read_yaml(path), settings, str(path)), str(path))


def with_overrides(cfg: ValidationConfig, source: str, paths: Optional[int] = None,
                   seed: Optional[int] = None, convergence_paths: Optional[list] = None) -> ValidationConfig:
    """The config with command-line overrides applied (and validated again)."""
    data = cfg.model_dump(exclude_none=True)
    if paths is not None:
        data["paths"] = paths
    if seed is not None:
        data["seed"] = seed
    if convergence_paths is not None:
        if cfg.convergence is None:
            raise UserError(f"--convergence-paths: {source} has no convergence study")
        data["convergence"]["paths"] = list(convergence_paths)
    return parse_validation_config(data, source)
