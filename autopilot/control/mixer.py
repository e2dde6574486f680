"""Control allocation for the airframe's rotors (PX4 ``ControlAllocationSequentialDesaturation``).

Effectiveness of rotor i (position r_i = (x_i, y_i) in FRD, spin sign s_i, +1 for CCW) on the
collective thrust F (N, positive up), and body torque τ (N·m, FRD), per newton of its thrust T_i:

    F  += T_i                       (all rotors push along −z_body)
    τx += −y_i · T_i                (r × (0, 0, −T))
    τy += +x_i · T_i
    τz += s_i · (d/b) · T_i         (drag torque Q = d·ω² = (d/b)·T, reaction +z for CCW rotors)

The allocation is the pseudo-inverse of that matrix. Saturation handling is PX4's sequential
desaturation in thrust space with rotor thrust bounds [0, b·ω_max²]:

- MC_AIRMODE = 0 (default, PX4's "airmode disabled"): mix thrust + roll + pitch; shift the
  collective *down only* until no rotor exceeds its maximum; reduce roll, then pitch, if rotors are
  still out of range; add yaw, reduce yaw (with 15 % headroom above the maximum as PX4), shift
  the collective down again, and (beyond PX4) reduce yaw once more within the true bounds so that
  the final clip does not cost roll/pitch. Roll/pitch authority therefore beats collective
  thrust, which beats yaw, and yaw is the first demand to be cut.
- MC_AIRMODE = 1 (roll/pitch airmode): the collective may also be raised to keep roll/pitch.

Rotor thrust → motor command: the inverse of PX4's thrust model with THR_MDL_FAC = f,
T / T_max = f·c² + (1−f)·c, so c = 2t / ((1−f) + sqrt((1−f)² + 4·f·t)) for t = T / T_max
(quadsitl.airframe.command_for_thrust_fraction). The default f = 1 is ``cmd = sqrt(T / T_max)``,
computed as before: the default airframe's simulator maps the command linearly to rotor speed,
ω = cmd·ω_max, and thrust is b·ω². Set THR_MDL_FAC to the airframe's
``rotor.thrust_model_factor`` (``MixerParams.for_airframe``) for a frame whose thrust curve
differs. The status reports, per torque axis, whether the delivered torque fell short of the
demand in the positive or negative direction (PX4's unallocated torque), for the rate
controller's anti-windup. Disarmed → all zeros; a non-finite demand → all zeros and
``valid=False``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from quadsitl.airframe import Airframe, command_for_thrust_fraction
from quadsitl.paramspec import param

_isfinite = math.isfinite
_YAW_HEADROOM = 0.15   # PX4 mixYaw(): yaw may push 15 % of the range above the maximum first
_TOL = 1e-6            # N or N·m of unallocated demand that counts as saturation


@dataclass(frozen=True)
class MixerParams:
    airmode: int = param("MC_AIRMODE", 0, 0, 1, "",
                         "0: never raise thrust to keep attitude authority; 1: roll/pitch airmode",
                         is_int=True)
    thrust_model_factor: float = param("THR_MDL_FAC", 1.0, 0.0, 1.0, "",
                                       "thrust model: T/T_max = f·c² + (1−f)·c for motor command "
                                       "c (1: thrust quadratic in c, 0: linear)")

    @classmethod
    def for_airframe(cls, airframe: Airframe, **changes) -> "MixerParams":
        """Defaults with THR_MDL_FAC = the airframe's ``rotor.thrust_model_factor``."""
        return replace(cls(thrust_model_factor=airframe.rotor.thrust_model_factor), **changes)


@dataclass(slots=True)
class MixerStatus:
    valid: bool                      # demand finite (False: zeros out)
    armed: bool
    motor_cmd: tuple                 # [0, 1] per rotor, airframe (PX4) order
    rotor_thrust_n: tuple            # allocated thrust per rotor
    thrust_sp_n: float               # demand
    torque_sp_frd_nm: tuple
    thrust_n: float                  # what the allocated rotor thrusts deliver
    torque_frd_nm: tuple
    sat_pos: tuple                   # per torque axis: less positive torque than demanded
    sat_neg: tuple                   # per torque axis: less negative torque than demanded
    thrust_sat_hi: bool              # less collective thrust than demanded
    thrust_sat_lo: bool              # more collective thrust than demanded


