"""The bench suite (``make bench``) in its quick mode, as a subprocess, so it never rots: every
row of issue #11 is there, every figure is a finite measurement and every ratio is the
figure against its baseline. No speed threshold: the figures depend on the machine."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import pytest

from tests.conftest import REPO

CONTROLLERS = ("pid", "composite", "nmpc")
LOOPS = ("sensor input (read + decode)", "EKF predict (output predictor)",
         "controller update (answer path)", "actuator output (encode + send)",
         "answer: sensor in -> actuators out", "outer loop (pos/nav/commander/failsafe)",
         "EKF delayed step + fusion", "health + pre-arm (10 Hz)", "telemetry + flight log",
         "whole cycle")
HIL_MESSAGES = ("HIL_SENSOR", "HIL_ACTUATOR_CONTROLS", "HIL_GPS", "HIL_STATE_QUATERNION")


def by_name(rows, section, prefix):
    found = [r for r in rows if r["section"] == section and r["name"].startswith(prefix)]
    assert len(found) == 1, (section, prefix, [r["name"] for r in rows if r["section"] == section])
    return found[0]


def test_the_committed_standard_mission_is_what_its_generator_writes(tmp_path):
    fresh = tmp_path / "bench_120s.plan"
    proc = subprocess.run([sys.executable, os.path.join("bench", "mission.py"), "--out",
                           str(fresh)], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    with open(os.path.join(REPO, "bench", "bench_120s.plan")) as committed:
        assert fresh.read_text() == committed.read(), "rerun python bench/mission.py"


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_quick_bench_reports_every_row_with_finite_figures_and_ratios(tmp_path):
    out = tmp_path / "bench.json"
    proc = subprocess.run([sys.executable, os.path.join("bench", "suite.py"), "--quick",
                           "--json", str(out)], cwd=REPO, capture_output=True, text=True,
                          timeout=1100)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "| section" in proc.stdout and "machine at start: " in proc.stdout
    report = json.loads(out.read_text())
    assert report["quick"] is True
    rows = report["rows"]
    for r in rows:
        assert r["values"] and r["ratios"], r
        for v in r["values"] + r["ratios"]:
            assert v is not None and math.isfinite(v) and v >= 0, r
        assert r["baseline"], r

    for name in CONTROLLERS:      # the mission per controller, against real time and a target
        m = by_name(rows, "mission", f"{name} (QS_CTRL")
        assert m["values"][0] > 0 and m["ratios"] == m["values"]
        assert m["target"].startswith("≥") and m["met"] == (m["values"][0] >= float(
            m["target"].strip("≥ ×")))
        budget = {r["name"]: r for r in rows if r["section"] == f"budget {name}"}
        assert set(LOOPS) <= set(budget), (name, sorted(budget), proc.stderr[-5000:])
        assert ("NMPC solve" in budget) == (name == "nmpc")
        cycle = budget["whole cycle"]
        assert cycle["baseline"] == "period 4 ms"
        assert cycle["ratios"][0] == pytest.approx(cycle["values"][0] / 4000 * 100)
        assert 0 < cycle["values"][0] <= cycle["values"][1]
    one_core = by_name(rows, "mission", "pid, both processes on one core")
    pid = by_name(rows, "mission", "pid (QS_CTRL")
    assert one_core["ratios"][0] == pytest.approx(one_core["values"][0] / pid["values"][0])
    logged = by_name(rows, "mission", "pid, recording its flight log")
    assert logged["values"][0] > 0
    assert logged["ratios"][0] == pytest.approx(logged["values"][0] / pid["values"][0])
    for name in ("pid", "composite"):    # flown three times, the median standing; quick: once
        median = by_name(rows, "mission", f"{name} (QS_CTRL")["values"][0]
        spread = by_name(rows, "mission", f"{name}, lowest / highest of 1 flight")
        low, high = spread["values"]
        assert low <= median <= high
        assert spread["ratios"] == pytest.approx([low / median, high / median])

    msgs = by_name(rows, "telemetry", "GCS link messages")
    per_sim, per_wall = msgs["values"]
    assert per_sim > 0 and msgs["ratios"][0] == pytest.approx(per_wall / per_sim)
    by_name(rows, "telemetry", "GCS link sequence gaps")

    by_name(rows, "simulator", "step in the pid flight")
    physics = by_name(rows, "simulator", "physics steps alone, compiled")
    assert physics["ratios"][0] == pytest.approx(physics["values"][0] / 250.0)
    by_name(rows, "simulator", "physics steps alone, casadi")
    trip = by_name(rows, "simulator", "lockstep round trip")
    assert trip["ratios"][0] == pytest.approx(4000.0 / trip["values"][0])

    for msg in HIL_MESSAGES:
        for op in ("encode", "decode"):
            c = by_name(rows, "codec", f"{op} {msg}")
            fast, slow = c["values"]
            assert c["ratios"][0] == pytest.approx(slow / fast)

    for prefix in ("NMPC solve", "DMC plan"):
        s = by_name(rows, "solvers", prefix)
        assert 0 < s["values"][0] <= s["values"][1]
        assert s["ratios"][1] == pytest.approx(s["values"][1] / 4.0 * 100)

    fleet = [r for r in rows if r["section"] == "fleet"]
    names = [r["name"] for r in fleet]
    assert names == ["N = 1, quadsitl run --count N", "N = 2, quadsitl run --count N"]
    base = fleet[0]["values"][0]
    for r in fleet:
        aggregate, slowest = r["values"]
        assert 0 < slowest <= aggregate
        assert r["ratios"][0] == pytest.approx(aggregate / base)
