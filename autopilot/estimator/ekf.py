"""Navigation EKF: attitude, velocity, position, gyro/accel biases and baro bias from IMU, GPS,
barometer and magnetometer. Pure: no clocks, no I/O; time comes from the samples.

Structure (after PX4 EKF2):

* An error-state EKF (state layout in ``state.py``) predicted with every IMU sample
  (``strapdown.py``, ``covariance.py``).
* **Delayed fusion horizon.** GPS reaches the autopilot EKF2_GPS_DELAY after it was measured.
  Rather than fusing an old measurement against the current state, the EKF itself runs that
  far behind: IMU samples wait in a FIFO until they are ``fusion_horizon_s`` old, and every
  measurement waits in its queue until the EKF has been predicted to the measurement's time of
  validity (delivery time − its delay). Each measurement is therefore fused at the right time,
  against the state and covariance of that time (to within half an IMU period); baro and
  magnetometer (no delay by default) simply wait in the same way.
* **Output predictor** (``output_predictor.py``) brings the delayed EKF state forward to the
  newest IMU sample for the controllers; ``output()`` returns that. It is a complementary
  filter tracking the EKF with EKF2_TAU_VEL/POS, so an EKF correction reaches the output
  smoothly over a fraction of a second rather than as a step; the covariance in ``output()``
  and ``status()`` is the EKF's, at the horizon.
* Baro and magnetometer streams are block-averaged (``averaging.py``) before fusion; the
  magnetometer is fused as a heading (``heading.py``).
* Ground alignment (``alignment.py``) levels from the accelerometer and takes heading from
  the magnetometer; until then nothing is estimated.
* GPS: the first good fix (and a fix after EKF2_NOAID_TOUT without an accepted one) resets
  horizontal position and velocity; until there is one, a weak fake position hold keeps the
  covariance bounded. The baro is the height reference: its bias starts at zero and only
  drifts slowly, GPS height nudges it.

Invalid inputs (non-finite values, bad time steps) are rejected before they touch the state
and counted; measurements failing their innovation gate are rejected and counted.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from autopilot.estimator import fastquat
from autopilot.estimator.alignment import GroundAlignment
from autopilot.estimator.averaging import WindowAverager
from autopilot.estimator.covariance import ErrorCovariance
from autopilot.estimator.heading import heading_innovation
from autopilot.estimator.output_predictor import OutputPredictor
from autopilot.estimator.params import EkfParams
from autopilot.estimator.samples import (BaroSample, EstimatorFlags, EstimatorOutput, GpsSample,
                                         ImuSample, MagSample)
from autopilot.estimator.state import (ABIAS, ATT, BBIAS, GBIAS, LIN_ABIAS, LIN_BBIAS, LIN_GBIAS,
                                       LIN_POS, LIN_VEL, N_ERR, N_LIN, POS, VEL)
from autopilot.estimator.status import EkfCounters, EkfStatus, TestRatios
from autopilot.estimator.strapdown import strapdown_step
from quadsitl.rotation import quat_normalize

# IMU steps outside (0, this] are treated as a broken stream, not integrated.
MAX_IMU_DT_S = 0.1
# IMU readings beyond any real sensor's range (ICM-2060x: ±35 rad/s, ±157 m/s²) are garbage,
# and the IMU has no innovation gate to catch them.
MAX_RATE_RADPS = 50.0
MAX_ACCEL_MPS2 = 250.0
# A measurement whose validity time the EKF has passed by more than this is dropped as late
# (it can only happen when a delay parameter is wrong or samples arrive out of order).
LATE_TOLERANCE_S = 0.02
# Velocity uncertainty at alignment: the vehicle is assumed still but nothing has proved it.
INIT_VEL_STD_MPS = 0.5
# Rate of the fake position hold while there is no GPS.
FAKE_POS_INTERVAL_S = 0.2
# Heading is fused only once the tilt 1σ (about N and E) is below 3° (PX4's tilt alignment).
TILT_ALIGNED_VAR_RAD2 = math.radians(3.0) ** 2
# tan(60°): the dip assumed for the heading Jacobian before anything better is known.
DEFAULT_TAN_INCLINATION = math.sqrt(3.0)
# A fix's vertical noise floor is this × EKF2_GPS_P_NOISE (as PX4).
GPS_VERTICAL_FACTOR = 1.5

_H_BARO = np.zeros(N_ERR)            # baro height = −p_d + b_baro
_H_BARO[POS.start + 2] = -1.0
_H_BARO[BBIAS] = 1.0
_IDX_GPS = np.array([POS.start, POS.start + 1, POS.start + 2, VEL.start, VEL.start + 1,
                     VEL.start + 2])
_IDX_POS_NE = np.array([POS.start, POS.start + 1])
_IDX_VEL = np.arange(VEL.start, VEL.stop)
_IDX_ATT_BIASES = np.r_[ATT.start:ATT.stop, GBIAS.start:GBIAS.stop, ABIAS.start:ABIAS.stop]
_LIN_VEL_POS = slice(LIN_VEL.start, LIN_POS.stop)   # [vel, pos] are adjacent in lin
assert LIN_POS.start == LIN_VEL.stop
_LIN_BIASES = slice(LIN_GBIAS.start, LIN_ABIAS.stop)   # [gyro bias, accel bias], adjacent
assert LIN_ABIAS.start == LIN_GBIAS.stop


def _combine(samples: list) -> tuple:
    """One EKF step from consecutive IMU samples: summed interval, mean rate and specific
    force (delta angle and velocity over the interval; coning/sculling are negligible here).
    Samples and result carry their vectors as float tuples."""
    dt = gx = gy = gz = ax = ay = az = 0.0
    for _, d, (g0, g1, g2), (a0, a1, a2), _ in samples:
        dt += d
        gx, gy, gz = gx + g0 * d, gy + g1 * d, gz + g2 * d
        ax, ay, az = ax + a0 * d, ay + a1 * d, az + a2 * d
    last = samples[-1]
    return last[0], dt, (gx / dt, gy / dt, gz / dt), (ax / dt, ay / dt, az / dt), last[4]


def _finite(*values: float) -> bool:
    return math.isfinite(sum(values))


class Ekf:
    """The navigation filter. Feed it samples in time order; read ``output()``/``status()``.

    Parameter changes through ``set_params`` apply at once, except the sensor delays (the
    fusion horizon), the averaging windows and the alignment time, which apply at the next
    ``reset()`` (PX4 likewise needs a reboot for its delays).
    """

    def __init__(self, params: EkfParams | None = None, compiled: bool = False):
        self._params = params if params is not None else EkfParams()
        self._compiled = compiled   # covariance prediction and update in C (covariance.py)
        self._earth_field_ned_gauss: np.ndarray | None = None
        self._declination_rad = math.radians(self._params.mag_decl_deg)
        # Dip of the field, for the heading Jacobian: from set_earth_field(), else measured at
        # alignment; until then a mid-latitude value.
        self._tan_inclination = DEFAULT_TAN_INCLINATION
        self._cov = self._make_covariance(self._params)
        self._out = OutputPredictor()
        self._lin = np.zeros(N_LIN)
        self._h_heading = np.zeros(N_ERR)
        self.reset()

    # ------------------------------------------------------------------ configuration
    @property
    def params(self) -> EkfParams:
        return self._params

    def set_params(self, params: EkfParams) -> None:
        p_cov = self._cov.P.copy()
        self._params = params
        self._cov = self._make_covariance(params)
        self._cov.P[...] = p_cov
        if self._earth_field_ned_gauss is None:
            self._declination_rad = math.radians(params.mag_decl_deg)

    def set_earth_field(self, field_ned_gauss) -> None:
        """Earth field at home (e.g. from a world magnetic model); its declination replaces
        EKF2_MAG_DECL."""
        f = np.array(field_ned_gauss, dtype=float)
        if f.shape != (3,) or not np.isfinite(f).all() or math.hypot(f[0], f[1]) <= 0.0:
            raise ValueError(f"earth field must be a finite NED vector with a horizontal part, "
                             f"got {field_ned_gauss!r}")
        self._earth_field_ned_gauss = f
        self._declination_rad = math.atan2(f[1], f[0])
        self._tan_inclination = f[2] / math.hypot(f[0], f[1])

    @property
    def declination_rad(self) -> float:
        return self._declination_rad

    def _make_covariance(self, p: EkfParams) -> ErrorCovariance:
        return ErrorCovariance(p.gyro_noise_radps, p.accel_noise_mps2, p.gyro_bias_nsd,
                               p.accel_bias_nsd, p.baro_bias_nsd, compiled=self._compiled)

    # ------------------------------------------------------------------ reset / alignment
    def reset(self, q_wxyz=None, pos_ned_m=None, vel_ned_mps=None,
              att_std_rad: float | None = None) -> None:
        """Forget everything. Without ``q_wxyz`` the filter waits for ground alignment; with it
        the filter starts at once from that attitude (and optional position/velocity, zero
        otherwise), with 1σ attitude uncertainty ``att_std_rad`` (default EKF2_ANGERR_INIT)."""
        p = self._params
        self._horizon_s = p.fusion_horizon_s
        self._aligned = False
        self._aligner = GroundAlignment(p.align_time_s)
        self._baro_avg = WindowAverager(p.baro_window_s, 1)
        self._mag_avg = WindowAverager(p.mag_window_s, 3)
        self._imu_fifo: deque = deque()
        self._gps_queue: deque = deque()
        self._baro_queue: deque = deque()
        self._mag_queue: deque = deque()
        self._time_s: float | None = None        # newest IMU sample
        self._ekf_time_s: float | None = None    # the EKF state's time (fusion horizon)
        self._last_out_index = -1
        self._last_rate_frd_radps = (0.0, 0.0, 0.0)
        self._q = np.array([1.0, 0.0, 0.0, 0.0])
        self._lin[:] = 0.0
        self._cov.reset(np.zeros(N_ERR))
        self._out.reset(self._q, np.zeros(6))
        self._counters = EkfCounters()
        self._ratios: dict[str, float] = {}
        self._gps_aided = False
        self._last_gps_pos_s = -math.inf
        self._last_gps_vel_s = -math.inf
        self._fake_hold_ne_m = np.zeros(2)
        self._last_fake_s = -math.inf
        self._last_heading_ok_s: float | None = None   # set by the first heading tried
        if q_wxyz is not None:
            q = np.array(q_wxyz, dtype=float)
            if q.shape != (4,) or not np.isfinite(q).all() or float(q @ q) == 0.0:
                raise ValueError(f"q_wxyz must be a finite nonzero 4-vector, got {q_wxyz!r}")
            pos = np.zeros(3) if pos_ned_m is None else np.array(pos_ned_m, dtype=float)
            vel = np.zeros(3) if vel_ned_mps is None else np.array(vel_ned_mps, dtype=float)
            self._start(q, pos, vel, p.att_init_rad if att_std_rad is None else att_std_rad)

    def _start(self, q: np.ndarray, pos: np.ndarray, vel: np.ndarray, att_std_rad: float) -> None:
        p = self._params
        self._q = quat_normalize(q)
        self._lin[:] = 0.0
        self._lin[LIN_VEL] = vel
        self._lin[LIN_POS] = pos
        var = np.empty(N_ERR)
        var[ATT] = att_std_rad ** 2
        var[VEL] = INIT_VEL_STD_MPS ** 2
        # Before the first fix the horizontal origin is known no better than the fake hold.
        var[POS] = (p.noaid_noise_m ** 2, p.noaid_noise_m ** 2, p.baro_noise_m ** 2)
        var[GBIAS] = p.gyro_bias_init_radps ** 2
        var[ABIAS] = p.accel_bias_init_mps2 ** 2
        var[BBIAS] = p.baro_bias_init_m ** 2
        self._cov.reset(var)
        self._out.reset(self._q, self._lin[:6])
        self._fake_hold_ne_m = pos[:2].copy()
        self._aligned = True

    def _align(self) -> None:
        q, height_m, tan_incl = self._aligner.solve(self._declination_rad)
        if self._earth_field_ned_gauss is None:
            self._tan_inclination = tan_incl
        pos = np.array([0.0, 0.0, 0.0 if height_m is None else -height_m])
        self._start(q, pos, np.zeros(3), self._params.att_init_rad)
        self._ekf_time_s = self._time_s

    # ------------------------------------------------------------------ IMU / prediction
    def update_imu(self, sample: ImuSample, dt_s: float) -> None:
        """Advance by one IMU sample covering (time_s − dt_s, time_s]."""
        if self.propagate_imu(sample, dt_s):
            self.run_delayed()

    def propagate_imu(self, sample: ImuSample, dt_s: float) -> bool:
        """The output predictor's half of ``update_imu``: the estimate at this sample, ready
        for the controllers. The filter's own step at the fusion horizon waits for
        ``run_delayed`` (as PX4 runs its EKF apart from the rate loop). False if the sample
        was rejected or consumed by the initial alignment."""
        return self.propagate_imu_values(sample.time_s, sample.accel_frd_mps2.tolist(),
                                         sample.gyro_frd_radps.tolist(), dt_s)

    def propagate_imu_values(self, t: float, al: list, gl: list, dt_s: float) -> bool:
        """``propagate_imu`` of an IMU sample given as its time and specific force and rate
        as 3 floats each (lists or tuples): the 250 Hz caller's path, without building and
        copying an ImuSample."""
        if (not _finite(t, dt_s, *al, *gl) or not 0.0 < dt_s <= MAX_IMU_DT_S
                or (self._time_s is not None and t <= self._time_s)
                or max(map(abs, gl)) > MAX_RATE_RADPS or max(map(abs, al)) > MAX_ACCEL_MPS2):
            self._counters.imu_invalid += 1
            return False
        if not self._aligned:
            self._time_s = t
            self._aligner.add_imu(np.array(al, dtype=float), np.array(gl, dtype=float), dt_s)
            if self._aligner.ready:
                self._align()
            return False
        if self._ekf_time_s is None:  # first sample after an explicit reset
            self._ekf_time_s = t - dt_s
        self._time_s = t
        gb0, gb1, gb2, ab0, ab1, ab2 = self._lin[_LIN_BIASES].tolist()
        rate = (gl[0] - gb0, gl[1] - gb1, gl[2] - gb2)
        self._last_rate_frd_radps = rate
        index = self._out.propagate(rate, (al[0] - ab0, al[1] - ab1, al[2] - ab2), dt_s)
        self._imu_fifo.append((t, dt_s, gl, al, index))
        return True

    def delayed_step_due(self) -> bool:
        """``run_delayed`` would step the filter now."""
        n, newest_due = self._step_plan()
        fifo = self._imu_fifo
        return n > 0 and len(fifo) >= n and fifo[n - 1][0] <= newest_due

    def _step_plan(self) -> tuple[int, float]:
        """(samples per EKF step, newest sample time at the fusion horizon); (0, nan) when
        there is nothing to step. A step combines the whole number of samples nearest
        EKF2_PREDICT_US, rounded half up as PX4's ImuDownSampler does (10 ms of 4 ms
        samples: 3 per step)."""
        fifo = self._imu_fifo
        if not fifo or self._time_s is None:
            return 0, math.nan
        dt_us = max(round(fifo[0][1] * 1e6), 1)
        n = max((2 * self._params.predict_us + dt_us) // (2 * dt_us), 1)   # in integers: exact
        return n, self._time_s - self._horizon_s + 1e-9

    def run_delayed(self) -> None:
        """Step the filter through every IMU sample that has reached the fusion horizon,
        fusing the measurements due on the way (``_step_plan``: how many samples a step)."""
        n, newest_due = self._step_plan()
        if n == 0:
            return
        fifo = self._imu_fifo
        while len(fifo) >= n and fifo[n - 1][0] <= newest_due:
            if n == 1:
                self._ekf_step(*fifo.popleft())
            else:
                self._ekf_step(*_combine([fifo.popleft() for _ in range(n)]))

    def _ekf_step(self, t: float, dt_s: float, gyro, accel, index: int) -> None:
        lin = self._lin
        v = lin[:_LIN_BIASES.stop].tolist()
        gb0, gb1, gb2, ab0, ab1, ab2 = v[_LIN_BIASES]
        q, lin[_LIN_VEL_POS], dcm, force_ned = strapdown_step(
            self._q.tolist(), v[_LIN_VEL_POS], (gyro[0] - gb0, gyro[1] - gb1, gyro[2] - gb2),
            (accel[0] - ab0, accel[1] - ab1, accel[2] - ab2), dt_s)
        self._q = np.array(q)
        self._cov.predict(dcm, force_ned, dt_s)
        self._ekf_time_s = t
        self._last_out_index = index
        self._fuse_due(0.5 * dt_s)
        self._check_aiding()
        p = self._params
        self._out.correct(index, self._q, lin[_LIN_VEL_POS], dt_s, self._horizon_s,
                          p.vel_tau_s, p.pos_tau_s)

    # ------------------------------------------------------------------ measurement intake
    def fuse_gps(self, sample: GpsSample) -> None:
        """Queue a GPS solution; it is fused once the EKF reaches its time of validity,
        ``time_s`` − EKF2_GPS_DELAY (ignored before alignment)."""
        if not _finite(sample.time_s, sample.h_acc_m, sample.v_acc_m, sample.fix_type,
                       sample.satellites, *sample.pos_ned_m.tolist(), *sample.vel_ned_mps.tolist()):
            self._counters.gps_invalid += 1
            return
        if not self._aligned:
            return
        self._enqueue(self._gps_queue, sample.time_s - self._params.gps_delay_s, sample)

    def fuse_baro(self, sample: BaroSample) -> None:
        """Take one baro sample (averaged over QS_EKF_BARO_WIN before fusion)."""
        if not _finite(sample.time_s, sample.height_m):
            self._counters.baro_invalid += 1
            return
        if not self._aligned:
            self._aligner.add_baro(sample.height_m)
            return
        for t_mean, h, n in self._baro_avg.add(sample.time_s, sample.height_m):
            self._enqueue(self._baro_queue, t_mean - self._params.baro_delay_s, (float(h[0]), n))

    def fuse_mag(self, sample: MagSample) -> None:
        """Take one magnetometer sample (averaged over QS_EKF_MAG_WIN, fused as heading)."""
        if not _finite(sample.time_s, *sample.field_frd_gauss.tolist()):
            self._counters.mag_invalid += 1
            return
        if not self._aligned:
            self._aligner.add_mag(sample.field_frd_gauss)
            return
        for t_mean, field, n in self._mag_avg.add(sample.time_s, sample.field_frd_gauss):
            self._enqueue(self._mag_queue, t_mean - self._params.mag_delay_s, (field, n))

    def _enqueue(self, queue: deque, t_valid: float, item) -> None:
        if self._ekf_time_s is not None and t_valid < self._ekf_time_s - LATE_TOLERANCE_S:
            self._counters.late += 1
            return
        queue.append((t_valid, item))
        if self._ekf_time_s is not None and not self._imu_fifo:
            # The EKF is not behind (zero horizon): fuse now, and let the output see it.
            if self._fuse_due(LATE_TOLERANCE_S):
                self._out.correct(self._last_out_index, self._q, self._lin[_LIN_VEL_POS],
                                  0.0, 0.0, 1.0, 1.0)

    def _fuse_due(self, tolerance_s: float) -> bool:
        """Fuse every queued measurement valid at or before the EKF time (+ tolerance)."""
        due = self._ekf_time_s + tolerance_s
        fused = False
        for queue, fuse in ((self._gps_queue, self._fuse_gps_now),
                            (self._baro_queue, self._fuse_baro_now),
                            (self._mag_queue, self._fuse_mag_now)):
            while queue and queue[0][0] <= due:
                fuse(queue.popleft()[1])
                fused = True
        if not self._gps_aided and self._ekf_time_s - self._last_fake_s >= FAKE_POS_INTERVAL_S:
            self._fuse_fake_position()
            fused = True
        return fused

    # ------------------------------------------------------------------ fusion
    def _inject(self, dx: np.ndarray) -> None:
        """Apply an error-state correction to the nominal state (the error is then zero)."""
        x, y, z = dx[ATT].tolist()
        self._q = np.array(fastquat.normalized(fastquat.mul(fastquat.exp_rotvec(x, y, z),
                                                            self._q.tolist())))
        lin = self._lin
        lin += dx[3:]
        lim = self._params.accel_bias_lim_mps2
        if max(map(abs, lin[LIN_ABIAS].tolist())) > lim:
            np.clip(lin[LIN_ABIAS], -lim, lim, out=lin[LIN_ABIAS])

    def _fuse_baro_now(self, item: tuple[float, int]) -> None:
        height_m, n = item
        p = self._params
        lin = self._lin
        innov = height_m - (-lin[LIN_POS.start + 2] + lin[LIN_BBIAS])
        ratio, dx = self._cov.fuse_scalar(_H_BARO, innov, p.baro_noise_m ** 2 / n, p.baro_gate)
        self._ratios["baro"] = float(ratio)
        if dx is None:
            self._counters.baro_rejected += 1
        else:
            self._inject(dx)
            self._counters.baro_fused += 1

    def _fuse_mag_now(self, item: tuple[np.ndarray, int]) -> None:
        field, n = item
        p = self._params
        if self._last_heading_ok_s is None:
            self._last_heading_ok_s = self._ekf_time_s
        d = self._cov.P
        if max(d[0, 0], d[1, 1]) > TILT_ALIGNED_VAR_RAD2:
            # Levelling the field with a tilt that may be tens of degrees off gives a heading
            # that is off by more (×tan I), and one such fusion can lock yaw onto it. Wait
            # for GPS velocity to settle the tilt first, as PX4 waits for tilt alignment.
            self._last_heading_ok_s = self._ekf_time_s
            return
        obs = heading_innovation(self._q, field, self._declination_rad, self._tan_inclination)
        if obs is None:
            self._counters.mag_rejected += 1
            return
        innov, jac = obs
        h = self._h_heading
        h[ATT] = jac
        r_var = p.heading_noise_rad ** 2 / n
        ratio, dx = self._cov.fuse_scalar(h, innov, r_var, p.heading_gate)
        self._ratios["heading"] = float(ratio)
        if dx is not None:
            self._inject(dx)
            self._counters.mag_fused += 1
            self._last_heading_ok_s = self._ekf_time_s
            return
        self._counters.mag_rejected += 1
        if self._ekf_time_s - self._last_heading_ok_s > p.heading_reset_s:
            self._reset_yaw(innov)

    def _reset_yaw(self, dyaw_rad: float) -> None:
        """Turn the attitude about the NED down axis onto the magnetometer heading: when every
        heading has failed its gate for a while, the yaw estimate (with a variance too small
        to ever accept the truth again) is what is wrong, not the magnetometer.

        Tilt and IMU biases were learned while yaw was wrong, so their uncertainty goes back
        to the switch-on values and the filter relearns them; the new yaw inherits the tilt
        uncertainty ×tan I (the heading is levelled with that tilt) plus the heading noise."""
        p = self._params
        dq = fastquat.exp_rotvec(0.0, 0.0, dyaw_rad)
        self._q = np.array(fastquat.normalized(fastquat.mul(dq, self._q.tolist())))
        tilt_var = p.att_init_rad ** 2
        yaw_var = self._tan_inclination ** 2 * tilt_var + p.heading_noise_rad ** 2
        self._cov.reset_states(_IDX_ATT_BIASES, np.array(
            (tilt_var, tilt_var, yaw_var) + (p.gyro_bias_init_radps ** 2,) * 3
            + (p.accel_bias_init_mps2 ** 2,) * 3))
        self._out.rotate(dq)
        self._last_heading_ok_s = self._ekf_time_s
        self._counters.yaw_resets += 1

    def _fuse_gps_now(self, s: GpsSample) -> None:
        p = self._params
        c = self._counters
        if (s.fix_type < 3 or s.satellites < p.req_nsats or s.h_acc_m > p.req_eph_m
                or s.v_acc_m > p.req_epv_m):
            c.gps_quality_rejected += 1
            return
        t = self._ekf_time_s
        r_h = max(p.gps_pos_noise_m, s.h_acc_m) ** 2
        r_v = max(GPS_VERTICAL_FACTOR * p.gps_pos_noise_m, s.v_acc_m) ** 2
        r_vel = p.gps_vel_noise_mps ** 2
        timeout = p.noaid_timeout_s
        reset_pos = not self._gps_aided or t - self._last_gps_pos_s > timeout
        reset_vel = not self._gps_aided or t - self._last_gps_vel_s > timeout
        if reset_pos or reset_vel:
            self._reset_to_gps(s, reset_pos, reset_vel, r_h, r_vel)
            if reset_pos and reset_vel:
                return

        lin = self._lin
        z = np.concatenate((s.pos_ned_m, s.vel_ned_mps))
        innov = z - np.concatenate((lin[LIN_POS], lin[LIN_VEL]))
        r = np.array((r_h, r_h, r_v, r_vel, r_vel, r_vel))
        norm = innov * innov / self._cov.innovation_variance(_IDX_GPS, r)
        gp, gv = p.gps_pos_gate ** 2, p.gps_vel_gate ** 2
        pos_h, pos_v = max(norm[0], norm[1]) / gp, norm[2] / gp
        vel_h, vel_v = max(norm[3], norm[4]) / gv, norm[5] / gv
        self._ratios.update(gps_pos_h=float(pos_h), gps_pos_v=float(pos_v),
                            gps_vel_h=float(vel_h), gps_vel_v=float(vel_v))
        keep = [pos_h <= 1.0 and not reset_pos] * 2 + [pos_v <= 1.0]
        keep += [vel_h <= 1.0 and not reset_vel] * 2 + [vel_v <= 1.0 and not reset_vel]
        c.gps_pos_rejected += not (pos_h <= 1.0) and not reset_pos
        c.gps_hgt_rejected += not (pos_v <= 1.0)
        c.gps_vel_rejected += not (vel_h <= 1.0 and vel_v <= 1.0) and not reset_vel
        if not any(keep):
            return
        sel = np.flatnonzero(keep)
        dx = self._cov.fuse_direct(_IDX_GPS[sel], innov[sel], r[sel])
        self._inject(dx)
        c.gps_fused += 1
        if keep[0]:
            self._last_gps_pos_s = t
        if keep[3]:
            self._last_gps_vel_s = t

    def _reset_to_gps(self, s: GpsSample, pos: bool, vel: bool, r_h: float,
                      r_vel: float) -> None:
        """Jump horizontal position and/or velocity to the fix, forgetting their correlations;
        the output predictor moves by the same step so the controllers see one clean jump."""
        lin = self._lin
        before = lin[_LIN_VEL_POS].copy()
        if pos:
            lin[LIN_POS.start:LIN_POS.start + 2] = s.pos_ned_m[:2]
            self._cov.reset_states(_IDX_POS_NE, np.array((r_h, r_h)))
            self._last_gps_pos_s = self._ekf_time_s
        if vel:
            lin[LIN_VEL] = s.vel_ned_mps
            self._cov.reset_states(_IDX_VEL, np.full(3, r_vel))
            self._last_gps_vel_s = self._ekf_time_s
        self._out.shift(lin[_LIN_VEL_POS] - before)
        self._gps_aided = True
        self._counters.gps_resets += 1

    def _check_aiding(self) -> None:
        if (self._gps_aided and self._ekf_time_s - max(self._last_gps_pos_s, self._last_gps_vel_s)
                > self._params.noaid_timeout_s):
            self._gps_aided = False
            self._fake_hold_ne_m = self._lin[LIN_POS][:2].copy()

    def _fuse_fake_position(self) -> None:
        """Without GPS, hold the horizontal position loosely where it was: it bounds the
        velocity and tilt uncertainty instead of letting them grow without limit."""
        self._last_fake_s = self._ekf_time_s
        innov = self._fake_hold_ne_m - self._lin[LIN_POS][:2]
        r = np.full(2, self._params.noaid_noise_m ** 2)
        self._inject(self._cov.fuse_direct(_IDX_POS_NE, innov, r))

    # ------------------------------------------------------------------ outputs
    def output(self) -> EstimatorOutput:
        """The estimate at the newest IMU sample (before alignment: identity attitude, zeros,
        ``flags.aligned`` False)."""
        lin = self._lin
        out = self._out
        d = self._cov.diag
        return EstimatorOutput(
            time_s=self._time_s if self._time_s is not None else float("nan"),
            pos_ned_m=out.pos_ned_m.copy(),
            vel_ned_mps=out.vel_ned_mps.copy(),
            q_wxyz=out.q.copy(),
            rates_frd_radps=np.array(self._last_rate_frd_radps),
            accel_bias_frd_mps2=lin[LIN_ABIAS].copy(),
            gyro_bias_frd_radps=lin[LIN_GBIAS].copy(),
            baro_bias_m=float(lin[LIN_BBIAS]),
            covariance_diag=d,
            flags=EstimatorFlags(self._aligned, self._aligned and self._gps_aided,
                                 all(self._convergence(d))),
        )

    def control_state(self) -> tuple[tuple, tuple, tuple, tuple]:
        """(pos_ned_m, vel_ned_mps, q_wxyz, rates_frd_radps) of ``output()`` as tuples: what
        the controllers read at every IMU sample, without building the whole output."""
        vp = self._out.vel_pos_t
        return (vp[3:], vp[:3], self._out.q_t,
                self._last_rate_frd_radps)

    def ekf_state(self) -> tuple[float | None, np.ndarray, np.ndarray]:
        """(time, q_wxyz, [vel_ned, pos_ned, gyro_bias, accel_bias, baro_bias]) of the EKF at
        the fusion horizon — for logging and tests; controllers want ``output()``."""
        return self._ekf_time_s, self._q.copy(), self._lin.copy()

    def _convergence(self, d: np.ndarray) -> tuple[bool, bool, bool]:
        """(attitude, velocity, position) converged: aligned, 1σ of every axis below its
        threshold, and — for velocity and position — GPS aided. Tilt and heading have their
        own thresholds: a vehicle standing still slowly loses heading certainty between
        magnetometer fusions, which must not un-converge it (PX4 likewise checks tilt tightly
        and heading loosely before arming)."""
        p = self._params
        aided = self._aligned and self._gps_aided
        att = d[ATT]
        return (self._aligned and max(float(att[0]), float(att[1])) < p.conv_att_rad ** 2
                and float(att[2]) < p.conv_yaw_rad ** 2,
                aided and float(d[VEL].max()) < p.conv_vel_mps ** 2,
                aided and float(d[POS].max()) < p.conv_pos_m ** 2)

    def status(self) -> EkfStatus:
        d = self._cov.diag
        att_ok, vel_ok, pos_ok = self._convergence(d)
        return EkfStatus(
            time_s=self._time_s if self._time_s is not None else float("nan"),
            ekf_time_s=self._ekf_time_s if self._ekf_time_s is not None else float("nan"),
            aligned=self._aligned,
            gps_aided=self._aligned and self._gps_aided,
            attitude_converged=att_ok,
            velocity_converged=vel_ok,
            position_converged=pos_ok,
            converged=att_ok and vel_ok and pos_ok,
            test_ratios=TestRatios(**self._ratios),
            counters=self._counters.copy(),
            covariance_diag=d,
        )
