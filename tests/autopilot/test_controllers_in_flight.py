"""The source papers' controllers fly the real stack (EKF on, lockstep over UDP): the square mission
with each, and a switch in flight without a bump."""
from __future__ import annotations

import json
import math
import os

import pytest

from tests.conftest import REPO, free_instance
from tests.launcher import quadsitl
from tests.stack import MAV, distance

pytestmark = [pytest.mark.integration, pytest.mark.slow]
SQUARE = os.path.join(REPO, "mission_files", "square.plan")
NAN = float("nan")


@pytest.mark.parametrize("controller", ["pid", "composite", "nmpc"])
def test_square_mission_flies_to_completion_with_each_controller(tmp_path, controller):
    report = tmp_path / "report"
    # The NMPC's watchdog budget is wall time; on a loaded test machine a solve can overrun
    # it (the fallback itself is tested in tests/autopilot/control/test_nmpc.py). Judge the
    # control here.
    code, out, err = quadsitl("fly", SQUARE, "--instance", str(free_instance()), "--controller",
                              controller, "--param", "QS_NMPC_BUDGET=200", "--report",
                              str(report), "--timeout", "240")
    assert code == 0, out[-3000:] + err[-3000:]
    s = json.loads((report / "summary.json").read_text(encoding="utf-8"))
    assert s["completed"] and [x["seq"] for x in s["reached"]] == [0, 1, 2, 3, 4, 5]
    for x in s["reached"]:
        assert x["truth"]["distance_m"] < 4.0, x
    # The log says who flew: the selected controller, all the way for the PID and the
    # composite; the NMPC hands the ground phases (takeoff run-up, final descent) to its PID.
    a = s["analysis"]
    flown = a["controller_time_s"]
    if controller == "nmpc":
        assert set(flown) <= {"pid", "nmpc"} and flown["nmpc"] > 0.6 * sum(flown.values()), flown
    else:
        assert a["controllers"] == [controller], flown


def test_switching_controllers_in_flight_holds_position_without_a_bump(vehicle_factory):
    # The claim is the bumpless switch, so the NMPC's wall-time watchdog gets a budget no load
    # overruns (at the shipped 10 ms, a busy core beside made it fall back at once, 23.8 ms,
    # and QS_FLY never said NMPC); the shipped budget is flown in its own test below.
    v = vehicle_factory(ap_args=("--param", "QS_NMPC_BUDGET=200"))
    v.set_param("MIS_TAKEOFF_ALT", 5.0)
    v.wait_prearm_ok()
    assert v.command(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
                     20_000) == MAV.MAV_RESULT_ACCEPTED
    assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_ACCEPTED
    assert v.command(MAV.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: v.truth_alt_m() > 4.8, 60, "climb")
    v.fly_for(6.0)                                  # settled in HOLD
    hold = v.truth[-1][1:]
    for index, name in ((1, "composite"), (2, "nmpc"), (0, "pid")):
        mark = len(v.log)
        assert v.set_int_param("QS_CTRL", index) == index
        # wait_message is done with the condition when it returns: ``index`` is this one's.
        v.wait_message("NAMED_VALUE_FLOAT",
                       lambda m: m.name == "QS_FLY" and m.value == index,  # noqa: B023
                       since=mark, timeout_s=20)
        assert f"Controller: {name}" in v.texts
        track = v.fly_for(4.0)
        worst = max(distance(p[1:], hold) for p in track)
        assert worst < 0.4, (name, worst)
        # No step in the motor outputs at the switch: PWM moves like it does in hover.
        pwm = [(m.servo1_raw, m.servo2_raw, m.servo3_raw, m.servo4_raw)
               for m in v.log[mark:] if m.get_type() == "SERVO_OUTPUT_RAW"]
        assert len(pwm) > 50
        jumps = [max(abs(a - b) for a, b in zip(p, q)) for p, q in zip(pwm, pwm[1:])]
        assert max(jumps) < 120, (name, max(jumps))



def _reports(v, name: str, since: int = 0) -> list[tuple[float, float]]:
    """(sim time s, value) of the controller's NAMED_VALUE_FLOAT ``name`` (5 Hz)."""
    return [(m.time_boot_ms * 1e-3, m.value) for m in v.log[since:]
            if m.get_type() == "NAMED_VALUE_FLOAT" and m.name == name]


def _fallbacks(v, since: int = 0) -> list[tuple[int, str]]:
    """(log index, text) of the NMPC watchdog's STATUSTEXTs."""
    return [(i, m.text) for i, m in enumerate(v.log) if i >= since
            and m.get_type() == "STATUSTEXT" and m.text.startswith("NMPC fallback")]


def _north_of_home(v, north_m: float) -> tuple[float, float, float]:
    """DO_REPOSITION params 5–7: ``north_m`` north of home at the present altitude (AMSL)."""
    hp = v.last["HOME_POSITION"] if "HOME_POSITION" in v.last else v.wait_message("HOME_POSITION")
    gp = v.last["GLOBAL_POSITION_INT"]
    return hp.latitude * 1e-7 + north_m / 111_195.0, hp.longitude * 1e-7, gp.alt * 1e-3


