"""Render outputs (docs/method.md §6): linear EXR with a log10 scale, log-normalised PNG, relative
error EXR, JSON sidecar; all through OpenImageIO, all written atomically as a set.

Pixel values of FPI-RT renders run far past float range (1e+140 at M = 66), so NAME.exr
stores value · 10^-k in float32 (channel Y) with k = floor(log10 of the brightest pixel)
in the header attribute `fpi_cl:log10_scale` (value = Y · 10^k). An image can also span
more decades than float32 holds (dense media: over 100), so a second channel, `log10`,
holds log10(value) itself (-inf where the value is 0); Y underflows to 0 more than ~44
decades below the brightest pixel (the sidecar counts those pixels).
"""
from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from fpi_cl.errors import UserError
from fpi_cl.io.output import interrupts_deferred, jsonable

SCALE_ATTRIBUTE = "fpi_cl:log10_scale"
PROVENANCE_ATTRIBUTE = "fpi_cl:provenance"     # the whole provenance record, as JSON
FLOAT_TINY_LOG10 = -44.85        # below this float32 is 0 (with denormals, 1.4e-45)


def exr_scale(log10_values: np.ndarray) -> int:
    finite = log10_values[np.isfinite(log10_values)]
    return int(math.floor(float(finite.max()))) if finite.size else 0


def linear_pixels(log10_values: np.ndarray, scale: int) -> np.ndarray:
    """value · 10^-scale as float32 (0 where the value is 0 or underflows)."""
    with np.errstate(over="ignore", under="ignore"):
        out = np.where(np.isfinite(log10_values), np.power(10.0, log10_values - scale), 0.0)
    return out.astype(np.float32)


def normalised_log(log10_values: np.ndarray) -> np.ndarray:
    """log(value) mapped to [0, 1] over the pixels with value > 0 (the dissertation's
    display); pixels with value 0 are 0 (black); a flat image is 0.5."""
    finite = np.isfinite(log10_values)
    out = np.zeros(log10_values.shape)
    if finite.any():
        lo, hi = float(log10_values[finite].min()), float(log10_values[finite].max())
        if hi > lo:
            out[finite] = (log10_values[finite] - lo) / (hi - lo)
        else:
            out[finite] = 0.5
    return out


def _temp_beside(path: Path) -> str:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    return tmp


def _write_oiio(tmp: str, pixels: np.ndarray, fmt, channels: tuple, attributes: dict) -> None:
    import OpenImageIO as oiio
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]
    rows, cols, n = pixels.shape
    spec = oiio.ImageSpec(cols, rows, n, fmt)
    spec.channelnames = tuple(channels)
    for key, value in attributes.items():
        spec.attribute(key, value)
    out = oiio.ImageOutput.create(tmp)
    if out is None:
        raise UserError(f"{tmp}: OpenImageIO cannot write this format ({oiio.geterror()})")
    ok = out.open(tmp, spec) and out.write_image(np.ascontiguousarray(pixels)) and out.close()
    if not ok:
        raise UserError(f"{tmp}: OpenImageIO failed to write ({out.geterror() or oiio.geterror()})")


class OutputSet:
    """Files written to temporary names beside their targets, renamed into place together
    by commit(): an error or Ctrl-C before then leaves no new file and any old ones as
    they were."""

    def __init__(self, directory: Path):
        self.directory = Path(directory)
        self._pending: list[tuple[str, Path]] = []

    def _target(self, name: str) -> tuple[str, Path]:
        path = self.directory / name
        try:
            return _temp_beside(path), path
        except OSError as err:
            raise UserError(f"{path}: cannot write ({err.strerror or err.__class__.__name__})") from None

    def image(self, name: str, pixels: np.ndarray, kind: str, channels: tuple = ("Y",),
              attributes: dict | None = None) -> Path:
        import OpenImageIO as oiio
        tmp, path = self._target(name)
        self._pending.append((tmp, path))
        fmt = {"float": oiio.FLOAT, "uint8": oiio.UINT8}[kind]
        _write_oiio(tmp, pixels, fmt, channels, attributes or {})
        return path

    def text(self, name: str, text: str) -> Path:
        tmp, path = self._target(name)
        self._pending.append((tmp, path))
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        return path

    def commit(self) -> list[Path]:
        """Rename the set into place in the order it was written (a render's sidecar last,
        so a set is complete once NAME.json is there); a Ctrl-C meanwhile waits for the end."""
        for _, path in self._pending:      # a rename onto a folder fails: before any rename
            if path.is_dir():
                raise UserError(f"{path}: is a directory; the set would be incomplete")
        umask = os.umask(0)
        os.umask(umask)
        done = []
        with interrupts_deferred():      # a Ctrl-C in these few renames is not acted on
            for tmp, path in self._pending:
                os.chmod(tmp, 0o666 & ~umask)
                os.replace(tmp, path)
                done.append(path)
            self._pending = []
        return done

    def discard(self) -> None:
        for tmp, _ in self._pending:
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
        self._pending = []


