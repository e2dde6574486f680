"""Starting a vehicle: the one place that writes the autopilot's and the simulator's command
lines, starts and stops the two processes, and picks a free instance for them.

A vehicle is two processes, ``python -m autopilot --instance I …`` and ``python -m simulator
--instance I …``, on instance I's ports (``quadsitl.ports.instance_ports``). A
``VehicleSpec`` says everything its launchers vary; ``vehicle_commands`` turns it into the two
command lines (nothing of the vehicle is imported here: it only writes them), and
``start_vehicle`` / ``stop_vehicle`` run them::

    spec = VehicleSpec(instance=free_instance(range(40, 80)), speed="max", quiet=True)
    procs = start_vehicle(spec, ap_out=f, sim_out=f)
    ...                                  # a ground station on spec.ports.gcs
    stop_vehicle(procs)
    release_instance(spec.instance)

Pinning: ``cores`` puts both processes under ``taskset -c CORES``, so each is on its CPUs
from its first instruction: a process decides at start-up whether to busy-poll its lockstep
partner (autopilot/node.py, simulator/node.py ``spin_s``), and one pinned only afterwards
spins on the core its partner needs. ``quadsitl.cores`` says when to pin.
"""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass

from quadsitl.lifetime import child_env
from quadsitl.ports import InstancePorts, claim_instance, instance_ports, release_instance
from quadsitl.processes import stop_processes

__all__ = ["VehicleSpec", "autopilot_command", "simulator_command", "vehicle_commands",
           "pin_prefix", "python_args", "process_name", "start_process", "start_vehicle",
           "stop_vehicle", "free_instance", "release_instance"]

Params = Mapping[str, object] | Sequence[str]     # {NAME: value} or ["NAME=VALUE", …]
Triple = str | Sequence[float]                    # "N,E,D" as typed, or three numbers


@dataclass
class VehicleSpec:
    """One vehicle's two processes. None / empty: the option is not given (the process's
    default)."""
    instance: int = 0
    airframe: str | None = None          # --airframe of both processes
    sim_airframe: str | None = None      # the simulator's, when it flies another airframe file
    speed: str | float | None = None     # simulator --speed: a factor or "max"
    seed: int | None = None              # simulator --seed (sensor noise)
    home: Triple | None = None           # simulator --home LAT,LON,ALT
    wind: Triple | None = None           # simulator --wind N,E,D (m/s)
    sim_params: Params = ()              # simulator --param (SIM_*)
    controller: int | None = None        # autopilot --param QS_CTRL=… (0 pid, 1 composite, 2 nmpc)
    params: Params = ()                  # autopilot --param, after QS_CTRL (so they win)
    storage_dir: str | None = None       # autopilot --storage-dir
    log_dir: str | None = None           # autopilot --log-dir (MCAP flight logs)
    foxglove_port: int | None = None     # autopilot --foxglove-port (live view)
    quiet: bool = False                  # --quiet for both
    ap_args: Sequence[str] = ()          # more autopilot arguments, last
    sim_args: Sequence[str] = ()         # more simulator arguments, last
    cores: Collection[int] | None = None   # both processes on these CPUs (taskset), from start

    @property
    def ports(self) -> InstancePorts:
        return instance_ports(self.instance)

    @property
    def sysid(self) -> int:
        return 1 + self.instance


def _params(params: Params) -> list[str]:
    items = [f"{k}={v}" for k, v in params.items()] if isinstance(params, Mapping) \
        else list(params)
    return [a for item in items for a in ("--param", item)]


def _triple(value: Triple) -> str:
    return value if isinstance(value, str) else ",".join(str(float(v)) for v in value)


def pin_prefix(cores: Collection[int] | None) -> list[str]:
    """``taskset -c CORES`` before a command (nothing for None)."""
    if cores is None:
        return []
    return ["taskset", "-c", ",".join(str(c) for c in sorted(cores))]


def autopilot_command(spec: VehicleSpec) -> list[str]:
    s = spec
    cmd = [sys.executable, "-m", "autopilot", "--instance", str(s.instance)]
    if s.airframe is not None:
        cmd += ["--airframe", s.airframe]
    if s.storage_dir is not None:
        cmd += ["--storage-dir", s.storage_dir]
    if s.quiet:
        cmd.append("--quiet")
    if s.controller is not None:
        cmd += ["--param", f"QS_CTRL={int(s.controller)}"]
    cmd += _params(s.params)
    if s.log_dir:
        cmd += ["--log-dir", s.log_dir]
    if s.foxglove_port:
        cmd += ["--foxglove-port", str(s.foxglove_port)]
    return pin_prefix(s.cores) + cmd + list(s.ap_args)


