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

from autopilot.estimator import fastquat
from autopilot.estimator.strapdown import strapdown_step

# PX4's integral share of the PI correction (tuned there for ~5 % overshoot).
_INTEGRAL_SHARE = 0.1


class OutputPredictor:
    """State: attitude ``q`` and ``vel_pos`` = [vel_ned_mps (3), pos_ned_m (3)], held as float
    tuples (``q_t``, ``vel_pos_t``): it steps at every IMU sample."""

    def __init__(self, capacity: int = 64):
        self._alloc(capacity)
        self.reset(np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(6))

    def _alloc(self, capacity: int) -> None:
        self._cap = capacity
        self._q_hist = [(1.0, 0.0, 0.0, 0.0)] * capacity
        self._vp_hist = np.zeros((capacity, 6))

    @property
    def q(self) -> np.ndarray:
        return np.array(self.q_t)

    @property
    def vel_pos(self) -> np.ndarray:
        return np.array(self.vel_pos_t)

    @property
    def vel_ned_mps(self) -> np.ndarray:
        return np.array(self.vel_pos_t[:3])

    @property
    def pos_ned_m(self) -> np.ndarray:
        return np.array(self.vel_pos_t[3:])

    def reset(self, q: np.ndarray, vel_pos_ned: np.ndarray) -> None:
        self.q_t = tuple(np.asarray(q, dtype=float).tolist())
        self.vel_pos_t = tuple(np.asarray(vel_pos_ned, dtype=float).tolist())
        self._rate_corr_radps = (0.0, 0.0, 0.0)
        self._err_integral = [0.0] * 6
        self._gain_key = None
        self._n_pushed = 0
        self._n_consumed = 0

    def propagate(self, rate_frd_radps, accel_frd_mps2, dt_s: float) -> int:
        """Integrate one bias-corrected IMU sample (float 3-tuples); returns its index for
        ``correct``."""
        if self._n_pushed - self._n_consumed >= self._cap:
            self._grow()
        r0, r1, r2 = rate_frd_radps
        c0, c1, c2 = self._rate_corr_radps
        self.q_t, self.vel_pos_t, _, _ = strapdown_step(
            self.q_t, self.vel_pos_t, (r0 + c0, r1 + c1, r2 + c2), accel_frd_mps2, dt_s)
        slot = self._n_pushed % self._cap
        self._q_hist[slot] = self.q_t
        self._vp_hist[slot] = self.vel_pos_t
        self._n_pushed += 1
        return self._n_pushed - 1

    def correct(self, index: int, q_ekf: np.ndarray, vel_pos_ekf: np.ndarray, dt_s: float,
                horizon_s: float, vel_tau_s: float, pos_tau_s: float) -> None:
        """Pull towards the EKF state ``q_ekf``, ``vel_pos_ekf``, valid at sample ``index``."""
        self._n_consumed = index + 1
        if index == self._n_pushed - 1:
            # The EKF is not behind (no delayed sensor): nothing to predict, take it as is.
            self.q_t, self.vel_pos_t = tuple(q_ekf.tolist()), tuple(vel_pos_ekf.tolist())
            self._rate_corr_radps = (0.0, 0.0, 0.0)
            return
        slot = index % self._cap
        # Body-frame rotation taking the predictor's past attitude onto the EKF's.
        w, x, y, z = self._q_hist[slot]
        rx, ry, rz = fastquat.log(fastquat.mul((w, -x, -y, -z), q_ekf.tolist()))
        # A gain of ½·dt/horizon closes half the error per horizon: fast, yet damped (PX4).
        k = 0.5 / max(horizon_s, dt_s)
        self._rate_corr_radps = (rx * k, ry * k, rz * k)

        key = (dt_s, vel_tau_s, pos_tau_s)
        if key != self._gain_key:
            vel_gain = dt_s / min(max(vel_tau_s, dt_s), 10.0)
            pos_gain = dt_s / min(max(pos_tau_s, dt_s), 10.0)
            self._gains = (vel_gain,) * 3 + (pos_gain,) * 3
            self._igains = tuple(_INTEGRAL_SHARE * (g * g) for g in self._gains)
            self._gain_key = key
        # On floats, as at every EKF step (the same operations numpy did, element by element).
        integ, gains, igains = self._err_integral, self._gains, self._igains
        past = self._vp_hist[slot].tolist()
        step = []
        for i, e in enumerate(vel_pos_ekf.tolist()):
            err = e - past[i]
            integ[i] += err
            step.append(err * gains[i] + integ[i] * igains[i])
        self.shift(step)

    def shift(self, dvel_pos_ned) -> None:
        """Move the current state and its history by the same amount (EKF resets, corrections);
        6 floats, as a sequence or an array."""
        self._vp_hist += dvel_pos_ned
        d = dvel_pos_ned.tolist() if isinstance(dvel_pos_ned, np.ndarray) else dvel_pos_ned
        self.vel_pos_t = tuple(v + c for v, c in zip(self.vel_pos_t, d))

    def rotate(self, dq_ned) -> None:
        """Turn the attitude and its history by the NED-frame rotation ``dq_ned`` (yaw reset)."""
        self.q_t = fastquat.normalized(fastquat.mul(dq_ned, self.q_t))
        self._q_hist = [fastquat.mul(dq_ned, q) for q in self._q_hist]

    def _grow(self) -> None:
        old_cap = self._cap
        q_old, vp_old = self._q_hist, self._vp_hist
        self._alloc(2 * old_cap)
        for i in range(self._n_consumed, self._n_pushed):
            self._q_hist[i % self._cap] = q_old[i % old_cap]
            self._vp_hist[i % self._cap] = vp_old[i % old_cap]
