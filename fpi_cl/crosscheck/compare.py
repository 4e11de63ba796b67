"""`fpi-cl crosscheck mcx CONFIG` (docs/physical.md): one physical case in fpi-cl and MCX-CL.

The config is a `weight: physical` solve with `receiver.direction: integrate` in a
homogeneous medium (MCX's cube is made large enough to be infinite for it). Its
arclengths are the centres of equal time gates. fpi-cl's forward solver gives n(x_R, S)
at M = 66, 130, 258 (or the segments asked for) and their Richardson extrapolation from
the two largest M in 1/M^p: p = 1 where the placement of scatterings at the joints is a
first-order error in Δs, p = 2 with `placement: trapezoid` and with isotropic scattering
(discretisation_order, docs/physical.md §1, §7), averaged over MCX-CL's voxel
(receiver.voxel) where that voxel is a cube of the config's axes. MCX-CL gives n over the
voxel that holds x_R, read one booking delay later (its gate at S holds the photons of
S − δ: δ is the run's own estimate from its gates' spread where every gate's agrees, else
0.455 voxel; booking_delay, docs/physical.md §2), with the spread of independent runs as
its error.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from fpi_cl.config.solve import SolveConfig
from fpi_cl.errors import UserError

DEFAULT_SEGMENTS = (66, 130, 258)
# MCX-CL's gate at S holds the photons of about S − δ, δ = 0.455 h for voxels of side h:
# measured from the gates' spread against the RTE's closed form at h = 1, 0.5 and 0.25 mm
# (0.455–0.460, 0.227, 0.111–0.115 mm; docs/physical.md). The per-run estimate from the
# spread is noisy for short or few gates; where it is not (booking_delay), it is used.
BOOKING_DELAY_PER_VOXEL = 0.455
# The law is the tissue case's (μs 1, g 0.9, free paths ≥ the voxel). Where scattering is
# dense the run's own estimate differs (0.74–0.77 voxel at μs 5/mm, g 0, 1 mm voxels, all
# gates alike; docs/physical.md §7): `--delay auto` takes that estimate (its median) when
# every gate's lies in [0, voxel] within this spread of the others, else the law.
DELAY_AGREEMENT_PER_VOXEL = 0.1


def booking_delay(measured, voxel: float, rule: str = "auto") -> tuple[float, str]:
    """(the delay to read MCX-CL's gates by, in mm; which rule gave it): `law` (0.455 voxel),
    `measured` (the median of the run's per-gate estimates from its spread), or `auto`."""
    law = BOOKING_DELAY_PER_VOXEL * voxel
    est = np.asarray(measured, dtype=np.float64)
    est = est[np.isfinite(est)]
    if rule == "law" or est.size == 0:
        if rule == "measured":
            raise UserError("--delay measured: MCX-CL's run gave no delay estimate from its gates")
        return law, "law"
    agree = (est.min() >= 0.0 and est.max() <= voxel
             and est.max() - est.min() <= DELAY_AGREEMENT_PER_VOXEL * voxel)
    if rule == "measured" or agree:
        return float(np.median(est)), "measured"
    return law, "law"


def rotation_to_x(direction) -> np.ndarray:
    """A rotation matrix taking the unit `direction` to +x (MCX's source direction)."""
    d = np.asarray(direction, dtype=np.float64)
    x = np.array([1.0, 0.0, 0.0])
    v, c = np.cross(d, x), float(np.dot(d, x))
    if c < -1.0 + 1e-12:                       # d = −x: a half turn about z
        return np.diag([-1.0, -1.0, 1.0])
    vx = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def gates(config: SolveConfig) -> tuple[np.ndarray, float]:
    """The gate centres (the config's arclengths) and their common width."""
    lengths = (config.sweep.arclength if config.sweep and config.sweep.arclength
               else [config.arclength])
    centres = np.asarray(sorted(lengths), dtype=np.float64)
    if centres.size == 1:
        return centres, 1.0
    steps = np.diff(centres)
    if np.any(np.abs(steps - steps[0]) > 1e-9 * centres[-1]):
        raise UserError("sweep.arclength: crosscheck mcx needs evenly spaced arclengths "
                        "(they are the centres of MCX's time gates)")
    return centres, float(steps[0])


def reads_voxel(config: SolveConfig, fpi_receiver: str = "auto") -> bool:
    """Whether fpi-cl's n is averaged over MCX-CL's voxel (receiver.voxel): that voxel is
    a cube of the config's axes only when the rotation to MCX's frame permutes them."""
    rot = rotation_to_x(config.source.direction)
    aligned = bool(np.allclose(rot, np.round(rot)))
    if fpi_receiver == "voxel" and not aligned:
        raise UserError("--fpi-receiver voxel: source.direction is not along an axis, so "
                        "MCX-CL's voxel is not a cube of the config's axes; use point")
    return fpi_receiver == "voxel" or (fpi_receiver == "auto" and aligned)


def check_case(config: SolveConfig) -> None:
    if config.weight != "physical":
        raise UserError("weight: crosscheck mcx needs weight: physical (MCX solves the RTE "
                        "with μa, μs, g)")
    if not config.receiver.integrate:
        raise UserError("receiver.direction: crosscheck mcx needs integrate (MCX's fluence "
                        "is integrated over direction)")
    if config.length_unit != "mm":
        raise UserError("length_unit: crosscheck mcx works in mm (MCX's unit)")
    if config.sweep is not None and config.sweep.receiver_angle_deg is not None:
        raise UserError("sweep.receiver_angle_deg: not used by crosscheck mcx")


@dataclass
class Row:
    arclength: float
    time_ns: float
    mcx: float
    mcx_stderr: float
    mcx_delay: float
    fpi: dict          # M -> (value, stderr)
    extrapolated: tuple
    ess: dict = None   # M -> effective sample size of fpi-cl's estimate

    def relative(self, value, stderr):
        """(fpi − mcx)/mcx and its standard error."""
        if not (self.mcx > 0 and value > 0):
            return math.nan, math.nan
        rel = value / self.mcx - 1.0
        err = (value / self.mcx) * math.hypot(stderr / value, self.mcx_stderr / self.mcx)
        return rel, err


def discretisation_order(config: SolveConfig) -> int:
    """The order in 1/M of the discrete walk's error (docs/physical.md §1, §7): 2 with
    `placement: trapezoid`, and with isotropic scattering (g = 0, ε = 0), where lumping a
    segment's scatterings at a joint changes the diffusion coefficient by 1 + (μs Δs)²/12
    and has no first-order term; 1 otherwise."""
    m = config.medium
    if config.placement == "trapezoid" or (m.g == 0.0 and m.epsilon == 0.0):
        return 2
    return 1


def richardson(values: dict, order: int = 1) -> tuple:
    """n extrapolated to Δs → 0 from the two largest M, assuming an error ∝ 1/M^order."""
    from fpi_cl.crosscheck.analog import richardson as through_points
    ms = sorted(m for m, (v, _) in values.items() if v > 0)
    if len(ms) < 2:
        return math.nan, math.nan
    pair = ms[-2:]
    return through_points([values[m][0] for m in pair], [values[m][1] for m in pair], pair, order)


def interpolate_log(centres, values, at):
    """log-linear interpolation of positive values at path lengths `at` (clamped)."""
    logs = np.log(np.maximum(values, 1e-300))
    return np.exp(np.interp(at, centres, logs))


def run_mcx_isolated(*args, **kwargs):
    """run_mcx in a fresh interpreter (fpi_cl/crosscheck/isolated.py): MCX-CL aborts when
    PoCL was already initialised in this process (by fpi-cl's own device), in either order."""
    import pickle
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, "-m", "fpi_cl.crosscheck.isolated"],
                          input=pickle.dumps((args, kwargs)), capture_output=True)
    try:
        status, value = pickle.loads(proc.stdout)
    except Exception:
        tail = " ".join(proc.stderr.decode(errors="replace").split()[-20:])
        raise UserError(f"crosscheck mcx: MCX-CL stopped (exit status {proc.returncode}) "
                        f"without a result: {tail}") from None
    if status == "error":
        raise UserError(value)
    return value


