"""The bench suite (``make bench``): every figure of issue #11 measured in one run on this
machine and printed as one table, each against a stated baseline.

Sections (each measured by its own bench/ script, which also runs alone):
- mission: real-time factor of the standard 120 s mission (bench/bench_120s.plan) per
  controller, lockstep ``--speed max``, EKF on, a ground station connected (bench/flight.py);
  the PID's and the composite's flown three times each, in turns, the median flight standing
  for each (the lowest and highest beside it), and the PID once more with both processes on
  one core and once recording its flight log;
- budget: the autopilot's compute per loop, p50 / p99 against the loop's period, from the
  same flights (the table the autopilot prints at exit; bench/timing_budget.py);
- telemetry: what the connected ground station received during the PID flight, per simulated
  and per wall second (streams are scheduled in simulated time), and the sequence gaps;
- simulator: its step in that flight, physics steps/s alone, lockstep round trips against a
  trivial responder (bench/sim_speed.py);
- codec: MAVLink encode/decode per hot-path message, fast codec against pymavlink
  (bench/codec.py);
- solvers: NMPC and DMC solve times against the tick they run in (bench/solvers.py);
- fleet: aggregate real-time factor of N = 1, 2, 4, 8 vehicles hovering together, started by
  ``quadsitl run --count N`` and, for comparison, one pair per core (bench/fleet.py).

``--quick`` runs every row briefly (the short mission, short timings): the test suite runs it
so the bench never rots; its figures are not the bench's. ``--json OUT`` writes the rows.

Usage: python bench/suite.py [--quick] [--json OUT]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from bench import mission  # noqa: E402
from bench.codec import codec_costs  # noqa: E402
from bench.fleet import fleet_rtf  # noqa: E402
from bench.flight import CONTROLLERS, fly_plan  # noqa: E402
from bench.sim_speed import lockstep_round_trips_per_s, physics_steps_per_s  # noqa: E402
from bench.solvers import solver_figures  # noqa: E402
from bench.timing_budget import machine  # noqa: E402
from quadsitl.json_safe import json_safe  # noqa: E402

TICK_HZ = 250.0
TICK_US = 1e6 / TICK_HZ
# Issue #11's speed targets on a 2-core machine (lockstep over UDP, EKF on).
RTF_TARGETS = {"pid": 25.0, "composite": 10.0, "nmpc": 2.0}
FLEET_COUNTS = (1, 2, 4, 8)
# Flights per controller whose median flight stands for it: one flight moves by ±10 % on a
# shared VM, and the PID's and the composite's targets are the ones near their figures.
MISSION_FLIGHTS = {"pid": 3, "composite": 3, "nmpc": 1}


def row(section: str, name: str, values, unit: str, baseline: str, ratios, ratio_unit: str,
        target: str = "", met: bool | None = None) -> dict:
    """One line of the table: ``values`` in ``unit``; ``ratios`` the same figures against
    ``baseline`` (× or %)."""
    return {"section": section, "name": name, "values": [float(v) for v in values],
            "unit": unit, "baseline": baseline, "ratios": [float(r) for r in ratios],
            "ratio_unit": ratio_unit, "target": target, "met": met}


def mission_rows(quick: bool) -> tuple[list[dict], dict]:
    plan = mission.load(quick)
    runs = {name: [] for name, _ in CONTROLLERS}
    # Round after round, each controller in turn: a slow minute on this shared VM then falls
    # on every controller alike, not on all the flights of one.
    for k in range(1 if quick else max(MISSION_FLIGHTS.values())):
        for name, ctrl in CONTROLLERS:
            if k < MISSION_FLIGHTS[name]:
                runs[name].append(fly_plan(plan, ctrl))
    flights = {}
    for name, done in runs.items():
        done.sort(key=lambda f: f["rtf"])
        flights[name] = done[len(done) // 2]
    one_core = fly_plan(plan, 0, cores={0})
    logged = fly_plan(plan, 0, flight_log=True)
    rows = []
    for name, ctrl in CONTROLLERS:
        r, goal = flights[name]["rtf"], RTF_TARGETS[name]
        rows.append(row("mission", f"{name} (QS_CTRL {ctrl}), {flights[name]['sim_s']:.0f} s "
                        "simulated", [r], "sim s/wall s", "real time", [r], "×",
                        f"≥ {goal:g}×", r >= goal))
    for name, _ in CONTROLLERS:
        done = runs[name]
        if MISSION_FLIGHTS[name] < 2:
            continue
        low, high, median = done[0]["rtf"], done[-1]["rtf"], flights[name]["rtf"]
        n = f"{len(done)} flight" + ("s" if len(done) > 1 else "")
        rows.append(row("mission", f"{name}, lowest / highest of {n} (median above)",
                        [low, high], "sim s/wall s", f"{name} median",
                        [low / median, high / median], "×"))
    r = one_core["rtf"]
    rows.append(row("mission", "pid, both processes on one core", [r], "sim s/wall s",
                    "pid unpinned", [r / flights["pid"]["rtf"]], "×"))
    r = logged["rtf"]
    rows.append(row("mission", "pid, recording its flight log (--log-dir)", [r],
                    "sim s/wall s", "pid without", [r / flights["pid"]["rtf"]], "×"))
    return rows, flights | {"pid one core": one_core, "pid logged": logged}


def budget_rows(flights: dict) -> list[dict]:
    rows = []
    for name, _ in CONTROLLERS:
        for loop, b in flights[name]["budget"].items():
            period_us = b["period_ms"] * 1e3
            rows.append(row(f"budget {name}", loop, [b["p50_us"], b["p99_us"]],
                            "µs p50/p99", f"period {b['period_ms']:g} ms",
                            [b["p50_us"] / period_us * 100, b["p99_pct"]], "%"))
    return rows


def telemetry_rows(flight: dict) -> list[dict]:
    g = flight["gcs_link"]
    return [
        row("telemetry", "GCS link messages received (pid flight)",
            [g["per_sim_s"], g["per_wall_s"]], "per sim s / per wall s", "per simulated s",
            [g["per_wall_s"] / g["per_sim_s"]], "×"),
        row("telemetry", "GCS link sequence gaps (pid flight)", [g["lost_pct"]], "%",
            "messages sent", [g["lost_pct"] / 100.0], "×"),
    ]


def simulator_rows(flight: dict, quick: bool) -> list[dict]:
    seconds = 0.5 if quick else 5.0
    compiled = physics_steps_per_s(seconds)
    interpreted = physics_steps_per_s(seconds, compiled=False)
    trips, _ = lockstep_round_trips_per_s(1.0 if quick else 5.0, core=None)
    p50, p99 = flight["sim_step_p50_us"], flight["sim_step_p99_us"]
    return [
        row("simulator", "step in the pid flight (controls in → next sensors out)", [p50, p99],
            "µs p50/p99", "4 ms tick", [p50 / TICK_US * 100, p99 / TICK_US * 100], "%"),
        row("simulator", "physics steps alone, compiled C (4 × RK4 at 1 kHz)", [compiled],
            "steps/s", "real time, 250 steps/s", [compiled / TICK_HZ], "×"),
        row("simulator", "physics steps alone, casadi interpreter", [interpreted], "steps/s",
            "compiled C", [interpreted / compiled], "×"),
        row("simulator", "lockstep round trip, simulator ↔ trivial responder",
            [1e6 / trips], "µs", "4 ms tick", [TICK_US / (1e6 / trips)], "× real time"),
    ]


def codec_rows(quick: bool) -> list[dict]:
    rows = []
    for c in codec_costs(2_000 if quick else 20_000):
        for op in ("encode", "decode"):
            fast, slow = c[f"{op}_fast_us"], c[f"{op}_pymavlink_us"]
            rows.append(row("codec", f"{op} {c['message']}", [fast, slow],
                            "µs fast/pymavlink", "pymavlink", [slow / fast], "× faster"))
    return rows


def solver_rows(quick: bool) -> list[dict]:
    f = solver_figures(quick)
    rows = []
    for name, label in (("nmpc", "NMPC solve (nmpc_vs_pid, N = 18)"),
                        ("dmc", "DMC plan, pitch channel (composite_pid)")):
        s = f[name]
        rows.append(row("solvers", f"{label}, {s['n']} solves, every {s['period_ms']:g} ms",
                        [s["p50_ms"], s["p99_ms"]], "ms p50/p99", f"{f['tick_ms']:g} ms tick",
                        [s["p50_ms"] / f["tick_ms"] * 100, s["p99_ms"] / f["tick_ms"] * 100],
                        "%"))
    return rows


def fleet_rows(quick: bool) -> list[dict]:
    """``quadsitl run --count N`` (which puts each vehicle's pair on a core of its own when
    the processes outnumber the cores). Quick: N = 1 and 2, the same code as 4 and 8."""
    window = 1.5 if quick else 10.0
    rows, base = [], None
    for n in FLEET_COUNTS[:2] if quick else FLEET_COUNTS:
        r = fleet_rtf(n, window, alt_m=2.0 if quick else 5.0)
        if base is None:
            base = r["aggregate_rtf"]
        rows.append(row("fleet", f"N = {n}, quadsitl run --count N",
                        [r["aggregate_rtf"], r["min_rtf"]], "aggregate / slowest × real",
                        "N = 1", [r["aggregate_rtf"] / base], "×"))
    return rows


def fmt(v: float) -> str:
    if not math.isfinite(v):
        return "nan"
    a = abs(v)
    return f"{v:,.0f}" if a >= 100 else f"{v:.1f}" if a >= 10 else f"{v:.2f}"


def print_table(rows: list[dict]) -> None:
    header = ("section", "measurement", "value", "unit", "baseline", "ratio", "target")
    lines = [[r["section"], r["name"], " / ".join(fmt(v) for v in r["values"]), r["unit"],
              r["baseline"], " / ".join(fmt(v) for v in r["ratios"]) + " " + r["ratio_unit"],
              r["target"] + ("" if r["met"] is None else " met" if r["met"] else " NOT met")]
             for r in rows]
    widths = [max(len(h), *(len(line[i]) for line in lines)) for i, h in enumerate(header)]
    print("| " + " | ".join(h.ljust(w) for h, w in zip(header, widths)) + " |")
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for line in lines:
        print("| " + " | ".join(c.ljust(w) for c, w in zip(line, widths)) + " |")


def run_suite(quick: bool) -> dict:
    started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    at_start = machine()
    t0 = time.monotonic()
    rows, flights = mission_rows(quick)
    rows += budget_rows(flights)
    rows += telemetry_rows(flights["pid"])
    rows += simulator_rows(flights["pid"], quick)
    rows += codec_rows(quick)
    rows += solver_rows(quick)
    rows += fleet_rows(quick)
    return {"started": started, "quick": quick, "machine_at_start": at_start,
            "machine_at_end": machine(), "wall_s": time.monotonic() - t0, "rows": rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="every row, briefly (a smoke run)")
    ap.add_argument("--json", metavar="OUT", help="write the rows as JSON here")
    args = ap.parse_args(argv)
    report = run_suite(args.quick)
    print(f"started {report['started']}{' (--quick: not the bench figures)' if args.quick else ''}")
    print(f"machine at start: {report['machine_at_start']}")
    print(f"machine at end:   {report['machine_at_end']}")
    print()
    print_table(report["rows"])
    print()
    print("mission and fleet: lockstep --speed max, EKF on; budget: the autopilot's own perf "
          "counters (wall clock, so p99 includes preemption by other processes); telemetry: "
          "streams run in simulated time, so per wall second they scale with the speed "
          "factor; fleet: vehicles hovering at 5 m, simulated s of all per wall s.")
    print(f"bench wall time {report['wall_s']:.0f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(json_safe(report), f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
