"""Magnetometer: the earth field at home rotated into the body, plus hard-iron offset and noise."""
from __future__ import annotations

import numpy as np

from simulator.params import SimParamStore
from simulator.sensors.noise import GaussianRows, uniform_bias


class Magnetometer:
    def __init__(self, store: SimParamStore, rng: np.random.Generator, field_ned_gauss):
        self._store = store
        self._noise = GaussianRows(rng, 3)
        self.field_ned_gauss = np.asarray(field_ned_gauss, dtype=float)
        self.bias_gauss = uniform_bias(rng, store.mag.bias_gauss, 3)
        self._last: list[float] | None = None

    def sample(self, dcm_body_to_ned: np.ndarray) -> list[float] | None:
        """Field in body FRD in gauss, or None when the sensor delivers no data (fault)."""
        p = self._store.mag
        n = self._noise.row()
        if p.fail == 1:
            return None
        if p.fail == 2 and self._last is not None:
            return self._last
        b = (dcm_body_to_ned.T @ self.field_ned_gauss).tolist()
        out = [b[i] + self.bias_gauss[i] + p.noise_gauss * n[i] for i in range(3)]
        self._last = out
        return out
