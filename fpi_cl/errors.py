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
