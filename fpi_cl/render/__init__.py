"""Renders of scenes: image-plane receivers, media, per-pixel records, images."""
from fpi_cl.render.renderer import (PreparedScene, Renderer, RenderResult, prepare_scene, render,
                                   render_scene)

__all__ = ["PreparedScene", "Renderer", "RenderResult", "prepare_scene", "render", "render_scene"]
