"""The heterogeneous medium of a render (docs/method.md §6): background, spheres, OpenVDB grids.

Each object contributes ρ(x) · (σ_a, σ_b) of the object, with ρ = 1 inside a sphere and
the grid's density (trilinear) for a VDB volume; the background fills the rest. With
`media_mixing: replace` (default) σ(x) = (1 − min(1, Σρ)) · background + Σ ρ · object, so
an object's coefficients are the medium inside it, as in the dissertation's scenes, and a
fog density below 1 blends with the background; with `add`, σ(x) = background + Σ ρ ·
object (mixed scatterers). Either way a VDB sphere of density 1 is the analytic sphere.
μ and ε (the phase function) are the background's everywhere.

A VDB object is a named float grid read with pyopenvdb: its active bounding box is copied
to a dense array, padded with one voxel of zeros (so trilinear lookups fade to 0 at the
edge), and placed in the world by the grid's own (linear) transform followed by the
config's `transform` (world = scale · grid_world + translate). The kernels
(kernels/media.clh) get the world → array-index affine map; `Media.sigma_at` is their
numpy mirror.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fpi_cl.errors import UserError
from fpi_cl.io.vdb import check_vdb_layout
from fpi_cl.config.scene import RenderConfig, SphereObject, VdbObject

MAX_GRID_VOXELS = 1 << 28      # 1 GiB of float32 per dense grid


@dataclass(frozen=True)
class DenseGrid:
    data: np.ndarray            # (nx, ny, nz) float32, zero-padded by one voxel
    world_to_index: np.ndarray  # (3, 4): array index coordinates = A @ x + b
    sigma_a: float
    sigma_b: float
    source: str                 # "FILE:GRID"

    @property
    def max_density(self) -> float:
        return float(self.data.max()) if self.data.size else 0.0

    def density_at(self, points: np.ndarray) -> np.ndarray:
        """Trilinear density at world points (..., 3), 0 outside: the kernel's lookup."""
        p = np.asarray(points, float)
        idx = p @ self.world_to_index[:, :3].T + self.world_to_index[:, 3]
        dims = np.array(self.data.shape)
        inside = np.all((idx >= 0.0) & (idx < dims - 1), axis=-1)
        base = np.clip(np.floor(idx).astype(np.int64), 0, dims - 2)
        f = idx - base
        out = np.zeros(p.shape[:-1])
        for di in (0, 1):
            for dj in (0, 1):
                for dk in (0, 1):
                    w = ((f[..., 0] if di else 1 - f[..., 0]) * (f[..., 1] if dj else 1 - f[..., 1])
                         * (f[..., 2] if dk else 1 - f[..., 2]))
                    out += w * self.data[base[..., 0] + di, base[..., 1] + dj, base[..., 2] + dk]
        return np.where(inside, out, 0.0)


def _linear_index_to_world(transform, where: str):
    """(A, o) with world = A @ ijk + o for a linear OpenVDB transform."""
    if not transform.isLinear:
        raise UserError(f"{where}: the grid's transform is not linear (frustum transforms are "
                        "not supported)")
    o = np.array(transform.indexToWorld((0.0, 0.0, 0.0)), float)
    a = np.stack([np.array(transform.indexToWorld(tuple(e)), float) - o for e in np.eye(3)], axis=1)
    probe = np.array([3.25, -7.5, 11.0])
    if not np.allclose(a @ probe + o, transform.indexToWorld(tuple(probe)), rtol=1e-9, atol=1e-9):
        raise UserError(f"{where}: the grid's transform is not affine")
    if abs(np.linalg.det(a)) < 1e-300:
        raise UserError(f"{where}: the grid's transform is singular")
    return a, o


VDB_CHILD_MEMORY = 8 << 30     # address space of the process that parses a .vdb file


