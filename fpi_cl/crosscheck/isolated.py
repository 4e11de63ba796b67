"""`python -m fpi_cl.crosscheck.isolated`: run_mcx in a process of its own.

MCX-CL aborts in a process where PoCL was already initialised (by fpi-cl's own device, in
either order), so `crosscheck mcx` runs it here: the arguments arrive pickled on stdin, the
McxResult (or the UserError) leaves pickled on stdout. Nothing else is imported, so the
child never touches pyopencl.
"""
from __future__ import annotations

import pickle
import sys


def main() -> None:
    args, kwargs = pickle.load(sys.stdin.buffer)
    from fpi_cl.crosscheck.mcx import run_mcx
    from fpi_cl.errors import UserError
    try:
        out = ("ok", run_mcx(*args, **kwargs))
    except UserError as err:
        out = ("error", str(err))
    sys.stdout.buffer.write(pickle.dumps(out))
    sys.stdout.buffer.flush()


if __name__ == "__main__":
    main()
