"""OFFBOARD building blocks: setpoint decoding per type_mask and frame, validation, the stream
monitor's entry/loss timing, and the loss action (autopilot.flight.offboard)."""
from __future__ import annotations

import math

import pytest

from autopilot.control.attitude_control import AttitudeControlParams
from autopilot.control.cascade import VehicleState
from autopilot.control.position_control import PositionControlParams
from autopilot.flight.manual_control import ManualControlParams
from quadsitl.modes import FlightMode
from autopilot.flight.offboard import (
    NO_LOCAL_POSITION, NO_OFFBOARD_SIGNAL, LossAction, OffboardLimits, OffboardMonitor,
    OffboardParams, OffboardSetpoint, TextThrottle, decode_attitude_target, decode_global_int,
    decode_local_ned, offboard_entry_refusal, offboard_loss_action)
from quadsitl.geodesy import LocalTangentPlane
from quadsitl.paramspec import ParamStore, param_specs

NAN = float("nan")
# type_masks exactly as MAVSDK's offboard plugin sends them (offboard_impl.cpp)
POSITION_YAW = 8 | 16 | 32 | 64 | 128 | 256 | 2048              # send_position_ned
VELOCITY_NED_YAW = 1 | 2 | 4 | 64 | 128 | 256 | 2048            # send_velocity_ned
VELOCITY_BODY_YAW_RATE = 1 | 2 | 4 | 64 | 128 | 256 | 1024      # send_velocity_body, frame 8
POSITION_VELOCITY = 64 | 128 | 256 | 2048                        # send_position_velocity_ned
POSITION_VELOCITY_ACC = 2048                                     # pos + vel + acc feed-forward
ACCELERATION = 1 | 2 | 4 | 8 | 16 | 32 | 1024 | 2048            # send_acceleration_ned
EVERYTHING_IGNORED = 0xFFF & ~512


def state_at(x=0.0, y=0.0, z=-10.0, yaw_deg=0.0, vel=(0.0, 0.0, 0.0)) -> VehicleState:
    h = math.radians(yaw_deg) / 2
    return VehicleState((x, y, z), vel, (math.cos(h), 0.0, 0.0, math.sin(h)), (0.0, 0.0, 0.0))


def local(mask, frame=1, pos=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), acc=(0.0, 0.0, 0.0),
          yaw=0.0, yaw_rate=0.0, state=None, limits=None) -> OffboardSetpoint:
    return decode_local_ned(state or state_at(), frame, mask, pos, vel, acc, yaw, yaw_rate,
                            limits)


def is_nan3(v) -> bool:
    return all(math.isnan(c) for c in v)


# ---- SET_POSITION_TARGET_LOCAL_NED, every MAVSDK type_mask -------------------------------------
def test_position_and_yaw_setpoint_controls_position_only():
    sp = local(POSITION_YAW, pos=(1.0, 2.0, -3.0), vel=(9.0, 9.0, 9.0), yaw=0.5, yaw_rate=9.0)
    t = sp.trajectory
    assert sp.ok and sp.attitude is None
    assert t.pos_ned_m == (1.0, 2.0, -3.0)
    assert is_nan3(t.vel_ned_mps) and is_nan3(t.acc_ned_mps2)
    assert t.yaw_rad == 0.5 and math.isnan(t.yaw_rate_radps)
    assert sp.needs_position


def test_velocity_ned_and_yaw_setpoint_leaves_position_free():
    sp = local(VELOCITY_NED_YAW, pos=(5.0, 5.0, 5.0), vel=(1.0, -2.0, 0.5), yaw=-1.0)
    t = sp.trajectory
    assert is_nan3(t.pos_ned_m) and t.vel_ned_mps == (1.0, -2.0, 0.5)
    assert t.yaw_rad == -1.0 and not sp.needs_position


