"""What every `fpi-cl` command shares: the group that turns bad input into one stderr line,
the count type, the progress callback, and the options several commands declare alike.

Bad input of any kind (config, flags, files, devices) ends as one line on stderr,
"error: <message>", exit code 2, no traceback and no output file; so do the operating
system's refusals of named files (OSError) and running out of memory. Ctrl-C keeps what has
finished and exits 130. Anything else is a bug and keeps its traceback.
"""
from __future__ import annotations

import sys
import time

import click

from fpi_cl.errors import EXIT_INTERRUPTED, UserError, caused_by_interrupt  # noqa: F401
from fpi_cl.io.output import interrupts_deferred  # noqa: F401  (the commands use it from here)

EXIT_USAGE = 2
PROGRESS_DELAY = 2.0            # seconds before a progress bar appears (short runs stay quiet)
# click >= 8.2 raises this for a bare `fpi-cl`; older versions show the help themselves.
_NO_ARGS_IS_HELP = getattr(click.exceptions, "NoArgsIsHelpError", ())


def error_line(message: str) -> None:
    # Keep it to one line whatever the message holds.
    click.echo("error: " + " ".join(str(message).split()), err=True)


def echo_err(message: str = "") -> None:
    """Notes go to stderr, so stdout stays data."""
    click.echo(message, err=True)


