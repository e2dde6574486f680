"""Timing budget (issue #9 item 4): compute time of each of the autopilot's loops against its
period, for each controller (QS_CTRL 0 pid, 1 composite, 2 nmpc), so a user can tell whether
the flight stack fits a companion computer.

Flies the bench's standard mission (bench/bench_120s.plan, bench/flight.py; lockstep,
``--speed max``, EKF on) once per controller and reads the table the autopilot prints at exit
(its perf counters: one ``perf_counter`` stamp between stages, ``AutopilotNode.timing_rows``).
``python bench/suite.py`` prints the same rows among everything else.
Prints per loop its period and p50 / p99 / max compute in µs and p99 as % of the period, the
three controllers side by side, the machine, and what the instrumentation itself costs.

The node is single-threaded: every stage runs inside one 4 ms sensor tick whatever its own
period, so the verdict is the whole cycle's p99 (and max) against the tick. Times are wall
time on this (shared, loaded) machine: preemption by other processes lands in p99 and max.

Usage: python bench/timing_budget.py [--quick] [--json OUT]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from bench import mission  # noqa: E402
from bench.flight import CONTROLLERS, fly_plan  # noqa: E402

# What the stage counters add per cycle to the cycle/answer counters the node had before:
# perf_counter stamps (four between stages, one before each read) and list appends (input,
# predict, controller, output, fusion, telemetry, and the outer loop every 2nd cycle).
STAMPS_PER_CYCLE, ADDS_PER_CYCLE = 5, 6.5


def machine() -> str:
    model = "unknown CPU"
    try:
        with open("/proc/cpuinfo") as f:
            model = next(line.split(":", 1)[1].strip() for line in f
                         if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    load = os.getloadavg()
    return (f"{model}, {os.cpu_count()} logical CPUs, {platform.system()} "
            f"{platform.release()}, Python {platform.python_version()}; "
            f"load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} (1/5/15 min)")


def instrumentation_cost_us(n: int = 200_000) -> tuple[float, float]:
    """(one ``perf_counter`` stamp, one ``list.append`` of a difference) in µs, each net of
    the loop it is measured in (best of five)."""
    samples: list[float] = []
    add, clock = samples.append, time.perf_counter
    best = [math.inf, math.inf, math.inf]
    for _ in range(5):
        t0 = clock()
        for _ in range(n):
            pass
        t1 = clock()
        for _ in range(n):
            clock()
        t2 = clock()
        for _ in range(n):
            add(t2 - t1)
        t3 = clock()
        samples.clear()
        best = [min(b, v) for b, v in zip(best, (t1 - t0, t2 - t1, t3 - t2))]
    loop = best[0]
    return (best[1] - loop) / n * 1e6, (best[2] - loop) / n * 1e6


def run(name: str, ctrl: int, quick: bool) -> dict:
    r = fly_plan(mission.load(quick), ctrl)
    if not r["budget"]:
        raise RuntimeError(f"{name}: no timing table in the autopilot's output:\n"
                           f"{r['ap_out'][-2000:]}")
    return {"controller": name, "rtf": r["rtf"], "sim_s": r["sim_s"], "rows": r["budget"]}


def cell(row: dict | None) -> str:
    if row is None:
        return f"{'—':>30}"
    return (f"{row['p50_us']:>8.0f}{row['p99_us']:>8.0f}{row['max_us']:>8.0f}"
            f"{row['p99_pct']:>6.1f}")


def print_table(results: list[dict]) -> None:
    loops: list[str] = []
    for res in results:
        loops += [k for k in res["rows"] if k not in loops]
    loops.sort(key=lambda k: k == "whole cycle")   # the verdict's row last
    head = f"{'loop':<40}{'period ms':>10}"
    sub = f"{'':<40}{'':>10}"
    for res in results:
        name = f"{res['controller']} (QS_CTRL {dict(CONTROLLERS)[res['controller']]})"
        head += f"  {name:^30}"
        sub += f"  {'p50':>8}{'p99':>8}{'max':>8}{'%':>6}"
    print(head)
    print(sub)
    for loop in loops:
        periods = {round(res["rows"][loop]["period_ms"], 3) for res in results
                   if loop in res["rows"]}
        period = "/".join(f"{p:g}" for p in sorted(periods))
        line = f"{loop[:39]:<40}{period:>10}"
        for res in results:
            line += "  " + cell(res["rows"].get(loop))
        print(line)
    print("p50/p99/max: compute per run of the loop, µs (wall clock); %: p99 as a percentage "
          "of the loop's period.")
    print("controller update: pid = attitude + rate loop + mixer (its position loop is in the "
          "outer loop); composite and nmpc run their whole cascade here, the NMPC solving every "
          "QS_NMPC_TS (the 'NMPC solve' row) and holding in between; the PID flies the ground.")
    print("NMPC solve runs inside one sensor tick: its p99 must fit the 4 ms tick, not only "
          "its own period.")
    for res in results:
        nmpc = res["rows"].get("NMPC solve")
        if nmpc is not None:
            print(f"NMPC solves timed: {nmpc['n']} (the solver's own clock; a solve over "
                  f"QS_NMPC_BUDGET hands the flight to the PID, with QS_NMPC_RETRY 0 until "
                  f"disarmed)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="the short mission (takeoff, one leg, land) instead of the 120 s one")
    ap.add_argument("--json", metavar="OUT", help="write the results as JSON here")
    args = ap.parse_args()
    print(f"machine: {machine()}")
    started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    results = [run(name, ctrl, args.quick) for name, ctrl in CONTROLLERS]
    flown = "the short mission" if args.quick else "the standard mission"
    print(f"flights: {flown} ({os.path.basename(mission.PLAN_PATH)}); lockstep --speed max; "
          f"started {started}; speed "
          + ", ".join(f"{r['controller']} {r['rtf']:.1f}× real time" for r in results))
    print(f"machine at the end: {machine()}")
    print()
    print_table(results)
    print()
    for res in results:
        cyc = res["rows"].get("whole cycle")
        if cyc is None:
            continue
        fits = cyc["p99_us"] < cyc["period_ms"] * 1e3
        print(f"{res['controller']:>9}: whole cycle p99 {cyc['p99_us']:.0f} us, max "
              f"{cyc['max_us']:.0f} us of a {cyc['period_ms']:.1f} ms tick: "
              f"{'fits' if fits else 'does NOT fit'} at p99 "
              f"({cyc['p99_pct']:.0f} % of the budget on this machine)")
    stamp_us, add_us = instrumentation_cost_us()
    pid_cycle = results[0]["rows"].get("whole cycle", {}).get("p50_us", math.nan)
    extra = STAMPS_PER_CYCLE * stamp_us + ADDS_PER_CYCLE * add_us
    print(f"instrumentation: a perf_counter stamp {stamp_us * 1e3:.0f} ns, an append "
          f"{add_us * 1e3:.0f} ns; the stage counters add {STAMPS_PER_CYCLE} stamps and "
          f"{ADDS_PER_CYCLE:g} appends per cycle ≈ {extra:.2f} us = "
          f"{extra / pid_cycle * 100:.2f} % of the pid cycle p50 ({pid_cycle:.0f} us)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"machine": machine(), "quick": args.quick, "results": results,
                       "instrumentation_us_per_cycle": extra}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
