"""A Ctrl-C while results are written waits for the writing to finish (a second Ctrl-C
must not undo the first's clean exit, nor cut a report set short)."""
from __future__ import annotations

import os
import signal

from fpi_cl.cli.common import interrupts_deferred


def test_interrupts_wait_for_the_block():
    before = signal.getsignal(signal.SIGINT)
    with interrupts_deferred() as caught:
        os.kill(os.getpid(), signal.SIGINT)
        os.kill(os.getpid(), signal.SIGINT)
        done = True                       # reached: no KeyboardInterrupt inside
    assert done and caught == [True, True]
    assert signal.getsignal(signal.SIGINT) is before


def test_no_interrupt_no_note():
    with interrupts_deferred() as caught:
        pass
    assert caught == []
