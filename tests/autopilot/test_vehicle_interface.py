"""The autopilot's minimum vehicle interface, over real UDP with pymavlink as the ground station."""
from __future__ import annotations

import pytest

from quadsitl.modes import FlightMode
from quadsitl.ports import instance_ports
from tests.conftest import free_instance
from tests.stack import MAV, Vehicle, autopilot_args, simulator_args

pytestmark = pytest.mark.integration


def test_heartbeat_says_px4_quadrotor_in_hold_and_standby(vehicle_factory):
    v = vehicle_factory()
    hb = v.wait_message("HEARTBEAT")
    assert hb.type == MAV.MAV_TYPE_QUADROTOR and hb.autopilot == MAV.MAV_AUTOPILOT_PX4
    assert hb.base_mode & MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == FlightMode.LOITER.custom_mode
    assert hb.system_status == MAV.MAV_STATE_STANDBY
    assert hb.get_srcSystem() == v.sysid and hb.get_srcComponent() == 1


def test_prearm_bit_and_arming_wait_for_the_estimator_and_gps(vehicle_factory):
    v = vehicle_factory(sim_args=("--param", "SIM_GPS_DISABLE=1"))
    # A station can hear the vehicle before its barometer has settled; arm only once every
    # sensor but the GPS reports healthy, so that the GPS is what refuses it.
    others = (MAV.MAV_SYS_STATUS_SENSOR_3D_GYRO | MAV.MAV_SYS_STATUS_SENSOR_3D_ACCEL
              | MAV.MAV_SYS_STATUS_SENSOR_3D_MAG | MAV.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE)
    status = v.wait_message(
        "SYS_STATUS", lambda m: m.onboard_control_sensors_health & others == others)
    bit = MAV.MAV_SYS_STATUS_PREARM_CHECK
    assert status.onboard_control_sensors_present & bit
    assert not status.onboard_control_sensors_health & bit
    assert not status.onboard_control_sensors_health & MAV.MAV_SYS_STATUS_SENSOR_GPS
    assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_DENIED
    v.wait(lambda: any("GPS" in t for t in v.texts), 10, "a STATUSTEXT naming the GPS")
    assert not v.armed


def test_arming_sets_home_and_disarm_on_the_ground_is_accepted(vehicle_factory):
    v = vehicle_factory()
    v.wait_prearm_ok()
    assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: v.armed, 10, "armed")
    home = v.wait_message("HOME_POSITION")
    assert home.latitude == pytest.approx(473977420, abs=100)  # within ~1 m of the start
    assert home.altitude == pytest.approx(488000, abs=3000)
    state = v.wait_message("EXTENDED_SYS_STATE")
    assert state.landed_state == MAV.MAV_LANDED_STATE_ON_GROUND
    assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0) == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: not v.armed, 10, "disarmed")


def test_takeoff_while_disarmed_is_rejected(vehicle_factory):
    v = vehicle_factory()
    v.wait_prearm_ok()
    nan = float("nan")
    assert v.command(MAV.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, nan) \
        == MAV.MAV_RESULT_TEMPORARILY_REJECTED


def test_out_of_range_parameter_is_refused_and_the_value_kept(vehicle_factory):
    v = vehicle_factory()
    assert v.set_param("MIS_TAKEOFF_ALT", 7.5) == 7.5
    assert v.set_param("MIS_TAKEOFF_ALT", 1000.0) == 7.5
    v.wait(lambda: any("MIS_TAKEOFF_ALT" in t for t in v.texts), 10, "a reason")
    assert v.set_param("MIS_TAKEOFF_ALT", float("nan")) == 7.5


def test_unknown_command_is_unsupported_and_the_ack_goes_to_the_sender(vehicle_factory):
    v = vehicle_factory()
    v.gcs.mav.command_long_send(v.sysid, 1, 31337, 0, 0, 0, 0, 0, 0, 0, 0)
    ack = v.wait_message("COMMAND_ACK")
    assert ack.command == 31337 and ack.result == MAV.MAV_RESULT_UNSUPPORTED
    assert ack.target_system == 255 and ack.target_component == 190


def test_garbage_on_the_gcs_link_is_ignored(vehicle_factory):
    v = vehicle_factory()
    for junk in (b"\x00", b"\xfd\x10\x00\x00" + b"\x01" * 40, bytes(range(200))):
        v.gcs.port.sendto(junk, ("127.0.0.1", instance_ports(v.instance).gcs))
    assert v.set_param("MIS_TAKEOFF_ALT", 4.0) == 4.0


def test_autopilot_can_speak_first_to_a_simulator_that_binds(spawn):
    i = free_instance()
    port = instance_ports(i).sim + 300  # somewhere else than the usual port, both sides told
    spawn(*simulator_args(i, "--link", f"udpin:127.0.0.1:{port}"))
    spawn(*autopilot_args(i, "--sim", f"udpout:127.0.0.1:{port}"))
    v = Vehicle(i)
    try:
        v.wait_prearm_ok(60)  # sensors flow both ways: the estimator converged
    finally:
        v.close()
