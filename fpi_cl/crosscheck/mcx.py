"""The MCX-CL truth: pmcxcl on the crosscheck case, its fluence converted to n(x_R, S).

Case: a homogeneous cube of `half_width` (mm) around a pencil source at the centre of
one voxel, pointing along +x, no boundary reflection. A photon that leaves the cube is
lost, so the cube is exactly infinite for n(x_R, S) whenever half_width ≥ (S + |x_R|)/2
(no path of length S that reaches x_R leaves it), and Σ n dV = e^{−μa S} holds per gate
when half_width ≥ S.

Conversion. MCX's default output (outputtype "flux", isnormalized 1) is the fluence rate
per unit source energy, 1/(mm² s), averaged over each time gate [t, t + dt]. A fluence
rate is the photon density times the photons' speed v = c/n, so the gate's fluence over
the gate's width in path length, (flux · dt) / (v · dt) = flux / v, is the density per
unit volume (1/mm³) of photons at path length S, averaged over the gate: the quantity the
analog walks estimate. Path lengths are mm everywhere; seconds (t = n S / c) appear only
in the configuration handed to pmcxcl.

Booking delay (measured, see docs/physical.md): MCX books the path length of each step to
the gate in which the step ends, so its gate at S holds the photons of about S − h/2 (h
the voxel side). delay_from_spread measures it from the gate's E|x|² against the RTE's
closed form; it goes to zero with h.

Errors: the run is split into `repeats` independent runs with seeds seed, seed + 1, …; the
standard error is their standard deviation over √repeats (the region sums of each run are
independent estimates).
"""
from __future__ import annotations

import contextlib
import math
import os
import tempfile
import time
from dataclasses import dataclass, field

import numpy as np

from fpi_cl.errors import UserError
from fpi_cl.crosscheck.analog import Medium, Region

C_MM_PER_S = 299792458e3          # speed of light in vacuum, mm/s


def load_pmcxcl():
    """pmcxcl, or one line saying why not. On PoCL, pmcxcl's extension needs libstdc++'s
    symbols global before it loads."""
    import ctypes
    try:
        ctypes.CDLL("libstdc++.so.6", mode=ctypes.RTLD_GLOBAL)
    except OSError:
        pass
    try:
        with _quiet():
            import pmcxcl
    except ImportError as err:
        raise UserError(f"crosscheck mcx: pmcxcl is not installed ({err}); install the "
                        "extra: pip install 'fpi-cl[mcx]'") from None
    return pmcxcl


@contextlib.contextmanager
def _quiet():
    """pmcxcl prints its banner and progress on the C stdout: send file descriptors 1 and 2
    to a temporary file for the call, and keep the text for an error message."""
    import sys
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    with tempfile.TemporaryFile(mode="w+b") as sink:
        os.dup2(sink.fileno(), 1)
        os.dup2(sink.fileno(), 2)
        log = {"text": ""}
        try:
            yield log
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
            sink.seek(0)
            log["text"] = sink.read().decode(errors="replace")
            _quiet.last = log["text"]


@dataclass
class McxResult:
    """n per region and gate (1/mm³), with standard errors; `totals` is Σ n dV per gate
    (mm⁻³ · mm³) and `expected_totals` the gate average of e^{−μa S}."""
    regions: list
    path_lengths: np.ndarray       # (G,) gate centres, mm
    gate_width: float              # mm of path length
    value: np.ndarray              # (R, G)
    stderr: np.ndarray             # (R, G)
    totals: np.ndarray             # (G,)
    expected_totals: np.ndarray    # (G,)
    photons: int
    seconds: float
    extra: dict = field(default_factory=dict)


def gate_average_attenuation(sigma_a: float, centre: float, width: float) -> float:
    """(1/w) ∫ e^{−μa S} dS over [centre − w/2, centre + w/2]."""
    if sigma_a * width < 1e-12:
        return math.exp(-sigma_a * centre)
    x = 0.5 * sigma_a * width
    return math.exp(-sigma_a * centre) * math.sinh(x) / x


def rte_mean_square_radius(medium: Medium, path_length):
    """E|x_S − x_0|² of the RTE: 2/a (S − (1 − e^{−aS})/a), a = μs(1 − g)."""
    a = medium.sigma_b * (1.0 - medium.g)
    s = np.asarray(path_length, float)
    return s * s if a == 0 else 2.0 / a * (s + np.expm1(-a * s) / a)


def delay_from_spread(medium: Medium, path_lengths, mean_square_radius) -> np.ndarray:
    """S − S' where the RTE's E|x|² at S' equals the measured one: how late in path length
    a code books its photons (MCX: about half a voxel, since it books each step to the
    gate its step ends in). The measurement on voxel centres should have h²/4 taken off
    (rounding to a centre adds h²/12 per axis)."""
    a = medium.sigma_b * (1.0 - medium.g)
    target = np.asarray(mean_square_radius, float)
    s_read = np.asarray(path_lengths, float).copy()
    for _ in range(50):                      # Newton: d E|x|²/dS = 2(1 − e^{−aS})/a
        slope = 2.0 * s_read if a == 0 else -2.0 * np.expm1(-a * s_read) / a
        s_read = s_read - (rte_mean_square_radius(medium, s_read) - target) / slope
    return np.asarray(path_lengths, float) - s_read


