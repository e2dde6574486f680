"""Accelerometer and gyroscope: truth + turn-on bias + bias random walk + white noise (FRD)."""
from __future__ import annotations

import math

import numpy as np

from simulator.params import SimParamStore
from simulator.sensors.noise import GaussianRows, uniform_bias


class Imu:
    def __init__(self, store: SimParamStore, rng: np.random.Generator):
        self._store = store
        self._noise = GaussianRows(rng, 12)
        p = store.imu
        self.gyro_bias_radps = uniform_bias(rng, p.gyro_bias_radps, 3)
        self.accel_bias_mps2 = uniform_bias(rng, p.accel_bias_mps2, 3)

    def sample(self, specific_force_frd, rates_frd, dt_s: float) -> tuple[list[float], list[float]]:
        """(accel_frd_mps2, gyro_frd_radps) for one sample period of ``dt_s``."""
        p = self._store.imu
        n = self._noise.row()
        sq = math.sqrt(dt_s)
        gb, ab = self.gyro_bias_radps, self.accel_bias_mps2
        gyro = [0.0] * 3
        accel = [0.0] * 3
        for i in range(3):
            gb[i] += p.gyro_bias_rw * sq * n[3 + i]
            ab[i] += p.accel_bias_rw * sq * n[9 + i]
            gyro[i] = float(rates_frd[i]) + gb[i] + p.gyro_noise_radps * n[i]
            accel[i] = float(specific_force_frd[i]) + ab[i] + p.accel_noise_mps2 * n[6 + i]
        return accel, gyro
