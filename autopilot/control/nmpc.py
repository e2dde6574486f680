"""Nonlinear MPC of the NMPC chapter (*Quadrotor Controllers*) on the 12-state model of the
quadrotor modelling paper and the chapter, with a PID watchdog.

Model (``nmpc_model``): state x = [p_ned (m), v_ned (m/s), φ θ ψ (rad, 3-2-1 Euler), p q r
(rad/s, FRD)], input u = the four rotor thrusts (N, PX4 quad-X order):

    ṗ = v
    v̇ = R(φ,θ,ψ)·(0, 0, −ΣT)/m − R·D·Rᵀ·v/m + (0, 0, g)          (modelling paper eq. 1 + drag)
    (φ̇, θ̇, ψ̇) = W(φ, θ)·(p, q, r)                                  (Euler kinematics)
    I·ω̇ = τ(T) − ω × I·ω − c_ω·ω                                    (Euler's equation)

with τ(T) from the airframe's effectiveness matrix (arm positions and d/b, the same matrix the
mixer inverts) — the quadrotor modelling paper's U₂..U₄ = b·l·(ω²…) in thrust form. Left out on
purpose: the rotor gyroscopic term (J_r·Ω·q with Ω the net rotor speed, nearly zero for a balanced
quad; it needs √T, whose derivative is infinite at T = 0) and the 30 ms motor lag (it would add four
states; the rate limit below keeps the inputs within what the rotors can follow).

Problem (the NMPC chapter): prediction horizon N = 18 (QS_NMPC_N), control horizon 2 (QS_NMPC_NC:
u(k) free, u(k+1) = … = u(k+N−1), MATLAB nlmpc's blocking), sample time QS_NMPC_TS; cost

    Σ_{j=1..N} Σ_i w_i²·(x_j,i − x_ref,i)² + Σ_{j=0..N−1} w_u²·|u_j − u_hover|² + Σ w_Δu²·|Δu_j|²

with weights per group (QS_NMPC_W_*); QS_NMPC_STATES = 6 drops the velocity and body-rate terms
(the NMPC chapter's second case: positions and angles only). Bounds: T_min ≤ T ≤ T_max (the
airframe's b·ω_max²) and |ΔT| ≤ QS_NMPC_DT_MAX·Ts (60 N/s: about what a rotor with τ = 30 ms can
follow from hover to full thrust).

Weights: the NMPC chapter keeps MATLAB nlmpc's defaults, 1 on every output and 0.1 on the inputs and
their rates, on its own (rpm², unscaled) variables. In SI units and on this airframe those
weights make a 1 m step crawl (0.44 m after 6 s at Ts = 0.02 s: the velocity term forbids
moving), and a rate weight of 1 with a lighter velocity weight overshoots by 33–107 %. Measured on
the simulator (1 m step in x, bench/controllers.py's setup): w_vel = 0.3, w_att = 0.3,
w_rate = 0.1 at Ts = 0.04 s gives rise 1.35 s, overshoot 0.1 %, settling 1.67 s; the input
weights stay at the chapter's 0.1 (1/N).

Solver: single shooting over the 4·NC = 8 inputs (RK4, one step per sample) and a Gauss–Newton
SQP (the cost is a sum of squares, so JᵀJ is the Hessian model) whose QPs go to qpOASES through
casadi's conic interface; at most QS_NMPC_ITER iterations (1 = a real-time iteration, which
flies the same step at half the cost), warm-started from the previous solution shifted by one
sample. The QP has 8 variables whatever N is, so a solve costs about a millisecond (p50 0.9 ms,
p99 < 3 ms measured on this machine) — far inside the p99 ≤ 10 ms target.

Sample time QS_NMPC_TS (default 0.04 s = 25 Hz, every 10th IMU sample): with the chapter's N = 18
the horizon is N·Ts, and it must span the translational response (≈ 1 s), not only the attitude
one. At 0.02 s (0.36 s ahead) the same step rises in 2.1 s instead of 1.35 s; 0.05 s flies about
as well as 0.04 s (rise 1.32 s, 1.5 % overshoot); at the NMPC chapter's 0.1 s (with its weights) the
attitude, sampled far slower than its 30 ms actuator, lets the altitude drift 0.6 m in 6 s.
50 Hz remains possible (the solve fits), it just flies worse with N = 18.

Watchdog (``NmpcCascade``): each solve's wall time is measured with the ``clock`` its owner
passes in (the autopilot node gives its performance counter; none given: solve times are NaN
and only failed solves count) and compared with QS_NMPC_BUDGET; a failed solve (QP failure,
non-finite result) or an over-budget one switches to the cascaded PID (fallback = True) and
queues a STATUSTEXT line. The NMPC is retried after QS_NMPC_RETRY seconds (0 = only after
disarming).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from quadsitl.airframe import GRAVITY_MPS2, Airframe, load_airframe
from quadsitl.c_stdout import quiet_stdout
from quadsitl.paramspec import param

from ._fmath import quat4
from .cascade import CascadedPid, CascadeStatus, TrajectorySetpoint, VehicleState
from .channel_models import wrap_pi
from .mixer import effectiveness_matrix

_isfinite = math.isfinite
N_X, N_U = 12, 4
IX_POS, IX_VEL, IX_ATT, IX_RATE = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)
_ZERO_X = np.zeros(N_X)


@dataclass(frozen=True)
class NmpcParams:
    ts_s: float = param("QS_NMPC_TS", 0.04, 0.004, 0.2, "s",
                        "NMPC sample time (a whole number of IMU periods)")
    horizon: int = param("QS_NMPC_N", 18, 2, 60, "", "prediction horizon, samples",
                         is_int=True)
    control_horizon: int = param("QS_NMPC_NC", 2, 1, 10, "",
                                 "control horizon: free moves, the last one held", is_int=True)
    states: int = param("QS_NMPC_STATES", 12, 6, 12, "",
                        "cost on 12 states, or 6 (positions and angles only)", is_int=True)
    w_pos: float = param("QS_NMPC_W_POS", 1.0, 0.0, 1e3, "1/m", "weight of position errors")
    w_vel: float = param("QS_NMPC_W_VEL", 0.3, 0.0, 1e3, "s/m", "weight of velocity errors")
    w_att: float = param("QS_NMPC_W_ATT", 0.3, 0.0, 1e3, "1/rad", "weight of angle errors")
    w_rate: float = param("QS_NMPC_W_RATE", 0.1, 0.0, 1e3, "s/rad", "weight of body rates")
    w_u: float = param("QS_NMPC_W_U", 0.1, 0.0, 1e3, "1/N",
                       "weight of rotor thrust minus hover thrust")
    w_du: float = param("QS_NMPC_W_DU", 0.1, 0.0, 1e3, "1/N", "weight of thrust changes")
    thrust_min_n: float = param("QS_NMPC_T_MIN", 0.0, 0.0, 100.0, "N",
                                "lowest rotor thrust the NMPC may command")
    dthrust_max_nps: float = param("QS_NMPC_DT_MAX", 60.0, 0.1, 10000.0, "N/s",
                                   "rotor thrust rate limit")
    max_iter: int = param("QS_NMPC_ITER", 2, 1, 20, "",
                          "Gauss-Newton SQP iterations per sample (1 = real-time iteration)",
                          is_int=True)
    budget_ms: float = param("QS_NMPC_BUDGET", 10.0, 0.0, 1000.0, "ms",
                             "solve time above which the PID takes over")
    retry_s: float = param("QS_NMPC_RETRY", 0.0, 0.0, 600.0, "s",
                           "retry the NMPC this long after a fallback (0 = after disarm)")
    pid_landing: int = param("QS_NMPC_LAND", 1, 0, 1, "",
                             "1: the PID flies velocity-only descents (landing)", is_int=True)


def euler_rotation(phi, theta, psi):
    """R = Rz(ψ)·Ry(θ)·Rx(φ), body FRD → NED (casadi or float)."""
    cf, sf = ca.cos(phi), ca.sin(phi)
    ct, st = ca.cos(theta), ca.sin(theta)
    cs, ss = ca.cos(psi), ca.sin(psi)
    return ca.vertcat(
        ca.horzcat(ct * cs, sf * st * cs - cf * ss, cf * st * cs + sf * ss),
        ca.horzcat(ct * ss, sf * st * ss + cf * cs, cf * st * ss - sf * cs),
        ca.horzcat(-st, sf * ct, cf * ct))


def nmpc_model(af: Airframe) -> ca.Function:
    """ẋ = f(x, u) of the 12-state model (see the module docstring)."""
    x = ca.SX.sym("x", N_X)
    u = ca.SX.sym("u", N_U)
    b = af.body
    m = b.mass_kg
    eff = ca.DM(effectiveness_matrix(af))
    ftq = eff @ u
    phi, theta, psi = x[6], x[7], x[8]
    w = x[IX_RATE]
    r_nb = euler_rotation(phi, theta, psi)
    drag = ca.diag(ca.DM([b.drag_x_nspm, b.drag_y_nspm, b.drag_z_nspm]))
    v = x[IX_VEL]
    acc = (r_nb @ ca.vertcat(0, 0, -ftq[0]) - r_nb @ (drag @ (r_nb.T @ v))) / m \
        + ca.vertcat(0, 0, GRAVITY_MPS2)
    sf, cf = ca.sin(phi), ca.cos(phi)
    tt, ct = ca.tan(theta), ca.cos(theta)
    p_, q_, r_ = w[0], w[1], w[2]
    eul_dot = ca.vertcat(p_ + (q_ * sf + r_ * cf) * tt, q_ * cf - r_ * sf, (q_ * sf + r_ * cf) / ct)
    inertia = ca.DM(np.diag(af.inertia_diag_kgm2))
    inv_inertia = ca.DM(np.diag([1.0 / i for i in af.inertia_diag_kgm2]))
    w_dot = inv_inertia @ (ftq[1:4] - ca.cross(w, inertia @ w) - b.angular_drag_nmsprad * w)
    return ca.Function("nmpc_f", [x, u], [ca.vertcat(v, acc, eul_dot, w_dot)])


def state_from_vehicle(pos_ned_m, vel_ned_mps, q_wxyz, rates_frd_radps) -> np.ndarray:
    """The 12-state vector of a VehicleState (3-2-1 Euler angles from the quaternion)."""
    w, x, y, z = quat4(q_wxyz)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    pitch = math.asin(s)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.array([*(float(v) for v in pos_ned_m), *(float(v) for v in vel_ned_mps),
                     roll, pitch, yaw, *(float(v) for v in rates_frd_radps)])


@dataclass(slots=True)
class NmpcResult:
    ok: bool                 # solved (QPs succeeded, result finite)
    u0_n: np.ndarray         # rotor thrusts to apply now (N)
    plan_n: np.ndarray       # NC × 4 planned thrust blocks
    solve_time_s: float      # wall time of this solve (clock)
    iterations: int
    cost: float              # ‖r‖² at the returned plan's linearisation
    message: str             # "" or why it failed


class NmpcSolver:
    """Gauss–Newton single-shooting NMPC (pure apart from timing the solve with ``clock``)."""

    def __init__(self, airframe: Airframe, params: NmpcParams | None = None,
                 clock=None):
        self.airframe = airframe
        self.clock = clock
        self.t_max_n = airframe.max_rotor_thrust_n
        self.u_hover_n = airframe.body.mass_kg * GRAVITY_MPS2 / len(airframe.rotors)
        self.params = params if params is not None else NmpcParams()

    @property
    def params(self) -> NmpcParams:
        return self._p

    @params.setter
    def params(self, p: NmpcParams) -> None:
        if p.control_horizon > p.horizon:
            raise ValueError("control horizon longer than the prediction horizon")
        if p.thrust_min_n >= self.t_max_n:
            raise ValueError("QS_NMPC_T_MIN must be below the rotors' maximum thrust")
        self._p = p
        self._build()
        self.warm_up()

    def _build(self) -> None:
        p = self._p
        f = nmpc_model(self.airframe)
        n, nc, ts = p.horizon, p.control_horizon, p.ts_s
        x0 = ca.SX.sym("x0", N_X)
        uu = ca.SX.sym("U", N_U * nc)
        xref = ca.SX.sym("xref", N_X)
        xref_d1 = ca.SX.sym("xref_d1", N_X)      # the reference's rate of change …
        xref_d2 = ca.SX.sym("xref_d2", N_X)      # … and its second derivative (the preview)
        wx = ca.SX.sym("wx", N_X)
        uprev = ca.SX.sym("uprev", N_U)
        blocks = [uu[N_U * i:N_U * (i + 1)] for i in range(nc)]
        res = []
        xk = x0
        for j in range(n):
            uj = blocks[min(j, nc - 1)]
            k1 = f(xk, uj)
            k2 = f(xk + 0.5 * ts * k1, uj)
            k3 = f(xk + 0.5 * ts * k2, uj)
            k4 = f(xk + ts * k3, uj)
            xk = xk + (ts / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
            tj = (j + 1) * ts
            res.append(wx * (xk - (xref + tj * xref_d1 + (0.5 * tj * tj) * xref_d2)))
        for i in range(nc):
            span = 1 if i < nc - 1 else n - (nc - 1)
            res.append(math.sqrt(span) * p.w_u * (blocks[i] - self.u_hover_n))
        prev = uprev
        for i in range(nc):
            res.append(p.w_du * (blocks[i] - prev))
            prev = blocks[i]
        r = ca.vertcat(*res)
        jac = ca.jacobian(r, uu)
        # Interpreted: compiled to C (quadsitl.compiled_kernel) it took 25 s to build and the
        # solve was no faster (measured: p50 0.99 ms either way; the QP and Python dominate).
        self._fun = ca.Function("nmpc_res", [x0, uu, xref, xref_d1, xref_d2, wx, uprev],
                                [r, jac])
        nv = N_U * nc
        a = np.zeros((N_U * (nc - 1), nv))
        for i in range(1, nc):
            for k in range(N_U):
                a[N_U * (i - 1) + k, N_U * i + k] = 1.0
                a[N_U * (i - 1) + k, N_U * (i - 1) + k] = -1.0
        self._a = a
        with quiet_stdout():
            self._qp = ca.conic("nmpc_qp", "qpoases",
                                {"h": ca.DM.ones(nv, nv).sparsity(),
                                 "a": ca.DM(a).sparsity() if a.size else ca.Sparsity(0, nv)},
                                {"printLevel": "none", "error_on_fail": False})
        self._nv = nv
        self._du_max = p.dthrust_max_nps * ts
        wp, wv, wa, wr = p.w_pos, p.w_vel, p.w_att, p.w_rate
        if p.states < 12:
            wv = wr = 0.0
        self.weights = np.array([wp] * 3 + [wv] * 3 + [wa] * 3 + [wr] * 3)

    def warm_up(self) -> None:
        """Solve once from hover: the first call's one-off costs (allocation, the QP solver's
        set-up) are paid here, at build time, not by the watchdog in flight."""
        x = np.zeros(N_X)
        self.reset()
        self.solve(x, x, np.full(N_U, self.u_hover_n))
        self.reset()

    def reset(self, u_prev_n=None) -> None:
        """Forget the warm start; plan from ``u_prev_n`` (default hover) next time."""
        u = np.full(N_U, self.u_hover_n) if u_prev_n is None else np.asarray(u_prev_n, float)
        self._guess = np.tile(u, self._p.control_horizon)

    def _project(self, uu: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        lo, hi, d = self._p.thrust_min_n, self.t_max_n, self._du_max
        out = uu.copy()
        prev = u_prev
        for i in range(self._p.control_horizon):
            blk = out[N_U * i:N_U * (i + 1)]
            blk = np.clip(blk, np.maximum(lo, prev - d), np.minimum(hi, prev + d))
            out[N_U * i:N_U * (i + 1)] = blk
            prev = blk
        return out

    def _since(self, t0: float) -> float:
        """Wall time since ``t0`` on the owner's clock (NaN without one)."""
        return self.clock() - t0 if self.clock is not None else math.nan

    def solve(self, x0, x_ref, u_prev_n, weight_mask=None, x_ref_d1=None,
              x_ref_d2=None) -> NmpcResult:
        """Plan from state ``x0`` towards ``x_ref`` (12-vectors; x_ref's yaw within π of x0's),
        given the thrusts applied last (``u_prev_n``). ``weight_mask`` (12, 0/1) removes terms,
        e.g. the position of an axis that is only velocity-controlled. ``x_ref_d1`` and
        ``x_ref_d2`` (12-vectors, default 0) preview a moving reference: at the horizon's
        step j, t = (j+1)·Ts ahead, it is x_ref + t·d1 + t²/2·d2."""
        t0 = self.clock() if self.clock is not None else math.nan
        p = self._p
        lo, hi, d = p.thrust_min_n, self.t_max_n, self._du_max
        u_prev = np.clip(np.asarray(u_prev_n, dtype=float), lo, hi)
        x0 = np.asarray(x0, dtype=float)
        x_ref = np.asarray(x_ref, dtype=float)
        d1 = _ZERO_X if x_ref_d1 is None else np.asarray(x_ref_d1, dtype=float)
        d2 = _ZERO_X if x_ref_d2 is None else np.asarray(x_ref_d2, dtype=float)
        wx = self.weights if weight_mask is None else self.weights * np.asarray(weight_mask)
        if not (np.all(np.isfinite(x0)) and np.all(np.isfinite(x_ref))
                and np.all(np.isfinite(d1)) and np.all(np.isfinite(d2))
                and np.all(np.isfinite(u_prev))):
            return self._fail(t0, "non-finite state or reference")
        uu = self._project(self._guess, u_prev)
        nc = p.control_horizon
        it, cost = 0, math.nan
        for it in range(1, p.max_iter + 1):
            r, jac = self._fun(x0, uu, x_ref, d1, d2, wx, u_prev)
            r = np.asarray(r).ravel()
            jac = np.asarray(jac)
            cost = float(r @ r)
            h = jac.T @ jac + 1e-9 * np.eye(self._nv)
            g = jac.T @ r
            if not (np.all(np.isfinite(h)) and np.all(np.isfinite(g))):
                return self._fail(t0, "non-finite model evaluation", it)
            lbx = lo - uu
            ubx = hi - uu
            lbx[:N_U] = np.maximum(lbx[:N_U], u_prev - d - uu[:N_U])
            ubx[:N_U] = np.minimum(ubx[:N_U], u_prev + d - uu[:N_U])
            args = dict(h=h, g=g, lbx=lbx, ubx=ubx)
            if nc > 1:
                diff = uu[N_U:] - uu[:-N_U]
                args.update(a=self._a, lba=-d - diff, uba=d - diff)
            sol = self._qp(**args)
            if not self._qp.stats()["success"]:
                return self._fail(t0, "QP failed: " + str(self._qp.stats().get("return_status")),
                                  it)
            step = np.asarray(sol["x"]).ravel()
            if not np.all(np.isfinite(step)):
                return self._fail(t0, "non-finite QP step", it)
            uu = self._project(uu + step, u_prev)
            if np.max(np.abs(step)) < 1e-4:
                break
        plan = uu.reshape(nc, N_U)
        # warm start: the plan shifted by one sample (blocks move up, the last is repeated)
        self._guess = np.concatenate([uu[N_U:], uu[-N_U:]]) if nc > 1 else uu.copy()
        return NmpcResult(True, plan[0].copy(), plan, self._since(t0), it, cost, "")

    def _fail(self, t0, message: str, it: int = 0) -> NmpcResult:
        self.reset()
        nan4 = np.full(N_U, math.nan)
        return NmpcResult(False, nan4, np.full((self._p.control_horizon, N_U), math.nan),
                          self._since(t0), it, math.nan, message)