def run_crosscheck(config: SolveConfig, device=None, segments=DEFAULT_SEGMENTS,
                   paths: Optional[int] = None, photons: int = 10 ** 6, repeats: int = 4,
                   voxel: float = 1.0, seed: Optional[int] = None, progress=None,
                   order: Optional[int] = None, fpi_receiver: str = "auto",
                   delay_rule: str = "auto") -> dict:
    """Both codes on the config's case; returns rows and what was run. `order` is the
    extrapolation's order in 1/M (None: discretisation_order of the config). fpi_receiver:
    `voxel` averages fpi-cl's n over MCX-CL's voxel (receiver.voxel), `point` takes it at
    the voxel's centre, `auto` is voxel where that voxel is a cube of the config's axes (a
    source along an axis)."""
    from fpi_cl.crosscheck.analog import Medium as McxMedium, Region
    from fpi_cl.crosscheck.mcx import load_pmcxcl
    from fpi_cl.config.solve import LENGTH_UNITS
    from fpi_cl.solvers.registry import solve
    check_case(config)
    order = discretisation_order(config) if order is None else int(order)
    import importlib.util
    if importlib.util.find_spec("pmcxcl") is None:
        load_pmcxcl()                     # its one-line error, before any work
    centres, width = gates(config)
    m = config.medium
    rot = rotation_to_x(config.source.direction)
    as_voxel = reads_voxel(config, fpi_receiver)
    receiver = rot @ (np.asarray(config.receiver.position) - np.asarray(config.source.position))
    # MCX reads the voxel holding x_R; the source sits at a voxel centre
    receiver_voxel = np.round(receiver / voxel) * voxel
    medium = McxMedium(m.sigma_a, m.sigma_b, m.g, m.epsilon, m.refractive_index or 1.0)
    region = Region(tuple(receiver_voxel), 0.0, voxel)
    # the gates asked for and one after, for the delayed reading
    mcx = run_mcx_isolated(medium, [region], centres[0], centres[-1] + width, gate_width=width,
                  photons=photons, repeats=repeats, seed=config.seed if seed is None else seed,
                  voxel=voxel)
    measured_delay = np.asarray(mcx.extra["delay"], dtype=np.float64)
    delay, delay_used = booking_delay(measured_delay, voxel, delay_rule)
    at = centres + delay
    mcx_value = interpolate_log(mcx.path_lengths, mcx.value[0], at)
    mcx_err = mcx_value * np.interp(at, mcx.path_lengths,
                                    mcx.stderr[0] / np.maximum(mcx.value[0], 1e-300))
    # a reading next to a gate no photon reached is no measurement (its log interpolation
    # would give a number near 1e-300): 0, and no comparison is made there
    empty = np.interp(at, mcx.path_lengths, (mcx.value[0] <= 0.0).astype(np.float64)) > 0.0
    mcx_value = np.where(empty, 0.0, mcx_value)
    mcx_err = np.where(empty, math.nan, mcx_err)
    fpi, ess = {}, {}
    base = config.model_dump(mode="json", exclude_none=True)
    base["receiver"]["position"] = [float(c) for c in
                                    np.asarray(config.source.position) + rot.T @ receiver_voxel]
    if as_voxel:
        base["receiver"]["voxel"] = float(voxel)
    for count in segments:
        cfg = {**base, "segments": int(count)}
        if paths is not None:
            cfg["paths"] = int(paths)
        if seed is not None:
            cfg["seed"] = int(seed)
        results = solve(cfg, device, progress=progress)
        fpi[int(count)] = {r.arclength: (10 ** r.log10 if r.log10 is not None else 0.0,
                                         (10 ** r.log10) * (r.rel_stderr or math.nan)
                                         if r.log10 is not None else math.nan)
                           for r in results}
        ess[int(count)] = {r.arclength: r.ess for r in results}
    rows = []
    for i, s in enumerate(centres):
        values = {mm: fpi[mm][float(s)] for mm in fpi}
        # t = n S / c with the n both codes ran (1 where the config gives none)
        t_ns = medium.refractive_index * float(s) / LENGTH_UNITS[config.length_unit]
        rows.append(Row(float(s), t_ns, float(mcx_value[i]),
                        float(mcx_err[i]), delay,
                        values, richardson(values, order), {mm: ess[mm][float(s)] for mm in ess}))
    warnings = []
    ratio = mcx.totals / mcx.expected_totals
    if np.any(np.abs(ratio - 1.0) > 0.01):
        warnings.append(f"MCX-CL's gates hold {ratio.min():.4f}–{ratio.max():.4f} of the photons "
                        "e^(−μa S) says (more than 1 % off): its gates are not the path lengths "
                        "they are labelled with; do not trust this comparison")
    spread = measured_delay[np.isfinite(measured_delay)]
    if spread.size and (spread.min() < 0.0 or spread.max() > voxel):
        warnings.append(f"MCX-CL's delay measured from its gates' spread ({spread.min():.3g}–"
                        f"{spread.max():.3g} mm) is outside [0, voxel]")
    return {"rows": rows, "warnings": warnings, "receiver_mcx_frame": receiver_voxel.tolist(), "voxel": voxel,
            "photons": mcx.photons, "mcx_seconds": mcx.seconds, "gate_width": width,
            "mcx_totals_ratio": (mcx.totals / mcx.expected_totals).tolist(),
            "mcx_delay_from_spread": measured_delay.tolist(),
            "mcx_gates": mcx.path_lengths.tolist(), "mcx_raw": mcx.value[0].tolist(),
            "segments": [int(c) for c in segments], "order": order,
            "fpi_receiver": "voxel" if as_voxel else "point", "delay_rule": delay_used}


