"""`fpi-cl bench`: solver throughput per segment count and precision (fpi_cl/studies/bench.py)."""
from __future__ import annotations

import click

from fpi_cl.config.solve import MAX_PATHS
from fpi_cl.cli.common import EXIT_INTERRUPTED, Count, device_option, echo_err, segment_list
from fpi_cl.errors import Interrupted


@click.command()
@device_option
@click.option("--segments", callback=segment_list, metavar="M,M,...",
              help="Segment counts to time, e.g. 6,18,66 (default 6,18,66,258).")
@click.option("--paths", type=Count(1, MAX_PATHS), help="Paths per measurement.")
@click.option("--precision", type=click.Choice(["float", "double", "both"]), default=None,
              help="Path geometry precision (default both).")
@click.option("--time-to-error/--no-time-to-error", default=True, show_default=True,
              help="Also time smc and generation to a 5 % relative error at M = 66 "
                   "(two validation cells; a few minutes on a CPU).")
@click.option("--format", "fmt", type=click.Choice(["table", "json"]), default="table",
              show_default=True)
@click.pass_context
def bench(ctx, device_spec, segments, paths, precision, time_to_error, fmt):
    """Measure solver throughput (paths/s) per segment count and precision, and the time
    to a 5 % relative error at M = 66."""
    from fpi_cl.studies import bench as benchmod    # looked up now: tests replace it
    from fpi_cl.io.output import format_rows_json, format_rows_table

    from fpi_cl.io.provenance import RunClock
    clock = RunClock()

    def show(rows):
        if fmt == "json":
            return format_rows_json(_with_provenance(rows, device_spec, clock))
        return format_rows_table(rows)

    kwargs = {"device": device_spec, "paths": paths, "echo": echo_err}   # notes: stdout stays data
    if segments is not None:
        kwargs["segments"] = segments
    if precision is not None:
        kwargs["precisions"] = ("float", "double") if precision == "both" else (precision,)
    try:
        rows = benchmod.run(**kwargs)
        if time_to_error:
            try:
                rows += benchmod.time_to_error(device=device_spec, echo=echo_err)
            except Interrupted as err:
                raise Interrupted(rows + list(err.finished)) from None
            except KeyboardInterrupt:
                raise Interrupted(rows) from None
    except (Interrupted, KeyboardInterrupt) as err:
        rows = list(err.finished) if isinstance(err, Interrupted) else []
        if rows:
            click.echo(show(rows), nl=False)
        click.echo(f"interrupted: {len(rows)} measurements finished", err=True)
        ctx.exit(EXIT_INTERRUPTED)
    click.echo(show(rows), nl=False)


def _with_provenance(rows, device_spec, clock):
    """Each JSON row with the run's record (bench has no config: run_record's part)."""
    from fpi_cl.errors import NoDeviceError, UserError
    from fpi_cl.io.provenance import run_record
    try:
        from fpi_cl.device.opencl import open_device
        dev = open_device(device_spec)
    except (NoDeviceError, UserError):
        dev = None
    record = run_record(dev, clock, command="bench")
    return [{**row, "provenance": record} for row in rows]


COMMANDS = [bench]
