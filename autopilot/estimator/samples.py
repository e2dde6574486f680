"""Sensor samples going into the estimator and the estimate coming out of it.

Frames: NED is the local navigation frame at the home/origin, FRD the body frame. Attitude
quaternions are Hamilton [w, x, y, z] rotating FRD vectors into NED (quadsitl.rotation).
Times are seconds on the autopilot clock, taken from the sensor timestamps by the caller.

Vector fields are copied into read-only float arrays, so a sample cannot change after it was
handed to the filter. A wrong *shape* is a programming error and raises; non-finite *values*
are data errors and are left for the filter to reject and count.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.estimator.state import ABIAS, ATT, BBIAS, GBIAS, POS, VEL


def _frozen_vector(obj, name: str, size: int) -> None:
    arr = np.array(getattr(obj, name), dtype=float)
    if arr.shape != (size,):
        raise ValueError(f"{type(obj).__name__}.{name}: expected shape ({size},), got {arr.shape}")
    arr.flags.writeable = False
    object.__setattr__(obj, name, arr)


@dataclass(frozen=True)
class ImuSample:
    """One IMU sample; ``accel_frd_mps2`` is specific force (≈ (0, 0, -9.81) at rest)."""
    time_s: float
    accel_frd_mps2: np.ndarray
    gyro_frd_radps: np.ndarray

    def __post_init__(self) -> None:
        _frozen_vector(self, "accel_frd_mps2", 3)
        _frozen_vector(self, "gyro_frd_radps", 3)


@dataclass(frozen=True)
class GpsSample:
    """A GPS solution stamped with its *delivery* time; it describes the vehicle
    EKF2_GPS_DELAY earlier. Position is relative to the home/origin."""
    time_s: float
    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    h_acc_m: float
    v_acc_m: float
    fix_type: int  # 3 = 3D fix
    satellites: int

    def __post_init__(self) -> None:
        _frozen_vector(self, "pos_ned_m", 3)
        _frozen_vector(self, "vel_ned_mps", 3)


@dataclass(frozen=True)
class BaroSample:
    """Barometric height above the origin, positive up."""
    time_s: float
    height_m: float


@dataclass(frozen=True)
class MagSample:
    time_s: float
    field_frd_gauss: np.ndarray

    def __post_init__(self) -> None:
        _frozen_vector(self, "field_frd_gauss", 3)


@dataclass(frozen=True)
class EstimatorFlags:
    aligned: bool      # attitude initialised (ground alignment done or explicit reset)
    gps_aided: bool    # GPS position or velocity fused within EKF2_NOAID_TOUT
    converged: bool    # aligned, GPS aided, and attitude/velocity/position 1σ below thresholds


@dataclass(frozen=True)
class EstimatorOutput:
    """The estimate at the newest IMU sample (the output predictor's state).

    ``covariance_diag`` is the EKF error-state variance at the fusion horizon, in the order of
    ``autopilot.estimator.state.ERROR_STATE`` (attitude error as a NED rotation vector).
    """
    time_s: float
    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    q_wxyz: np.ndarray
    rates_frd_radps: np.ndarray       # gyro minus estimated bias
    accel_bias_frd_mps2: np.ndarray
    gyro_bias_frd_radps: np.ndarray
    baro_bias_m: float
    covariance_diag: np.ndarray
    flags: EstimatorFlags

    @property
    def att_std_ned_rad(self) -> np.ndarray:
        return np.sqrt(self.covariance_diag[ATT])

    @property
    def vel_std_ned_mps(self) -> np.ndarray:
        return np.sqrt(self.covariance_diag[VEL])

    @property
    def pos_std_ned_m(self) -> np.ndarray:
        return np.sqrt(self.covariance_diag[POS])

    @property
    def gyro_bias_std_frd_radps(self) -> np.ndarray:
        return np.sqrt(self.covariance_diag[GBIAS])

    @property
    def accel_bias_std_frd_mps2(self) -> np.ndarray:
        return np.sqrt(self.covariance_diag[ABIAS])

    @property
    def baro_bias_std_m(self) -> float:
        return float(np.sqrt(self.covariance_diag[BBIAS]))