def simulator_command(spec: VehicleSpec) -> list[str]:
    s = spec
    cmd = [sys.executable, "-m", "simulator", "--instance", str(s.instance)]
    if s.speed is not None:
        cmd += ["--speed", str(s.speed)]
    airframe = s.sim_airframe or s.airframe
    if airframe is not None:
        cmd += ["--airframe", airframe]
    if s.seed is not None:
        cmd += ["--seed", str(s.seed)]
    if s.quiet:
        cmd.append("--quiet")
    if s.home:
        cmd += ["--home", _triple(s.home)]
    if s.wind is not None and s.wind != "":
        cmd += ["--wind", _triple(s.wind)]
    cmd += _params(s.sim_params)
    return pin_prefix(s.cores) + cmd + list(s.sim_args)


def vehicle_commands(spec: VehicleSpec) -> tuple[list[str], list[str]]:
    """(autopilot, simulator) command lines; start them in this order (the autopilot binds,
    PX4 style)."""
    return autopilot_command(spec), simulator_command(spec)


def python_args(cmd: Sequence[str]) -> list[str]:
    """The arguments after the interpreter (past a ``taskset`` prefix)."""
    cmd = list(cmd)
    return cmd[cmd.index(sys.executable) + 1:] if sys.executable in cmd else cmd[1:]


def process_name(cmd: Sequence[str]) -> str:
    """"autopilot", "simulator", or what follows the interpreter."""
    args = python_args(cmd)
    if args[:1] == ["-m"] and len(args) > 1:
        return args[1]
    return args[0] if args else ""


def start_process(cmd: Sequence[str], out=None, *, env: dict | None = None,
                  cwd: str | None = None, text: bool = False) -> subprocess.Popen:
    """One of a vehicle's processes. ``out``: its stdout, stderr with it (a file, or
    subprocess.PIPE); None: both inherit ours. ``env`` (default ours) names this process as
    its launcher (quadsitl.lifetime)."""
    return subprocess.Popen(list(cmd), stdout=out,
                            stderr=None if out is None else subprocess.STDOUT,
                            env=child_env(env), cwd=cwd, text=text)


def start_vehicle(spec: VehicleSpec | None, ap_out=None, sim_out=None, *,
                  env: dict | None = None, cwd: str | None = None, text: bool = False,
                  commands: tuple[Sequence[str], Sequence[str]] | None = None
                  ) -> list[subprocess.Popen]:
    """[autopilot, simulator] of ``spec`` (or the given ``commands``), the autopilot first;
    ``*_out`` as ``start_process``. If one cannot start, the other is stopped again."""
    ap_cmd, sim_cmd = commands if commands is not None else vehicle_commands(spec)
    procs: list[subprocess.Popen] = []
    try:
        for cmd, out in ((ap_cmd, ap_out), (sim_cmd, sim_out)):
            procs.append(start_process(cmd, out, env=env, cwd=cwd, text=text))
    except OSError:
        stop_vehicle(procs)
        raise
    return procs


def stop_vehicle(procs: list[subprocess.Popen], timeout_s: float = 10.0,
                 sig: int = signal.SIGINT) -> list[int]:
    """SIGINT (or SIGTERM) to each still running, a kill after ``timeout_s``; the exit codes."""
    return stop_processes(procs, timeout_s, sig)


def free_instance(candidates: Iterable[int], *, taken: Collection[int] = frozenset(),
                  start_at: int | None = None, wait_s: float = 0.0,
                  retry_s: float = 0.1) -> int | None:
    """The first of ``candidates`` (from ``start_at`` on, round the end) not in ``taken``
    whose four ports are free and not leased, now leased to this process
    (``quadsitl.ports.claim_instance``) until ``release_instance``. With every one busy it
    tries again each ``retry_s`` for ``wait_s``; then None."""
    order = list(candidates)
    if start_at is not None and start_at in order:
        k = order.index(start_at)
        order = order[k:] + order[:k]
    order = [i for i in order if i not in taken]
    end = time.monotonic() + wait_s
    while True:
        i = claim_instance(order)
        if i is not None or time.monotonic() >= end:
            return i
        time.sleep(retry_s)
