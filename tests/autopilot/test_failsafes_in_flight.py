"""Each failsafe triggered on the real stack (lockstep, max speed, EKF on): the fault is made in
the simulator or by the ground station, and the vehicle must end in the configured state —
mode sequence, path and touchdown — with nothing stored changed."""
from __future__ import annotations

import math
import time

import pytest

from quadsitl.modes import FlightMode
from gcs_scripts import mission_client
from gcs_scripts.link import Link
from quadsitl.airframe import GRAVITY_MPS2
from quadsitl.mission_item import MISSION_TYPE_FENCE, MISSION_TYPE_RALLY, MissionItem
from simulator.params import ImuParams
from tests.conftest import free_instance
from tests.stack import MAV, Vehicle, simulator_args

pytestmark = [pytest.mark.integration, pytest.mark.slow]
NAN = float("nan")
SAFE_TOUCHDOWN_MPS = 1.0
# RTL_RETURN_ALT 0: return at the present height (PX4: "or stay higher"), so tests stay short.
AP_ARGS = ("--param", "RTL_RETURN_ALT=0", "--param", "RTL_DESCEND_ALT=5")


def airborne(v: Vehicle, alt_m: float = 8.0) -> None:
    v.take_off(alt_m, settle_s=4.0)


def modes_seen(v: Vehicle, since: int) -> list[FlightMode]:
    """The flight modes of the HEARTBEATs after log index ``since``, without repeats."""
    out: list[FlightMode] = []
    for m in v.log[since:]:
        if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == v.sysid:
            mode = FlightMode.from_custom_mode(m.custom_mode)
            if not out or out[-1] != mode:
                out.append(mode)
    return out


def land_and_disarm(v: Vehicle, timeout_s: float = 120.0) -> float:
    """Wait for the auto-disarm after touchdown; the touchdown speed the simulator measured."""
    v.wait(lambda: not v.armed, timeout_s, "landing and disarm")
    v.fly_for(1.5)   # the simulator's status (1 Hz) catches up
    return v.sim_values["TD_SPD"]


def link(v: Vehicle) -> Link:
    return Link(conn=v.gcs, url="test", target_system=v.sysid, target_component=1)


def stored_state(v: Vehicle) -> tuple:
    """The parameters that matter here and the stored mission, read back from the vehicle."""
    params = {n: _read(v, n)
              for n in ("NAV_DLL_ACT", "COM_LOW_BAT_ACT", "GF_ACTION", "MPC_XY_CRUISE")}
    items = mission_client.download(link(v))
    return params, [(it.command, it.x, it.y, it.z) for it in items]


def _read(v: Vehicle, name: str) -> float:
    mark = len(v.log)
    v.gcs.mav.param_request_read_send(v.sysid, 1, name.encode(), -1)
    return v.wait_message("PARAM_VALUE", lambda m: m.param_id == name, since=mark).param_value


def square_mission(v: Vehicle) -> list[MissionItem]:
    hp = v.wait_message("HOME_POSITION", timeout_s=30.0) if "HOME_POSITION" not in v.last \
        else v.last["HOME_POSITION"]
    lat, lon = hp.latitude, hp.longitude
    return [MissionItem(i, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV.MAV_CMD_NAV_WAYPOINT,
                        x=lat + dn, y=lon + de, z=8.0)
            for i, (dn, de) in enumerate(((900, 0), (900, 1300), (0, 1300)))]


def test_gcs_link_loss_returns_and_lands_and_changes_nothing_stored(vehicle_factory):
    v = vehicle_factory(ap_args=AP_ARGS + ("--param", "NAV_DLL_ACT=2",
                                           "--param", "COM_DL_LOSS_T=5"))
    mission_client.upload(link(v), square_mission(v))
    before = stored_state(v)
    airborne(v)
    # Fly 20 m north first, so that the return is a real return.
    assert v.command(MAV.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN,
                     *_offset(v, 20.0, 0.0)) == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: v.truth[-1][1] > 19.0, 60, "20 m north")
    mark = len(v.log)
    v.heartbeats = False
    v.wait(lambda: "Failsafe activated: no ground station link" in v.texts, 30, "link loss")
    assert "Failsafe: Return" in v.texts
    v.heartbeats = True   # the ground station is back, but the return goes on
    touchdown = land_and_disarm(v)
    assert modes_seen(v, mark)[:2] == [FlightMode.LOITER, FlightMode.RTL]
    assert math.hypot(v.truth[-1][1], v.truth[-1][2]) < 1.5   # home, where it took off
    assert touchdown < SAFE_TOUCHDOWN_MPS
    assert stored_state(v) == before


