"""Telemetry builders: every streamed message packs, with MAVLink's scalings hand-checked."""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from autopilot.mavlink import telemetry
from quadsitl.modes import FlightMode
from autopilot.mavlink.streams import API_RATES_HZ, BUILDERS, GCS_RATES_HZ


def snapshot(**changes) -> telemetry.Snapshot:
    base = dict(
        time_us=12_345_678, armed=True, mode=FlightMode.MISSION, landed=False,
        pos_ned_m=(1.0, -2.0, -5.0), vel_ned_mps=(0.5, -0.25, -1.0), roll_rad=0.1,
        pitch_rad=-0.05, yaw_rad=math.radians(-90), rates_frd_radps=(0.01, 0.02, 0.03),
        q_wxyz=(1.0, 0.0, 0.0, 0.0), lat_deg=47.3977420, lon_deg=8.5455940, alt_amsl_m=493.0,
        home=(47.397742, 8.545594, 488.0, 0.0, 0.0, 0.0), sensors_present=0x2F,
        sensors_healthy=0x2F, prearm_ok=True, battery_v=15.8, battery_a=14.2, battery_pct=87,
        system_status=mavlink2.MAV_STATE_ACTIVE,
        gps=(3, 473977420, 85455940, 493000, 50, 70, 56, 1234, 12),
        imu=((0.0, 0.0, -9.8), (0.0, 0.0, 0.0), (0.2, 0.0, 0.4), 955.0, 493.0, 15.0))
    base.update(changes)
    return telemetry.Snapshot(**base)


@pytest.mark.parametrize("name", sorted(set(GCS_RATES_HZ) | set(API_RATES_HZ)))
def test_every_streamed_message_builds_and_packs(name):
    msg = BUILDERS[name](snapshot())
    assert msg is not None and msg.get_type() == name
    mav = mavlink2.MAVLink(None, 1, 1)
    decoded = mavlink2.MAVLink(None).parse_buffer(msg.pack(mav))
    assert decoded and decoded[0].get_type() == name


def test_global_position_int_uses_mavlinks_integer_scalings():
    m = telemetry.global_position_int(snapshot())
    assert (m.lat, m.lon) == (473977420, 85455940)
    assert m.alt == 493000 and m.relative_alt == 5000          # mm
    assert (m.vx, m.vy, m.vz) == (50, -25, -100)               # cm/s
    assert m.hdg == 27000                                      # −90° → 270.00°
    assert m.time_boot_ms == 12345


def test_heartbeat_carries_px4_identity_mode_and_armed_flag():
    hb = telemetry.heartbeat(snapshot())
    assert hb.type == mavlink2.MAV_TYPE_QUADROTOR and hb.autopilot == mavlink2.MAV_AUTOPILOT_PX4
    assert hb.custom_mode == FlightMode.MISSION.custom_mode
    assert hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not telemetry.heartbeat(snapshot(armed=False)).base_mode \
        & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED


def test_sys_status_prearm_bit_follows_the_checks():
    bit = mavlink2.MAV_SYS_STATUS_PREARM_CHECK
    assert telemetry.sys_status(snapshot()).onboard_control_sensors_health & bit
    assert not telemetry.sys_status(snapshot(prearm_ok=False)).onboard_control_sensors_health \
        & bit
    s = telemetry.sys_status(snapshot())
    assert s.voltage_battery == 15800 and s.current_battery == 1420 and s.battery_remaining == 87


def test_servo_output_reports_pwm_microseconds():
    m = telemetry.servo_output_raw(snapshot(motor_cmd=(0.0, 0.5, 1.0, 0.25)))
    assert (m.servo1_raw, m.servo2_raw, m.servo3_raw, m.servo4_raw) == (1000, 1500, 2000, 1250)
    off = telemetry.servo_output_raw(snapshot(armed=False, motor_cmd=(0.5,) * 4))
    assert off.servo1_raw == 1000