ACTIVE_NMPC, ACTIVE_PID = 0, 1


@dataclass(slots=True)
class NmpcCascadeStatus:
    motor_cmd: tuple
    armed: bool
    landed: bool
    active: int                  # ACTIVE_NMPC or ACTIVE_PID
    fallback: bool               # the watchdog handed control to the cascaded PID
    nmpc_ran: bool               # a solve happened in this call
    solve_ok: bool               # last solve succeeded
    solve_time_s: float          # last solve's wall time (NaN before the first)
    iterations: int
    cost: float
    rotor_thrust_sp_n: tuple     # thrusts behind motor_cmd
    thrust_sp_n: float           # their sum (collective)
    message: str | None          # STATUSTEXT to send, only in the call where it arose
    cascade: CascadeStatus | None   # the PID's status when it flew this call
    pid_reason: str = ""         # why the PID flies: "ground", "landing", "fallback" ("": NMPC)

    @property
    def solved(self) -> bool:
        return self.nmpc_ran

    @property
    def torque_sp_frd_nm(self) -> tuple:
        """The PID's torque when it flew; the NMPC plans rotor thrusts, no torque (NaN)."""
        return self.cascade.torque_sp_frd_nm if self.cascade is not None else (math.nan,) * 3


class NmpcCascade:
    """NMPC in flight, the cascaded PID on the ground and as watchdog fallback.

    Same ``update(state, setpoint, dt_s, landed, armed)`` as ``CascadedPid``. The NMPC solves
    every QS_NMPC_TS (motor commands held in between). On the ground (landed or disarmed) the
    PID flies — the model has no ground contact — and the NMPC takes over once airborne, from
    the rotor thrusts the PID allocated last; for the same reason the PID flies the final
    descent of a landing (a velocity-only vertical setpoint going down, QS_NMPC_LAND). Pass
    ``fallback`` to share an existing ``CascadedPid`` (e.g. the node's)."""

    def __init__(self, airframe: Airframe | None = None, params: NmpcParams | None = None,
                 fallback: CascadedPid | None = None, clock=None):
        af = airframe if airframe is not None else load_airframe()
        self.airframe = af
        self.cascade = fallback if fallback is not None else CascadedPid(af)
        self.solver = NmpcSolver(af, params, clock)
        self._t_max = af.max_rotor_thrust_n
        self._events: list[str] = []
        self.reset()

    @property
    def params(self) -> NmpcParams:
        return self.solver.params

    @params.setter
    def params(self, p: NmpcParams) -> None:
        self.solver.params = p
        self._t_acc = math.inf

    def reset(self) -> None:
        self.cascade.reset()
        self.solver.reset()
        self.fallback = False
        self._t_fallback = 0.0
        self._active = ACTIVE_PID
        self._t_acc = math.inf
        self._u = np.full(N_U, self.solver.u_hover_n)
        self._cmd = (0.0,) * N_U
        self._last = None
        self._status = None

    def status(self) -> NmpcCascadeStatus | None:
        return self._status

    def take_over(self, rotor_thrust_n) -> None:
        """Another controller flew until now with these rotor thrusts (N): the next solve
        starts from them, as after the PID's own ground phase."""
        u = np.array([float(v) for v in rotor_thrust_n])
        if u.shape == (N_U,) and np.isfinite(u).all():
            self._u = u
        self._active = ACTIVE_PID

    def take_events(self) -> list[str]:
        """STATUSTEXT lines queued since the last call."""
        out, self._events = self._events, []
        return out

    def _cmds(self, thrusts) -> tuple:
        inv = 1.0 / self._t_max
        return tuple(0.0 if not t > 0.0 else (1.0 if t >= self._t_max else math.sqrt(t * inv))
                     for t in thrusts)

    def _reference(self, state: VehicleState, sp: TrajectorySetpoint, x0: np.ndarray):
        """(x_ref, weight mask, d1, d2): the setpoint now and its preview over the horizon.

        A trajectory setpoint carries its velocity and acceleration (PX4's trajectory_setpoint,
        the mission's jerk-limited setpoint, an offboard path), so the reference is
        extrapolated with them: position p + v·t + a·t²/2, velocity v + a·t, yaw ψ + ψ̇·t, and
        roll and pitch the tilt that makes the acceleration (at hover thrust). Held constant
        instead, the NMPC trailed a 5 m circle by 0.57 s (the PID, fed the same feed-forward,
        keeps up)."""
        ref = np.zeros(N_X)
        mask = np.ones(N_X)
        d1 = np.zeros(N_X)
        d2 = np.zeros(N_X)
        acc = [0.0, 0.0, 0.0]
        for i in range(3):
            ps, vs, a = (float(sp.pos_ned_m[i]), float(sp.vel_ned_mps[i]),
                         float(sp.acc_ned_mps2[i]))
            vs = vs if _isfinite(vs) else 0.0
            a = a if _isfinite(a) else 0.0
            acc[i] = a
            if _isfinite(ps):
                ref[i] = ps
                d1[i], d2[i] = vs, a
            else:
                ref[i] = x0[i]
                mask[i] = 0.0
            ref[3 + i] = vs
            d1[3 + i] = a
        yaw_sp = float(sp.yaw_rad)
        ref[8] = x0[8] + (wrap_pi(yaw_sp - x0[8]) if _isfinite(yaw_sp) else 0.0)
        yaw_rate = float(sp.yaw_rate_radps)
        if _isfinite(yaw_rate) and _isfinite(yaw_sp):
            d1[8] = yaw_rate
        if acc[0] or acc[1]:
            # thrust along a − g: small-angle roll and pitch in the heading frame
            c, s_ = math.cos(ref[8]), math.sin(ref[8])
            fwd = c * acc[0] + s_ * acc[1]
            right = -s_ * acc[0] + c * acc[1]
            up = GRAVITY_MPS2 - acc[2]
            if up > 1.0:
                ref[6] = math.atan2(right, up)
                ref[7] = -math.atan2(fwd, up)
        return ref, mask, d1, d2

    def _run_pid(self, state, setpoint, dt_s, landed, armed, reason, message=None,
                 solved=False):
        cst = self.cascade.update(state, setpoint, dt_s, landed=landed, armed=armed)
        self._u = np.array(cst.mixer.rotor_thrust_n, dtype=float)
        self._active = ACTIVE_PID
        self._t_acc = math.inf
        last = self._last
        st = self._status = NmpcCascadeStatus(
            cst.motor_cmd, armed, landed, ACTIVE_PID, self.fallback, solved,
            last.ok if last is not None else True,
            last.solve_time_s if last is not None else math.nan,
            last.iterations if last is not None else 0,
            last.cost if last is not None else math.nan,
            tuple(cst.mixer.rotor_thrust_n), cst.mixer.thrust_n, message, cst, reason)
        return st

    def update(self, state: VehicleState, setpoint: TrajectorySetpoint, dt_s: float,
               landed: bool = False, armed: bool = True) -> NmpcCascadeStatus:
        p = self.solver.params
        if not armed:
            self.fallback = False
        if landed or not armed:
            self.solver.reset()
            return self._run_pid(state, setpoint, dt_s, landed, armed, "ground")
        if p.pid_landing and not _isfinite(float(setpoint.pos_ned_m[2])) \
                and float(setpoint.vel_ned_mps[2]) > 0.0:
            # landing: the model knows no ground, so it would hover on its gear; the PID's
            # integrator winds the thrust down, which is what the land detector waits for
            if self._active == ACTIVE_NMPC:
                self.cascade.reset()
            return self._run_pid(state, setpoint, dt_s, landed, armed, "landing")
        dt_ok = _isfinite(dt_s) and dt_s > 0.0
        if self.fallback:
            if dt_ok:
                self._t_fallback += dt_s
            if not (p.retry_s > 0.0 and self._t_fallback >= p.retry_s):
                return self._run_pid(state, setpoint, dt_s, landed, armed, "fallback")
            self.fallback = False
            self._events.append("NMPC resumed")
            self.solver.reset(self._u)
        if self._active == ACTIVE_PID:
            self.solver.reset(self._u)         # take over from the PID's last allocation
            self._t_acc = math.inf
        if dt_ok:
            self._t_acc += dt_s
        solved = False
        message = None
        if self._t_acc >= p.ts_s - 0.5 * (dt_s if dt_ok else 0.0):
            self._t_acc = 0.0
            x0 = state_from_vehicle(state.pos_ned_m, state.vel_ned_mps, state.q_wxyz,
                                    state.rates_frd_radps)
            ref, mask, d1, d2 = self._reference(state, setpoint, x0)
            res = self._last = self.solver.solve(x0, ref, self._u, mask, d1, d2)
            solved = True
            budget = p.budget_ms * 1e-3
            if not res.ok or res.solve_time_s > budget:
                why = res.message if not res.ok else \
                    f"solve {res.solve_time_s * 1e3:.1f} ms > {p.budget_ms:.1f} ms budget"
                message = f"NMPC fallback: {why}"[:50]     # STATUSTEXT holds 50 chars
                self._events.append(message)
                self.fallback = True
                self._t_fallback = 0.0
                self.cascade.reset()
                return self._run_pid(state, setpoint, dt_s, landed, armed, "fallback", message,
                                     True)
            self._u = res.u0_n
            self._cmd = self._cmds(self._u)
        self._active = ACTIVE_NMPC
        last = self._last
        st = self._status = NmpcCascadeStatus(
            self._cmd, armed, landed, ACTIVE_NMPC, False, solved, last.ok, last.solve_time_s,
            last.iterations, last.cost, tuple(float(v) for v in self._u), float(self._u.sum()),
            message, None)
        return st
