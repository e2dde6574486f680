"""PX4-structured body-rate PID (PX4 ``RateControl``), output in physical units.

``α_sp = K·(P·e + I∫e − D·ω̇) + FF·ω_sp`` per FRD axis, e = ω_sp − ω, with K = MC_*RATE_K. The
output is an angular-acceleration setpoint in rad/s²; the cascade multiplies it by the airframe
inertia to get the torque the mixer allocates, so these gains are airframe independent (PX4's
MC_*RATE_P/I/D of the same names produce normalised torque instead; the structure is the same,
the numbers are not). The D term acts on the measured rate only (no setpoint kick): ω̇ is the
finite difference of the gyro low-passed at IMU_DGYRO_CUTOFF (0 = unfiltered).

Integrator (as PX4): I gain reduced with large errors (factor 1 − (e / 400 °/s)²), clamped to
MC_RR/PR/YR_INT_LIM, frozen per axis and direction while the mixer reports that axis saturated
in the direction the error would push it (``sat_pos`` / ``sat_neg`` from the previous allocation),
reset to zero and frozen while ``landed``. A non-finite rate or setpoint sample is rejected: the
last valid output is held and ``valid=False``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from quadsitl.paramspec import param

from ._fmath import ZERO3, vec3

_isfinite = math.isfinite
_I_FACTOR_RATE_RADPS = math.radians(400.0)
_NO_SAT = (False, False, False)


@dataclass(frozen=True)
class RateControlParams:
    rollrate_p: float = param("MC_ROLLRATE_P", 20.0, 0.0, 200.0, "1/s",
                              "roll rate P: rad/s² per rad/s of error")
    rollrate_i: float = param("MC_ROLLRATE_I", 20.0, 0.0, 500.0, "1/s²",
                              "roll rate I: rad/s² per rad of integrated error")
    rollrate_d: float = param("MC_ROLLRATE_D", 0.4, 0.0, 5.0, "",
                              "roll rate D: rad/s² per rad/s² of measured angular acceleration")
    rollrate_ff: float = param("MC_ROLLRATE_FF", 0.0, 0.0, 100.0, "1/s",
                               "roll rate feed-forward: rad/s² per rad/s of setpoint")
    rollrate_k: float = param("MC_ROLLRATE_K", 1.0, 0.01, 5.0, "",
                              "roll rate overall gain, scales P, I and D")
    rr_int_lim: float = param("MC_RR_INT_LIM", 30.0, 0.0, 500.0, "rad/s²",
                              "roll rate integrator limit")
    pitchrate_p: float = param("MC_PITCHRATE_P", 20.0, 0.0, 200.0, "1/s",
                               "pitch rate P: rad/s² per rad/s of error")
    pitchrate_i: float = param("MC_PITCHRATE_I", 20.0, 0.0, 500.0, "1/s²",
                               "pitch rate I: rad/s² per rad of integrated error")
    pitchrate_d: float = param("MC_PITCHRATE_D", 0.4, 0.0, 5.0, "",
                               "pitch rate D: rad/s² per rad/s² of measured angular acceleration")
    pitchrate_ff: float = param("MC_PITCHRATE_FF", 0.0, 0.0, 100.0, "1/s",
                                "pitch rate feed-forward: rad/s² per rad/s of setpoint")
    pitchrate_k: float = param("MC_PITCHRATE_K", 1.0, 0.01, 5.0, "",
                               "pitch rate overall gain, scales P, I and D")
    pr_int_lim: float = param("MC_PR_INT_LIM", 30.0, 0.0, 500.0, "rad/s²",
                              "pitch rate integrator limit")
    yawrate_p: float = param("MC_YAWRATE_P", 8.0, 0.0, 200.0, "1/s",
                             "yaw rate P: rad/s² per rad/s of error")
    yawrate_i: float = param("MC_YAWRATE_I", 5.0, 0.0, 500.0, "1/s²",
                             "yaw rate I: rad/s² per rad of integrated error")
    yawrate_d: float = param("MC_YAWRATE_D", 0.0, 0.0, 5.0, "",
                             "yaw rate D: rad/s² per rad/s² of measured angular acceleration")
    yawrate_ff: float = param("MC_YAWRATE_FF", 0.0, 0.0, 100.0, "1/s",
                              "yaw rate feed-forward: rad/s² per rad/s of setpoint")
    yawrate_k: float = param("MC_YAWRATE_K", 1.0, 0.01, 5.0, "",
                             "yaw rate overall gain, scales P, I and D")
    yr_int_lim: float = param("MC_YR_INT_LIM", 5.0, 0.0, 500.0, "rad/s²",
                              "yaw rate integrator limit")
    dgyro_cutoff_hz: float = param("IMU_DGYRO_CUTOFF", 30.0, 0.0, 1000.0, "Hz",
                                   "low-pass cutoff of the differentiated gyro for D (0 = off)")


@dataclass(slots=True)
class RateControlStatus:
    valid: bool                     # sample accepted (False: last output held)
    ang_acc_sp_frd_radps2: tuple    # output: angular-acceleration setpoint
    rate_err_frd_radps: tuple
    rate_int_frd_radps2: tuple      # integrator state (already in rad/s², K·I included)
    ang_acc_frd_radps2: tuple       # filtered measured angular acceleration used by D


class RateControl:
    def __init__(self, params: RateControlParams | None = None):
        self.params = params if params is not None else RateControlParams()
        self.reset()

    @property
    def params(self) -> RateControlParams:
        return self._p

    @params.setter
    def params(self, p: RateControlParams) -> None:
        self._p = p
        self._ki = (p.rollrate_k * p.rollrate_i, p.pitchrate_k * p.pitchrate_i,
                    p.yawrate_k * p.yawrate_i)
        self._set_pd(getattr(self, "_pd_scale", (1.0, 1.0, 1.0)))
        self._kff = (p.rollrate_ff, p.pitchrate_ff, p.yawrate_ff)
        self._ilim = (p.rr_int_lim, p.pr_int_lim, p.yr_int_lim)
        self._alpha_cache = (None, 1.0)

    def _set_pd(self, scale) -> None:
        p = self._p
        self._pd_scale = tuple(scale)
        sx, sy, sz = scale
        self._kp = (sx * p.rollrate_k * p.rollrate_p, sy * p.pitchrate_k * p.pitchrate_p,
                    sz * p.yawrate_k * p.yawrate_p)
        self._kd = (sx * p.rollrate_k * p.rollrate_d, sy * p.pitchrate_k * p.pitchrate_d,
                    sz * p.yawrate_k * p.yawrate_d)

    def set_gain_scale(self, scale_frd) -> None:
        """Multiply each axis's P and D (not I or FF) by ``scale_frd`` (the oscillation
        guard's), until the next call; 1 = the parameters' gains."""
        self._set_pd(scale_frd)

    @property
    def gain_scale(self) -> tuple:
        return self._pd_scale

    def reset(self) -> None:
        self._int = [0.0, 0.0, 0.0]
        self._rate_prev = None
        self._acc = ZERO3
        self._status = RateControlStatus(True, ZERO3, ZERO3, ZERO3, ZERO3)

    def reset_integral(self) -> None:
        self._int = [0.0, 0.0, 0.0]

    def status(self) -> RateControlStatus:
        return self._status

    def adopt(self, st: RateControlStatus, integ: list, rates: tuple) -> None:
        """Take the result of an ``update`` computed elsewhere (inner_loop_kernel): its
        status, integrator state and the rate sample it differentiated."""
        self._int = integ
        self._rate_prev = rates
        self._acc = st.ang_acc_frd_radps2
        self._status = st

    def update(self, rates_frd_radps, rates_sp_frd_radps, dt_s: float, landed: bool = False,
               sat_pos=_NO_SAT, sat_neg=_NO_SAT) -> RateControlStatus:
        """One step; ``sat_pos[i]`` / ``sat_neg[i]``: the allocator could not deliver more
        positive / negative torque about axis i last time (freezes that integrator direction)."""
        wx, wy, wz = rates = vec3(rates_frd_radps)
        sx, sy, sz = vec3(rates_sp_frd_radps)
        isf = _isfinite
        if not (isf(wx) and isf(wy) and isf(wz) and isf(sx) and isf(sy) and isf(sz)):
            st = self._status
            if not (isf(wx) and isf(wy) and isf(wz)):
                self._rate_prev = None  # restart differentiation on the next good sample
            st = self._status = RateControlStatus(False, st.ang_acc_sp_frd_radps2, ZERO3,
                                                  tuple(self._int), self._acc)
            return st
        dt_ok = isf(dt_s) and dt_s > 0.0
        # D: differentiated, low-passed gyro
        ax, ay, az = self._acc
        prev = self._rate_prev
        if prev is not None and dt_ok:
            cache = self._alpha_cache
            if cache[0] != dt_s:
                fc = self._p.dgyro_cutoff_hz
                alpha = 1.0 if fc <= 0.0 else dt_s / (dt_s + 1.0 / (2.0 * math.pi * fc))
                cache = self._alpha_cache = (dt_s, alpha)
            alpha = cache[1]
            inv_dt = 1.0 / dt_s
            ax += alpha * ((wx - prev[0]) * inv_dt - ax)
            ay += alpha * ((wy - prev[1]) * inv_dt - ay)
            az += alpha * ((wz - prev[2]) * inv_dt - az)
            self._acc = (ax, ay, az)
        self._rate_prev = rates
        ex, ey, ez = sx - wx, sy - wy, sz - wz
        kp, kd, kff = self._kp, self._kd, self._kff
        integ = self._int
        ox = kp[0] * ex + integ[0] - kd[0] * ax + kff[0] * sx
        oy = kp[1] * ey + integ[1] - kd[1] * ay + kff[1] * sy
        oz = kp[2] * ez + integ[2] - kd[2] * az + kff[2] * sz
        if not (isf(ox) and isf(oy) and isf(oz)):
            st = self._status
            st = self._status = RateControlStatus(False, st.ang_acc_sp_frd_radps2, ZERO3,
                                                  tuple(integ), self._acc)
            return st
        if landed:
            integ[0] = integ[1] = integ[2] = 0.0
        elif dt_ok:
            ki, lim = self._ki, self._ilim
            for i, e in ((0, ex), (1, ey), (2, ez)):
                if sat_pos[i] and e > 0.0:
                    e = 0.0
                if sat_neg[i] and e < 0.0:
                    e = 0.0
                f = e / _I_FACTOR_RATE_RADPS
                f = 1.0 - f * f
                if f < 0.0:
                    f = 0.0
                v = integ[i] + f * ki[i] * e * dt_s
                li = lim[i]
                integ[i] = -li if v < -li else (li if v > li else v)
        st = self._status = RateControlStatus(True, (ox, oy, oz), (ex, ey, ez), tuple(integ),
                                              (ax, ay, az))
        return st
