"""Newton–Euler 6-DOF quad-X model, written once in casadi and compiled to a fast stepper.

State x (17): position NED (m), velocity NED (m/s), attitude quaternion [w,x,y,z] body FRD → NED,
body rates FRD (rad/s), rotor speeds (rad/s, PX4 motor order).
Input u (17): motor commands [0, 1] (4), wind velocity NED (3, m/s), external force NED (3, N),
external torque FRD (3, N·m), motor efficiency multipliers (4, 0 = failed rotor).

Physics (the quadrotor modelling paper's eq. (1)-(2) and the predictive-PID paper, generalised to a
full rigid body):
- rotor i: commanded speed ω_max·sqrt(f·c_i² + (1−f)·c_i) (PX4's thrust model, f =
  ``rotor.thrust_model_factor``; f = 1, the default, is c_i·ω_max: speed linear in the command)
  with first-order lag τ; thrust T_i = e_i·b·ω_i² along −z_body, so the steady static thrust is
  T_max·(f·c_i² + (1−f)·c_i); drag torque e_i·d·ω_i² about +z_body for CCW rotors (−z for CW);
- Euler's equation I·ω̇ = τ − ω×(I·ω) − ω×h_r − ḣ_r with h_r = J_r·Σ(−s_i·ω_i)·z_body the rotors'
  angular momentum (s_i = +1 CCW: its spin vector points up, −z_body), which is the quadrotor
  modelling paper's gyroscopic term −(J_r/I_x)·θ̇·Ω, +(J_r/I_y)·φ̇·Ω with Ω = Σ(−s_i·ω_i);
- linear aerodynamic drag on the air-relative velocity in body axes, rotational damping;
- gravity; four spring-damper feet with Coulomb-limited viscous friction on flat ground at
  NED z = 0, so the vehicle rests on its gear, cannot sink, and tips realistically.

The model is one casadi expression; ``build_stepper`` unrolls RK4 substeps (quaternion
renormalised after each) into a single compiled function evaluated through a zero-copy buffer,
because a Python-level integrator would cost ~100× more per step.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from quadsitl.airframe import GRAVITY_MPS2, Airframe
from quadsitl.compiled_kernel import compile_function

N_STATE = 17
N_INPUT = 17
IX_POS, IX_VEL, IX_QUAT, IX_RATE, IX_ROTOR = (slice(0, 3), slice(3, 6), slice(6, 10),
                                             slice(10, 13), slice(13, 17))
IU_CMD, IU_WIND, IU_FORCE, IU_TORQUE, IU_EFF = (slice(0, 4), slice(4, 7), slice(7, 10),
                                               slice(10, 13), slice(13, 17))


def _dcm(q):
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        ca.horzcat(2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        ca.horzcat(2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def _quat_rate(q, w):
    """q̇ = ½ q ⊗ (0, ω)."""
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    p, r_, s = w[0], w[1], w[2]
    return 0.5 * ca.vertcat(
        -qx * p - qy * r_ - qz * s,
        qw * p + qy * s - qz * r_,
        qw * r_ - qx * s + qz * p,
        qw * s + qx * r_ - qy * p,
    )


@dataclass(frozen=True)
class ModelTerms:
    """Symbolic pieces of the model, exposed for tests and for model-based controllers."""
    x: ca.SX
    u: ca.SX
    xdot: ca.SX
    specific_force_frd: ca.SX  # non-gravitational acceleration in body axes (what an IMU reads)
    max_penetration_m: ca.SX   # deepest foot below ground (≤ 0 when airborne)
    gyro_torque_frd: ca.SX     # −ω×h_r, the rotor gyroscopic torque alone


def model_terms(af: Airframe) -> ModelTerms:
    x = ca.SX.sym("x", N_STATE)
    u = ca.SX.sym("u", N_INPUT)
    v = x[IX_VEL]
    q = x[IX_QUAT]
    w = x[IX_RATE]
    omega = x[IX_ROTOR]
    cmd = ca.fmin(ca.fmax(u[IU_CMD], 0.0), 1.0)
    wind = u[IU_WIND]
    f_ext_ned = u[IU_FORCE]
    tau_ext = u[IU_TORQUE]
    eff = ca.fmax(u[IU_EFF], 0.0)

    body, rot = af.body, af.rotor
    m = body.mass_kg
    inertia = ca.diag(ca.vertcat(*af.inertia_diag_kgm2))
    inertia_inv = ca.diag(ca.vertcat(*[1.0 / i for i in af.inertia_diag_kgm2]))
    r_nb = _dcm(q)

    f = rot.thrust_model_factor
    if f == 1.0:   # speed linear in the command: the original expression, the same C and bits
        omega_cmd = cmd * rot.max_speed_radps
    else:          # static thrust b·ω² = T_max·(f·c² + (1−f)·c)
        omega_cmd = rot.max_speed_radps * ca.sqrt(cmd * (f * cmd + (1.0 - f)))
    omega_dot = (omega_cmd - omega) / rot.time_constant_s
    omega_sq = omega * omega
    thrust = eff * rot.thrust_coeff_nprs2 * omega_sq
    drag_torque = eff * rot.drag_coeff_nmprs2 * omega_sq

    tau = ca.SX.zeros(3)
    for i, rp in enumerate(af.rotors):
        # r × (0, 0, −T) = (−y·T, x·T, 0)
        tau += ca.vertcat(-rp.y_m * thrust[i], rp.x_m * thrust[i], rp.spin_sign * drag_torque[i])
    f_body = ca.vertcat(0, 0, -ca.sum1(thrust))

    v_air_b = r_nb.T @ (v - wind)
    f_body += -ca.vertcat(body.drag_x_nspm, body.drag_y_nspm, body.drag_z_nspm) * v_air_b
    tau += -body.angular_drag_nmsprad * w

    spins = [rp.spin_sign for rp in af.rotors]
    h_z = sum(-s * omega[i] for i, s in enumerate(spins)) * rot.inertia_kgm2
    hdot_z = sum(-s * omega_dot[i] for i, s in enumerate(spins)) * rot.inertia_kgm2
    h_r = ca.vertcat(0, 0, h_z)
    gyro = -ca.cross(w, h_r)
    tau += gyro - ca.vertcat(0, 0, hdot_z)

    # Ground contact at the four feet.
    c = af.contact
    f_contact_ned = ca.SX.zeros(3)
    penetrations = []
    for sx in (1.0, -1.0):
        for sy in (1.0, -1.0):
            foot_b = ca.vertcat(sx * c.foot_x_m, sy * c.foot_y_m, c.foot_z_m)
            p_foot = x[IX_POS] + r_nb @ foot_b
            v_foot = v + r_nb @ ca.cross(w, foot_b)
            pen = p_foot[2]
            penetrations.append(pen)
            normal = ca.if_else(pen > 0, ca.fmax(0.0, c.stiffness_npm * pen
                                                 + c.damping_nspm * v_foot[2]), 0.0)
            ft = -c.tangential_damping_nspm * v_foot[0:2]
            ft_norm = ca.sqrt(ft[0] ** 2 + ft[1] ** 2 + 1e-12)
            ft = ft * ca.fmin(1.0, c.friction_coeff * normal / ft_norm)
            f_foot_ned = ca.vertcat(ft[0], ft[1], -normal)
            f_contact_ned += f_foot_ned
            tau += ca.cross(foot_b, r_nb.T @ f_foot_ned)

    f_nongrav_ned = r_nb @ f_body + f_contact_ned + f_ext_ned
    acc_ned = f_nongrav_ned / m + ca.vertcat(0, 0, GRAVITY_MPS2)
    tau += tau_ext
    w_dot = inertia_inv @ (tau - ca.cross(w, inertia @ w))

    xdot = ca.vertcat(v, acc_ned, _quat_rate(q, w), w_dot, omega_dot)
    specific_force = r_nb.T @ f_nongrav_ned / m
    max_pen = ca.mmax(ca.vertcat(*penetrations))
    return ModelTerms(x, u, xdot, specific_force, max_pen, gyro)


def _rk4(f: ca.Function, x, u, h):
    k1 = f(x, u)
    k2 = f(x + 0.5 * h * k1, u)
    k3 = f(x + 0.5 * h * k2, u)
    k4 = f(x + h * k3, u)
    return x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


def _renormalise(x):
    q = x[IX_QUAT]
    return ca.vertcat(x[0:6], q / ca.norm_2(q), x[10:])


def derivative_function(af: Airframe) -> ca.Function:
    t = model_terms(af)
    return ca.Function("xdot", [t.x, t.u], [t.xdot, t.specific_force_frd, t.max_penetration_m,
                                           t.gyro_torque_frd])


def rk4_function(af: Airframe) -> ca.Function:
    """One RK4 step of symbolic length h, without renormalisation (for convergence tests)."""
    t = model_terms(af)
    f = ca.Function("f", [t.x, t.u], [t.xdot])
    h = ca.SX.sym("h")
    return ca.Function("rk4", [t.x, t.u, h], [_rk4(f, t.x, t.u, h)])


def build_step_function(af: Airframe, step_s: float, substeps: int) -> ca.Function:
    """x(k+1), specific force FRD and deepest foot penetration after one step of ``step_s``."""
    t = model_terms(af)
    f = ca.Function("f", [t.x, t.u], [t.xdot])
    out = ca.Function("out", [t.x, t.u], [t.specific_force_frd, t.max_penetration_m])
    h = step_s / substeps
    xk = t.x
    for _ in range(substeps):
        xk = _renormalise(_rk4(f, xk, t.u, h))
    sf, pen = out(xk, t.u)
    return ca.Function("step", [t.x, t.u], [xk, sf, pen])


class Stepper:
    """Zero-copy evaluation of the step function: write ``x`` and ``u``, call, read results.

    ``x`` is updated in place; ``specific_force_frd`` and ``penetration_m`` hold the outputs.
    ``compiled``: evaluate the function compiled to C (quadsitl.compiled_kernel), ~7× faster
    than casadi's SX virtual machine; falls back to the latter where no C compiler exists
    (``self.compiled`` tells which runs).
    """

    def __init__(self, af: Airframe, step_s: float, substeps: int, compiled: bool = True):
        self.step_s = step_s
        self.substeps = substeps
        self._fn = build_step_function(af, step_s, substeps)
        native = compile_function(self._fn) if compiled else None
        self.compiled = native is not None
        if native is not None:
            self._fn = native
        self.x = np.zeros(N_STATE)
        self.u = np.zeros(N_INPUT)
        self._x_next = np.zeros(N_STATE)
        self.specific_force_frd = np.zeros(3)
        self._pen = np.zeros(1)
        self._buf, self._eval = self._fn.buffer()
        self._buf.set_arg(0, memoryview(self.x))
        self._buf.set_arg(1, memoryview(self.u))
        self._buf.set_res(0, memoryview(self._x_next))
        self._buf.set_res(1, memoryview(self.specific_force_frd))
        self._buf.set_res(2, memoryview(self._pen))

    @property
    def penetration_m(self) -> float:
        return float(self._pen[0])

    def step(self) -> None:
        self._eval()
        self.x[:] = self._x_next


def resting_state(af: Airframe, yaw_rad: float = 0.0) -> np.ndarray:
    """Level on its feet at the static spring deflection, rotors stopped."""
    x = np.zeros(N_STATE)
    deflection = af.body.mass_kg * GRAVITY_MPS2 / (4.0 * af.contact.stiffness_npm)
    x[2] = -(af.contact.foot_z_m - deflection)
    x[6] = np.cos(yaw_rad / 2)
    x[9] = np.sin(yaw_rad / 2)
    return x
