"""Health of the filter: convergence, innovation test ratios, counters.

A test ratio is innovation² / (gate² · innovation variance): above 1 the measurement was
rejected. For horizontal pairs it is the larger of the two axes (as PX4 reports it). NaN means
the measurement has not been tried yet.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np


@dataclass(frozen=True)
class TestRatios:
    gps_pos_h: float = float("nan")
    gps_pos_v: float = float("nan")
    gps_vel_h: float = float("nan")
    gps_vel_v: float = float("nan")
    baro: float = float("nan")
    heading: float = float("nan")


@dataclass
class EkfCounters:
    """Running counts since reset(). ``*_invalid``: rejected before fusion (non-finite value,
    bad time step, time going backwards); ``*_rejected``: failed the innovation gate."""
    imu_invalid: int = 0
    gps_invalid: int = 0
    baro_invalid: int = 0
    mag_invalid: int = 0
    gps_quality_rejected: int = 0   # fix type, satellites or reported accuracy not good enough
    gps_pos_rejected: int = 0       # horizontal position gate
    gps_hgt_rejected: int = 0       # vertical position gate
    gps_vel_rejected: int = 0       # horizontal or vertical velocity gate
    baro_rejected: int = 0
    mag_rejected: int = 0
    late: int = 0                   # arrived after the fusion horizon had passed its time
    gps_resets: int = 0             # position/velocity reset to GPS (start, or after rejection)
    yaw_resets: int = 0             # yaw reset to the magnetometer after persistent rejection
    gps_fused: int = 0
    baro_fused: int = 0
    mag_fused: int = 0

    def copy(self) -> "EkfCounters":
        return EkfCounters(**{f.name: getattr(self, f.name) for f in fields(self)})


@dataclass(frozen=True)
class EkfStatus:
    time_s: float                 # newest IMU sample
    ekf_time_s: float             # the fusion horizon: time of the EKF state
    aligned: bool
    gps_aided: bool
    attitude_converged: bool
    velocity_converged: bool
    position_converged: bool
    converged: bool
    test_ratios: TestRatios
    counters: EkfCounters
    covariance_diag: np.ndarray   # order of autopilot.estimator.state.ERROR_STATE_NAMES
