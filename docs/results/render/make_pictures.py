"""The README's render pictures, from the NAME.exr / NAME_error.exr / NAME.json sets that
`make renders` writes to renders/, grouped like chapter 6's figures.

Per group, one figure: each scene's log10 value (its own colour bar, like the
dissertation's per-image normalisation) above its relative standard error per pixel
(one shared colour bar, capped at 1); axes in world units on the receiving plane, centred
on the receiver (x along up × normal, y along up, as the images are stored). Ratio
figures show log10(value / value of the empty scene) on one shared scale per row. The
empty scenes (*_none.yaml) use the same seed, hence the same random numbers, so the ratio
shows what the object changes with most of the sampling noise cancelled.

    make renders && .venv/bin/python docs/results/render/make_pictures.py [RENDER_DIR]
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
GROUPS = {
    "beam_spread": ["beam_spread"],
    "spheres": ["sphere_r2", "sphere_r3", "sphere_r5"],
    "sphere_side": ["sphere_side_py", "sphere_side_px", "sphere_side_ny", "sphere_side_nx"],
    "cloud_behind_low": ["cloud_behind_0.001", "cloud_behind_0.01", "cloud_behind_0.9"],
    "cloud_behind_high": ["cloud_behind_25", "cloud_behind_50", "cloud_behind_75"],
    "cloud_below_low": ["cloud_below_0.001", "cloud_below_0.01", "cloud_below_0.9"],
    "cloud_below_high": ["cloud_below_25", "cloud_below_50", "cloud_below_75"],
    "empty": ["sphere_none", "cloud_behind_none", "cloud_below_none"],
    "demo": ["demo"],
}
RATIOS = {
    "spheres_ratio": ("sphere_none", GROUPS["spheres"]),
    "cloud_behind_low_ratio": ("cloud_behind_none", GROUPS["cloud_behind_low"]),
    "cloud_behind_high_ratio": ("cloud_behind_none", GROUPS["cloud_behind_high"]),
    "cloud_below_low_ratio": ("cloud_below_none", GROUPS["cloud_below_low"]),
    "cloud_below_high_ratio": ("cloud_below_none", GROUPS["cloud_below_high"]),
}
ERROR_CAP = 1.0
PANEL_INCHES = 2.6


class Scene:
    """One render set: log10 value, relative error, and the plane's extent."""

    def __init__(self, render_dir: Path, name: str):
        from fpi_cl.io.images import read_exr
        side = render_dir / f"{name}.json"
        if not side.exists():
            sys.exit(f"{side}: missing; run `make renders` first")
        self.name = name
        self.sidecar = json.loads(side.read_text())
        self.log10 = read_exr(render_dir / f"{name}.exr", "log10")[0].astype(np.float64)
        self.error = read_exr(render_dir / f"{name}_error.exr")[0].astype(np.float64)
        receiver = self.sidecar["config"]["receiver"]
        w, h = receiver["width"], receiver["height"]
        self.extent = (-w / 2, w / 2, -h / 2, h / 2)     # row 0 (the +up edge) on top

    @property
    def label(self) -> str:
        s = self.sidecar
        return f"{self.name}\nM = {s['config']['segments']}, {s['paths_per_pixel']} paths/pixel"


def _figure(columns: int, rows: int):
    from matplotlib.figure import Figure
    fig = Figure(figsize=(PANEL_INCHES * columns + 0.6, PANEL_INCHES * rows + 0.4),
                 layout="constrained")
    axes = fig.subplots(rows, columns, squeeze=False)
    return fig, axes


def _axes_labels(ax, first_column: bool):
    ax.set_xlabel("x on the plane (world units)", fontsize=7)
    if first_column:
        ax.set_ylabel("y, along up (world units)", fontsize=7)
    ax.tick_params(labelsize=6)


def _colour_bar(fig, image, ax, label: str) -> None:
    bar = fig.colorbar(image, ax=ax, shrink=0.85)
    bar.set_label(label, fontsize=7)
    bar.ax.tick_params(labelsize=6)


def _save(fig, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


def value_and_error_figure(path: Path, scenes: list[Scene]) -> None:
    fig, axes = _figure(len(scenes), 2)
    for i, sc in enumerate(scenes):
        top, bottom = axes[0, i], axes[1, i]
        lit = np.where(np.isfinite(sc.log10), sc.log10, np.nan)
        im = top.imshow(lit, extent=sc.extent, cmap="inferno", interpolation="nearest")
        _colour_bar(fig, im, top, "log10 value")
        top.set_title(sc.label, fontsize=7)
        _axes_labels(top, i == 0)
        err = np.minimum(np.where(np.isfinite(sc.error), sc.error, ERROR_CAP), ERROR_CAP)
        em = bottom.imshow(err, extent=sc.extent, cmap="viridis", vmin=0.0, vmax=ERROR_CAP,
                           interpolation="nearest")
        median = float(np.nanmedian(sc.error)) if np.isfinite(sc.error).any() else float("nan")
        bottom.set_title(f"relative error (median {median:.2g})", fontsize=7)
        _axes_labels(bottom, i == 0)
    _colour_bar(fig, em, axes[1, :].tolist(), f"relative standard error (capped at {ERROR_CAP:g})")
    _save(fig, path)


def ratio_figure(path: Path, empty: Scene, scenes: list[Scene]) -> None:
    ratios = [sc.log10 - empty.log10 for sc in scenes]
    finite = [r[np.isfinite(r)] for r in ratios]
    if not all(f.size for f in finite):
        sys.exit(f"{[s.name for s in scenes]}: no pixel has a ratio")
    bound = max(float(np.abs(f).max()) for f in finite) or 1.0
    fig, axes = _figure(len(scenes), 1)
    for i, (sc, r) in enumerate(zip(scenes, ratios)):
        ax = axes[0, i]
        im = ax.imshow(np.where(np.isfinite(r), r, np.nan), extent=sc.extent, cmap="RdBu_r",
                       vmin=-bound, vmax=bound, interpolation="nearest")
        ax.set_title(f"{sc.name} / {empty.name}", fontsize=7)
        _axes_labels(ax, i == 0)
    _colour_bar(fig, im, axes[0, :].tolist(), "log10(value / empty scene), one scale per row")
    print(f"  log10 ratio range {min(float(f.min()) for f in finite):.2f} .. "
          f"{max(float(f.max()) for f in finite):.2f}")
    _save(fig, path)


def main(render_dir: Path) -> None:
    cache: dict[str, Scene] = {}

    def scene(name: str) -> Scene:
        if name not in cache:
            cache[name] = Scene(render_dir, name)
        return cache[name]

    for group, names in GROUPS.items():
        value_and_error_figure(HERE / f"{group}.png", [scene(n) for n in names])
    for group, (empty, names) in RATIOS.items():
        ratio_figure(HERE / f"{group}.png", scene(empty), [scene(n) for n in names])
    # The bunny scene is made by hand (README: make-vdb, then bunny.yaml); when it is
    # there, its image and error beside its ratio to the empty scene.
    if (render_dir / "bunny.json").exists():
        value_and_error_figure(HERE / "bunny.png", [scene("bunny")])
        ratio_figure(HERE / "bunny_ratio.png", scene("cloud_behind_none"), [scene("bunny")])


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("renders"))
