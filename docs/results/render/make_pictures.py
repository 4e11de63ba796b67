"""The README's render pictures: rows of the PNGs that `make renders` writes to renders/,
each pixel shown as a 6 x 6 block (nearest neighbour), grouped like chapter 6's figures;
and rows of ratio images, log10(value / value of the empty scene) from the EXRs, on one
grey scale per row (black: the largest loss, white: the largest gain). The empty scenes
(*_none.yaml) use the same seed, hence the same random numbers, so the ratio shows what
the object changes with most of the sampling noise cancelled.

    make renders && .venv/bin/python docs/results/render/make_pictures.py [RENDER_DIR]
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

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
SCALE, GAP, GREY = 6, 6, 255


def read_png(path: Path) -> np.ndarray:
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        sys.exit(f"{path}: cannot read ({oiio.geterror()}); run `make renders` first")
    img = inp.read_image(oiio.UINT8)
    inp.close()
    return np.asarray(img)[:, :, 0]


def write_png(path: Path, img: np.ndarray) -> None:
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(img.shape[1], img.shape[0], 1, oiio.UINT8))
    out.write_image(np.ascontiguousarray(img[:, :, None]))
    out.close()


def read_log10(path: Path) -> np.ndarray:
    from fpi_cl.io.images import read_exr
    return read_exr(path, "log10")[0].astype(np.float64)


def ratio_tiles(render_dir: Path, empty: str, names: list[str]) -> list[np.ndarray]:
    base = read_log10(render_dir / f"{empty}.exr")
    ratios = [read_log10(render_dir / f"{n}.exr") - base for n in names]
    if not all(np.all(np.isfinite(r)) for r in ratios):
        sys.exit(f"{names}: a pixel with value 0 has no ratio")
    lo = min(float(r.min()) for r in ratios)
    hi = max(float(r.max()) for r in ratios)
    span = hi - lo if hi > lo else 1.0
    print(f"  log10 ratio range {lo:.2f} .. {hi:.2f}")
    return [np.round((r - lo) / span * 255.0).astype(np.uint8) for r in ratios]


def write_row(path: Path, images: list[np.ndarray]) -> None:
    tiles = [np.kron(img, np.ones((SCALE, SCALE), np.uint8)) for img in images]
    h = max(t.shape[0] for t in tiles)
    row = [np.pad(t, ((0, h - t.shape[0]), (0, 0)), constant_values=GREY) for t in tiles]
    gap = np.full((h, GAP), GREY, np.uint8)
    parts = [p for t in row for p in (t, gap)][:-1]
    write_png(path, np.concatenate(parts, axis=1))
    print(f"wrote {path}")


def main(render_dir: Path) -> None:
    for group, names in GROUPS.items():
        write_row(HERE / f"{group}.png", [read_png(render_dir / f"{n}.png") for n in names])
    for group, (empty, names) in RATIOS.items():
        write_row(HERE / f"{group}.png", ratio_tiles(render_dir, empty, names))
    # The bunny scene is made by hand (README: make-vdb, then bunny.yaml); when it is
    # there, its image beside its ratio to the empty scene.
    if (render_dir / "bunny.exr").exists():
        write_row(HERE / "bunny.png", [read_png(render_dir / "bunny.png"),
                                       *ratio_tiles(render_dir, "cloud_behind_none", ["bunny"])])


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("renders"))
