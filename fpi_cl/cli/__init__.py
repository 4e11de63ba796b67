"""The `fpi-cl` command."""
from fpi_cl.cli.app import main

__all__ = ["main"]
