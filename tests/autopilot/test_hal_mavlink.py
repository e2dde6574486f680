"""The MAVLink-HIL backend's conversions: hand-made HIL messages in → SI dataclasses out, and
the motor commands → HIL_ACTUATOR_CONTROLS bytes (interfaces.md's HIL semantics)."""
from __future__ import annotations

import math
import select
import socket

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from autopilot.estimator import MagSample
from autopilot.hal import (KIND_BATTERY, KIND_GNSS, KIND_IMU, KIND_TRUTH, BaroReading,
                           BatteryReading, GnssFix, GroundTruth, ImuFrame)
from autopilot.hal.mavlink_hil import MavlinkHil
from quadsitl.mavlink_udp import MavlinkUdp

SIM_SYSID, SIM_COMPID = 1, 51
ALL_FIELDS = 0x3F | 0x1C0 | (1 << 9) | (1 << 11) | (1 << 12)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def hil():
    """A HIL backend bound as the autopilot binds, and the simulator's socket talking to it."""
    port = _free_port()
    hal = MavlinkHil.open(f"udpin:127.0.0.1:{port}", 1, 1)
    sim = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sim.bind(("127.0.0.1", 0))
    sim.settimeout(2.0)
    mav = mavlink2.MAVLink(None, srcSystem=SIM_SYSID, srcComponent=SIM_COMPID)

    def send(*msgs) -> list:
        """One datagram holding ``msgs`` (as the simulator sends a tick), then what the
        backend reads from it."""
        sim.sendto(b"".join(m.pack(mav) for m in msgs), ("127.0.0.1", port))
        select.select([hal.fileno()], [], [], 2.0)   # the node's loop waits so, too
        assert hal.readable()
        return hal.receive()

    yield hal, sim, send
    sim.close()
    hal.close()


def _hil_sensor(fields=ALL_FIELDS, t_us=12_345_678):
    # values exact in float32, so the wire round trip is exact too
    return mavlink2.MAVLink_hil_sensor_message(
        t_us, 0.25, -0.5, -9.75, 0.0625, -0.125, 0.5, 0.21875, 0.015625, 0.4375,
        954.5, 0.0, 488.25, 21.5, fields, 0)


def test_hil_sensor_becomes_an_imu_frame_with_mag_and_baro_in_si(hil):
    hal, _, send = hil
    [frame] = send(_hil_sensor())
    assert isinstance(frame, ImuFrame) and frame.kind == KIND_IMU
    assert frame.time_us == 12_345_678
    assert frame.accel_frd_mps2 == (0.25, -0.5, -9.75)            # m/s², FRD
    assert frame.gyro_frd_radps == (0.0625, -0.125, 0.5)          # rad/s, uncalibrated
    assert frame.accel_ok and frame.gyro_ok
    mag = frame.mag()
    assert isinstance(mag, MagSample)
    assert mag.time_s == 12.345678
    np.testing.assert_array_equal(mag.field_frd_gauss, [0.21875, 0.015625, 0.4375])
    assert frame.mag() is mag                                     # decoded once
    assert frame.baro() == BaroReading(12.345678, 488.25, 95450.0, 21.5)  # hPa → Pa


def test_fields_updated_bits_say_which_sensors_are_fresh(hil):
    _, _, send = hil
    [imu_only] = send(_hil_sensor(fields=0x3F))
    assert imu_only.accel_ok and imu_only.gyro_ok
    assert imu_only.mag() is None and imu_only.baro() is None
    [partial] = send(_hil_sensor(fields=0x07 | 0x40 | (1 << 11), t_us=12_349_678))
    assert partial.accel_ok and not partial.gyro_ok
    assert partial.mag() is None       # a group counts only with all three axes
    baro = partial.baro()
    assert baro.pressure_alt_m == 488.25
    assert math.isnan(baro.pressure_pa) and math.isnan(baro.temperature_c)


def test_hil_gps_scalings(hil):
    _, _, send = hil
    gps = mavlink2.MAVLink_hil_gps_message(
        7_000_000, 3, 473977420, 85455940, 488123, 120, 250, 1005, 300, -400, 50, 12_350, 14,
        0, 0)
    [fix] = send(gps)
    assert isinstance(fix, GnssFix) and fix.kind == KIND_GNSS
    assert fix.time_us == 7_000_000 and fix.fix_type == 3 and fix.satellites == 14
    assert fix.lat_deg == pytest.approx(47.397742, abs=1e-12)     # 1e-7 deg
    assert fix.lon_deg == pytest.approx(8.545594, abs=1e-12)
    assert fix.alt_amsl_m == pytest.approx(488.123, abs=1e-9)     # mm
    assert fix.vel_ned_mps == pytest.approx((3.0, -4.0, 0.5))     # cm/s
    assert fix.h_acc_m == pytest.approx(1.2) and fix.v_acc_m == pytest.approx(2.5)  # cm
    assert fix.ground_speed_mps == pytest.approx(10.05)
    assert fix.course_deg == pytest.approx(123.5)                 # cdeg


def test_hil_gps_unknowns_are_inf_and_nan_not_numbers(hil):
    _, _, send = hil
    gps = mavlink2.MAVLink_hil_gps_message(7_000_000, 1, 0, 0, 0, 65535, 65535, 65535, 0, 0, 0,
                                           65535, 255, 0, 0)
    [fix] = send(gps)
    assert fix.h_acc_m == math.inf and fix.v_acc_m == math.inf
    assert math.isnan(fix.ground_speed_mps) and math.isnan(fix.course_deg)


