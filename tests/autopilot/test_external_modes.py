"""OFFBOARD, POSCTL and ALTCTL on the real stack: entry only with a live stream, the vehicle
follows the setpoints or sticks, and a lost stream triggers PX4's failsafe."""
from __future__ import annotations

import math
import time

import pytest

from quadsitl.modes import FlightMode
from tests.stack import MAV, Vehicle

pytestmark = [pytest.mark.integration, pytest.mark.slow]
NAN = float("nan")
POSITION_MASK = 0b0000_1101_1111_1000    # x, y, z and yaw used (MAVSDK set_position_ned)
VELOCITY_MASK = 0b0000_1101_1100_0111    # vx, vy, vz and yaw used (MAVSDK set_velocity_ned)
STREAM_HZ = 20.0                          # wall time, as an offboard program streams
# The stick-loss timer counts wall time too (the slower of it and simulated time): PX4's 0.5 s
# is shorter than a stall of this test's own stream on a loaded core (one of a busy host's
# cores, shared with its vehicle, lost the sticks mid-climb and flew Return). The stick tests
# keep a margin of seconds; the loss itself is still flown, after the streams stop.
STICK_LOSS = ("--param", "COM_RC_LOSS_T=3")


def airborne(v: Vehicle, alt_m: float = 5.0) -> None:
    v.take_off(alt_m, settle_s=3.0)


def set_mode(v: Vehicle, mode: FlightMode) -> int:
    main, sub = mode.value
    return v.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)


def stream(v: Vehicle, send, seconds: float, until=None) -> None:
    """Call ``send()`` at STREAM_HZ of wall time for ``seconds`` (or until ``until()``)."""
    end = time.monotonic() + seconds
    next_send = 0.0
    while time.monotonic() < end:
        if time.monotonic() >= next_send:
            next_send = time.monotonic() + 1.0 / STREAM_HZ
            send()
        v.pump()
        if until is not None and until():
            return


def stream_sim(v: Vehicle, send, sim_s: float) -> None:
    """``stream`` for ``sim_s`` seconds of simulated time (a claim about the vehicle's
    response holds in its time, whatever the host's speed factor)."""
    v.wait(lambda: v.truth, 30.0, "ground truth")
    end_s = v.sim_time_s() + sim_s
    stream(v, send, 60.0 + 10 * sim_s, until=lambda: v.sim_time_s() >= end_s)
    assert v.sim_time_s() >= end_s, f"{sim_s} s of simulated time did not pass"


def local_target(v: Vehicle, mask: int, pos=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), yaw=0.0):
    return lambda: v.gcs.mav.set_position_target_local_ned_send(
        0, v.sysid, 1, MAV.MAV_FRAME_LOCAL_NED, mask, *pos, *vel, 0.0, 0.0, 0.0, yaw, 0.0)


def sticks(v: Vehicle, x=0, y=0, z=500, r=0):
    return lambda: v.gcs.mav.manual_control_send(v.sysid, x, y, z, r, 0)