def _offset(v: Vehicle, north_m: float, east_m: float) -> tuple[float, float, float]:
    """DO_REPOSITION params 5–7 for a point ``north_m``/``east_m`` from home at the present
    altitude (AMSL)."""
    hp = v.last["HOME_POSITION"] if "HOME_POSITION" in v.last else v.wait_message("HOME_POSITION")
    gp = v.last["GLOBAL_POSITION_INT"]
    lat = hp.latitude * 1e-7 + north_m / 111_195.0
    lon = hp.longitude * 1e-7 + east_m / (111_195.0 * math.cos(math.radians(hp.latitude * 1e-7)))
    return lat, lon, gp.alt * 1e-3


def test_battery_critical_returns_and_emergency_lands(vehicle_factory):
    v = vehicle_factory(ap_args=AP_ARGS + ("--param", "COM_LOW_BAT_ACT=3"),
                        sim_args=("--param", "SIM_BAT_START=16"))
    airborne(v)
    assert v.command(MAV.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN,
                     *_offset(v, 0.0, 25.0)) == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: v.truth[-1][2] > 24.0, 60, "25 m east")
    mark = len(v.log)
    v.set_sim_param("SIM_BAT_DRAIN", 4.0)   # critical in half a minute, not in minutes
    v.wait(lambda: "Failsafe activated: battery low" in v.texts, 120, "low battery")
    v.wait(lambda: "Failsafe activated: battery critical" in v.texts, 120, "critical battery")
    i = v.texts.index("Failsafe activated: battery critical")
    assert v.texts[i + 1] == "Failsafe: Return"
    v.wait(lambda: "Failsafe activated: battery emergency" in v.texts, 120, "emergency battery")
    touchdown = land_and_disarm(v)
    seq = modes_seen(v, mark)
    assert seq[:3] == [FlightMode.LOITER, FlightMode.RTL, FlightMode.LAND], seq
    # The return had begun: it landed on the way home (or at home), not where it was.
    assert v.truth[-1][2] < 20.0
    assert touchdown < SAFE_TOUCHDOWN_MPS
    # On the ground with an empty battery it may not arm again.
    assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_DENIED


def test_fence_max_distance_returns_home(vehicle_factory):
    v = vehicle_factory(ap_args=AP_ARGS + ("--param", "GF_ACTION=3",
                                           "--param", "GF_MAX_HOR_DIST=15"))
    airborne(v)
    mark = len(v.log)
    assert v.command(MAV.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN,
                     *_offset(v, 30.0, 0.0)) == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: "Failsafe activated: max distance from home" in v.texts, 60, "fence breach")
    assert "Failsafe: Return" in v.texts
    touchdown = land_and_disarm(v)
    north = [n for _, n, _, _ in v.truth]
    assert 15.0 < max(north) < 22.0          # crossed the fence, then turned back
    assert abs(v.truth[-1][1]) < 1.5 and touchdown < SAFE_TOUCHDOWN_MPS
    assert FlightMode.RTL in modes_seen(v, mark)


def test_uploaded_polygon_fence_holds_at_the_boundary(vehicle_factory):
    v = vehicle_factory(ap_args=AP_ARGS + ("--param", "GF_ACTION=2"))
    hp = v.wait_message("HOME_POSITION", timeout_s=60.0)
    d = 1800   # 1e-7 deg ≈ 20 m in latitude
    corners = [(-d, -d), (-d, d), (d, d), (d, -d)]
    fence = [MissionItem(i, MAV.MAV_FRAME_GLOBAL_INT,
                         MAV.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, param1=4.0,
                         x=hp.latitude + a, y=hp.longitude + int(b * 1.48),
                         mission_type=MISSION_TYPE_FENCE) for i, (a, b) in enumerate(corners)]
    mission_client.upload(link(v), fence, mission_type=MISSION_TYPE_FENCE)
    airborne(v)
    assert v.command(MAV.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN,
                     *_offset(v, 40.0, 0.0)) == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: "Failsafe activated: outside the fence" in v.texts, 60, "fence breach")
    assert "Failsafe: Hold" in v.texts
    v.fly_for(8.0)
    assert v.custom_mode == FlightMode.LOITER.custom_mode and v.armed
    assert 19.0 < v.truth[-1][1] < 27.0      # held just beyond the 20 m edge, not at 40 m


