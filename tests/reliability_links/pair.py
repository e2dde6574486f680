"""A simulator + autopilot pair whose processes the test holds (to kill, restart or wait for
them), with the ground station of ``tests.stack`` attached, and the helpers the reliability
tests share."""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from gcs_scripts.link import Link, LinkError, connect
from quadsitl import launcher
from quadsitl.mission_item import MissionItem
from quadsitl.ports import instance_ports
from tests.conftest import REPO, Proc, free_instance
from tests.stack import MAV, Vehicle, autopilot_args, simulator_args

LAT0, LON0 = 473977420, 85455940      # the simulator's default home, degrees × 1e7
GRA = MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


@dataclass
class Pair:
    instance: int
    ap: Proc
    sim: Proc
    vehicle: Vehicle


def start_autopilot(spawn, instance: int, *args: str) -> Proc:
    return spawn(*autopilot_args(instance, *args))


def start_simulator(spawn, instance: int, *args: str, speed: str = "max") -> Proc:
    return spawn(*simulator_args(instance, *args, speed=speed))


def start_pair(spawn, ap_args=(), sim_args=(), speed: str = "max") -> Pair:
    i = free_instance()
    ap = start_autopilot(spawn, i, *ap_args)
    sim = start_simulator(spawn, i, *sim_args, speed=speed)
    return Pair(i, ap, sim, Vehicle(i))


def link(v: Vehicle) -> Link:
    """The vehicle's ground-station connection as the operator tools' Link."""
    return Link(conn=v.gcs, url="test", target_system=v.sysid, target_component=1)


def wait_exit(p: Proc, timeout_s: float, v: Vehicle | None = None) -> int:
    """The process's exit status; ``v`` keeps being pumped (heartbeats go on) meanwhile."""
    deadline = time.monotonic() + timeout_s
    while p.popen.poll() is None:
        if time.monotonic() > deadline:
            raise AssertionError(f"{p.args[:2]} still running after {timeout_s} s")
        if v is not None:
            v.pump()
        else:
            time.sleep(0.01)
    return p.popen.returncode


def survey(n: int, alt_m: float = 10.0, seed: int = 0) -> list[MissionItem]:
    """``n`` waypoints on a lawnmower pattern about 10 m apart; ``seed`` shifts every one (so
    two surveys of the same size can be told apart item for item)."""
    items = []
    for k in range(n):
        row, col = divmod(k, 10)
        col = col if row % 2 == 0 else 9 - col
        items.append(MissionItem(k, GRA, MAV.MAV_CMD_NAV_WAYPOINT, param1=float(seed % 7),
                                 x=LAT0 + 900 * row + seed, y=LON0 + 1300 * col + seed,
                                 z=alt_m + 0.5 * (k % 3)))
    return items


def item_keys(items) -> list[tuple]:
    return [(it.seq, it.command, it.frame, it.x, it.y, it.z, it.param1) for it in items]


class LoggedProc:
    """A child process whose output goes to a file, readable while it runs (``output``)."""

    def __init__(self, args: list[str], log_path: Path):
        """``args``: a whole command line (quadsitl.launcher's), or what follows the Python
        executable."""
        cmd = list(args) if sys.executable in args else [sys.executable, *args]
        self.args, self.log_path = launcher.python_args(cmd), log_path
        self._log = open(log_path, "w")
        self.popen = launcher.start_process(cmd, self._log, cwd=REPO, text=True)

    def output(self) -> str:
        return self.log_path.read_text()

    def wait_output(self, text: str, timeout_s: float, v: Vehicle | None = None) -> float:
        """Wall seconds until ``text`` appeared in the output; ``v`` is pumped meanwhile."""
        t0 = time.monotonic()
        while text not in self.output():
            if time.monotonic() - t0 > timeout_s:
                raise AssertionError(f"{text!r} not in {self.args[:2]}'s output after "
                                     f"{timeout_s} s:\n{self.output()[-2000:]}")
            if v is not None:
                v.pump()
            else:
                time.sleep(0.02)
        return time.monotonic() - t0

    def kill(self) -> None:
        self.popen.send_signal(signal.SIGKILL)
        self.popen.wait(10)

    def stop(self) -> int:
        if self.popen.poll() is None:
            self.popen.terminate()
            try:
                self.popen.wait(10)
            except subprocess.TimeoutExpired:
                self.kill()
        self._log.close()
        return self.popen.returncode


def pump_for(v: Vehicle, seconds: float) -> None:
    """Keep the ground station going (receiving, heartbeating) for ``seconds`` of wall time."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        v.pump()


def connect_autopilot(spawn, *args: str, instance: int | None = None,
                      timeout_s: float = 60.0):
    """An autopilot alone (no simulator) and a ground station connected to it directly:
    (instance, process, gcs_scripts Link). Another suite on this machine may take the free
    instance between our check and the autopilot's bind: then another instance, unless
    ``instance`` is given."""
    for attempt in range(3):
        i = free_instance() if instance is None else instance
        proc = start_autopilot(spawn, i, *args)
        deadline = time.monotonic() + timeout_s
        while proc.popen.poll() is None and time.monotonic() < deadline:
            try:
                return i, proc, connect(f"udpout:127.0.0.1:{instance_ports(i).gcs}",
                                        timeout_s=2.0, target_system=1 + i)
            except LinkError:
                continue
        _, out = proc.stop()
        if instance is not None or "Address already in use" not in out or attempt == 2:
            raise AssertionError(f"autopilot {i} not answering: {out[-2000:]}")
    raise AssertionError("unreachable")
