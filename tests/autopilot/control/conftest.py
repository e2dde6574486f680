"""Simple plants for the closed-loop tests of the cascade (pure Python, fixed-step)."""
from __future__ import annotations

import math

import pytest

from quadsitl.airframe import GRAVITY_MPS2, load_airframe


class DoubleIntegrator:
    """p̈ = a per NED axis, exact ZOH discretisation of a held acceleration."""

    def __init__(self, pos=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0)):
        self.pos = list(pos)
        self.vel = list(vel)

    def step(self, acc, dt):
        for i in range(3):
            self.pos[i] += self.vel[i] * dt + 0.5 * acc[i] * dt * dt
            self.vel[i] += acc[i] * dt


class RigidBodyAttitude:
    """Rotational dynamics of the airframe held at its centre of mass: rotor speeds with a
    first-order lag τ towards cmd·ω_max, thrust b·ω², drag torque d·ω² (+z for CCW), torque from
    the rotor positions, Euler's equation, quaternion kinematics. Integrated with ``substeps``
    explicit steps per call (rotor lag discretised exactly)."""

    def __init__(self, airframe=None, q=(1.0, 0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0),
                 tau_s=None, substeps=4):
        af = airframe if airframe is not None else load_airframe()
        self.af = af
        self.q = list(q)
        self.w = list(rates)
        self.ixx, self.iyy, self.izz = af.inertia_diag_kgm2
        self.b = af.rotor.thrust_coeff_nprs2
        self.d = af.rotor.drag_coeff_nmprs2
        self.wmax = af.rotor.max_speed_radps
        self.tau = af.rotor.time_constant_s if tau_s is None else tau_s
        self.rotors = [(r.x_m, r.y_m, r.spin_sign) for r in af.rotors]
        self.omega = [af.hover_speed_radps] * 4
        self.substeps = substeps
        self.disturbance_nm = (0.0, 0.0, 0.0)

    def torque(self):
        tx = ty = tz = 0.0
        for (x, y, s), om in zip(self.rotors, self.omega):
            t = self.b * om * om
            tx += -y * t
            ty += x * t
            tz += s * self.d * om * om
        dx, dy, dz = self.disturbance_nm
        return tx + dx, ty + dy, tz + dz

    def thrust_n(self):
        return sum(self.b * om * om for om in self.omega)

    def step(self, cmd, dt):
        h = dt / self.substeps
        decay = math.exp(-h / self.tau)
        for _ in range(self.substeps):
            self.omega = [c * self.wmax + (om - c * self.wmax) * decay
                          for c, om in zip(cmd, self.omega)]
            tx, ty, tz = self.torque()
            p, q_, r = self.w
            ix, iy, iz = self.ixx, self.iyy, self.izz
            dp = (tx - (iz - iy) * q_ * r) / ix
            dq = (ty - (ix - iz) * r * p) / iy
            dr = (tz - (iy - ix) * p * q_) / iz
            w0, x0, y0, z0 = self.q
            qd = (0.5 * (-x0 * p - y0 * q_ - z0 * r), 0.5 * (w0 * p + y0 * r - z0 * q_),
                  0.5 * (w0 * q_ - x0 * r + z0 * p), 0.5 * (w0 * r + x0 * q_ - y0 * p))
            self.q = [a + h * b for a, b in zip(self.q, qd)]
            n = math.sqrt(sum(v * v for v in self.q))
            self.q = [v / n for v in self.q]
            self.w = [p + h * dp, q_ + h * dq, r + h * dr]


class Quadrotor6Dof(RigidBodyAttitude):
    """RigidBodyAttitude plus translation: a = R·(0, 0, −ΣT)/m + g + disturbance, no ground."""

    def __init__(self, airframe=None, pos=(0.0, 0.0, 0.0), **kw):
        super().__init__(airframe, **kw)
        self.m = self.af.body.mass_kg
        self.pos = list(pos)
        self.vel = [0.0, 0.0, 0.0]
        self.disturbance_mps2 = (0.0, 0.0, 0.0)

    def step(self, cmd, dt):
        super().step(cmd, dt)
        w, x, y, z = self.q
        f = self.thrust_n() / self.m
        acc = (-(2 * (x * z + w * y)) * f, -(2 * (y * z - w * x)) * f,
               -(1 - 2 * (x * x + y * y)) * f + GRAVITY_MPS2)
        for i in range(3):
            a = acc[i] + self.disturbance_mps2[i]
            self.pos[i] += self.vel[i] * dt + 0.5 * a * dt * dt
            self.vel[i] += a * dt


@pytest.fixture
def quadrotor():
    return Quadrotor6Dof


@pytest.fixture
def airframe():
    return load_airframe()


@pytest.fixture
def double_integrator():
    return DoubleIntegrator


@pytest.fixture
def rigid_body():
    return RigidBodyAttitude


G = GRAVITY_MPS2
