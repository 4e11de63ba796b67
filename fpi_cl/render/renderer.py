"""Renders (docs/method.md §6): batching over (pixel, sample), per-pixel log-space records, images.

Each pixel owns a power-of-two block of P = 2^items_log2 work-items; work-item c of pixel
p evaluates samples [16c, 16c + 16) of that pixel (kernels/render.cl). Launches cover
aligned power-of-two ranges of the flattened (pixel, item) space, so the device's
work-group trees and the host's merges build one canonical pairwise tree per pixel:
every pixel's record, hence its value, standard error and ESS, depends on the config and
seed only (not on batch or work-group sizes).

Random numbers: Philox4x32-10, key = seed, counter = (sample index, 0, draw block,
stream = pixel index), pixels numbered row-major from the top-left.
"""
from __future__ import annotations

import math
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from fpi_cl.config.scene import ImagePlane, RenderConfig, arclength_bound, load_render_config, parse_render_config
from fpi_cl.config.yaml_input import apply_settings
from fpi_cl.device.host import KernelHost, first_launch_items, reduce_rows
from fpi_cl.errors import Interrupted, UserError
from fpi_cl.model import records as logsum
from fpi_cl.model.media import Media
from fpi_cl.model.media_weights import LAMBDA_CEILING
from fpi_cl.model.records import CHUNK, pow2_at_least
from fpi_cl.model.physical import log_joint_physical
from fpi_cl.model.physical_media import LAMBDA_CEILING as PHYSICAL_LAMBDA_CEILING, build_physical_media_fit
from fpi_cl.model.weights import fit_joint_weights, log_joint_series, phase_norm
from fpi_cl.render import guided
from fpi_cl.solvers.generation import WEIGHT_CODES, generator_defines, seed_args

WEIGHT_ERROR_LIMIT = 1e-5   # docs/method.md §3: relative error of W_S
PASSES = 16                 # a render's passes: what Ctrl-C or --time-limit can keep
ESS_QUANTILES = (0.0, 0.01, 0.1, 0.5, 0.9, 1.0)
PHILOX_COUNTER = ("key = seed; counter = (sample index, 0, draw block, stream = pixel index); "
                  "pixels row-major from the top-left; ")
PHILOX_DRAWS = {"generator": "a path draws u_theta, u_phi, u_S, then the generator's uniforms",
                "guided": "a path draws 3 uniforms per walk step (component, angle, azimuth), "
                          "then 4 for the closure (s: component, value; psi: component, value)"}


# Per-pixel estimates: the records module's vectorised estimates.
PixelEstimates = logsum.Estimates


