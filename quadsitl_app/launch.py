"""Starting a vehicle as ``quadsitl run`` and ``quadsitl fly`` do: the autopilot and the
simulator of instance I as two processes, with the options both commands share (the command
lines themselves: quadsitl.launcher)."""
from __future__ import annotations

import os
import subprocess

from autopilot.control import CONTROLLER_NAMES
from quadsitl.launcher import VehicleSpec
from quadsitl.launcher import start_vehicle as start_spec
from quadsitl.launcher import vehicle_commands as spec_commands


def vehicle_spec(args, i: int, ap_extra=(), sim_extra=(), core: int | None = None
                 ) -> VehicleSpec:
    """Vehicle ``i`` of the command line ``args``."""
    ctrl = getattr(args, "controller", "pid")
    return VehicleSpec(
        instance=i, airframe=args.airframe, speed=args.speed, seed=args.seed + i,
        home=args.home or None, wind=args.wind or None,
        storage_dir=os.path.join(args.storage_dir, f"instance-{i}"),
        controller=None if ctrl == "pid" else CONTROLLER_NAMES.index(ctrl),
        params=list(args.param), log_dir=vehicle_log_dir(args, i),
        foxglove_port=foxglove_port(args, i), ap_args=tuple(ap_extra),
        sim_args=tuple(sim_extra), cores=None if core is None else {core})


def vehicle_commands(args, i: int) -> tuple[list[str], list[str]]:
    """(simulator, autopilot) command lines of vehicle ``i``."""
    ap, sim = spec_commands(vehicle_spec(args, i))
    return sim, ap


def foxglove_port(args, i: int) -> int | None:
    """Vehicle ``i``'s live-view port: the first vehicle gets the one asked for (Foxglove's
    default unless given), the next ones the ports after it."""
    base = getattr(args, "foxglove", None)
    if not base:
        return None
    return base + i - args.instance


def vehicle_log_dir(args, i: int) -> str | None:
    if not getattr(args, "log_dir", None):
        return None
    if getattr(args, "count", 1) > 1:
        return os.path.join(args.log_dir, f"instance-{i}")
    return args.log_dir


def start_vehicle(args, i: int, ap_out=None, sim_out=None, ap_extra=(), sim_extra=(),
                  core: int | None = None) -> list[subprocess.Popen]:
    """Start vehicle ``i``: the autopilot first (it binds, PX4 style), then the simulator.
    ``*_out``: a file for the process's stdout and stderr (default: inherit ours); ``core``:
    both processes on that core only (from their start, so they see it at once)."""
    return start_spec(vehicle_spec(args, i, ap_extra, sim_extra, core), ap_out, sim_out)
