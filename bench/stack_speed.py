"""Whole-stack speed: the standard mission (bench/bench_120s.plan) with the cascaded PID,
lockstep at --speed max with the EKF on, measured side by side in one run with the processes
unpinned (free to use both cores) and both pinned to one core (bench/flight.py flies it).

Prints simulated seconds per wall second, the autopilot's compute per sensor cycle
(p50/mean/p99) and until its answer left, and the simulator's step, from their own perf
counters. ``python bench/suite.py`` prints this among everything else.

Usage: python bench/stack_speed.py [--quick]
"""
from __future__ import annotations

import argparse
import os
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from bench import mission  # noqa: E402
from bench.flight import fly_plan  # noqa: E402

TICK_HZ = 250.0   # HIL_SENSOR rate
PID_TARGET = 25.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the short mission (≈ 30 s simulated)")
    args = ap.parse_args()
    plan = mission.load(args.quick)
    rows = [("unpinned (2 cores)", fly_plan(plan)), ("both on core 0", fly_plan(plan, cores={0}))]
    print(f"{'processes':<20}{'sim s':>7}{'wall s':>8}{'× real':>8}{'wall/tick':>11}"
          f"{'AP cycle p50/mean/p99':>24}{'AP answer p50':>15}{'sim step p50':>14}")
    for name, r in rows:
        tick_us = r["wall_s"] / (r["sim_s"] * TICK_HZ) * 1e6
        print(f"{name:<20}{r['sim_s']:>7.1f}{r['wall_s']:>8.2f}{r['rtf']:>8.1f}"
              f"{tick_us:>8.0f} us{r['cycle_p50_us']:>9.0f}/{r['cycle_mean_us']:.0f}/"
              f"{r['cycle_p99_us']:.0f} us{r['answer_p50_us']:>12.0f} us"
              f"{r['sim_step_p50_us']:>11.0f} us")
    print("wall/tick: wall time per simulated 4 ms tick; AP answer: HIL_SENSOR in → "
          "HIL_ACTUATOR_CONTROLS out; sim step: controls in → next HIL_SENSOR out")
    print(f"ratio unpinned / one core: {rows[0][1]['rtf'] / rows[1][1]['rtf']:.2f}")
    best = max(r["rtf"] for _, r in rows)
    print(f"target ≥ {PID_TARGET:g}× real time: {'met' if best >= PID_TARGET else 'NOT met'} "
          f"(best {best:.1f}×)")


if __name__ == "__main__":
    main()
