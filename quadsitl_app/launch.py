"""Starting a vehicle as ``quadsitl run`` and ``quadsitl fly`` do: the autopilot and the
simulator of instance I as two processes, with the options both commands share."""
from __future__ import annotations

import os
import subprocess
import sys

from autopilot.control import CONTROLLER_NAMES
from quadsitl.lifetime import child_env
from quadsitl.processes import stop_processes


def vehicle_commands(args, i: int) -> tuple[list[str], list[str]]:
    sim = [sys.executable, "-m", "simulator", "--instance", str(i), "--speed", args.speed,
           "--airframe", args.airframe, "--seed", str(args.seed + i)]
    if args.home:
        sim += ["--home", args.home]
    if args.wind:
        sim += ["--wind", args.wind]
    ap = [sys.executable, "-m", "autopilot", "--instance", str(i), "--airframe", args.airframe,
          "--storage-dir", os.path.join(args.storage_dir, f"instance-{i}")]
    ctrl = getattr(args, "controller", "pid")
    if ctrl != "pid":
        ap += ["--param", f"QS_CTRL={CONTROLLER_NAMES.index(ctrl)}"]
    for p in args.param:
        ap += ["--param", p]
    log_dir = vehicle_log_dir(args, i)
    if log_dir:
        ap += ["--log-dir", log_dir]
    port = foxglove_port(args, i)
    if port:
        ap += ["--foxglove-port", str(port)]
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
    both processes on that core only (set before they start, so they see it at once)."""
    sim_cmd, ap_cmd = vehicle_commands(args, i)
    pin = None if core is None else (lambda: os.sched_setaffinity(0, {core}))
    procs = []
    try:
        for cmd, extra, out in ((ap_cmd, ap_extra, ap_out), (sim_cmd, sim_extra, sim_out)):
            procs.append(subprocess.Popen(cmd + list(extra), stdout=out,
                                          stderr=None if out is None else subprocess.STDOUT,
                                          preexec_fn=pin, env=child_env()))
    except OSError:
        stop_processes(procs)
        raise
    return procs
