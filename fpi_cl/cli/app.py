"""The `fpi-cl` command (docs/method.md §7): devices, solve, bench.

Bad input of any kind (config, flags, files, devices) ends as one line on stderr,
"error: <message>", exit code 2, no traceback and no output file. Ctrl-C keeps what has
finished and exits 130. Anything else is a bug and keeps its traceback.
"""
from __future__ import annotations

import sys
import time

import click

from fpi_cl.errors import Interrupted, UserError

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130          # 128 + SIGINT, as shells report it
PROGRESS_DELAY = 2.0            # seconds before a progress bar appears (short runs stay quiet)
# click >= 8.2 raises this for a bare `fpi-cl`; older versions show the help themselves.
_NO_ARGS_IS_HELP = getattr(click.exceptions, "NoArgsIsHelpError", ())


def _error(message: str) -> None:
    # Keep it to one line whatever the message holds.
    click.echo("error: " + " ".join(str(message).split()), err=True)


class FpiGroup(click.Group):
    """Turns UserError and click's usage errors into one stderr line and exit 2."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode, **extra)
        try:
            code = super().main(args, prog_name or "fpi-cl", complete_var,
                                standalone_mode=False, **extra)
        except UserError as err:
            _error(err)
            sys.exit(EXIT_USAGE)
        except _NO_ARGS_IS_HELP as err:    # bare `fpi-cl`: show the help
            err.show()
            sys.exit(err.exit_code)
        except click.UsageError as err:
            hint = f" (see '{err.ctx.command_path} --help')" if err.ctx is not None else ""
            _error(err.format_message().rstrip(".") + hint)
            sys.exit(EXIT_USAGE)
        except click.ClickException as err:
            _error(err.format_message())
            sys.exit(err.exit_code)
        except click.Abort:
            # Ctrl-C outside the parts that handle it themselves.
            click.echo("interrupted", err=True)
            sys.exit(EXIT_INTERRUPTED)
        sys.exit(code if isinstance(code, int) else 0)


class Count(click.ParamType):
    """A positive integer that also takes 1e6 and 1_000_000."""
    name = "N"

    def __init__(self, minimum=1, maximum=None):
        self.minimum, self.maximum = minimum, maximum

    def convert(self, value, param, ctx):
        if isinstance(value, int) and not isinstance(value, bool):
            n = value
        else:
            text = str(value).strip().replace("_", "")
            try:
                n = int(text)
            except ValueError:
                try:
                    f = float(text)
                except ValueError:
                    f = None
                if f is None or not f.is_integer():
                    self.fail(f"{value!r} is not an integer", param, ctx)
                n = int(f)
        if n < self.minimum or (self.maximum is not None and n > self.maximum):
            top = f" and <= {self.maximum}" if self.maximum is not None else ""
            self.fail(f"must be >= {self.minimum}{top} (got {n})", param, ctx)
        return n


class LazyProgress:
    """Progress callback for solve: counts paths, and shows progress on stderr only once
    the run has lasted PROGRESS_DELAY seconds. A terminal gets a click progress bar; a
    log file (batch jobs) gets a plain line every LOG_EVERY seconds instead, as a bar
    cannot redraw there."""

    LOG_EVERY = 30.0

    def __init__(self, total: int, label: str):
        self.total, self.label = total, label
        self.start = time.time()
        self.done = 0
        self.bar = None
        self.last_log = self.start

    def __call__(self, n: int) -> None:
        self.done += n
        if self.bar is not None:
            self.bar.update(n)
            return
        now = time.time()
        if now - self.start < PROGRESS_DELAY:
            return
        if sys.stderr.isatty():
            self.bar = click.progressbar(length=self.total, label=self.label, file=sys.stderr,
                                         show_eta=True, show_percent=True)
            self.bar.__enter__()
            # Count the time before the bar appeared, or the first ETA is too short.
            self.bar.start = self.start
            self.bar.update(self.done)
        elif now - self.last_log >= self.LOG_EVERY:
            self.last_log = now
            click.echo(f"{self.label}: {100 * self.done / max(self.total, 1):.0f}% of "
                       f"{self.total:,} paths after {now - self.start:.0f} s", err=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.__exit__(None, None, None)
            self.bar = None


def _version() -> str:
    try:
        from importlib.metadata import version
        return version("fpi-cl")
    except Exception:       # running from a tree that is not installed
        return "unknown"


@click.group(cls=FpiGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(_version(), prog_name="fpi-cl")
def main():
    """Radiative transfer with the Feynman path integral formulation, on OpenCL devices."""


# --- devices --------------------------------------------------------------------------

def _device_type(cl, dev) -> str:
    for flag, name in ((cl.device_type.GPU, "GPU"), (cl.device_type.CPU, "CPU"),
                       (cl.device_type.ACCELERATOR, "accelerator")):
        if dev.type & flag:
            return name
    return cl.device_type.to_string(dev.type)


@main.command()
def devices():
    """List OpenCL platforms and devices, numbered for --device."""
    import pyopencl as cl

    from fpi_cl.device import opencl as devmod
    found = devmod.all_devices()
    if not found:
        raise UserError("no OpenCL device found (is an ICD such as pocl-opencl-icd installed?)")
    try:
        default = devmod.select_device(None)
    except UserError:
        default = None      # a bad PYOPENCL_CTX only matters to runs without --device
    rows = []
    for i, (plat, dev) in enumerate(found):
        rows.append((str(i) + ("*" if dev == default else ""), dev.name.strip(), plat.name.strip(),
                     _device_type(cl, dev), str(dev.max_compute_units),
                     f"{dev.global_mem_size / 2 ** 30:.1f} GiB",
                     "yes" if dev.double_fp_config else "no"))
    heads = ("#", "device", "platform", "type", "units", "memory", "double")
    widths = [max(len(h), *(len(r[k]) for r in rows)) for k, h in enumerate(heads)]
    click.echo("  ".join(h.ljust(w) for h, w in zip(heads, widths)).rstrip())
    for r in rows:
        click.echo("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
    if default is not None:
        click.echo("* used without --device (PYOPENCL_CTX, else the first GPU, else the first CPU)")


# --- solve ----------------------------------------------------------------------------

def _emit(text: str, out, what: str = "") -> None:
    from fpi_cl.io.output import write_atomic
    if out:
        write_atomic(out, text)
        if what:
            click.echo(f"wrote {what} to {out}", err=True)
    else:
        click.echo(text, nl=False)


@main.command()
@click.argument("config", metavar="CONFIG")
@click.option("--device", "device_spec", metavar="D",
              help="Index from `fpi-cl devices` or a name substring.")
@click.option("--paths", type=Count(1), help="Paths per boundary condition (overrides the config).")
@click.option("--seed", type=Count(0, 2 ** 64 - 1), help="Random seed (overrides the config).")
@click.option("--out", type=click.Path(dir_okay=False), metavar="FILE",
              help="Write the results to FILE (atomically) instead of stdout.")
@click.option("--format", "fmt", type=click.Choice(["table", "json", "csv"]), default="table",
              show_default=True)
@click.pass_context
def solve(ctx, config, device_spec, paths, seed, out, fmt):
    """Evaluate G_M for every boundary condition of the YAML CONFIG."""
    from fpi_cl.config.solve import load_solve_config, parse_solve_config
    from fpi_cl.device.opencl import open_device
    from fpi_cl.model.geometry import boundary_conditions
    from fpi_cl.io.output import check_writable, format_csv, format_json, format_table
    from fpi_cl.solvers.registry import solve as run_solve

    cfg = load_solve_config(config)
    updates = {k: v for k, v in (("paths", paths), ("seed", seed)) if v is not None}
    if updates:
        cfg = parse_solve_config({**cfg.model_dump(exclude_none=True), **updates}, str(config))
    if out:
        check_writable(out)
    swept = bool(cfg.sweep and cfg.sweep.receiver_angle_deg)
    n_bc = len(boundary_conditions(cfg))

    def render(results, dev):
        if fmt == "json":
            return format_json(results, swept)
        if fmt == "csv":
            return format_csv(results, swept)
        return format_table(results, cfg, dev.label if dev is not None else None)

    progress = LazyProgress(n_bc * cfg.paths, f"solving {n_bc} condition{'s' * (n_bc != 1)}")
    dev = None
    try:
        dev = open_device(device_spec)
        results = run_solve(cfg, device=dev, progress=progress)
    except (Interrupted, KeyboardInterrupt) as err:
        progress.close()
        finished = err.finished if isinstance(err, Interrupted) else []
        if finished:
            _emit(render(finished, dev), out)      # the note below says where
            click.echo(f"interrupted: {len(finished)} of {n_bc} conditions finished "
                       f"({'written to ' + str(out) if out else 'shown above'})", err=True)
        else:
            click.echo("interrupted before any condition finished: nothing written", err=True)
        ctx.exit(EXIT_INTERRUPTED)
    finally:
        progress.close()
    _emit(render(results, dev), out, f"{len(results)} results")


# --- bench ----------------------------------------------------------------------------

def _segment_list(ctx, param, value):
    if value is None:
        return None
    try:
        segs = tuple(int(s) for s in value.split(",") if s.strip())
    except ValueError:
        raise click.BadParameter(f"must be comma-separated integers, e.g. 6,18,66 (got {value!r})")
    if not segs or min(segs) < 4:
        raise click.BadParameter(f"needs integers >= 4 (M < 4 has no path space; got {value!r})")
    return segs


@main.command()
@click.option("--device", "device_spec", metavar="D",
              help="Index from `fpi-cl devices` or a name substring.")
@click.option("--segments", callback=_segment_list, metavar="M,M,...",
              help="Segment counts to time, e.g. 6,18,66 (default 6,18,66,258).")
@click.option("--paths", type=Count(1), help="Paths per measurement.")
@click.option("--precision", type=click.Choice(["float", "double", "both"]), default=None,
              help="Path geometry precision (default both).")
@click.option("--format", "fmt", type=click.Choice(["table", "json"]), default="table",
              show_default=True)
@click.pass_context
def bench(ctx, device_spec, segments, paths, precision, fmt):
    """Measure solver throughput (paths/s) per segment count and precision."""
    from fpi_cl.studies import bench as benchmod
    from fpi_cl.io.output import format_rows_json, format_rows_table

    kwargs = {"device": device_spec, "paths": paths,
              "echo": lambda msg="": click.echo(msg, err=True)}   # notes: stdout stays data
    if segments is not None:
        kwargs["segments"] = segments
    if precision is not None:
        kwargs["precisions"] = ("float", "double") if precision == "both" else (precision,)
    try:
        rows = benchmod.run(**kwargs)
    except (Interrupted, KeyboardInterrupt) as err:
        rows = list(err.finished) if isinstance(err, Interrupted) else []
        if rows:
            click.echo(format_rows_json(rows) if fmt == "json" else format_rows_table(rows), nl=False)
        click.echo(f"interrupted: {len(rows)} measurements finished", err=True)
        ctx.exit(EXIT_INTERRUPTED)
    click.echo(format_rows_json(rows) if fmt == "json" else format_rows_table(rows), nl=False)


# --- validate -------------------------------------------------------------------------

def _count_list(ctx, param, value):
    if value is None:
        return None
    counts = []
    for part in value.split(","):
        if part.strip():
            counts.append(Count(1).convert(part.strip(), param, ctx))
    if not counts:
        raise click.BadParameter(f"must be comma-separated path counts, e.g. 1e6,1e7 (got {value!r})")
    return counts


@main.command()
@click.argument("configs", nargs=-1, required=True, metavar="CONFIG...")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default="out/validation",
              show_default=True, metavar="DIR",
              help="Folder for validation.md, validation.json, csv/ and the figures.")
@click.option("--device", "device_spec", metavar="D",
              help="Index from `fpi-cl devices` or a name substring.")
@click.option("--paths", type=Count(1), help="Samples per cell and Monte Carlo method (overrides the configs).")
@click.option("--seed", type=Count(0, 2 ** 64 - 1), help="Random seed (overrides the configs).")
@click.option("--convergence-paths", callback=_count_list, metavar="N,N,...",
              help="Path counts of the convergence study (overrides the configs), e.g. 1e5,1e6,1e7.")
@click.option("--full", is_flag=True, help="Add the convergence study's `full` counts (1e9 for m66.yaml).")
@click.pass_context
def validate(ctx, configs, out_dir, device_spec, paths, seed, convergence_paths, full):
    """Run validation studies (configs/validation/*.yaml) and write a report comparing
    quadrature, angle integration and path generation, with CSV tables and plots."""
    from fpi_cl import __version__
    from fpi_cl.device.opencl import open_device
    from fpi_cl.studies.validation.study import run_study, total_paths
    from fpi_cl.config.validation import load_validation_config, with_overrides
    from fpi_cl.studies.validation.output import prepare_dir, write_outputs

    cfgs = []
    for path in configs:
        cfg = load_validation_config(path)
        # --convergence-paths applies to the configs that have a convergence study.
        conv = convergence_paths if cfg.convergence is not None or len(configs) == 1 else None
        cfgs.append((str(path), with_overrides(cfg, str(path), paths, seed, conv)))
    if convergence_paths and not any(c.convergence for _, c in cfgs):
        raise UserError("--convergence-paths: no config has a convergence study")
    names = [c.name for _, c in cfgs]
    if len(set(names)) != len(names):
        raise UserError(f"validate: two configs share the name {sorted({n for n in names if names.count(n) > 1})[0]!r}")
    prepare_dir(out_dir)
    import_plots_check()
    flags = [f"--out {out_dir}"]
    flags += [f"--paths {paths}"] if paths else []
    flags += [f"--seed {seed}"] if seed is not None else []
    flags += [f"--convergence-paths {','.join(str(n) for n in convergence_paths)}"] if convergence_paths else []
    flags += ["--full"] if full else []
    command = " ".join(["fpi-cl validate", *configs, *flags])
    total = sum(total_paths(c, full) for _, c in cfgs)
    progress = LazyProgress(total, f"validating {len(cfgs)} config{'s' * (len(cfgs) != 1)}")
    echo = lambda msg: (progress.close(), click.echo(msg, err=True))   # noqa: E731
    studies = []
    try:
        dev = open_device(device_spec)
        for source, cfg in cfgs:
            study = run_study(cfg, source, dev, full, progress, echo)
            studies.append(study)
            if study.interrupted:
                break
    finally:
        progress.close()
    write_outputs(studies, out_dir, command, __version__, echo=lambda m: click.echo(m, err=True))
    from fpi_cl.studies.validation.report import summary_text
    for study in studies:
        for line in summary_text(study):
            click.echo(line)
    if studies and studies[-1].interrupted:
        click.echo("interrupted: the report shows the runs that finished", err=True)
        ctx.exit(EXIT_INTERRUPTED)


def import_plots_check():
    """Fail before the runs, not after them, when matplotlib is missing."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise UserError("validate: plots need matplotlib (pip install matplotlib, or make setup)") from None


# --- perturbation diagnostics (appendix C) and the coiling study ---------------------

def _perturb_config(config, seed):
    from fpi_cl.config.solve import load_solve_config, parse_solve_config
    cfg = load_solve_config(config)
    if seed is not None:
        cfg = parse_solve_config({**cfg.model_dump(exclude_none=True), "seed": seed}, str(config))
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise UserError("plots need matplotlib (pip install matplotlib, or make setup)") from None
    return cfg


@main.command("perturb-diagnostics")
@click.argument("config", metavar="CONFIG")
@click.option("--out", "out_dir", default="out/perturbation", show_default=True, metavar="DIR",
              help="Folder for the PNG plots, CSV tables and summary.json.")
@click.option("--device", "device_spec", metavar="D",
              help="Index from `fpi-cl devices` or a name substring.")
@click.option("--seed", type=Count(0, 2 ** 64 - 1), help="Random seed (overrides the config).")
@click.option("--quick", is_flag=True, help="Tiny sizes (seconds): a smoke test of the pipeline.")
@click.pass_context
def perturb_diagnostics(ctx, config, out_dir, device_spec, seed, quick):
    """Appendix C of the perturbation solver on the C.3 environment: C.1 slice-weight
    histograms, C.2 running average, C.3 tangent distributions against the exact law,
    and the autocorrelation time of log W. M, weights, precision and the chain block come
    from CONFIG; positions, directions and sigma_a are those of C.3."""
    from fpi_cl.device.opencl import open_device
    from fpi_cl.studies.perturbation import QUICK, Sizes, c3_overrides, run_diagnostics

    cfg = _perturb_config(config, seed)
    from fpi_cl.io.output import prepare_out_dir
    out = prepare_out_dir(out_dir)
    for note in c3_overrides(cfg):
        click.echo(f"note: C.3 environment: {note}", err=True)
    dev = open_device(device_spec)
    try:
        summary = run_diagnostics(cfg, dev, out, QUICK if quick else Sizes(),
                                  echo=lambda m: click.echo(m, err=True))
    except KeyboardInterrupt:
        click.echo("interrupted: files already written are complete, the rest are missing", err=True)
        ctx.exit(EXIT_INTERRUPTED)
    chi = ", ".join(f"S={s}: p={v['p_value']:.3g}" for s, v in summary["c3"].items() if "p_value" in v)
    click.echo(f"wrote {out}/: c1_slice_histograms, c2_running_average, c3_e0_distribution, "
               f"autocorrelation (.png, .csv), summary.json", err=True)
    click.echo(f"tau_int(log W) = {summary['autocorrelation']['tau_int_log_w']:.4g} states; "
               f"C.3 chi2 {chi}")


@main.command("perturb-coiling")
@click.argument("config", metavar="CONFIG")
@click.option("--out", "out_dir", default="out/perturbation", show_default=True, metavar="DIR",
              help="Folder for coiling.csv, coiling.json and coiling.png.")
@click.option("--device", "device_spec", metavar="D",
              help="Index from `fpi-cl devices` or a name substring.")
@click.option("--segments", callback=_segment_list, metavar="M,M,...",
              help="Segment counts (default 18,66).")
@click.option("--precision", type=click.Choice(["float", "double", "both"]), default="both",
              show_default=True)
@click.option("--max-paths", type=Count(1000), default=10 ** 8, show_default=True,
              help="Largest chain path count; checkpoints at 1, 3, 10, 30, ... x 1e6 up to it.")
@click.option("--generation-max-paths", type=Count(1000),
              help="Largest generation path count, decades from 1e6 (default --max-paths).")
@click.option("--chains", type=Count(1), default=256, show_default=True)
@click.option("--annealing/--no-annealing", default=True, show_default=True,
              help="Add the annealed-importance-sampling reference (minutes at M = 66).")
@click.option("--seed", type=Count(0, 2 ** 64 - 1), help="Random seed (overrides the config).")
@click.pass_context
def perturb_coiling(ctx, config, out_dir, device_spec, segments, precision, max_paths,
                    generation_max_paths, chains, annealing, seed):
    """Does the perturbation solver 'coil' (dissertation §4.2.3)? Chain estimates against
    generation (measure) as the path count grows, in float and double, with and without
    re-projection, and from one smooth seed without burn-in, on the C.3 environment;
    beside them an annealed-importance-sampling estimate that follows the weight."""
    from fpi_cl.device.opencl import open_device
    from fpi_cl.studies.perturbation import coiling_study

    cfg = _perturb_config(config, seed)
    from fpi_cl.io.output import prepare_out_dir
    out = prepare_out_dir(out_dir)
    checkpoints = [n for n in (10 ** 6, 3 * 10 ** 6, 10 ** 7, 3 * 10 ** 7, 10 ** 8, 3 * 10 ** 8, 10 ** 9)
                   if n <= max_paths] or [max_paths]
    gen_max = generation_max_paths or max_paths
    gen_checkpoints = [n for n in (10 ** 6, 10 ** 7, 10 ** 8, 10 ** 9) if n <= gen_max] or [gen_max]
    precisions = ("float", "double") if precision == "both" else (precision,)
    stem = "coiling" + (f"_{precisions[0]}" if len(precisions) == 1 else "")
    dev = open_device(device_spec)
    try:
        coiling_study(cfg, dev, out, segments or (18, 66), precisions, checkpoints, chains,
                      gen_checkpoints, annealing, echo=lambda m: click.echo(m, err=True))
    except KeyboardInterrupt:
        click.echo(f"interrupted: {out}/{stem}.csv holds the rows that finished", err=True)
        ctx.exit(EXIT_INTERRUPTED)
    click.echo(f"wrote {out}/{stem}.csv, {stem}.json, {stem}.png", err=True)



# --- render, make-vdb, make-cloud (docs/method.md §6) --------------------------------------------

def _positive_float(ctx, param, value):
    import math as _math
    if value is not None and not (_math.isfinite(value) and value > 0):
        raise click.BadParameter(f"must be a positive number (got {value})")
    return value


def _nonnegative_float(ctx, param, value):
    import math as _math
    if value is not None and not (_math.isfinite(value) and value >= 0):
        raise click.BadParameter(f"must be a number >= 0 (got {value})")
    return value


@main.command("render")
@click.argument("configs", nargs=-1, required=True, metavar="CONFIG...")
@click.option("--device", "device_spec", metavar="D",
              help="Index from `fpi-cl devices` or a name substring.")
@click.option("--out", "out_dir", default="renders", show_default=True, metavar="DIR",
              help="Directory for NAME.exr, NAME.png, NAME_error.exr, NAME.json (made if missing).")
@click.option("--paths-per-pixel", type=Count(1), help="Paths per pixel (overrides the configs).")
@click.option("--seed", type=Count(0, 2 ** 64 - 1), help="Random seed (overrides the configs).")
@click.pass_context
def render_command(ctx, configs, device_spec, out_dir, paths_per_pixel, seed):
    """Render the scenes of the YAML CONFIGs: a beam emitter, an image-plane receiver and
    volumes (spheres, OpenVDB grids). Every config is checked before the first render
    starts; Ctrl-C keeps the renders that finished."""
    from fpi_cl.device.opencl import open_device
    from fpi_cl.render.renderer import prepare_scene, render_scene

    scenes = [prepare_scene(path, paths_per_pixel, seed) for path in configs]
    names = {}
    for sc in scenes:
        other = names.setdefault(sc.config.output.name, sc.source)
        if other != sc.source:
            raise UserError(f"{sc.source}: output.name: '{sc.config.output.name}' is also the "
                            f"output of {other}")
    from fpi_cl.io.output import prepare_out_dir
    out = prepare_out_dir(out_dir)
    dev = open_device(device_spec)
    done = 0
    for sc in scenes:
        cols, rows = sc.config.receiver.pixels
        progress = LazyProgress(cols * rows * sc.config.paths_per_pixel,
                                f"rendering {sc.config.output.name}")
        try:
            files, line = render_scene(sc, dev, out, progress)
        except KeyboardInterrupt:
            progress.close()
            click.echo(f"interrupted: {done} of {len(scenes)} renders finished"
                       + (f" (in {out})" if done else "")
                       + f"; nothing was written for {sc.config.output.name}", err=True)
            ctx.exit(EXIT_INTERRUPTED)
        finally:
            progress.close()
        done += 1
        click.echo(f"{files['png']}: {line}")
    click.echo(f"images in {out}/ (NAME.png: log value; NAME.exr: linear value; "
               f"NAME_error.exr: relative standard error; NAME.json: details)")


@main.command("make-vdb")
@click.argument("mesh", metavar="MESH.obj|.ply")
@click.argument("out", metavar="OUT.vdb")
@click.option("--voxel-size", type=float, callback=_positive_float,
              help="Voxel edge in the mesh's units (default: its longest side / 64).")
@click.option("--density", type=float, default=1.0, show_default=True, callback=_nonnegative_float,
              help="Density inside the mesh.")
@click.option("--grid", "grid_name", default="density", show_default=True, help="Grid name.")
@click.option("--half-width", type=float, default=3.0, show_default=True, callback=_positive_float,
              help="Narrow band of the level set, in voxels.")
def make_vdb(mesh, out, voxel_size, density, grid_name, half_width):
    """Turn a closed triangle mesh into a fog-volume density grid (OpenVDB level set from
    polygons, then fog volume); holes in the mesh are capped first."""
    from fpi_cl.io import vdb as vdb
    points, triangles = vdb.read_mesh(mesh)
    points, triangles, holes = vdb.close_holes(points, triangles)
    size = voxel_size or vdb.default_voxel_size(points)
    grid = vdb.mesh_to_fog(points, triangles, size, density, half_width, grid_name)
    vdb.write_grid(out, grid)
    capped = f"; capped {holes} hole{'s' * (holes != 1)}" if holes else ""
    click.echo(f"wrote {out}: {vdb.grid_summary(grid)}{capped}")


@main.command("make-cloud")
@click.argument("out", metavar="OUT.vdb")
@click.option("--resolution", type=Count(4, 512), default=48, show_default=True,
              help="Voxels along each axis.")
@click.option("--seed", type=Count(0, 2 ** 63 - 1), default=1, show_default=True,
              help="Noise seed.")
@click.option("--density", type=float, default=1.0, show_default=True, callback=_nonnegative_float,
              help="Peak density.")
@click.option("--grid", "grid_name", default="density", show_default=True, help="Grid name.")
def make_cloud(out, resolution, seed, density, grid_name):
    """Write a procedural noise cloud (density in [0, 1] × --density, spanning [-1, 1]³;
    place it with a render config's transform)."""
    from fpi_cl.io import vdb as vdb
    grid = vdb.cloud_grid(resolution, seed, density, grid_name)
    vdb.write_grid(out, grid)
    click.echo(f"wrote {out}: {vdb.grid_summary(grid)}")


if __name__ == "__main__":
    main()
