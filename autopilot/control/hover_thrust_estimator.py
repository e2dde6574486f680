"""PX4-structured hover thrust estimator (PX4 ``mc_hover_thrust_estimator``): a one-state EKF.

State: the hover thrust ``h``, normalised like MPC_THR_HOVER (the collective thrust, 0..1, at
which the vehicle holds altitude). The state is a random walk: ``h[k+1] = h[k] + w``.

Measurement: the kinematic vertical acceleration, positive up. Thrust scales linearly with the
normalised command and ``h`` produces exactly ``g`` of upward specific force, so a vertical
thrust ``T`` gives ``g·T/h`` up against gravity:

    a_up = g·T/h − g = g·(T/h − 1)          (T = h hovers)

and its derivative with respect to the state is ``H = ∂a_up/∂h = −g·T/h²``. ``T`` is the
vertical component of the thrust actually produced (PX4 uses the allocated thrust rotated into
the world frame, i.e. the collective thrust times the cosine of the tilt, less what the
allocator could not deliver); the caller passes it as ``thrust_frac``.

One ``update`` (PX4 ``predict`` + ``fuseAccZ``):

1. prediction: ``P += (HTE_HT_NOISE·dt)²``. As in PX4, HTE_HT_NOISE is a thrust *rate* noise
   (normalised thrust per second) applied per sample, so the injected variance scales with dt²
   and the filter's steady-state bandwidth depends on the update rate;
2. innovation ``ν = a_up − g·(T/h − 1)``, innovation variance ``S = H²·P + R·c²`` with ``R`` the
   learned acceleration noise variance and ``c ≥ 1`` the sensitivity reduction below;
3. gate: the test ratio ``ν² / (HTE_ACC_GATE²·S)`` must be < 1, else the sample is rejected;
4. fused: ``K = P·H/S``, ``h += K·ν`` (clamped, see below), ``P = (1 − K·H)·P`` in
   [1e-10, 1];
5. recovery: the test ratio, signed with ν and limited to ±1, is low-passed (τ = 1 s); while
   samples are being rejected and that average exceeds 0.2 in magnitude (the hover thrust has
   jumped, e.g. a payload was dropped) ``P`` is bumped by ``1000·(HTE_HT_NOISE·dt)²`` per sample
   until measurements pass again;
6. noise learning (Akhlaghi et al. 2017, as PX4): with ``r`` the post-update residual less its
   low-passed mean (τ = 1 s), ``R ← (1 − α)·R + α·(r² + H²·P)``, α = dt/(2 s + dt), R in
   [1, 400] (m/s²)², starting from 5 (m/s²)² at every reset. The adaptive R is PX4's; there is
   no fixed accelerometer-noise parameter.

Sensitivity reduction (PX4): above HTE_VZ_THR vertical or HTE_VXY_THR horizontal speed, drag and
prop wash bias the measurement, so ``c = max(1, |v_z| − HTE_VZ_THR + 1, |v_xy| − HTE_VXY_THR + 1)``
(speeds in m/s) inflates the measurement noise. PX4 keeps fusing at any speed; ``QS_HTE_V_GATE``
= 1 instead skips the update entirely (no prediction, no fusion) above either threshold.

No update at all (state and status unchanged) while not in air, for dt outside (0, 1) s, for a
thrust outside [0, 1], or when any input is non-finite. Not being in air also drops ``valid``.

Validity (PX4): ``valid`` becomes true once ``P < 0.001`` (std below ≈ 0.032) and the last test
ratio was < 1 have held continuously for 2 s of fused in-air samples; afterwards only
``P < 0.001`` has to hold (an odd rejected sample does not invalidate it). Any in-air sample that
fails the condition, or any landed sample, drops it immediately.

Clamp: the estimate stays within MPC_THR_HOVER ± HTE_THR_RANGE (PX4), intersected with
MPC_THR_HOVER's own bounds [0.1, 0.8] so it can always be used as MPC_THR_HOVER (PX4 allows up
to 0.9). MPC_THR_HOVER is not a parameter of this class (the position controller owns it); it is
passed in as the ``thr_hover`` field of ``HoverThrustEstimatorParams``. MPC_USE_HTE is declared
here for the position controller to read; the estimator itself runs regardless of it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from quadsitl.airframe import GRAVITY_MPS2
from quadsitl.paramspec import param

__all__ = ["HoverThrustEstimator", "HoverThrustEstimatorParams", "HoverThrustEstimatorStatus"]

_G = GRAVITY_MPS2
_isfinite = math.isfinite

# PX4 zero_order_hover_thrust_ekf constants (not parameters there either).
ACC_VAR_INIT = 5.0            # (m/s²)², learned acceleration noise variance after a reset
ACC_VAR_MIN = 1.0
ACC_VAR_MAX = 400.0
NOISE_LEARNING_TAU_S = 2.0    # forgetting time constant of the R estimate
LPF_TAU_S = 1.0               # residual mean and signed test ratio low-pass
LARGE_OFFSET_RATIO = 0.2      # |low-passed signed test ratio| that triggers the variance bump
BUMP_FACTOR = 1e3             # P += BUMP_FACTOR · (HTE_HT_NOISE·dt)² per rejected sample
STATE_VAR_MIN = 1e-10
STATE_VAR_MAX = 1.0
# PX4 MulticopterHoverThrustEstimator validity
VALID_VAR_MAX = 1e-3          # hover thrust variance below which the estimate may be valid
VALID_HOLD_S = 2.0            # the condition must hold this long before valid turns true
# MPC_THR_HOVER's bounds
HOVER_MIN = 0.1
HOVER_MAX = 0.8


@dataclass(frozen=True)
class HoverThrustEstimatorParams:
    ht_noise: float = param("HTE_HT_NOISE", 0.0036, 0.0001, 1.0, "norm/s",
                            "hover thrust process noise: larger follows a changing hover thrust "
                            "faster, smaller gives a steadier estimate")
    acc_gate: float = param("HTE_ACC_GATE", 3.0, 1.0, 10.0, "SD",
                            "innovation gate of the acceleration fusion, standard deviations")
    ht_err_init: float = param("HTE_HT_ERR_INIT", 0.1, 0.0, 1.0, "norm",
                               "1-sigma initial hover thrust uncertainty")
    vxy_thr_mps: float = param("HTE_VXY_THR", 10.0, 1.0, 20.0, "m/s",
                               "horizontal speed above which the measurement noise is "
                               "increased linearly (sensitivity reduction)")
    vz_thr_mps: float = param("HTE_VZ_THR", 2.0, 1.0, 10.0, "m/s",
                              "vertical speed above which the measurement noise is increased "
                              "linearly (sensitivity reduction)")
    # PX4's default 0.2 trusts an integrator to have set MPC_THR_HOVER for the frame; 0.4
    # (with MPC_THR_HOVER's own bounds: 0.1..0.8) lets the defaults learn any sensible frame,
    # a racer hovering at 0.25 or a linear-thrust one at 0.2.
    thr_range: float = param("HTE_THR_RANGE", 0.4, 0.01, 0.7, "norm",
                             "maximum deviation of the estimate from MPC_THR_HOVER")
    use_hte: int = param("MPC_USE_HTE", 1, 0, 1, "",
                         "1: the position controller uses the estimate as its hover thrust "
                         "once valid; 0: it keeps MPC_THR_HOVER", is_int=True)
    v_gate: int = param("QS_HTE_V_GATE", 0, 0, 1, "",
                        "0: PX4 sensitivity reduction above HTE_VZ_THR / HTE_VXY_THR; "
                        "1: no update at all above them", is_int=True)
    # MPC_THR_HOVER, owned by PositionControlParams: initial value and centre of the range.
    # A plain field (no PARAM metadata) so the name is declared only once.
    thr_hover: float = field(default=0.5)


@dataclass(frozen=True, slots=True)
class HoverThrustEstimatorStatus:
    hover_thrust: float           # estimate, normalised thrust
    variance: float               # P, normalised thrust²
    innovation: float             # last fusion attempt's ν, m/s² (0 before any)
    innovation_variance: float    # last S, (m/s²)² (0 before any)
    innovation_test_ratio: float  # last ν²/(gate²·S); < 1 passed (0 before any)
    accel_noise_var: float        # learned R, (m/s²)²
    fused: bool                   # the last accepted update passed the gate
    valid: bool

    @property
    def std(self) -> float:
        return math.sqrt(self.variance)


class HoverThrustEstimator:
    """One-state hover thrust EKF; pure, time passed in (see the module docstring)."""

    def __init__(self, params: HoverThrustEstimatorParams | None = None):
        self.params = params if params is not None else HoverThrustEstimatorParams()
        self.reset()

    # -- configuration -------------------------------------------------------------------
    def bounds(self) -> tuple[float, float]:
        """(min, max) of the estimate: MPC_THR_HOVER ± HTE_THR_RANGE within [0.1, 0.8]."""
        p = self.params
        lo = min(HOVER_MAX, max(HOVER_MIN, p.thr_hover - p.thr_range))
        hi = max(lo, min(HOVER_MAX, p.thr_hover + p.thr_range))
        return lo, hi

    def _clamp(self, h: float) -> float:
        lo, hi = self.bounds()
        return min(hi, max(lo, h))

    def reset(self, hover_thrust: float | None = None) -> None:
        """Back to MPC_THR_HOVER (or ``hover_thrust``, clamped), P = HTE_HT_ERR_INIT², R = 5,
        not valid (PX4 resets like this while disarmed)."""
        h = self.params.thr_hover if hover_thrust is None else hover_thrust
        if not _isfinite(h):
            h = self.params.thr_hover
        self._h = self._clamp(float(h))
        self._p = self.params.ht_err_init ** 2
        self._acc_var = ACC_VAR_INIT
        self._residual_lpf = 0.0
        self._ratio_lpf = 0.0
        self._innov = 0.0
        self._innov_var = 0.0
        self._ratio = 0.0
        self._fused = False
        self._valid = False
        self._valid_timer_s = None   # seconds the validity condition has held (None: not held)

    # -- filter --------------------------------------------------------------------------
    def update(self, dt_s: float, thrust_frac: float, acc_up_mps2: float, vel_ned_mps,
               in_air: bool) -> None:
        """One predict + fuse step with the vertical thrust ``thrust_frac`` (normalised, up) that
        produced the measured vertical acceleration ``acc_up_mps2`` (up positive)."""
        if not in_air:
            self._valid = False
            self._valid_timer_s = None
            return
        try:
            vx, vy, vz = vel_ned_mps
            dt, thrust, acc = dt_s + 0.0, thrust_frac + 0.0, acc_up_mps2 + 0.0
            # one test for all six (a sum of finite floats is finite; inf − inf is NaN)
            if not _isfinite(dt + thrust + acc + vx + vy + vz):
                return
        except (TypeError, ValueError):
            return
        if not (0.0 < dt < 1.0) or not (0.0 <= thrust <= 1.0):
            return
        p = self.params
        excess_z = abs(vz) - p.vz_thr_mps
        excess_xy = math.hypot(vx, vy) - p.vxy_thr_mps
        if p.v_gate and (excess_z > 0.0 or excess_xy > 0.0):
            return
        noise_scale = max(1.0, excess_z + 1.0, excess_xy + 1.0) ** 2

        # prediction: the state is constant, its variance grows
        q_step = (p.ht_noise * dt) ** 2
        self._p += q_step

        # measurement
        h = self._h
        H = -_G * thrust / (h * h)
        r = self._acc_var * noise_scale
        s = max(H * self._p * H + r, r)
        innov = acc - (_G * thrust / h - _G)
        k = self._p * H / s
        ratio = innov * innov / (p.acc_gate * p.acc_gate * s)

        residual = innov
        fused = ratio < 1.0
        if fused:
            self._h = self._clamp(h + k * innov)
            self._p = min(STATE_VAR_MAX, max(STATE_VAR_MIN, (1.0 - k * H) * self._p))
            residual = acc - (_G * thrust / self._h - _G)
        elif abs(self._ratio_lpf) > LARGE_OFFSET_RATIO:
            self._p = min(STATE_VAR_MAX, self._p + BUMP_FACTOR * q_step)

        a_lpf = dt / (LPF_TAU_S + dt)
        self._residual_lpf += a_lpf * (residual - self._residual_lpf)
        signed_ratio = math.copysign(min(ratio, 1.0), innov)
        self._ratio_lpf += a_lpf * (signed_ratio - self._ratio_lpf)

        a_r = dt / (NOISE_LEARNING_TAU_S + dt)
        res_nb = residual - self._residual_lpf
        self._acc_var = min(ACC_VAR_MAX, max(
            ACC_VAR_MIN, (1.0 - a_r) * self._acc_var + a_r * (res_nb * res_nb + H * self._p * H)))

        self._innov, self._innov_var, self._ratio, self._fused = innov, s, ratio, fused

        ok = self._p < VALID_VAR_MAX and (self._valid or ratio < 1.0)
        if not ok:
            self._valid = False
            self._valid_timer_s = None
        elif self._valid_timer_s is None:
            self._valid_timer_s = 0.0      # the condition starts holding at this sample
        else:
            self._valid_timer_s += dt
        if self._valid_timer_s is not None and self._valid_timer_s >= VALID_HOLD_S - 1e-9:
            self._valid = True

    @property
    def hover_thrust(self) -> float:
        """The estimate (status() without building it: the flight stack asks every loop)."""
        return self._h

    @property
    def valid(self) -> bool:
        return self._valid

    def status(self) -> HoverThrustEstimatorStatus:
        return HoverThrustEstimatorStatus(
            hover_thrust=self._h, variance=self._p, innovation=self._innov,
            innovation_variance=self._innov_var, innovation_test_ratio=self._ratio,
            accel_noise_var=self._acc_var, fused=self._fused, valid=self._valid)
