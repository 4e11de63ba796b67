"""`fpi-cl random-flight`: the random-flight identity study (fpi_cl/studies/random_flight.py;
`python -m fpi_cl.flight_study` runs the same study)."""
from __future__ import annotations

import click

from fpi_cl.cli.common import device_option


@click.command("random-flight")
@device_option
def random_flight(device_spec):
    """Check the path generator against the exact random-flight normaliser: with W = 1 the
    measure estimator against Δs^-3 (4π)^N p_N(|q|), one row per N, |q|/N and midpoint
    proposal (estimate, exact value, z in standard errors, ESS/n)."""
    from fpi_cl.studies import random_flight as study
    study.main(["--device", device_spec] if device_spec is not None else [])


COMMANDS = [random_flight]
