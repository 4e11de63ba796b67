"""Making OpenVDB density grids: from triangle meshes (`fpi-cl make-vdb`) and a procedural
noise cloud (`fpi-cl make-cloud`), so that render configs need no external file.

Mesh → fog volume: pyopenvdb's level set from polygons (a narrow band of ±half_width
voxels around the surface, interior tiles at -background), then a fog volume on a dense
copy with numpy (pyopenvdb 10 does not expose sdfToFogVolume): density = clamp(1/2 - φ/h,
0, 1) for voxel size h, i.e. 1 inside, 0 outside, anti-aliased across one voxel centred on
the surface. Unlike sdfToFogVolume's ramp over the inner half band (which shrinks the
object by ~1.5 voxels), this keeps the mesh's volume and outline.
"""
from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from fpi_cl.config.solve import MAX_COORDINATE
from fpi_cl.errors import UserError

DEFAULT_VOXELS_ACROSS = 64     # default voxel size: the mesh's longest side / this
MAX_DENSE_VOXELS = 1 << 28


# --- meshes ----------------------------------------------------------------------------

def _triangulate(faces: list[list[int]]) -> np.ndarray:
    tris = [(f[0], f[i], f[i + 1]) for f in faces for i in range(1, len(f) - 1)]
    return np.array(tris, dtype=np.int64).reshape(-1, 3)


def read_obj(path: Path):
    points, faces = [], []
    with open(path, "r", encoding="utf-8", errors="replace") as f:
        for line_no, line in enumerate(f, 1):
            parts = line.split()
            if not parts:
                continue
            try:
                if parts[0] == "v":
                    if len(parts) < 4:
                        raise ValueError("a vertex needs x, y and z")
                    points.append([float(x) for x in parts[1:4]])
                elif parts[0] == "f":
                    idx = [int(p.split("/")[0]) for p in parts[1:]]
                    # 1-based; negative indices count back from the latest vertex; an index
                    # beyond any vertex (even 2^70) is caught when the faces are checked
                    faces.append([min(i - 1, 1 << 62) if i > 0 else max(len(points) + i, -1) for i in idx])
            except (ValueError, IndexError):
                raise UserError(f"{path}: line {line_no}: cannot read {parts[0]!r} record") from None
    return np.array(points, float).reshape(-1, 3), _triangulate(faces)


_PLY_TYPES = {"char": "b", "int8": "b", "uchar": "B", "uint8": "B", "short": "h", "int16": "h",
              "ushort": "H", "uint16": "H", "int": "i", "int32": "i", "uint": "I", "uint32": "I",
              "float": "f", "float32": "f", "double": "d", "float64": "d"}


def read_ply(path: Path):
    """ASCII and binary PLY: vertex x, y, z and face vertex lists; other elements skipped."""
    try:
        return _read_ply(path)
    except (ValueError, TypeError, IndexError, struct.error, OverflowError) as err:
        # A header that names impossible types or ends early: the file, not the reader.
        raise UserError(f"{path}: cannot read the PLY file ({' '.join(str(err).split())[:60]})") from None


