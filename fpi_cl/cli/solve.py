"""`fpi-cl solve`: G_M for every boundary condition of a solve config (docs/method.md §5, §7)."""
from __future__ import annotations

import click

from fpi_cl.config.solve import MAX_PATHS
from fpi_cl.cli.common import (EXIT_INTERRUPTED, Count, LazyProgress, devices_option, interrupts_deferred,
                               out_file_option, scheduler_option, seed_option, set_option)
from fpi_cl.errors import Interrupted, UserError


def _emit(text: str, out, what: str = "") -> None:
    from fpi_cl.io.output import write_atomic
    if out:
        write_atomic(out, text)
        if what:
            click.echo(f"wrote {what} to {out}", err=True)
    else:
        click.echo(text, nl=False)


@click.command()
@click.argument("config", metavar="CONFIG")
@devices_option
@scheduler_option
@click.option("--paths", type=Count(1, MAX_PATHS), help="Paths per boundary condition (overrides the config).")
@seed_option("config")
@out_file_option("Write the results to FILE (atomically) instead of stdout.")
@click.option("--format", "fmt", type=click.Choice(["table", "json", "csv"]), default="table",
              show_default=True)
@set_option
@click.pass_context
def solve(ctx, config, device_spec, scheduler, paths, seed, out, fmt, settings):
    """Evaluate G_M for every boundary condition of the YAML CONFIG."""
    from fpi_cl.config.solve import load_solve_config, parse_solve_config
    from fpi_cl.device.opencl import open_device
    from fpi_cl.model.geometry import boundary_conditions
    from fpi_cl.io.output import check_writable, format_csv, format_json, format_table
    from fpi_cl.io.provenance import RunClock, provenance
    from fpi_cl.solvers.registry import solve as run_solve   # looked up now: tests replace it

    clock = RunClock()
    cfg = load_solve_config(config, settings)
    updates = {k: v for k, v in (("paths", paths), ("seed", seed)) if v is not None}
    if updates:
        cfg = parse_solve_config({**cfg.model_dump(exclude_none=True), **updates}, str(config))
    if out is not None and (not str(out) or str(out).endswith("/")):
        raise UserError(f"--out: {str(out)!r} names no file (it is empty or ends in '/'); give a file name")
    if out:
        check_writable(out, inputs=[config])
    swept = bool(cfg.sweep and cfg.sweep.receiver_angle_deg)
    n_bc = len(boundary_conditions(cfg))

    def render(results, dev, **extra):
        extra = {**getattr(dev, "provenance_extra", {}), **extra}    # a split run says how
        if fmt == "json":
            return format_json(results, swept, provenance(cfg, dev, clock, config, **extra))
        if fmt == "csv":
            return format_csv(results, swept, provenance(cfg, dev, clock, config, **extra))
        return format_table(results, cfg, dev.label if dev is not None else None)

    progress = LazyProgress(n_bc * cfg.paths, f"solving {n_bc} condition{'s' * (n_bc != 1)}")
    dev = pool = None
    try:
        from fpi_cl.distributed import open_pool, solve as pool_solve
        pool = open_pool(device_spec, scheduler)     # None: one device, as before
        if pool is not None:
            dev = pool
            results = pool_solve(cfg, pool, progress=progress)
        else:
            dev = open_device(device_spec)
            results = run_solve(cfg, device=dev, progress=progress)
    except (Interrupted, KeyboardInterrupt) as err:
        with interrupts_deferred():          # a burst of Ctrl-C keeps what finished
            progress.close()
            finished = err.finished if isinstance(err, Interrupted) else []
            if finished:
                _emit(render(finished, dev, interrupted=True), out)      # the note below says where
                click.echo(f"interrupted: {len(finished)} of {n_bc} conditions finished "
                           f"({'written to ' + str(out) if out else 'shown above'})", err=True)
            else:
                click.echo("interrupted before any condition finished: nothing written", err=True)
        ctx.exit(EXIT_INTERRUPTED)
    finally:
        progress.close()
        if pool is not None:
            pool.close()
    with interrupts_deferred() as caught:
        _emit(render(results, dev), out, f"{len(results)} results")
    if caught:
        click.echo("interrupted while writing: the results above are complete", err=True)
        ctx.exit(EXIT_INTERRUPTED)


COMMANDS = [solve]
