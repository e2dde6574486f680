"""The cascade's per-sample path (attitude → rate → torque → mixer) compiled to C: one call.

At 250 Hz in lockstep these three stages were ≈ 35 µs of each tick, spent on Python's
per-operation overhead rather than on arithmetic (≈ 400 floating-point operations). Here the
same formulas are written once more in casadi SX, compiled with quadsitl.compiled_kernel and
evaluated through a zero-copy buffer: ≈ 8 µs with the status objects built.

The Python classes (AttitudeControl, RateControl, Mixer) stay the definition, the owners of
state and parameters, and the path for everything uncommon: the kernel reads their state and
parameters, computes what their ``update`` calls would, and hands the results back
(``adopt``). It only runs for the common case — armed, no relay probe, no rates-only
override, every input finite, both quaternions of usable norm, every output finite — and the
Python path runs otherwise, from the untouched state. The expressions keep the Python code's
order of operations, but casadi folds a few of them (x·(1/y) into x/y), so results agree to
rounding, not to the bit (tests/autopilot/control/test_inner_loop_kernel.py compares both
over random sequences with saturation, landing, airmode, rotor failure and offboard attitude).
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from quadsitl.compiled_kernel import compile_function

from ._fmath import quat_inv_mul, quat_mul_z
from .attitude_control import AttitudeControl, AttitudeControlStatus
from .mixer import _TOL, _YAW_HEADROOM, Mixer, MixerStatus
from .rate_control import _I_FACTOR_RATE_RADPS, RateControl, RateControlStatus

_isfinite = math.isfinite

# Input vector u, written at every call.
U_Q, U_QSP, U_YAWFF, U_RATES, U_DT, U_HOLD = 0, 4, 8, 9, 12, 13
U_SATP, U_SATN, U_THRUST, U_INT, U_HASPREV, U_PREV, U_ACC, U_YAWFREE = (
    14, 17, 20, 21, 24, 25, 28, 31)
N_U = 32


def _p_layout(n: int) -> dict[str, slice]:
    sizes = (("att_gain", 3), ("rate_lim", 3), ("yaw_w", 1), ("kp", 3), ("ki", 3), ("kd", 3),
             ("kff", 3), ("ilim", 3), ("dgyro_fc", 1), ("inertia", 3), ("t_max", 1),
             ("inv_t_max", 1), ("airmode", 1), ("col_thr", n), ("col_roll", n), ("col_pitch", n),
             ("col_yaw", n), ("thresh", 4), ("brow1", n), ("brow2", n), ("brow3", n))
    out, i = {}, 0
    for name, k in sizes:
        out[name] = slice(i, i + k)
        i += k
    out["_size"] = slice(0, i)
    return out


def _clamp(v, lo, hi):
    return ca.if_else(v < lo, lo, ca.if_else(v > hi, hi, v))


def _attitude(q, qd_raw, yaw_ff, yaw_w, gain, lim):
    """AttitudeControl.update for a usable attitude and setpoint: (ok, rates_sp, err, qd)."""
    n2q = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]
    n2d = (qd_raw[0] * qd_raw[0] + qd_raw[1] * qd_raw[1] + qd_raw[2] * qd_raw[2]
           + qd_raw[3] * qd_raw[3])
    ok = ca.logic_and(n2q > 1e-12, n2d > 1e-12)
    iq, idd = 1.0 / ca.sqrt(n2q), 1.0 / ca.sqrt(n2d)
    w, x, y, z = q[0] * iq, q[1] * iq, q[2] * iq, q[3] * iq
    dw, dx, dy, dz = qd_raw[0] * idd, qd_raw[1] * idd, qd_raw[2] * idd, qd_raw[3] * idd
    ezx, ezy, ezz = 2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)
    edx, edy, edz = (2.0 * (dx * dz + dw * dy), 2.0 * (dy * dz - dw * dx),
                     1.0 - 2.0 * (dx * dx + dy * dy))
    cx, cy, cz = ezy * edz - ezz * edy, ezz * edx - ezx * edz, ezx * edy - ezy * edx
    dot = ezx * edx + ezy * edy + ezz * edz
    antiparallel = ca.logic_and(ca.sqrt(cx * cx + cy * cy + cz * cz) < 1e-5, dot < 0.0)
    rw0 = dot + 1.0
    nn = ca.sqrt(rw0 * rw0 + cx * cx + cy * cy + cz * cz)
    rw1, rx1, ry1, rz1 = rw0 / nn, cx / nn, cy / nn, cz / nn
    full = ca.logic_or(antiparallel, ca.logic_or(ca.fabs(rx1) > 1.0 - 1e-5,
                                                 ca.fabs(ry1) > 1.0 - 1e-5))
    rw2, rx2, ry2, rz2 = (rw1 * w - rx1 * x - ry1 * y - rz1 * z,
                          rw1 * x + rx1 * w + ry1 * z - rz1 * y,
                          rw1 * y - rx1 * z + ry1 * w + rz1 * x,
                          rw1 * z + rx1 * y - ry1 * x + rz1 * w)
    rw, rx, ry, rz = (ca.if_else(full, dw, rw2), ca.if_else(full, dx, rx2),
                      ca.if_else(full, dy, ry2), ca.if_else(full, dz, rz2))
    mw = rw * dw + rx * dx + ry * dy + rz * dz
    mz = rw * dz - rx * dy + ry * dx - rz * dw
    neg = mw < 0.0
    mw, mz = ca.if_else(neg, -mw, mw), ca.if_else(neg, -mz, mz)
    mw = ca.if_else(mw > 1.0, 1.0, mw)
    mz = ca.if_else(mz > 1.0, 1.0, ca.if_else(mz < -1.0, -1.0, mz))
    cw, sz = ca.cos(yaw_w * ca.acos(mw)), ca.sin(yaw_w * ca.asin(mz))
    ew, ex, ey, ez = quat_inv_mul((w, x, y, z), quat_mul_z((rw, rx, ry, rz), cw, sz))
    s = ca.if_else(ew >= 0.0, 2.0, -2.0)
    ex, ey, ez = s * ex, s * ey, s * ez
    rsx, rsy, rsz = gain[0] * ex, gain[1] * ey, gain[2] * ez
    # yaw_ff is 0 when the feed-forward is off: x + 0·k is x (up to the sign of a zero)
    rsx = rsx + 2.0 * (x * z - w * y) * yaw_ff
    rsy = rsy + 2.0 * (y * z + w * x) * yaw_ff
    rsz = rsz + (1.0 - 2.0 * (x * x + y * y)) * yaw_ff
    rs = [_clamp(rsx, -lim[0], lim[0]), _clamp(rsy, -lim[1], lim[1]), _clamp(rsz, -lim[2], lim[2])]
    return ok, rs, [ex, ey, ez], [dw, dx, dy, dz]


def _rate(rates, sp, dt, hold, satp, satn, integ, has_prev, prev, acc, p, L):
    """RateControl.update for finite inputs: (out, err, int, acc)."""
    dt_ok = dt > 0.0
    fc = p[L["dgyro_fc"]][0]
    alpha = ca.if_else(fc <= 0.0, 1.0, dt / (dt + 1.0 / (2.0 * math.pi * fc)))
    inv_dt = 1.0 / dt
    diff = ca.logic_and(has_prev > 0.5, dt_ok)
    acc_new = [ca.if_else(diff, acc[i] + alpha * ((rates[i] - prev[i]) * inv_dt - acc[i]), acc[i])
               for i in range(3)]
    err = [sp[i] - rates[i] for i in range(3)]
    kp, ki, kd, kff, ilim = (p[L[k]] for k in ("kp", "ki", "kd", "kff", "ilim"))
    out = [kp[i] * err[i] + integ[i] - kd[i] * acc_new[i] + kff[i] * sp[i] for i in range(3)]
    int_new = []
    for i in range(3):
        e = err[i]
        e = ca.if_else(ca.logic_and(satp[i] > 0.5, e > 0.0), 0.0, e)
        e = ca.if_else(ca.logic_and(satn[i] > 0.5, e < 0.0), 0.0, e)
        f = e / _I_FACTOR_RATE_RADPS
        f = 1.0 - f * f
        f = ca.if_else(f < 0.0, 0.0, f)
        v = _clamp(integ[i] + f * ki[i] * e * dt, -ilim[i], ilim[i])
        int_new.append(ca.if_else(hold > 0.5, 0.0, ca.if_else(dt_ok, v, integ[i])))
    return out, err, int_new, acc_new


def _gain(act, vec, thresh, hi):
    kmin = kmax = 0.0
    for a, v in zip(act, vec):
        use = ca.fabs(v) >= thresh
        for c, k in ((a < 0.0, -a / v), (a > hi, (hi - a) / v)):
            c = ca.logic_and(use, c)
            kmin = ca.if_else(ca.logic_and(c, k < kmin), k, kmin)
            kmax = ca.if_else(ca.logic_and(c, k > kmax), k, kmax)
    return kmin + kmax


def _desaturate(act, vec, thresh, hi, reduce_only=False):
    """Mixer._desaturate; ``reduce_only`` False, True or a symbolic condition."""
    inside = ca.logic_and(ca.mmin(ca.vertcat(*act)) >= 0.0, ca.mmax(ca.vertcat(*act)) <= hi)
    g1 = _gain(act, vec, thresh, hi)
    act1 = [ca.if_else(g1 != 0.0, a + g1 * v, a) for a, v in zip(act, vec)]
    g2 = 0.5 * _gain(act1, vec, thresh, hi)
    act2 = [ca.if_else(g2 != 0.0, a + g2 * v, a) for a, v in zip(act1, vec)]
    if reduce_only is False:
        return [ca.if_else(inside, a0, a2) for a0, a2 in zip(act, act2)]
    stop1, stop2 = g1 > 0.0, g2 > 0.0
    if reduce_only is not True:
        stop1, stop2 = ca.logic_and(reduce_only, stop1), ca.logic_and(reduce_only, stop2)
    return [ca.if_else(ca.logic_or(inside, stop1), a0, ca.if_else(stop2, a1, a2))
            for a0, a1, a2 in zip(act, act1, act2)]


def _mixer(f, torque, p, L, n):
    """Mixer.update, armed and finite: (cmd, act, thrust delivered, torque delivered)."""
    tx, ty, tz = torque
    hi = p[L["t_max"]][0]
    ct, cr, cp, cy = (p[L[k]] for k in ("col_thr", "col_roll", "col_pitch", "col_yaw"))
    th = p[L["thresh"]]
    not_airmode = p[L["airmode"]][0] < 0.5
    act = [ct[i] * f + cr[i] * tx + cp[i] * ty for i in range(n)]
    act = _desaturate(act, [ct[i] for i in range(n)], th[0], hi, reduce_only=not_airmode)
    act = _desaturate(act, [cr[i] for i in range(n)], th[1], hi)
    act = _desaturate(act, [cp[i] for i in range(n)], th[2], hi)
    act = [act[i] + cy[i] * tz for i in range(n)]
    act = _desaturate(act, [cy[i] for i in range(n)], th[3], hi * (1.0 + _YAW_HEADROOM))
    act = _desaturate(act, [ct[i] for i in range(n)], th[0], hi, reduce_only=True)
    act = _desaturate(act, [cy[i] for i in range(n)], th[3], hi)
    act = [ca.if_else(a > 0.0, ca.if_else(a > hi, hi, a), 0.0) for a in act]
    # 1/T_max from Python: casadi would fold a·(1/T) into a/T, which rounds differently
    inv = p[L["inv_t_max"]][0]
    cmd = [ca.sqrt(a * inv) for a in act]
    fa = 0.0
    for a in act:
        fa = fa + a
    ta = []
    for row in ("brow1", "brow2", "brow3"):
        b, s = p[L[row]], 0.0
        for i in range(n):
            s = s + b[i] * act[i]
        ta.append(s)
    return cmd, act, fa, ta


def build_function(n: int) -> ca.Function:
    """The kernel for ``n`` rotors: (u, p) → y (layout in this module)."""
    L = _p_layout(n)
    u = ca.SX.sym("u", N_U)
    p = ca.SX.sym("p", L["_size"].stop)
    ok, rs, att_err, qd = _attitude(u[U_Q:U_Q + 4], u[U_QSP:U_QSP + 4], u[U_YAWFF],
                                    ca.if_else(u[U_YAWFREE] > 0.5, 0.0, p[L["yaw_w"]][0]),
                                    p[L["att_gain"]], p[L["rate_lim"]])
    out, err, int_new, acc_new = _rate(
        u[U_RATES:U_RATES + 3], rs, u[U_DT], u[U_HOLD], u[U_SATP:U_SATP + 3],
        u[U_SATN:U_SATN + 3], u[U_INT:U_INT + 3], u[U_HASPREV], u[U_PREV:U_PREV + 3],
        u[U_ACC:U_ACC + 3], p, L)
    inertia = p[L["inertia"]]
    torque = [inertia[0] * out[0], inertia[1] * out[1], inertia[2] * out[2]]
    cmd, act, fa, ta = _mixer(u[U_THRUST], torque, p, L, n)
    y = ca.vertcat(ca.if_else(ok, 1.0, 0.0), *rs, *att_err, *qd, *out, *err, *int_new,
                   *acc_new, *torque, *cmd, *act, fa, *ta)
    return ca.Function(f"inner_loop_{n}", [u, p], [y])


class InnerLoopKernel:
    """Evaluates the compiled kernel for one cascade's attitude, rate and mixer objects."""

    def __init__(self, n_rotors: int, inertia_kgm2):
        self._n = n_rotors
        self._L = _p_layout(n_rotors)
        native = compile_function(build_function(n_rotors))
        self.available = native is not None   # interpreted SX would be slower than Python
        self._u = np.zeros(N_U)
        self._p = np.zeros(self._L["_size"].stop)
        self._y = np.zeros(30 + 2 * n_rotors)
        self._inertia = tuple(float(v) for v in inertia_kgm2)
        self._key: tuple = ()
        self.runs = 0   # samples the kernel computed (the rest went to the Python path)
        if native is not None:
            self._fn = native      # held: the buffer evaluates it
            self._buf, self._eval = native.buffer()
            self._buf.set_arg(0, memoryview(self._u))
            self._buf.set_arg(1, memoryview(self._p))
            self._buf.set_res(0, memoryview(self._y))

    def _load_params(self, att: AttitudeControl, rate: RateControl, mixer: Mixer) -> None:
        L, p = self._L, self._p
        ap, rp = att.params, rate.params
        p[L["att_gain"]] = att._gain
        p[L["rate_lim"]] = att._rate_lim
        p[L["yaw_w"]] = att._yaw_w
        p[L["kp"]], p[L["ki"]], p[L["kd"]] = rate._kp, rate._ki, rate._kd
        p[L["kff"]], p[L["ilim"]] = rate._kff, rate._ilim
        p[L["dgyro_fc"]] = rp.dgyro_cutoff_hz
        p[L["inertia"]] = self._inertia
        p[L["t_max"]] = mixer._t_max
        p[L["inv_t_max"]] = 1.0 / mixer._t_max
        p[L["airmode"]] = 1.0 if mixer.params.airmode else 0.0
        p[L["col_thr"]], p[L["col_roll"]] = mixer._col_thr, mixer._col_roll
        p[L["col_pitch"]], p[L["col_yaw"]] = mixer._col_pitch, mixer._col_yaw
        p[L["thresh"]] = mixer._thresh
        p[L["brow1"]], p[L["brow2"]], p[L["brow3"]] = mixer._brows[1:]
        self._key = (ap, rp, mixer.params, mixer._col_thr, rate._kp)

    def update(self, att: AttitudeControl, rate: RateControl, mixer: Mixer, q, q_sp,
               yaw_ff: float, rates, dt_s: float, hold: bool, thrust_n: float):
        """(attitude, rate, torque, mixer) results of one armed sample, adopted by the three
        objects, or None (nothing changed) where the Python path must run."""
        ap, rp, mp = att._p, rate._p, mixer._p
        if ap.roll_relay_radps > 0.0 or ap.pitch_relay_radps > 0.0:
            return None
        k = self._key
        if (not k or k[0] is not ap or k[1] is not rp or k[2] is not mp
                or k[3] is not mixer._col_thr or k[4] is not rate._kp):
            self._load_params(att, rate, mixer)
        if not (_isfinite(yaw_ff) and not att.yaw_free):
            yaw_ff = 0.0
        prev = rate._rate_prev
        integ, acc = rate._int, rate._acc
        mst = mixer._status
        sp, sn = mst.sat_pos, mst.sat_neg
        if not _isfinite(q[0] + q[1] + q[2] + q[3] + q_sp[0] + q_sp[1] + q_sp[2] + q_sp[3]
                         + rates[0] + rates[1] + rates[2] + dt_s + thrust_n):
            return None
        u = self._u
        u[:] = (*q, *q_sp, yaw_ff, *rates, dt_s if dt_s > 0.0 else 0.0, 1.0 if hold else 0.0,
                1.0 if sp[0] else 0.0, 1.0 if sp[1] else 0.0, 1.0 if sp[2] else 0.0,
                1.0 if sn[0] else 0.0, 1.0 if sn[1] else 0.0, 1.0 if sn[2] else 0.0,
                thrust_n, *integ, 0.0 if prev is None else 1.0,
                *(prev if prev is not None else (0.0, 0.0, 0.0)), *acc,
                1.0 if att.yaw_free else 0.0)
        self._eval()
        y = self._y.tolist()
        if y[0] != 1.0 or not _isfinite(sum(y)):
            return None
        n = self._n
        rs, err_att, qd = tuple(y[1:4]), tuple(y[4:7]), tuple(y[7:11])
        out, err, integ_new, acc_new = tuple(y[11:14]), tuple(y[14:17]), y[17:20], tuple(y[20:23])
        tx, ty, tz = torque = tuple(y[23:26])
        cmd, act = tuple(y[26:26 + n]), tuple(y[26 + n:26 + 2 * n])
        fa = y[26 + 2 * n]
        ta = tuple(y[27 + 2 * n:30 + 2 * n])
        ast = AttitudeControlStatus(True, rs, err_att, qd)
        rst = RateControlStatus(True, out, err, tuple(integ_new), acc_new)
        ux, uy, uz = tx - ta[0], ty - ta[1], tz - ta[2]
        f = thrust_n
        mst = MixerStatus(True, True, cmd, act, f, torque, fa, ta,
                          (ux > _TOL, uy > _TOL, uz > _TOL), (ux < -_TOL, uy < -_TOL, uz < -_TOL),
                          f - fa > _TOL, f - fa < -_TOL)
        att.adopt(ast)
        rate.adopt(rst, integ_new, (float(rates[0]), float(rates[1]), float(rates[2])))
        mixer.adopt(mst)
        self.runs += 1
        return ast, rst, torque, mst