def _read_ply(path: Path):
    data = Path(path).read_bytes()
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise UserError(f"{path}: not a PLY file")
    header = data[:end].decode("ascii", "replace").splitlines()
    body = data[data.index(b"\n", end) + 1:]
    fmt, elements = None, []
    for line_no, line in enumerate(header[1:], 2):
        w = line.split()
        if not w or w[0] in ("comment", "obj_info"):
            continue
        try:
            if w[0] == "format":
                fmt = w[1]
            elif w[0] == "element":
                count = int(w[2])
                if count < 0:
                    raise ValueError
                elements.append((w[1], count, []))
            elif w[0] == "property" and elements:
                prop = tuple(w[1:])
                types = prop[1:3] if prop[0] == "list" else prop[:1]
                if len(prop) < (4 if prop[0] == "list" else 2) or any(k not in _PLY_TYPES for k in types):
                    raise ValueError
                elements[-1][2].append(prop)
        except (IndexError, ValueError):
            raise UserError(f"{path}: header line {line_no}: cannot read {' '.join(w)[:40]!r}") from None
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise UserError(f"{path}: unknown PLY format {fmt!r}")
    # Every row takes at least one token or byte: a count the file cannot hold is refused
    # before a loop over it starts.
    room = len(body)
    for name, count, props in elements:
        if props and count > room:
            raise UserError(f"{path}: element {name[:40]!r} claims {count} rows, more than the file holds")
    order = "<" if fmt == "binary_little_endian" else ">"
    points, faces = None, []
    tokens = body.decode("ascii", "replace").split() if fmt == "ascii" else None
    pos = 0

    def scalar(kind):
        nonlocal pos
        if tokens is not None:
            v = tokens[pos]
            pos += 1
            return float(v) if _PLY_TYPES[kind] in "fd" else int(float(v))
        code = order + _PLY_TYPES[kind]
        v = struct.unpack_from(code, body, pos)[0]
        pos += struct.calcsize(code)
        return v

    try:
        for name, count, props in elements:
            rows = []
            for _ in range(count):
                row = {}
                for p in props:
                    if p[0] == "list":
                        n = scalar(p[1])
                        if not (isinstance(n, int) and n >= 0):
                            raise ValueError("a list length must be a count")
                        items = [scalar(p[2]) for _ in range(n)]
                        if p[3] in ("vertex_indices", "vertex_index"):
                            if any(float(i) != int(i) for i in items):
                                raise ValueError("a vertex index must be an integer")
                            items = [int(i) for i in items]
                        row[p[3]] = items
                    else:
                        row[p[1]] = scalar(p[0])
                rows.append(row)
            if name == "vertex":
                points = np.array([[r["x"], r["y"], r["z"]] for r in rows], float)
            elif name == "face":
                key = "vertex_indices" if rows and "vertex_indices" in rows[0] else "vertex_index"
                faces = [r[key] for r in rows]
    except (IndexError, KeyError, struct.error, ValueError, OverflowError):
        raise UserError(f"{path}: truncated or malformed PLY data") from None
    if points is None:
        raise UserError(f"{path}: no vertex element")
    return points.reshape(-1, 3), _triangulate(faces)


def read_mesh(path) -> tuple[np.ndarray, np.ndarray]:
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".obj":
        points, tris = read_obj(path)
    elif suffix == ".ply":
        points, tris = read_ply(path)
    else:
        raise UserError(f"{path}: unknown mesh format (use .obj or .ply)")
    if len(points) < 3 or len(tris) == 0:
        raise UserError(f"{path}: no triangles")
    if tris.min() < 0 or tris.max() >= len(points):
        raise UserError(f"{path}: a face refers to a vertex that does not exist")
    if not np.all(np.isfinite(points)):
        raise UserError(f"{path}: vertex coordinates are not all finite")
    if np.abs(points).max() > MAX_COORDINATE:
        # OpenVDB takes float32 points (1e39 overflows and the level set never ends), and
        # extents of 1e300 overflow in numpy
        raise UserError(f"{path}: vertex coordinates must be at most {MAX_COORDINATE:g} in magnitude")
    return points, tris


def check_encloses_volume(points: np.ndarray, triangles: np.ndarray, path) -> None:
    """A fog volume needs an inside: a line, a flat sheet or repeated-index faces enclose
    none (|Σ p0 · (p1 × p2)| / 6, after the holes are capped), and gave a grid of a line or
    a sheet of voxels without a word."""
    p = np.asarray(points, np.float64)
    t = np.asarray(triangles, np.int64)
    volume = abs(float(np.einsum("ij,ij->i", p[t[:, 0]], np.cross(p[t[:, 1]], p[t[:, 2]])).sum())) / 6.0
    extent = float(np.max(np.ptp(p[np.unique(t)], axis=0)))
    if not volume > 1e-9 * extent ** 3:
        raise UserError(f"{path}: the mesh encloses no volume (a line, a flat sheet or degenerate faces)")


