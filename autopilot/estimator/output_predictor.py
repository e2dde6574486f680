"""Output predictor: the estimate at the newest IMU sample, while the EKF runs delayed.

The EKF fuses every measurement at its own time of validity, which for GPS is ~0.1 s ago, so
its state lags real time by the fusion horizon. This predictor integrates each IMU sample
straight away (with the EKF's bias estimates) and is pulled towards the EKF by comparing the
EKF state with the predictor's own state *at the same past time*, kept in a history ring —
PX4 EKF2's output predictor, a complementary filter: attitude through a rate correction,
velocity and position through a PI correction applied to the current state and the whole
history, so that later comparisons stay consistent.
"""
from __future__ import annotations

import numpy as np

from autopilot.estimator.strapdown import strapdown_step
from quadsitl.rotation import quat_conjugate, quat_multiply, rotvec_from_quat

# PX4's integral share of the PI correction (tuned there for ~5 % overshoot).
_INTEGRAL_SHARE = 0.1


class OutputPredictor:
    def __init__(self, capacity: int = 64):
        self._alloc(capacity)
        self.reset(np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), np.zeros(3))

    def _alloc(self, capacity: int) -> None:
        self._cap = capacity
        self._q_hist = np.zeros((capacity, 4))
        self._v_hist = np.zeros((capacity, 3))
        self._p_hist = np.zeros((capacity, 3))

    def reset(self, q: np.ndarray, vel_ned_mps: np.ndarray, pos_ned_m: np.ndarray) -> None:
        self.q = np.array(q, dtype=float)
        self.vel_ned_mps = np.array(vel_ned_mps, dtype=float)
        self.pos_ned_m = np.array(pos_ned_m, dtype=float)
        self._rate_corr_radps = np.zeros(3)
        self._vel_err_integral = np.zeros(3)
        self._pos_err_integral = np.zeros(3)
        self._n_pushed = 0
        self._n_consumed = 0

    def propagate(self, rate_frd_radps: np.ndarray, accel_frd_mps2: np.ndarray,
                  dt_s: float) -> int:
        """Integrate one bias-corrected IMU sample; returns its index for ``correct``."""
        if self._n_pushed - self._n_consumed >= self._cap:
            self._grow()
        self.q, self.vel_ned_mps, self.pos_ned_m, _, _ = strapdown_step(
            self.q, self.vel_ned_mps, self.pos_ned_m, rate_frd_radps + self._rate_corr_radps,
            accel_frd_mps2, dt_s)
        slot = self._n_pushed % self._cap
        self._q_hist[slot] = self.q
        self._v_hist[slot] = self.vel_ned_mps
        self._p_hist[slot] = self.pos_ned_m
        self._n_pushed += 1
        return self._n_pushed - 1

    def correct(self, index: int, q_ekf: np.ndarray, vel_ekf: np.ndarray, pos_ekf: np.ndarray,
                dt_s: float, horizon_s: float, vel_tau_s: float, pos_tau_s: float) -> None:
        """Pull towards the EKF state, valid at the time of sample ``index``."""
        self._n_consumed = index + 1
        if index == self._n_pushed - 1:
            # The EKF is not behind (no delayed sensor): nothing to predict, take it as is.
            self.q, self.vel_ned_mps, self.pos_ned_m = q_ekf.copy(), vel_ekf.copy(), pos_ekf.copy()
            self._rate_corr_radps[:] = 0.0
            return
        slot = index % self._cap
        # Body-frame rotation taking the predictor's past attitude onto the EKF's.
        q_err = quat_multiply(quat_conjugate(self._q_hist[slot]), q_ekf)
        # A gain of ½·dt/horizon closes half the error per horizon: fast, yet damped (PX4).
        self._rate_corr_radps = rotvec_from_quat(q_err) * (0.5 / max(horizon_s, dt_s))

        vel_gain = dt_s / min(max(vel_tau_s, dt_s), 10.0)
        pos_gain = dt_s / min(max(pos_tau_s, dt_s), 10.0)
        vel_err = vel_ekf - self._v_hist[slot]
        pos_err = pos_ekf - self._p_hist[slot]
        self._vel_err_integral += vel_err
        self._pos_err_integral += pos_err
        vel_corr = vel_err * vel_gain + self._vel_err_integral * (_INTEGRAL_SHARE * vel_gain ** 2)
        pos_corr = pos_err * pos_gain + self._pos_err_integral * (_INTEGRAL_SHARE * pos_gain ** 2)
        self.shift(vel_corr, pos_corr)

    def shift(self, dvel_ned_mps: np.ndarray, dpos_ned_m: np.ndarray) -> None:
        """Move the current state and its history by the same amount (EKF resets, corrections)."""
        self._v_hist += dvel_ned_mps
        self._p_hist += dpos_ned_m
        self.vel_ned_mps = self.vel_ned_mps + dvel_ned_mps
        self.pos_ned_m = self.pos_ned_m + dpos_ned_m

    def _grow(self) -> None:
        old_cap = self._cap
        q_old, v_old, p_old = self._q_hist, self._v_hist, self._p_hist
        self._alloc(2 * old_cap)
        for i in range(self._n_consumed, self._n_pushed):
            self._q_hist[i % self._cap] = q_old[i % old_cap]
            self._v_hist[i % self._cap] = v_old[i % old_cap]
            self._p_hist[i % self._cap] = p_old[i % old_cap]
