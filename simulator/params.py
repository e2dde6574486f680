"""Simulator parameters: sensor models, environment, disturbances and fault switches.

Each component has its own dataclass; ``SimParamStore`` holds the live values and applies
PARAM_SET from the control link by MAVLink name (SIM_* names, in the spirit of ArduPilot's SITL).
Defaults are close to a Pixhawk-class IMU (ICM-2060x) and a u-blox M8/M9-class GPS.
"""
from __future__ import annotations

from dataclasses import dataclass

from quadsitl.paramspec import ParamStore, param


@dataclass(frozen=True)
class ImuParams:
    gyro_noise_radps: float = param("SIM_GYR_NOISE", 0.003, 0.0, 1.0, "rad/s",
                                    "gyro white noise, 1σ per sample")
    gyro_bias_radps: float = param("SIM_GYR_BIAS", 0.005, 0.0, 0.5, "rad/s",
                                   "gyro turn-on bias bound per axis (uniform)")
    gyro_bias_rw: float = param("SIM_GYR_RW", 4e-5, 0.0, 0.1, "rad/s²/√Hz",
                                "gyro bias random walk density")
    accel_noise_mps2: float = param("SIM_ACC_NOISE", 0.03, 0.0, 5.0, "m/s²",
                                    "accelerometer white noise, 1σ per sample")
    # Like the compass, a real autopilot's accelerometer is calibrated; the default is the
    # residual a six-face calibration leaves. Raise it to test an uncalibrated sensor.
    accel_bias_mps2: float = param("SIM_ACC_BIAS", 0.02, 0.0, 2.0, "m/s²",
                                   "accelerometer bias left after calibration, bound per axis")
    accel_bias_rw: float = param("SIM_ACC_RW", 3e-4, 0.0, 1.0, "m/s³/√Hz",
                                 "accelerometer bias random walk density (≈0.007 m/s² in 10 min)")


@dataclass(frozen=True)
class MagParams:
    noise_gauss: float = param("SIM_MAG_NOISE", 0.003, 0.0, 1.0, "gauss",
                               "magnetometer white noise, 1σ per axis per sample")
    # A real autopilot's compass calibration removes the hard-iron offset; what is left over
    # (≈0.3° of heading here) is the default. Raise it to test an uncalibrated compass.
    bias_gauss: float = param("SIM_MAG_BIAS", 0.001, 0.0, 1.0, "gauss",
                              "hard-iron offset left after calibration, bound per axis (uniform)")
    fail: int = param("SIM_MAG_FAIL", 0, 0, 2, "", "0 ok, 1 no data, 2 stuck at last value",
                      is_int=True)
    rate_hz: float = param("SIM_MAG_RATE", 100.0, 1.0, 1000.0, "Hz",
                           "magnetometer output rate (PX4's Gazebo models: 100 Hz)")


@dataclass(frozen=True)
class BaroParams:
    noise_m: float = param("SIM_BARO_NOISE", 0.1, 0.0, 10.0, "m",
                           "barometric altitude white noise, 1σ per sample")
    drift_mps: float = param("SIM_BARO_DRIFT", 0.0, -10.0, 10.0, "m/s",
                             "fault: altitude drift rate added from now on")
    bias_rw: float = param("SIM_BARO_RW", 0.005, 0.0, 1.0, "m/√s",
                           "barometric altitude random walk density (weather, temperature)")
    rate_hz: float = param("SIM_BARO_RATE", 50.0, 1.0, 1000.0, "Hz",
                           "barometer output rate (PX4's Gazebo models: 50 Hz)")


@dataclass(frozen=True)
class GpsParams:
    rate_hz: float = param("SIM_GPS_RATE", 10.0, 1.0, 20.0, "Hz", "GPS solution rate")
    delay_s: float = param("SIM_GPS_DELAY", 0.11, 0.0, 0.5, "s",
                           "latency from measurement to delivery")
    gm_sigma_m: float = param("SIM_GPS_GM_SIG", 0.4, 0.0, 50.0, "m",
                              "horizontal correlated error, 1σ (Gauss–Markov)")
    gm_tau_s: float = param("SIM_GPS_GM_TAU", 300.0, 1.0, 3600.0, "s",
                            "correlation time of the horizontal error")
    white_m: float = param("SIM_GPS_NOISE", 0.2, 0.0, 50.0, "m",
                           "horizontal white position noise, 1σ")
    vertical_factor: float = param("SIM_GPS_VFAC", 1.5, 0.1, 10.0, "",
                                   "vertical error / horizontal error")
    vel_noise_mps: float = param("SIM_GPS_VNOISE", 0.05, 0.0, 5.0, "m/s",
                                 "velocity white noise, 1σ per axis")
    satellites: int = param("SIM_GPS_SATS", 12, 0, 40, "", "satellites reported", is_int=True)
    disable: int = param("SIM_GPS_DISABLE", 0, 0, 1, "", "fault: 1 = receiver sends nothing",
                         is_int=True)


