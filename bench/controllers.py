"""The predictive-PID paper's and the NMPC chapter's controllers side by side (composite_pid,
nmpc_vs_pid): step metrics and NMPC solve times.

1. The predictive-PID paper's linear pitch channel G(s) = 1/(I_y·s²·(τs+1)) (I_y, τ from the
   airframe file; the input is the pitch torque in N·m, see autopilot/control/channel_models.py),
   simulated exactly at the 250 Hz IMU rate: a 10° pitch step with PID only, DMC ("MPC") only and
   the composite, plus the predictive-PID paper's two disturbance tests at t = 5 s — the setpoint
   10° → 8°, and a step disturbance "of magnitude 1": 1° on the measured angle (the paper's units
   are degrees), and, because a real vehicle is disturbed by torques, 0.05 N·m on the input.
2. The same on the simulator's full nonlinear dynamics (simulator/dynamics.py Stepper, in
   process, no UDP): the composite's attitude/altitude controller flies the vehicle at 10 m, the
   pitch setpoint steps to 10°; the PX4-structured cascade's attitude + rate loops (#3) fly the
   same step for reference. The disturbance there is an external pitch torque (0.05 N·m).
3. The NMPC chapter's NMPC on the simulator: 1 m steps in x and in altitude, 12-state and 6-state
   costs, the cascaded PID for reference; solve time p50 / p99 / max at horizon 18.

Metrics (quadsitl/step_metrics.py, the NMPC chapter's definitions): rise time to 90 %, overshoot %,
settling time into ±2 % of the step (NaN: not settled), steady-state error (mean of the last
second), ITAE. Usage: python bench/controllers.py [--quick]
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from autopilot.control.cascade import CascadedPid, TrajectorySetpoint, VehicleState  # noqa: E402
from autopilot.control.composite import MODE_PID  # noqa: E402
from autopilot.control.nmpc import NmpcCascade, NmpcParams  # noqa: E402
# The predictive-PID paper's channel models and laws live in the experiments package (shared
# with the report).
from gcs_scripts.experiments.pitch_models import (AF, DEG, DT, MODES, PAPER_CLAIMS,  # noqa: E402,F401
                                                  CascadeAttitude, CompositeAttitude,
                                                  airborne_stepper, pitch_channel, run_linear,
                                                  run_sim_pitch)
from quadsitl.step_metrics import recovery, step_metrics  # noqa: E402


def fmt(v, spec=".2f"):
    return "NaN" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def table(title, header, rows):
    print(f"\n{title}")
    widths = [max(len(str(h)), *(len(str(r[i])) for r in rows)) for i, h in enumerate(header)]
    print("  " + "  ".join(str(h).ljust(w) for h, w in zip(header, widths)))
    print("  " + "  ".join("-" * w for w in widths))
    for r in rows:
        print("  " + "  ".join(str(c).ljust(w) for c, w in zip(r, widths)))


def step_row(name, t, y, sp, t0=0.0, y0=None, scale=1.0, unit="°", extra=()):
    m = step_metrics(t, y, sp, t0, y0)
    return [name, fmt(m.rise_time_s), fmt(m.overshoot_pct, ".1f"), fmt(m.settling_time_s),
            fmt(abs(m.steady_state_error) / scale, ".2e") + unit, fmt(m.itae / scale, ".4f"),
            *extra]


STEP_HEADER = ["controller", "rise s", "overshoot %", "settle 2% s", "|ss error|", "ITAE °·s²"]
POS_HEADER = STEP_HEADER[:-1] + ["ITAE m·s²"]


# -- 1. linear channel --------------------------------------------------------------------

def linear_section(seconds):
    sp10 = 10.0 * DEG
    rows = []
    cases = [(name, lambda m=mode: pitch_channel(m)) for name, mode in MODES]
    cases.append(("PID, paper gains 1.2/0.5/0.1", lambda: pitch_channel(MODE_PID, 1.2, 0.5, 0.1)))
    for name, make in cases:
        t, y = run_linear(make(), seconds, lambda t: sp10)
        rows.append(step_row(name, t, y / DEG, 10.0, y0=0.0,
                             extra=[PAPER_CLAIMS.get(name, "")]))
    table("1a. composite_pid: linear pitch channel G(s) = 1/(0.018 s² (0.03 s + 1)), 10° step",
          STEP_HEADER + ["paper claims (overshoot, settling, ss error)"], rows)

    rows = []
    for name, mode in MODES:
        t, y = run_linear(pitch_channel(mode), 10.0, lambda t: sp10 if t < 5.0 else 8.0 * DEG)
        rows.append(step_row(name, t, y / DEG, 8.0, t0=5.0, y0=10.0))
    table("1b. setpoint 10° → 8° at t = 5 s (metrics of the 2° step)", STEP_HEADER, rows)

    rows = []
    for label, od, idist in (("1° on the measured angle", 1.0 * DEG, 0.0),
                             ("0.05 N·m on the torque", 0.0, 0.05)):
        for name, mode in MODES:
            t, y = run_linear(pitch_channel(mode), 10.0, lambda t: sp10, od, idist)
            r = recovery(t, y / DEG, 10.0, 5.0, ref_size=10.0)
            rows.append([label, name, fmt(r.peak_deviation, ".3f") + "°",
                         fmt(r.recovery_time_s, ".3f"), fmt(abs(10.0 - y[-1] / DEG), ".1e") + "°",
                         "composite within 0.3 s" if name == "composite" else ""])
    table("1c. step disturbance at t = 5 s (recovery = back within ±0.2° for good)",
          ["disturbance", "controller", "peak dev", "recovery s", "|error| at 10 s",
           "paper claim"], rows)


# -- 2. full simulator --------------------------------------------------------------------

def sim_section(seconds):
    sp10 = 10.0 * DEG
    laws = [(name, lambda m=mode: CompositeAttitude(m)) for name, mode in MODES]
    laws.append(("cascade att+rate (#3)", CascadeAttitude))
    rows = []
    for name, make in laws:
        t, y, cost = run_sim_pitch(make(), seconds, lambda t: sp10)
        rows.append(step_row(name, t, y / DEG, 10.0, y0=0.0,
                             extra=[f"{cost * 1e6:.0f}", PAPER_CLAIMS.get(name, "")]))
    table("2a. full simulator dynamics (Stepper, 250 Hz), 10° pitch step at 10 m",
          STEP_HEADER + ["µs/update", "paper claims"], rows)
    rows = []
    for name, make in laws:
        t, y, _ = run_sim_pitch(make(), 10.0, lambda t: sp10 if t < 5.0 else 8.0 * DEG)
        rows.append(step_row(name, t, y / DEG, 8.0, t0=5.0, y0=10.0))
    table("2b. full simulator, setpoint 10° → 8° at t = 5 s", STEP_HEADER, rows)
    rows = []
    for name, make in laws:
        t, y, _ = run_sim_pitch(make(), 10.0, lambda t: sp10, torque_dist=0.05)
        r = recovery(t, y / DEG, 10.0, 5.0, ref_size=10.0)
        rows.append([name, fmt(r.peak_deviation, ".3f") + "°", fmt(r.recovery_time_s, ".3f"),
                     fmt(abs(10.0 - y[-1] / DEG), ".1e") + "°"])
    table("2c. full simulator, 0.05 N·m pitch torque step at t = 5 s",
          ["controller", "peak dev", "recovery s", "|error| at 10 s"], rows)


# -- 3. NMPC ------------------------------------------------------------------------------

def run_sim_position(ctrl, seconds, target):
    s = airborne_stepper()
    sp = TrajectorySetpoint(pos_ned_m=target, yaw_rad=0.0)
    n = int(round(seconds / DT))
    pos = np.empty((n, 3))
    solves = []
    fallback = False
    for k in range(n):
        x = s.x
        st = ctrl.update(VehicleState(tuple(x[0:3]), tuple(x[3:6]), tuple(x[6:10]),
                                      tuple(x[10:13])), sp, DT)
        if st.solved and st.solve_ok:
            solves.append(st.solve_time_s)
        fallback |= bool(getattr(st, "fallback", False))
        s.u[0:4] = st.motor_cmd
        s.step()
        pos[k] = s.x[0:3]
    return DT * np.arange(1, n + 1), pos, np.array(solves), fallback


def nmpc_section(seconds):
    rows, all_solves = [], []
    clock = time.perf_counter     # the solves' own wall time, as the vehicle's watchdog
    cases = [("NMPC 12-state", lambda: NmpcCascade(AF, NmpcParams(budget_ms=1e3), clock=clock)),
             ("NMPC 6-state",
              lambda: NmpcCascade(AF, NmpcParams(budget_ms=1e3, states=6), clock=clock)),
             ("cascaded PID (#3)", lambda: CascadedPid(AF))]
    for axis, target, label in ((0, (1.0, 0.0, -10.0), "x +1 m"),
                                (2, (0.0, 0.0, -11.0), "altitude +1 m")):
        for name, make in cases:
            t, pos, solves, fb = run_sim_position(make(), seconds, target)
            y = pos[:, axis] if axis < 2 else -pos[:, 2]
            sp = 1.0 if axis < 2 else 11.0
            other = pos[:, 1] if axis == 0 else pos[:, 0]
            row = step_row(f"{name}, {label}", t, y, sp, y0=0.0 if axis < 2 else 10.0,
                           unit=" m", extra=[fmt(np.abs(other).max(), ".1e") + " m"])
            if len(solves):
                all_solves.append(solves)
                p50, p99 = np.percentile(solves * 1e3, [50, 99])
                row.append(f"{p50:.2f} / {p99:.2f} / {solves.max() * 1e3:.2f}"
                           + (" (fallback)" if fb else ""))
            else:
                row.append("")
            rows.append(row)
    table("3a. nmpc_vs_pid: NMPC (N = 18, NC = 2, Ts = 0.04 s) on the full simulator",
          POS_HEADER + ["max cross-axis", "solve ms p50/p99/max"], rows)
    sol = np.concatenate(all_solves) * 1e3
    p = NmpcParams()
    print(f"\n3b. NMPC solve time, horizon {p.horizon}, {len(sol)} solves, "
          f"{p.max_iter} Gauss-Newton iterations max, qpOASES: "
          f"p50 {np.percentile(sol, 50):.2f} ms, "
          f"p99 {np.percentile(sol, 99):.2f} ms, max {sol.max():.2f} ms; "
          f"{int((sol > p.budget_ms).sum())} over the {p.budget_ms:.0f} ms budget "
          f"(target p99 ≤ 10 ms)")
    print("    the chapter claims: 12-state NMPC overshoots z by 19.32 % and y by 4.67 %; "
          "the 6-state NMPC lags the reference by ≈ 1.33 s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="shorter records (5 s steps)")
    args = ap.parse_args()
    seconds = 5.0 if args.quick else 10.0
    t0 = time.perf_counter()
    linear_section(seconds)
    sim_section(seconds)
    nmpc_section(6.0 if args.quick else 8.0)
    print(f"\n(bench wall time {time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
