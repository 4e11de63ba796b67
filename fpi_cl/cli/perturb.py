"""`fpi-cl perturb-diagnostics` and `perturb-coiling`: the perturbation solver's appendix C
diagnostics and the coiling study (fpi_cl/studies/perturbation.py, docs/perturbation.md)."""
from __future__ import annotations

import click

from fpi_cl.errors import UserError
from fpi_cl.cli.common import (EXIT_INTERRUPTED, Count, device_option, out_dir_option,
                               require_matplotlib, seed_option, segment_list, set_option)


def _perturb_config(config, seed, settings=()):
    from fpi_cl.config.solve import load_solve_config, parse_solve_config
    cfg = load_solve_config(config, settings)
    if seed is not None:
        cfg = parse_solve_config({**cfg.model_dump(exclude_none=True), "seed": seed}, str(config))
    require_matplotlib()
    return cfg


@click.command("perturb-diagnostics")
@click.argument("config", metavar="CONFIG")
@out_dir_option("out/perturbation", "Folder for the PNG plots, CSV tables and summary.json.")
@device_option
@seed_option("config")
@click.option("--quick", is_flag=True, help="Tiny sizes (seconds): a smoke test of the pipeline.")
@set_option
@click.pass_context
def perturb_diagnostics(ctx, config, out_dir, device_spec, seed, quick, settings):
    """Appendix C of the perturbation solver on the C.3 environment: C.1 slice-weight
    histograms, C.2 running average, C.3 tangent distributions against the exact law,
    and the autocorrelation time of log W. M, weights, precision and the chain block come
    from CONFIG; positions, directions and sigma_a are those of C.3."""
    from fpi_cl.device.opencl import open_device
    from fpi_cl.studies.perturbation import QUICK, Sizes, c3_overrides, check_diagnostics_config, run_diagnostics

    cfg = _perturb_config(config, seed, settings)
    check_diagnostics_config(cfg, str(config))
    from fpi_cl.io.output import prepare_out_dir
    out = prepare_out_dir(out_dir)
    if (out / "summary.json").is_dir():    # its last file: refused before the run, not after
        raise UserError(f"{out / 'summary.json'}: is a directory")
    for note in c3_overrides(cfg):
        click.echo(f"note: C.3 environment: {note}", err=True)
    dev = open_device(device_spec)
    try:
        summary = run_diagnostics(cfg, dev, out, QUICK if quick else Sizes(),
                                  echo=lambda m: click.echo(m, err=True), config_file=config)
    except KeyboardInterrupt:
        click.echo("interrupted: files already written are complete, the rest are missing", err=True)
        ctx.exit(EXIT_INTERRUPTED)
    chi = ", ".join(f"S={s}: p={v['p_value']:.3g}" for s, v in summary["c3"].items() if "p_value" in v)
    click.echo(f"wrote {out}/: c1_slice_histograms, c2_running_average, c3_e0_distribution, "
               f"autocorrelation (.png, .csv), summary.json", err=True)
    click.echo(f"tau_int(log W) = {summary['autocorrelation']['tau_int_log_w']:.4g} states; "
               f"C.3 chi2 {chi}")


@click.command("perturb-coiling")
@click.argument("config", metavar="CONFIG")
@out_dir_option("out/perturbation", "Folder for coiling.csv, coiling.json and coiling.png.")
@device_option
@click.option("--segments", callback=segment_list, metavar="M,M,...",
              help="Segment counts (default 18,66).")
@click.option("--precision", type=click.Choice(["float", "double", "both"]), default="both",
              show_default=True)
@click.option("--max-paths", type=Count(1000), default=10 ** 8, show_default=True,
              help="Largest chain path count; checkpoints at 1, 3, 10, 30, ... x 1e6 up to it.")
@click.option("--generation-max-paths", type=Count(1000),
              help="Largest generation path count, decades from 1e6 (default --max-paths).")
@click.option("--chains", type=Count(1, 1 << 20), default=256, show_default=True)
@click.option("--annealing/--no-annealing", default=True, show_default=True,
              help="Add the annealed-importance-sampling reference (minutes at M = 66).")
@seed_option("config")
@set_option
@click.pass_context
def perturb_coiling(ctx, config, out_dir, device_spec, segments, precision, max_paths,
                    generation_max_paths, chains, annealing, seed, settings):
    """Does the perturbation solver 'coil' (dissertation §4.2.3)? Chain estimates against
    generation (measure) as the path count grows, in float and double, with and without
    re-projection, and from one smooth seed without burn-in, on the C.3 environment;
    beside them an annealed-importance-sampling estimate that follows the weight."""
    from fpi_cl.device.opencl import open_device
    from fpi_cl.studies.perturbation import coiling_study

    cfg = _perturb_config(config, seed, settings)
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
                      gen_checkpoints, annealing, echo=lambda m: click.echo(m, err=True),
                      config_file=config)
    except KeyboardInterrupt:
        click.echo(f"interrupted: {out}/{stem}.csv holds the rows that finished", err=True)
        ctx.exit(EXIT_INTERRUPTED)
    click.echo(f"wrote {out}/{stem}.csv, {stem}.json, {stem}.png", err=True)


COMMANDS = [perturb_diagnostics, perturb_coiling]
