"""Wind (steady + Gauss–Markov turbulence) and scheduled external force/torque disturbances."""
from __future__ import annotations

import numpy as np

from simulator.params import SimParamStore
from simulator.sensors.noise import GaussianRows, gauss_markov_step


class Environment:
    def __init__(self, store: SimParamStore, rng: np.random.Generator):
        self._store = store
        self._noise = GaussianRows(rng, 3)
        self._gust = [0.0, 0.0, 0.0]

    def wind_ned_mps(self, dt_s: float) -> list[float]:
        e = self._store.env
        n = self._noise.row()
        if e.turbulence_mps > 0.0:
            for i in range(3):
                self._gust[i] = gauss_markov_step(self._gust[i], e.turbulence_mps,
                                                  e.turbulence_tau_s, dt_s, n[i])
        else:
            self._gust = [0.0, 0.0, 0.0]
        return [e.wind_n_mps + self._gust[0], e.wind_e_mps + self._gust[1],
                e.wind_d_mps + self._gust[2]]

    def disturbance(self, time_s: float) -> tuple[list[float], list[float]]:
        """(force_ned_n, torque_frd_nm) active at ``time_s``."""
        e = self._store.env
        active = time_s >= e.dist_start_s and (
            e.dist_duration_s == 0.0 or time_s < e.dist_start_s + e.dist_duration_s)
        if not active:
            return [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        return [e.dist_fn_n, e.dist_fe_n, e.dist_fd_n], [e.dist_tx_nm, e.dist_ty_nm, e.dist_tz_nm]