def close_holes(points: np.ndarray, triangles: np.ndarray):
    """Cap every boundary loop (edges used by one triangle) with a fan from the loop's
    centroid: a level set needs a closed surface, and scanned meshes such as the Stanford
    bunny have holes in their base. Returns (points, triangles, number of holes)."""
    t = np.asarray(triangles, np.int64)
    directed = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    undirected = np.sort(directed, axis=1)
    _, inverse, counts = np.unique(undirected, axis=0, return_inverse=True, return_counts=True)
    boundary = directed[counts[inverse.ravel()] == 1]
    if len(boundary) == 0:
        return points, t, 0
    following = {}
    for a, b in boundary:
        following.setdefault(int(a), []).append(int(b))
    new_points, new_tris, holes = [points], [t], 0
    used = set()
    for a0, b0 in boundary:
        a0, b0 = int(a0), int(b0)
        if (a0, b0) in used:
            continue
        loop, a, b = [], a0, b0
        while (a, b) not in used:
            used.add((a, b))
            loop.append(a)
            nxt = [c for c in following.get(b, []) if (b, c) not in used]
            if not nxt:
                break
            a, b = b, nxt[0]
        if len(loop) < 3:
            continue
        centre = len(points) + holes
        new_points.append(points[loop].mean(axis=0, keepdims=True))
        ring = np.array(loop + [loop[0]])
        # reversed edge order: the cap is oriented like the triangles around it
        new_tris.append(np.stack([ring[1:], ring[:-1], np.full(len(loop), centre)], axis=1))
        holes += 1
    return np.concatenate(new_points), np.concatenate(new_tris), holes


# --- grids -----------------------------------------------------------------------------

def _dense(grid):
    lo, hi = (np.array(c, np.int64) for c in grid.evalActiveVoxelBoundingBox())
    shape = hi - lo + 1
    if int(np.prod(shape)) > MAX_DENSE_VOXELS:
        raise UserError(f"the grid spans {tuple(shape)} voxels: use a larger --voxel-size")
    values = np.zeros(tuple(int(n) for n in shape), np.float32)
    grid.copyToArray(values, ijk=tuple(int(c) for c in lo))
    return values, lo


def density_grid(values: np.ndarray, origin_ijk, transform, name: str):
    import pyopenvdb as vdb
    grid = vdb.FloatGrid(0.0)
    grid.copyFromArray(np.ascontiguousarray(values, np.float32), ijk=tuple(int(c) for c in origin_ijk),
                       tolerance=0.0)
    grid.transform = transform
    grid.name = name
    grid.gridClass = vdb.GridClass.FOG_VOLUME
    return grid


# The largest dense grid make-vdb and make-cloud build: 256³ voxels, 64 MiB of float32 and,
# with the float64 temporaries of the noise and the fog, about 1.5 GiB of working memory.
MAX_GRID_VOXELS = 256 ** 3
FLOAT32_MAX = float(np.finfo(np.float32).max)


def check_grid_size(counts, key: str) -> None:
    """Refuse, before allocating, a dense grid of more than MAX_GRID_VOXELS voxels."""
    voxels = 1
    for n in counts:
        voxels *= max(int(n), 1)
    if voxels > MAX_GRID_VOXELS:
        dims = " x ".join(str(int(n)) for n in counts)
        raise UserError(f"{key}: the grid would be {dims} = {voxels:.3g} voxels, more than the "
                        f"{MAX_GRID_VOXELS:.3g} ({round(MAX_GRID_VOXELS ** (1 / 3))}³) allowed")


def check_density(density: float) -> None:
    if not 0.0 <= density <= FLOAT32_MAX:
        raise UserError(f"--density: must be between 0 and {FLOAT32_MAX:.4g} (a grid holds float32; "
                        f"got {density:g})")


