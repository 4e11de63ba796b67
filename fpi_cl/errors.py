"""Errors that the CLI turns into one line on stderr and exit code 2."""


class UserError(Exception):
    """Bad input: the message names the key or file and what is wrong."""


class NoDeviceError(UserError):
    pass


class Interrupted(Exception):
    """Ctrl-C during a run; carries the results of the finished parts."""

    def __init__(self, finished):
        super().__init__("interrupted")
        self.finished = finished


EXIT_INTERRUPTED = 130          # 128 + SIGINT, as shells report it


def caused_by_interrupt(err: BaseException) -> bool:
    """A Ctrl-C during an import can surface as another error (numpy's C extensions turn it
    into an ImportError): look for it along the chain of causes."""
    seen = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, KeyboardInterrupt):
            return True
        seen.add(id(err))
        err = err.__cause__ or err.__context__
    return False
