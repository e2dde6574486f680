"""Silencing what C libraries print on the process's stdout.

qpOASES prints its licence banner whenever a solver is built, whatever its print level; the
controllers build solvers in flight (on first selection), and a vehicle's stdout is its
operator's console. So the solver builds run inside ``quiet_stdout``: file descriptor 1 goes to
/dev/null for their duration, the C stdio buffer flushed on both sides."""
from __future__ import annotations

import contextlib
import ctypes
import io
import os
import sys


def _c_fflush() -> None:
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


@contextlib.contextmanager
def quiet_stdout():
    """Silence C-level stdout (qpOASES prints its licence banner whenever a solver is built).
    The C stdio buffer is flushed inside, or a banner buffered there would surface later."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError):
        yield
        return
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        _c_fflush()
        os.dup2(null, 1)
        with contextlib.redirect_stdout(io.StringIO()):   # casadi may print through Python
            yield
    finally:
        _c_fflush()
        os.dup2(saved, 1)
        os.close(saved)
        os.close(null)
