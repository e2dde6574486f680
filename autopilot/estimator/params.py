"""Tunables of the navigation EKF, under PX4's EKF2 names where PX4 has the parameter.

PX4-named parameters keep PX4's units (EKF2_GPS_DELAY in ms, EKF2_MAG_DECL in degrees,
EKF2_NOAID_TOUT in µs) so a value copied from a PX4 parameter file means the same thing here;
the field names carry the unit. Defaults are tuned for quadsitl's simulated sensors (see
simulator/params.py): a little above the simulated noise, because the filter also has to absorb
what it does not model (integration error, the GPS error's time correlation).

Noise densities of the bias random walks are per √Hz (continuous time: variance grows by
density²·dt per step) so that they do not depend on the IMU rate — PX4 instead adds
(dt·value)² per step, so PX4 values of EKF2_GYR_B_NOISE/EKF2_ACC_B_NOISE do not carry over
one-to-one. White-noise parameters are 1σ of one raw sample, as the sensor is specified; the
filter divides the variance by the number of samples it averages before a fusion.

Names that PX4 does not have are prefixed QS_EKF_.
"""
from __future__ import annotations

from dataclasses import dataclass

from quadsitl.paramspec import param


@dataclass(frozen=True)
class EkfParams:
    # --- IMU process noise -------------------------------------------------------------------
    gyro_noise_radps: float = param(
        "EKF2_GYR_NOISE", 0.005, 0.0001, 0.1, "rad/s", "rate gyro white noise, 1σ per sample")
    accel_noise_mps2: float = param(
        "EKF2_ACC_NOISE", 0.05, 0.01, 1.0, "m/s²", "accelerometer white noise, 1σ per sample")
    gyro_bias_nsd: float = param(
        "EKF2_GYR_B_NOISE", 1.0e-4, 0.0, 0.01, "rad/s²/√Hz", "gyro bias random walk density")
    accel_bias_nsd: float = param(
        "EKF2_ACC_B_NOISE", 0.01, 0.0, 0.1, "m/s³/√Hz", "accelerometer bias random walk density")
    baro_bias_nsd: float = param(
        "QS_EKF_BB_NSD", 0.002, 0.0, 1.0, "m/s/√Hz",
        "baro height bias random walk density; small, because the baro is the height reference")

    # --- initial uncertainty -------------------------------------------------------------------
    gyro_bias_init_radps: float = param(
        "EKF2_GBIAS_INIT", 0.01, 0.0, 0.2, "rad/s", "1σ gyro switch-on bias")
    accel_bias_init_mps2: float = param(
        "EKF2_ABIAS_INIT", 0.1, 0.0, 0.5, "m/s²", "1σ accelerometer switch-on bias")
    att_init_rad: float = param(
        "EKF2_ANGERR_INIT", 0.02, 0.0, 0.5, "rad", "1σ attitude uncertainty after alignment")
    baro_bias_init_m: float = param(
        "QS_EKF_BB_INIT", 0.0, 0.0, 100.0, "m",
        "1σ baro bias at alignment; 0 because baro height is referenced to the origin at boot")

    # --- measurement noise ---------------------------------------------------------------------
    gps_pos_noise_m: float = param(
        "EKF2_GPS_P_NOISE", 0.5, 0.01, 10.0, "m",
        "GPS horizontal position noise floor (vertical: 1.5×); the reported h_acc/v_acc is used "
        "when larger")
    gps_vel_noise_mps: float = param(
        "EKF2_GPS_V_NOISE", 0.1, 0.01, 5.0, "m/s", "GPS velocity noise, 1σ per axis")
    baro_noise_m: float = param(
        "EKF2_BARO_NOISE", 0.15, 0.01, 15.0, "m", "baro height white noise, 1σ per sample")
    heading_noise_rad: float = param(
        "EKF2_HEAD_NOISE", 0.03, 0.001, 1.0, "rad", "magnetic heading noise, 1σ per sample")
    noaid_noise_m: float = param(
        "EKF2_NOAID_NOISE", 10.0, 0.5, 50.0, "m",
        "noise of the fake position hold fused while no GPS is available")

    # --- innovation gates (in standard deviations) ------------------------------------------------
    gps_pos_gate: float = param("EKF2_GPS_P_GATE", 5.0, 1.0, 100.0, "SD", "GPS position gate")
    gps_vel_gate: float = param("EKF2_GPS_V_GATE", 5.0, 1.0, 100.0, "SD", "GPS velocity gate")
    baro_gate: float = param("EKF2_BARO_GATE", 5.0, 1.0, 100.0, "SD", "baro height gate")
    heading_gate: float = param("EKF2_HDG_GATE", 2.6, 1.0, 100.0, "SD", "magnetic heading gate")

    # --- timing ------------------------------------------------------------------------------
    gps_delay_ms: float = param(
        "EKF2_GPS_DELAY", 110.0, 0.0, 300.0, "ms", "GPS sample age when it is delivered")
    baro_delay_ms: float = param(
        "EKF2_BARO_DELAY", 0.0, 0.0, 300.0, "ms", "baro sample age when it is delivered")
    mag_delay_ms: float = param(
        "EKF2_MAG_DELAY", 0.0, 0.0, 300.0, "ms", "magnetometer sample age when it is delivered")
    baro_window_s: float = param(
        "QS_EKF_BARO_WIN", 0.02, 0.0, 0.5, "s",
        "baro samples are averaged over this window before fusion (0 = fuse every sample)")
    mag_window_s: float = param(
        "QS_EKF_MAG_WIN", 0.02, 0.0, 0.5, "s",
        "magnetometer samples are averaged over this window before fusion (0 = every sample)")
    vel_tau_s: float = param(
        "EKF2_TAU_VEL", 0.25, 0.01, 1.0, "s", "output predictor velocity tracking time constant")
    pos_tau_s: float = param(
        "EKF2_TAU_POS", 0.25, 0.1, 1.0, "s", "output predictor position tracking time constant")
    noaid_timeout_us: int = param(
        "EKF2_NOAID_TOUT", 5_000_000, 500_000, 10_000_000, "us",
        "GPS silence (or rejection) after which the filter stops claiming to be GPS aided and the "
        "next good fix resets position and velocity", is_int=True)

    heading_reset_s: float = param(
        "QS_EKF_HDG_RST_T", 5.0, 0.5, 60.0, "s",
        "yaw is reset to the magnetometer heading after this long with every heading rejected")

    # --- magnetic field --------------------------------------------------------------------------
    mag_decl_deg: float = param(
        "EKF2_MAG_DECL", 0.0, -180.0, 180.0, "deg",
        "magnetic declination (east positive); set_earth_field() overrides it")

    # --- GPS quality -----------------------------------------------------------------------------
    req_eph_m: float = param("EKF2_REQ_EPH", 3.0, 2.0, 100.0, "m", "largest h_acc to use GPS")
    req_epv_m: float = param("EKF2_REQ_EPV", 5.0, 2.0, 100.0, "m", "largest v_acc to use GPS")
    req_nsats: int = param("EKF2_REQ_NSATS", 6, 4, 12, "", "fewest satellites to use GPS",
                           is_int=True)

    # --- limits, alignment and convergence ---------------------------------------------------
    accel_bias_lim_mps2: float = param(
        "EKF2_ABL_LIM", 0.4, 0.0, 0.8, "m/s²", "accelerometer bias estimates are clipped to ±this")
    align_time_s: float = param(
        "QS_EKF_ALIGN_T", 1.0, 0.1, 10.0, "s", "stationary IMU data averaged for ground alignment")
    conv_att_rad: float = param(
        "QS_EKF_CNV_ATT", 0.05, 0.001, 1.0, "rad", "tilt converged when roll and pitch 1σ < this")
    conv_yaw_rad: float = param(
        "QS_EKF_CNV_YAW", 0.15, 0.001, 1.0, "rad", "heading converged when its 1σ < this")
    conv_vel_mps: float = param(
        "QS_EKF_CNV_VEL", 0.3, 0.01, 10.0, "m/s", "velocity converged when every axis 1σ < this")
    conv_pos_m: float = param(
        "QS_EKF_CNV_POS", 1.5, 0.01, 100.0, "m", "position converged when every axis 1σ < this")
    predict_us: int = param(
        "EKF2_PREDICT_US", 10000, 1000, 100000, "us",
        "EKF prediction period: IMU samples are combined into steps of about this long, the "
        "output predictor still integrates every sample", is_int=True)

    @property
    def gps_delay_s(self) -> float:
        return self.gps_delay_ms * 1e-3

    @property
    def baro_delay_s(self) -> float:
        return self.baro_delay_ms * 1e-3

    @property
    def mag_delay_s(self) -> float:
        return self.mag_delay_ms * 1e-3

    @property
    def noaid_timeout_s(self) -> float:
        return self.noaid_timeout_us * 1e-6

    @property
    def fusion_horizon_s(self) -> float:
        """How far the filter runs behind the newest IMU sample: the longest sensor delay."""
        return max(self.gps_delay_s, self.baro_delay_s, self.mag_delay_s)