@dataclass
class RenderResult:
    config: RenderConfig
    records: np.ndarray         # (pixels, 6), row-major from the top-left
    estimates: PixelEstimates
    device: str
    seconds: dict
    weights: dict
    extra: dict = field(default_factory=dict)

    @property
    def log10(self) -> np.ndarray:
        return self.estimates.log10

    @property
    def rel_stderr(self) -> np.ndarray:
        return self.estimates.rel_stderr

    @property
    def ess(self) -> np.ndarray:
        return self.estimates.ess

    @property
    def paths(self) -> int:
        return int(self.records[:, 3].sum())

    def error_summary(self) -> dict:
        est = self.estimates
        lit = np.isfinite(est.log10)
        rel = est.rel_stderr[lit & np.isfinite(est.rel_stderr)]
        ess = est.ess.ravel()
        below = int(np.sum(ess < logsum.ESS_TRUSTED))
        q = lambda a, p: float(np.quantile(a, p)) if a.size else None   # noqa: E731
        out = {
            "rel_stderr_median": q(rel, 0.5),
            "rel_stderr_mean": float(rel.mean()) if rel.size else None,
            "rel_stderr_quantiles": {f"p{int(100 * p):02d}": q(rel, p) for p in (0.1, 0.5, 0.9, 1.0)},
            "ess_quantiles": {("min" if p == 0 else "max" if p == 1 else f"p{int(round(100 * p)):02d}"):
                              q(ess, p) for p in ESS_QUANTILES},
            "pixels": int(ess.size),
            "pixels_ess_below_100": below,
            "zero_pixels": int(np.sum(~lit)),
            "valid_fraction_mean": float(est.valid_fraction.mean()),
        }
        return out

    def warnings(self) -> list[str]:
        w = []
        s = self.error_summary()
        if s["pixels_ess_below_100"]:
            w.append(f"{s['pixels_ess_below_100']} of {s['pixels']} pixels have an effective sample "
                     f"size < {logsum.ESS_TRUSTED:.0f}: their standard errors are not reliable")
        if s["zero_pixels"]:
            w.append(f"{s['zero_pixels']} pixels have no valid sample (value 0)")
        if self.estimates.bad:
            w.append(f"{self.estimates.bad} samples had NaN or +Inf weights and were dropped")
        passes = self.extra.get("passes")
        if self.extra.get("interrupted") and passes:
            w.append(f"interrupted ({self.extra['interrupted']}) after {passes['done']} of "
                     f"{passes['planned']} passes: {passes['paths_per_pixel_done']} of "
                     f"{self.config.paths_per_pixel} paths per pixel")
        if self.weights.get("max_error", 0.0) > WEIGHT_ERROR_LIMIT:
            w.append(f"joint weight error {self.weights['max_error']:.2g} > {WEIGHT_ERROR_LIMIT:g}")
        return w

    def sidecar(self, config_file: Optional[str] = None) -> dict:
        lit = np.isfinite(self.log10)
        hi = float(self.log10[lit].max()) if lit.any() else None
        lo = float(self.log10[lit].min()) if lit.any() else None
        quantity = ("irradiance: E = ∫ L cos θ dω over the hemisphere ω·n > 0"
                    if self.config.receiver.integrate == "irradiance"
                    else "average: (1/2π) ∫ L dω over the hemisphere ω·n > 0")
        out = {
            "config_file": config_file,
            "config": self.config.model_dump(mode="json"),
            "seed": self.config.seed,
            "device": self.device,
            "host": platform.node(),
            "quantity": quantity + "; L = ∫_{S_min}^{S_max} G_M dS (eq. 6.1)"
                        + ("; weight: physical: L is the time-integrated radiance of a unit pencil "
                           "impulse, per launched photon (docs/physical.md §6)"
                           if self.config.weight == "physical" else ""),
            "pixels": list(self.config.receiver.pixels),
            "paths": self.paths,
            "paths_per_pixel": self.config.paths_per_pixel,
            "sampler": self.config.sampler,
            "philox": PHILOX_COUNTER + PHILOX_DRAWS[self.config.sampler],
            "orientation": "row 0 at the +up edge; columns along up x normal",
            "seconds": self.seconds,
            "paths_per_second": (self.paths / self.seconds["render"]) if self.seconds.get("render") else None,
            "value": {"log10_max": hi, "log10_min": lo,
                      "max": logsum.format_value(hi) if hi is not None else "0",
                      "min": logsum.format_value(lo) if lo is not None else "0"},
            "error": self.error_summary(),
            "weights": self.weights,
            **self.extra,
        }
        w = self.warnings()
        if w:
            out["warning"] = "; ".join(w)
        return out