def mesh_to_fog(points: np.ndarray, triangles: np.ndarray, voxel_size: float,
                density: float = 1.0, half_width: float = 3.0, name: str = "density"):
    """A fog-volume FloatGrid of the closed mesh: `density` inside, 0 outside."""
    import pyopenvdb as vdb
    check_density(density)
    extent = np.ptp(np.asarray(points, np.float64), axis=0) / float(voxel_size) + 2.0 * half_width + 2.0
    check_grid_size(np.ceil(extent), "--voxel-size")
    try:
        transform = vdb.createLinearTransform(voxelSize=float(voxel_size))
    except ArithmeticError:     # OpenVDB takes a tiny scale for zero
        raise UserError(f"--voxel-size: {voxel_size:g} is too small for OpenVDB; scale the mesh up") from None
    sdf = vdb.FloatGrid.createLevelSetFromPolygons(
        np.ascontiguousarray(points, np.float32), triangles=np.ascontiguousarray(triangles, np.int32),
        transform=transform, halfWidth=float(half_width))
    if sdf.activeVoxelCount() == 0:
        raise UserError("the mesh gave an empty level set (is --voxel-size far larger than the mesh?)")
    phi, lo = _dense(sdf)
    fog = np.clip(0.5 - phi / np.float32(voxel_size), 0.0, 1.0) * np.float32(density)
    return density_grid(fog.astype(np.float32), lo, transform, name)


def _smooth_noise(rng, shape, cells: int) -> np.ndarray:
    """Value noise: random values on a periodic lattice of `cells`³, cubic-spline
    interpolated to `shape` (scipy.ndimage.map_coordinates), zero mean, unit-ish range."""
    from scipy import ndimage
    lattice = rng.uniform(-1.0, 1.0, (cells, cells, cells))
    coords = np.meshgrid(*[np.arange(n) * cells / n for n in shape], indexing="ij")
    return ndimage.map_coordinates(lattice, coords, order=3, mode="grid-wrap")


