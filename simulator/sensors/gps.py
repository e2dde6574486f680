"""GPS receiver: WGS-84 fix from the true NED state, correlated + white error, latency, faults.

Measurements are taken at the solution rate and delivered ``delay_s`` later stamped with the
delivery time, as a real receiver's data reaches the autopilot (PX4 compensates with
EKF2_GPS_DELAY).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from quadsitl.geodesy import LocalTangentPlane
from simulator.params import SimParamStore
from simulator.sensors.noise import GaussianRows, gauss_markov_step


@dataclass(frozen=True)
class GpsFix:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    vel_ned_mps: tuple[float, float, float]
    h_acc_m: float
    v_acc_m: float
    satellites: int
    fix_type: int  # 3 = 3D fix


class GpsReceiver:
    def __init__(self, store: SimParamStore, rng: np.random.Generator, ltp: LocalTangentPlane):
        self._store = store
        self._ltp = ltp
        self._noise = GaussianRows(rng, 9)
        self._gm = [0.0, 0.0, 0.0]
        g = store.gps
        # Start the correlated error in its stationary distribution, not at zero.
        first = rng.standard_normal(3)
        self._gm = [g.gm_sigma_m * first[0], g.gm_sigma_m * first[1],
                    g.gm_sigma_m * g.vertical_factor * first[2]]
        self._pending: deque[tuple[int, GpsFix]] = deque()
        self._next_sample_us = 0
        self._last_gm_us: int | None = None

    def update(self, time_us: int, pos_ned_m, vel_ned_mps) -> GpsFix | None:
        """Call every physics tick; returns the fix due for delivery at ``time_us``, if any."""
        g = self._store.gps
        if time_us >= self._next_sample_us:
            interval = int(round(1e6 / g.rate_hz))
            self._next_sample_us += interval
            if self._next_sample_us <= time_us:
                self._next_sample_us = time_us + interval
            fix = self._measure(time_us, pos_ned_m, vel_ned_mps)
            if g.disable == 0:
                self._pending.append((time_us + int(round(g.delay_s * 1e6)), fix))
            else:
                self._pending.clear()
        if self._pending and self._pending[0][0] <= time_us:
            return self._pending.popleft()[1]
        return None

    def _measure(self, time_us: int, pos_ned_m, vel_ned_mps) -> GpsFix:
        g = self._store.gps
        n = self._noise.row()
        dt_s = 0.0 if self._last_gm_us is None else (time_us - self._last_gm_us) * 1e-6
        self._last_gm_us = time_us
        vf = g.vertical_factor
        if dt_s > 0.0:
            sig = (g.gm_sigma_m, g.gm_sigma_m, g.gm_sigma_m * vf)
            for i in range(3):
                self._gm[i] = gauss_markov_step(self._gm[i], sig[i], g.gm_tau_s, dt_s, n[i])
        err = [self._gm[0] + g.white_m * n[3], self._gm[1] + g.white_m * n[4],
               self._gm[2] + g.white_m * vf * n[5]]
        lat, lon, alt = self._ltp.geodetic_from_ned(float(pos_ned_m[0]) + err[0],
                                                    float(pos_ned_m[1]) + err[1],
                                                    float(pos_ned_m[2]) + err[2])
        vel = tuple(float(vel_ned_mps[i]) + g.vel_noise_mps * n[6 + i] for i in range(3))
        h_acc = math.hypot(g.gm_sigma_m, g.white_m) * math.sqrt(2.0)
        v_acc = math.hypot(g.gm_sigma_m, g.white_m) * vf
        return GpsFix(lat, lon, alt, vel, h_acc, v_acc, g.satellites, 3 if g.satellites >= 4 else 1)
