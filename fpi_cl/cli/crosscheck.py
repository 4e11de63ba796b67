"""`fpi-cl crosscheck mcx CONFIG`: one physical case in fpi-cl and MCX-CL (docs/physical.md)."""
from __future__ import annotations

import click

from fpi_cl.cli.common import (EXIT_INTERRUPTED, Count, LazyProgress, device_option, interrupts_deferred,
                               out_dir_option, seed_option, segment_list, set_option)
from fpi_cl.config.solve import MAX_PATHS


@click.group()
def crosscheck():
    """Run a case in fpi-cl and in another code and compare."""


@crosscheck.command("mcx")
@click.argument("config", metavar="CONFIG")
@device_option
@click.option("--segments", "segments", callback=segment_list, default="66,130,258", show_default=True,
              help="Comma-separated M for fpi-cl's forward solver (extrapolated to M → ∞ from the two largest).")
@click.option("--order", type=click.Choice(["auto", "1", "2"]), default="auto", show_default=True,
              help="Order in 1/M of the extrapolation: auto is 2 for placement: trapezoid and for "
                   "g = 0, ε = 0 (no first-order error), else 1.")
@click.option("--fpi-receiver", "fpi_receiver", type=click.Choice(["auto", "voxel", "point"]), default="auto",
              show_default=True,
              help="fpi-cl's n averaged over MCX-CL's voxel (receiver.voxel) or at its centre; "
                   "auto: the voxel where it is a cube of the config's axes.")
@click.option("--delay", "delay_rule", type=click.Choice(["auto", "law", "measured"]), default="auto",
              show_default=True,
              help="MCX-CL's booking delay: 0.455 voxel (law), the run's own estimate from its "
                   "gates' spread (measured), or auto: measured where every gate's agrees.")
@click.option("--paths", type=Count(1, MAX_PATHS), help="fpi-cl paths per arclength (overrides the config).")
@click.option("--photons", type=Count(2, 10 ** 12), default="1e6", show_default=True,
              help="MCX-CL photons, over all its runs.")
@click.option("--repeats", type=Count(2, 1000), default="4", show_default=True,
              help="Independent MCX-CL runs (their spread is its error bar).")
@click.option("--voxel", type=click.FloatRange(min=0.05, max=10.0), default=1.0, show_default=True,
              help="MCX-CL voxel side in mm.")
@seed_option("config")
@out_dir_option("crosscheck", "Folder for crosscheck.md, crosscheck.json and crosscheck.png.")
@set_option
@click.pass_context
def mcx(ctx, config, device_spec, segments, order, fpi_receiver, delay_rule, paths, photons, repeats, voxel,
        seed, out_dir, settings):
    """Compare n(x_R, S) of the physical CONFIG (receiver.direction: integrate) with
    MCX-CL's time-resolved fluence on the same case (the optional extra .[mcx])."""
    import json

    from fpi_cl.config.solve import load_solve_config
    from fpi_cl.crosscheck.compare import (check_case, format_markdown, gates as gate_centres, plot,
                                           reads_voxel, run_crosscheck, to_json)
    from fpi_cl.device.opencl import open_device
    from fpi_cl.errors import Interrupted
    from fpi_cl.io.output import jsonable, prepare_out_dir, write_atomic
    cfg = load_solve_config(config, settings)
    check_case(cfg)
    gate_centres(cfg)                       # these refusals before anything is written
    reads_voxel(cfg, fpi_receiver)
    out = prepare_out_dir(out_dir)
    gates = len(cfg.sweep.arclength) if cfg.sweep and cfg.sweep.arclength else 1
    total = gates * (paths or cfg.paths) * len(segments)
    progress = LazyProgress(total, f"fpi-cl at M = {', '.join(map(str, segments))}")
    try:
        click.echo(f"running MCX-CL ({photons:,} photons in {repeats} runs)", err=True)
        result = run_crosscheck(cfg, open_device(device_spec), segments, paths, photons, repeats,
                                voxel, seed, progress, None if order == "auto" else int(order),
                                fpi_receiver, delay_rule)
    except (Interrupted, KeyboardInterrupt):
        progress.close()
        click.echo("interrupted: nothing written (the comparison needs every run)", err=True)
        ctx.exit(EXIT_INTERRUPTED)
    finally:
        progress.close()
    table = format_markdown(result)
    with interrupts_deferred():
        write_atomic(out / "crosscheck.md", table)
        write_atomic(out / "crosscheck.json", json.dumps(jsonable(to_json(result)), indent=1) + "\n")
        try:
            plot(result, out / "crosscheck.png")
        except ImportError:
            click.echo("matplotlib is not installed: no plot (pip install 'fpi-cl[plots]')", err=True)
    click.echo(table, nl=False)
    click.echo(f"wrote {out}/crosscheck.md, crosscheck.json, crosscheck.png", err=True)


COMMANDS = [crosscheck]