def test_offboard_needs_a_stream_follows_position_and_velocity_and_fails_safe(vehicle_factory):
    v = vehicle_factory()
    airborne(v)
    assert set_mode(v, FlightMode.OFFBOARD) == MAV.MAV_RESULT_TEMPORARILY_REJECTED
    v.wait(lambda: "Switching to Offboard is currently not available" in v.texts, 5, "refusal")
    est = v.last["LOCAL_POSITION_NED"]
    target = (est.x + 6.0, est.y, est.z)
    send = local_target(v, POSITION_MASK, pos=target)
    stream(v, send, 1.0)                                      # the stream first, as PX4 wants
    assert set_mode(v, FlightMode.OFFBOARD) == MAV.MAV_RESULT_ACCEPTED
    stream(v, send, 60.0, until=lambda: abs(v.last["LOCAL_POSITION_NED"].x - target[0]) < 0.3)
    assert v.custom_mode == FlightMode.OFFBOARD.custom_mode
    assert abs(v.last["LOCAL_POSITION_NED"].x - target[0]) < 0.3
    # Velocity setpoints: east at 1 m/s.
    y0 = v.last["LOCAL_POSITION_NED"].y
    stream(v, local_target(v, VELOCITY_MASK, vel=(0.0, 1.0, 0.0)), 60.0,
           until=lambda: v.last["LOCAL_POSITION_NED"].y > y0 + 4.0)
    lp = v.last["LOCAL_POSITION_NED"]
    assert lp.y > y0 + 4.0 and lp.vy == pytest.approx(1.0, abs=0.3)
    # A setpoint with NaN in a used field is refused, and said so.
    v.gcs.mav.set_position_target_local_ned_send(0, v.sysid, 1, MAV.MAV_FRAME_LOCAL_NED,
                                                 POSITION_MASK, NAN, 0, -5, 0, 0, 0, 0, 0, 0,
                                                 0, 0)
    v.wait(lambda: any("NaN" in t or "not finite" in t or "finite" in t for t in v.texts), 5,
           "the NaN refusal")
    # The stream stops: after COM_OF_LOSS_T the failsafe holds position (no sticks here).
    v.wait(lambda: any("Failsafe activated" in t for t in v.texts), 20, "offboard loss")
    v.wait(lambda: v.custom_mode == FlightMode.LOITER.custom_mode, 10, "Hold")
    assert any("Failsafe: switching to Hold" in t for t in v.texts)
    v.wait(lambda: v.last["HEARTBEAT"].system_status == MAV.MAV_STATE_CRITICAL, 10,
           "HEARTBEAT saying a failsafe holds")


def test_position_mode_flies_on_sticks_and_holds_when_centred(vehicle_factory):
    v = vehicle_factory(ap_args=STICK_LOSS)
    airborne(v)
    assert set_mode(v, FlightMode.POSCTL) == MAV.MAV_RESULT_TEMPORARILY_REJECTED
    centre = sticks(v)
    stream(v, centre, 1.0)
    assert set_mode(v, FlightMode.POSCTL) == MAV.MAV_RESULT_ACCEPTED
    start = v.last["LOCAL_POSITION_NED"]
    stream_sim(v, centre, 1.5)
    held = v.last["LOCAL_POSITION_NED"]
    assert abs(held.x - start.x) < 0.5 and abs(held.y - start.y) < 0.5   # centred: hold
    stream(v, sticks(v, x=800), 60.0, until=lambda: v.last["LOCAL_POSITION_NED"].x > held.x + 8)
    assert v.last["LOCAL_POSITION_NED"].x > held.x + 8                     # forward = north
    assert abs(v.last["LOCAL_POSITION_NED"].y - held.y) < 1.0
    stream_sim(v, centre, 4.0)
    brake = v.last["LOCAL_POSITION_NED"]
    stream_sim(v, centre, 2.0)
    stopped = v.last["LOCAL_POSITION_NED"]
    assert abs(stopped.x - brake.x) < 0.7 and abs(stopped.vx) < 0.3       # braked and locked
    assert abs(stopped.z - held.z) < 0.5                                  # altitude held


def test_altitude_mode_climbs_on_throttle_and_sticks_lost_return_home(vehicle_factory):
    v = vehicle_factory(ap_args=STICK_LOSS)
    airborne(v)
    stream(v, sticks(v), 1.0)
    assert set_mode(v, FlightMode.ALTCTL) == MAV.MAV_RESULT_ACCEPTED
    z0 = v.last["LOCAL_POSITION_NED"].z
    stream(v, sticks(v, z=900), 60.0, until=lambda: v.last["LOCAL_POSITION_NED"].z < z0 - 3.0)
    assert v.last["LOCAL_POSITION_NED"].z < z0 - 3.0                      # throttle up: climb
    stream_sim(v, sticks(v), 3.0)
    z1 = v.last["LOCAL_POSITION_NED"].z
    stream_sim(v, sticks(v), 2.0)
    assert abs(v.last["LOCAL_POSITION_NED"].z - z1) < 0.5                 # centred: hold alt
    # Sticks stop: PX4's manual-control-loss failsafe flies home.
    v.wait(lambda: any("manual control lost" in t for t in v.texts), 20, "stick loss")
    v.wait(lambda: v.custom_mode == FlightMode.RTL.custom_mode, 10, "Return")


