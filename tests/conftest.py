"""Shared fixtures: free loopback ports and real simulator processes."""
from __future__ import annotations

import os

# Real ground stations speak MAVLink 2 to PX4; make pymavlink's mavutil do the same.
os.environ.setdefault("MAVLINK20", "1")
import subprocess
import sys
import time

import pytest

from quadsitl import launcher
from quadsitl.ports import held_instances, release_instance
from tests import longest_first

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def pytest_addoption(parser):
    parser.addoption("--record-file-seconds", metavar="PATH", default=None,
                     help="write every test file's total time here (tests/longest_first.py)")


def pytest_collection_modifyitems(session, config, items):
    """Longest files first, for the workers (tests/longest_first.py)."""
    items[:] = longest_first.order(items, longest_first.load_table())


_file_seconds: list = []   # the run's FileSeconds where asked for (in the controller only)


def pytest_runtest_logreport(report):
    for recorder in _file_seconds:
        recorder.add(report)


def pytest_sessionfinish(session):
    for recorder in _file_seconds:
        recorder.write()


def pytest_configure(config):
    path = config.getoption("--record-file-seconds")
    if path and not hasattr(config, "workerinput"):
        _file_seconds.append(longest_first.FileSeconds(path))
    _pin_worker()


def _pin_worker():
    """Under pytest-xdist, with no more workers than CPUs, each worker and every process it
    starts keep to a CPU of their own. A vehicle whose two processes see several CPUs
    busy-polls the lockstep link (autopilot/node.py, simulator/node.py ``spin_s``); two such
    vehicles on two cores spin against each other, and both crawl. On one CPU they hand over
    without polling: measured on the bench, 23.5× real time pinned against 44× alone on two
    cores, so two workers fly as fast in all as one, and the tests that wait on wall time
    overlap with the others."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "0") or 0)
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    if worker.startswith("gw") and 1 < count <= len(cpus):
        os.sched_setaffinity(0, {cpus[int(worker[2:]) % len(cpus)]})


# Instances 20..59 only: instance i's API link sends to 14540+i, which is instance (i-40)'s
# API bind port (PX4's numbering overlaps the same way), so a 40-wide range never cross-talks.
FIRST_INSTANCE, INSTANCES = 20, 40
_next_instance = [FIRST_INSTANCE + (os.getpid() % INSTANCES)]


def free_instance() -> int:
    """A vehicle instance whose ports (instance_ports(i)) are free, leased to this test process
    until the test ends (``_instance_leases``): test workers running beside each other never
    start two vehicles on one instance. Instances rotate, so a test does not reuse the ports
    the last one's processes may still be closing."""
    # every one busy: another worker's vehicles are closing; ask again for 10 s
    i = launcher.free_instance(range(FIRST_INSTANCE, FIRST_INSTANCE + INSTANCES),
                               start_at=_next_instance[0], wait_s=10.0, retry_s=0.1)
    if i is None:
        raise RuntimeError("no free vehicle instance")
    _next_instance[0] = FIRST_INSTANCE + (i - FIRST_INSTANCE + 1) % INSTANCES
    return i


@pytest.fixture(autouse=True)
def _instance_leases():
    """Leases taken during a test are given back after it (its processes are stopped by then:
    autouse fixtures are torn down after the ones a test names)."""
    yield
    for i in held_instances():
        release_instance(i)


class Proc:
    """A child process whose output is collected, stopped (and reaped) at teardown."""

    def __init__(self, args: list[str]):
        """``args``: a whole command line (``quadsitl.launcher``'s: the Python executable,
        perhaps after ``taskset -c N``), or what follows the Python executable, a leading
        ``taskset -c N`` pinning the process."""
        if sys.executable in args:
            cmd, args = list(args), launcher.python_args(args)
        else:
            cmd = [sys.executable, *args]
            if args[:1] == ["taskset"]:
                cmd = [*args[:3], sys.executable, *args[3:]]
        self.args = args
        self.popen = launcher.start_process(cmd, subprocess.PIPE, cwd=REPO, text=True)

    def stop(self, sig=None, timeout: float = 10.0) -> tuple[int, str]:
        if self.popen.poll() is None:
            if sig is None:
                self.popen.terminate()
            else:
                self.popen.send_signal(sig)
        try:
            out, _ = self.popen.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            out, _ = self.popen.communicate()
        return self.popen.returncode, out


@pytest.fixture
def spawn():
    procs: list[Proc] = []

    def start(*args: str) -> Proc:
        p = Proc(list(args))
        procs.append(p)
        return p

    yield start
    for p in procs:
        p.stop()


def wait_for(predicate, timeout_s: float = 10.0, interval_s: float = 0.01):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval_s)
    return predicate()