def _pct(rel, err) -> str:
    if not math.isfinite(rel):
        return "—"
    return f"{100 * rel:+.1f} ± {100 * err:.1f} %"


def format_markdown(out: dict) -> str:
    ms = out["segments"]
    limit = "M → ∞ (1/M)" if out.get("order", 1) == 1 else f"M → ∞ (1/M^{out['order']})"
    head = ["S (mm)", "t (ns)", "MCX-CL n (1/mm³)"] + [f"M = {m}" for m in ms] + [limit]
    head += [f"M = {m} vs MCX" for m in ms] + [f"{limit} vs MCX"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in out["rows"]:
        cells = [f"{r.arclength:g}", f"{r.time_ns:.4g}", f"{r.mcx:.4g} ± {r.mcx_stderr:.2g}"]
        cells += [f"{r.fpi[m][0]:.4g} ± {r.fpi[m][1]:.2g}" for m in ms]
        cells.append(f"{r.extrapolated[0]:.4g} ± {r.extrapolated[1]:.2g}")
        cells += [_pct(*r.relative(*r.fpi[m])) for m in ms]
        cells.append(_pct(*r.relative(*r.extrapolated)))
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    how = "the run's own estimate" if out.get("delay_rule") == "measured" else "0.455 voxel"
    lines.append(f"MCX-CL: {out['photons']:,} photons, {out['voxel']:g} mm voxels (the voxel "
                 f"at {out['receiver_mcx_frame']} in its frame), read {np.mean([r.mcx_delay for r in out['rows']]):.3f} mm "
                 f"later (its booking delay: {how}); "
                 f"Σ n dV / e^(−μa S) per gate: "
                 f"{min(out['mcx_totals_ratio']):.4f}–{max(out['mcx_totals_ratio']):.4f}.")
    if out.get("fpi_receiver") == "voxel":
        lines.append("fpi-cl: n averaged over the same voxel (receiver.voxel).")
    elif "fpi_receiver" in out:
        lines.append("fpi-cl: n at the voxel's centre (a point; MCX-CL's voxel average of a "
                     "curved n differs from it).")
    low = min((r.ess[m], r.arclength, m) for r in out["rows"] for m in ms)
    lines.append(f"fpi-cl's forward solver: lowest effective sample size {low[0]:.3g} (S = {low[1]:g}, "
                 f"M = {low[2]}); below ~100 its error bar is not reliable (heavy-tailed weights "
                 "read low while looking precise).")
    lines += [f"warning: {w}" for w in out.get("warnings", [])]
    return "\n".join(lines) + "\n"


def to_json(out: dict) -> dict:
    rows = []
    for r in out["rows"]:
        d = {"arclength": r.arclength, "time_ns": r.time_ns, "mcx": r.mcx,
             "mcx_stderr": r.mcx_stderr, "mcx_delay": r.mcx_delay,
             "fpi": {str(m): {"value": v, "stderr": e} for m, (v, e) in r.fpi.items()},
             "extrapolated": {"value": r.extrapolated[0], "stderr": r.extrapolated[1]},
             "ess": {str(m): e for m, e in (r.ess or {}).items()}}
        d["relative"] = {str(m): dict(zip(("value", "stderr"), r.relative(*r.fpi[m]))) for m in r.fpi}
        d["relative"]["extrapolated"] = dict(zip(("value", "stderr"), r.relative(*r.extrapolated)))
        rows.append(d)
    return {**{k: v for k, v in out.items() if k != "rows"}, "rows": rows}


def plot(out: dict, path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = out["rows"]
    s = np.array([r.arclength for r in rows])
    fig, (ax, rel) = plt.subplots(2, 1, figsize=(6.4, 6.4), sharex=True,
                                  gridspec_kw={"height_ratios": [2, 1]})
    ax.errorbar(s, [r.mcx for r in rows], [r.mcx_stderr for r in rows], fmt="ko", label="MCX-CL")
    for i, m in enumerate(out["segments"]):
        v = np.array([r.fpi[m][0] for r in rows])
        e = np.array([r.fpi[m][1] for r in rows])
        ax.errorbar(s + 0.08 * (i + 1), v, e, fmt="s", ms=3, label=f"fpi-cl M = {m}")
        rr = [r.relative(*r.fpi[m]) for r in rows]
        rel.errorbar(s + 0.08 * (i + 1), [100 * a for a, _ in rr], [100 * b for _, b in rr], fmt="s", ms=3)
    ext = [r.relative(*r.extrapolated) for r in rows]
    rel.errorbar(s - 0.08, [100 * a for a, _ in ext], [100 * b for _, b in ext], fmt="r^", ms=4,
                 label="M → ∞")
    rel.axhline(0.0, color="k", lw=0.8)
    # scale the lower panel to the cells that measure something (relative SE ≤ 25 %); the
    # others (few MCX photons) would flatten it, and run off it instead
    spans = [abs(a) + b for rr in [ext] + [[r.relative(*r.fpi[m]) for r in rows] for m in out["segments"]]
             for a, b in rr if math.isfinite(a) and math.isfinite(b) and b <= 0.25]
    if spans:
        top = 100.0 * max(0.1, 1.2 * max(spans))
        rel.set_ylim(-top, top)
    ax.set_yscale("log")
    ax.set_ylabel("n(x_R, S)  [1/mm³ per mm of path]")
    rel.set_ylabel("fpi-cl / MCX − 1  [%]")
    rel.set_xlabel("path length S [mm]")
    ax.legend(fontsize=8)
    rel.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
