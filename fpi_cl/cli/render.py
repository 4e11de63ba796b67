"""`fpi-cl render`, `make-vdb`, `make-cloud`: renders of volumes and the grids they use
(docs/method.md §6)."""
from __future__ import annotations

import math

import click

from fpi_cl.config.solve import MAX_PATHS
from fpi_cl.cli.common import (EXIT_INTERRUPTED, Count, LazyProgress, devices_option,
                               out_dir_option, scheduler_option, seed_option, set_option)
from fpi_cl.errors import UserError


def _positive_float(ctx, param, value):
    if value is not None and not (math.isfinite(value) and value > 0):
        raise click.BadParameter(f"must be a positive number (got {value})")
    return value


def _nonnegative_float(ctx, param, value):
    if value is not None and not (math.isfinite(value) and value >= 0):
        raise click.BadParameter(f"must be a number >= 0 (got {value})")
    return value


def _grid_name(ctx, param, value):
    # what a render config's `grid:` accepts: a name it can give back
    if not value or len(value) > 100 or any(ord(c) < 32 for c in value):
        raise click.BadParameter("must be a name of 1 to 100 characters without control characters")
    return value


@click.command("render")
@click.argument("configs", nargs=-1, required=True, metavar="CONFIG...")
@devices_option
@scheduler_option
@out_dir_option("renders", "Directory for NAME.exr, NAME.png, NAME_error.exr, NAME.json (made if missing).")
@click.option("--paths-per-pixel", type=Count(2, MAX_PATHS), help="Paths per pixel, at least 2 (overrides the configs).")
@seed_option("configs")
@click.option("--time-limit", type=float, callback=_positive_float, metavar="SECONDS",
              help="Stop each render after the pass that would end past this many seconds "
                   "(at least one pass) and write the passes done.")
@set_option
@click.pass_context
def render_command(ctx, configs, device_spec, scheduler, out_dir, paths_per_pixel, seed, time_limit,
                   settings):
    """Render the scenes of the YAML CONFIGs: a beam emitter, an image-plane receiver and
    volumes (spheres, OpenVDB grids). Every config is checked before the first render
    starts. Samples are added to every pixel in passes: Ctrl-C keeps the renders that
    finished and writes the one in progress from its passes done (marked `interrupted` in
    NAME.json)."""
    from fpi_cl.device.opencl import open_device
    import numpy as np

    from fpi_cl.render.renderer import check_device_memory, prepare_scene, render_scene

    scenes = [prepare_scene(path, paths_per_pixel, seed, settings) for path in configs]
    names = {}
    for sc in scenes:
        other = names.setdefault(sc.config.output.name, sc.source)
        if other != sc.source:
            raise UserError(f"{sc.source}: output.name: '{sc.config.output.name}' is also the "
                            f"output of {other}")
    from fpi_cl.io.images import RENDER_SET_SUFFIXES
    from fpi_cl.io.output import prepare_out_dir
    out = prepare_out_dir(out_dir)
    for sc in scenes:      # a folder where one of a set's files goes: refused before rendering
        for suffix in RENDER_SET_SUFFIXES:
            target = out / f"{sc.config.output.name}{suffix}"
            if target.is_dir():
                raise UserError(f"{sc.source}: output.name: {target} is a directory")
    from fpi_cl.distributed import open_pool, render_scene as pool_render_scene
    pool = open_pool(device_spec, scheduler)     # None: one device, as before
    if pool is not None:
        ctx.call_on_close(pool.close)
        # Workers' devices are checked as they build; a device list is one kind: its first.
        dev = pool.devices[0] if pool.in_process else None
    else:
        dev = open_device(device_spec)
    for sc in scenes if dev is not None else ():   # every scene must fit before the first renders
        try:
            check_device_memory(sc.media, dev, np.float64 if sc.config.precision == "double" else np.float32)
        except UserError as err:
            raise UserError(f"{sc.source}: {err}") from None
    done = 0
    for sc in scenes:
        cols, rows = sc.config.receiver.pixels
        progress = LazyProgress(cols * rows * sc.config.paths_per_pixel,
                                f"rendering {sc.config.output.name}")
        try:
            files, line, result = (pool_render_scene(sc, pool, out, progress, time_limit) if pool
                                   else render_scene(sc, dev, out, progress, time_limit))
        except KeyboardInterrupt:
            progress.close()
            click.echo(f"interrupted: {done} of {len(scenes)} renders finished"
                       + (f" (in {out})" if done else "")
                       + f"; nothing was written for {sc.config.output.name} (no pass had finished)",
                       err=True)
            ctx.exit(EXIT_INTERRUPTED)
        finally:
            progress.close()
        passes = result.extra["passes"]
        cut = (f" (cut short by the time limit: {passes['done']} of {passes['planned']} passes)"
               if result.extra["interrupted"] == "time limit" else "")
        click.echo(f"{files['png']}: {line}{cut}")
        if result.extra["interrupted"] == "ctrl-c":
            click.echo(f"interrupted: {done} of {len(scenes)} renders finished; "
                       f"{sc.config.output.name} written from {passes['done']} of "
                       f"{passes['planned']} passes (in {out})", err=True)
            ctx.exit(EXIT_INTERRUPTED)
        done += 1
    click.echo(f"images in {out}/ (NAME.png: log value; NAME.exr: linear value; "
               f"NAME_error.exr: relative standard error; NAME.json: details)")