def test_gps_loss_lands_on_dead_reckoning(vehicle_factory):
    """Unaided, the vehicle drifts as its IMU lets it: in hover a horizontal accelerometer bias
    is indistinguishable from a tilt, so the EKF cannot learn it and the vehicle accelerates by
    it from the GPS loss to touchdown (PX4's EKF2 the same). The bound is that drift for the
    simulator's worst bias on both axes, plus 1 m for the hover's offset at the loss."""
    v = vehicle_factory(ap_args=AP_ARGS)
    airborne(v)
    mark = len(v.log)
    start_ne_m = (v.truth[-1][1], v.truth[-1][2])
    lost_s = v.sim_time_s()
    v.set_sim_param("SIM_GPS_DISABLE", 1)
    v.wait(lambda: "Failsafe activated: no position (GPS lost)" in v.texts, 60, "GPS loss")
    assert "Failsafe: Land" in v.texts
    touchdown = land_and_disarm(v)
    unaided_s = v.sim_time_s() - lost_s
    assert FlightMode.LAND in modes_seen(v, mark)
    assert touchdown < SAFE_TOUCHDOWN_MPS
    drift_m = math.hypot(v.truth[-1][1] - start_ne_m[0], v.truth[-1][2] - start_ne_m[1])
    worst_bias_mps2 = math.sqrt(2.0) * ImuParams().accel_bias_mps2
    assert drift_m < 0.5 * worst_bias_mps2 * unaided_s ** 2 + 1.0, (drift_m, unaided_s)


def test_degraded_motor_is_detected_and_lands(vehicle_factory):
    v = vehicle_factory(ap_args=AP_ARGS)
    airborne(v)
    v.set_sim_param("SIM_MOT2_EFF", 0.5)
    t0 = v.sim_time_s()   # once the simulator has it: not the round trip's simulated time
    v.wait(lambda: "Failsafe activated: motor 2 degraded" in v.texts, 30, "motor detection")
    assert "Failsafe: Land" in v.texts
    detected_s = v.sim_time_s() - t0
    assert detected_s < 3.0
    v.wait(lambda: v.last["HEARTBEAT"].system_status == MAV.MAV_STATE_EMERGENCY, 10,
           "HEARTBEAT saying emergency")
    touchdown = land_and_disarm(v)
    assert touchdown < SAFE_TOUCHDOWN_MPS
    # No false alarm on the other motors, and the healthy flight before had none either.
    assert not any("motor 1" in t or "motor 3" in t or "motor 4" in t for t in v.texts)


LOST_MOTOR_TEXTS = ["Failsafe activated: motor 1 degraded", "Failsafe: Land",
                    "Failsafe activated: motor 1 lost", "Failsafe: Land",
                    "Disarmed by auto disarm on land"]


def test_lost_motor_is_detected_and_reported_and_the_touchdown_measured(vehicle_factory):
    """Beyond PX4: yaw is given up and the thrust direction flown on three rotors. On this
    airframe that does not save the vehicle: measured (the simulator's truth record), it
    tumbles within half a second of the loss, before the detection (QS_MOT_DET_T) — rolling
    at up to 14 rad/s, through 180° of tilt — and falls nearly straight down, at 12.7 m/s from
    10 m (free fall: 14.0 m/s), the same without the three-rotor allocation or at full
    throttle after the detection. So no attitude bound holds; the test asserts the detection
    and its words in order, a fall in place no faster than free fall, and the touchdown."""
    v = vehicle_factory(ap_args=AP_ARGS)
    airborne(v, alt_m=10.0)
    said = len(v.texts)
    first = len(v.truth)
    (n0, e0), height_m = v.truth[-1][1:3], v.truth_alt_m()
    v.set_sim_param("SIM_MOT1_EFF", 0.0)
    t0 = v.sim_time_s()   # once the simulator has it: not the round trip's simulated time
    v.wait(lambda: "Failsafe activated: motor 1 lost" in v.texts, 30, "motor loss")
    detected_s = v.sim_time_s() - t0
    touchdown = land_and_disarm(v, 180.0)
    assert v.texts[said:] == LOST_MOTOR_TEXTS, v.texts[said:]
    assert detected_s < 4.0, detected_s    # measured 1.1 or 2.2 s (tumbling: the estimate dips)
    assert v.sim_values["TD_CNT"] >= 1
    # Down from the height it was lost at, with its thrust partly against the fall (and not
    # pushed into the ground while upside down): slower than free fall, with margin over the
    # measured 12.72–12.75 m/s in four runs.
    free_fall_mps = math.sqrt(2.0 * GRAVITY_MPS2 * height_m)
    assert 0.0 < touchdown < min(free_fall_mps, 13.5), (touchdown, free_fall_mps)
    # Straight down: it landed where the motor went (measured 0.27–0.29 m away), no fly-away.
    assert all(math.hypot(n - n0, e - e0) < 2.0 for _, n, e, _ in v.truth[first:])
    print(f"lost motor: detected after {detected_s:.2f} s, touchdown {touchdown:.2f} m/s "
          f"(free fall {free_fall_mps:.2f})")


