"""Render configs (docs/method.md §6): schema, defaults, one-line errors, and the scene geometry.

Every key of docs/method.md §6 works as written; unknown keys are errors. `load_render_config`
raises UserError("FILE: key: problem"). Geometry checks that need more than one key (a
plane that faces away from the emitter, an `up` along the normal) are made here too, so
that a bad scene fails before anything runs. VDB files are checked when the media are
built (fpi_cl/media.py), also before anything runs.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal, Optional, Union

import numpy as np
from pydantic import Field, ValidationError, field_validator, model_validator

from fpi_cl.config.yaml_input import apply_settings
from fpi_cl.config.solve import (check_epsilon, check_physical_medium, MIN_EPSILON, MAX_COORDINATE, MAX_PATHS, MAX_SEGMENTS, MAX_WORK_GROUP, Medium, Strict, _format_error, _integer, _power_of_two, _unit, _vector, read_yaml,
                     validate_config)

Vec3 = tuple[float, float, float]
MAX_PIXELS = 1 << 24


def _vec(v):
    return _vector(v)


class Emitter(Strict):
    position: Vec3 = (0.0, 0.0, 0.0)
    direction: Vec3 = (0.0, 0.0, 1.0)

    _pos = field_validator("position", mode="before")(lambda cls, v: _vec(v))
    _dir = field_validator("direction", mode="before")(lambda cls, v: _unit(v))


class Receiver(Strict):
    center: Vec3 = (0.0, 0.0, 10.0)
    normal: Vec3 = (0.0, 0.0, 1.0)
    up: Vec3 = (0.0, 1.0, 0.0)
    width: float = Field(4.0, gt=0.0, le=MAX_COORDINATE, allow_inf_nan=False, strict=True)
    height: float = Field(4.0, gt=0.0, le=MAX_COORDINATE, allow_inf_nan=False, strict=True)
    pixels: tuple[int, int] = (33, 33)
    integrate: Literal["irradiance", "average"] = "irradiance"

    _c = field_validator("center", mode="before")(lambda cls, v: _vec(v))
    _n = field_validator("normal", mode="before")(lambda cls, v: _unit(v))

    @field_validator("up", mode="before")
    @classmethod
    def _up(cls, v):
        v = _vec(v)
        if math.sqrt(sum(c * c for c in v)) == 0.0:
            raise ValueError("must not be the zero vector")
        return v

    @field_validator("pixels", mode="before")
    @classmethod
    def _pixels(cls, v):
        if not isinstance(v, (list, tuple)) or len(v) != 2:
            raise ValueError("must be [columns, rows]")
        out = []
        for n in v:
            try:
                n = _integer(n)
            except ValueError:
                raise ValueError(f"must be [columns, rows], two integers >= 1 (got {list(v)})") from None
            if not isinstance(n, int) or n < 1:
                raise ValueError(f"must be [columns, rows], two integers >= 1 (got {list(v)})")
            out.append(n)
        if out[0] * out[1] > MAX_PIXELS:
            raise ValueError(f"{out[0]} x {out[1]} pixels is more than {MAX_PIXELS:,}")
        return tuple(out)


class Arclength(Strict):
    max_factor: float = Field(4.0, gt=1.0, allow_inf_nan=False, strict=True)
    # The density of u = (S - S_min) / (S_max - S_min): `uniform` (the dissertation's), or
    # `log`, a defensive mixture (10% uniform, 90% log-uniform on [1e-7, 1]) that puts
    # samples where G peaks, near S_min. Both are divided out: the estimate is the same.
    sampling: Literal["uniform", "log"] = "uniform"


class Transform(Strict):
    scale: float = Field(1.0, ge=1.0 / MAX_COORDINATE, le=MAX_COORDINATE, allow_inf_nan=False, strict=True)
    translate: Vec3 = (0.0, 0.0, 0.0)

    _t = field_validator("translate", mode="before")(lambda cls, v: _vec(v))


class SphereObject(Strict):
    type: Literal["sphere"]
    center: Vec3
    radius: float = Field(gt=0.0, le=MAX_COORDINATE, allow_inf_nan=False, strict=True)
    sigma_a: float = Field(0.0, ge=0.0, le=MAX_COORDINATE, allow_inf_nan=False, strict=True)
    sigma_b: float = Field(0.0, ge=0.0, le=MAX_COORDINATE, allow_inf_nan=False, strict=True)

    _c = field_validator("center", mode="before")(lambda cls, v: _vec(v))


class VdbObject(Strict):
    type: Literal["vdb"]
    file: str = Field(min_length=1)
    grid: str = "density"
    transform: Transform = Transform()
    sigma_a: float = Field(0.0, ge=0.0, le=MAX_COORDINATE, allow_inf_nan=False, strict=True)
    sigma_b: float = Field(0.0, ge=0.0, le=MAX_COORDINATE, allow_inf_nan=False, strict=True)


SceneObject = Annotated[Union[SphereObject, VdbObject], Field(discriminator="type")]


MAX_NAME_BYTES = 200


class Output(Strict):
    name: str = "render"

    @field_validator("name")
    @classmethod
    def _plain(cls, v):
        if not v or v in (".", "..") or "/" in v or "\\" in v or v.startswith("."):
            raise ValueError(f"must be a plain file name without directories (got {v[:40]!r})")
        if any(ord(c) < 32 for c in v):
            raise ValueError("must not hold control characters (NUL, newline, ...)")
        if len(v.encode("utf-8")) > MAX_NAME_BYTES:
            raise ValueError(f"must be at most {MAX_NAME_BYTES} bytes long (NAME_error.exr and a "
                             "temporary name must fit a file system's 255)")
        return v


class RenderConfig(Strict):
    segments: int = Field(66, ge=5, le=MAX_SEGMENTS)
    paths_per_pixel: int = Field(20000, ge=2, le=MAX_PATHS)   # one path has no standard error
    seed: int = Field(1, ge=0, lt=2 ** 64)
    precision: Literal["float", "double"] = "float"
    # How a pixel's paths are drawn (docs/method.md §6.8): `guided`, tangents walked from
    # the emitter towards the pixel and closed on it with S and ω as free variables; or
    # `generator`, ω and S first, then a path from the split generator (§6.3).
    sampler: Literal["guided", "generator"] = "guided"
    # The joint weight (docs/method.md §3), with the local σ_b of the media: `fpi-rt`, or
    # `fpi-sw`, exp(−α (1 − T·T')) with α = 1/(σ_b μ Δs) (ε is then unused); or
    # `physical`, the normalised kernel of σ_a = μa, σ_b = μs and HG's g (§3.5), ε > 0.
    weight: Literal["fpi-rt", "fpi-sw", "physical"] = "fpi-rt"
    # The path generator's split proposal, as for solves (docs/method.md §2); `generator` only.
    midpoint: Literal["bridge", "uniform", "dissertation"] = "bridge"
    emitter: Emitter = Emitter()
    receiver: Receiver = Receiver()
    arclength: Arclength = Arclength()
    medium: Medium = Medium()
    objects: list[SceneObject] = []
    # How objects meet the background: `replace` (an object's σ is the medium inside it,
    # densities below 1 blend with the background) or `add` (mixed scatterers sum).
    media_mixing: Literal["replace", "add"] = "replace"
    output: Output = Output()
    # Tuning that never changes the numbers.
    batch_paths: Optional[int] = Field(None, ge=1, le=MAX_PATHS)
    work_group_size: Optional[int] = Field(None, ge=1, le=MAX_WORK_GROUP)

    _ints = field_validator("segments", "paths_per_pixel", "seed", "batch_paths",
                            "work_group_size", mode="before")(
        lambda cls, v: None if v is None else _integer(v))

    _pow2 = field_validator("work_group_size")(lambda cls, v: _power_of_two(v))

    @model_validator(mode="after")
    def _geometry(self):
        if self.midpoint == "dissertation":
            raise ValueError("midpoint: 'dissertation' has no known density, so a render (an "
                             "integral over paths) cannot use it; use bridge or uniform")
        if self.weight == "fpi-sw" and self.medium.sigma_b <= 0.0:
            raise ValueError("medium.sigma_b: must be > 0 for weight: fpi-sw (α = 1/(σ_b μ Δs); "
                             "objects may still have σ_b = 0, where only straight joints count)")
        check_epsilon(self.medium, self.weight)
        check_physical_medium(self.medium, self.weight)
        if self.weight == "physical" and self.medium.epsilon < MIN_EPSILON:
            raise ValueError(f"medium.epsilon: must be >= {MIN_EPSILON:g} for a render with weight: "
                             f"physical (got {self.medium.epsilon!r}): ε = 0 keeps the unscattered "
                             "direction exactly, a delta that no render sampler can draw")
        r, e = self.receiver, self.emitter
        up, n = np.array(r.up), np.array(r.normal)
        if np.linalg.norm(up - np.dot(up, n) * n) < 1e-6 * np.linalg.norm(up):
            raise ValueError("receiver.up: must not be parallel to receiver.normal")
        ahead = float(np.dot(np.subtract(r.center, e.position), r.normal))
        if ahead < 0.0:
            raise ValueError(
                f"receiver.normal: the image plane faces away from the emitter (normal · "
                f"(center - emitter.position) = {ahead:.6g} < 0); light arrives along +normal, "
                f"so the normal must point away from the emitter's side")
        return self


def format_render_error(err: ValidationError) -> str:
    e = err.errors()[0]
    loc = [str(p) for p in e["loc"]]
    # Union members appear in the location by tag ("objects.0.sphere.radius"): drop it.
    if len(loc) >= 3 and loc[0] == "objects" and loc[2] in ("sphere", "vdb"):
        del loc[2]
    if e["type"] == "union_tag_invalid":
        tag = (e.get("ctx") or {}).get("tag")
        return f"{'.'.join(loc)}.type: must be 'sphere' or 'vdb' (got {tag!r})"
    if e["type"] == "union_tag_not_found":
        return f"{'.'.join(loc)}.type: required ('sphere' or 'vdb')"
    if loc == ["segments"] and e["type"] == "greater_than_equal":
        return (f"segments: must be >= 5 for a render (got {e.get('input')!r}): with M = 4 "
                "the arclength range is unbounded for arrival directions along ω_S")
    return _format_error(_Relocated(err, tuple(loc)))


class _Relocated:
    """A ValidationError look-alike with the first error's location replaced."""

    def __init__(self, err: ValidationError, loc: tuple):
        self._errors = [dict(err.errors()[0], loc=loc)]

    def errors(self):
        return self._errors


