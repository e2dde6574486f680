"""Ground alignment: level from the mean specific force, heading from the mean magnetic field.

The vehicle must be still while the window fills: any sample that looks like motion restarts
it, because a tilt taken from a moving vehicle's accelerometer would be wrong by the
acceleration and the filter would start from that error.
"""
from __future__ import annotations

import math

import numpy as np

from autopilot.estimator.strapdown import GRAVITY_MPS2
from quadsitl.rotation import dcm_from_quat, quat_from_euler

# Stillness limits per sample. Generous against sensor noise (σ 0.03 m/s², 0.003 rad/s) and
# switch-on biases, tight against being carried or taxied.
_MAX_SPECIFIC_FORCE_ERROR_MPS2 = 1.0
_MAX_RATE_RADPS = 0.1


class GroundAlignment:
    def __init__(self, window_s: float):
        self._window_s = window_s
        self.restart()

    def restart(self) -> None:
        self._accel_sum = np.zeros(3)
        self._mag_sum = np.zeros(3)
        self._baro_sum = 0.0
        self._n_mag = 0
        self._n_baro = 0
        self._n_imu = 0
        self._elapsed_s = 0.0

    def add_imu(self, accel_frd_mps2: np.ndarray, gyro_frd_radps: np.ndarray, dt_s: float) -> None:
        still = (abs(float(np.linalg.norm(accel_frd_mps2)) - GRAVITY_MPS2)
                 < _MAX_SPECIFIC_FORCE_ERROR_MPS2
                 and float(np.linalg.norm(gyro_frd_radps)) < _MAX_RATE_RADPS)
        if not still:
            self.restart()
            return
        self._accel_sum += accel_frd_mps2
        self._n_imu += 1
        self._elapsed_s += dt_s

    def add_mag(self, field_frd_gauss: np.ndarray) -> None:
        self._mag_sum += field_frd_gauss
        self._n_mag += 1

    def add_baro(self, height_m: float) -> None:
        self._baro_sum += height_m
        self._n_baro += 1

    @property
    def ready(self) -> bool:
        """Enough still IMU data and at least one magnetometer sample (heading needs it)."""
        return self._elapsed_s >= self._window_s - 1e-9 and self._n_mag > 0

    def solve(self, declination_rad: float) -> tuple[np.ndarray, float | None, float]:
        """(q_wxyz, baro height or None if no baro sample came, tan of the field's
        inclination as levelled by the alignment)."""
        f = self._accel_sum / self._n_imu
        # At rest the accelerometer reads R(q)ᵀ·(0, 0, −g); invert for roll and pitch.
        roll = math.atan2(-f[1], -f[2])
        pitch = math.atan2(f[0], math.hypot(f[1], f[2]))
        m_level = dcm_from_quat(quat_from_euler(roll, pitch, 0.0)) @ (self._mag_sum / self._n_mag)
        yaw = declination_rad - math.atan2(m_level[1], m_level[0])
        q = quat_from_euler(roll, pitch, yaw)
        height = self._baro_sum / self._n_baro if self._n_baro else None
        return q, height, float(m_level[2] / math.hypot(m_level[0], m_level[1]))
