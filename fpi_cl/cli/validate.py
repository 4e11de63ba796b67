"""`fpi-cl validate`: validation studies and their report (fpi_cl/studies/validation/)."""
from __future__ import annotations

import shlex

import click

from fpi_cl.config.solve import MAX_PATHS
from fpi_cl.cli.common import (EXIT_INTERRUPTED, Count, LazyProgress, devices_option, interrupts_deferred,
                               out_dir_option, require_matplotlib, scheduler_option, seed_option,
                               set_option)
from fpi_cl.errors import UserError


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


@click.command()
@click.argument("configs", nargs=-1, required=True, metavar="CONFIG...")
@out_dir_option("out/validation", "Folder for validation.md, validation.json, csv/ and the figures.",
                file_okay=False)
@devices_option
@scheduler_option
@click.option("--paths", type=Count(1, MAX_PATHS), help="Samples per cell and Monte Carlo method (overrides the configs).")
@seed_option("configs")
@click.option("--convergence-paths", callback=_count_list, metavar="N,N,...",
              help="Path counts of the convergence study (overrides the configs), e.g. 1e5,1e6,1e7.")
@click.option("--full", is_flag=True, help="Add the convergence study's `full` counts (1e9 for m66.yaml).")
@set_option
@click.pass_context
def validate(ctx, configs, out_dir, device_spec, scheduler, paths, seed, convergence_paths, full,
             settings):
    """Run validation studies (configs/validation/*.yaml) and write a report comparing
    quadrature, angle integration and path generation, with CSV tables and plots."""
    from fpi_cl import __version__
    from fpi_cl.device.opencl import open_device
    from fpi_cl.studies.validation.study import run_study, total_paths
    from fpi_cl.config.validation import load_validation_config, with_overrides
    from fpi_cl.studies.validation.output import prepare_dir, write_outputs
    from fpi_cl.io.provenance import RunClock, provenance

    cfgs = []
    for path in configs:
        cfg = load_validation_config(path, settings)
        # --convergence-paths applies to the configs that have a convergence study.
        conv = convergence_paths if cfg.convergence is not None or len(configs) == 1 else None
        cfgs.append((str(path), with_overrides(cfg, str(path), paths, seed, conv)))
    if convergence_paths and not any(c.convergence for _, c in cfgs):
        raise UserError("--convergence-paths: no config has a convergence study")
    names = [c.name for _, c in cfgs]
    if len(set(names)) != len(names):
        raise UserError(f"validate: two configs share the name {sorted({n for n in names if names.count(n) > 1})[0]!r}")
    prepare_dir(out_dir)
    require_matplotlib("validate: ")
    flags = [f"--out {out_dir}"]
    flags += [f"--paths {paths}"] if paths else []
    flags += [f"--seed {seed}"] if seed is not None else []
    flags += [f"--convergence-paths {','.join(str(n) for n in convergence_paths)}"] if convergence_paths else []
    flags += ["--full"] if full else []
    flags += [f"--set {shlex.quote(s)}" for s in settings]
    command = " ".join(["fpi-cl validate", *configs, *flags])
    total = sum(total_paths(c, full) for _, c in cfgs)
    progress = LazyProgress(total, f"validating {len(cfgs)} config{'s' * (len(cfgs) != 1)}")
    echo = lambda msg: (progress.close(), click.echo(msg, err=True))   # noqa: E731
    studies, records = [], []
    pool = None
    try:
        from fpi_cl.distributed import open_pool
        pool = open_pool(device_spec, scheduler)     # None: one device, as before
        dev = pool if pool is not None else open_device(device_spec)
        for source, cfg in cfgs:
            clock = RunClock()
            study = run_study(cfg, source, dev, full, progress, echo)
            studies.append(study)
            records.append(provenance(cfg, dev, clock, source, command=command,
                                      interrupted=bool(study.interrupted),
                                      **getattr(dev, "provenance_extra", {})))
            if study.interrupted:
                break
    finally:
        progress.close()
        if pool is not None:
            pool.close()
    # The report is one set (CSVs, figures, validation.md, validation.json): a Ctrl-C while
    # it is written waits for the set to be complete.
    with interrupts_deferred() as caught:
        write_outputs(studies, out_dir, command, __version__, echo=lambda m: click.echo(m, err=True),
                      provenance=records)
    from fpi_cl.studies.validation.report import summary_text
    for study in studies:
        for line in summary_text(study):
            click.echo(line)
    if caught or (studies and studies[-1].interrupted):
        click.echo("interrupted: the report shows the runs that finished", err=True)
        ctx.exit(EXIT_INTERRUPTED)


COMMANDS = [validate]