def attitude_target(v: Vehicle, q, thrust: float, rates=(0.0, 0.0, 0.0), mask: int = 0b111):
    """SET_ATTITUDE_TARGET as MAVSDK's set_attitude sends it (body rates ignored) or, with
    ``mask`` 0b1000_0000 (attitude ignored), as its set_attitude_rate."""
    return lambda: v.gcs.mav.set_attitude_target_send(0, v.sysid, 1, mask, q, *rates, thrust)


def quat_from_euler(roll: float, pitch: float, yaw: float):
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


@pytest.mark.parametrize("controller", [0, 1, 2], ids=["pid", "composite", "nmpc"])
def test_offboard_attitude_and_rate_targets_are_flown_and_position_control_resumes(
        vehicle_factory, controller):
    # The composite flies attitude targets with its own channels; under the NMPC the
    # cascade's attitude stage flies them (QS_FLY says who).
    v = vehicle_factory(ap_args=("--param", f"QS_CTRL={controller}",
                                 "--param", "QS_NMPC_BUDGET=200"))
    airborne(v)
    yaw = v.last["ATTITUDE"].yaw
    hover = 0.5   # thrust-to-weight 2: hover at half the maximum
    # Level with a little more than hover thrust: climbs.
    level = attitude_target(v, quat_from_euler(0, 0, yaw), hover + 0.05)
    stream(v, level, 1.0)
    assert set_mode(v, FlightMode.OFFBOARD) == MAV.MAV_RESULT_ACCEPTED
    z0 = v.last["LOCAL_POSITION_NED"].z
    stream(v, level, 60.0, until=lambda: v.last["LOCAL_POSITION_NED"].z < z0 - 2.0)
    assert v.last["LOCAL_POSITION_NED"].z < z0 - 2.0
    # Pitch 8° nose down at hover thrust: the attitude follows and the vehicle speeds forward.
    nose_down = attitude_target(v, quat_from_euler(0, math.radians(-8), yaw), hover)
    x0 = v.last["LOCAL_POSITION_NED"].x
    mark = len(v.log)
    stream(v, nose_down, 60.0, until=lambda: abs(v.last["LOCAL_POSITION_NED"].x - x0) > 4.0)
    att = v.last["ATTITUDE"]
    assert att.pitch == pytest.approx(math.radians(-8), abs=math.radians(2))
    flying = v.wait_message("NAMED_VALUE_FLOAT", lambda m: m.name == "QS_FLY", since=mark)
    assert flying.value == {0: 0, 1: 1, 2: 0}[controller]      # CONTROLLER_CODES
    lp = v.last["LOCAL_POSITION_NED"]
    heading = (math.cos(yaw), math.sin(yaw))
    assert (lp.vx * heading[0] + lp.vy * heading[1]) > 1.0        # forward, along the heading
    # Body rates only (attitude ignored): a yaw rate of 0.6 rad/s is flown.
    spin = attitude_target(v, [1, 0, 0, 0], hover, rates=(0.0, 0.0, 0.6), mask=0b1000_0000)
    # 2 simulated seconds (a wall-time span is tens of simulated seconds at --speed max on
    # a quiet machine: at hover thrust and the nose-down tilt held, the vehicle sinks to the
    # ground meanwhile)
    t_spin_ms = v.last["ATTITUDE"].time_boot_ms + 2000
    stream(v, spin, 30.0, until=lambda: v.last["ATTITUDE"].time_boot_ms >= t_spin_ms)
    assert v.last["ATTITUDE"].yawspeed == pytest.approx(0.6, abs=0.15)
    # Back to position setpoints: the position loop takes over and holds a point.
    est = v.last["LOCAL_POSITION_NED"]
    target = (est.x, est.y, est.z)
    stream(v, local_target(v, POSITION_MASK, pos=target, yaw=yaw), 60.0,
           until=lambda: math.dist((v.last["LOCAL_POSITION_NED"].x,
                                    v.last["LOCAL_POSITION_NED"].y,
                                    v.last["LOCAL_POSITION_NED"].z), target) < 0.5
           and abs(v.last["LOCAL_POSITION_NED"].vx) < 0.2)
    lp = v.last["LOCAL_POSITION_NED"]
    assert math.dist((lp.x, lp.y, lp.z), target) < 0.5
