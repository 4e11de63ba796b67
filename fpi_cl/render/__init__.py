"""Renders of scenes: image-plane receivers, media, per-pixel records, images.

The package is callable: `fpi_cl.render(config, device=None, out=None, progress=None,
paths_per_pixel=None, seed=None, time_limit=None, settings=())` renders a config (a
RenderConfig, a dict or a YAML path) and returns a RenderImages, its arrays by name;
files are written only into `out` (docs/api.md, fpi_cl/render/api.py).
`fpi_cl.render.render` is the older entry point, returning the plain RenderResult.
"""
import sys
import types

from fpi_cl.render.renderer import (PreparedScene, Renderer, RenderResult, prepare_scene, render,
                                   render_scene)

__all__ = ["PreparedScene", "Renderer", "RenderResult", "RenderImages", "prepare_scene", "render",
           "render_scene"]


def __getattr__(name):
    if name == "RenderImages":
        from fpi_cl.render.api import RenderImages
        return RenderImages
    raise AttributeError(f"module 'fpi_cl.render' has no attribute {name!r}")


class _CallableModule(types.ModuleType):
    # `fpi_cl.render` is both this package and the function: importing a submodule sets
    # the package as fpi_cl's attribute, so a function of that name could not stay there.
    def __call__(self, config, *args, **kwargs):
        from fpi_cl.render.api import render as render_images
        return render_images(config, *args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
