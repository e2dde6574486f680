"""Command, stream and parameter protocols over real UDP (pymavlink as the ground station)."""
from __future__ import annotations

import socket
import time

import pytest
from pymavlink import mavutil

from autopilot.mavlink import ftp_server
from quadsitl.modes import FlightMode
from quadsitl import mavlink_fast
from quadsitl.ports import instance_ports
from tests.stack import MAV, Vehicle, autopilot_args, simulator_args

pytestmark = pytest.mark.integration
NAN = float("nan")


def count_in_sim_time(v: Vehicle, type_: str, seconds: float) -> int:
    """How many ``type_`` messages arrive over ``seconds`` of simulated time."""
    seen = []
    v.fly_for(0.5)
    start = v.sim_time_s()
    deadline = time.monotonic() + 60 + 10 * seconds   # wall time: any host's speed factor
    while v.sim_time_s() < start + seconds and time.monotonic() < deadline:
        for m in iter(lambda: v.gcs.recv_match(type=type_, blocking=False), None):
            seen.append(m)
        v.pump()
    return len(seen)


def test_set_message_interval_changes_and_stops_a_stream(vehicle_factory):
    v = vehicle_factory()
    assert v.command(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_ALTITUDE, 100_000) \
        == MAV.MAV_RESULT_ACCEPTED
    assert count_in_sim_time(v, "ALTITUDE", 4.0) == pytest.approx(40, rel=0.2)
    assert v.command(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_ALTITUDE, -1) \
        == MAV.MAV_RESULT_ACCEPTED
    v.fly_for(0.5)
    assert count_in_sim_time(v, "ALTITUDE", 3.0) == 0
    assert v.command(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, 65000, 1000) == MAV.MAV_RESULT_UNSUPPORTED


def test_request_message_returns_autopilot_version_with_only_what_is_implemented(
        vehicle_factory):
    v = vehicle_factory()
    assert v.command(MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION) \
        == MAV.MAV_RESULT_ACCEPTED
    ver = v.wait_message("AUTOPILOT_VERSION", since=v.command_mark)
    caps = ver.capabilities
    for needed in (MAV.MAV_PROTOCOL_CAPABILITY_MAVLINK2, MAV.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT,
                   MAV.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                   MAV.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE):
        assert caps & needed
    for absent in (MAV.MAV_PROTOCOL_CAPABILITY_FTP, MAV.MAV_PROTOCOL_CAPABILITY_TERRAIN,
                   MAV.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET,
                   MAV.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION):
        assert not caps & absent
    assert ver.flight_sw_version >> 24 == 1 and ver.uid != 0
    # Home is set once the position is good (as PX4): then it can be requested.
    v.wait_prearm_ok()
    assert v.command(MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_HOME_POSITION) \
        == MAV.MAV_RESULT_ACCEPTED
    assert v.wait_message("HOME_POSITION", since=v.command_mark) is not None
    assert v.command(MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_ATTITUDE) \
        == MAV.MAV_RESULT_ACCEPTED
    assert v.wait_message("ATTITUDE", since=v.command_mark) is not None


def protocol_versions_heard(sock: socket.socket, seconds: float) -> list:
    """PROTOCOL_VERSION frames (CRC checked) among the datagrams arriving on ``sock``."""
    found = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and not found:
        try:
            data = sock.recv(65535)
        except socket.timeout:
            continue
        for start, end, mid in mavlink_fast.split_frames(data) or []:
            if mid == 300:
                found.append(mavlink_fast.PROTOCOL_VERSION.decode(
                    data[start + mavlink_fast.HEADER_LEN:end - 2], 0, 0, 0))
    return found


@pytest.mark.parametrize("how", ["request_message", "request_protocol_version"])
def test_protocol_version_is_sent_on_request_as_px4_does(vehicle_factory, how):
    # PROTOCOL_VERSION left pymavlink's common dialect; QGroundControl still asks for it.
    v = vehicle_factory()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    mav = MAV.MAVLink(None, srcSystem=250, srcComponent=190)
    cmd = (MAV.MAV_CMD_REQUEST_MESSAGE, 300) if how == "request_message" else (519, 1)
    msg = MAV.MAVLink_command_long_message(v.sysid, 1, cmd[0], 0, cmd[1], 0, 0, 0, 0, 0, 0)
    try:
        sock.sendto(msg.pack(mav), ("127.0.0.1", instance_ports(v.instance).gcs))
        found = protocol_versions_heard(sock, 5.0)
    finally:
        sock.close()
    assert found, "no PROTOCOL_VERSION frame with a valid CRC came back"
    pv = found[0]
    assert (pv.version, pv.min_version, pv.max_version) == (200, 100, 200)


