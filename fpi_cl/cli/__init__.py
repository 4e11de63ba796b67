"""The `fpi-cl` command. `main` is the console script: it loads the commands (numpy,
click, pydantic: a noticeable moment) inside the same Ctrl-C handling as the commands
themselves, so an interrupt at any time ends with one line and exit code 130."""
import sys

from fpi_cl.errors import EXIT_INTERRUPTED, caused_by_interrupt


def main():
    try:
        from fpi_cl.cli.app import main as group
    except BaseException as err:
        # A Ctrl-C, or the ImportError numpy makes of one during its import.
        if not caused_by_interrupt(err):
            raise
        print("interrupted", file=sys.stderr)
        sys.exit(EXIT_INTERRUPTED)
    group()


__all__ = ["main"]