def read_vdb_grid(path: Path, grid_name: str, where: str):
    """(dense values over the active bounding box, its index minimum, A, o).

    OpenVDB parses the file in a child process: on corrupt data blocks it can crash
    (SIGSEGV) or allocate without bound, which in this process would end the run with no
    message. The child's address space is capped; a crash or a cap hit is one line here."""
    import json
    import subprocess
    import sys
    import tempfile
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{where}.file: no such file {path}")
    check_vdb_layout(path, where)
    with tempfile.TemporaryDirectory(prefix="fpi-cl-vdb-") as tmp:
        code = ("import sys; from fpi_cl.model.media import _vdb_child; "
                "_vdb_child(sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4])")
        child = subprocess.run([sys.executable, "-c", code, str(path), grid_name, where, tmp],
                               capture_output=True, text=True, preexec_fn=_cap_child_memory)
        if child.returncode != 0:
            if child.returncode < 0:
                why = f"OpenVDB crashed on it (signal {-child.returncode}): its data are corrupt"
            else:
                last = (child.stderr.strip().splitlines() or ["no message"])[-1]
                why = f"OpenVDB failed on it ({_openvdb_said(last)})"
            raise UserError(f"{where}.file: {path} is not a readable OpenVDB file: {why}")
        answer = json.loads(Path(tmp, "answer.json").read_text())
        if "error" in answer:
            raise UserError(answer["error"])
        values = np.load(Path(tmp, "values.npy"))
    return (values, np.array(answer["lo"], np.int64), np.array(answer["a"], float),
            np.array(answer["o"], float))


def _openvdb_said(err) -> str:
    # OpenVDB's messages pad with runs of spaces, and some are empty
    return " ".join(str(err).split())[:80] or "OpenVDB gives no reason"


def _cap_child_memory():
    import resource
    resource.setrlimit(resource.RLIMIT_AS, (VDB_CHILD_MEMORY, VDB_CHILD_MEMORY))


def _vdb_child(path: str, grid_name: str, where: str, out: str) -> None:
    """The child's side of read_vdb_grid: the grid, or the one-line error, into `out`."""
    import json
    try:
        values, lo, a, o = _read_vdb_grid_here(Path(path), grid_name, where)
    except UserError as err:
        Path(out, "answer.json").write_text(json.dumps({"error": str(err)}))
        return
    except MemoryError:
        Path(out, "answer.json").write_text(json.dumps(
            {"error": f"{where}.file: {path}: reading it needs more than "
                      f"{VDB_CHILD_MEMORY >> 30} GiB (is it corrupt?)"}))
        return
    np.save(Path(out, "values.npy"), values)
    Path(out, "answer.json").write_text(json.dumps(
        {"lo": [int(c) for c in lo], "a": a.tolist(), "o": o.tolist()}))


def _read_vdb_grid_here(path: Path, grid_name: str, where: str):
    import pyopenvdb as vdb
    try:
        metas = vdb.readAllGridMetadata(str(path))
    except Exception as err:  # pyopenvdb raises its own types (IoError, ...)
        raise UserError(f"{where}.file: {path} is not a readable OpenVDB file ({_openvdb_said(err)})") from None
    names = [m.name for m in metas]
    if grid_name not in names:
        has = ", ".join(repr(n) for n in names) or "no grids"
        raise UserError(f"{where}.grid: no grid {grid_name!r} in {path} (it has {has})")
    try:
        grid = vdb.read(str(path), grid_name)
    except Exception as err:   # corrupt data: OpenVDB's own types (RuntimeError, IoError, ...)
        raise UserError(f"{where}.file: {path}: grid {grid_name!r} cannot be read "
                        f"({_openvdb_said(err)})") from None
    if not isinstance(grid, vdb.FloatGrid):
        raise UserError(f"{where}.grid: {grid_name!r} in {path} is a {grid.valueTypeName} grid; "
                        "a float (density) grid is needed")
    if grid.background != 0.0:
        raise UserError(f"{where}.grid: {grid_name!r} has background value {grid.background:g}; "
                        "a density grid has 0 (a level set? `fpi-cl make-vdb` makes fog volumes)")
    if grid.activeVoxelCount() == 0:
        raise UserError(f"{where}.grid: {grid_name!r} in {path} has no active voxels")
    lo, hi = (np.array(c, np.int64) for c in grid.evalActiveVoxelBoundingBox())
    shape = hi - lo + 1
    if int(np.prod(shape + 2)) > MAX_GRID_VOXELS:
        raise UserError(f"{where}.grid: {grid_name!r} spans {tuple(shape)} voxels, more than "
                        f"{MAX_GRID_VOXELS:,} (use a coarser grid)")
    values = np.zeros(tuple(int(n) for n in shape), np.float32)
    try:
        grid.copyToArray(values, ijk=tuple(int(c) for c in lo))
    except Exception as err:   # blocks read lazily, so corrupt data can surface only here
        raise UserError(f"{where}.file: {path}: grid {grid_name!r} cannot be read "
                        f"({_openvdb_said(err)})") from None
    if not np.all(np.isfinite(values)):
        raise UserError(f"{where}.grid: {grid_name!r} holds NaN or infinite values")
    if values.min() < 0.0:
        raise UserError(f"{where}.grid: {grid_name!r} has negative values (min {values.min():g}); "
                        "densities must be >= 0 (a level set? `fpi-cl make-vdb` makes fog volumes)")
    a, o = _linear_index_to_world(grid.transform, f"{where}.grid")
    return values, lo, a, o