@click.command("make-vdb")
@click.argument("mesh", metavar="MESH.obj|.ply")
@click.argument("out", metavar="OUT.vdb")
@click.option("--voxel-size", type=float, callback=_positive_float,
              help="Voxel edge in the mesh's units (default: its longest side / 64).")
@click.option("--density", type=float, default=1.0, show_default=True, callback=_nonnegative_float,
              help="Density inside the mesh.")
@click.option("--grid", "grid_name", default="density", show_default=True, callback=_grid_name,
              help="Grid name.")
@click.option("--half-width", type=float, default=3.0, show_default=True, callback=_positive_float,
              help="Narrow band of the level set, in voxels.")
def make_vdb(mesh, out, voxel_size, density, grid_name, half_width):
    """Turn a closed triangle mesh into a fog-volume density grid (OpenVDB level set from
    polygons, then fog volume); holes in the mesh are capped first."""
    from fpi_cl.io import vdb as vdb
    from fpi_cl.io.output import check_writable
    out = check_writable(out, inputs=[mesh], key="OUT.vdb")      # before the work: not the mesh, a writable name
    points, triangles = vdb.read_mesh(mesh)
    points, triangles, holes = vdb.close_holes(points, triangles)
    vdb.check_encloses_volume(points, triangles, mesh)
    size = voxel_size or vdb.default_voxel_size(points)
    grid = vdb.mesh_to_fog(points, triangles, size, density, half_width, grid_name)
    vdb.write_grid(out, grid)
    capped = f"; capped {holes} hole{'s' * (holes != 1)}" if holes else ""
    click.echo(f"wrote {out}: {vdb.grid_summary(grid)}{capped}")


@click.command("make-cloud")
@click.argument("out", metavar="OUT.vdb")
@click.option("--resolution", type=Count(4, 256), default=48, show_default=True,
              help="Voxels along each axis.")
@click.option("--seed", type=Count(0, 2 ** 63 - 1), default=1, show_default=True,
              help="Noise seed.")
@click.option("--density", type=float, default=1.0, show_default=True, callback=_nonnegative_float,
              help="Peak density.")
@click.option("--grid", "grid_name", default="density", show_default=True, callback=_grid_name,
              help="Grid name.")
def make_cloud(out, resolution, seed, density, grid_name):
    """Write a procedural noise cloud (density in [0, 1] × --density, spanning [-1, 1]³;
    place it with a render config's transform)."""
    from fpi_cl.io import vdb as vdb
    from fpi_cl.io.output import check_writable
    out = check_writable(out, key="OUT.vdb")
    grid = vdb.cloud_grid(resolution, seed, density, grid_name)
    vdb.write_grid(out, grid)
    click.echo(f"wrote {out}: {vdb.grid_summary(grid)}")


COMMANDS = [render_command, make_vdb, make_cloud]