def parse_render_config(data, source: str = "config") -> RenderConfig:
    return validate_config(RenderConfig, data, source, format_render_error)


def load_render_config(path, settings=()) -> RenderConfig:
    """The config with its output name defaulting to the file's stem, and the `--set`
    KEY=VALUE settings applied."""
    return render_config_of_file(apply_settings(read_yaml(path), settings, str(path)), path)


def render_config_of_file(data, path) -> RenderConfig:
    """The document `data` read from the file at `path`: its output name defaults to the
    file's stem."""
    if isinstance(data, dict) and "output" not in data:
        data = {**data, "output": {"name": Path(path).stem}}
    return parse_render_config(data, str(path))


# --- geometry --------------------------------------------------------------------------

class ImagePlane:
    """Pixel centres of the receiver: columns run along right = up × normal (to the right
    as seen looking back from the plane towards the emitter), rows down from the +up edge."""

    def __init__(self, receiver: Receiver):
        n = np.array(receiver.normal, float)
        up = np.array(receiver.up, float)
        up = up - np.dot(up, n) * n
        self.up = up / np.linalg.norm(up)
        self.normal = n
        self.right = np.cross(self.up, n)
        self.columns, self.rows = receiver.pixels
        self.col_step = self.right * (receiver.width / self.columns)
        self.row_step = -self.up * (receiver.height / self.rows)
        self.corner = (np.array(receiver.center, float) - 0.5 * receiver.width * self.right
                       + 0.5 * receiver.height * self.up)

    @property
    def n_pixels(self) -> int:
        return self.columns * self.rows

    def centres(self) -> np.ndarray:
        """(rows, columns, 3) pixel centres."""
        r = (np.arange(self.rows) + 0.5)[:, None, None]
        c = (np.arange(self.columns) + 0.5)[None, :, None]
        return self.corner + c * self.col_step + r * self.row_step

    def centre(self, pixel: int) -> np.ndarray:
        row, col = divmod(pixel, self.columns)
        return self.corner + (col + 0.5) * self.col_step + (row + 0.5) * self.row_step