def cloud_first_index(resolution: int) -> int:
    return -(resolution // 2)


def cloud_values(resolution: int = 48, seed: int = 1) -> np.ndarray:
    """A smooth, lumpy cloud in [0, 1] filling about a ball of radius 0.8 of the cube
    [-1, 1]³ sampled at `resolution`³ voxel centres: fractal value noise (3 octaves)
    displacing a radial falloff, through a smoothstep."""
    check_grid_size((resolution,) * 3, "--resolution")
    rng = np.random.default_rng(seed)
    shape = (resolution,) * 3
    noise = sum(_smooth_noise(rng, shape, cells) * amp
                for cells, amp in ((4, 0.5), (8, 0.25), (16, 0.125)))
    axis = (np.arange(resolution) + cloud_first_index(resolution) + 0.5) * (2.0 / resolution)
    x, y, z = np.meshgrid(axis, axis, axis, indexing="ij")
    r = np.sqrt(x * x + y * y + z * z)
    field = (0.75 - r) / 0.3 + 1.2 * noise
    t = np.clip(field, 0.0, 1.0)
    return (t * t * (3.0 - 2.0 * t)).astype(np.float32)


def cloud_grid(resolution: int = 48, seed: int = 1, density: float = 1.0, name: str = "density"):
    """The cloud as a grid spanning world [-1, 1]³ (voxel size 2 / resolution), centred
    on the origin: place it with a render config's transform."""
    import pyopenvdb as vdb
    check_density(density)
    voxel = 2.0 / resolution
    transform = vdb.createLinearTransform(voxelSize=voxel)
    # Voxel i (from cloud_first_index) is centred at world (i + 1/2) · voxel.
    transform.translate((0.5 * voxel, 0.5 * voxel, 0.5 * voxel))
    values = cloud_values(resolution, seed) * np.float32(density)
    return density_grid(values, (cloud_first_index(resolution),) * 3, transform, name)


def write_grid(path, grid) -> None:
    """Write one grid to a .vdb file atomically (temporary name, then rename)."""
    import pyopenvdb as vdb
    from fpi_cl.io.output import write_atomic_with
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise UserError(f"{path}: directory {parent} does not exist")
    def write_and_verify(tmp: str) -> None:
        # OpenVDB reports no error when the disk fills: read the file back before it
        # replaces anything, so a short write is an error, not a zero-byte "success".
        vdb.write(tmp, grids=[grid])
        try:
            back = vdb.readAll(tmp)[0]
            ok = len(back) == 1 and back[0].activeVoxelCount() == grid.activeVoxelCount()
        except Exception:       # OpenVDB raises its own C++ exception types
            ok = False
        if not ok:
            raise UserError(f"{path}: the written grid does not read back (is the disk full?)")
    write_atomic_with(path, write_and_verify, suffix=".vdb")


# --- reading: the file's layout, before OpenVDB sees it -----------------------------------
VDB_MAGIC = 0x56444220
VDB_OLDEST_WITH_OFFSETS = 212      # file versions from here store each grid's byte range


def check_vdb_layout(path: Path, where: str) -> None:
    """Refuse a truncated or mangled .vdb file from its header and grid descriptors alone.

    OpenVDB reads lengths from a short file as if they were data and allocates gigabytes
    before it fails, so the byte ranges are checked here first: the header (magic, version,
    UUID, file metadata), then per grid its name, type and the three offsets (grid, block,
    end), which must lie in order inside the file; the next descriptor starts at the end
    offset. Files without offsets (versions before 212) are left to OpenVDB."""
    with open(path, "rb") as f:
        _check_vdb_layout(f, Path(path).stat().st_size, path, where)


def _check_vdb_layout(f, size: int, path, where: str) -> None:
    pos = 0

    def bad(what: str) -> UserError:
        return UserError(f"{where}.file: {path} is not a readable OpenVDB file ({what})")

    def take(count: int, what: str) -> bytes:
        nonlocal pos
        if count < 0 or pos + count > size:
            raise bad(f"truncated: {what} runs past its {size} bytes")
        if count > 1 << 20:
            raise bad(f"a {what} of {count} bytes")
        f.seek(pos)
        pos += count
        return f.read(count)

    def number(fmt: str, what: str) -> int:
        return struct.unpack("<" + fmt, take(struct.calcsize(fmt), what))[0]

    def text(what: str) -> bytes:
        return take(number("i", what), what)

    if size < 8 or number("q", "the header") != VDB_MAGIC:
        raise bad("no OpenVDB header")
    version = number("I", "the header")
    if version < VDB_OLDEST_WITH_OFFSETS:
        return
    number("I", "the header")
    number("I", "the header")                   # library major and minor version
    has_offsets = take(1, "the header")[0]
    take(36, "the header")                      # UUID
    for _ in range(number("i", "the file metadata")):
        text("the file metadata")               # name
        text("the file metadata")               # type
        text("the file metadata")               # value
    if not has_offsets:
        return
    grids = number("i", "the grid count")
    if grids < 0:
        raise bad(f"a grid count of {grids}")
    for i in range(grids):
        name = text(f"grid {i}'s name").decode("utf-8", "replace")[:40]
        text(f"grid {name!r}'s type")
        text(f"grid {name!r}'s instance parent")
        start, block, end = (number("q", f"grid {name!r}'s offsets") for _ in range(3))
        if not pos <= start <= block <= end:
            raise bad(f"grid {name!r}'s offsets {start}, {block}, {end} are out of order")
        if end > size:
            raise bad(f"truncated: grid {name!r} ends at byte {end}, the file has {size}")
        pos = end


def default_voxel_size(points: np.ndarray) -> float:
    extent = float(np.max(points.max(axis=0) - points.min(axis=0)))
    if not extent > 0.0:
        raise UserError("the mesh has no extent")
    return extent / DEFAULT_VOXELS_ACROSS


def grid_summary(grid) -> str:
    lo, hi = grid.evalActiveVoxelBoundingBox()
    dims = tuple(h - l + 1 for l, h in zip(lo, hi))
    wlo = grid.transform.indexToWorld(lo)
    whi = grid.transform.indexToWorld(hi)
    vmin, vmax = grid.evalMinMax()
    box = ", ".join(f"{a:.4g}..{b:.4g}" for a, b in zip(wlo, whi))
    return (f"grid {grid.name!r}: {grid.activeVoxelCount():,} active voxels in {dims[0]}x{dims[1]}x"
            f"{dims[2]}, voxel size {grid.transform.voxelSize()[0]:.4g}, world box ({box}), "
            f"density {vmin:.3g}..{vmax:.3g}")
