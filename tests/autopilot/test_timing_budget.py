"""The timing-budget table (issue #9 item 4) the autopilot prints at exit and the bench reads
back. The flown report, every loop for every controller, is checked by the bench suite's quick
run (tests/bench/test_bench_quick.py)."""
from __future__ import annotations

import math

import pytest

from autopilot.node import CONTROL_ROWS
from quadsitl.perf import PerfSamples, budget_row, format_budget_table, parse_budget_table

LOOPS = ("sensor input (read + decode)", "EKF predict (output predictor)",
         "controller update (answer path)", "actuator output (encode + send)",
         "answer: sensor in -> actuators out", "outer loop (pos/nav/commander/failsafe)",
         "EKF delayed step + fusion", "health + pre-arm (10 Hz)", "telemetry + flight log",
         "whole cycle")


def test_the_budget_table_round_trips_through_its_text():
    perf = PerfSamples()
    for v in (1e-4, 2e-4, 3e-4):
        perf.add(v)
    rows = [budget_row(CONTROL_ROWS["nmpc"], 0.004, perf), budget_row("whole cycle", 0.004,
                                                                       PerfSamples())]
    text = "noise before\n" + format_budget_table(rows, "title") + "\nautopilot: bye\n"
    back = parse_budget_table(text)
    assert [r["loop"] for r in back] == [CONTROL_ROWS["nmpc"], "whole cycle"]
    assert back[0]["n"] == 3 and back[0]["p50_us"] == pytest.approx(200.0, abs=0.1)
    assert back[0]["max_us"] == pytest.approx(300.0, abs=0.1)
    assert back[0]["p99_pct"] == pytest.approx(298.0 / 4000 * 100, abs=0.01)
    assert back[1]["n"] == 0 and math.isnan(back[1]["p50_us"])   # empty: NaN, still a row