class FpiGroup(click.Group):
    """Turns UserError and click's usage errors into one stderr line and exit 2."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode, **extra)
        try:
            code = super().main(args, prog_name or "fpi-cl", complete_var,
                                standalone_mode=False, **extra)
        except UserError as err:
            error_line(err)
            sys.exit(EXIT_USAGE)
        except _NO_ARGS_IS_HELP as err:    # bare `fpi-cl`: show the help
            err.show()
            sys.exit(err.exit_code)
        except click.UsageError as err:
            hint = f" (see '{err.ctx.command_path} --help')" if err.ctx is not None else ""
            error_line(err.format_message().rstrip(".") + hint)
            sys.exit(EXIT_USAGE)
        except click.ClickException as err:
            error_line(err.format_message())
            sys.exit(err.exit_code)
        except OSError as err:
            # A file the user named that the system refuses (permissions, a name too long,
            # a directory where a file goes, a full disk): input, not a bug.
            where = f"{err.filename}: " if err.filename else ""
            error_line(f"{where}{err.strerror or err.__class__.__name__}"[:300])
            sys.exit(EXIT_USAGE)
        except MemoryError:
            error_line("out of memory: the input asks for more than this machine has")
            sys.exit(EXIT_USAGE)
        except click.Abort:
            # Ctrl-C outside the parts that handle it themselves.
            click.echo("interrupted", err=True)
            sys.exit(EXIT_INTERRUPTED)
        except ImportError as err:
            if not caused_by_interrupt(err):
                raise
            click.echo("interrupted", err=True)
            sys.exit(EXIT_INTERRUPTED)
        sys.exit(code if isinstance(code, int) else 0)


class Count(click.ParamType):
    """A positive integer that also takes 1e6 and 1_000_000."""
    name = "N"

    def __init__(self, minimum=1, maximum=None):
        self.minimum, self.maximum = minimum, maximum

    def convert(self, value, param, ctx):
        if isinstance(value, int) and not isinstance(value, bool):
            n = value
        else:
            text = str(value).strip().replace("_", "")
            try:
                n = int(text)
            except ValueError:
                try:
                    f = float(text)
                except ValueError:
                    f = None
                if f is None or not f.is_integer():
                    self.fail(f"{value!r} is not an integer", param, ctx)
                n = int(f)
        if n < self.minimum or (self.maximum is not None and n > self.maximum):
            top = f" and <= {self.maximum}" if self.maximum is not None else ""
            self.fail(f"must be >= {self.minimum}{top} (got {n})", param, ctx)
        return n


class LazyProgress:
    """Progress callback for solve: counts paths, and shows progress on stderr only once
    the run has lasted PROGRESS_DELAY seconds. A terminal gets a click progress bar; a
    log file (batch jobs) gets a plain line every LOG_EVERY seconds instead, as a bar
    cannot redraw there."""

    LOG_EVERY = 30.0

    def __init__(self, total: int, label: str):
        self.total, self.label = total, label
        self.start = time.time()
        self.done = 0
        self.bar = None
        self.last_log = self.start

    def __call__(self, n: int) -> None:
        self.done += n
        if self.bar is not None:
            self.bar.update(n)
            return
        now = time.time()
        if now - self.start < PROGRESS_DELAY:
            return
        if sys.stderr.isatty():
            self.bar = click.progressbar(length=self.total, label=self.label, file=sys.stderr,
                                         show_eta=True, show_percent=True)
            self.bar.__enter__()
            # Count the time before the bar appeared, or the first ETA is too short.
            self.bar.start = self.start
            self.bar.update(self.done)
        elif now - self.last_log >= self.LOG_EVERY:
            self.last_log = now
            click.echo(f"{self.label}: {100 * self.done / max(self.total, 1):.0f}% of "
                       f"{self.total:,} paths after {now - self.start:.0f} s", err=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.__exit__(None, None, None)
            self.bar = None


# --- options several commands declare alike ------------------------------------------

# `--device D`, the same on every command that opens a device.
device_option = click.option("--device", "device_spec", metavar="D",
                             help="Index from `fpi-cl devices` or a name substring.")

# `--device` where a run can be split: also `all` or a list (docs/cluster.md).
devices_option = click.option("--device", "device_spec", metavar="D",
                              help="Index from `fpi-cl devices` or a name substring; `all` or a "
                                   "list (0,2) splits the run over several devices of one kind "
                                   "(the same numbers).")

# `--scheduler ADDRESS`: the run's tasks go to a Dask cluster (docs/cluster.md).
scheduler_option = click.option("--scheduler", metavar="ADDRESS",
                                help="Run on a Dask cluster: a scheduler address "
                                     "(tcp://host:8786), a scheduler file (.json), or local:N "
                                     "for N local worker processes (needs fpi-cl[dask]).")


def seed_option(source: str = "config"):
    """`--seed S`, the Philox key; `source` names what it overrides ("config" or "configs")."""
    return click.option("--seed", type=Count(0, 2 ** 64 - 1),
                        help=f"Random seed (overrides the {source}).")


def set_option(f):
    """`--set KEY.SUB=VALUE` (repeatable): a config key set from the command line, its
    value read as YAML; applied to every config before it is checked."""
    return click.option("--set", "settings", multiple=True, metavar="KEY=VALUE",
                        help="Set a config key (dotted for nested keys, value as YAML), e.g. "
                             "--set receiver.pixels=[128,128]; repeatable.")(f)


def out_dir_option(default: str, help: str, file_okay: bool = True):
    """`--out DIR`: the folder a command writes its files to (made if missing)."""
    kind = {} if file_okay else {"type": click.Path(file_okay=False)}
    return click.option("--out", "out_dir", **kind, default=default, show_default=True,
                        metavar="DIR", help=help)


def out_file_option(help: str):
    """`--out FILE`: one output file, written atomically."""
    return click.option("--out", type=click.Path(dir_okay=False), metavar="FILE", help=help)


def segment_list(ctx, param, value):
    """Callback of `--segments M,M,...`."""
    if value is None:
        return None
    try:
        segs = tuple(int(s) for s in value.split(",") if s.strip())
    except ValueError:
        raise click.BadParameter(f"must be comma-separated integers, e.g. 6,18,66 (got {value!r})")
    if not segs or min(segs) < 4:
        raise click.BadParameter(f"needs integers >= 4 (M < 4 has no path space; got {value!r})")
    return segs


def require_matplotlib(prefix: str = "") -> None:
    """Fail before the runs, not after them, when matplotlib is missing."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise UserError(f"{prefix}plots need matplotlib (pip install matplotlib, or make setup)") from None
