"""The vehicle's state as telemetry sees it (``telemetry.Snapshot``), built from the flight
stack: the MAVLink fields' units and flags are made here, once per snapshot or per new fix."""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.mavlink import telemetry
from quadsitl.rotation import euler_from_quat

NAN3 = (float("nan"),) * 3
NAN4 = (float("nan"),) * 4


class SnapshotBuilder:
    def __init__(self):
        self._gps_raw_of, self._gps_raw_t = None, None   # the latest fix's GPS_RAW_INT form
        self._ekf_of, self._ekf_fields = None, {}        # ESTIMATOR_STATUS contents

    def build(self, s, rx_report) -> telemetry.Snapshot:
        """What every stream and reply is made of, from the flight stack ``s`` and the
        links' receive report."""
        st = s.state
        roll, pitch, yaw = euler_from_quat(st.q_wxyz)
        if s.ltp is not None:
            lat, lon, alt = s.ltp.geodetic_from_ned(*st.pos_ned_m)
        else:
            lat = lon = alt = 0.0
        present = (telemetry.SENSOR_GYRO | telemetry.SENSOR_ACCEL | telemetry.SENSOR_MAG
                   | telemetry.SENSOR_BARO | telemetry.SENSOR_GPS)
        h = s.commander.health
        healthy = ((telemetry.SENSOR_GYRO if h.gyro_ok else 0)
                   | (telemetry.SENSOR_ACCEL if h.accel_ok else 0)
                   | (telemetry.SENSOR_MAG if h.mag_ok else 0)
                   | (telemetry.SENSOR_BARO if h.baro_ok else 0)
                   | (telemetry.SENSOR_GPS if h.gps_ok else 0)
                   | (telemetry.SENSOR_AHRS if h.estimator_ok else 0))
        prearm_ok = h.prearm_failure() == ""
        status = (mavlink2.MAV_STATE_ACTIVE if s.commander.armed else mavlink2.MAV_STATE_STANDBY)
        if s.terminated:
            status = mavlink2.MAV_STATE_FLIGHT_TERMINATION
        elif s.commander.armed and s.failsafe.emergency:
            status = mavlink2.MAV_STATE_EMERGENCY
        elif s.commander.armed and (s.failsafe.any_active or (
                s.stream_failsafe_mode is not None
                and s.stream_failsafe_mode == s.commander.mode)):
            status = mavlink2.MAV_STATE_CRITICAL   # PX4: a failsafe holds (until a new mode)
        v, a, pct = s.battery
        imu = s.last_imu
        imu_t = None
        if imu is not None:
            mag, baro = s.last_mag, s.last_baro
            imu_t = (imu.accel_frd_mps2, s.gyro_frd_radps,
                     tuple(mag.field_frd_gauss.tolist()) if mag is not None else (0.0,) * 3,
                     baro.pressure_pa * 0.01 if baro is not None else 0.0,
                     baro.pressure_alt_m if baro is not None else 0.0,
                     baro.temperature_c if baro is not None else 0.0)
        sp = s.setpoint
        cs = s.cascade_status
        extra = {}
        report = s.controllers.report
        if cs is not None and report is not None:
            # The cascade's stages where the flying controller has them (NMPC has neither).
            pos, att = getattr(cs, "position", None), getattr(cs, "attitude", None)
            extra = dict(q_sp_wxyz=pos.q_sp_wxyz if pos is not None else NAN4,
                         rates_sp_frd_radps=att.rates_sp_frd_radps if att is not None else NAN3,
                         thrust_sp_frac=report.thrust_sp_n / s.cascade.position.max_thrust_n)
        return telemetry.Snapshot(
            s.time_us, s.commander.armed, s.commander.mode, s.land_detector.landed,
            st.pos_ned_m, st.vel_ned_mps, roll, pitch, yaw, st.rates_frd_radps, st.q_wxyz,
            lat, lon, alt, s.home, present, healthy, prearm_ok, v, a, pct, status,
            gps=self._gps_raw(s.last_gnss), pos_sp_ned_m=sp.pos_ned_m,
            vel_sp_ned_mps=sp.vel_ned_mps,
            acc_sp_ned_mps2=sp.acc_ned_mps2, yaw_sp_rad=sp.yaw_rad, motor_cmd=s.motor_cmd,
            imu=imu_t, errors_comm=rx_report.errors_comm,
            drop_rate_comm=rx_report.drop_rate_comm, **self._estimator_fields(s.ekf_health),
            **extra)

    def _gps_raw(self, g) -> tuple | None:
        """The latest fix in GPS_RAW_INT's units (once per fix, not per snapshot)."""
        if g is None:
            return None
        if self._gps_raw_of is not g:
            self._gps_raw_of = g
            self._gps_raw_t = (
                g.fix_type, int(round(g.lat_deg * 1e7)), int(round(g.lon_deg * 1e7)),
                int(round(g.alt_amsl_m * 1e3)), _u16_or_unknown(g.h_acc_m * 100.0),
                _u16_or_unknown(g.v_acc_m * 100.0), _u16_or_unknown(g.ground_speed_mps * 100.0),
                _u16_or_unknown(g.course_deg * 100.0), g.satellites)
        return self._gps_raw_t

    def _estimator_fields(self, health) -> dict:
        """ESTIMATOR_STATUS contents, made again only when the stack's health is new."""
        if health is not None and health is not self._ekf_of:
            self._ekf_of, self._ekf_fields = health, _estimator_report(*health)
        return self._ekf_fields


def _u16_or_unknown(v: float) -> int:
    """A MAVLink uint16 field, 65535 (UINT16_MAX: unknown) for non-finite values."""
    return min(65535, max(0, int(round(v)))) if math.isfinite(v) else 65535


def _estimator_report(status, out) -> dict:
    """ESTIMATOR_STATUS contents (flags, test ratios, accuracies) from the EKF's status."""
    flags = 0
    if status.attitude_converged:
        flags |= mavlink2.ESTIMATOR_ATTITUDE
    if status.velocity_converged:
        flags |= mavlink2.ESTIMATOR_VELOCITY_HORIZ | mavlink2.ESTIMATOR_VELOCITY_VERT
    if status.position_converged:
        flags |= (mavlink2.ESTIMATOR_POS_HORIZ_REL | mavlink2.ESTIMATOR_POS_HORIZ_ABS
                  | mavlink2.ESTIMATOR_POS_VERT_ABS | mavlink2.ESTIMATOR_PRED_POS_HORIZ_REL
                  | mavlink2.ESTIMATOR_PRED_POS_HORIZ_ABS)
    if not status.gps_aided:
        flags |= mavlink2.ESTIMATOR_CONST_POS_MODE  # holding a fake position, as PX4 says
    r = status.test_ratios

    def ratio(v: float) -> float:
        return 0.0 if math.isnan(v) else float(v)

    std = out.pos_std_ned_m
    return {"ekf_flags": flags,
            "ekf_ratios": (ratio(max(r.gps_vel_h, r.gps_vel_v)), ratio(r.gps_pos_h),
                           ratio(r.gps_pos_v), ratio(r.heading), 0.0),
            "pos_std_h_m": float(max(std[0], std[1])), "pos_std_v_m": float(std[2])}
