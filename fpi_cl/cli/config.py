"""`fpi-cl config show` and `fpi-cl config schema`: a config as the commands read it, and
the schema of each kind (fpi_cl/config/kinds.py)."""
from __future__ import annotations

import click

from fpi_cl.cli.common import set_option
from fpi_cl.config.kinds import KINDS


@click.group("config")
def config_group():
    """Show a config resolved, or the schema of a kind of config."""


@config_group.command("show")
@click.argument("config", metavar="CONFIG")
@click.option("--kind", type=click.Choice(KINDS),
              help="Read CONFIG as this kind (default: the one kind it is valid as).")
@set_option
def show(config, kind, settings):
    """Print CONFIG as the commands read it, as YAML: the --set settings applied and every
    default filled in (a solve, render or validation config; its kind is the one it is
    valid as)."""
    from fpi_cl.config.kinds import load_config, resolved, to_yaml
    kind, cfg = load_config(config, settings, kind)
    click.echo(f"# {kind} config {config}, resolved (every default filled in)")
    click.echo(to_yaml(resolved(kind, cfg)), nl=False)


@config_group.command("schema")
@click.argument("kind", type=click.Choice(KINDS), metavar="KIND")
def schema(kind):
    """Print the JSON schema of a KIND config (solve, render or validation)."""
    from fpi_cl.config.kinds import schema as kind_schema
    click.echo(kind_schema(kind), nl=False)


COMMANDS = [config_group]
