"""Fixtures of the reliability tests: processes whose output is read while they run."""
from __future__ import annotations

import pytest

from tests.reliability_links.pair import LoggedProc


@pytest.fixture
def spawn_logged(tmp_path):
    """``spawn_logged(name, *args)``: a LoggedProc writing to tmp_path/name.log; all are
    stopped at the end."""
    procs: list[LoggedProc] = []

    def start(name: str, *args: str) -> LoggedProc:
        procs.append(LoggedProc(list(args), tmp_path / f"{name}.log"))
        return procs[-1]

    yield start
    for p in procs:
        p.stop()
