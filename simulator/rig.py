"""A test stand that holds the vehicle at a pose until a release time.

The quadrotor modelling paper flies "hover to 1 m from an initial attitude of (0.2, 0.2, 0.2) rad";
its vehicle has no ground and starts in the air. Ours starts on its gear, so the simulator can start
it held instead, like a hand or a gimbal stand: the vehicle sits at the pose (position and attitude)
from t = 0, the autopilot boots, aligns and arms on it, and at SIM_RIG_REL (simulated time, set
at start or in flight) the stand lets go.

The stand is a stiff six-axis spring-damper between the body and the held pose. Its force and
torque enter the dynamics as external, non-gravitational loads, so the sensors read what a held
vehicle reads: gravity's reaction in the tilted body axes, no rotation, the thrust an armed
vehicle makes taken up by the stand. A rigid constraint written into the state instead would
leave the IMU reading free fall (or the rotors' thrust) while the vehicle does not move, and
the estimator would believe it.

Stiffness: natural frequency 60 rad/s per axis, critically damped, from the airframe's mass and
inertia. Full thrust (2 m·g on this airframe) moves the body ≈ 3 mm and full roll torque tilts it
≈ 1°. The load is computed once per sensor step and held over it (zero-order), which is stable
while 2ζω·dt = 0.48 stays well below 2 at the 4 ms step.
"""
from __future__ import annotations

import math

import numpy as np

from quadsitl.airframe import Airframe
from quadsitl.rotation import quat_from_euler

OMEGA_RADPS = 60.0
ZETA = 1.0


class HoldingStand:
    def __init__(self, af: Airframe, store):
        self._store = store
        m = af.body.mass_kg
        inertia = np.asarray(af.inertia_diag_kgm2, dtype=float)
        self._k_n = m * OMEGA_RADPS ** 2
        self._c_n = 2.0 * ZETA * m * OMEGA_RADPS
        self._k_nm = inertia * OMEGA_RADPS ** 2
        self._c_nm = 2.0 * ZETA * inertia * OMEGA_RADPS

    def holding(self, time_s: float) -> bool:
        rel = self._store.rig.release_s
        return rel > 0.0 and time_s < rel

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(position NED m, attitude quaternion wxyz) the stand holds; the ground is z = 0."""
        r = self._store.rig
        pos = np.array([0.0, 0.0, -r.height_m])
        return pos, quat_from_euler(r.roll_rad, r.pitch_rad, r.yaw_rad)

    def place(self, x: np.ndarray) -> None:
        """Put state ``x`` on the stand: at its pose, still, rotors stopped."""
        pos, q = self.pose()
        x[0:3] = pos
        x[3:6] = 0.0
        x[6:10] = q
        x[10:13] = 0.0
        x[13:17] = 0.0

    def load(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(force NED N, torque FRD N·m) the stand applies to the body in state ``x``."""
        pos, q0 = self.pose()
        force = -self._k_n * (x[0:3] - pos) - self._c_n * x[3:6]
        # attitude error: q0⁻¹ ⊗ q, as a rotation vector in body axes
        w0, x0, y0, z0 = q0
        w1, x1, y1, z1 = x[6:10]
        ew = w0 * w1 + x0 * x1 + y0 * y1 + z0 * z1
        ex = w0 * x1 - x0 * w1 - y0 * z1 + z0 * y1
        ey = w0 * y1 + x0 * z1 - y0 * w1 - z0 * x1
        ez = w0 * z1 - x0 * y1 + y0 * x1 - z0 * w1
        s = math.sqrt(ex * ex + ey * ey + ez * ez)
        if s > 1e-12:
            angle = 2.0 * math.atan2(s, ew if ew >= 0.0 else -ew)
            k = (angle / s) * (1.0 if ew >= 0.0 else -1.0)
            err = np.array([ex * k, ey * k, ez * k])
        else:
            err = np.zeros(3)
        torque = -self._k_nm * err - self._c_nm * x[10:13]
        return force, torque
