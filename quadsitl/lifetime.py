"""A vehicle process started by a launcher ends when its launcher does.

A lockstep pair whose launcher was killed (SIGKILL, a timeout, SIGPIPE from ``… | head``)
would otherwise fly on at full speed with nobody listening, a core each, until someone finds
it. The launchers (gcs_scripts.sitl, ``quadsitl run``, the tests and the bench) name
themselves in QUADSITL_PARENT_PID (``child_env``); the autopilot, the simulator and ``quadsitl
run`` then ask Linux for a SIGTERM — their clean stop — when that process dies
(PR_SET_PDEATHSIG), and stop at once if it is already gone (``exit_with_launcher``). Started
by hand (no variable, or one naming a process that is not its parent), a process lives as
long as its operator wants. Elsewhere than Linux nothing happens.
"""
from __future__ import annotations

import ctypes
import os
import signal
import sys

ENV = "QUADSITL_PARENT_PID"
_PR_SET_PDEATHSIG = 1


def child_env(env: dict[str, str] | None = None) -> dict[str, str]:
    """``env`` (default: ours) naming this process as the launcher of the children."""
    return {**(os.environ if env is None else env), ENV: str(os.getpid())}


def exit_with_launcher() -> bool:
    """Arrange to be stopped with the launcher that QUADSITL_PARENT_PID names; True when it
    is arranged. SystemExit if that launcher has died already (before this could be asked)."""
    try:
        launcher = int(os.environ.get(ENV, ""))
    except ValueError:
        return False
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) != 0:
            return False
    except (OSError, AttributeError):
        return False
    if os.getppid() == launcher:
        return True
    # Not its child: either the launcher died before the request (we were handed to init or a
    # subreaper) or the variable came down from further up (a shell between us). Only the
    # first is a reason to stop; in the second the request is withdrawn.
    try:
        os.kill(launcher, 0)
    except ProcessLookupError:
        raise SystemExit(f"{os.path.basename(sys.argv[0])}: the launcher (pid {launcher}) "
                         f"has exited; stopping") from None
    except PermissionError:
        pass
    libc.prctl(_PR_SET_PDEATHSIG, 0, 0, 0, 0)
    return False
