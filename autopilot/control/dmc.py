"""Dynamic matrix control (DMC) of the predictive-PID paper for one channel, with the
integrating-plant shift.

Model: the unit-step response a_1..a_N of the channel (``ChannelModel.step_coefficients``: the
predictive-PID paper's G(s) = K/(J·τ·s²(τs+1)) sampled at Ts). Per DMC step k:

1. prediction error correction: e = y(k) − ŷ(k|k−1) is added to the whole predicted output vector
   (h = [1 … 1], the constant-output-disturbance correction of textbook DMC);
2. shift: ŷ₀(k) = S·ŷ_cor, the prediction of the free response one sample further on;
3. move: ΔU = [Δu(k) … Δu(k+M−1)] minimises

       J = Σ_{i=1..P} q·(w − ŷ(k+i))² + Σ_{j=1..M} r·Δu(k+j−1)²,   ŷ = ŷ₀ + A·ΔU

   with the P×M dynamic matrix A[i, j] = a_{i−j+1} (0 above the diagonal). Unconstrained, the
   optimum is ΔU = (AᵀQA + R)⁻¹AᵀQ·(w − ŷ₀) and only its first element is applied:
   Δu(k) = dᵀ·(w − ŷ₀), dᵀ = first row of (AᵀQA + R)⁻¹AᵀQ. With input bounds
   u_min ≤ u(k−1) + Σ Δu ≤ u_max and rate bounds |Δu| ≤ Δu_max the same cost is a QP, solved by
   qpOASES (active-set: exact, deterministic, warm-startable; built once, through casadi's conic
   interface). ``QS_DMC_QP`` picks: 0 closed form clipped to the bounds, 1 (default) the closed
   form when it satisfies every bound and the QP otherwise, 2 the QP always;
4. ŷ(k+1|k) = ŷ₀ + a·Δu(k) for the move actually applied (``record_move``; moves made between
   DMC steps by another controller sharing the output, e.g. the composite's PID, are recorded
   with their time after the last step and enter the prediction through the exact continuous
   step response of the model, so the prediction stays exact whoever moves the input).

Non-self-regulating modification (the predictive-PID paper's S_uns). Textbook DMC assumes
a_N = a_{N+1} = … (the step response settles), so the shift repeats the last element: S has ones
on the superdiagonal and a last row [0 … 0 1]. Our channels are *double* integrators: the step
response grows without bound, but once the motor lag has decayed (after ~5τ) it is a quadratic
in time, so every free response is a polynomial of degree r = number of integrators
(QS_DMC_INTEG). The last row of S_uns extrapolates that polynomial from the last r+1 elements,

    r = 0: [… 0  0  1]        r = 1: [… 0 −1  2]        r = 2: [… 1 −3  3]

(binomial coefficients of the r+1-th difference set to zero), exact for the model once N·Ts is
well past the lag. The model length N (QS_DMC_N) defaults to 20 so that e^(−N·Ts/τ) ≈ 2e−6.

Correction for integrating plants (QS_DMC_CORR). Textbook correction (0) treats every prediction
error as a constant output offset. That handles output disturbances, but for an integrating
plant it is internal-model control of an unstable model: a constant *input* disturbance (a
torque, a thrust error) makes the model's free response drift without bound and the loop cannot
settle. Mode 1 also corrects the slope with the measured rate (gyro, vertical speed):
ŷ_i += e_ẏ·t_i, the rate prediction (kept alongside with the rate step response) += e_ẏ; mode 2
(default) in addition estimates the unmodelled acceleration, â += L·e_ẏ/Ts, and adds â·t_i²/2 —
which S_uns then carries forward as a persisting disturbance, making the loop offset-free against
constant input disturbances. Mode 0 is the paper's algorithm and what the hand-worked tests use.

Sample time (QS_DMC_TS, default 0.02 s). The paper's 1.0 s is its own (unstated) plant's time
scale. Ours is set by the channel: the motor lag τ = 0.03 s and the closed-loop bandwidth an
attitude loop needs (≈ 10 rad/s, as the cascade's rate loop). With P = 10, Ts = 0.02 s looks
0.2 s ≈ 7τ ahead, past the lag and over the rise of the closed loop, and the zero-order hold
costs ω·Ts/2 ≈ 6° of phase at 10 rad/s. At the 250 Hz IMU rate (4 ms) P = 10 would look only
40 ms ≈ 1.3τ ahead — myopic, barely past the lag; at 0.05 s the hold costs 14° and the loop
updates slower than the vehicle's attitude dynamics. 0.02 s is also a whole number (5) of IMU
periods, so the DMC runs on every 5th sample.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from quadsitl.c_stdout import quiet_stdout
from quadsitl.paramspec import param

from .channel_models import ChannelModel

_isfinite = math.isfinite


@dataclass(frozen=True)
class DmcParams:
    ts_s: float = param("QS_DMC_TS", 0.02, 0.004, 1.0, "s",
                        "DMC sample time (a whole number of IMU periods)")
    horizon_p: int = param("QS_DMC_P", 10, 1, 60, "", "prediction horizon P, samples",
                           is_int=True)
    horizon_m: int = param("QS_DMC_M", 2, 1, 10, "", "control horizon M, samples",
                           is_int=True)
    model_n: int = param("QS_DMC_N", 40, 3, 200, "",
                         "model length N (step coefficients; ≥ P)", is_int=True)
    q: float = param("QS_DMC_Q", 1.0, 0.0, 1e6, "1/y²", "weight q_i of the output error")
    r: float = param("QS_DMC_R", 1e-3, 0.0, 1e6, "1/u²", "weight r_j of the input moves")
    integrators: int = param("QS_DMC_INTEG", 2, 0, 2, "",
                             "integrators of the plant: order of the S_uns extrapolation",
                             is_int=True)
    corr: int = param("QS_DMC_CORR", 2, 0, 2, "",
                      "error correction: 0 output, 1 + rate, 2 + disturbance acceleration",
                      is_int=True)
    acc_gain: float = param("QS_DMC_LA", 0.2, 0.0, 1.0, "",
                            "gain of the disturbance-acceleration estimate per step (CORR 2)")
    qp: int = param("QS_DMC_QP", 1, 0, 2, "",
                    "0 clipped closed form, 1 QP when a bound binds, 2 QP always", is_int=True)


@dataclass(slots=True)
class DmcStatus:
    valid: bool            # measurement and reference accepted (False: open-loop shift, Δu = 0)
    du: float              # planned Δu(k) (before the caller's limits)
    u: float               # output (stand-alone use) or the u passed in
    error: float           # w − y
    pred_error: float      # one-step prediction error y(k) − ŷ(k|k−1)
    acc_est: float         # disturbance-acceleration estimate (y/s²), CORR 2
    qp_used: bool          # the QP was solved in this step
    qp_ok: bool            # the QP (if used) succeeded
    bounds_active: bool    # the closed-form move violated a bound


def dynamic_matrix(a: np.ndarray, p: int, m: int) -> np.ndarray:
    """P×M matrix A[i, j] = a_{i−j+1} (1-based a), zero above the diagonal."""
    mat = np.zeros((p, m))
    for j in range(m):
        mat[j:, j] = a[:p - j]
    return mat


def shift_matrix(n: int, integrators: int) -> np.ndarray:
    """N×N S_uns: superdiagonal ones, last row extrapolating a polynomial of that degree."""
    if n < integrators + 1:
        raise ValueError(f"model length {n} too short for {integrators} integrators")
    s = np.zeros((n, n))
    for i in range(n - 1):
        s[i, i + 1] = 1.0
    r = integrators
    for j in range(r + 1):
        s[n - 1, n - 1 - j] = (-1) ** j * math.comb(r + 1, j + 1)
    return s


def dmc_gain(a: np.ndarray, p: int, m: int, q: float, r: float) -> tuple[np.ndarray, np.ndarray]:
    """(K, dᵀ): K = (AᵀQA + R)⁻¹AᵀQ (M×P), d its first row."""
    mat = dynamic_matrix(a, p, m)
    qm = q * np.eye(p)
    k = np.linalg.solve(mat.T @ qm @ mat + r * np.eye(m), mat.T @ qm)
    return k, k[0].copy()


_QP_CACHE: dict[int, ca.Function] = {}


def _qp_solver(m: int) -> ca.Function:
    """qpOASES for M decision variables, M cumulative-input constraints (built once per M)."""
    if m not in _QP_CACHE:
        h = ca.DM.ones(m, m).sparsity()
        a = ca.DM(np.tril(np.ones((m, m)))).sparsity()
        with quiet_stdout():
            _QP_CACHE[m] = ca.conic("dmc_qp", "qpoases", {"h": h, "a": a},
                                    {"printLevel": "none", "error_on_fail": False,
                                     "verbose": False})
    return _QP_CACHE[m]


class Dmc:
    """One channel's DMC. ``plan`` → Δu (the caller applies it) → ``record_move``; ``update`` does
    all three on an output of its own (stand-alone "MPC only")."""

    def __init__(self, model: ChannelModel, params: DmcParams | None = None, *,
                 u_min: float = -math.inf, u_max: float = math.inf,
                 du_max: float = math.inf):
        self.model = model
        self.u_min, self.u_max, self.du_max = float(u_min), float(u_max), float(du_max)
        self.params = params if params is not None else DmcParams()
        self.reset()

    @property
    def params(self) -> DmcParams:
        return self._p

    @params.setter
    def params(self, p: DmcParams) -> None:
        if p.model_n < p.horizon_p:
            raise ValueError(f"model length N = {p.model_n} < prediction horizon P = {p.horizon_p}")
        if p.horizon_m > p.horizon_p:
            raise ValueError(f"control horizon M = {p.horizon_m} > P = {p.horizon_p}")
        self._p = p
        n, ts = p.model_n, p.ts_s
        self.a = self.model.step_coefficients(ts, n)
        self.a_rate = self.model.step_rate(ts * np.arange(1, n + 1))
        self.A = dynamic_matrix(self.a, p.horizon_p, p.horizon_m)
        self.K, self.d = dmc_gain(self.a, p.horizon_p, p.horizon_m, p.q, p.r)
        self.S = shift_matrix(n, p.integrators)
        self.S_rate = shift_matrix(n, max(p.integrators - 1, 0))
        self._t = ts * np.arange(n)                  # time of ŷ_cor[i] from now
        self._h2 = 0.5 * self._t * self._t
        qa = p.q * self.A
        self._H = 2.0 * (self.A.T @ qa + p.r * np.eye(p.horizon_m))
        self._G = 2.0 * qa.T                          # g = −G·(w − ŷ₀)
        self._L = np.tril(np.ones((p.horizon_m, p.horizon_m)))
        self._qp = _qp_solver(p.horizon_m) if p.qp else None
        self._move_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    # -- state ---------------------------------------------------------------------------------
    def reset(self) -> None:
        n = self._p.model_n
        self.y_pred = np.zeros(n)       # ŷ(k+1+i | k), i = 0..N−1, all recorded moves included
        self.v_pred = np.zeros(n)       # the same for the rate ẏ
        self._init = False
        self._u = 0.0
        self._acc = 0.0
        self._status = DmcStatus(True, 0.0, 0.0, 0.0, 0.0, 0.0, False, True, False)

    def bumpless_init(self, u: float) -> None:
        """Stand-alone use: continue from output ``u``; the prediction restarts from the next
        measurement (free response = current value and rate, extrapolated)."""
        if _isfinite(u):
            self._u = float(u)
        self._init = False

    @property
    def output(self) -> float:
        return self._u

    def status(self) -> DmcStatus:
        return self._status

    # -- law -----------------------------------------------------------------------------------
    def record_move(self, du: float, t_after_step_s: float = 0.0) -> None:
        """An input change of ``du`` applied ``t_after_step_s`` after the last ``plan``."""
        if du == 0.0 or not _isfinite(du):
            return
        if t_after_step_s <= 0.0:
            self.y_pred += self.a * du
            self.v_pred += self.a_rate * du
            return
        key = int(round(t_after_step_s * 1e6))
        resp = self._move_cache.get(key)
        if resp is None:
            t = self._p.ts_s * np.arange(1, self._p.model_n + 1) - key * 1e-6
            resp = self._move_cache[key] = (self.model.step(t), self.model.step_rate(t))
        self.y_pred += resp[0] * du
        self.v_pred += resp[1] * du

    def plan(self, w, y: float, ydot: float, u: float) -> float:
        """One DMC step at the current output ``u``: correct, shift, and return Δu(k)."""
        p = self._p
        ok = _isfinite(y) and _isfinite(u) and np.all(np.isfinite(w))
        rate_ok = ydot is not None and _isfinite(ydot)
        pred_err = 0.0
        if not ok:
            # open-loop: keep the time alignment, no correction, no move
            self.y_pred = self.S @ self.y_pred
            self.v_pred = self.S_rate @ self.v_pred
            st = self._status
            self._status = DmcStatus(False, 0.0, u if _isfinite(u) else self._u, st.error, 0.0,
                                     self._acc, False, True, False)
            return 0.0
        if not self._init:
            v = ydot if rate_ok else 0.0
            ycor = y + v * self._t
            vcor = np.full(p.model_n, v)
            self._acc = 0.0
            self._init = True
        else:
            pred_err = float(y - self.y_pred[0])
            ycor = self.y_pred + pred_err
            vcor = self.v_pred
            if p.corr >= 1 and rate_ok:
                ev = ydot - self.v_pred[0]
                ycor = ycor + ev * self._t
                vcor = vcor + ev
                if p.corr >= 2 and p.acc_gain > 0.0:
                    da = p.acc_gain * ev / p.ts_s
                    self._acc += da
                    ycor = ycor + da * self._h2
                    vcor = vcor + da * self._t
        self.y_pred = self.S @ ycor
        self.v_pred = self.S_rate @ vcor
        err = np.asarray(w, dtype=float) - self.y_pred[:p.horizon_p]
        dus = self.K @ err
        du = float(dus[0])
        cum = u + np.cumsum(dus)
        violates = bool(np.any(cum < self.u_min - 1e-12) or np.any(cum > self.u_max + 1e-12)
                        or np.any(np.abs(dus) > self.du_max + 1e-12))
        qp_used, qp_ok = False, True
        if p.qp == 2 or (p.qp == 1 and violates):
            qp_used = True
            du_qp = self._solve_qp(err, u)
            if du_qp is None:
                qp_ok = False
            else:
                du = du_qp
        if not qp_used or not qp_ok:
            if violates:
                du = min(self.du_max, max(-self.du_max, du))
                du = min(self.u_max - u, max(self.u_min - u, du))
        self._status = DmcStatus(True, du, u, float(np.mean(np.atleast_1d(w))) - y, pred_err,
                                 self._acc, qp_used, qp_ok, violates)
        return du

    def _solve_qp(self, err: np.ndarray, u: float) -> float | None:
        m = self._p.horizon_m
        g = -self._G @ err
        big = 1e20
        dmax = self.du_max if _isfinite(self.du_max) else big
        lo = (self.u_min - u) if _isfinite(self.u_min) else -big
        hi = (self.u_max - u) if _isfinite(self.u_max) else big
        if lo > 0.0 or hi < 0.0:
            return None  # already outside the bounds: let the clip bring u back
        sol = self._qp(h=self._H, g=g, a=self._L, lba=np.full(m, lo), uba=np.full(m, hi),
                       lbx=np.full(m, -dmax), ubx=np.full(m, dmax))
        if not self._qp.stats()["success"]:
            return None
        du = float(sol["x"][0])
        return du if _isfinite(du) else None

    def update(self, w, y: float, ydot: float | None = None) -> float:
        """Stand-alone: plan, apply to the own output under the bounds, record; the new u."""
        du = self.plan(w, y, ydot, self._u)
        du = min(self.du_max, max(-self.du_max, du))
        u = min(self.u_max, max(self.u_min, self._u + du))
        self.record_move(u - self._u, 0.0)
        self._u = u
        self._status.u = u
        return u