def test_battery_status_scalings(hil):
    _, _, send = hil
    send(_hil_sensor(t_us=9_000_000))
    batt = mavlink2.MAVLink_battery_status_message(
        0, 0, 1, 32767, [4050, 4050, 4025, 4000] + [65535] * 6, 1420, 500, 80, 87, 0, 1,
        [0] * 4, 0, 0)
    [b] = send(batt)
    assert isinstance(b, BatteryReading) and b.kind == KIND_BATTERY
    assert b.voltage_v == pytest.approx(16.125)     # per-cell mV, 65535 = no cell
    assert b.current_a == pytest.approx(14.2)       # cA
    assert b.remaining_frac == pytest.approx(0.87)  # %
    assert b.time_us == 9_000_000                   # the clock when it came
    unknown = mavlink2.MAVLink_battery_status_message(
        0, 0, 1, 32767, [12000] + [65535] * 9, -1, -1, -1, -1, 0, 1, [0] * 4, 0, 0)
    [u] = send(unknown)
    assert u.voltage_v == pytest.approx(12.0)
    assert math.isnan(u.current_a) and math.isnan(u.remaining_frac)


def test_hil_state_quaternion_is_ground_truth(hil):
    _, _, send = hil
    st = mavlink2.MAVLink_hil_state_quaternion_message(
        5_000_000, [1.0, 0.0, 0.0, 0.0], 0.5, -0.25, 0.125, 473977420, 85455940, 493000,
        150, -250, 100, 0, 0, 0, 0, -1000)
    [tr] = send(st)
    assert isinstance(tr, GroundTruth) and tr.kind == KIND_TRUTH
    assert tr.time_us == 5_000_000
    assert (tr.lat_deg, tr.lon_deg) == pytest.approx((47.397742, 8.545594), abs=1e-12)
    assert tr.alt_amsl_m == pytest.approx(493.0)
    assert tr.vel_ned_mps == pytest.approx((1.5, -2.5, 1.0))
    assert tr.q_wxyz == (1.0, 0.0, 0.0, 0.0) and tr.rates_frd_radps == (0.5, -0.25, 0.125)


def test_a_tick_comes_in_send_order_and_other_messages_are_counted_as_ignored(hil):
    hal, _, send = hil
    gps = mavlink2.MAVLink_hil_gps_message(7_000_000, 3, 1, 2, 3, 100, 100, 0, 0, 0, 0,
                                           65535, 10, 0, 0)
    hb = mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
    other = mavlink2.MAVLink_system_time_message(0, 0)
    readings = send(gps, hb, other, _hil_sensor())
    assert [r.kind for r in readings] == [KIND_GNSS, KIND_IMU]
    assert hal.link.counters.ignored_messages == 1
    assert hal.beats == 1   # a heartbeat is the simulator's proof of life (a paused one)


def test_write_actuators_is_one_lockstep_hil_actuator_controls():
    port = _free_port()
    sim = MavlinkUdp("udpin", "127.0.0.1", port, SIM_SYSID, SIM_COMPID)
    hal = MavlinkHil.open(f"udpout:127.0.0.1:{port}", 1, 1)
    try:
        hal.write_actuators(12_345_678, [0.5, 0.25, 0.75, 1.0], True)
        hal.write_actuators(12_349_678, [0.0, 0.0, 0.0, 0.0], False)
        msgs = []
        while len(msgs) < 2 and select.select([sim.sock], [], [], 2.0)[0]:
            msgs += sim.receive()
        armed, disarmed = msgs
        assert armed.get_type() == "HIL_ACTUATOR_CONTROLS"
        assert (armed.get_srcSystem(), armed.get_srcComponent()) == (1, 1)
        assert armed.time_usec == 12_345_678
        assert list(armed.controls) == [0.5, 0.25, 0.75, 1.0] + [0.0] * 12
        assert armed.mode == 1 + 128 and armed.flags == 1      # custom mode + armed; lockstep
        assert disarmed.time_usec == 12_349_678 and disarmed.mode == 1 and disarmed.flags == 1
        # the same bytes pymavlink makes
        ref = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        ref.seq = 0
        frame = mavlink2.MAVLink_hil_actuator_controls_message(
            12_345_678, [0.5, 0.25, 0.75, 1.0] + [0.0] * 12, 129, 1).pack(ref)
        hal2 = MavlinkHil.open(f"udpout:127.0.0.1:{port}", 1, 1)
        got = []
        hal2.link.tap = lambda direction, data: got.append(data)
        hal2.write_actuators(12_345_678, (0.5, 0.25, 0.75, 1.0), True)
        hal2.close()
        assert got == [frame]
    finally:
        hal.close()
        sim.close()


def test_without_lockstep_the_flag_is_clear():
    port = _free_port()
    sim = MavlinkUdp("udpin", "127.0.0.1", port, SIM_SYSID, SIM_COMPID)
    hal = MavlinkHil(MavlinkUdp("udpout", "127.0.0.1", port, 1, 1), lockstep=False)
    try:
        hal.write_actuators(1, [0.1] * 4, True)
        select.select([sim.sock], [], [], 2.0)
        [msg] = sim.receive()
        assert msg.flags == 0
    finally:
        hal.close()
        sim.close()
