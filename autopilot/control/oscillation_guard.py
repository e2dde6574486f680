"""Rate-loop oscillation guard: the P and D gains come down on a frame that oscillates.

The rate gains are angular accelerations, turned into torque by the *configured* airframe's
inertia; on a frame with more control authority per inertia (a 250-class racer flown on a
450's configuration has 5–12× more) the same gains are that much higher and the loop
oscillates at a few samples per period. ArduPilot meets this with a slew-rate limit on each
rate PID (ATC_RAT_*_SMAX: the P+D gain is reduced while the output slews faster than allowed,
to no less than a tenth); this is the same idea in our units:

* per axis, the high-frequency part of the rate loop's output (the output less its 25 Hz
  low-pass) is rectified and low-passed (τ = 0.3 s): the oscillation's amplitude, rad/s²;
* above QS_OSC_AMP × the configured airframe's largest angular acceleration on that axis the
  axis's gain scale falls at QS_OSC_DROP per second (proportionally), to QS_OSC_MIN at least;
* below a quarter of it the scale recovers with a time constant of QS_OSC_REC_T, but only up
  to a ceiling: each time an axis starts ringing its ceiling becomes half the scale it rang
  at, so the gain settles below where the loop rings instead of finding the edge again and
  again (each bout saturates the mixer and costs thrust).

In the air only (on the ground the integrators and outputs are held anyway). Pure: outputs
and dt passed in; ``scales`` is what the cascade multiplies the P and D gains by.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from quadsitl.airframe import Airframe
from quadsitl.paramspec import param

HF_CUTOFF_HZ = 25.0       # an unstable rate loop rings near the sample rate; manoeuvres and
                          # a tumbling frame (a lost rotor) are slower
AMP_TAU_S = 0.3           # the rectified high-frequency output's low-pass: a step's transient
                          # (≈ 6 ms) averages away, a ringing loop does not
QUANTUM = 0.02            # scales move in steps of 2 % (the compiled loop reloads its gains)
CEILING = 0.5             # a ringing axis's gain never recovers past half where it rang


@dataclass(frozen=True)
class OscillationGuardParams:
    amp_frac: float = param("QS_OSC_AMP", 0.3, 0.0, 1.0, "",
                            "rate-loop output oscillation, × the axis's largest angular "
                            "acceleration, above which its P and D come down (0 = off)")
    drop_per_s: float = param("QS_OSC_DROP", 4.0, 0.1, 50.0, "1/s",
                              "how fast the gain scale falls while oscillating (relative)")
    min_scale: float = param("QS_OSC_MIN", 0.05, 0.01, 1.0, "",
                             "lowest gain scale (ArduPilot's SMAX stops at 0.1)")
    recover_s: float = param("QS_OSC_REC_T", 20.0, 1.0, 600.0, "s",
                             "time constant of the gain's return once the oscillation is gone")


@dataclass(frozen=True, slots=True)
class OscillationGuardStatus:
    scales: tuple          # per axis (roll, pitch, yaw): × P and D
    amplitude_radps2: tuple


class OscillationGuard:
    def __init__(self, max_ang_acc_radps2, params: OscillationGuardParams | None = None):
        """``max_ang_acc_radps2``: the configured airframe's largest angular acceleration per
        FRD axis (all rotors at their limits), the scale of the amplitude threshold."""
        self.params = params if params is not None else OscillationGuardParams()
        self._max = tuple(float(a) for a in max_ang_acc_radps2)
        self.reset()

    def reset(self) -> None:
        self.frozen = False     # True: scales held (a rotor failure, say)
        self._lp = [0.0, 0.0, 0.0]
        self._amp = [0.0, 0.0, 0.0]
        self._scale = [1.0, 1.0, 1.0]
        self._ceiling = [1.0, 1.0, 1.0]
        self._ringing = [False, False, False]
        self._dt_s = 0.0
        self.scales = (1.0, 1.0, 1.0)

    def status(self) -> OscillationGuardStatus:
        return OscillationGuardStatus(self.scales, tuple(self._amp))

    def update(self, out_frd_radps2, dt_s: float, in_air: bool) -> bool:
        """One sample of the rate loop's output; True if ``scales`` changed."""
        p = self.params
        if not in_air or self.frozen or not dt_s > 0.0 or p.amp_frac <= 0.0:
            return False
        if dt_s != self._dt_s:     # the filters' coefficients, once per sample interval
            self._dt_s = dt_s
            self._a_lp = dt_s / (dt_s + 1.0 / (2.0 * math.pi * HF_CUTOFF_HZ))
            self._a_amp = dt_s / (dt_s + AMP_TAU_S)
        a_lp, a_amp, lp, amp = self._a_lp, self._a_amp, self._lp, self._amp
        busy = False
        for i in (0, 1, 2):
            o = out_frd_radps2[i]
            if o - o != 0.0:          # NaN or inf
                continue
            lp[i] += a_lp * (o - lp[i])
            amp[i] += a_amp * (abs(o - lp[i]) - amp[i])
            if (amp[i] > 0.25 * p.amp_frac * self._max[i] or self._ringing[i]
                    or self._scale[i] < self._ceiling[i]):
                busy = True
        if not busy:                  # all quiet at full (or ceiling) gain: nothing to move
            return False
        for i in (0, 1, 2):
            limit = p.amp_frac * self._max[i]
            s = self._scale[i]
            if amp[i] > limit:
                if not self._ringing[i]:
                    self._ringing[i] = True
                    self._ceiling[i] = max(p.min_scale, min(self._ceiling[i], CEILING * s))
                s = max(p.min_scale, s * (1.0 - min(0.5, p.drop_per_s * dt_s)))
            elif amp[i] < 0.25 * limit:
                self._ringing[i] = False
                top = self._ceiling[i]
                if s < top:
                    s = min(top, s + (top - s) * dt_s / p.recover_s + 1e-4 * dt_s)
            self._scale[i] = s
        quantised = tuple(q if abs(s - q) < QUANTUM else s
                          for s, q in zip(self._scale, self.scales))
        if quantised != self.scales:
            self.scales = quantised
            return True
        return False


def max_angular_acceleration_radps2(airframe: Airframe) -> tuple[float, float, float]:
    """The largest angular acceleration per FRD axis of a (configured) airframe: the rotors on
    one side at full thrust, the others off (roll, pitch), or one spin direction at full speed
    (yaw), over the inertia."""
    t_max = airframe.max_rotor_thrust_n
    q_max = airframe.rotor.drag_coeff_nmprs2 * airframe.rotor.max_speed_radps ** 2
    rotors = airframe.rotors
    jx, jy, jz = airframe.inertia_diag_kgm2
    roll = t_max * sum(abs(r.y_m) for r in rotors) / 2.0 / jx
    pitch = t_max * sum(abs(r.x_m) for r in rotors) / 2.0 / jy
    yaw = q_max * len(rotors) / 2.0 / jz
    return roll, pitch, yaw
