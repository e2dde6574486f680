"""quadsitl.lifetime: vehicle processes end with the launcher that started them (a killed
``quadsitl run`` leaves no lockstep pair flying on), and a process started by hand does not."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager

import pytest

from quadsitl.lifetime import ENV, child_env, exit_with_launcher
from quadsitl.ports import instance_ports
from tests.conftest import REPO, free_instance
from tests.launcher import QUADSITL

pytestmark = pytest.mark.integration


def alive(pid: int) -> bool:
    """Running, not a zombie (an orphan's reaper may be slow, or absent in a container)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def children(pid: int) -> list[int]:
    out = []
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            if ppid == pid:
                out.append(int(name))
    return out


def udp_bound(port: int) -> bool:
    """Some process has UDP ``port`` bound (read from /proc: binding it to find out could
    take it from the process about to bind it)."""
    want = f":{port:04X}"
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            with open(table) as f:
                if any(line.split()[1].endswith(want) for line in list(f)[1:]):
                    return True
        except OSError:
            continue
    return False


def wait_until(predicate, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


@contextmanager
def launched(cmd: list[str]):
    """``cmd`` started as our child with child_env(); (its Popen, the pids of its children as
    they are found). Whatever is left of both is killed at the end."""
    p = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         env=child_env())
    found: list[int] = []
    try:
        yield p, found
    finally:
        for pid in found:
            if alive(pid):
                os.kill(pid, signal.SIGKILL)
        if p.poll() is None:
            p.kill()
            p.wait()


linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="PR_SET_PDEATHSIG is Linux's")


@linux_only
def test_a_killed_quadsitl_run_takes_its_autopilot_and_simulator_with_it():
    i = free_instance()
    with launched([sys.executable, *QUADSITL, "run", "--instance", str(i)]) as (run, pair):
        pair += wait_until(lambda: len(children(run.pid)) == 2 and children(run.pid), 30,
                           "the autopilot and the simulator")
        # Both past their start (their links bound, so past the death-signal request), however
        # slow the host: killed earlier, they would stop by the "launcher already gone" check.
        ports = instance_ports(i)
        wait_until(lambda: udp_bound(ports.gcs) and udp_bound(ports.control), 120,
                   "the autopilot's GCS link and the simulator's control link")
        assert all(alive(p) for p in pair)
        run.kill()                              # SIGKILL: it cannot stop them itself
        run.wait(10)
        wait_until(lambda: not any(alive(p) for p in pair), 10, "both to stop with it")


@linux_only
def test_a_process_whose_parent_is_not_the_named_launcher_outlives_its_parent():
    """The variable inherited through a shell names a grandparent: the simulator's parent is
    the shell, and the shell's end is no reason for the simulator to stop."""
    i = free_instance()
    cmd = ["sh", "-c", f'"{sys.executable}" -m simulator --instance {i} --speed max --quiet; true']
    with launched(cmd) as (sh, sim):
        sim += wait_until(lambda: children(sh.pid), 30, "the simulator")
        # Past its start (the control link bound, so past exit_with_launcher), however slow
        # the host: else it might outlive the shell only by not having asked anything yet.
        wait_until(lambda: udp_bound(instance_ports(i).control), 120,
                   "the simulator's control link")
        sh.kill()
        sh.wait(10)
        time.sleep(1.0)
        assert alive(sim[0]), "the simulator stopped with a shell it was never told about"


def test_without_the_variable_nothing_is_arranged(monkeypatch):
    monkeypatch.delenv(ENV, raising=False)
    assert exit_with_launcher() is False
    monkeypatch.setenv(ENV, "not a pid")
    assert exit_with_launcher() is False
