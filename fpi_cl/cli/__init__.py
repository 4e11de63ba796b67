"""The `fpi-cl` command. `main` is the console script: it loads the commands (numpy,
click, pydantic: a noticeable moment) inside the same Ctrl-C handling as the commands
themselves, so an interrupt at any time ends with one line and exit code 130."""
import _thread
import signal
import sys

from fpi_cl.errors import EXIT_INTERRUPTED, caused_by_interrupt

_interrupts = []


def _note_interrupt(signum, frame):
    # Later Ctrl-Cs of a burst are ignored: the first one's clean exit (keeping what
    # finished, one line, 130) must not be cut short; at interpreter exit Python's default
    # handler would otherwise let the second one kill the process.
    _interrupts.append(signum)
    if _stderr is not None:
        _stderr.muted = True
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.default_int_handler(signum, frame)


class _StderrAfterInterrupt:
    """stderr, but between a Ctrl-C and fpi-cl's own line about it ("interrupted...",
    "error: ...") the text libraries print on their way out is dropped (scipy's generated
    code prints "Error in generated code: ..." when an interrupt lands in its import)."""

    def __init__(self, stream):
        self._stream = stream
        self.muted = False

    def write(self, text):
        if self.muted:
            if not text.lstrip().startswith(("interrupted", "error: ")):
                return len(text)
            self.muted = False
        return self._stream.write(text)

    def __getattr__(self, name):
        return getattr(self._stream, name)


_stderr = None     # main() wraps sys.stderr


def _quiet_after_interrupt(unraisable, _default=sys.unraisablehook):
    # A Ctrl-C inside a library's constructor (pyopencl's kernel cache, for one) leaves a
    # half-built object whose __del__ then fails; that is a consequence of the interrupt,
    # already reported in one line, not a second error.
    if isinstance(getattr(unraisable, "exc_value", None), KeyboardInterrupt):
        _deliver_again()
        return
    if not _interrupts:
        _default(unraisable)


REDELIVER_DELAY = 0.01      # seconds: long enough for the hook to have returned


def _deliver_again():
    """The Ctrl-C was raised where Python cannot propagate it (inside a __del__, a weakref
    or GC callback) and is reported here instead: dropped, it would be lost, and with the
    rest of a burst already ignored the run would go on to its end. It is raised again in
    the main thread a moment later, once this hook has returned (raised inside the hook it
    would be lost once more). Handlers, and so their KeyboardInterrupt, run in the main
    thread, where the handler can be set again."""
    import threading
    try:
        signal.signal(signal.SIGINT, _interrupt_again)
    except ValueError:          # not the main thread
        return
    timer = threading.Timer(REDELIVER_DELAY, _thread.interrupt_main, (signal.SIGINT,))
    timer.daemon = True
    timer.start()


def _interrupt_again(signum, frame):
    # The handler while an interrupt waits to be raised again. Due while the hook is still
    # on the stack, it is put off once more (by a timer thread: re-raised from here, the
    # handler would call itself); anywhere else it is the interrupt.
    f = frame
    while f is not None:
        if f.f_code in (_quiet_after_interrupt.__code__, _deliver_again.__code__):
            _deliver_again()
            return
        f = f.f_back
    _note_interrupt(signum, frame)


def main():
    signal.signal(signal.SIGINT, _note_interrupt)
    sys.unraisablehook = _quiet_after_interrupt
    global _stderr
    _stderr = sys.stderr = _StderrAfterInterrupt(sys.stderr)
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