def test_flight_termination_stops_the_motors_and_says_so(vehicle_factory):
    v = vehicle_factory(ap_args=AP_ARGS)
    airborne(v, alt_m=6.0)
    assert v.command(MAV.MAV_CMD_DO_FLIGHTTERMINATION, 1) == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: v.last["HEARTBEAT"].system_status == MAV.MAV_STATE_FLIGHT_TERMINATION, 10,
           "termination state")
    v.wait(lambda: v.truth_alt_m() < 0.5, 30, "the fall")
    v.fly_for(1.5)
    assert v.sim_values["TD_MAX"] > 5.0          # it fell: motors really off
    assert "Failsafe activated: flight termination" in v.texts
    # Terminated until restarted: arming is refused.
    v.wait(lambda: not v.armed, 120, "disarm after the fall")
    assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_DENIED


def test_return_goes_to_a_rally_point_nearer_than_home(vehicle_factory):
    v = vehicle_factory(ap_args=AP_ARGS)
    hp = v.wait_message("HOME_POSITION", timeout_s=60.0)
    # Rally points 30 m north / 10 m east and 60 m south; home is at 0.
    lat_per_m = 1e7 / 111_195.0
    lon_per_m = lat_per_m / math.cos(math.radians(hp.latitude * 1e-7))
    rally = [MissionItem(i, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV.MAV_CMD_NAV_RALLY_POINT,
                         x=hp.latitude + int(n * lat_per_m), y=hp.longitude + int(e * lon_per_m),
                         z=10.0, mission_type=MISSION_TYPE_RALLY)
             for i, (n, e) in enumerate(((30.0, 10.0), (-60.0, 0.0)))]
    mission_client.upload(link(v), rally, mission_type=MISSION_TYPE_RALLY)
    airborne(v)
    assert v.command(MAV.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN,
                     *_offset(v, 22.0, 0.0)) == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: v.truth[-1][1] > 21.0, 60, "22 m north")
    assert v.command(MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH) == MAV.MAV_RESULT_ACCEPTED
    touchdown = land_and_disarm(v)
    _, n, e, _ = v.truth[-1]
    assert math.hypot(n - 30.0, e - 10.0) < 1.5, (n, e)   # the rally point, not home
    assert touchdown < SAFE_TOUCHDOWN_MPS


# The link-loss test's clock: the autopilot's wall clock (time.monotonic, its link timers'
# clock) runs at this rate of the real one, so the simulator at max speed outruns it many
# times over on any host; a late heartbeat's real seconds count a twentieth there.
AP_WALL_RATE = 0.05
SLOW_WALL_AUTOPILOT = """
import runpy, sys, threading, time  # threading first: its own waits keep the real clock
rate, real = float(sys.argv.pop(1)), time.monotonic
t0 = real()
time.monotonic = lambda: t0 + (real() - t0) * rate
sys.argv[0] = "autopilot"
runpy.run_module("autopilot", run_name="__main__", alter_sys=True)
"""


def test_link_loss_timer_does_not_trip_on_a_heartbeat_gap_within_it_in_wall_time(spawn):
    """A gap between heartbeats longer than COM_DL_LOSS_T in simulated time but well within
    it on the link's wall clock: a timer on simulated time alone trips, one that counts the
    slower of the two clocks (offboard._elapsed) must not. Faster than real time is what
    makes the two clocks differ, and a slow host's max speed may be slower than that (0.6×
    measured on a loaded one); so the autopilot's wall clock is the test's, running at
    AP_WALL_RATE of real time."""
    timeout_s = 5.0
    i = free_instance()
    spawn("-c", SLOW_WALL_AUTOPILOT, str(AP_WALL_RATE), "--instance", str(i), "--quiet",
          *AP_ARGS, "--param", "NAV_DLL_ACT=3", "--param", f"COM_DL_LOSS_T={timeout_s}")
    spawn(*simulator_args(i))
    v = Vehicle(i)
    try:
        v.take_off(8.0, settle_s=1.0)
        v.heartbeats = False              # from now on this test sends the station's heartbeats
        sent = []                         # (real wall s, simulated s) of each

        def beat():
            v.gcs.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            sent.append((time.monotonic(), v.sim_time_s()))

        beat()
        v.fly_for(1.5 * (timeout_s + 1.0))    # silence: longer than the timeout, simulated
        beat()
        v.fly_for(0.5)
        wall_gap_s = (sent[1][0] - sent[0][0]) * AP_WALL_RATE   # on the autopilot's clock
        sim_gap_s = sent[1][1] - sent[0][1]
        # The premise, as flown: past the timeout in simulated time (a timer on it alone
        # trips), half of it at most on the autopilot's wall clock.
        assert sim_gap_s > timeout_s + 1.0 and wall_gap_s < timeout_s / 2, (sim_gap_s,
                                                                            wall_gap_s)
        assert not any("no ground station link" in t for t in v.texts), v.texts[-5:]
        assert v.custom_mode == FlightMode.LOITER.custom_mode and v.armed
        print(f"link loss: a gap of {sim_gap_s:.1f} s simulated, {wall_gap_s:.2f} s on the "
              f"autopilot's wall clock")
    finally:
        v.close()
