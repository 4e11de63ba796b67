"""The `fpi-cl` command (docs/method.md §7): the click group `main` and its commands, one
module per command group beside this one (devices, solve, bench, validate, perturb, render,
random_flight, config); what they share is in common.py.

Each command imports its solvers and studies inside its body, so `fpi-cl --help` stays fast
and tests can replace those modules before a command looks them up.
"""
from __future__ import annotations

import click

from fpi_cl.cli.common import FpiGroup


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


def _register() -> None:
    from fpi_cl.cli import (bench, config, crosscheck, devices, perturb, random_flight, render, solve,
                            validate)
    for module in (devices, solve, bench, validate, perturb, render, random_flight, config, crosscheck):
        for command in module.COMMANDS:
            main.add_command(command)


_register()


if __name__ == "__main__":
    main()
