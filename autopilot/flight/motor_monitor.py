"""Motor health from the IMU alone: each rotor's efficiency, delivered over commanded thrust.

Real vehicles learn a failed motor from ESC telemetry (PX4's FD_ACT_*). Without it, the airframe
model gives the same answer: the IMU measures the wrench the rotors deliver — collective thrust
from the specific force (F = −m·a_z), torques from the angular acceleration (τ = J·ω̇ + ω×Jω)
— and the effectiveness matrix B (collective, τx, τy, τz per newton of each rotor; invertible
for a quad) turns that wrench into per-rotor thrusts, T = B⁻¹·wrench. The commanded thrust per
rotor follows the motor commands through the rotor's first-order lag. Both are low-passed with
the same time constant, so their ratio is each rotor's efficiency, free of the differentiation
noise (which is high-frequency) and of manoeuvres (which both sides see).

Pure: the node passes each IMU sample with the commands in force and the sample interval.
Valid only in the air: ground contact adds forces the model lacks, so estimates start afresh
``settle_s`` after every takeoff.
"""
from __future__ import annotations

import math

import numpy as np

from autopilot.control.mixer import effectiveness_matrix
from quadsitl.airframe import GRAVITY_MPS2, Airframe

NAN = float("nan")


class MotorMonitor:
    def __init__(self, airframe: Airframe, filter_s: float = 0.3, settle_s: float = 2.0):
        body = airframe.body
        self._m = body.mass_kg
        self._j = (body.inertia_xx_kgm2, body.inertia_yy_kgm2, body.inertia_zz_kgm2)
        self._t_max = airframe.max_rotor_thrust_n
        self._tau_s = airframe.rotor.time_constant_s
        inv = np.linalg.inv(effectiveness_matrix(airframe))
        self._inv = tuple(tuple(float(v) for v in row) for row in inv)
        self._n = len(airframe.rotors)
        self.filter_s = filter_s
        self.settle_s = settle_s
        self._weight_known = True      # the file's mass until the node says otherwise
        self.reset()

    def set_weight_n(self, weight_n: float | None) -> None:
        """Judge the collective on the weight the vehicle has shown in flight (learned hover
        thrust × full thrust), not the airframe file's mass: a lighter or heavier frame than
        the one configured is not a failing motor. None: not learned yet, nothing is judged
        (the torques keep the file's inertia, so a frame far from it stands the monitor down:
        ``stand_down``)."""
        if weight_n is not None and math.isfinite(weight_n) and weight_n > 0.0:
            self._m = weight_n / GRAVITY_MPS2
            self._weight_known = True
        else:
            self._weight_known = False

    def stand_down(self) -> None:
        """The frame is not the configured one: no efficiency is judged until a reset."""
        self._stood_down = True

    @property
    def stood_down(self) -> bool:
        return self._stood_down

    def reset(self) -> None:
        n = self._n
        self._stood_down = False
        self._speed_frac = [0.0] * n        # lagged rotor speed / max speed
        self._meas_n = [0.0] * n            # low-passed delivered thrust per rotor
        self._exp_n = [0.0] * n             # low-passed commanded thrust per rotor
        self._gyro_prev = None
        self._air_s = 0.0

    def update(self, motor_cmd, accel_frd_mps2, gyro_frd_radps, in_air: bool,
               dt_s: float) -> None:
        if not dt_s > 0.0:
            return
        a = min(1.0, dt_s / self._tau_s)
        for i, c in enumerate(motor_cmd):
            c = c if math.isfinite(c) else 0.0
            self._speed_frac[i] += a * (c - self._speed_frac[i])
        p, q, r = gyro_frd_radps
        prev, self._gyro_prev = self._gyro_prev, (p, q, r)
        if not in_air:
            self._air_s = 0.0
            return
        self._air_s += dt_s
        if prev is None:
            return
        jx, jy, jz = self._j
        wdx, wdy, wdz = (p - prev[0]) / dt_s, (q - prev[1]) / dt_s, (r - prev[2]) / dt_s
        wrench = (-self._m * accel_frd_mps2[2],
                  jx * wdx + (jz - jy) * q * r,
                  jy * wdy + (jx - jz) * r * p,
                  jz * wdz + (jy - jx) * p * q)
        k = min(1.0, dt_s / self.filter_s)
        if self._air_s < dt_s * 1.5:         # first airborne sample: start from here
            k = 1.0
        for i, row in enumerate(self._inv):
            meas = row[0] * wrench[0] + row[1] * wrench[1] + row[2] * wrench[2] \
                + row[3] * wrench[3]
            exp = self._t_max * self._speed_frac[i] ** 2
            self._meas_n[i] += k * (meas - self._meas_n[i])
            self._exp_n[i] += k * (exp - self._exp_n[i])

    @property
    def efficiency(self) -> tuple:
        """Delivered over commanded thrust per rotor; NaN until airborne for ``settle_s`` or
        while a rotor is commanded too little thrust to judge (below 10 % of its maximum)."""
        if self._air_s < self.settle_s or not self._weight_known or self._stood_down:
            return (NAN,) * self._n
        floor = 0.1 * self._t_max
        return tuple(m / e if e > floor else NAN for m, e in zip(self._meas_n, self._exp_n))
