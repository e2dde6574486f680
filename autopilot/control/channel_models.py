"""The predictive-PID paper's decoupled channel models, their step responses, and an exact linear
plant.

The predictive-PID paper linearises the quadrotor about hover into four independent channels
(altitude, roll, pitch, yaw), each a double integrator behind a first-order motor lag:

    G(s) = K / (J·τ·s²·(τs + 1))          J = m (altitude), I_x, I_y (roll, pitch, × arm l), I_z

The paper leaves K unspecified ("a gain"); K/τ is the DC gain of the actuator from the channel's
input to the force or torque it produces. In this autopilot the channel inputs are physical —
collective thrust in N (altitude) and body torque in N·m (roll, pitch, yaw), allocated by the
mixer — so that actuator gain is 1 (N per N, N·m per N·m) and the mixer's conversion (arm length
l, thrust coefficient b, the sqrt of the command) is already inverted. What remains is

    G(s) = k_act / (J·s²·(τs + 1)),   k_act = K/τ = 1,  J and τ from the airframe file,

where τ = ``rotor.time_constant_s`` is the lag of the rotor *speed*; the thrust T = b·ω² of a
rotor linearised about hover, δT = 2·b·ω₀·δω, lags its command with the same τ, and so does any
torque made of rotor-thrust differences. For quad_x_450: J = 0.018 kg·m² (roll/pitch), 0.032
(yaw), 1.5 kg (altitude), τ = 0.03 s.

One addition to the predictive-PID paper, for yaw only: a yaw torque is made by speeding up one spin
direction and slowing the other, and the body feels the reaction J_r·ω̇ of the rotors' acceleration
on top of the drag torque d·ω². Linearised (δQ = 2·d·ω₀·δω, reaction J_r·δω̇) the yaw channel is

    G_ψ(s) = (1 + T_z·s) / (I_z·s²·(τs + 1)),   T_z = J_r / (2·d·ω₀)

— 0.33 s for quad_x_450 (J_r = 6e−5 kg·m², d = 1.45e−7 N·m·s², ω₀ = 636 rad/s): above 3 rad/s
the reaction, not the drag, turns the vehicle. A controller designed on the predictive-PID paper's
yaw model (T_z = 0) sees three times the gain it expects at its crossover; the DMC built on it is
unstable on the simulator (measured), so ``for_airframe`` includes the zero. Roll, pitch and
collective thrust move rotors of both spin directions equally: no reaction, T_z = 0.

Neglected: the body's rotational damping (0.002 N·m·s/rad: a pole at −0.11 rad/s, far below any
loop bandwidth), linear drag (altitude: a pole at −0.23 rad/s), and cross-coupling; the
controllers' prediction-error correction absorbs them.

Unit step response (input held at 1 from t = 0):

    y(t)  = b·[t²/2 − τ·t + τ²·(1 − e^(−t/τ))],   b = k_act / J
    ẏ(t)  = b·[t − τ·(1 − e^(−t/τ))]

Sampled at t = i·Ts these are exactly the step-response coefficients of the ZOH-discretised
model, i.e. the a_i of the predictive-PID paper's DMC.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadsitl.airframe import Airframe

CHANNELS = ("altitude", "roll", "pitch", "yaw")


@dataclass(frozen=True)
class ChannelModel:
    """G(s) = k_act·(1 + T_z·s) / (J·s²·(τs + 1)); y in m or rad, u in N or N·m."""
    name: str
    inertia: float            # J: kg (altitude) or kg·m² (attitude)
    tau_s: float              # actuator lag τ
    k_act: float = 1.0        # actuator DC gain K/τ (1 for the physical interface)
    lead_s: float = 0.0       # T_z: the rotor-reaction zero (yaw), 0 = the paper's model

    @classmethod
    def from_paper(cls, name: str, k: float, inertia: float, tau_s: float) -> "ChannelModel":
        """The predictive-PID paper's literal form K / (J·τ·s²(τs+1)), for any K."""
        return cls(name, inertia, tau_s, k / tau_s)

    @classmethod
    def for_airframe(cls, airframe: Airframe, channel: str) -> "ChannelModel":
        """The channel of ``airframe`` with thrust (N) or torque (N·m) as its input."""
        if channel not in CHANNELS:
            raise ValueError(f"unknown channel {channel!r}; one of {', '.join(CHANNELS)}")
        ix, iy, iz = airframe.inertia_diag_kgm2
        j = {"altitude": airframe.body.mass_kg, "roll": ix, "pitch": iy, "yaw": iz}[channel]
        lead = 0.0
        if channel == "yaw":
            r = airframe.rotor
            lead = r.inertia_kgm2 / (2.0 * r.drag_coeff_nmprs2 * airframe.hover_speed_radps)
        return cls(channel, j, airframe.rotor.time_constant_s, 1.0, lead)

    @property
    def b(self) -> float:
        """High-frequency gain k_act / J: output acceleration per unit of (settled) input."""
        return self.k_act / self.inertia

    def transfer_function(self) -> tuple[list[float], list[float]]:
        """(numerator, denominator) polynomial coefficients in s, highest power first."""
        return ([self.k_act * self.lead_s, self.k_act] if self.lead_s else [self.k_act],
                [self.inertia * self.tau_s, self.inertia, 0.0, 0.0])

    def step(self, t_s) -> np.ndarray:
        """Unit-step response y(t) (0 for t ≤ 0); with the zero, + T_z·ẏ₀(t)."""
        t = np.maximum(np.asarray(t_s, dtype=float), 0.0)
        tau = self.tau_s
        lag = -np.expm1(-t / tau)
        y = 0.5 * t * t - tau * t + tau * tau * lag
        if self.lead_s:
            y = y + self.lead_s * (t - tau * lag)
        return self.b * y

    def step_rate(self, t_s) -> np.ndarray:
        """Derivative of the unit-step response, ẏ(t)."""
        t = np.maximum(np.asarray(t_s, dtype=float), 0.0)
        tau = self.tau_s
        lag = -np.expm1(-t / tau)
        v = t - tau * lag
        if self.lead_s:
            v = v + self.lead_s * lag
        return self.b * v

    def step_coefficients(self, ts_s: float, n: int) -> np.ndarray:
        """a_1..a_n = y(i·Ts), i = 1..n (the predictive-PID paper's DMC model vector)."""
        return self.step(ts_s * np.arange(1, n + 1))

    def output_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """Rows (c_y, c_ẏ) reading y and ẏ off the state [y₀, ẏ₀, f] (y = y₀ + T_z·ẏ₀)."""
        return (np.array([1.0, self.lead_s, 0.0]), np.array([0.0, 1.0, self.lead_s * self.b]))

    def state_space(self) -> tuple[np.ndarray, np.ndarray]:
        """Continuous (A, B) for the state [y₀, ẏ₀, f]: f the lagged actuator output, y₀ the
        double integral of f/J (y₀ = y without the zero)."""
        a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, self.b], [0.0, 0.0, -1.0 / self.tau_s]])
        b = np.array([0.0, 0.0, 1.0 / self.tau_s])
        return a, b

    def discretize(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact zero-order-hold (Φ, Γ) at ``dt_s``."""
        a, b = self.state_space()
        m = np.zeros((4, 4))
        m[:3, :3] = a
        m[:3, 3] = b
        # scipy.linalg costs a process ≈ 0.2 s to import; only the composite (built when
        # selected) needs it, so every autopilot that flies the PID starts without it.
        from scipy.linalg import expm
        e = expm(m * dt_s)
        return e[:3, :3], e[:3, 3]


class LinearChannelPlant:
    """The channel model simulated exactly (ZOH per step), with two disturbance inputs:
    ``input_disturbance`` adds to u (force/torque), ``output_disturbance`` to the measured y
    (the predictive-PID paper's disturbance test in output units)."""

    def __init__(self, model: ChannelModel, y0: float = 0.0, ydot0: float = 0.0):
        self.model = model
        self.x = np.array([y0, ydot0, 0.0], dtype=float)
        self._cy, self._cv = model.output_rows()
        self.input_disturbance = 0.0
        self.output_disturbance = 0.0
        self._cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    @property
    def y(self) -> float:
        return float(self._cy @ self.x) + self.output_disturbance

    @property
    def ydot(self) -> float:
        return float(self._cv @ self.x)

    def step(self, u: float, dt_s: float) -> None:
        key = round(dt_s, 12)
        if key not in self._cache:
            self._cache[key] = self.model.discretize(dt_s)
        phi, gam = self._cache[key]
        self.x = phi @ self.x + gam * (u + self.input_disturbance)


def wrap_pi(a: float) -> float:
    """Angle in [−π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi
