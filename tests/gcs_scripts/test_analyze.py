"""gcs_scripts.analyze on synthetic logs whose answers are known by hand."""
from __future__ import annotations

import base64
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from autopilot.flightlog.mcap_file import LogFile
from gcs_scripts import analyze
from gcs_scripts.flight_data import from_log
from gcs_scripts.flight_metrics import find_steps, tracking_error
from quadsitl.flightlog import topics

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DT = 0.004
TAU = 0.5                 # north: first order, 0 → 10 m at t = 1 s
A_N = 10.0
ZETA, WN = 0.5, 2.0       # east: second order, 0 → 5 m at t = 1 s
A_E = 5.0
T_STEP = 1.0
T_END = 11.0


def _first_order(t):
    s = np.maximum(t - T_STEP, 0.0)
    return np.where(t >= T_STEP, A_N * (1.0 - np.exp(-s / TAU)), 0.0)


def _second_order(t):
    s = np.maximum(t - T_STEP, 0.0)
    wd = WN * math.sqrt(1 - ZETA ** 2)
    y = 1 - np.exp(-ZETA * WN * s) * (np.cos(wd * s) + ZETA / math.sqrt(1 - ZETA ** 2)
                                       * np.sin(wd * s))
    return np.where(t >= T_STEP, A_E * y, 0.0)


class LogWriter:
    def __init__(self, path):
        self.f = LogFile(open(path, "wb"), wall_s=0.0)

    def put(self, topic, t_s, payload):
        data = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
        self.f.write(topic, int(round(t_s * 1e9)), data)

    def frame(self, topic, t_s, msg):
        raw = msg.pack(mavlink2.MAVLink(None, srcSystem=1, srcComponent=1))
        self.put(topic, t_s, {"msgid": msg.id, "name": msg.msgname, "sysid": 1, "compid": 1,
                              "seq": 0, "raw_b64": base64.b64encode(raw).decode()})

    def tick(self, t_s, est, truth, sp, mode="MISSION", rpy=(0.0, 0.0, 0.0), motors=0.5):
        self.put(topics.ESTIMATOR_STATE, t_s, {
            "t_s": t_s, "pos_ned_m": list(est), "rpy_rad": list(rpy),
            "pos_std_ned_m": [0.2, 0.2, 0.3], "vel_ned_mps": [0, 0, 0], "q_wxyz": [1, 0, 0, 0]})
        self.put(topics.TRUTH_STATE, t_s, {"t_s": t_s, "pos_ned_m": list(truth),
                                           "rpy_rad": list(rpy)})
        self.put(topics.CONTROL_CASCADE, t_s, {
            "t_s": t_s, "mode": mode, "armed": True, "trajectory": {"pos_ned_m": list(sp)},
            "rpy_sp_rad": list(rpy), "motor_cmd": [motors] * 4})

    def close(self):
        self.f.finish()


@pytest.fixture
def step_log(tmp_path):
    path = str(tmp_path / "steps.mcap")
    w = LogWriter(path)
    w.put(topics.EVENTS, 0.0, {"kind": "log_start", "text": "log started", "t_s": 0.0})
    t = np.arange(0.0, T_END + DT / 2, DT)
    n, e = _first_order(t), _second_order(t)
    for k, tk in enumerate(t):
        sp = (A_N if tk >= T_STEP else 0.0, A_E if tk >= T_STEP else 0.0, -5.0)
        truth = (n[k], e[k], -5.0)
        w.tick(float(tk), (n[k] + 0.1, e[k], -5.0), truth, sp, mode="POSCTL",
               rpy=(0.0, 0.0, 0.3), motors=0.4 + 0.1 * math.sin(tk))
    w.close()
    return path


