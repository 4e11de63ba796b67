"""The `fpi-cl` command. `main` is the console script: it loads the commands (numpy,
click, pydantic: a noticeable moment) inside the same Ctrl-C handling as the commands
themselves, so an interrupt at any time ends with one line and exit code 130."""
import sys

EXIT_INTERRUPTED = 130


def main():
    try:
        from fpi_cl.cli.app import main as group
    except BaseException as err:
        # A Ctrl-C, or the ImportError numpy makes of one during its import.
        interrupted, seen = False, err
        while seen is not None and not interrupted:
            interrupted = isinstance(seen, KeyboardInterrupt)
            seen = seen.__cause__ or seen.__context__
        if not interrupted:
            raise
        print("interrupted", file=sys.stderr)
        sys.exit(EXIT_INTERRUPTED)
    group()


__all__ = ["main"]