class Renderer:
    """Builds the render kernel for one scene on one device and runs it."""

    def __init__(self, config: RenderConfig, device, base_dir: Path = Path("."),
                 media: Optional[Media] = None, unit_weight: bool = False):
        t0 = time.perf_counter()
        self.config = config
        self.device = device
        self.host = KernelHost(device, config.precision)
        self.cl = self.host.cl
        self.lanes, self.real = self.host.lanes, self.host.real
        self.plane = ImagePlane(config.receiver)
        self.media = media if media is not None else Media(config, base_dir)
        self.unit_weight = unit_weight
        self._setup_weights()
        self.setup_seconds = time.perf_counter() - t0
        t1 = time.perf_counter()
        self.kernel("render")
        self.build_seconds = time.perf_counter() - t1
        self._buffers = self._upload()
        self.weights["max_error"] = self._check_weights()

    # --- set-up -----------------------------------------------------------------------

    def _setup_weights(self):
        m = self.config.medium
        plan = weight_plan(self.config, self.media, self.plane)
        fit = plan.fit
        self.phase_norm = plan.phase_norm
        self.series_terms = fit.series_terms
        self.weight_table, self.weight_shape = fit.values, fit.shape
        self.table = fit.table
        self.lambda_max = plan.lambda_max
        self.weights = {**fit.summary(), "ds_max": plan.ds_max, "mu": m.mu, "epsilon": m.epsilon}
        self.physical = self.config.weight == "physical"
        self.guide = guided.scene_constants(self.config, plan.lambda_max)
        self.weights["model"] = self.config.weight

    def defines(self) -> dict:
        c = self.config
        d = generator_defines(c.segments, c.precision, c.midpoint, self.lanes)
        d.update(FPI_SEGMENTS=c.segments, FPI_WEIGHT=WEIGHT_CODES[c.weight],
                 FPI_COSINE=int(c.receiver.integrate == "irradiance"),
                 FPI_UNIT_WEIGHT=int(self.unit_weight),
                 FPI_ARCLENGTH_LOG=int(c.arclength.sampling == "log"),
                 FPI_GUIDED=int(c.sampler == "guided"),
                 FPI_MEDIA_SERIES_TERMS=self.series_terms)
        if self.physical:   # FPI-RT and FPI-SW builds keep their options (and bits)
            d.update(FPI_MEDIA_PHYSICAL=1, FPI_MEDIA_WARP=int(self.table.warp > 0.0))
        d.update(self.media.kernel_arrays(self.real)["defines"])
        return d

    def _upload(self):
        arrays = check_device_memory(self.media, self.device, self.real)
        bufs = {k: self.host.read_only(arrays[k]) for k in ("spheres", "grids", "dims", "data")}
        bufs["weights"] = self.host.read_only(np.asarray(self.weight_table, np.float32))
        bufs["share"] = self.host.read_only(self.guide["share"].values)
        return bufs

    def media_args(self) -> dict:
        b, bg = self._buffers, self.config.medium
        return {"md_sigma_a": bg.sigma_a, "md_sigma_b": bg.sigma_b, "md_spheres": b["spheres"],
                "md_grids": b["grids"], "md_grid_dims": b["dims"], "md_grid_data": b["data"]}

    def weight_args(self) -> dict:
        us, ts, ul, tl = self.weight_shape
        # FPI-SW: joint_log_weight_at takes N_p/(2μ) as its α (weights.clh).
        sw = self.phase_norm / (2.0 * self.config.medium.mu) if self.config.weight == "fpi-sw" else 0.0
        if self.physical:
            sw = self.table.warp          # the t axis' warp 1/t0 (FPI_MEDIA_WARP, weights.clh)
        return self.host.weight_args(self._buffers["weights"], us, ts, ul, tl, self.table.c0,
                                     self.table.inv_2eps2, sw)

    def plane_args(self) -> dict:
        p = self.plane
        return {"columns": p.columns, "corner4": p.corner, "col_step4": p.col_step,
                "row_step4": p.row_step}

    def scene_args(self) -> dict:
        c = self.config
        return {"emitter4": c.emitter.position, "emitter_dir4": c.emitter.direction,
                "normal4": self.plane.normal, "span_factor": c.arclength.max_factor - 1.0,
                "phase_norm": self.phase_norm, "guide_kappa0": self.guide["kappa0"],
                "guide_kappa1": self.guide["kappa1"], "guide_mu": c.medium.mu,
                "guide_share": self._buffers["share"],
                "guide_share_scale": self.guide["share"].scale,
                "guide_share_last": self.guide["share"].last}

    def kernel(self, name: str, program: str = "render.cl"):
        return self.host.kernel(program, self.defines(), name)

    def _check_weights(self) -> float:
        """The device's joint weights against the exact series on a probe grid over
        [0, λ_max] × [0, 4]: the accuracy this render's weights actually have."""
        if self.unit_weight:
            return 0.0
        m = self.config.medium
        lam = np.concatenate([[0.0], np.geomspace(1e-8, max(self.lambda_max, 1e-7), 47)])
        t = np.linspace(0.0, 4.0, 32)
        if self.physical:   # HG is peaked at t = 0: probe the table's warped axis there too
            t = np.unique(np.concatenate([t, np.geomspace(1e-6, 4.0, 48)]))
        # Exact values at the inputs as the device holds them: rounding λ and t to float
        # is an error of the inputs, not of the weight function.
        lam, t = (np.asarray(a, self.real).astype(np.float64) for a in (lam, t))
        lam_g, t_g = (a.ravel() for a in np.meshgrid(lam, t, indexing="ij"))
        got = self.joint_weights(lam_g, t_g)
        if self.config.weight == "fpi-sw":
            # −α t/2 with α = N_p/(μ λ); relative error, the exponent is unbounded as λ → 0
            lam_safe = np.maximum(lam_g, np.finfo(self.real).tiny)
            exact = -t_g * self.phase_norm / (2.0 * m.mu * lam_safe)
            err = np.abs(got - exact) / np.maximum(1.0, np.abs(exact))
            self.weights["max_error_all"] = float(err.max())
            return float(err.max())
        if self.physical:
            exact = np.concatenate([log_joint_physical(t, float(l), m.g, m.epsilon) for l in lam])
        else:
            exact = np.concatenate([log_joint_series(np.sqrt(t), float(l), m.mu, m.epsilon) for l in lam])
        # Float holds log K to |log K| 2^-24: 1e-5 is resolvable where |log K| <= 64 (below
        # e^-64 a joint's weight is nil beside any straight path's anyway).
        err = np.abs(got - exact)
        self.weights["max_error_all"] = float(err.max())
        return float(np.max(err[np.abs(exact) <= 64.0]))

    # --- diagnostics (tests) -----------------------------------------------------------

    def _run_small(self, program, name, items, **args):
        # Diagnostic kernels are programs of their own (kernels/diagnostics/), built with
        # the render's options: the same medium, weights and generator as `render`.
        local = 8 if items % 8 == 0 else 1
        self.kernel(name, f"diagnostics/{program}")(items, local, **args).wait()

    def _padded(self, a: np.ndarray) -> tuple[np.ndarray, int]:
        n = a.shape[0]
        padded = -(-n // self.lanes) * self.lanes
        out = np.zeros((padded,) + a.shape[1:], self.real)
        out[:n] = a
        return out, padded

    def joint_weights(self, lam, t) -> np.ndarray:
        """log K(λ, t) from the device (media_joint_weights)."""
        lam = np.asarray(lam, float).ravel()
        t = np.asarray(t, float).ravel()
        a, n = self._padded(lam)
        b, _ = self._padded(t)
        out = np.empty(n, self.real)
        ob = self.host.buffer(out.nbytes, write_only=True)
        self._run_small("media_probes.cl", "media_joint_weights", n // self.lanes,
                        **{"lambda": self.host.read_only(a)}, t=self.host.read_only(b),
                        **self.weight_args(), out=ob)
        self.host.read(out, ob)
        return out[: lam.size].astype(np.float64)

    def sigma(self, points) -> tuple[np.ndarray, np.ndarray]:
        """(σ_a, σ_b) at world points from the device (media_sigma)."""
        p = np.asarray(points, float).reshape(-1, 3)
        a, n = self._padded(p)
        out = np.empty((n, 2), self.real)
        ob = self.host.buffer(out.nbytes, write_only=True)
        self._run_small("media_probes.cl", "media_sigma", n // self.lanes,
                        points=self.host.read_only(a), **self.media_args(), out=ob)
        self.host.read(out, ob)
        return out[: p.shape[0], 0].astype(float), out[: p.shape[0], 1].astype(float)

    def samples(self, pixel: int, first: int, count: int) -> dict:
        """Every sample's ω, S, S_min and log contribution for samples first..first+count-1
        of `pixel` (first a multiple of the lanes)."""
        items = -(-count // self.lanes)
        out = np.empty((items * self.lanes, 6), self.real)
        ob = self.host.buffer(out.nbytes, write_only=True)
        self._run_small("render_probes.cl", "render_samples", items, first=first, pixel=pixel,
                        **seed_args(self.config.seed), **self.plane_args(), **self.scene_args(),
                        **self.media_args(), **self.weight_args(), out=ob)
        self.host.read(out, ob)
        out = out[:count].astype(np.float64)
        return {"omega": out[:, :3], "s": out[:, 3], "s_min": out[:, 4], "log_contribution": out[:, 5]}

    # --- the render --------------------------------------------------------------------

    def pass_plan(self) -> tuple[int, int]:
        """(items per pass, passes that hold samples). Every pixel owns a power-of-two
        block of items; a pass is an aligned power-of-two part of each block, at most PASSES
        of them, and passes past the last sample hold only empty records (not run)."""
        return pass_plan(self.config.paths_per_pixel)

    def _pass_launch(self, end_pixel: int):
        """(kernel, work-group size, arguments) of the passes over pixels before end_pixel."""
        c = self.config
        per_pass, _ = self.pass_plan()
        kernel = self.kernel("render")
        group = min(self.host.work_group(kernel, c.work_group_size), per_pass)
        args = {"n_pixels": end_pixel, "items_log2": per_pass.bit_length() - 1,
                "spp": c.paths_per_pixel, **seed_args(c.seed), **self.plane_args(),
                **self.scene_args(), **self.media_args(), **self.weight_args()}
        return kernel, group, args

    def tile_pass(self, k: int, first_pixel: int, count: int,
                  progress: Optional[Callable[[int], None]] = None):
        """Pass k of pixels first_pixel..first_pixel+count-1 alone (one task of a render
        spread over devices or workers): the same rows, bit for bit, as run()'s pass k."""
        c = self.config
        per_pass, _ = self.pass_plan()
        kernel, group, args = self._pass_launch(first_pixel + count)
        first_sample = k * per_pass * CHUNK
        return reduce_rows(self.host, kernel, {**args, "pass_first_item": k * per_pass},
                           rows=count, row_items=per_pass, first_row=first_pixel,
                           row_samples=min(c.paths_per_pixel - first_sample, per_pass * CHUNK),
                           group=group, size=self._tile_size(group), progress=progress)

    def _tile_size(self, group: int):
        # One adaptive launch size for all of this renderer's tiles: each starts where the
        # last one left it instead of small again (sizes never change the bits).
        if getattr(self, "_tile_launch", None) is None:
            self._tile_launch = first_launch_items(self.config.batch_paths, group)
        return self._tile_launch

    def run(self, progress: Optional[Callable[[int], None]] = None,
            time_limit: Optional[float] = None) -> RenderResult:
        """One reduction row per pixel, pass by pass: pass k adds samples
        [k B C, (k + 1) B C) to every pixel (B items per pass, C = 16 samples per item).
        Each pass's per-pixel records are subtrees of the pixel's canonical tree, folded in
        pass order, so the finished image has the same bits as one pass, and an image cut
        short after k passes those of a render of the first k passes' samples.

        Ctrl-C during a pass, or `time_limit` seconds (checked between passes, at least one
        pass), keeps the passes done: the result is marked `interrupted`. Ctrl-C before the
        first pass has finished raises KeyboardInterrupt."""
        c = self.config
        spp, n_pix = c.paths_per_pixel, self.plane.n_pixels
        per_pass, passes = self.pass_plan()
        kernel, group, args = self._pass_launch(n_pix)
        size = first_launch_items(c.batch_paths, group)
        folded = logsum.PairwiseStream()
        done, interrupted, seconds, kernel_seconds = 0, None, 0.0, 0.0
        start = time.perf_counter()
        for k in range(passes):
            if done and time_limit is not None and (time.perf_counter() - start) * (done + 1) / done > time_limit:
                interrupted = "time limit"
                break
            first_sample = k * per_pass * CHUNK
            try:
                run = reduce_rows(self.host, kernel, {**args, "pass_first_item": k * per_pass},
                                  rows=n_pix, row_items=per_pass,
                                  row_samples=min(spp - first_sample, per_pass * CHUNK),
                                  group=group, size=size, progress=progress)
            except KeyboardInterrupt:
                if not done:
                    raise
                interrupted = "ctrl-c"
                break
            folded.push(run.records, 0)
            done += 1
            seconds += run.seconds
            kernel_seconds += run.kernel_seconds
        records = folded.total()
        timings = {"setup": self.setup_seconds, "build": self.build_seconds,
                   "render": seconds, "kernel": kernel_seconds}
        est = PixelEstimates.from_records(records, (self.plane.rows, self.plane.columns))
        extra = {"passes": {"done": done, "planned": passes,
                            "paths_per_pixel_done": min(spp, done * per_pass * CHUNK)},
                 "interrupted": interrupted}
        return RenderResult(c, records, est, self.device.label, timings, dict(self.weights), extra)


def pass_plan(spp: int) -> tuple[int, int]:
    """Renderer.pass_plan for `spp` paths per pixel (what a split render needs to know)."""
    per_pass = max(1, pow2_at_least(-(-spp // CHUNK)) // PASSES)
    return per_pass, -(-spp // (per_pass * CHUNK))


@dataclass(frozen=True)
class WeightPlan:
    """The joint weights a scene needs, decided from the config and media alone."""
    fit: object                 # media_weights.MediaWeightFit (physical_media.PhysicalMediaFit)
    lambda_max: float
    ds_max: float
    phase_norm: float


def weight_plan(config: RenderConfig, media: Media, plane: ImagePlane) -> WeightPlan:
    """λ = σ_b Δs N_p over the scene and the fit that covers it; UserError naming the cause
    when no fit can (checked for every config before the first render starts).
    weight: physical: λ = σ_b Δs (N_p = 1, HG is normalised), its own table."""
    m = config.medium
    corners = plane.corner + np.array([[0, 0], [1, 0], [0, 1], [1, 1]]) @ np.stack(
        [plane.col_step * plane.columns, plane.row_step * plane.rows])
    s_bound = arclength_bound(config.emitter.position, corners, config.segments)
    ds_max = config.arclength.max_factor * s_bound / config.segments
    sigma_b = media.sigma_b_max()
    physical = config.weight == "physical"
    norm = 1.0 if physical else phase_norm(m.mu)
    ceiling = PHYSICAL_LAMBDA_CEILING if physical else LAMBDA_CEILING
    lam_max = sigma_b * ds_max * norm
    if not lam_max <= ceiling:
        where = "medium" if sigma_b <= m.sigma_b else "objects"
        what, per = ("σ_b Δs", " scatterings per segment") if physical else ("λ = σ_b Δs N_p", "")
        raise UserError(f"segments: {config.segments} are too few for this scene: {what} reaches "
                        f"{lam_max:.3g} > {ceiling:g}{per} (σ_b up to {sigma_b:.3g} from "
                        f"{where}; Δs up to {ds_max:.3g} from the receiver's extent and "
                        f"arclength.max_factor {config.arclength.max_factor:g}): use more segments")
    if physical:
        fit = build_physical_media_fit(m.g, m.epsilon, lam_max)
        if fit.table.max_error > WEIGHT_ERROR_LIMIT:
            raise UserError(f"medium.g: {m.g:g} is too strongly peaked for the render's physical "
                            f"weight table (log K error {fit.table.max_error:.2g} > "
                            f"{WEIGHT_ERROR_LIMIT:g})")
        return WeightPlan(fit, lam_max, ds_max, norm)
    try:
        fit = fit_joint_weights(m.mu, m.epsilon, lambda_max=lam_max)
    except ValueError as err:
        raise UserError(f"medium: {err}") from None
    return WeightPlan(fit, lam_max, ds_max, norm)


def check_device_memory(media: Media, device, real) -> dict:
    """The media's kernel arrays, once they are known to fit the device's largest buffer."""
    arrays = media.kernel_arrays(real)
    limit = device.device.max_mem_alloc_size
    if arrays["data"].nbytes > limit:
        raise UserError(f"objects: the VDB grids need {arrays['data'].nbytes / 2**20:.0f} MiB, "
                        f"more than {device.label} allocates at once ({limit / 2**20:.0f} MiB)")
    return arrays


@dataclass
class PreparedScene:
    """A validated config with its media loaded (VDB files read): what `fpi-cl render`
    checks for every config before the first render starts."""
    config: RenderConfig
    source: Optional[str]
    media: Media


def prepare_scene(config, paths_per_pixel: Optional[int] = None,
                  seed: Optional[int] = None, settings=()) -> PreparedScene:
    cfg, base, source = as_render_config(config, settings)
    updates = {k: v for k, v in (("paths_per_pixel", paths_per_pixel), ("seed", seed)) if v is not None}
    if updates:
        cfg = parse_render_config({**cfg.model_dump(exclude_none=True), **updates}, source or "config")
    try:
        media = Media(cfg, base)
        weight_plan(cfg, media, ImagePlane(cfg.receiver))
    except UserError as err:
        raise UserError(f"{source}: {err}" if source else str(err)) from None
    return PreparedScene(cfg, source, media)


def summary_line(result: RenderResult) -> str:
    s = result.error_summary()
    cols, rows = result.config.receiver.pixels
    secs = result.seconds.get("render", 0.0)
    med = s["rel_stderr_median"]
    parts = [f"{cols}x{rows} pixels, {result.paths:.3g} paths in {secs:.3g} s"
             + (f" ({result.paths / secs:.3g} paths/s)" if secs > 0 else ""),
             f"median relative error {med:.2g}" if med is not None else "no pixel has a value",
             f"ESS < {logsum.ESS_TRUSTED:.0f} in {s['pixels_ess_below_100']} of {s['pixels']} pixels"]
    return "; ".join(parts)


def render_scene(scene: PreparedScene, device, out_dir,
                 progress: Optional[Callable[[int], None]] = None,
                 time_limit: Optional[float] = None):
    """Render and write NAME.exr, NAME.png, NAME_error.exr, NAME.json into out_dir.
    Returns (paths of the files, a one-line summary, the result). A render cut short by
    Ctrl-C or the time limit writes the passes done (the result says `interrupted`);
    KeyboardInterrupt before the first pass has finished writes nothing."""
    from fpi_cl.io.images import write_render
    from fpi_cl.io.provenance import RunClock, provenance
    clock = RunClock()
    result = Renderer(scene.config, device, media=scene.media).run(progress, time_limit)
    t0 = time.perf_counter()
    sidecar = result.sidecar(scene.source)
    files = write_render(out_dir, scene.config.output.name, result.log10, result.rel_stderr, sidecar,
                         provenance(scene.config, device, clock, scene.source))
    result.seconds["write"] = time.perf_counter() - t0
    return files, summary_line(result), result


def as_render_config(config, settings=()) -> tuple[RenderConfig, Path, Optional[str]]:
    """(config, the folder its file names are relative to, its file); `settings` are
    `--set` KEY=VALUE strings applied to a file's or a dict's keys."""
    if isinstance(config, RenderConfig):
        if settings:
            config = parse_render_config(apply_settings(config.model_dump(exclude_none=True),
                                                        settings, "config"))
        return config, Path("."), None
    if isinstance(config, dict):
        return parse_render_config(apply_settings(config, settings, "config")), Path("."), None
    return load_render_config(config, settings), Path(config).resolve().parent, str(config)


def render(config, device=None, out: Optional[str] = None,
           progress: Optional[Callable[[int], None]] = None,
           paths_per_pixel: Optional[int] = None, seed: Optional[int] = None,
           time_limit: Optional[float] = None) -> RenderResult:
    """Render `config` (a RenderConfig, a dict or a YAML path). `device`: a Device or a
    --device spec. With `out`, writes NAME.exr, NAME.png, NAME_error.exr, NAME.json there
    (atomically). Ctrl-C or `time_limit` seconds after the first pass return the passes
    done (`result.extra["interrupted"]`); Ctrl-C before it raises Interrupted([])."""
    from fpi_cl.device.opencl import Device, open_device
    from fpi_cl.io.images import write_render
    cfg, base, source = as_render_config(config)
    updates = {k: v for k, v in (("paths_per_pixel", paths_per_pixel), ("seed", seed)) if v is not None}
    if updates:
        cfg = parse_render_config({**cfg.model_dump(exclude_none=True), **updates}, source or "config")
    dev = device if isinstance(device, Device) else open_device(device)
    from fpi_cl.io.provenance import RunClock, provenance
    clock = RunClock()
    try:
        result = Renderer(cfg, dev, base).run(progress, time_limit)
    except KeyboardInterrupt:
        raise Interrupted([]) from None
    if out is not None:
        t0 = time.perf_counter()
        write_render(out, cfg.output.name, result.log10, result.rel_stderr, result.sidecar(source),
                     provenance(cfg, dev, clock, source))
        result.seconds["write"] = time.perf_counter() - t0
    return result
