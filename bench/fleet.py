"""Many vehicles at once: ``quadsitl run --count N --speed max`` (as an operator starts a
fleet), every vehicle armed and hovering (5 m up), then the simulated seconds all of them
advance together per wall second — the aggregate real-time factor — and the spread between
the fastest and slowest vehicle. Lockstep keeps each pair in step; the pairs compete for the
cores, so on 2 cores the aggregate is bounded by what one or two pairs reach alone.

Usage: python bench/fleet.py [--counts 1,2,4,8] [--window S]
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from bench.flight import BENCH_FIRST_INSTANCE, BENCH_INSTANCES  # noqa: E402
from gcs_scripts.link import LinkError, connect  # noqa: E402
from gcs_scripts.sim_control import SimControl  # noqa: E402
from gcs_scripts.sitl import SitlError, SitlVehicle  # noqa: E402
from quadsitl.launcher import pin_prefix, start_process, stop_vehicle  # noqa: E402
from quadsitl.ports import instance_ports, port_free  # noqa: E402

NAN = float("nan")
HOVER_ALT_M = 5.0
STARTUP_TIMEOUT_S = 180.0   # N vehicles' worth of imports and casadi set-up on 2 cores


class FleetMember(SitlVehicle):
    """A SitlVehicle on a process pair someone else started (here ``quadsitl run``)."""

    def start(self, timeout_s: float = STARTUP_TIMEOUT_S) -> "FleetMember":
        self.control = SimControl(self.instance)
        end = time.monotonic() + timeout_s
        while self.link is None:
            try:
                self.link = connect(f"udpout:127.0.0.1:{instance_ports(self.instance).gcs}",
                                    timeout_s=1.0, target_system=self.sysid)
            except LinkError:
                if time.monotonic() > end:
                    raise SitlError(f"vehicle {self.instance} did not answer") from None
        return self


def free_block(n: int) -> int:
    """The first instance from BENCH_FIRST_INSTANCE with ``n`` consecutive free instances."""
    for first in range(BENCH_FIRST_INSTANCE, BENCH_FIRST_INSTANCE + BENCH_INSTANCES - n + 1):
        if all(port_free(p) for i in range(first, first + n) for p in instance_ports(i)):
            return first
    raise SitlError(f"no {n} consecutive free vehicle instances from {BENCH_FIRST_INSTANCE}")


def start_fleet(n: int, first: int, storage_dir: str, out, pinned: bool
                ) -> list[subprocess.Popen]:
    """``quadsitl run --count n``; ``pinned``: instead one ``quadsitl run`` per vehicle under
    ``taskset`` on core k mod CPUs — a process alone on its CPU set does not busy-poll the
    lockstep link (autopilot/node.py, simulator/node.py ``spin_s``), which with more pairs
    than cores only burns the time another pair needed."""
    run = [sys.executable, "-c", "import sys; from quadsitl_app.cli import main; sys.exit(main())",
           "run", "--speed", "max", "--storage-dir", storage_dir]
    if not pinned:
        groups = [([], ["--count", str(n), "--instance", str(first)])]
    else:
        cpus = sorted(os.sched_getaffinity(0))
        groups = [(pin_prefix({cpus[k % len(cpus)]}), ["--instance", str(first + k)])
                  for k in range(n)]
    return [start_process(pin + run + args, out, cwd=REPO) for pin, args in groups]


def stop_fleet(procs: list[subprocess.Popen]) -> None:
    stop_vehicle(procs, 60.0, signal.SIGINT)     # quadsitl run stops its vehicles cleanly


def hover_all(vehicles: list[FleetMember], alt_m: float) -> None:
    """Arm all, send all up, then wait until every one is at ``alt_m``: they climb together."""
    bit = mavlink2.MAV_SYS_STATUS_PREARM_CHECK
    for v in vehicles:
        v.wait(lambda v=v: (s := v.last.get("SYS_STATUS")) is not None
               and s.onboard_control_sensors_health & bit, 120.0, "pre-arm checks")
        home = v.home_alt_m()
        if v.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0:
            raise SitlError(f"vehicle {v.instance}: arming refused")
        if v.command(mavlink2.MAV_CMD_NAV_TAKEOFF, *[NAN] * 6, home + alt_m) != 0:
            raise SitlError(f"vehicle {v.instance}: takeoff refused")
    for v in vehicles:
        v.wait(lambda v=v: v.truth and -v.truth[-1][3] > alt_m - 0.5, 300.0, "climb")


def sim_times_s(vehicles: list[FleetMember]) -> list[float]:
    for v in vehicles:
        v.control.poll()
    return [v.sim_time_s() for v in vehicles]


def fleet_rtf(n: int, window_s: float, pinned: bool = False, alt_m: float = HOVER_ALT_M
              ) -> dict:
    """Aggregate and per-vehicle real-time factor of ``n`` vehicles hovering together."""
    first = free_block(n)
    with tempfile.TemporaryDirectory(prefix="quadsitl-fleet-") as tmp, \
            tempfile.TemporaryFile("w+") as out:
        procs = start_fleet(n, first, tmp, out, pinned)
        vehicles = [FleetMember(instance=first + k) for k in range(n)]
        try:
            for v in vehicles:
                v.start()
            hover_all(vehicles, alt_m)
            wall0, sim0 = time.monotonic(), sim_times_s(vehicles)
            while time.monotonic() - wall0 < window_s:
                for v in vehicles:      # keep every link read and our heartbeats going
                    v.pump(0.0)
                time.sleep(0.005)
            wall1, sim1 = time.monotonic(), sim_times_s(vehicles)
        except BaseException:
            stop_fleet(procs)
            out.seek(0)
            print(out.read()[-3000:], file=sys.stderr)
            raise
        finally:
            for v in vehicles:
                v.stop()
        stop_fleet(procs)
    wall = wall1 - wall0
    each = [(b - a) / wall for a, b in zip(sim0, sim1)]
    return {"count": n, "pinned": pinned, "first_instance": first, "wall_s": wall,
            "aggregate_rtf": sum(each), "min_rtf": min(each), "max_rtf": max(each)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--counts", default="1,2,4,8", help="fleet sizes (default 1,2,4,8)")
    ap.add_argument("--window", type=float, default=10.0, help="wall seconds measured")
    ap.add_argument("--pinned", action="store_true",
                    help="one quadsitl run per vehicle, each pinned to a core")
    args = ap.parse_args()
    base = None
    print(f"{'vehicles':>8}{'aggregate × real':>18}{'per vehicle min–max':>22}{'vs N=1':>9}")
    for n in (int(c) for c in args.counts.split(",")):
        r = fleet_rtf(n, args.window, args.pinned)
        base = base or (r["aggregate_rtf"] if n == 1 else None)
        ratio = r["aggregate_rtf"] / base if base else math.nan
        print(f"{n:>8}{r['aggregate_rtf']:>18.1f}{r['min_rtf']:>13.1f}–{r['max_rtf']:<8.1f}"
              f"{ratio:>9.2f}")


if __name__ == "__main__":
    main()
