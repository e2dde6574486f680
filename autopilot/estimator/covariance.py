"""The error-state covariance: its prediction through one IMU interval and Kalman updates.

Every buffer is allocated once; the prediction writes into them in place. ``compiled``: the
prediction (F P Fᵀ + Q, 16×16, at every EKF step) and the scalar Kalman update run as C
functions built by casadi (quadsitl.compiled_kernel) instead of numpy: in flight numpy's calls
on small matrices cost ≈ 25 µs a prediction and ≈ 20 µs an update. numpy's BLAS sums in
another order, so the two agree to rounding (tests/autopilot/estimator/test_covariance_kernel.py).
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from autopilot.estimator.state import ABIAS, ATT, BBIAS, GBIAS, N_ERR, POS, VEL

# Variances are kept above this so rounding can never drive one negative.
_VAR_FLOOR = 1e-14

# Flat indices into F (row-major 16×16) of the blocks that change every step, in the order
# predict() writes their values: ∂δθ/∂δb_g, ∂δv/∂δθ, ∂δv/∂δb_a (3×3 each), ∂δp/∂δv (diagonal).
_R_ROWS = [(r, c) for r in range(3) for c in range(3)]
_IDX_ATT_GBIAS = [(ATT.start + r) * N_ERR + (GBIAS.start + c) for r, c in _R_ROWS]
_IDX_VEL_ATT = [(VEL.start + r) * N_ERR + (ATT.start + c) for r, c in _R_ROWS]
_IDX_VEL_ABIAS = [(VEL.start + r) * N_ERR + (ABIAS.start + c) for r, c in _R_ROWS]
_IDX_POS_VEL = [(POS.start + i) * N_ERR + (VEL.start + i) for i in range(3)]
_F_STEP_IDX = np.array(_IDX_ATT_GBIAS + _IDX_VEL_ATT + _IDX_VEL_ABIAS + _IDX_POS_VEL)


def _predict_function() -> ca.Function:
    """(P, [R row-major, f_ned, dt], diag Q) → F P Fᵀ symmetrised + Q, F as in ``predict``.
    P is symmetric, so casadi's column-major reading of numpy's row-major buffer is P itself."""
    p = ca.SX.sym("P", N_ERR, N_ERR)
    v = ca.SX.sym("v", 13)
    q = ca.SX.sym("q", N_ERR)
    r, (fn, fe, fd), dt = ca.reshape(v[0:9], 3, 3).T, (v[9], v[10], v[11]), v[12]
    f = ca.SX.eye(N_ERR)
    f[ATT, GBIAS] = -dt * r
    f[VEL, ATT] = ca.vertcat(ca.horzcat(0.0, fd * dt, -fe * dt),
                             ca.horzcat(-fd * dt, 0.0, fn * dt),
                             ca.horzcat(fe * dt, -fn * dt, 0.0))
    f[VEL, ABIAS] = -dt * r
    for i in range(3):
        f[POS.start + i, VEL.start + i] = dt
    pn = ca.mtimes(ca.mtimes(f, p), f.T)
    pn = 0.5 * (pn + pn.T) + ca.diag(q)
    return ca.Function("ekf_cov_predict", [p, v, q], [pn])


def _fuse_function() -> ca.Function:
    """(P, h, [innov, r_var, gate_sd]) → (ratio, P − K S Kᵀ floored, dx) as ``fuse_scalar``;
    the caller keeps P when the ratio says no."""
    p = ca.SX.sym("P", N_ERR, N_ERR)
    h = ca.SX.sym("h", N_ERR)
    v = ca.SX.sym("v", 3)
    innov, r_var, gate = v[0], v[1], v[2]
    pht = ca.mtimes(p, h)
    s = ca.dot(h, pht) + r_var
    ratio = innov * innov / (gate * gate * s)
    kst = ca.mtimes(pht, (pht * (1.0 / s)).T)
    pn = p - kst
    for i in range(N_ERR):
        pn[i, i] = ca.fmax(pn[i, i], _VAR_FLOOR)
    return ca.Function("ekf_fuse_scalar", [p, h, v], [ca.vertcat(s, ratio), pn, pht * (innov / s)])


_compiled: dict[str, ca.Function | bool] = {}


def _compiled_function(name: str, build) -> ca.Function | None:
    """``build()`` compiled once per process (None without a C compiler)."""
    fn = _compiled.get(name)
    if fn is None:
        from quadsitl.compiled_kernel import compile_function
        fn = _compiled[name] = compile_function(build()) or False
    return fn or None


def compiled_predict() -> ca.Function | None:
    return _compiled_function("predict", _predict_function)


class ErrorCovariance:
    """P of the 16-state error vector (layout in autopilot.estimator.state)."""

    def __init__(self, gyro_noise_radps: float, accel_noise_mps2: float, gyro_bias_nsd: float,
                 accel_bias_nsd: float, baro_bias_nsd: float, compiled: bool = False):
        self._sig = (gyro_noise_radps, accel_noise_mps2, gyro_bias_nsd, accel_bias_nsd,
                     baro_bias_nsd)
        self.P = np.zeros((N_ERR, N_ERR))
        self._tmp = np.zeros((N_ERR, N_ERR))
        self._F = np.eye(N_ERR)
        self._F_flat = self._F.reshape(-1)
        self._P_diag = self.P.reshape(-1)[:: N_ERR + 1]  # writable view of the diagonal
        self._q_diag = np.zeros(N_ERR)
        self._q_dt = -1.0
        fn = compiled_predict() if compiled else None
        fuse = _compiled_function("fuse", _fuse_function) if fn is not None else None
        self.compiled = fn is not None and fuse is not None
        if self.compiled:
            self._v = np.zeros(13)
            self._buf, self._eval = fn.buffer()
            self._buf.set_arg(0, memoryview(self.P.reshape(-1)))
            self._buf.set_arg(1, memoryview(self._v))
            self._buf.set_arg(2, memoryview(self._q_diag))
            self._buf.set_res(0, memoryview(self._tmp.reshape(-1)))
            self._h = np.zeros(N_ERR)
            self._fv = np.zeros(3)
            self._fs = np.zeros(2)
            self._dx = np.zeros(N_ERR)
            self._fbuf, self._feval = fuse.buffer()
            self._fbuf.set_arg(0, memoryview(self.P.reshape(-1)))
            self._fbuf.set_arg(1, memoryview(self._h))
            self._fbuf.set_arg(2, memoryview(self._fv))
            self._fbuf.set_res(0, memoryview(self._fs))
            self._fbuf.set_res(1, memoryview(self._tmp.reshape(-1)))
            self._fbuf.set_res(2, memoryview(self._dx))

    def reset(self, variances: np.ndarray) -> None:
        self.P[...] = 0.0
        self._P_diag[:] = variances

    @property
    def diag(self) -> np.ndarray:
        return self._P_diag.copy()

    def _process_noise(self, dt_s: float) -> np.ndarray:
        if dt_s != self._q_dt:
            sg, sa, sbg, sba, sbb = self._sig
            q = self._q_diag
            q[:] = 0.0
            # White rate/force noise integrates to an angle/velocity error of σ·dt per sample;
            # both are isotropic, so rotating them into NED leaves them diagonal.
            q[ATT] = (sg * dt_s) ** 2
            q[VEL] = (sa * dt_s) ** 2
            # Bias random walks are densities: their variance grows linearly with time.
            q[GBIAS] = sbg * sbg * dt_s
            q[ABIAS] = sba * sba * dt_s
            q[BBIAS] = sbb * sbb * dt_s
            self._q_dt = dt_s
        return self._q_diag

    def predict(self, dcm: list, force_ned: tuple, dt_s: float) -> None:
        """P ← F P Fᵀ + Q for one interval, linearised about the nominal attitude ``dcm``
        (body→NED, nested lists) and specific force ``force_ned`` (NED, gravity excluded).

        Continuous-time error dynamics (first-order discretisation, F = I + A·dt):
            δθ' = −R δb_g      δv' = −[R f]× δθ − R δb_a      δp' = δv
        """
        if self.compiled:
            self._process_noise(dt_s)
            self._v[:] = (*dcm[0], *dcm[1], *dcm[2], *force_ned, dt_s)
            self._eval()
            self.P[...] = self._tmp
            return
        m = -dt_s
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = dcm
        fn, fe, fd = force_ned
        rd = [r00 * m, r01 * m, r02 * m, r10 * m, r11 * m, r12 * m, r20 * m, r21 * m, r22 * m]
        # −[f]×·dt, row-major.
        sk = [0.0, fd * dt_s, -fe * dt_s,
              -fd * dt_s, 0.0, fn * dt_s,
              fe * dt_s, -fn * dt_s, 0.0]
        self._F_flat[_F_STEP_IDX] = rd + sk + rd + [dt_s, dt_s, dt_s]
        f, p, t = self._F, self.P, self._tmp
        np.matmul(f, p, out=t)
        np.matmul(t, f.T, out=p)
        # Rounding makes F P Fᵀ drift from symmetric; re-symmetrise before it can grow.
        np.add(p, p.T, out=t)
        np.multiply(t, 0.5, out=p)
        self._P_diag += self._process_noise(dt_s)

    def innovation_variance(self, idx: np.ndarray, r_var: np.ndarray) -> np.ndarray:
        """H P Hᵀ + R on the diagonal, for measurements that observe states ``idx`` directly."""
        return self._P_diag[idx] + r_var

    def fuse_scalar(self, h: np.ndarray, innov: float, r_var: float,
                    gate_sd: float) -> tuple[float, np.ndarray | None]:
        """One scalar measurement with Jacobian row ``h`` (16,).

        Returns (test ratio, error-state correction); the correction is None — and P is left
        untouched — when the test ratio innov²/(gate²·S) exceeds 1 or S is not usable.
        """
        if self.compiled:
            self._h[:] = h
            self._fv[:] = (innov, r_var, gate_sd)
            self._feval()
            s, ratio = self._fs.tolist()
            if not (s > 0.0) or not math.isfinite(s):
                return math.inf, None
            if not (ratio <= 1.0):
                return ratio, None
            self.P[...] = self._tmp
            return ratio, self._dx.copy()
        pht = self.P @ h
        s = float(h @ pht) + r_var
        if not (s > 0.0) or not math.isfinite(s):
            return math.inf, None
        ratio = innov * innov / (gate_sd * gate_sd * s)
        if not (ratio <= 1.0):
            return ratio, None
        # P − K S Kᵀ with K = P Hᵀ / S: written as an outer product it stays exactly symmetric.
        np.multiply(pht[:, None], pht * (1.0 / s), out=self._tmp)
        self.P -= self._tmp
        self._floor()
        return ratio, pht * (innov / s)

    def fuse_direct(self, idx: np.ndarray, innov: np.ndarray, r_var: np.ndarray) -> np.ndarray:
        """Jointly fuse measurements of states ``idx`` (H is a selection); no gating here,
        the caller gates per measurement group. Returns the error-state correction."""
        pht = self.P[:, idx]                       # P Hᵀ, 16×k
        s = pht[idx, :]                            # H P Hᵀ, k×k
        s.reshape(-1)[:: len(idx) + 1] += r_var
        k_t = np.linalg.solve(s, pht.T)            # Kᵀ = S⁻¹ H P
        dx = innov @ k_t
        self.P -= pht @ k_t
        p, t = self.P, self._tmp
        np.add(p, p.T, out=t)
        np.multiply(t, 0.5, out=p)
        self._floor()
        return dx

    def reset_states(self, idx: np.ndarray, variances: np.ndarray) -> None:
        """Forget what is known about states ``idx``: no correlation, given variances."""
        self.P[idx, :] = 0.0
        self.P[:, idx] = 0.0
        self._P_diag[idx] = variances

    def _floor(self) -> None:
        np.maximum(self._P_diag, _VAR_FLOOR, out=self._P_diag)