def effectiveness_matrix(airframe: Airframe) -> np.ndarray:
    """4×n matrix: rows collective thrust (N, up), τx, τy, τz (N·m, FRD) per N of rotor thrust."""
    k = airframe.rotor.drag_coeff_nmprs2 / airframe.rotor.thrust_coeff_nprs2
    return np.array([[1.0 for _ in airframe.rotors],
                     [-r.y_m for r in airframe.rotors],
                     [r.x_m for r in airframe.rotors],
                     [r.spin_sign * k for r in airframe.rotors]])


class Mixer:
    def __init__(self, airframe: Airframe, params: MixerParams | None = None):
        self.params = params if params is not None else MixerParams()
        self._b_healthy = effectiveness_matrix(airframe)
        self._n = len(airframe.rotors)
        self._t_max = airframe.max_rotor_thrust_n
        self.failed_rotor: int | None = None
        self._allocate(self._b_healthy, yaw=True)
        self.reset()

    def _allocate(self, b: np.ndarray, yaw: bool) -> None:
        self._b = b
        if yaw:
            self._m = np.linalg.pinv(b)
        else:   # collective, roll and pitch only: the yaw column is zero
            self._m = np.hstack([np.linalg.pinv(b[:3]), np.zeros((self._n, 1))])
        self._brows = tuple(tuple(float(v) for v in row) for row in self._b)
        cols = tuple(tuple(float(v) for v in self._m[:, j]) for j in range(4))
        self._col_thr, self._col_roll, self._col_pitch, self._col_yaw = cols
        # PX4 skips rotors with weak effectiveness (< 0.2 in normalised units) when computing a
        # desaturation gain; here relative to the column's largest entry.
        self._thresh = tuple(max(0.2 * max(abs(v) for v in c), 1e-12) for c in cols)

    def set_failed_rotor(self, index: int | None) -> None:
        """Allocate without rotor ``index`` (0-based) and without yaw, or all rotors again
        (None). Three rotors cannot hold a quad's yaw torque balance; giving up yaw keeps
        collective thrust, roll and pitch (Mueller & D'Andrea's reduced-attitude idea)."""
        self.failed_rotor = index
        if index is None:
            self._allocate(self._b_healthy, yaw=True)
            return
        b = self._b_healthy.copy()
        b[:, index] = 0.0
        self._allocate(b, yaw=False)

    @property
    def effectiveness(self) -> np.ndarray:
        return self._b_healthy.copy()

    @property
    def allocation(self) -> np.ndarray:
        """n×4 pseudo-inverse: rotor thrusts (N) per unit of [F, τx, τy, τz]."""
        return self._m.copy()

    @property
    def max_rotor_thrust_n(self) -> float:
        return self._t_max

    def thrust_to_command(self, rotor_thrust_n: float) -> float:
        """Motor command in [0, 1] for a rotor thrust (N): the thrust model inverted at T / T_max
        (sqrt(T / T_max) for THR_MDL_FAC = 1), clipped."""
        t = rotor_thrust_n / self._t_max
        if self._quadratic:
            return 0.0 if not t > 0.0 else (1.0 if t >= 1.0 else math.sqrt(t))
        return command_for_thrust_fraction(t, self._fac)

    def _commands(self, act, inv: float) -> tuple:
        """Commands of thrusts already clipped to [0, T_max], THR_MDL_FAC < 1."""
        a, a2, f4 = self._fac_a, self._fac_a * self._fac_a, 4.0 * self._fac
        return tuple(0.0 if not t > 0.0 else (1.0 if t >= 1.0 else
                                              2.0 * t / (a + math.sqrt(a2 + f4 * t)))
                     for t in (x * inv for x in act))

    def reset(self) -> None:
        z = (0.0,) * self._n
        f3 = (False, False, False)
        self._status = MixerStatus(True, False, z, z, 0.0, (0.0, 0.0, 0.0), 0.0, (0.0, 0.0, 0.0),
                                   f3, f3, False, False)

    def status(self) -> MixerStatus:
        return self._status

    def adopt(self, st: MixerStatus) -> None:
        """Take the result of an ``update`` computed elsewhere (inner_loop_kernel).

        The kernel's commands are sqrt(T / T_max), THR_MDL_FAC = 1; for another factor they are
        recomputed here from its rotor thrusts, in ``st`` itself (the caller returns that
        object)."""
        if not self._quadratic:
            st.motor_cmd = self._commands(st.rotor_thrust_n, 1.0 / self._t_max)
        self._status = st

    # -- PX4 desaturation primitives -------------------------------------------------------------
    def _gain(self, act, vec, thresh, hi):
        kmin = kmax = 0.0
        for a, v in zip(act, vec):
            if abs(v) < thresh:
                continue
            if a < 0.0:
                k = -a / v
                if k < kmin:
                    kmin = k
                if k > kmax:
                    kmax = k
            if a > hi:
                k = (hi - a) / v
                if k < kmin:
                    kmin = k
                if k > kmax:
                    kmax = k
        return kmin + kmax

    def _desaturate(self, act, vec, thresh, hi, reduce_only=False):
        if min(act) >= 0.0 and max(act) <= hi:
            return act
        g = self._gain(act, vec, thresh, hi)
        if reduce_only and g > 0.0:
            return act
        if g != 0.0:
            act = [a + g * v for a, v in zip(act, vec)]
        g = 0.5 * self._gain(act, vec, thresh, hi)
        if reduce_only and g > 0.0:
            return act
        if g != 0.0:
            act = [a + g * v for a, v in zip(act, vec)]
        return act

    def update(self, thrust_n: float, torque_frd_nm, armed: bool = True) -> MixerStatus:
        """Allocate collective ``thrust_n`` (N, up) and ``torque_frd_nm`` (N·m) to the rotors."""
        tx, ty, tz = torque_frd_nm
        tx, ty, tz, f = float(tx), float(ty), float(tz), float(thrust_n)
        n = self._n
        zeros = (0.0,) * n
        f3 = (False, False, False)
        if not (_isfinite(f) and _isfinite(tx) and _isfinite(ty) and _isfinite(tz)):
            st = self._status = MixerStatus(False, armed, zeros, zeros, f, (tx, ty, tz), 0.0,
                                            (0.0, 0.0, 0.0), f3, f3, False, False)
            return st
        if not armed:
            st = self._status = MixerStatus(True, False, zeros, zeros, f, (tx, ty, tz), 0.0,
                                            (0.0, 0.0, 0.0), f3, f3, False, False)
            return st
        hi = self._t_max
        ct, cr, cp, cy = self._col_thr, self._col_roll, self._col_pitch, self._col_yaw
        th_t, th_r, th_p, th_y = self._thresh
        act = [ct[i] * f + cr[i] * tx + cp[i] * ty for i in range(n)]
        act = self._desaturate(act, ct, th_t, hi, reduce_only=not self._p.airmode)
        act = self._desaturate(act, cr, th_r, hi)
        act = self._desaturate(act, cp, th_p, hi)
        # yaw last, with headroom, then collective down only
        act = [a + c * tz for a, c in zip(act, cy)]
        act = self._desaturate(act, cy, th_y, hi * (1.0 + _YAW_HEADROOM))
        act = self._desaturate(act, ct, th_t, hi, reduce_only=True)
        # Not in PX4: if that pushed a rotor below zero, give up more yaw rather than let the
        # final clip eat into roll/pitch.
        act = self._desaturate(act, cy, th_y, hi)
        act = [0.0 if not a > 0.0 else (hi if a > hi else a) for a in act]
        inv = 1.0 / hi
        if self._quadratic:
            cmd = tuple(math.sqrt(a * inv) for a in act)
        else:
            cmd = self._commands(act, inv)
        b0, b1, b2, b3 = self._brows
        fa = sum(act)
        ta = (sum(b * a for b, a in zip(b1, act)), sum(b * a for b, a in zip(b2, act)),
              sum(b * a for b, a in zip(b3, act)))
        ux, uy, uz = tx - ta[0], ty - ta[1], tz - ta[2]
        st = self._status = MixerStatus(
            True, True, cmd, tuple(act), f, (tx, ty, tz), fa, ta,
            (ux > _TOL, uy > _TOL, uz > _TOL), (ux < -_TOL, uy < -_TOL, uz < -_TOL),
            f - fa > _TOL, f - fa < -_TOL)
        return st

    @property
    def params(self) -> MixerParams:
        return self._p

    @params.setter
    def params(self, p: MixerParams) -> None:
        self._p = p
        self._fac = float(p.thrust_model_factor)
        self._fac_a = 1.0 - self._fac
        self._quadratic = self._fac == 1.0
