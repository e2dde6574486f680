"""Incremental (velocity-form) PID of the predictive-PID paper, for any channel.

The predictive-PID paper writes the pitch law as

    Δu(k) = K_p·[e(k) − e(k−1)] + K_i·e(k) + K_d·[e(k) − 2e(k−1) + e(k−2)],   u(k) = u(k−1) + Δu(k)

with per-sample gains. Here the gains are the continuous ones (as in a Simulink PID block, which
is where the paper's K_p = 1.2, K_i = 0.5, K_d = 0.1 come from) and the increment is scaled by the
sample time of each call:

    Δu(k) = kp·[e(k) − e(k−1)] + ki·dt(k)·e(k) + kd·[s(k) − s(k−1)],  s(k) = (e(k) − e(k−1))/dt(k)

so that the paper's per-sample gains are ki·dt and kd/dt at a constant dt, and the law is the
exact first difference of the positional discrete PID ``u = kp·e + ki·Σe·dt + kd·Δe/dt`` at *any*
(even varying) dt — the same gains mean the same controller at 250 Hz and at 50 Hz, and a unit
test shows the two forms give the same output sequence on the same plant.

Options:
- derivative on the measurement (``d_on_meas``): s(k) = −ẏ(k), from a measured derivative when the
  caller passes one (a gyro rate, a vertical speed), else −Δy/dt; no derivative kick on a
  setpoint step;
- output limits [out_min, out_max] and an output-rate limit (units/s, 0 = none).

Anti-windup: the state *is* the output. When the output is clamped the increment is clamped with
it, so nothing accumulates beyond the limit: the moment the error reverses, the output leaves the
limit (no unwinding delay). The caller may also pass ``sat_hi`` / ``sat_lo`` when a downstream
stage (the mixer) could not deliver more / less than the current output: increments in that
direction are dropped. ``landed=True`` freezes the integral term (ki·dt·e is not added); P and
D increments continue. A non-finite setpoint, measurement, derivative or dt never reaches the
output: the last output is held, the history is not advanced, and ``valid=False``.

``bumpless_init(u)`` sets the output (e.g. to the output of the controller being switched from)
and restarts the error history at the next sample, so the first increment is ki·dt·e alone: the
output is continuous across a controller switch. ``reset()`` is a cold start from rest (zero
output, zero error history), the textbook initial condition.

``increment()`` computes the raw Δu and advances the history without touching the output, for
composites (the predictive-PID paper's) that apply one of several controllers' increments to a
shared output.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from quadsitl.paramspec import param

_isfinite = math.isfinite
_INF = math.inf


@dataclass(frozen=True)
class IncrementalPidParams:
    """Defaults are the predictive-PID paper's pitch gains, taken as continuous gains. These names
    are for a stand-alone instance; the composite controller declares its own per-channel gains."""
    kp: float = param("QS_IPID_KP", 1.2, 0.0, 1000.0, "u/e",
                      "proportional gain: output units per unit of error")
    ki: float = param("QS_IPID_KI", 0.5, 0.0, 1000.0, "u/(e·s)",
                      "integral gain: output units per unit of error per second")
    kd: float = param("QS_IPID_KD", 0.1, 0.0, 1000.0, "u·s/e",
                      "derivative gain: output units per unit of error rate")
    out_min: float = param("QS_IPID_OMIN", -1e9, -1e9, 1e9, "u", "lower output limit")
    out_max: float = param("QS_IPID_OMAX", 1e9, -1e9, 1e9, "u", "upper output limit")
    rate_max: float = param("QS_IPID_RMAX", 0.0, 0.0, 1e9, "u/s",
                            "output rate limit (0 = none)")
    d_on_meas: int = param("QS_IPID_DMEAS", 0, 0, 1, "",
                           "1: derivative of −measurement (no setpoint kick); 0: of the error",
                           is_int=True)


@dataclass(slots=True)
class IncrementalPidStatus:
    valid: bool          # sample accepted (False: output held)
    u: float             # output after this call
    du: float            # applied increment (after limits)
    du_raw: float        # increment before limits
    du_p: float
    du_i: float
    du_d: float
    error: float
    clamped: bool        # an output or rate limit (or sat flag) cut the increment


class IncrementalPid:
    def __init__(self, params: IncrementalPidParams | None = None):
        self.params = params if params is not None else IncrementalPidParams()
        self.reset()

    @property
    def params(self) -> IncrementalPidParams:
        return self._p

    @params.setter
    def params(self, p: IncrementalPidParams) -> None:
        if p.out_min > p.out_max:
            raise ValueError(f"out_min {p.out_min} > out_max {p.out_max}")
        self._p = p

    # -- state ---------------------------------------------------------------------------------
    def reset(self) -> None:
        """Cold start: u = 0, e(k−1) = e(k−2) = 0 (a setpoint step kicks P and D, as the paper)."""
        self._u = 0.0
        self._e1 = 0.0       # e(k−1)
        self._s1 = 0.0       # derivative signal s(k−1)
        self._y1 = math.nan  # y(k−1), for D on measurement without a measured derivative
        self._primed = True
        self._status = IncrementalPidStatus(True, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False)

    def bumpless_init(self, u: float) -> None:
        """Take over at output ``u``; the history restarts at the next sample (no kick)."""
        if _isfinite(u):
            self._u = min(self._p.out_max, max(self._p.out_min, float(u)))
        self._primed = False
        self._y1 = math.nan

    @property
    def output(self) -> float:
        return self._u

    def status(self) -> IncrementalPidStatus:
        return self._status

    # -- law -----------------------------------------------------------------------------------
    def increment(self, setpoint: float, measurement: float, dt_s: float,
                  measurement_rate: float | None = None, landed: bool = False):
        """(Δu_p, Δu_i, Δu_d, e), advancing the error history; None for a rejected sample."""
        e = setpoint - measurement
        if not (_isfinite(e) and _isfinite(dt_s) and dt_s > 0.0):
            return None
        p = self._p
        if measurement_rate is not None and not _isfinite(measurement_rate):
            return None
        if p.d_on_meas:
            if measurement_rate is not None:
                s = -measurement_rate
            elif _isfinite(self._y1):
                s = -(measurement - self._y1) / dt_s
            else:
                s = self._s1
        if not self._primed:
            # first sample after a bumpless init: no P or D step
            self._e1 = e
            if not p.d_on_meas:
                s = 0.0
            self._s1 = s
            self._primed = True
        elif not p.d_on_meas:
            s = (e - self._e1) / dt_s
        du_p = p.kp * (e - self._e1)
        du_i = 0.0 if landed else p.ki * dt_s * e
        du_d = p.kd * (s - self._s1)
        self._e1 = e
        self._s1 = s
        self._y1 = measurement
        return du_p, du_i, du_d, e

    def apply(self, du: float, dt_s: float, sat_hi: bool = False, sat_lo: bool = False):
        """Add ``du`` to the output under the rate and output limits; (u, du_applied, clamped)."""
        p = self._p
        d = du
        clamped = False
        if p.rate_max > 0.0:
            lim = p.rate_max * dt_s
            if d < -lim or d > lim:
                d = -lim if d < 0.0 else lim
                clamped = True
        if (sat_hi and d > 0.0) or (sat_lo and d < 0.0):
            d = 0.0
            clamped = True
        u0 = self._u
        u = u0 + d
        if u < p.out_min or u > p.out_max:
            u = p.out_min if u < p.out_min else p.out_max
            clamped = True
        self._u = u
        return u, u - u0, clamped

    def update(self, setpoint: float, measurement: float, dt_s: float,
               measurement_rate: float | None = None, landed: bool = False,
               sat_hi: bool = False, sat_lo: bool = False) -> float:
        """One sample: the new output. ``measurement_rate`` is used by D on measurement."""
        inc = self.increment(setpoint, measurement, dt_s, measurement_rate, landed)
        if inc is None:
            st = self._status
            self._status = IncrementalPidStatus(False, self._u, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                st.error, False)
            return self._u
        du_p, du_i, du_d, e = inc
        raw = du_p + du_i + du_d
        u, du, clamped = self.apply(raw, dt_s, sat_hi, sat_lo)
        self._status = IncrementalPidStatus(True, u, du, raw, du_p, du_i, du_d, e, clamped)
        return u