def test_retransmitted_command_is_acknowledged_but_not_executed_twice(vehicle_factory):
    v = vehicle_factory()
    v.wait_prearm_ok()
    assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: v.armed, 10, "armed")
    texts_before = sum("Armed by" in t for t in v.texts)
    v.gcs.mav.command_long_send(v.sysid, 1, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1, 1, 0, 0, 0, 0,
                                0, 0)  # confirmation 1: a retry of the same command
    ack = v.wait_message("COMMAND_ACK")
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    v.fly_for(1.0)
    assert sum("Armed by" in t for t in v.texts) == texts_before


def test_command_int_takeoff_and_reposition_then_rtl_lands_at_home(vehicle_factory):
    v = vehicle_factory(ap_args=("--param", "RTL_RETURN_ALT=8", "--param", "RTL_DESCEND_ALT=4",
                                 "--param", "MIS_TAKEOFF_ALT=4"))
    v.wait_prearm_ok()
    assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_ACCEPTED
    home = v.wait_message("HOME_POSITION", since=v.command_mark)
    v.gcs.mav.command_int_send(v.sysid, 1, MAV.MAV_FRAME_GLOBAL, MAV.MAV_CMD_NAV_TAKEOFF, 0, 0,
                               NAN, 0, 0, NAN, 0, 0, NAN)
    assert v.wait_message("COMMAND_ACK").result == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: v.custom_mode == FlightMode.LOITER.custom_mode and v.truth_alt_m() > 3.5,
           90, "takeoff")
    # 20 m north of home at 6 m above it.
    lat = home.latitude + int(20 / 111_200 * 1e7)
    v.gcs.mav.command_int_send(v.sysid, 1, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                               MAV.MAV_CMD_DO_REPOSITION, 0, 0, -1, 0, 0, NAN, lat,
                               home.longitude, 6.0)
    assert v.wait_message("COMMAND_ACK").result == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: v.truth and abs(v.truth[-1][1] - 20) < 1.0 and abs(v.truth_alt_m() - 6) < 0.5,
           90, "reposition 20 m north")
    assert v.command(MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH) == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: v.custom_mode == FlightMode.RTL.custom_mode, 10, "RTL mode")
    peak = [0.0]

    def back_home_and_disarmed():
        peak[0] = max(peak[0], v.truth_alt_m())
        return not v.armed

    v.wait(back_home_and_disarmed, 180, "RTL landing and disarm")
    assert peak[0] >= 7.5  # climbed to RTL_RETURN_ALT first
    n, e = v.truth[-1][1], v.truth[-1][2]
    assert abs(n) < 1.5 and abs(e) < 1.5 and abs(v.truth_alt_m()) < 0.05


def test_parameters_persist_across_an_autopilot_restart(spawn, tmp_path):
    from tests.conftest import free_instance
    i = free_instance()
    storage = str(tmp_path / "state")
    ap = spawn(*autopilot_args(i, "--storage-dir", storage))
    spawn(*simulator_args(i, speed="2"))
    v = Vehicle(i)
    try:
        assert v.set_param("MIS_TAKEOFF_ALT", 12.5) == 12.5
        assert v.set_param("MPC_XY_CRUISE", 99.0) != 99.0  # out of range: not stored either
    finally:
        v.close()
    assert ap.stop()[0] == 0
    spawn(*autopilot_args(i, "--storage-dir", storage))
    v = Vehicle(i)
    try:
        v.gcs.mav.param_request_read_send(v.sysid, 1, b"MIS_TAKEOFF_ALT", -1)
        assert v.wait_message("PARAM_VALUE", lambda m: m.param_id == "MIS_TAKEOFF_ALT") \
            .param_value == 12.5
        v.gcs.mav.param_request_read_send(v.sysid, 1, b"MPC_XY_CRUISE", -1)
        assert v.wait_message("PARAM_VALUE", lambda m: m.param_id == "MPC_XY_CRUISE") \
            .param_value == 5.0
    finally:
        v.close()


def test_two_ground_stations_on_one_port_both_get_telemetry_and_their_own_acks(
        vehicle_factory):
    v = vehicle_factory()
    other = mavutil.mavlink_connection(f"udpout:127.0.0.1:{instance_ports(v.instance).gcs}",
                                       source_system=250, source_component=191,
                                       dialect="common")
    try:
        other.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = other.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
        assert hb is not None and hb.get_srcSystem() == v.sysid
        v.wait_message("HEARTBEAT")  # the first station still hears the vehicle
        other.mav.command_long_send(v.sysid, 1, 31337, 0, 0, 0, 0, 0, 0, 0, 0)
        ack = other.recv_match(type="COMMAND_ACK", blocking=True, timeout=10)
        assert ack is not None and (ack.target_system, ack.target_component) == (250, 191)
    finally:
        other.close()


