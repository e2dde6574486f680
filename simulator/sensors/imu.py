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
        # Written out per axis (250 Hz on the lockstep's path), in the loop's order of draws.
        grw, arw, gn, an = p.gyro_bias_rw * sq, p.accel_bias_rw * sq, p.gyro_noise_radps, \
            p.accel_noise_mps2
        w0, w1, w2 = rates_frd.tolist() if hasattr(rates_frd, "tolist") else rates_frd
        f0, f1, f2 = (specific_force_frd.tolist() if hasattr(specific_force_frd, "tolist")
                      else specific_force_frd)
        gb[0] += grw * n[3]
        gb[1] += grw * n[4]
        gb[2] += grw * n[5]
        ab[0] += arw * n[9]
        ab[1] += arw * n[10]
        ab[2] += arw * n[11]
        gyro = [w0 + gb[0] + gn * n[0], w1 + gb[1] + gn * n[1], w2 + gb[2] + gn * n[2]]
        accel = [f0 + ab[0] + an * n[6], f1 + ab[1] + an * n[7], f2 + ab[2] + an * n[8]]
        return accel, gyro