@dataclass(frozen=True)
class EnvironmentParams:
    wind_n_mps: float = param("SIM_WIND_N", 0.0, -50.0, 50.0, "m/s", "steady wind towards north")
    wind_e_mps: float = param("SIM_WIND_E", 0.0, -50.0, 50.0, "m/s", "steady wind towards east")
    wind_d_mps: float = param("SIM_WIND_D", 0.0, -20.0, 20.0, "m/s", "steady wind downwards")
    turbulence_mps: float = param("SIM_WIND_TURB", 0.0, 0.0, 20.0, "m/s",
                                  "turbulence 1σ per axis (first-order Gauss–Markov gusts)")
    turbulence_tau_s: float = param("SIM_TURB_TAU", 2.0, 0.05, 100.0, "s",
                                    "gust correlation time (length scale / airspeed)")
    dist_fn_n: float = param("SIM_DIST_FN", 0.0, -100.0, 100.0, "N", "step force, north")
    dist_fe_n: float = param("SIM_DIST_FE", 0.0, -100.0, 100.0, "N", "step force, east")
    dist_fd_n: float = param("SIM_DIST_FD", 0.0, -100.0, 100.0, "N", "step force, down")
    dist_tx_nm: float = param("SIM_DIST_TX", 0.0, -10.0, 10.0, "N·m", "step torque, body x")
    dist_ty_nm: float = param("SIM_DIST_TY", 0.0, -10.0, 10.0, "N·m", "step torque, body y")
    dist_tz_nm: float = param("SIM_DIST_TZ", 0.0, -10.0, 10.0, "N·m", "step torque, body z")
    dist_start_s: float = param("SIM_DIST_T0", 0.0, 0.0, 1e6, "s",
                                "simulated time at which the step disturbance starts")
    dist_duration_s: float = param("SIM_DIST_DUR", 0.0, 0.0, 1e6, "s",
                                   "how long the disturbance lasts, 0 = for ever")


@dataclass(frozen=True)
class PropulsionParams:
    motor1_eff: float = param("SIM_MOT1_EFF", 1.0, 0.0, 1.0, "",
                               "fault: motor 1 thrust/torque × this")
    motor2_eff: float = param("SIM_MOT2_EFF", 1.0, 0.0, 1.0, "",
                               "fault: motor 2 thrust/torque × this")
    motor3_eff: float = param("SIM_MOT3_EFF", 1.0, 0.0, 1.0, "",
                               "fault: motor 3 thrust/torque × this")
    motor4_eff: float = param("SIM_MOT4_EFF", 1.0, 0.0, 1.0, "",
                               "fault: motor 4 thrust/torque × this")


@dataclass(frozen=True)
class BatteryParams:
    start_pct: float = param("SIM_BAT_START", 100.0, 1.0, 100.0, "%", "state of charge at start")
    drain_factor: float = param("SIM_BAT_DRAIN", 1.0, 0.0, 1000.0, "",
                                "fault: charge drawn × this (drain a pack fast in tests)")


@dataclass(frozen=True)
class ReportParams:
    truth_rate_hz: float = param("SIM_TRUTH_RATE", 10.0, 0.0, 250.0, "Hz",
                                 "ground-truth LOCAL_POSITION_NED rate on the control link, "
                                 "0 = off")


@dataclass(frozen=True)
class RunParams:
    # Gazebo-style pause: commands sent while the simulation holds all act on the same tick,
    # whatever the speed factor, so a flight commanded this way is reproducible.
    pause_at_s: float = param("SIM_PAUSE_T", 0.0, 0.0, 1e6, "s",
                              "hold at this simulated time (control link still served) "
                              "until set to 0 or later, 0 = never")


@dataclass(frozen=True)
class RigParams:
    # simulator/rig.py: the vehicle starts held at this pose and is let go at SIM_RIG_REL.
    release_s: float = param("SIM_RIG_REL", 0.0, 0.0, 1e6, "s",
                             "test stand: hold the vehicle until this simulated time, 0 = no stand")
    height_m: float = param("SIM_RIG_ALT", 1.0, 0.3, 100.0, "m",
                            "test stand: body height above the ground")
    roll_rad: float = param("SIM_RIG_ROLL", 0.0, -1.0, 1.0, "rad", "test stand: roll held")
    pitch_rad: float = param("SIM_RIG_PITCH", 0.0, -1.0, 1.0, "rad", "test stand: pitch held")
    yaw_rad: float = param("SIM_RIG_YAW", 0.0, -3.1416, 3.1416, "rad", "test stand: yaw held")


COMPONENTS = {
    "imu": ImuParams, "mag": MagParams, "baro": BaroParams, "gps": GpsParams,
    "env": EnvironmentParams, "propulsion": PropulsionParams, "battery": BatteryParams,
    "report": ReportParams, "run": RunParams, "rig": RigParams,
}


class SimParamStore(ParamStore):
    """Live simulator parameters: ``store.imu``, ``store.gps``, … by component."""

    def __init__(self) -> None:
        super().__init__(COMPONENTS)