def test_body_velocity_at_yaw_90_deg_points_forward_east_and_right_south():
    # Heading east: forward 2 m/s → east, right 1 m/s → south; down is not rotated.
    sp = local(VELOCITY_BODY_YAW_RATE, frame=8, vel=(2.0, 1.0, -0.5), yaw=7.0, yaw_rate=0.3,
               state=state_at(yaw_deg=90.0))
    n, e, d = sp.trajectory.vel_ned_mps
    assert (n, e, d) == pytest.approx((-1.0, 2.0, -0.5), abs=1e-12)
    assert math.isnan(sp.trajectory.yaw_rad) and sp.trajectory.yaw_rate_radps == 0.3


def test_position_with_velocity_feed_forward_keeps_both():
    sp = local(POSITION_VELOCITY, pos=(3.0, 4.0, -5.0), vel=(1.0, 0.0, -0.2), yaw=0.1)
    assert sp.trajectory.pos_ned_m == (3.0, 4.0, -5.0)
    assert sp.trajectory.vel_ned_mps == (1.0, 0.0, -0.2)
    assert is_nan3(sp.trajectory.acc_ned_mps2)


def test_position_velocity_and_acceleration_feed_forward_keeps_all_three():
    sp = local(POSITION_VELOCITY_ACC, pos=(3.0, 4.0, -5.0), vel=(1.0, 0.0, 0.0),
               acc=(0.0, 2.0, 0.0), yaw=0.1)
    t = sp.trajectory
    assert t.pos_ned_m == (3.0, 4.0, -5.0) and t.vel_ned_mps == (1.0, 0.0, 0.0)
    assert t.acc_ned_mps2 == (0.0, 2.0, 0.0)


def test_acceleration_only_setpoint_has_no_yaw():
    sp = local(ACCELERATION, acc=(1.0, 0.0, -0.5), yaw=3.0, yaw_rate=3.0)
    t = sp.trajectory
    assert is_nan3(t.pos_ned_m) and is_nan3(t.vel_ned_mps)
    assert t.acc_ned_mps2 == (1.0, 0.0, -0.5)
    assert math.isnan(t.yaw_rad) and math.isnan(t.yaw_rate_radps)


def test_body_acceleration_is_rotated_by_yaw_like_velocity():
    sp = local(ACCELERATION, frame=8, acc=(1.0, 0.0, 0.0), state=state_at(yaw_deg=90.0))
    assert sp.trajectory.acc_ned_mps2 == pytest.approx((0.0, 1.0, 0.0), abs=1e-12)


def test_body_ned_position_is_absolute_as_the_mavlink_spec_says():
    sp = local(POSITION_YAW, frame=8, pos=(1.0, 2.0, -3.0), state=state_at(5.0, 5.0, yaw_deg=90.0))
    assert sp.trajectory.pos_ned_m == (1.0, 2.0, -3.0)


# ---- offset frames ------------------------------------------------------------------------------
def test_local_offset_position_is_relative_to_the_present_position_without_rotation():
    sp = local(POSITION_YAW, frame=7, pos=(1.0, 2.0, -1.0), yaw=0.2,
               state=state_at(10.0, 20.0, -5.0, yaw_deg=90.0))
    assert sp.trajectory.pos_ned_m == (11.0, 22.0, -6.0)
    assert sp.trajectory.yaw_rad == 0.2      # yaw stays absolute


def test_body_offset_position_and_yaw_are_relative_to_position_and_heading():
    # Heading east: 1 m forward → +1 east, 2 m right → −2 north, 1 m up; yaw +0.5 rad on 90°.
    sp = local(POSITION_YAW, frame=9, pos=(1.0, 2.0, -1.0), yaw=0.5,
               state=state_at(10.0, 20.0, -5.0, yaw_deg=90.0))
    assert sp.trajectory.pos_ned_m == pytest.approx((8.0, 21.0, -6.0), abs=1e-12)
    assert sp.trajectory.yaw_rad == pytest.approx(math.pi / 2 + 0.5)


def test_offset_frame_without_a_position_estimate_is_refused():
    sp = local(POSITION_YAW, frame=7, pos=(1.0, 0.0, 0.0), state=state_at(NAN, NAN, NAN))
    assert not sp.ok and "no position estimate" in sp.reason