def arclength_roots(xs, ws, xr, wr, segments: int):
    """The roots (S_min, S_neg) of eq. 6.2, a S² + b S + c = 0 with
    a = |ω_S + ω_R|² - (M-2)², b = -2M (ω_S + ω_R)·(x_R - x_S), c = M² |x_R - x_S|²:
    S_min is the positive root, the smallest S with |q| = M - 2 (for M >= 5 a < 0, so
    the other root is negative). Broadcasts over leading axes of wr / xr."""
    xs, ws = np.asarray(xs, float), np.asarray(ws, float)
    xr, wr = np.asarray(xr, float), np.asarray(wr, float)
    m, n = float(segments), float(segments - 2)
    d = xr - xs
    w = ws + wr
    a = np.sum(w * w, axis=-1) - n * n
    b = -2.0 * m * np.sum(w * d, axis=-1)
    c = m * m * np.sum(d * d, axis=-1)
    root = np.sqrt(np.maximum(b * b - 4.0 * a * c, 0.0))
    q = -0.5 * (b + np.copysign(root, b))
    with np.errstate(divide="ignore", invalid="ignore"):
        r1, r2 = q / a, c / q
    return np.maximum(r1, r2), np.minimum(r1, r2)


def arclength_min(xs, ws, xr, wr, segments: int):
    return arclength_roots(xs, ws, xr, wr, segments)[0]


def arclength_bound(xs, points, segments: int) -> float:
    """An upper bound of S_min over all arrival directions at `points`: a path with
    |x_{M-1} - x_1| <= (M-2) Δs exists once (M - 4) Δs >= |x_R - x_S| (the end steps
    shorten the span by at most 2 Δs), so S_min <= M |x_R - x_S| / (M - 4)."""
    d = np.linalg.norm(np.asarray(points, float).reshape(-1, 3) - np.asarray(xs, float), axis=1)
    return float(segments * d.max() / (segments - 4))