def test_a_synthetic_step_response_gives_the_hand_computed_metrics(step_log):
    steps = {s.axis: s for s in find_steps(from_log(step_log))}
    assert set(steps) == {"north", "east"}, "down holds: no step there"
    n = steps["north"]
    assert n.t0_s == pytest.approx(T_STEP)
    assert (n.from_m, n.to_m) == (0.0, A_N)
    # First order y = A(1 − e^(−t/τ)): 90 % at τ ln 10, inside ±2 % from τ ln 50.
    assert n.rise_time_s == pytest.approx(TAU * math.log(10), abs=DT)
    assert n.settling_time_s == pytest.approx(TAU * math.log(50), abs=DT)
    assert n.overshoot_pct == 0.0
    assert n.steady_state_error_m == pytest.approx(0.0, abs=1e-6)
    # ITAE = ∫ t·A e^(−t/τ) dt over 10 s = A τ² (1 − e^(−T/τ)(1 + T/τ)).
    T = T_END - T_STEP
    assert n.itae == pytest.approx(A_N * TAU ** 2 * (1 - math.exp(-T / TAU) * (1 + T / TAU)),
                                   rel=1e-3)
    # Second order, ζ = 0.5: overshoot e^(−ζπ/√(1−ζ²)) = 16.30 %.
    e = steps["east"]
    assert e.overshoot_pct == pytest.approx(100 * math.exp(-ZETA * math.pi
                                                           / math.sqrt(1 - ZETA ** 2)), abs=0.02)


def test_the_report_writes_plots_and_analysis_json(step_log, tmp_path):
    out = tmp_path / "report"
    s = analyze.write_report(step_log, str(out))
    assert sorted(s["plots"]) == ["attitude.png", "estimator_error.png", "motors.png",
                                  "path_3d.png", "position.png", "steps.png"]
    for name in s["plots"]:
        assert (out / name).stat().st_size > 20_000, f"{name} looks empty"
    saved = json.loads((out / analyze.REPORT_NAME).read_text())
    assert saved["response_source"] == "truth"
    assert saved["estimator_error"]["pos_rms_ned_m"][0] == pytest.approx(0.1, abs=1e-6)
    assert len(saved["steps"]) == 2


def test_tracking_error_is_the_distance_from_the_planned_path_in_mission(tmp_path):
    path = str(tmp_path / "mission.mcap")
    w = LogWriter(path)
    plan = [[0, 0, -5], [20, 0, -5], [20, 20, -5]]
    w.put(topics.MISSION_PLAN, 0.0, {"items": [{"seq": i, "command": 16, "pos_ned_m": p}
                                               for i, p in enumerate(plan)]})
    t = 0.0
    for north in np.arange(0.0, 19.5, 0.1):      # 0.5 m right of the first leg
        w.tick(t, (north, 0.5, -5), (north, 0.5, -5), (north, 0.0, -5))
        t += DT
    for east in np.arange(0.5, 20.0, 0.1):       # 0.5 m past the second leg
        w.tick(t, (20.5, east, -5), (20.5, east, -5), (20.0, east, -5))
        t += DT
    w.tick(t, (0, 0, -1), (0, 0, -1), (0, 0, -1), mode="RTL")   # not MISSION: not counted
    w.frame("/mavlink/gcs/out", t, mavlink2.MAVLink_mission_item_reached_message(2))
    w.close()
    fd = from_log(path)
    tr = tracking_error(fd)
    assert tr["samples"] == 195 + 195
    assert tr["rms_cross_track_m"] == pytest.approx(0.5, abs=1e-9)
    assert tr["max_cross_track_m"] == pytest.approx(0.5, abs=1e-9)
    assert tr["max_horizontal_m"] == pytest.approx(0.5, abs=1e-9)
    assert [e.text for e in fd.timeline if e.kind == "mission_item_reached"] == [
        "reached item 2"]