@pytest.mark.parametrize("frame", [0, 2, 12, 21])
def test_unsupported_frame_is_refused_naming_it(frame):
    sp = local(POSITION_YAW, frame=frame)
    assert not sp.ok and sp.trajectory is None and f"frame {frame} unsupported" in sp.reason


# ---- validation ---------------------------------------------------------------------------------
def test_nan_in_a_used_field_is_refused_naming_the_field():
    sp = local(VELOCITY_NED_YAW, vel=(1.0, NAN, 0.0))
    assert not sp.ok and "vy not finite" in sp.reason


def test_nan_in_a_masked_field_is_fine():
    sp = local(VELOCITY_NED_YAW, pos=(NAN, NAN, NAN), acc=(NAN, math.inf, NAN),
               vel=(1.0, 0.0, 0.0), yaw_rate=NAN)
    assert sp.ok and sp.trajectory.vel_ned_mps == (1.0, 0.0, 0.0)


def test_infinite_yaw_when_used_is_refused():
    sp = local(POSITION_YAW, yaw=math.inf)
    assert not sp.ok and "yaw not finite" in sp.reason


def test_everything_masked_is_refused():
    sp = local(EVERYTHING_IGNORED)
    assert not sp.ok and "all fields ignored" in sp.reason


def test_force_setpoint_is_refused_as_in_px4():
    sp = local(1 | 2 | 4 | 8 | 16 | 32 | 512 | 1024 | 2048, acc=(1.0, 0.0, 0.0))
    assert not sp.ok and "force not supported" in sp.reason


def test_x_without_y_is_refused():
    sp = local(2 | 8 | 16 | 32 | 64 | 128 | 256 | 2048, pos=(1.0, 0.0, -2.0))
    assert not sp.ok and "x/y not paired" in sp.reason


def test_horizontal_position_without_any_vertical_setpoint_is_refused():
    sp = local(4 | 8 | 16 | 32 | 64 | 128 | 256 | 2048, pos=(1.0, 2.0, 0.0))
    assert not sp.ok and "no vertical setpoint" in sp.reason


@pytest.mark.parametrize("kwargs,why", [
    (dict(mask=POSITION_YAW, pos=(20_000.0, 0.0, -10.0)), "m from origin"),
    (dict(mask=VELOCITY_NED_YAW, vel=(12.5, 0.0, 0.0)), "speed 12.5 > 12.0 m/s"),
    (dict(mask=VELOCITY_NED_YAW, vel=(0.0, 0.0, -4.0)), "climb 4.0 > 3.0 m/s"),
    (dict(mask=VELOCITY_NED_YAW, vel=(0.0, 0.0, 2.0)), "descent 2.0 > 1.5 m/s"),
    (dict(mask=ACCELERATION, acc=(20.0, 0.0, 15.0)), "accel 25.0 > 20.0 m/s^2"),
    (dict(mask=VELOCITY_BODY_YAW_RATE, frame=8, yaw_rate=math.radians(250.0)),
     "yaw rate 250 > 200 deg/s"),
])
def test_out_of_envelope_setpoint_is_refused_with_the_numbers(kwargs, why):
    mask = kwargs.pop("mask")
    sp = local(mask, **kwargs)
    assert not sp.ok and why in sp.reason
    assert len(sp.reason) <= 50           # one STATUSTEXT


def test_setpoint_at_the_limit_is_accepted_even_after_float32_rounding():
    import struct
    just_12 = struct.unpack("f", struct.pack("f", 12.0))[0]
    assert local(VELOCITY_NED_YAW, vel=(just_12, 0.0, 0.0)).ok
    assert local(VELOCITY_NED_YAW, vel=(0.0, 0.0, -3.0)).ok


def test_limits_follow_the_position_controller_parameters():
    lim = OffboardLimits.from_params(OffboardParams(max_dist_m=100.0),
                                     PositionControlParams(xy_vel_max_mps=5.0),
                                     AttitudeControlParams())
    assert not local(VELOCITY_NED_YAW, vel=(6.0, 0.0, 0.0), limits=lim).ok
    assert local(VELOCITY_NED_YAW, vel=(6.0, 0.0, 0.0)).ok          # default 12 m/s
    assert not local(POSITION_YAW, pos=(101.0, 0.0, 0.0), limits=lim).ok


