"""Cost of one cascade update: ``python bench/cascade_cost.py [--n N]``.

Feeds CascadedPid (Python, and with the compiled inner loop) a closed-loop-like stream (hover
with noisy estimates, then a 5 m step that saturates velocity, tilt and mixer, with NaN samples
sprinkled in) and prints per-update timings, plus each stage alone. Inputs are prepared in
advance so only the controller is timed.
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
from quadsitl.airframe import load_airframe  # noqa: E402

DT = 0.004


def _inputs(n: int, numpy_inputs: bool):
    rng = np.random.default_rng(0)
    states, sps = [], []
    hover = TrajectorySetpoint(pos_ned_m=(0.0, 0.0, -5.0), yaw_rad=0.0)
    step = TrajectorySetpoint(pos_ned_m=(5.0, 3.0, -7.0), yaw_rad=1.0, yaw_rate_radps=0.0)
    for k in range(n):
        pos = np.array([0.0, 0.0, -5.0]) + 0.3 * rng.standard_normal(3)
        vel = 0.1 * rng.standard_normal(3)
        q = np.array([1.0, 0.01, -0.01, 0.02]) + 0.01 * rng.standard_normal(4)
        q /= np.linalg.norm(q)
        rates = 0.003 * rng.standard_normal(3) + (0.5 if (k // 250) % 2 else 0.0)
        if k % 97 == 0:
            rates[1] = math.nan
        if numpy_inputs:
            states.append(VehicleState(pos, vel, q, rates))
        else:
            states.append(VehicleState(tuple(pos.tolist()), tuple(vel.tolist()),
                                       tuple(q.tolist()), tuple(rates.tolist())))
        sps.append(step if (k // 500) % 2 else hover)
    return states, sps


def bench_cascade(n: int = 20000, numpy_inputs: bool = False,
                  compiled: bool = False) -> dict[str, float]:
    """Per-update timings in µs of CascadedPid.update over ``n`` prepared samples;
    ``compiled``: with the inner-loop kernel (inner_loop_kernel.py), as the flight stack."""
    af = load_airframe()
    c = CascadedPid(af, compiled=compiled)
    states, sps = _inputs(n, numpy_inputs)
    upd = c.update
    for s, sp in zip(states[:500], sps[:500]):   # warm-up
        upd(s, sp, DT)
    c.reset()
    clock = time.perf_counter_ns
    samples = np.empty(n)
    t_all = clock()
    for i in range(n):
        t0 = clock()
        upd(states[i], sps[i], DT)
        samples[i] = clock() - t0
    total = (clock() - t_all) / n
    us = samples / 1000.0
    return {"mean_us": float(us.mean()), "median_us": float(np.median(us)),
            "p99_us": float(np.percentile(us, 99)), "max_us": float(us.max()),
            "loop_mean_us": total / 1000.0}


def bench_stages(n: int = 20000) -> dict[str, float]:
    """Mean µs of each stage alone on representative inputs."""
    from autopilot.control.attitude_control import AttitudeControl
    from autopilot.control.mixer import Mixer
    from autopilot.control.position_control import PositionControl
    from autopilot.control.rate_control import RateControl
    af = load_airframe()
    nan3 = (math.nan,) * 3
    pc, att, rc, mix = PositionControl(af), AttitudeControl(), RateControl(), Mixer(af)
    q, qsp = (0.999, 0.02, -0.03, 0.01), (0.98, -0.1, 0.15, 0.05)
    out = {}
    cases = {
        "position": lambda: pc.update((0.1, -0.2, -4.9), (0.3, 0.1, -0.1), (1.0, 0.0, -5.0),
                                      nan3, nan3, 0.3, 0.0, DT),
        "attitude": lambda: att.update(q, qsp, 0.0),
        "rate": lambda: rc.update((0.01, -0.02, 0.03), (0.5, -0.4, 0.2), DT),
        "mixer": lambda: mix.update(16.0, (0.1, -0.2, 0.05)),
    }
    for name, fn in cases.items():
        for _ in range(200):
            fn()
        t0 = time.perf_counter_ns()
        for _ in range(n):
            fn()
        out[name] = (time.perf_counter_ns() - t0) / n / 1000.0
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000)
    args = ap.parse_args(argv)
    means = {}
    for label, np_in, compiled in (("tuple inputs", False, False), ("numpy inputs", True, False),
                                   ("tuple inputs, compiled inner loop", False, True)):
        r = bench_cascade(args.n, np_in, compiled)
        means[label] = r["mean_us"]
        print(f"CascadedPid.update ({label}, n={args.n}): mean {r['mean_us']:.1f} µs, "
              f"median {r['median_us']:.1f}, p99 {r['p99_us']:.1f}, max {r['max_us']:.1f} "
              f"(loop incl. timer overhead {r['loop_mean_us']:.1f} µs)")
    print(f"compiled inner loop / Python: "
          f"{means['tuple inputs, compiled inner loop'] / means['tuple inputs']:.2f}× the time")
    s = bench_stages(args.n)
    print("stages alone (mean µs): " + ", ".join(f"{k} {v:.1f}" for k, v in s.items()))
    print(f"real-time factor of the controller alone at 250 Hz: "
          f"{1e6 / 250 / bench_cascade(args.n // 4)['loop_mean_us']:.0f}×")


if __name__ == "__main__":
    main()
