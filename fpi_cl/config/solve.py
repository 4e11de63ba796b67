"""Solve configs (docs/method.md §7): schema, defaults and one-line errors.

Every key of docs/method.md §7 works as written; unknown keys are errors (a typo must not be
silently ignored). `load_solve_config` raises UserError with "FILE: key: problem".
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import ClassVar, Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, StrictFloat, ValidationError, field_validator, model_validator

from fpi_cl.config.yaml_input import read_yaml  # noqa: F401  (the configs' reader)
from fpi_cl.errors import UserError

UNIT_TOLERANCE = 1e-6
# Samples are counted in float64 records, exact up to 2^53: the most paths one boundary
# condition (or pixel) can take.
MAX_PATHS = 2 ** 53
# Coordinates and lengths (world units): squares and products of a few of them must stay
# far inside double range; nothing physical needs more than 1e30 units.
MAX_COORDINATE = 1e30
# Work-group sizes: a tuning key (devices take at most 256-4096); anything larger is a typo.
MAX_WORK_GROUP = 1 << 12
# Every solver and the renderer draw their paths (or their chains' first paths) from the
# split generator, whose importance weights degenerate as the number of its small-span
# nodes grows (docs/method.md §2.7): measured with W ≡ 1, M = 258 is still within ~3 SE of
# the exact answer at 1e6 paths, M = 400 is 2.4x low at ESS 22, M = 600 five decades low.
MAX_SEGMENTS = 258
# The forward solver (weight: physical) draws the photon walk itself, not from the
# generator, so only its cost bounds M; a diffusive tail needs M in the thousands
# (docs/physical.md §7).
MAX_FORWARD_SEGMENTS = 4096
SEGMENTS_LIMIT_REASON = ("beyond it the path generator's weights degenerate (with W = 1 at "
                         "M = 600 its answer is 5 decades low; docs/method.md §2.7)")


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _vector(v, name="vector"):
    if not isinstance(v, (list, tuple)) or len(v) != 3:
        raise ValueError("must be a list of 3 numbers")
    out = []
    for c in v:
        if isinstance(c, bool) or not isinstance(c, (int, float)):
            raise ValueError("must be a list of 3 numbers")
        if not math.isfinite(c):
            raise ValueError("must be finite")
        if abs(c) > MAX_COORDINATE:
            raise ValueError(f"coordinates must be at most {MAX_COORDINATE:g} in magnitude (got {c:g})")
        out.append(float(c))
    return tuple(out)


def _unit(v):
    v = _vector(v)
    norm = math.sqrt(sum(c * c for c in v))
    if norm == 0.0:
        raise ValueError("must be a unit vector (got the zero vector)")
    if abs(norm - 1.0) > UNIT_TOLERANCE:
        raise ValueError(f"must be a unit vector (length {norm:.6g})")
    return tuple(c / norm for c in v)


class Medium(Strict):
    sigma_a: float = Field(0.004, ge=0.0, le=MAX_COORDINATE, allow_inf_nan=False, strict=True)
    sigma_b: float = Field(0.1, ge=0.0, le=MAX_COORDINATE, allow_inf_nan=False, strict=True)
    mu: float = Field(1.0, gt=0.0, allow_inf_nan=False, strict=True)
    # Float directions resolve turns of ~1e-7 rad: a narrower unscattered joint cannot be
    # represented (1/(2ε²) must also stay inside float range); beyond 100 the narrow term is
    # flat on the sphere (and ε² would leave float range). `weight: physical` also takes
    # ε = 0: the unscattered direction kept exactly (MIN_EPSILON is checked by the configs).
    epsilon: float = Field(0.075, ge=0.0, le=100.0, allow_inf_nan=False, strict=True)
    # weight: physical (docs/method.md §3.5): the Henyey–Greenstein anisotropy of one
    # scattering (σ_a = μa, σ_b = μs in inverse length units; μs' = μs (1 − g)), and the
    # refractive index that turns path length into time of flight t = n S / c.
    g: Optional[float] = Field(None, gt=-1.0, lt=1.0, allow_inf_nan=False, strict=True)
    refractive_index: Optional[float] = Field(None, ge=1.0, le=10.0, allow_inf_nan=False, strict=True)

    @property
    def sigma_t(self) -> float:
        return self.sigma_a + self.sigma_b


# The narrowest unscattered joint the FPI kernels resolve (see Medium.epsilon).
MIN_EPSILON = 1e-5


def check_epsilon(medium: Medium, weight: str) -> None:
    """ε below MIN_EPSILON is for weight: physical only (ε = 0 there: no narrow density)."""
    if weight != "physical" and medium.epsilon < MIN_EPSILON:
        raise ValueError(f"medium.epsilon: must be >= {MIN_EPSILON:g} (got {medium.epsilon!r})"
                         + ("" if weight == "fpi-sw" else "; ε = 0 is for weight: physical"))


def check_physical_medium(medium: Medium, weight: str) -> None:
    if weight == "physical" and medium.g is None:
        raise ValueError("medium.g: required for weight: physical (the Henyey–Greenstein "
                         "anisotropy, e.g. 0.9)")
    if weight != "physical" and medium.g is not None:
        raise ValueError("medium.g: is for weight: physical (FPI-RT and FPI-SW use mu)")


# Lengths in a physical config are in this unit (for time of flight): c in unit per ns.
LENGTH_UNITS = {"mm": 299.792458, "cm": 29.9792458, "m": 0.299792458, "um": 299792.458}


class Endpoint(Strict):
    position: tuple[float, float, float]
    direction: tuple[float, float, float]

    _pos = field_validator("position", mode="before")(lambda cls, v: _vector(v))
    _dir = field_validator("direction", mode="before")(lambda cls, v: _unit(v))


class Receiver(Endpoint):
    """The receiver: a direction, or `direction: integrate` (solver: forward) for the
    angle-integrated n(x_R, S) = ∫ G dω; `voxel: SIDE` averages that n over the
    axis-aligned cube of side SIDE about `position` (as a voxel of MCX-CL's grid reads it)."""
    direction: object
    voxel: Optional[StrictFloat] = None

    @field_validator("voxel")
    @classmethod
    def _side(cls, v):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ValueError(f"must be a positive cube side (got {v})")
        return v

    @field_validator("direction", mode="before")
    @classmethod
    def _dir(cls, v):       # replaces Endpoint's (a unit vector only)
        if v == "integrate":
            return v
        if isinstance(v, str):
            raise ValueError(f"must be a unit vector or 'integrate' (got {v[:40]!r})")
        return _unit(v)

    @property
    def integrate(self) -> bool:
        return self.direction == "integrate"


class Sweep(Strict):
    arclength: Optional[list[StrictFloat]] = None
    receiver_angle_deg: Optional[list[StrictFloat]] = None

    @field_validator("arclength")
    @classmethod
    def _positive(cls, v):
        if v is not None:
            if not v:
                raise ValueError("must not be empty")
            for s in v:
                if not (math.isfinite(s) and s > 0):
                    raise ValueError(f"must hold positive numbers (got {s})")
        return v

    @field_validator("receiver_angle_deg")
    @classmethod
    def _finite(cls, v):
        if v is not None:
            if not v:
                raise ValueError("must not be empty")
            if not all(math.isfinite(a) for a in v):
                raise ValueError("must hold finite numbers")
        return v


def _integer(v):
    # YAML 1.2 reads 1e6 as a float: accept floats when integral. Text is refused, as for
    # the float keys: `segments: "6"` is a quoted string, not a number.
    if isinstance(v, bool):
        raise ValueError("must be an integer")
    if isinstance(v, str):
        raise ValueError(f"must be an integer, not text (got {v[:40]!r})")
    if isinstance(v, float):
        if not v.is_integer():
            raise ValueError("must be an integer")
        v = int(v)
    return v


def _power_of_two(v):
    if v is not None and v & (v - 1):
        raise ValueError("must be a power of two")
    return v


class Chain(Strict):
    """Markov-chain settings of `solver: perturbation` (docs/method.md §5): each chain records
    `length` states, one every `thinning` crankshaft moves after `burn_in` moves, and
    re-projects its path onto the constraints every `reproject_every` moves (0: never)."""
    length: int = Field(10_000, ge=1, le=MAX_PATHS)
    burn_in: int = Field(1_000, ge=0, le=MAX_PATHS)
    thinning: int = Field(1, ge=1, le=MAX_PATHS)
    reproject_every: int = Field(100, ge=0, le=MAX_PATHS)

    _ints = field_validator("length", "burn_in", "thinning", "reproject_every",
                            mode="before")(lambda cls, v: _integer(v))


class Forward(Strict):
    """Settings of `solver: forward` (docs/method.md §5.8). `guide: diffusion` draws the
    scatterings before the closing pair from a mixture of HG(g^k) (share `defensive`) and
    a vMF pulled toward the receiver by the diffusion approximation: for media where the
    walk forgets its direction long before it arrives (μs'·S of tens); `bridge` pulls
    them by the Gaussian bridge of the walk's own remaining runs (ε = 0, direction
    integrated; it keeps its ESS as M grows); `none` draws them from HG(g^k) itself, the
    physical walk."""
    guide: Literal["none", "diffusion", "bridge"] = "none"
    defensive: float = Field(0.1, gt=0.0, le=1.0, allow_inf_nan=False, strict=True)


class Smc(Strict):
    """Settings of `solver: smc` (docs/method.md §5.7): `runs` independent runs of `particles`
    paths each (default 1024), tempered from μ to W μ with temperatures chosen so the
    incremental weights keep an ESS fraction `cess`, `moves_per_temperature` Metropolis
    moves per particle at each temperature, `burn_in` plain moves from the generated
    seeds; `check_runs` runs with 4 × particles test the answer's stability. Move angles
    adapt towards the `acceptance` rate, starting from `initial_turn_scale` (radians);
    `schedule: pilot` fixes temperatures and angles from an uncounted pilot run."""
    DEFAULT_PARTICLES: ClassVar[int] = 1024
    particles: Optional[int] = Field(None, ge=1, le=1 << 24)
    runs: int = Field(8, ge=1, le=4096)
    check_runs: int = Field(1, ge=0, le=4096)
    moves_per_temperature: int = Field(2000, ge=1, le=1 << 20)
    cess: float = Field(0.9, gt=0.0, lt=1.0, allow_inf_nan=False, strict=True)
    burn_in: int = Field(1000, ge=0, le=1 << 24)
    acceptance: float = Field(0.3, gt=0.0, lt=1.0, allow_inf_nan=False, strict=True)
    initial_turn_scale: float = Field(math.pi, gt=0.0, le=2 * math.pi, allow_inf_nan=False, strict=True)
    reproject_every: int = Field(100, ge=0, le=1 << 20)
    # pilot: one uncounted run adapts temperatures and move scales, the counted runs
    # replay them (unbiased); adaptive: every run adapts its own (consistent only)
    schedule: Literal["pilot", "adaptive"] = "pilot"

    _ints = field_validator("particles", "runs", "check_runs", "moves_per_temperature",
                            "burn_in", "reproject_every",
                            mode="before")(lambda cls, v: None if v is None else _integer(v))


# A solve with no `solver:` key uses smc for FPI-RT weights from this many segments on
# (the unbiased estimator, bridge midpoint): there the generator's effective sample size
# collapses (docs/method.md §5.7); generation stays the default for unit, FPI-SW, short
# paths and the dissertation's estimators.
SMC_DEFAULT_FROM_SEGMENTS = 7


def default_solver(data: dict) -> str:
    """The solver a config without a `solver:` key runs (SMC_DEFAULT_FROM_SEGMENTS; the
    physical kernel's own forward walk for weight: physical)."""
    if data.get("weight") == "physical":
        return "forward"
    try:
        segments = _integer(data.get("segments", 66))
    except ValueError:
        return "generation"
    fpi_rt = data.get("weight", "fpi-rt") == "fpi-rt"
    unbiased = data.get("estimator", "measure") == "measure" and data.get("midpoint", "bridge") == "bridge"
    if fpi_rt and unbiased and isinstance(segments, int) and segments >= SMC_DEFAULT_FROM_SEGMENTS:
        return "smc"
    return "generation"


class SolveConfig(Strict):
    solver: Literal["generation", "angle-integration", "perturbation", "frenet-root-solve",
                    "smc", "forward"] = "generation"      # absent: default_solver()
    weight: Literal["fpi-rt", "fpi-sw", "unit", "physical"] = "fpi-rt"
    estimator: Literal["measure", "uniform"] = "measure"
    midpoint: Literal["bridge", "uniform", "dissertation"] = "bridge"
    segments: int = Field(66, ge=4, le=MAX_FORWARD_SEGMENTS)   # ≤ MAX_SEGMENTS but forward
    paths: int = Field(1_000_000, ge=1, le=MAX_PATHS)
    seed: int = Field(1, ge=0, lt=2 ** 64)
    precision: Literal["float", "double"] = "float"
    medium: Medium = Medium()
    source: Endpoint = Endpoint(position=(0, 0, 0), direction=(1, 0, 0))
    receiver: Receiver = Receiver(position=(10, 0, 0), direction=(1, 0, 0))
    # the unit of every length (weight: physical's time of flight, time_ns)
    length_unit: Literal["mm", "cm", "m", "um"] = "mm"
    # weight: physical, solver: forward, ε = 0: where a segment's scatterings are lumped.
    # joints: at the M − 1 joints (first order in Δs); trapezoid: also half-strength joints
    # at the source and (ω_R fixed) the receiver (second order; docs/physical.md)
    placement: Literal["joints", "trapezoid"] = "joints"
    arclength: Optional[float] = Field(None, gt=0.0, allow_inf_nan=False, strict=True)
    sweep: Optional[Sweep] = None
    chain: Optional[Chain] = None     # solver: perturbation only; defaults when absent
    smc: Optional[Smc] = None         # solver: smc only; defaults when absent
    forward: Optional[Forward] = None  # solver: forward only; defaults when absent
    # Tuning that never changes the numbers (results are independent of both).
    batch_paths: Optional[int] = Field(None, ge=1, le=MAX_PATHS)
    work_group_size: Optional[int] = Field(None, ge=1, le=MAX_WORK_GROUP)

    _ints = field_validator("segments", "paths", "seed", "batch_paths", "work_group_size",
                            mode="before")(lambda cls, v: None if v is None else _integer(v))

    _pow2 = field_validator("work_group_size")(lambda cls, v: _power_of_two(v))

    @model_validator(mode="before")
    @classmethod
    def _default_solver(cls, data):
        if isinstance(data, dict) and "solver" not in data:
            data = {**data, "solver": default_solver(data)}
        if isinstance(data, dict) and data.get("solver") == "smc" and "paths" not in data:
            # paths counts samples: smc's default is its particles × runs
            block = data.get("smc") if isinstance(data.get("smc"), dict) else {}
            try:
                runs = _integer(block.get("runs", Smc.model_fields["runs"].default))
                particles = _integer(block.get("particles") or Smc.DEFAULT_PARTICLES)
                data = {**data, "paths": particles * runs}
            except (ValueError, TypeError):
                pass                     # the block's own validation names the key
        return data

    @model_validator(mode="after")
    def _consistent(self):
        if self.arclength is None and (self.sweep is None or self.sweep.arclength is None):
            raise ValueError("arclength: required (or give sweep.arclength)")
        if self.midpoint == "dissertation" and self.estimator != "uniform":
            raise ValueError("midpoint: 'dissertation' needs estimator: uniform "
                             "(its density is not known, so it cannot be used with measure)")
        if self.weight == "fpi-sw" and self.medium.sigma_b <= 0.0:
            raise ValueError("medium.sigma_b: must be > 0 for weight: fpi-sw (α = 1/(σ_b μ Δs))")
        check_epsilon(self.medium, self.weight)
        check_physical_medium(self.medium, self.weight)
        if self.solver == "forward" and self.weight != "physical":
            raise ValueError("solver: forward needs weight: physical (its walk is the "
                             "normalised kernel's own)")
        if self.weight == "physical" and self.solver not in ("forward", "generation", "smc"):
            raise ValueError(f"solver: '{self.solver}' does not take weight: physical "
                             "(use forward, generation or smc)")
        if self.weight == "physical" and self.solver != "forward" and self.medium.epsilon == 0.0:
            raise ValueError(f"medium.epsilon: 0 needs solver: forward ({self.solver} draws "
                             "every joint's turn from a density, and ε = 0 is a delta)")
        if self.segments > MAX_SEGMENTS and self.solver != "forward":
            raise ValueError(f"segments: must be <= {MAX_SEGMENTS} (got {self.segments}) for "
                             f"solver: {self.solver}: {SEGMENTS_LIMIT_REASON}; solver: forward "
                             f"takes up to {MAX_FORWARD_SEGMENTS}")
        if self.forward is not None and self.solver != "forward":
            raise ValueError(f"forward: is for solver: forward (this config's is {self.solver})")
        if self.forward is not None and self.forward.guide == "bridge" and (
                self.medium.epsilon != 0.0 or not self.receiver.integrate
                or self.placement != "joints"):
            raise ValueError("forward.guide: bridge needs medium.epsilon: 0, receiver.direction: "
                             "integrate and placement: joints (its runs are the walk's "
                             "straight stretches between scatterings)")
        if self.placement == "trapezoid" and (self.solver != "forward" or self.medium.epsilon != 0.0):
            raise ValueError("placement: trapezoid is for weight: physical with solver: forward "
                             "and medium.epsilon: 0")
        if self.receiver.voxel is not None and not (self.receiver.integrate and self.solver == "forward"):
            raise ValueError("receiver.voxel: averages n(x_R, S) over a cube, which needs "
                             "solver: forward and receiver.direction: integrate")
        if self.receiver.integrate:
            if self.solver != "forward":
                raise ValueError("receiver.direction: integrate needs solver: forward")
            if self.sweep is not None and self.sweep.receiver_angle_deg is not None:
                raise ValueError("sweep.receiver_angle_deg: rotates the receiver direction, "
                                 "which receiver.direction: integrate integrates over")
        return self


class _Quoted:
    """A bad input value as an error quotes it: its repr, cut to a few characters."""

    def __init__(self, value):
        self.value = value

    def __repr__(self) -> str:
        from fpi_cl.config.yaml_input import _quote
        return _quote(self.value)


def _format_error(err: ValidationError) -> str:
    e = err.errors()[0]
    loc = ".".join(str(p) for p in e["loc"])
    msg = e["msg"]
    for prefix in ("Value error, ", "Assertion failed, "):
        if msg.startswith(prefix):
            msg = msg[len(prefix):]
    kind, got = e["type"], _Quoted(e.get("input"))
    if kind == "extra_forbidden":
        msg = "unknown key"
    elif kind == "missing":
        msg = "required"
    elif kind == "literal_error":
        msg = f"{msg} (got {got!r})"
    elif kind in ("greater_than_equal", "greater_than", "less_than", "less_than_equal"):
        op = {"greater_than_equal": ">=", "greater_than": ">", "less_than": "<",
              "less_than_equal": "<="}[kind]
        limit = next(iter(e.get("ctx", {}).values()), "?")
        msg = f"must be {op} {limit} (got {got!r})"
        if loc == "segments" and op == ">=":
            msg += ": M < 4 leaves no path space"
        elif loc == "segments" and str(limit) == str(MAX_FORWARD_SEGMENTS):   # a solve
            msg = (f"must be <= {MAX_SEGMENTS} (got {got!r}): {SEGMENTS_LIMIT_REASON}; "
                   f"solver: forward takes up to {MAX_FORWARD_SEGMENTS}")
        elif loc == "segments":
            msg += ": " + SEGMENTS_LIMIT_REASON
    elif kind in ("model_type", "dict_type", "model_attributes_type"):
        msg = f"must be a mapping of keys (got {got!r})"
    elif kind.endswith("_type") or kind.endswith("_parsing"):
        msg = f"{msg.replace('Input should be', 'must be')} (got {got!r})"
    msg = msg.replace("Input should be", "must be")
    if not loc:
        return msg
    if msg.startswith(loc.split(".")[-1] + ":") or msg.startswith(loc + ":"):
        return msg
    return f"{loc}: {msg}"


def config_mapping(data, source: str) -> dict:
    """A config document as a mapping (an empty document is an empty one)."""
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise UserError(f"{source}: must be a YAML mapping of keys to values")
    return data


def validate_config(model, data, source: str, format_error=None):
    """model validated from the document `data`; a schema error becomes one UserError line
    naming the key (`format_error`: the model's own wording, default _format_error)."""
    try:
        return model.model_validate(config_mapping(data, source))
    except ValidationError as err:
        raise UserError(f"{source}: {(format_error or _format_error)(err)}") from None


def parse_solve_config(data, source: str = "config") -> SolveConfig:
    return validate_config(SolveConfig, data, source)


def load_solve_config(path, settings=()) -> SolveConfig:
    """The config in the file at `path`, with the `--set` KEY=VALUE `settings` applied to
    its keys before it is checked."""
    from fpi_cl.config.yaml_input import apply_settings
    return parse_solve_config(apply_settings(read_yaml(path), settings, str(path)), str(path))