def test_default_limits_are_the_default_parameters():
    assert OffboardLimits() == OffboardLimits.from_params(
        OffboardParams(), PositionControlParams(), AttitudeControlParams())


# ---- SET_POSITION_TARGET_GLOBAL_INT -------------------------------------------------------------
HOME = (47.397742, 8.545594, 488.0)


@pytest.fixture
def ltp():
    return LocalTangentPlane(*HOME)


def test_global_position_amsl_is_converted_to_local_ned(ltp):
    lat, lon, alt = ltp.geodetic_from_ned(100.0, -50.0, -20.0)
    sp = decode_global_int(5, POSITION_YAW, round(lat * 1e7), round(lon * 1e7), alt,
                           (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1.0, 0.0, ltp.ned_from_geodetic)
    assert sp.ok
    assert sp.trajectory.pos_ned_m == pytest.approx((100.0, -50.0, -20.0), abs=0.02)  # 1e-7°
    assert sp.trajectory.yaw_rad == 1.0


@pytest.mark.parametrize("frame", [3, 6])
def test_global_relative_altitude_is_above_home(ltp, frame):
    lat, lon, _ = ltp.geodetic_from_ned(10.0, 10.0, 0.0)
    sp = decode_global_int(frame, POSITION_YAW, round(lat * 1e7), round(lon * 1e7), 15.0,
                           (0, 0, 0), (0, 0, 0), 0.0, 0.0, ltp.ned_from_geodetic,
                           home_alt_amsl_m=HOME[2] + 2.0)   # home 2 m above the origin
    assert sp.trajectory.pos_ned_m == pytest.approx((10.0, 10.0, -17.0), abs=0.02)


def test_global_relative_altitude_without_home_is_refused(ltp):
    sp = decode_global_int(6, POSITION_YAW, 473977420, 85455940, 10.0, (0, 0, 0), (0, 0, 0),
                           0.0, 0.0, ltp.ned_from_geodetic)
    assert not sp.ok and "no home altitude" in sp.reason


@pytest.mark.parametrize("frame", [10, 11])
def test_global_terrain_frame_is_refused(ltp, frame):
    sp = decode_global_int(frame, POSITION_YAW, 473977420, 85455940, 10.0, (0, 0, 0),
                           (0, 0, 0), 0.0, 0.0, ltp.ned_from_geodetic)
    assert not sp.ok and "terrain altitude unsupported" in sp.reason


def test_global_position_before_a_global_origin_is_refused():
    sp = decode_global_int(5, POSITION_YAW, 473977420, 85455940, 500.0, (0, 0, 0), (0, 0, 0),
                           0.0, 0.0, None)
    assert not sp.ok and "no global origin" in sp.reason


def test_global_velocity_only_needs_no_converter():
    sp = decode_global_int(5, VELOCITY_NED_YAW, 0, 0, NAN, (1.0, 2.0, 0.0), (0, 0, 0), 0.5,
                           0.0, None)
    assert sp.ok and sp.trajectory.vel_ned_mps == (1.0, 2.0, 0.0)
    assert is_nan3(sp.trajectory.pos_ned_m)


def test_global_lat_lon_without_altitude_is_refused(ltp):
    sp = decode_global_int(5, POSITION_YAW | 4, 473977420, 85455940, 0.0, (0, 0, 1.0),
                           (0, 0, 0), 0.0, 0.0, ltp.ned_from_geodetic)
    assert not sp.ok and "not given together" in sp.reason


def test_global_latitude_out_of_range_is_refused(ltp):
    sp = decode_global_int(5, POSITION_YAW, 950000000, 0, 500.0, (0, 0, 0), (0, 0, 0), 0.0,
                           0.0, ltp.ned_from_geodetic)
    assert not sp.ok and "lat/lon out of range" in sp.reason


# ---- SET_ATTITUDE_TARGET ------------------------------------------------------------------------
def test_attitude_and_thrust_as_mavsdk_set_attitude_sends_them():
    h = math.radians(10.0) / 2
    sp = decode_attitude_target(1 | 2 | 4, (math.cos(h), math.sin(h), 0.0, 0.0), 0.0, 0.0,
                                0.0, 0.6)
    a = sp.attitude
    assert sp.ok and sp.trajectory is None
    assert a.q_sp_wxyz == pytest.approx((math.cos(h), math.sin(h), 0.0, 0.0))
    assert is_nan3(a.rates_sp_frd_radps) and a.thrust_frac == 0.6


def test_body_rates_and_thrust_as_mavsdk_set_attitude_rate_sends_them():
    sp = decode_attitude_target(128, (0.0, 0.0, 0.0, 0.0), 0.1, -0.2, 0.3, 0.5)
    a = sp.attitude
    assert sp.ok and all(math.isnan(c) for c in a.q_sp_wxyz)   # zero quaternion, but ignored
    assert a.rates_sp_frd_radps == (0.1, -0.2, 0.3) and a.thrust_frac == 0.5


def test_slightly_unnormalised_quaternion_is_normalised():
    sp = decode_attitude_target(7, (1.02, 0.0, 0.0, 0.0), 0, 0, 0, 0.5)
    assert sp.attitude.q_sp_wxyz == pytest.approx((1.0, 0.0, 0.0, 0.0))


@pytest.mark.parametrize("args,why", [
    ((7, (0.0, 0.0, 0.0, 0.0), 0, 0, 0, 0.5), "quaternion not unit"),
    ((7, (NAN, 0.0, 0.0, 0.0), 0, 0, 0, 0.5), "quaternion not finite"),
    ((7, (1.0, 0.0, 0.0, 0.0), 0, 0, 0, 1.2), "thrust 1.20 outside 0..1"),
    ((128, (1.0, 0, 0, 0), 10.0, 0, 0, 0.5), "roll rate 573 > 220 deg/s"),
    ((128, (1.0, 0, 0, 0), 0, NAN, 0, 0.5), "pitch rate not finite"),
    ((7 | 64 | 128, (1.0, 0, 0, 0), 0, 0, 0, 0.5), "all fields ignored"),
    ((7 | 32, (1.0, 0, 0, 0), 0, 0, 0, 0.5), "thrust_body unsupported"),
])
def test_bad_attitude_target_is_refused(args, why):
    sp = decode_attitude_target(*args)
    assert not sp.ok and why in sp.reason and len(sp.reason) <= 50


def test_nan_thrust_is_fine_when_throttle_is_masked():
    sp = decode_attitude_target(7 | 64, (1.0, 0.0, 0.0, 0.0), 0, 0, 0, NAN)
    assert sp.ok and math.isnan(sp.attitude.thrust_frac)


# ---- the stream ---------------------------------------------------------------------------------
GOOD = OffboardSetpoint(trajectory=local(VELOCITY_NED_YAW).trajectory)
POSITION_SP = local(POSITION_YAW, pos=(0.0, 0.0, -5.0))
BAD = local(VELOCITY_NED_YAW, vel=(NAN, 0.0, 0.0))


def stream(monitor, t0, t1, hz, sp=GOOD):
    n = round((t1 - t0) * hz)
    for k in range(n + 1):
        monitor.on_setpoint(sp, t0 + k / hz)


def test_no_stream_is_lost_and_not_ready():
    m = OffboardMonitor()
    assert m.lost(5.0) and not m.ready_for_entry(5.0) and m.rate_hz(5.0) == 0.0


STRICT = OffboardParams(entry_stream_s=1.0)     # PX4's documented "> 2 Hz for over 1 s"


def test_first_fresh_setpoint_allows_entry_as_px4_firmware_does_for_mavsdk_start():
    # MAVSDK Offboard.start() switches mode right after its first setpoint.
    m = OffboardMonitor()
    m.on_setpoint(GOOD, 3.0)
    assert m.ready_for_entry(3.01) and not m.ready_for_entry(3.51)


def test_20_hz_stream_is_ready_after_one_second_and_lost_after_com_of_loss_t():
    m = OffboardMonitor(STRICT)
    stream(m, 10.0, 10.5, 20)
    assert not m.ready_for_entry(10.5)       # only half a second of stream
    stream(m, 10.55, 11.0, 20)
    assert m.ready_for_entry(11.0)
    assert m.rate_hz(11.0) == pytest.approx(20.0)
    # the stream stops at t = 11.0
    assert m.ready_for_entry(11.5) and not m.ready_for_entry(11.6)
    assert not m.lost(12.0) and m.lost(12.01)     # COM_OF_LOSS_T = 1.0 s


def test_exactly_2_hz_qualifies_but_1_hz_never_does():
    m2, m1 = OffboardMonitor(STRICT), OffboardMonitor(STRICT)
    stream(m2, 0.0, 1.0, 2)
    assert m2.ready_for_entry(1.0)
    for k in range(6):
        m1.on_setpoint(GOOD, float(k))
        assert not m1.ready_for_entry(float(k))
    assert not m1.lost(5.9)                  # 1 Hz keeps an engaged OFFBOARD alive, though


def test_a_gap_longer_than_half_a_second_restarts_the_entry_run():
    m = OffboardMonitor(STRICT)
    stream(m, 0.0, 1.0, 10)
    assert m.ready_for_entry(1.0)
    stream(m, 1.7, 2.6, 10)
    assert not m.ready_for_entry(2.6)
    m.on_setpoint(GOOD, 2.7)
    assert m.ready_for_entry(2.7)


def test_refused_setpoints_are_no_proof_of_life():
    m = OffboardMonitor()
    stream(m, 0.0, 2.0, 20, sp=BAD)
    assert not m.ready_for_entry(2.0) and m.lost(2.0) and m.latest is None


def test_short_loss_timeout_also_bounds_entry_freshness():
    m = OffboardMonitor(OffboardParams(loss_timeout_s=0.3))
    stream(m, 0.0, 1.0, 10)
    assert m.ready_for_entry(1.29) and not m.ready_for_entry(1.35)
    assert m.lost(1.35)


def test_clock_running_backwards_resets_the_stream():
    m = OffboardMonitor(STRICT)
    stream(m, 100.0, 102.0, 20)
    m.on_setpoint(GOOD, 0.5)                 # autopilot restarted its clock
    assert not m.ready_for_entry(0.5) and m.rate_hz(0.5) == 1.0


def test_fast_simulation_does_not_make_a_wall_clock_stream_look_lost():
    # 50x real time: MAVSDK's 20 Hz (wall) arrives every 1 s of simulated time.
    m = OffboardMonitor(STRICT)
    for k in range(30):
        m.on_setpoint(GOOD, 50.0 * 0.05 * k, link_s=0.05 * k)
    sim, wall = 50.0 * 0.05 * 29, 0.05 * 29
    assert m.ready_for_entry(sim, wall) and m.rate_hz(sim, wall) == pytest.approx(20.0, abs=1.0)
    assert not m.lost(sim + 40.0, wall + 0.8)     # 40 s simulated, 0.8 s on the client's clock
    assert m.lost(sim + 51.0, wall + 1.02)
    assert m.lost(sim + 2.0)                       # without the link clock it would trip


def test_paused_simulation_does_not_trip_the_loss_timer():
    m = OffboardMonitor()
    m.on_setpoint(GOOD, 10.0, link_s=100.0)
    assert not m.lost(10.2, 130.0)                 # 30 s of wall time, 0.2 s simulated
    assert m.lost(11.1, 130.0)


def test_entry_refusal_names_the_missing_signal_or_position():
    m = OffboardMonitor()
    assert offboard_entry_refusal(m, 0.0) == NO_OFFBOARD_SIGNAL
    stream(m, 0.0, 1.0, 10, sp=POSITION_SP)
    assert offboard_entry_refusal(m, 1.0) == ""
    assert offboard_entry_refusal(m, 1.0, position_ok=False) == NO_LOCAL_POSITION
    stream(m, 1.1, 2.0, 10)                  # velocity setpoints need no position
    assert offboard_entry_refusal(m, 2.0, position_ok=False) == ""


def test_latest_accepted_setpoint_is_kept():
    m = OffboardMonitor()
    m.on_setpoint(POSITION_SP, 0.0)
    m.on_setpoint(BAD, 0.1)
    assert m.latest is POSITION_SP


# ---- loss action --------------------------------------------------------------------------------
@pytest.mark.parametrize("act,manual,pos_ok,home_ok,mode", [
    (0, True, True, True, FlightMode.POSCTL),
    (0, True, False, True, FlightMode.ALTCTL),    # Position cannot run: Altitude
    (0, False, True, True, FlightMode.LOITER),    # no sticks: Hold
    (0, False, False, True, FlightMode.LAND),
    (1, True, True, True, FlightMode.ALTCTL),
    (1, False, True, True, FlightMode.LOITER),
    (2, True, True, True, FlightMode.ALTCTL),     # Stabilized: our nearest stick mode
    (2, False, True, True, FlightMode.LOITER),
    (3, False, True, True, FlightMode.RTL),
    (3, True, True, False, FlightMode.LAND),      # no home: Land
    (4, True, True, True, FlightMode.LAND),
    (5, True, True, True, FlightMode.LOITER),
    (5, True, False, True, FlightMode.LAND),
])
def test_loss_action_follows_com_obl_rc_act_with_px4_fallbacks(act, manual, pos_ok, home_ok,
                                                               mode):
    a = offboard_loss_action(OffboardParams(loss_action=act), manual, pos_ok, home_ok)
    assert a == LossAction(mode)


def test_loss_action_terminate_and_disarm_stop_the_motors():
    t = offboard_loss_action(OffboardParams(loss_action=6), True)
    d = offboard_loss_action(OffboardParams(loss_action=7), True)
    assert t.terminate and not t.disarm and t.mode is None
    assert d.disarm and not d.terminate and d.mode is None


@pytest.mark.parametrize("act", range(8))
def test_loss_statustext_fits_one_message_and_names_the_cause(act):
    texts = offboard_loss_action(OffboardParams(loss_action=act), True).texts
    assert texts[0] == "Failsafe activated: No offboard signal"
    assert all(len(t) <= 50 for t in texts)


def test_loss_text_names_the_mode_switched_to():
    a = offboard_loss_action(OffboardParams(loss_action=3), False)
    assert a.texts[1] == "Failsafe: switching to Return"


# ---- parameters and helpers ---------------------------------------------------------------------
def test_offboard_params_have_px4_names_defaults_and_bounds():
    specs = {s.name: s for s in param_specs(OffboardParams)}
    assert (specs["COM_OF_LOSS_T"].default, specs["COM_OF_LOSS_T"].min,
            specs["COM_OF_LOSS_T"].max) == (1.0, 0.0, 60.0)
    assert (specs["COM_OBL_RC_ACT"].default, specs["COM_OBL_RC_ACT"].max) == (0, 7)
    assert specs["COM_OBL_RC_ACT"].is_int
    assert specs["QS_OF_ENTRY_T"].default == 0.0     # PX4 firmware: one fresh setpoint
    assert all(len(n) <= 16 for n in specs)


def test_new_parameters_do_not_clash_with_the_node_parameter_store():
    from autopilot.control.mixer import MixerParams
    from autopilot.control.rate_control import RateControlParams
    from autopilot.estimator import EkfParams
    from autopilot.flight.vehicle_params import (CommanderParams, LandDetectorParams,
                                                 NavigationParams)
    from autopilot.control.cascade import CascadeParams
    store = ParamStore({"nav": NavigationParams, "commander": CommanderParams,
                        "land": LandDetectorParams, "ekf": EkfParams,
                        "pos": PositionControlParams, "att": AttitudeControlParams,
                        "rate": RateControlParams, "mixer": MixerParams,
                        "cascade": CascadeParams, "offboard": OffboardParams,
                        "manual": ManualControlParams})
    assert "COM_OF_LOSS_T" in store and "MPC_VEL_MANUAL" in store


def test_text_throttle_lets_each_text_through_once_per_second():
    th = TextThrottle(1.0)
    assert th.allow("a", 0.0) and not th.allow("a", 0.5) and th.allow("b", 0.5)
    assert th.allow("a", 1.0)
