"""MAVLink messages of the vehicle's state: the only place that knows MAVLink's scalings.

Builders take the node's snapshot (SI units, NED/FRD) and return pymavlink message objects.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from quadsitl.modes import FlightMode

SENSOR_GYRO = mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO
SENSOR_ACCEL = mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
SENSOR_MAG = mavlink2.MAV_SYS_STATUS_SENSOR_3D_MAG
SENSOR_BARO = mavlink2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
SENSOR_GPS = mavlink2.MAV_SYS_STATUS_SENSOR_GPS
CONTROL_BITS = (mavlink2.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                | mavlink2.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                | mavlink2.MAV_SYS_STATUS_SENSOR_YAW_POSITION
                | mavlink2.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                | mavlink2.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
                | mavlink2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
SENSOR_AHRS = mavlink2.MAV_SYS_STATUS_AHRS
SENSOR_BATTERY = mavlink2.MAV_SYS_STATUS_SENSOR_BATTERY
PREARM_CHECK = mavlink2.MAV_SYS_STATUS_PREARM_CHECK


@dataclass
class Snapshot:
    """What telemetry reports, refreshed by the node each tick."""
    time_us: int
    armed: bool
    mode: FlightMode
    landed: bool
    pos_ned_m: tuple
    vel_ned_mps: tuple
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    rates_frd_radps: tuple
    q_wxyz: tuple
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    home: tuple | None            # (lat_deg, lon_deg, alt_amsl_m, n, e, d)
    sensors_present: int
    sensors_healthy: int
    prearm_ok: bool
    battery_v: float
    battery_a: float
    battery_pct: int
    system_status: int
    # (fix_type, lat_e7, lon_e7, alt_mm, eph, epv, vel_cms, cog_cdeg, sats)
    gps: tuple | None = None
    pos_sp_ned_m: tuple = (float("nan"),) * 3
    vel_sp_ned_mps: tuple = (float("nan"),) * 3
    acc_sp_ned_mps2: tuple = (float("nan"),) * 3
    yaw_sp_rad: float = float("nan")
    q_sp_wxyz: tuple = (1.0, 0.0, 0.0, 0.0)
    rates_sp_frd_radps: tuple = (0.0, 0.0, 0.0)
    thrust_sp_frac: float = 0.0
    motor_cmd: tuple = (0.0, 0.0, 0.0, 0.0)
    # (accel_frd, gyro_frd, mag_frd, abs_pressure_hpa, pressure_alt_m, temp_c)
    imu: tuple | None = None
    ekf_flags: int = 0
    ekf_ratios: tuple = (0.0, 0.0, 0.0, 0.0, 0.0)  # vel, pos_h, pos_v, mag, hagl
    pos_std_h_m: float = 0.0
    pos_std_v_m: float = 0.0
    errors_comm: int = 0              # refused incoming frames, all links (autopilot.link_health)
    drop_rate_comm: int = 0           # c%: their share over the last report interval

    @property
    def time_boot_ms(self) -> int:
        return self.time_us // 1000


class Unbuilt:
    """A message its builder could not make from the snapshot (a NaN or infinite state where
    MAVLink wants an integer): packing it raises what building it raised, so the links' one
    guard (quadsitl.mavlink_udp's ``queue``) skips, counts and reports it like any value that
    does not fit its field, and no caller has to check."""
    __slots__ = ("name", "error")

    def __init__(self, name: str, error: Exception):
        self.name, self.error = name, error

    def get_type(self) -> str:
        return self.name

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        raise self.error


def _guarded(build):
    """A snapshot builder that returns an Unbuilt message instead of raising."""
    name = build.__name__.upper()   # the builders are named after their messages

    @functools.wraps(build)
    def guarded(s: Snapshot):
        try:
            return build(s)
        except (ValueError, OverflowError, TypeError) as exc:
            return Unbuilt(name, exc)
    return guarded


@_guarded
def heartbeat(s: Snapshot) -> mavlink2.MAVLink_heartbeat_message:
    base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if s.armed:
        base |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    if s.mode.value[0] == 4:  # PX4 reports its auto modes as stabilised, guided and auto
        base |= (mavlink2.MAV_MODE_FLAG_AUTO_ENABLED | mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED
                 | mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED)
    return mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, base, s.mode.custom_mode,
        s.system_status, 3)


@_guarded
def attitude(s: Snapshot) -> mavlink2.MAVLink_attitude_message:
    r = s.rates_frd_radps
    return mavlink2.MAVLink_attitude_message(s.time_boot_ms, s.roll_rad, s.pitch_rad, s.yaw_rad,
                                             r[0], r[1], r[2])


@_guarded
def local_position_ned(s: Snapshot) -> mavlink2.MAVLink_local_position_ned_message:
    p, v = s.pos_ned_m, s.vel_ned_mps
    return mavlink2.MAVLink_local_position_ned_message(s.time_boot_ms, p[0], p[1], p[2],
                                                       v[0], v[1], v[2])


@_guarded
def global_position_int(s: Snapshot) -> mavlink2.MAVLink_global_position_int_message:
    v = s.vel_ned_mps
    rel_alt = s.alt_amsl_m - (s.home[2] if s.home else s.alt_amsl_m)
    hdg = int(round(math.degrees(s.yaw_rad) % 360.0 * 100)) % 36000
    return mavlink2.MAVLink_global_position_int_message(
        s.time_boot_ms, int(round(s.lat_deg * 1e7)), int(round(s.lon_deg * 1e7)),
        int(round(s.alt_amsl_m * 1000)), int(round(rel_alt * 1000)),
        _i16(v[0] * 100), _i16(v[1] * 100), _i16(v[2] * 100), hdg)


@_guarded
def sys_status(s: Snapshot) -> mavlink2.MAVLink_sys_status_message:
    present = s.sensors_present | CONTROL_BITS | SENSOR_AHRS | SENSOR_BATTERY | PREARM_CHECK
    enabled = present
    health = s.sensors_healthy | CONTROL_BITS | SENSOR_BATTERY
    if s.prearm_ok:
        health |= PREARM_CHECK
    return mavlink2.MAVLink_sys_status_message(
        present, enabled, health, 0, _u16(s.battery_v * 1000), _i16(s.battery_a * 100),
        s.battery_pct, s.drop_rate_comm, s.errors_comm, 0, 0, 0, 0)


@_guarded
def extended_sys_state(s: Snapshot) -> mavlink2.MAVLink_extended_sys_state_message:
    if not s.armed or s.landed:
        landed_state = mavlink2.MAV_LANDED_STATE_ON_GROUND
    elif s.mode == FlightMode.TAKEOFF:
        landed_state = mavlink2.MAV_LANDED_STATE_TAKEOFF
    elif s.mode == FlightMode.LAND:
        landed_state = mavlink2.MAV_LANDED_STATE_LANDING
    else:
        landed_state = mavlink2.MAV_LANDED_STATE_IN_AIR
    return mavlink2.MAVLink_extended_sys_state_message(mavlink2.MAV_VTOL_STATE_UNDEFINED,
                                                       landed_state)


@_guarded
def home_position(s: Snapshot) -> mavlink2.MAVLink_home_position_message | None:
    if s.home is None:
        return None
    lat, lon, alt, n, e, d = s.home
    return mavlink2.MAVLink_home_position_message(
        int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)), n, e, d,
        [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, s.time_us)


@_guarded
def attitude_quaternion(s: Snapshot) -> mavlink2.MAVLink_attitude_quaternion_message:
    r = s.rates_frd_radps
    q = [float(v) for v in s.q_wxyz]
    return mavlink2.MAVLink_attitude_quaternion_message(s.time_boot_ms, q[0], q[1], q[2], q[3],
                                                        r[0], r[1], r[2], [0.0, 0.0, 0.0, 0.0])


@_guarded
def gps_raw_int(s: Snapshot) -> mavlink2.MAVLink_gps_raw_int_message | None:
    if s.gps is None:
        return mavlink2.MAVLink_gps_raw_int_message(s.time_us, 0, 0, 0, 0, 65535, 65535, 65535,
                                                    65535, 0)
    fix, lat, lon, alt, eph, epv, vel, cog, sats = s.gps
    return mavlink2.MAVLink_gps_raw_int_message(s.time_us, fix, lat, lon, alt, eph, epv, vel,
                                                cog, sats)


@_guarded
def vfr_hud(s: Snapshot) -> mavlink2.MAVLink_vfr_hud_message:
    v = s.vel_ned_mps
    ground = math.hypot(v[0], v[1])
    heading = int(round(math.degrees(s.yaw_rad))) % 360
    return mavlink2.MAVLink_vfr_hud_message(ground, ground, heading,
                                            int(round(100 * s.thrust_sp_frac)), s.alt_amsl_m, -v[2])


@_guarded
def altitude(s: Snapshot) -> mavlink2.MAVLink_altitude_message:
    home_alt = s.home[2] if s.home else s.alt_amsl_m
    local = -s.pos_ned_m[2]
    return mavlink2.MAVLink_altitude_message(s.time_us, s.alt_amsl_m, s.alt_amsl_m, local,
                                             s.alt_amsl_m - home_alt, float("nan"), float("nan"))


@_guarded
def battery_status(s: Snapshot) -> mavlink2.MAVLink_battery_status_message:
    cells = 4
    cell_mv = _u16(s.battery_v / cells * 1000) if s.battery_v > 0 else 65535
    return mavlink2.MAVLink_battery_status_message(
        0, mavlink2.MAV_BATTERY_FUNCTION_ALL, mavlink2.MAV_BATTERY_TYPE_LIPO, 32767,
        [cell_mv] * cells + [65535] * 6, _i16(s.battery_a * 100), -1, -1, s.battery_pct)


@_guarded
def estimator_status(s: Snapshot) -> mavlink2.MAVLink_estimator_status_message:
    vel, pos_h, pos_v, mag, hagl = s.ekf_ratios
    return mavlink2.MAVLink_estimator_status_message(
        s.time_us, s.ekf_flags, vel, pos_h, pos_v, mag, hagl, 0.0, s.pos_std_h_m, s.pos_std_v_m)


@_guarded
def position_target_local_ned(s: Snapshot) -> mavlink2.MAVLink_position_target_local_ned_message:
    p, v, a = s.pos_sp_ned_m, s.vel_sp_ned_mps, s.acc_sp_ned_mps2
    return mavlink2.MAVLink_position_target_local_ned_message(
        s.time_boot_ms, mavlink2.MAV_FRAME_LOCAL_NED, 0, p[0], p[1], p[2], v[0], v[1], v[2],
        a[0], a[1], a[2], s.yaw_sp_rad, float("nan"))


@_guarded
def attitude_target(s: Snapshot) -> mavlink2.MAVLink_attitude_target_message:
    r = s.rates_sp_frd_radps
    return mavlink2.MAVLink_attitude_target_message(
        s.time_boot_ms, 0, [float(c) for c in s.q_sp_wxyz], r[0], r[1], r[2], s.thrust_sp_frac)


@_guarded
def servo_output_raw(s: Snapshot) -> mavlink2.MAVLink_servo_output_raw_message:
    # PX4 reports PWM microseconds: 1000 µs disarmed/zero … 2000 µs full.
    pwm = [int(round(1000 + 1000 * c)) if s.armed else 1000 for c in s.motor_cmd]
    return mavlink2.MAVLink_servo_output_raw_message(s.time_us & 0xFFFFFFFF, 0, *pwm,
                                                     *([0] * 4))


@_guarded
def highres_imu(s: Snapshot) -> mavlink2.MAVLink_highres_imu_message | None:
    if s.imu is None:
        return None
    acc, gyro, mag, press_hpa, press_alt, temp = s.imu
    return mavlink2.MAVLink_highres_imu_message(
        s.time_us, *acc, *gyro, *mag, press_hpa, 0.0, press_alt, temp, 0x1BFF, 0)


def statustext(text: str, severity: int) -> mavlink2.MAVLink_statustext_message:
    return mavlink2.MAVLink_statustext_message(severity, text[:50].encode())


CONTROLLER_CODES = {"pid": 0, "composite": 1, "nmpc": 2}
CONTROLLER_REPORT_INTERVAL_US = 200_000   # 5 Hz: the composite's branch changes stay visible


def controller_values(report) -> list[tuple[str, float]]:
    """NAMED_VALUE_FLOAT (name ≤ 10 chars, value) pairs for the controller in charge:
    QS_CTRL selected and QS_FLY flying (0 PID, 1 composite, 2 NMPC), the composite's branch
    per channel (0 PID, 1 MPC, 2 blend, 3 position-held), the NMPC's last solve time (ms)."""
    out = [("QS_CTRL", float(CONTROLLER_CODES[report.selected])),
           ("QS_FLY", float(CONTROLLER_CODES[report.flying]))]
    for name, code in zip(("CP_Z", "CP_ROLL", "CP_PITCH", "CP_YAW"), report.branch_codes):
        out.append((name, float(code)))
    if math.isfinite(report.solve_time_s):
        out.append(("NMPC_MS", report.solve_time_s * 1e3))
    return out


def hover_thrust_values(status) -> list[tuple[str, float]]:
    """NAMED_VALUE_FLOAT pairs of the hover thrust estimator (PX4 logs its
    hover_thrust_estimate topic): the estimate (normalised), its standard deviation and
    whether the position loop flies on it (1) or on MPC_THR_HOVER (0)."""
    return [("HTE_HOVER", status.hover_thrust), ("HTE_STD", status.std),
            ("HTE_VALID", 1.0 if status.valid else 0.0)]


def named_value_float(time_boot_ms: int, name: str, value: float
                      ) -> mavlink2.MAVLink_named_value_float_message:
    return mavlink2.MAVLink_named_value_float_message(time_boot_ms, name.encode()[:10], value)


def named_value_int(time_boot_ms: int, name: str, value: int
                    ) -> mavlink2.MAVLink_named_value_int_message:
    return mavlink2.MAVLink_named_value_int_message(time_boot_ms & 0xFFFFFFFF, name.encode()[:10],
                                                    max(-2**31, min(2**31 - 1, int(value))))


def command_ack(command: int, result: int, target_system: int, target_component: int,
                progress: int = 0) -> mavlink2.MAVLink_command_ack_message:
    return mavlink2.MAVLink_command_ack_message(command, result, progress, 0, target_system,
                                                target_component)


def _i16(v: float) -> int:
    return int(max(-32767, min(32767, round(float(v)))))


def _u16(v: float) -> int:
    return int(max(0, min(65534, round(float(v)))))
