"""Simulator speed, measured side by side in one run.

1. physics steps/s of the compiled RK4 stepper alone (4 × 1 kHz substeps per 250 Hz tick);
2. lockstep round trips/s: the real simulator process at --speed max against a trivial
   pymavlink responder that answers every HIL_SENSOR with HIL_ACTUATOR_CONTROLS, both pinned to
   one core (the contract's target: ≥ 5,000/s = 20× real time at 250 Hz) and unpinned.

Usage: python bench/sim_speed.py [--seconds S]
"""
from __future__ import annotations

import argparse
import os
import signal
import socket
import sys
import time

from pymavlink.dialects.v20 import common as mavlink2

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from bench.flight import bench_instance  # noqa: E402
from quadsitl.airframe import load_airframe  # noqa: E402
from quadsitl.launcher import (VehicleSpec, release_instance, simulator_command,  # noqa: E402
                               start_process, stop_vehicle)
from quadsitl.ports import instance_ports  # noqa: E402
from simulator.dynamics import IU_CMD, IU_EFF, Stepper, resting_state  # noqa: E402

TICK_HZ = 250.0


def physics_steps_per_s(seconds: float, compiled: bool = True) -> float:
    af = load_airframe()
    s = Stepper(af, 1.0 / TICK_HZ, 4, compiled=compiled)
    if s.compiled != compiled:
        return float("nan")
    s.x[:] = resting_state(af)
    s.u[IU_EFF] = 1.0
    s.u[IU_CMD] = 0.72
    n = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(1000):
            s.step()
        n += 1000
    return n / (time.perf_counter() - t0)


def lockstep_round_trips_per_s(seconds: float, core: int | None) -> tuple[float, float]:
    """(round trips per wall second, simulated seconds per wall second)."""
    instance = bench_instance()
    port = instance_ports(instance).sim
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(10.0)
    if core is not None:
        os.sched_setaffinity(0, {core})
    sim = start_process(simulator_command(VehicleSpec(
        instance, speed="max", quiet=True, cores=None if core is None else {core})), cwd=REPO)
    mav = mavlink2.MAVLink(None, srcSystem=1 + instance, srcComponent=1)
    controls = [0.0] * 16
    trips = 0
    first_us = last_us = None
    t_start = None
    try:
        while True:
            data, addr = sock.recvfrom(65535)
            for m in mav.parse_buffer(data) or []:
                if m.get_type() != "HIL_SENSOR":
                    continue
                sock.sendto(mavlink2.MAVLink_hil_actuator_controls_message(
                    m.time_usec, controls, 1, 1).pack(mav), addr)
                if t_start is None:
                    t_start, first_us = time.perf_counter(), m.time_usec
                else:
                    trips += 1
                last_us = m.time_usec
            if t_start is not None and time.perf_counter() - t_start >= seconds:
                break
        wall = time.perf_counter() - t_start
    finally:
        stop_vehicle([sim], 10.0, signal.SIGTERM)
        sock.close()
        release_instance(instance)
        os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))
    return trips / wall, (last_us - first_us) * 1e-6 / wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="wall seconds per measurement")
    args = ap.parse_args()
    steps = physics_steps_per_s(args.seconds)
    steps_vm = physics_steps_per_s(args.seconds, compiled=False)
    one_core, one_core_rt = lockstep_round_trips_per_s(args.seconds, core=0)
    two_core, two_core_rt = lockstep_round_trips_per_s(args.seconds, core=None)
    print(f"{'measurement':<46}{'per second':>12}{'× real time':>13}")
    print(f"{'physics steps alone, compiled to C':<46}{steps:>12,.0f}{steps / TICK_HZ:>13.1f}")
    print(f"{'physics steps alone, casadi SX interpreter':<46}{steps_vm:>12,.0f}"
          f"{steps_vm / TICK_HZ:>13.1f}")
    print(f"compiled / interpreted physics: {steps / steps_vm:.1f}×  (a step is 4×RK4 at 1 kHz)")
    print(f"{'lockstep round trips, both on one core':<46}{one_core:>12,.0f}{one_core_rt:>13.1f}")
    print(f"{'lockstep round trips, unpinned (2 cores)':<46}{two_core:>12,.0f}{two_core_rt:>13.1f}")
    print(f"round trip / physics step cost ratio (one core): {steps / one_core:.1f}")
    print(f"target ≥ 5,000 round trips/s on one core: {'met' if one_core >= 5000 else 'NOT met'}")


if __name__ == "__main__":
    main()
