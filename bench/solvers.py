"""Solve times of the two predictive controllers, in process on the same models the
autopilot flies (no UDP), each set against the period it runs at and the 4 ms sensor tick it
must fit inside (the node is one thread):

- NMPC (the NMPC chapter's, autopilot/control/nmpc.py, default parameters but a 1 s budget so no
  solve hands over to the PID mid-record): a 1 m step in x from hover at 10 m on the simulator's
  full dynamics — bench/controllers.py's section 3 case; every solve's own clock.
- DMC (the predictive-PID paper's, autopilot/control/dmc.py) as the composite builds it for the
  pitch channel, DMC-only, on the exact linear pitch channel: a 10° step, which drives the torque
  into its bound so the QP (QS_DMC_QP 1: only when a bound binds) runs too; the channel update timed
  at each sample the DMC planned in.

Usage: python bench/solvers.py [--quick]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from autopilot.control.channel_models import ChannelModel, LinearChannelPlant  # noqa: E402
from autopilot.control.composite import MODE_MPC  # noqa: E402
from autopilot.control.dmc import DmcParams  # noqa: E402
from autopilot.control.nmpc import NmpcCascade, NmpcParams  # noqa: E402
from bench.controllers import run_sim_position  # noqa: E402
from gcs_scripts.experiments.pitch_models import AF, DEG, DT, pitch_channel  # noqa: E402

TICK_S = DT


def nmpc_solve_times_s(seconds: float) -> np.ndarray:
    nmpc = NmpcCascade(AF, NmpcParams(budget_ms=1e3), clock=time.perf_counter)
    _, _, solves, _ = run_sim_position(nmpc, seconds,
                                       (1.0, 0.0, -10.0))
    return solves


def dmc_solve_times_s(seconds: float) -> tuple[np.ndarray, int]:
    """(update times of the samples the DMC planned in, how many of them solved the QP)."""
    ctrl = pitch_channel(MODE_MPC)
    plant = LinearChannelPlant(ChannelModel.for_airframe(AF, "pitch"))
    times, qp = [], 0
    clock = time.perf_counter
    for _ in range(int(round(seconds / DT))):
        t0 = clock()
        u = ctrl.update(10.0 * DEG, plant.y, plant.ydot, DT)
        dt = clock() - t0
        st = ctrl.status()
        if st.dmc_ran:
            times.append(dt)
            qp += bool(st.qp_used)
        plant.step(u, DT)
    return np.array(times), qp


def summary(times_s: np.ndarray) -> dict:
    ms = times_s * 1e3
    return {"n": int(len(ms)), "p50_ms": float(np.percentile(ms, 50)),
            "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max())}


def solver_figures(quick: bool = False) -> dict:
    nmpc = summary(nmpc_solve_times_s(3.0 if quick else 8.0))
    nmpc["period_ms"] = NmpcParams().ts_s * 1e3
    nmpc["budget_ms"] = NmpcParams().budget_ms
    dmc_times, qp = dmc_solve_times_s(2.0 if quick else 10.0)
    dmc = summary(dmc_times)
    dmc["period_ms"] = DmcParams().ts_s * 1e3
    dmc["qp_solves"] = qp
    return {"nmpc": nmpc, "dmc": dmc, "tick_ms": TICK_S * 1e3}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter records")
    args = ap.parse_args()
    f = solver_figures(args.quick)
    for name in ("nmpc", "dmc"):
        s = f[name]
        print(f"{name}: {s['n']} solves, p50 {s['p50_ms']:.3f} ms, p99 {s['p99_ms']:.3f} ms, "
              f"max {s['max_ms']:.3f} ms; period {s['period_ms']:g} ms, p99 = "
              f"{s['p99_ms'] / f['tick_ms'] * 100:.0f} % of the {f['tick_ms']:g} ms tick"
              + (f"; {s['qp_solves']} with the QP" if "qp_solves" in s else ""))


if __name__ == "__main__":
    main()
