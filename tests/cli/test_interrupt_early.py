"""Ctrl-C at any moment of `fpi-cl solve`, the start included (imports take a moment), ends
with one line and exit code 130, never a KeyboardInterrupt traceback."""
from __future__ import annotations

import signal
import subprocess
import time

import pytest

from tests.cli.test_cli import _script, write_config



def test_ctrl_c_while_the_commands_load(monkeypatch, capsys):
    import builtins

    import fpi_cl.cli as entry
    real_import = builtins.__import__

    def interrupted(name, *args, **kwargs):
        if name == "fpi_cl.cli.app":
            raise KeyboardInterrupt
        return real_import(name, *args, **kwargs)
    monkeypatch.setattr(builtins, "__import__", interrupted)
    # main() installs its SIGINT handler, unraisable hook and stderr filter: keep them
    # out of the test process
    import sys
    monkeypatch.setattr(entry.signal, "signal", lambda *args: None)
    monkeypatch.setattr(sys, "unraisablehook", sys.unraisablehook)
    monkeypatch.setattr(sys, "stderr", sys.stderr)
    with pytest.raises(SystemExit) as done:
        entry.main()
    assert done.value.code == 130 and capsys.readouterr().err == "interrupted\n"


# From 0.3 s on the interpreter itself has started (a signal during its own start-up, before
# any of fpi-cl runs, is Python's to report); the loading of the commands follows.
@pytest.mark.opencl
@pytest.mark.parametrize("delay", [0.3, 0.6, 1.2, 2.5])
def test_ctrl_c_early(tmp_path, delay):
    path = write_config(tmp_path)
    p = subprocess.Popen(_script() + ["solve", str(path), "--paths", "1e11"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == 130, (p.returncode, stderr)
    assert "Traceback" not in stderr and len(stderr.splitlines()) <= 2, stderr


def test_an_import_error_made_of_a_ctrl_c_is_an_interrupt():
    from fpi_cl.cli.common import caused_by_interrupt
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise ImportError("numpy.core.multiarray failed to import")
    except ImportError as err:
        assert caused_by_interrupt(err)
    assert not caused_by_interrupt(ImportError("a real one"))


def test_a_destructor_failing_after_a_ctrl_c_stays_quiet(monkeypatch):
    """A Ctrl-C inside a constructor leaves a half-built object whose __del__ fails; after an
    interrupt that report is dropped, before one it goes to Python's usual hook."""
    import fpi_cl.cli as entry
    reported, handlers = [], []
    monkeypatch.setattr(entry, "_interrupts", [])
    monkeypatch.setattr(entry.signal, "signal", lambda signum, handler: handlers.append(handler))
    entry._quiet_after_interrupt("first", _default=reported.append)
    with pytest.raises(KeyboardInterrupt):
        entry._note_interrupt(signal.SIGINT, None)
    entry._quiet_after_interrupt("second", _default=reported.append)
    assert reported == ["first"]
    assert handlers == [signal.SIG_IGN]      # the rest of a burst cannot cut the exit short


@pytest.mark.opencl
def test_a_burst_of_ctrl_c_early_still_exits_130(tmp_path):
    """Three SIGINTs 50 ms apart while the commands load: the first is the interrupt, the
    others used to kill the process during its clean exit (exit status -2)."""
    path = write_config(tmp_path)
    p = subprocess.Popen(_script() + ["solve", str(path), "--paths", "1e11"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(0.6)
    for _ in range(3):
        p.send_signal(signal.SIGINT)
        time.sleep(0.05)
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == 130, (p.returncode, stderr)
    assert "Traceback" not in stderr and len(stderr.splitlines()) <= 2, stderr


def test_library_noise_between_a_ctrl_c_and_our_line_is_dropped():
    """scipy prints "Error in generated code: ..." when an interrupt lands in its import
    (a CI run failed on it): between the interrupt and fpi-cl's own line, stderr text is
    dropped; ours and everything after it pass."""
    import io
    from fpi_cl.cli import _StderrAfterInterrupt
    sink = io.StringIO()
    err = _StderrAfterInterrupt(sink)
    err.write("before\n")
    err.muted = True
    err.write("Error in generated code:\ndef cgs(A, b):\n")
    err.write("interrupted: 0 of 3 conditions finished\n")
    err.write("wrote out.json\n")
    assert sink.getvalue() == "before\ninterrupted: 0 of 3 conditions finished\nwrote out.json\n"


# A command that spins for a while after a Ctrl-C landed inside a __del__: Python reports
# the KeyboardInterrupt there as "unraisable" instead of raising it.
_SWALLOWED = '''
import signal, sys, time
import click
from fpi_cl import cli
from fpi_cl.cli import app

class Trap:
    def __del__(self):
        signal.raise_signal(signal.SIGINT)     # its handler runs inside this __del__
        for _ in range(1000):
            pass

@app.main.command("spin")
def spin():
    trap = Trap()
    del trap
    for _ in range(300):                       # 15 s unless the interrupt gets through
        time.sleep(0.05)
    click.echo("ran to the end")

sys.argv = ["fpi-cl", "spin"]
cli.main()
'''


def test_a_ctrl_c_swallowed_as_unraisable_still_stops_the_run(tmp_path):
    """The first Ctrl-C of a burst makes the rest ignored; one that Python could only report
    as unraisable (raised inside a __del__) was dropped by the quiet hook, and the run went
    on to its end (a CI run hung so). It is raised again: one line, exit 130."""
    import os
    import sys
    from pathlib import Path
    script = tmp_path / "spin.py"
    script.write_text(_SWALLOWED)
    root = str(Path(__file__).resolve().parents[2])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                       timeout=60, env=env)
    assert "ran to the end" not in p.stdout
    assert p.returncode == 130, (p.returncode, p.stderr)
    assert p.stderr == "interrupted\n", p.stderr


def test_an_interrupt_due_inside_the_hook_waits_for_it_to_return(monkeypatch):
    """Raised inside the unraisable hook, the interrupt would be lost again: the handler
    that delivers it again defers itself while the hook is on the stack."""
    import fpi_cl.cli as entry
    deferred, noted = [], []
    monkeypatch.setattr(entry, "_deliver_again", lambda: deferred.append(True))
    monkeypatch.setattr(entry, "_note_interrupt", lambda signum, frame: noted.append(signum))
    hook_frame = type("Frame", (), {"f_code": entry._quiet_after_interrupt.__code__, "f_back": None})()
    inner = type("Frame", (), {"f_code": test_a_ctrl_c_swallowed_as_unraisable_still_stops_the_run.__code__,
                               "f_back": hook_frame})()
    entry._interrupt_again(signal.SIGINT, inner)
    assert deferred == [True] and noted == []
    entry._interrupt_again(signal.SIGINT, type("Frame", (), {"f_code": None, "f_back": None})())
    assert noted == [signal.SIGINT]
