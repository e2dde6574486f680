"""``quadsitl`` as an operator runs it, from the tests."""
from __future__ import annotations

import signal
import subprocess
import sys

import pytest

from quadsitl.lifetime import child_env
from tests.conftest import REPO

QUADSITL = ["-c", "import sys; from quadsitl_app.cli import main; sys.exit(main())"]


def quadsitl(*args: str, timeout_s: float = 300.0) -> tuple[int, str, str]:
    """Run ``quadsitl ARGS``; on a test timeout SIGTERM lets it stop its own children."""
    p = subprocess.Popen([sys.executable, *QUADSITL, *args], cwd=REPO, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=child_env())
    try:
        out, err = p.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        p.send_signal(signal.SIGTERM)
        try:
            out, err = p.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            out, err = p.communicate()
        pytest.fail(f"quadsitl {' '.join(args)} did not finish in {timeout_s} s:\n{out}\n{err}")
    return p.returncode, out, err