def test_a_truncated_log_is_analysed_up_to_its_last_chunk(step_log, tmp_path):
    cut = tmp_path / "cut.mcap"
    data = Path(step_log).read_bytes()
    cut.write_bytes(data[:len(data) // 2])
    fd = from_log(str(cut))
    assert fd.truncated and len(fd.pos_ned_m) > 0


def test_a_file_that_is_not_mcap_fails_with_one_clear_line_and_no_traceback(tmp_path):
    bad = tmp_path / "flight.mcap"
    bad.write_text("hello")
    r = subprocess.run([sys.executable, "-m", "gcs_scripts.analyze", str(bad)], cwd=REPO,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "not an MCAP file" in r.stderr and "Traceback" not in r.stderr
    missing = subprocess.run([sys.executable, "-m", "gcs_scripts.analyze",
                              str(tmp_path / "none.mcap")], cwd=REPO, capture_output=True,
                             text=True, timeout=60)
    assert missing.returncode == 2 and "No such file" in missing.stderr


def test_the_command_line_prints_the_metrics(step_log, capsys):
    assert analyze.main([step_log]) == 0
    out = capsys.readouterr().out
    assert "north +0.00→+10.00 m: rise 1.15 s" in out
    assert "overshoot 16.3 %" in out


def test_live_telemetry_makes_the_same_plots_without_ground_truth(tmp_path):
    from gcs_scripts.flight_metrics import summary
    from gcs_scripts.flight_plots import write_plots
    from gcs_scripts.flight_telemetry import TelemetryRecorder
    from quadsitl import mission_item as mi
    rec = TelemetryRecorder("udpout:127.0.0.1:18570")
    mission = mavlink2.MAVLink_heartbeat_message(2, 12, 1 | 128, (4 << 16) | (4 << 24), 4, 3)
    rec.add(mavlink2.MAVLink_home_position_message(473977420, 85455940, 488000, 0, 0, 0,
                                                   [1, 0, 0, 0], 0, 0, 0, 0))
    for k in range(500):
        ms = 20 * k
        rec.add(mission)
        n = 10.0 * min(1.0, k / 300)
        rec.add(mavlink2.MAVLink_local_position_ned_message(ms, n, 0.3, -5, 0, 0, 0))
        rec.add(mavlink2.MAVLink_attitude_message(ms, 0.01, -0.05, 0.2, 0, 0, 0))
        rec.add(mavlink2.MAVLink_position_target_local_ned_message(
            ms, 1, 0, n, 0, -5, 0, 0, 0, 0, 0, 0, 0.2, 0))
        rec.add(mavlink2.MAVLink_attitude_target_message(ms, 0, [1, 0, 0, 0], 0, 0, 0, 0.5))
        rec.add(mavlink2.MAVLink_servo_output_raw_message(ms * 1000, 0, 1500, 1500, 1510, 1490,
                                                          0, 0, 0, 0))
    rec.add(mavlink2.MAVLink_mission_item_reached_message(1))
    items = [mi.MissionItem(0, 6, 16, x=473977420, y=85455940, z=5.0),
             mi.MissionItem(1, 6, 16, x=473978319, y=85455940, z=5.0)]   # 10 m north
    fd = rec.flight_data(items)
    assert not fd.has_truth and fd.source == "telemetry"
    np.testing.assert_allclose(fd.plan_ned_m[1], (10.0, 0.0, -5.0), atol=0.02)
    s = summary(fd)
    assert s["tracking"]["max_cross_track_m"] == pytest.approx(0.3, abs=0.02)
    assert s["modes"] == [{"t_s": 0.0, "mode": "MISSION"}]
    names = sorted(os.path.basename(p) for p in write_plots(fd, [], str(tmp_path)))
    assert names == ["attitude.png", "motors.png", "path_3d.png", "position.png"]


def test_a_setpoint_that_travels_between_holds_is_no_step(tmp_path):
    """A mission leg moves its setpoint over seconds: between two holds, but not a step."""
    path = str(tmp_path / "ramp.mcap")
    w = LogWriter(path)
    w.put(topics.EVENTS, 0.0, {"kind": "log_start", "text": "log started", "t_s": 0.0})
    for tk in np.arange(0.0, 12.0, DT):
        north = float(np.clip((tk - 2.0) * 2.0, 0.0, 10.0))   # 0 → 10 m at 2 m/s
        w.tick(float(tk), (north, 0.0, -5.0), (north, 0.0, -5.0), (north, 0.0, -5.0))
    w.close()
    assert find_steps(from_log(path)) == []
