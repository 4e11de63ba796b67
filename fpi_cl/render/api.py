"""`fpi_cl.render(config, ...)`: a render from Python, as arrays (docs/api.md).

It runs what `fpi-cl render` runs (prepare_scene, then the Renderer; with `out`,
render_scene, which writes the set through io.images.write_render), so for one config
and seed the arrays have the bits of the files the command writes. Nothing is written
unless `out` names a folder.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from typing import Optional

import numpy as np

from fpi_cl.errors import Interrupted
from fpi_cl.render.renderer import Renderer, RenderResult, prepare_scene, render_scene
from fpi_cl.solvers.result import ProgressHook, split_log10


@dataclass
class RenderImages(RenderResult):
    """A RenderResult (records, estimates, seconds, weights, extra, sidecar(), ...) with
    the image arrays by name. Arrays are (rows, columns), row 0 at the receiver's +up
    edge, columns along up × normal (the EXR's orientation)."""
    source: Optional[str] = None            # the config file, None for a dict or a config
    files: dict = field(default_factory=dict)       # what `out` got: image, png, error, sidecar
    statistics: dict = field(default_factory=dict)  # NAME.json's content (written or not)

    @property
    def mantissa(self) -> np.ndarray:
        """value = mantissa · 10^exponent per pixel, 1 <= mantissa < 10, 0 where the
        value is 0 (values run past float64)."""
        return split_log10(self.log10)[0]

    @property
    def exponent(self) -> np.ndarray:
        return split_log10(self.log10)[1]

    @property
    def error(self) -> np.ndarray:
        """Relative standard error (NAME_error.exr); NaN where the value is 0."""
        return self.rel_stderr

    @property
    def valid_fraction(self) -> np.ndarray:
        return self.estimates.valid_fraction

    def arrays(self) -> dict:
        mantissa, exponent = split_log10(self.log10)
        return {"mantissa": mantissa, "exponent": exponent, "log10": self.log10,
                "rel_stderr": self.rel_stderr, "ess": self.ess,
                "valid_fraction": self.valid_fraction}


def render(config, device=None, out=None, progress=None, paths_per_pixel: Optional[int] = None,
           seed: Optional[int] = None, time_limit: Optional[float] = None,
           settings=(), scheduler: Optional[str] = None) -> RenderImages:
    """Render `config` (a RenderConfig, a dict or a YAML path) and return its images.

    device: a Device or a --device spec (index or name substring; "all" or a list such as
      "0,2" splits the render over those devices).
    scheduler: a Dask scheduler address or "local:N", as --scheduler (docs/cluster.md).
      A split render has the bits of one device of its kind.
    out: a folder (made if missing) for NAME.exr, NAME.png, NAME_error.exr, NAME.json,
      written atomically as `fpi-cl render --out` writes them; None writes nothing.
    progress: True (a tqdm.auto bar), False/None, or a callable(done, total) in samples.
    paths_per_pixel, seed: override the config's; settings: `--set` KEY.SUB=VALUE strings.
    time_limit: seconds; the render stops after the pass that would end past it.
    Ctrl-C after the first pass returns the passes done (statistics["interrupted"]);
    before it, raises Interrupted([])."""
    from fpi_cl.distributed.pool import open_device_or_pool
    from fpi_cl.io.provenance import RunClock, provenance
    clock = RunClock()
    scene = prepare_scene(config, paths_per_pixel, seed, settings)
    cols, rows = scene.config.receiver.pixels
    dev, pool = open_device_or_pool(device, scheduler)       # pool None: one device
    if out is not None:
        from fpi_cl.io.output import prepare_out_dir
        out = prepare_out_dir(out)
    hook = ProgressHook(progress, cols * rows * scene.config.paths_per_pixel,
                        f"rendering {scene.config.output.name}")
    try:
        if out is None:
            if pool is None:
                result = Renderer(scene.config, dev, media=scene.media).run(hook, time_limit)
            else:
                from fpi_cl.distributed import render as pool_render
                result = pool_render(scene, pool, hook, time_limit)
            files, statistics = {}, result.sidecar(scene.source)
            # what the sidecar would carry had it been written
            statistics["provenance"] = provenance(scene.config, dev, clock, scene.source,
                                                  **getattr(pool, "provenance_extra", {}))
        else:
            if pool is None:
                files, _, result = render_scene(scene, dev, out, hook, time_limit)
            else:
                from fpi_cl.distributed import render_scene as pool_render_scene
                files, _, result = pool_render_scene(scene, pool, out, hook, time_limit)
            # what was written, the EXR's scale and the file names included
            statistics = json.loads(files["sidecar"].read_text(encoding="utf-8"))
    except KeyboardInterrupt:
        raise Interrupted([]) from None
    finally:
        hook.close()
        if pool is not None:
            pool.close()
    base = {f.name: getattr(result, f.name) for f in fields(RenderResult)}
    return RenderImages(**base, source=scene.source, files=files, statistics=statistics)