def dense_grid(obj: VdbObject, base_dir: Path, where: str) -> DenseGrid:
    path = Path(obj.file)
    if not path.is_absolute():
        path = base_dir / path
    values, lo, a, o = read_vdb_grid(path, obj.grid, where)
    s, t = obj.transform.scale, np.array(obj.transform.translate)
    # world = s (A ijk + o) + t; padded array index = ijk - lo + 1.
    a_inv = np.linalg.inv(a)
    lin = a_inv / s
    off = -a_inv @ (t / s + o) - lo + 1.0
    w2i = np.concatenate([lin, off[:, None]], axis=1)
    return DenseGrid(np.pad(values, 1), w2i, obj.sigma_a, obj.sigma_b, f"{path}:{obj.grid}")


class Media:
    """Background, spheres and dense grids of one render config."""

    def __init__(self, config: RenderConfig, base_dir: Path = Path(".")):
        self.background = config.medium
        self.replace = config.media_mixing == "replace"
        self.spheres: list[SphereObject] = []
        self.grids: list[DenseGrid] = []
        for i, obj in enumerate(config.objects):
            if isinstance(obj, SphereObject):
                self.spheres.append(obj)
            else:
                self.grids.append(dense_grid(obj, Path(base_dir), f"objects.{i}"))

    def sigma_b_max(self) -> float:
        """An upper bound of σ_b anywhere (for the weight table's λ range)."""
        return (self.background.sigma_b + sum(s.sigma_b for s in self.spheres)
                + sum(g.max_density * g.sigma_b for g in self.grids))

    def sigma_at(self, points):
        """(σ_a, σ_b) at world points (..., 3): the numpy mirror of media_at."""
        p = np.asarray(points, float)
        sa = np.zeros(p.shape[:-1])
        sb = np.zeros(p.shape[:-1])
        occupancy = np.zeros(p.shape[:-1])
        for s in self.spheres:
            inside = np.sum((p - np.array(s.center)) ** 2, axis=-1) <= s.radius ** 2
            sa = sa + inside * s.sigma_a
            sb = sb + inside * s.sigma_b
            occupancy = occupancy + inside
        for g in self.grids:
            rho = g.density_at(p)
            sa = sa + rho * g.sigma_a
            sb = sb + rho * g.sigma_b
            occupancy = occupancy + rho
        free = np.maximum(1.0 - occupancy, 0.0) if self.replace else 1.0
        return sa + free * self.background.sigma_a, sb + free * self.background.sigma_b

    def kernel_arrays(self, real) -> dict:
        """Arrays for MEDIA_ARGS (kernels/media.clh); real is the kernels' float type."""
        spheres = np.zeros((max(1, len(self.spheres)), 8), real)
        for i, s in enumerate(self.spheres):
            spheres[i, :6] = (*s.center, s.radius ** 2, s.sigma_a, s.sigma_b)
        grids = np.zeros((max(1, len(self.grids)), 16), real)
        dims = np.zeros((max(1, len(self.grids)), 4), np.int32)
        offset, chunks = 0, []
        for i, g in enumerate(self.grids):
            grids[i, :12] = g.world_to_index.ravel()
            grids[i, 12:14] = (g.sigma_a, g.sigma_b)
            dims[i] = (*g.data.shape, offset)
            chunks.append(g.data.ravel())
            offset += g.data.size
        if offset > np.iinfo(np.int32).max:
            raise UserError("objects: the VDB grids hold more than 2^31 voxels together")
        data = np.concatenate(chunks).astype(np.float32) if chunks else np.zeros(1, np.float32)
        return dict(spheres=spheres, grids=grids, dims=dims, data=data,
                    defines=dict(FPI_N_SPHERES=len(self.spheres), FPI_N_GRIDS=len(self.grids),
                                 FPI_MEDIA_REPLACE=int(self.replace)))