def test_timesync_and_ping_are_answered(vehicle_factory):
    v = vehicle_factory()
    v.wait_message("ATTITUDE")   # the simulator's clock runs (before it, the vehicle's is 0)
    v.gcs.mav.timesync_send(0, 123456789)
    ts = v.wait_message("TIMESYNC")
    assert ts.ts1 == 123456789 and ts.tc1 > 0
    v.gcs.mav.ping_send(42, 7, 0, 0)
    ping = v.wait_message("PING")
    assert (ping.time_usec, ping.seq, ping.target_system) == (42, 7, 255)


def test_ftp_requests_get_a_nak_at_once_so_stations_fall_back(vehicle_factory):
    """MAVLink FTP against a vehicle with no files: MAVProxy's first request (its parameter
    file) is answered "file not found", addressed to the asker, sequence number + 1."""
    v = vehicle_factory()
    v.wait_message("HEARTBEAT")
    path = b"@PARAM/param.pck"
    v.gcs.mav.file_transfer_protocol_send(
        0, v.sysid, 1, list(ftp_server.request(41, ftp_server.OP_OPEN_FILE_RO, data=path)))
    m = v.wait_message("FILE_TRANSFER_PROTOCOL")
    assert (m.target_system, m.target_component) == (255, 190)
    seq, _, opcode, size, req, data = ftp_server.decode(m.payload)
    assert (seq, opcode, req, size, data) == (42, ftp_server.OP_NAK, ftp_server.OP_OPEN_FILE_RO,
                                              1, bytes((ftp_server.ERR_FILE_NOT_FOUND,)))
    # Addressed to another component (a camera, say): not ours to answer.
    mark = len(v.log)
    v.gcs.mav.file_transfer_protocol_send(
        0, v.sysid, 100, list(ftp_server.request(43, ftp_server.OP_OPEN_FILE_RO, data=path)))
    v.fly_for(0.5)
    assert not any(m.get_type() == "FILE_TRANSFER_PROTOCOL" for m in v.log[mark:])


def test_standard_modes_are_listed_by_name_and_selectable(vehicle_factory):
    from pymavlink.dialects.v20 import development as dev
    v = vehicle_factory()
    assert v.command(MAV.MAV_CMD_REQUEST_MESSAGE, 435, 0) == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: sum(m.get_type() == "AVAILABLE_MODES" for m in v.log[v.command_mark:]) >= 8,
           10, "eight AVAILABLE_MODES")
    modes = [m for m in v.log[v.command_mark:] if m.get_type() == "AVAILABLE_MODES"]
    names = {m.mode_name for m in modes}
    assert names == {"Hold", "Takeoff", "Land", "Return", "Mission", "Position", "Altitude",
                     "Offboard"}
    assert all(m.number_modes == 8 for m in modes)
    hold = next(m for m in modes if m.mode_name == "Hold")
    assert hold.custom_mode == FlightMode.LOITER.custom_mode
    offboard = next(m for m in modes if m.mode_name == "Offboard")
    assert offboard.custom_mode == FlightMode.OFFBOARD.custom_mode
    assert offboard.standard_mode == dev.MAV_STANDARD_MODE_NON_STANDARD
    # Altitude by its standard number: refused with PX4's reason, no sticks are connected.
    assert v.command(262, dev.MAV_STANDARD_MODE_ALTITUDE_HOLD) \
        == MAV.MAV_RESULT_TEMPORARILY_REJECTED
    v.wait(lambda: "Switching to Altitude is currently not available" in v.texts, 5,
           "the refusal")
    # Selecting Land by its standard number while disarmed on the ground is refused.
    assert v.command(262, dev.MAV_STANDARD_MODE_LAND) == MAV.MAV_RESULT_TEMPORARILY_REJECTED
    assert v.command(262, dev.MAV_STANDARD_MODE_ORBIT) == MAV.MAV_RESULT_UNSUPPORTED