def test_nmpc_flies_at_its_shipped_budget_and_any_fallback_is_announced_and_flown(
        vehicle_factory):
    # QS_NMPC_BUDGET and QS_NMPC_RETRY as shipped (10 ms, no retry). The budget is wall time:
    # an idle host of this kind solves in 0.55 ms (p50), but the same host loaded (load 10–14
    # on 2 cores, while writing this) took 4–15 ms in-process (p50 6.9, p99 11.9) and up to
    # 40 ms in flight, so whether the NMPC keeps the vehicle to the end depends on the host.
    # The test asserts what holds on any: the flight is flown within bounds whoever flies; the
    # NMPC takes over once airborne unless a fallback, announced with its reason, hands the
    # vehicle to the PID, which flies the rest (retry 0). Measured under that load, 5 runs:
    # a fallback every time (solves of 10.8–40.7 ms), once before the NMPC's first report.
    v = vehicle_factory(ap_args=("--param", "QS_CTRL=2"))
    v.take_off(5.0, settle_s=2.0)
    t_air = v.sim_time_s()
    assert v.command(MAV.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN, *_north_of_home(v, 8.0)) \
        == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: v.truth[-1][1] > 7.7, 60, "8 m north")
    hold = v.fly_for(3.0)
    # tracking. The altitude, measured here in 20 flights at the shipped budget: 0.07–0.20 m
    # from 5 m, and twice 0.75 and 0.92 m, the NMPC itself climbing as it accelerates into the
    # 8 m reposition (no fallback announced); the bound holds that spread, and the worst is
    # printed so that a drift shows.
    worst_m, worst_t_s = max((abs(-p[3] - 5.0), p[0]) for p in v.truth if p[0] >= t_air)
    print(f"NMPC reposition: altitude worst {worst_m:.2f} m from 5 m at {worst_t_s:.1f} s")
    assert worst_m < 1.2, (worst_m, worst_t_s, v.texts)
    assert max(abs(p[2]) for p in v.truth if p[0] >= t_air) < 0.7          # east, off track
    assert distance(hold[-1][1:], (8.0, 0.0, -5.0)) < 0.5
    # who flew: QS_CTRL says NMPC throughout; QS_FLY says the PID on the ground (0), the
    # NMPC (2) from lift-off, and the PID again after a fallback, for good (retry 0)
    assert {x for _, x in _reports(v, "QS_CTRL")} == {2.0}
    flown = [x for _, x in _reports(v, "QS_FLY")]
    runs = [x for i, x in enumerate(flown) if i == 0 or x != flown[i - 1]]
    fallbacks = _fallbacks(v)
    if fallbacks:
        text = fallbacks[0][1]
        assert ("ms budget" in text and "> 10.0" in text) or "QP failed" in text, text
        assert len(fallbacks) == 1 and runs in ([0.0, 2.0, 0.0], [0.0]), (runs, fallbacks)
    else:
        assert runs == [0.0, 2.0], runs                  # the NMPC flew all of the flight
    ms = [x for _, x in _reports(v, "NMPC_MS")]
    print(f"NMPC at 10 ms budget: solves reported {len(ms)}, max {max(ms, default=NAN):.1f} ms; "
          f"fallback: {fallbacks[0][1] if fallbacks else 'none'}")


def test_a_budget_no_solve_can_meet_hands_the_flight_to_the_pid(vehicle_factory):
    # The NMPC flies the hover (a generous budget: here it is the watchdog, not the host, on
    # trial), then QS_NMPC_BUDGET goes to 1 µs in flight (0 is its minimum): the next solve
    # overruns, the STATUSTEXT says so, and the cascaded PID, started cold, holds the hover.
    v = vehicle_factory(ap_args=("--param", "QS_CTRL=2", "--param", "QS_NMPC_BUDGET=200"))
    v.take_off(5.0, settle_s=1.0)
    v.wait_message("NAMED_VALUE_FLOAT", lambda m: m.name == "QS_FLY" and m.value == 2.0,
                   timeout_s=20)
    assert not _fallbacks(v)
    hold = v.truth[-1][1:]
    mark = len(v.log)
    assert v.set_param("QS_NMPC_BUDGET", 0.001) == pytest.approx(0.001)
    v.wait(lambda: _fallbacks(v, mark), 20, "the NMPC fallback")
    text = _fallbacks(v, mark)[0][1]
    assert "ms budget" in text and "> 0.0" in text, text
    t_fb = v.sim_time_s()
    v.wait_message("NAMED_VALUE_FLOAT", lambda m: m.name == "QS_FLY" and m.value == 0.0,
                   since=mark, timeout_s=20)
    track = v.fly_for(4.0)
    # the PID flew everything after the hand-over, and held the hover (measured: ≤ 0.05 m)
    after = [x for t, x in _reports(v, "QS_FLY", mark) if t > t_fb + 0.5]
    assert after and set(after) == {0.0}, after
    assert {x for _, x in _reports(v, "QS_CTRL", mark)} == {2.0}     # still selected
    assert max(distance(p[1:], hold) for p in track) < 0.5
    att = [m for m in v.log[mark:] if m.get_type() == "ATTITUDE"]
    assert att and max(max(abs(m.roll), abs(m.pitch)) for m in att) < math.radians(10.0)
    print(f"hand-over: {text}; worst distance from the hover "
          f"{max(distance(p[1:], hold) for p in track):.3f} m")