# A render set: NAME + each suffix, renamed into place in this order (the sidecar last).
RENDER_SET_SUFFIXES = (".exr", ".png", "_error.exr", ".json")


def provenance_attributes(record: dict) -> dict:
    """EXR header attributes of a provenance record (fpi_cl/io/provenance.py), all strings:
    the main keys one by one and the whole record as JSON under PROVENANCE_ATTRIBUTE."""
    record = jsonable(record)
    dev = record.get("device") or {}
    device = str(dev.get("name") or "")
    if dev.get("platform"):
        device += f" ({dev['platform']}, {dev.get('type')})"
    return {"fpi_cl:version": str(record.get("fpi_cl_version")),
            "fpi_cl:seed": str(record.get("seed")),      # a string: seeds run to 2^64
            "fpi_cl:device": device,
            "fpi_cl:started_utc": str(record.get("started_utc")),
            "fpi_cl:wall_seconds": repr(record.get("wall_seconds")),
            "fpi_cl:config": json.dumps(record.get("config"), allow_nan=False),
            PROVENANCE_ATTRIBUTE: json.dumps(record, allow_nan=False)}


def write_render(directory, name: str, log10_values: np.ndarray, rel_stderr: np.ndarray,
                 sidecar: dict, provenance: dict | None = None) -> dict:
    """NAME.exr, NAME.png, NAME_error.exr and NAME.json in `directory`; returns the paths
    (also recorded in the sidecar under "files"). `provenance` goes into the sidecar under
    "provenance" and into both EXR headers (provenance_attributes)."""
    out = OutputSet(Path(directory))
    prov_attrs = provenance_attributes(provenance) if provenance is not None else {}
    try:
        scale = exr_scale(log10_values)
        linear = linear_pixels(log10_values, scale)
        finite = np.isfinite(log10_values)
        sidecar = dict(sidecar)
        sidecar["exr"] = {"log10_scale": scale, "attribute": SCALE_ATTRIBUTE,
                          "meaning": "value = Y * 10^log10_scale; channel log10 = log10(value)",
                          "underflow_pixels": int(np.sum(finite & (linear == 0.0)))}
        files = {}
        both = np.stack([linear, log10_values.astype(np.float32)], axis=-1)
        if provenance is not None:
            sidecar["provenance"] = provenance
        files["image"] = out.image(f"{name}.exr", both, "float", channels=("Y", "log10"),
                                   attributes={SCALE_ATTRIBUTE: scale,
                                               "fpi_cl:quantity": str(sidecar.get("quantity", "")),
                                               **prov_attrs})
        png = np.round(normalised_log(log10_values) * 255.0).astype(np.uint8)
        files["png"] = out.image(f"{name}.png", png, "uint8")
        # Relative standard error; NaN where the pixel's value is 0 (no error is defined).
        files["error"] = out.image(f"{name}_error.exr", rel_stderr.astype(np.float32), "float",
                                   attributes=prov_attrs)
        sidecar["files"] = {k: str(v) for k, v in files.items()}
        sidecar["files"]["sidecar"] = str(Path(directory) / f"{name}.json")
        files["sidecar"] = out.text(f"{name}.json",
                                    json.dumps(jsonable(sidecar), indent=2, allow_nan=False) + "\n")
        out.commit()
        return files
    except BaseException:
        out.discard()
        raise


def read_exr(path, channel: str = "Y") -> tuple[np.ndarray, dict]:
    """(one channel's pixels (rows, columns), header attributes) of an EXR we wrote."""
    import OpenImageIO as oiio
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise UserError(f"{path}: cannot read ({oiio.geterror()})")
    spec = inp.spec()
    names = list(spec.channelnames)
    if channel not in names:
        inp.close()
        raise UserError(f"{path}: no channel {channel!r} (it has {', '.join(names)})")
    pixels = inp.read_image(oiio.FLOAT)
    inp.close()
    attrs = {a.name: a.value for a in spec.extra_attribs}
    return np.asarray(pixels).reshape(spec.height, spec.width, -1)[:, :, names.index(channel)], attrs
