"""Barometer: ISA static pressure at the true altitude, with noise, random walk and drift fault."""
from __future__ import annotations

import math

import numpy as np

from quadsitl.earth import isa_altitude_m, isa_pressure_pa, isa_temperature_k
from simulator.params import SimParamStore
from simulator.sensors.noise import GaussianRows


class Barometer:
    def __init__(self, store: SimParamStore, rng: np.random.Generator):
        self._store = store
        self._noise = GaussianRows(rng, 2)
        self.walk_m = 0.0
        self.drift_m = 0.0

    def sample(self, altitude_amsl_m: float, dt_s: float) -> tuple[float, float, float]:
        """(abs_pressure_pa, pressure_altitude_m, temperature_degc)."""
        p = self._store.baro
        n = self._noise.row()
        self.walk_m += p.bias_rw * math.sqrt(dt_s) * n[1]
        self.drift_m += p.drift_mps * dt_s
        measured_alt = altitude_amsl_m + self.walk_m + self.drift_m + p.noise_m * n[0]
        pressure = isa_pressure_pa(measured_alt)
        return pressure, isa_altitude_m(pressure), isa_temperature_k(altitude_amsl_m) - 273.15