def run_mcx(medium: Medium, receivers, first_gate: float, last_gate: float, *,
            gate_width: float = 1.0, photons: int = 10 ** 6, repeats: int = 4, seed: int = 1,
            voxel: float = 1.0, half_width: float | None = None) -> McxResult:
    """n over each receiver region (analog.Region, whose voxel must equal `voxel`) at the
    gates centred on first_gate, first_gate + gate_width, …, last_gate (path lengths, mm)."""
    pmcxcl = load_pmcxcl()
    regions = [r if isinstance(r, Region) else Region(tuple(r), 0.0, voxel) for r in receivers]
    for r in regions:
        if abs(r.voxel - voxel) > 1e-12:
            raise UserError(f"receivers: a region's voxel {r.voxel} mm is not MCX's {voxel} mm")
    if not gate_width > 0 or last_gate < first_gate:
        raise UserError("gates: need gate_width > 0 and last_gate >= first_gate")
    n_gates = int(round((last_gate - first_gate) / gate_width)) + 1
    centres = first_gate + gate_width * np.arange(n_gates)
    s_max = centres[-1] + 0.5 * gate_width
    if half_width is None:
        half_width = s_max + voxel
    reach = max(0.5 * (s_max + np.linalg.norm(r.position)) for r in regions)
    if half_width < reach:
        raise UserError(f"half_width: {half_width} mm is smaller than (S + |x_R|)/2 = "
                        f"{reach:.2f} mm, so the cube is not infinite for these receivers")
    q = int(math.ceil(half_width / voxel))
    size = 2 * q + 1                                 # the source voxel is the middle one
    if repeats < 2:
        raise UserError("repeats: need at least 2 runs for an error estimate")
    speed = C_MM_PER_S / medium.refractive_index     # mm/s in the medium
    per_run = int(math.ceil(photons / repeats))
    volume = np.ones((size, size, size), dtype=np.uint8)
    offsets = [r.offsets() + q for r in regions]
    for off in offsets:
        if off.min() < 0 or off.max() >= size:
            raise UserError("receivers: a region reaches outside the MCX cube")
    sums = np.zeros((repeats, len(regions), n_gates))
    totals = np.zeros((repeats, n_gates))
    second = np.zeros((repeats, n_gates))           # Σ |x|² n dV: the gate's spread
    x_centres = (np.arange(size) - q) * voxel
    r2_axis = x_centres ** 2
    start = time.perf_counter()
    for k in range(repeats):
        cfg = {
            "nphoton": per_run,
            "vol": volume,
            "prop": np.array([[0.0, 0.0, 1.0, 1.0],
                              [medium.sigma_a, medium.sigma_b, medium.g,
                               medium.refractive_index]]),
            "tstart": (first_gate - 0.5 * gate_width) / speed,
            "tend": s_max / speed,
            "tstep": gate_width / speed,
            "srcpos": [q + 0.5, q + 0.5, q + 0.5],     # grid units, voxel i spans [i, i+1)
            "srcdir": [1.0, 0.0, 0.0],
            "issrcfrom0": 1,
            "unitinmm": voxel,
            "isreflect": 0,
            "isspecular": 0,
            "isnormalized": 1,
            "outputtype": "flux",
            "seed": int(seed) + k,
            "autopilot": 1,
        }
        try:
            with _quiet() as log:
                out = pmcxcl.run(cfg)
        except Exception as err:           # pmcxcl raises plain exceptions for device faults
            raise UserError(f"crosscheck mcx: pmcxcl failed ({err}); no usable OpenCL "
                            "device for MCX-CL?") from None
        if not isinstance(out, dict) or "flux" not in out:
            tail = " ".join(getattr(_quiet, "last", "").split()[-30:])
            raise UserError(f"crosscheck mcx: pmcxcl returned no fluence (no usable OpenCL "
                            f"device for MCX-CL?): {tail}")
        n = np.asarray(out["flux"], dtype=np.float64).reshape(size, size, size, -1)[..., :n_gates]
        n = n / speed                                 # 1/(mm² s) → 1/mm³ per unit path length
        totals[k] = n.sum(axis=(0, 1, 2)) * voxel ** 3
        second[k] = (np.einsum("i,ig->g", r2_axis, n.sum(axis=(1, 2)))
                     + np.einsum("j,jg->g", r2_axis, n.sum(axis=(0, 2)))
                     + np.einsum("k,kg->g", r2_axis, n.sum(axis=(0, 1)))) * voxel ** 3
        for r, off in enumerate(offsets):
            sums[k, r] = n[off[:, 0], off[:, 1], off[:, 2]].mean(axis=0)
    value = sums.mean(axis=0)
    err = sums.std(axis=0, ddof=1) / math.sqrt(repeats)
    expected = np.array([gate_average_attenuation(medium.sigma_a, s, gate_width)
                         for s in centres])
    return McxResult(regions, centres, gate_width, value, err, totals.mean(axis=0), expected,
                     per_run * repeats, time.perf_counter() - start,
                     {"voxel": voxel, "half_width": q * voxel, "repeats": repeats,
                      "totals_per_run": totals,
                      "mean_square_radius": second.sum(axis=0) / totals.sum(axis=0),
                      "delay": delay_from_spread(medium, centres,
                                                 second.sum(axis=0) / totals.sum(axis=0)
                                                 - 0.25 * voxel ** 2)})
