"""One bench flight: the standard mission (bench/mission.py) on a fresh stack, lockstep at
``--speed max`` with the EKF on, flown by the operator's own mission tool
(gcs_scripts.fly_mission) over a real ground-station link, and what it measured:

- real-time factor, simulated over wall seconds from arming to disarming;
- the autopilot's timing budget, per loop, from the table it prints at exit, and its
  cycle/answer summary; the simulator's step compute from its exit line;
- the ground-station link as the station saw it: messages per simulated and per wall second,
  and how many the MAVLink sequence numbers say were lost.

Each vehicle runs on an instance from BENCH_FIRST_INSTANCE: instance i's API link sends to
14540+i, which is the API port of i−40 and the simulator control port of i−60, so from 200 on
(i−60 ≥ 140) no vehicle the tests (20..59), gcs_scripts.sitl (40..) or an operator start can
hear a bench vehicle, nor be heard by one.
"""
from __future__ import annotations

import io
import os
import re
import shutil
import sys
import tempfile
import time
from dataclasses import replace

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from gcs_scripts import fly_mission  # noqa: E402
from gcs_scripts.mission_plan import MissionPlan  # noqa: E402
from gcs_scripts.progress import StatusOutput  # noqa: E402
from gcs_scripts.sitl import SitlConfig, SitlError, SitlVehicle, free_instance  # noqa: E402
from quadsitl.launcher import VehicleSpec, stop_vehicle  # noqa: E402
from quadsitl.perf import parse_budget_table  # noqa: E402

BENCH_FIRST_INSTANCE, BENCH_INSTANCES = 200, 20
CONTROLLERS = (("pid", 0), ("composite", 1), ("nmpc", 2))
NAN = float("nan")
FLIGHT_TIMEOUT_S = 900.0

_AP_SUMMARY = re.compile(r"cycle compute p50 (\d+) us, p99 (\d+) us, mean (\d+) us; "
                         r"answer p50 (\d+) us, p99 (\d+) us")
_SIM_STEP = re.compile(r"step compute p50 (\d+) us, p99 (\d+) us")


def bench_instance(taken: frozenset = frozenset()) -> int:
    return free_instance(BENCH_FIRST_INSTANCE, BENCH_INSTANCES, taken)


class BenchVehicle(SitlVehicle):
    """A SitlVehicle whose processes print their exit figures (not ``--quiet``), optionally
    pinned to ``cores``; ``exit_text`` holds what they printed."""

    def __init__(self, config: SitlConfig | None = None, cores: set[int] | None = None,
                 **overrides):
        super().__init__(config, **overrides)
        self.cores = cores
        self.exit_text = ""

    def spec(self) -> VehicleSpec:
        # pinned from the start (taskset: quadsitl.launcher), so each process sees its one CPU
        # when it decides whether to busy-poll its partner (autopilot/node.py,
        # simulator/node.py spin_s): one pinned after start-up spins on the core its partner
        # needs
        return replace(super().spec(), quiet=False, cores=self.cores)

    def stop(self) -> None:
        # SIGINT: each prints its figures and exits, one after the other: they share one
        # output file, and a line the simulator wrote while the autopilot was printing once
        # landed before the newline of the timing table's last row.
        for p in self.procs:
            stop_vehicle([p])
        if not self._out.closed:
            self.exit_text = self.output(tail_chars=1 << 24)
        super().stop()


class LinkWatch(fly_mission.FlightObserver):
    """The station's own counters (pymavlink's mavfile: every message taken in, and the gaps
    in each sender's sequence numbers) sampled at each telemetry message, with the wall time."""

    def __init__(self, conn):
        self.conn = conn
        self.samples: list[tuple[float, int, int]] = []    # (wall s, count, lost)

    def on_message(self, m, telemetry) -> None:
        self.samples.append((time.monotonic(), self.conn.mav_count, self.conn.mav_loss))


def link_figures(samples: list[tuple[float, int, int]], wall0: float, wall1: float,
                 sim_s: float) -> dict:
    """Messages per simulated and wall second between ``wall0`` and ``wall1``, and the share
    the sequence numbers say went missing."""
    inside = [s for s in samples if wall0 <= s[0] <= wall1]
    if len(inside) < 2:
        return {"messages": 0, "per_sim_s": NAN, "per_wall_s": NAN, "lost_pct": NAN}
    (t0, c0, l0), (t1, c1, l1) = inside[0], inside[-1]
    n, lost = c1 - c0, l1 - l0
    return {"messages": n, "per_sim_s": n / sim_s if sim_s > 0 else NAN,
            "per_wall_s": n / (t1 - t0) if t1 > t0 else NAN,
            "lost_pct": 100.0 * lost / (n + lost) if n + lost else NAN}


def exit_figures(text: str) -> dict:
    ap = _AP_SUMMARY.search(text)
    sim = _SIM_STEP.search(text)
    a = [float(g) for g in ap.groups()] if ap else [NAN] * 5
    s = [float(g) for g in sim.groups()] if sim else [NAN] * 2
    rows = {}
    for row in parse_budget_table(text):
        # The controller row is named after the controller: one key for all three.
        key = "controller update (answer path)" if row["loop"].startswith("controller (") \
            else row["loop"]
        rows[key] = row
    return {"cycle_p50_us": a[0], "cycle_p99_us": a[1], "cycle_mean_us": a[2],
            "answer_p50_us": a[3], "answer_p99_us": a[4], "sim_step_p50_us": s[0],
            "sim_step_p99_us": s[1], "budget": rows}


def fly_plan(plan: MissionPlan, controller: int = 0, cores: set[int] | None = None,
             params: dict | None = None, flight_log: bool = False) -> dict:
    """Fly ``plan`` with QS_CTRL ``controller`` on a fresh stack; the figures (see the module
    docstring). ``flight_log``: the autopilot records its MCAP flight log (into a temporary
    directory, removed after). Raises SitlError if the mission does not complete."""
    log_dir = tempfile.mkdtemp(prefix="quadsitl-bench-log-") if flight_log else None
    v = BenchVehicle(SitlConfig(controller=controller, params=dict(params or {}),
                                instance=bench_instance(), log_dir=log_dir), cores=cores)
    try:
        v.start()
        watch = LinkWatch(v.link.conn)
        result = fly_mission.fly(v.link, plan, StatusOutput(io.StringIO(), tty=False),
                                 timeout_s=FLIGHT_TIMEOUT_S, observer=watch)
    finally:
        v.stop()
        if log_dir is not None:
            shutil.rmtree(log_dir, ignore_errors=True)
    if not result.completed or result.armed_wall_s is None or result.end_boot_ms is None:
        raise SitlError(f"QS_CTRL {controller}: the mission did not complete: {result.reason}\n"
                        f"{v.exit_text[-3000:]}")
    sim_s = (result.end_boot_ms - result.armed_boot_ms) * 1e-3
    wall_s = result.end_wall_s - result.armed_wall_s
    out = {"controller": controller, "sim_s": sim_s, "wall_s": wall_s,
           "rtf": sim_s / wall_s if wall_s > 0 else NAN,
           "gcs_link": link_figures(watch.samples, result.armed_wall_s, result.end_wall_s,
                                    sim_s)}
    out.update(exit_figures(v.exit_text))
    out["ap_out"] = v.exit_text
    if "whole cycle" not in out["budget"]:
        print(f"bench: QS_CTRL {controller}: the autopilot's timing table is incomplete "
              f"({len(out['budget'])} rows); the processes' output ends:\n"
              f"{v.exit_text[-4000:]}", file=sys.stderr)
    return out