def test_reboot_command_restarts_the_flight_stack_when_disarmed(vehicle_factory):
    v = vehicle_factory()
    v.wait_prearm_ok()
    assert v.command(MAV.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1) == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: any("Rebooted" in t for t in v.texts), 20, "the reboot notice")
    bit = MAV.MAV_SYS_STATUS_PREARM_CHECK
    down = v.wait_message("SYS_STATUS", lambda m: not m.onboard_control_sensors_health & bit,
                          since=v.command_mark)  # restarted: not ready until realigned
    v.wait_message("SYS_STATUS", lambda m: m.onboard_control_sensors_health & bit,
                   since=v.log.index(down), timeout_s=60)
    # The realigned filter can lose convergence once more while GPS fusion settles (a known
    # follow-up): ask until it arms.
    v.wait(lambda: v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_ACCEPTED,
           60, "arming after the reboot")
    v.wait(lambda: v.armed, 10, "armed")
    assert v.command(MAV.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1) \
        == MAV.MAV_RESULT_TEMPORARILY_REJECTED  # never while armed
    assert v.command(MAV.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 2) \
        == MAV.MAV_RESULT_TEMPORARILY_REJECTED


def mean_gyro(v: Vehicle, seconds: float) -> tuple[float, float, float]:
    mark = len(v.log)
    v.fly_for(seconds)
    g = [(m.xgyro, m.ygyro, m.zgyro) for m in v.log[mark:] if m.get_type() == "HIGHRES_IMU"]
    assert len(g) > 20
    return tuple(sum(axis) / len(g) for axis in zip(*g))


def test_gyro_calibration_reports_progress_then_removes_the_bias(vehicle_factory):
    v = vehicle_factory(sim_args=("--param", "SIM_GYR_BIAS=0.05"))
    assert v.command(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_HIGHRES_IMU,
                     20_000) == MAV.MAV_RESULT_ACCEPTED
    before = mean_gyro(v, 1.0)
    assert max(map(abs, before)) > 0.01          # a bias worth removing
    assert v.command(MAV.MAV_CMD_PREFLIGHT_CALIBRATION, 1) == MAV.MAV_RESULT_IN_PROGRESS
    mark = v.command_mark
    # Arming is refused while it runs; a retransmission answers IN_PROGRESS, not a restart.
    assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_TEMPORARILY_REJECTED
    again = len(v.log)
    v.gcs.mav.command_long_send(v.sysid, 1, MAV.MAV_CMD_PREFLIGHT_CALIBRATION, 1, 1, 0, 0, 0,
                                0, 0, 0)
    assert v.wait_message("COMMAND_ACK", lambda m: m.command == MAV.MAV_CMD_PREFLIGHT_CALIBRATION,
                          since=again).result == MAV.MAV_RESULT_IN_PROGRESS
    final = v.wait_message("COMMAND_ACK", lambda m: m.command == MAV.MAV_CMD_PREFLIGHT_CALIBRATION
                           and m.result != MAV.MAV_RESULT_IN_PROGRESS, since=mark, timeout_s=30)
    assert final.result == MAV.MAV_RESULT_ACCEPTED and final.progress == 100
    acks = [m for m in v.log[mark:] if m.get_type() == "COMMAND_ACK"
            and m.command == MAV.MAV_CMD_PREFLIGHT_CALIBRATION]
    progress = [m.progress for m in acks if m.result == MAV.MAV_RESULT_IN_PROGRESS]
    assert len(progress) >= 5 and progress == sorted(progress) and progress[-1] >= 80
    assert "[cal] calibration done: gyro" in v.texts
    # The vehicle broadcasts the parameters it set itself.
    offsets = [v.wait_message("PARAM_VALUE", lambda m, n=n: m.param_id == n,
                              since=mark).param_value
               for n in ("CAL_GYRO0_XOFF", "CAL_GYRO0_YOFF", "CAL_GYRO0_ZOFF")]
    for off, b in zip(offsets, before):
        assert off == pytest.approx(b, abs=0.004)
    after = mean_gyro(v, 1.0)
    assert max(map(abs, after)) < 0.003


def test_gyro_calibration_refuses_other_sensors_and_cancels(vehicle_factory):
    v = vehicle_factory()
    assert v.command(MAV.MAV_CMD_PREFLIGHT_CALIBRATION, 0, 1) == MAV.MAV_RESULT_DENIED
    assert v.command(MAV.MAV_CMD_PREFLIGHT_CALIBRATION, 1) == MAV.MAV_RESULT_IN_PROGRESS
    mark = v.command_mark
    assert v.command(MAV.MAV_CMD_PREFLIGHT_CALIBRATION, 0) == MAV.MAV_RESULT_ACCEPTED
    final = v.wait_message("COMMAND_ACK", lambda m: m.command == MAV.MAV_CMD_PREFLIGHT_CALIBRATION
                           and m.result == 6, since=mark, timeout_s=10)   # MAV_RESULT_CANCELLED
    assert final is not None and "[cal] calibration cancelled" in v.texts
