"""The hover thrust the flight stack flies on: MPC_THR_HOVER until the hover thrust estimator
(autopilot.control.hover_thrust_estimator) has learned the frame's own, then the estimate.

Feeds the estimator as PX4's mc_hover_thrust_estimator does: the vertical part of the
collective thrust setpoint (normalised, × cos tilt) against the measured vertical acceleration
(the accelerometer's specific force turned into NED, plus gravity). Reset on disarm, as PX4,
so a frame that changed on the ground (a payload) is learned afresh. Pure: time passed in.
"""
from __future__ import annotations

import math
from dataclasses import replace

from autopilot.control.hover_thrust_estimator import (HoverThrustEstimator,
                                                      HoverThrustEstimatorParams,
                                                      HoverThrustEstimatorStatus)
from quadsitl.airframe import GRAVITY_MPS2


class HoverLearning:
    def __init__(self, params: HoverThrustEstimatorParams, thr_hover: float):
        self._thr_hover = thr_hover
        self.estimator = HoverThrustEstimator(replace(params, thr_hover=thr_hover))
        self._was_armed = False

    def set_params(self, params: HoverThrustEstimatorParams, thr_hover: float) -> None:
        """New HTE_* parameters or MPC_THR_HOVER: the estimate is kept (in its new bounds)."""
        est = self.estimator
        changed = thr_hover != self._thr_hover
        self._thr_hover = thr_hover
        est.params = replace(params, thr_hover=thr_hover)
        if changed and not est.status().valid:
            est.reset()                   # nothing learned yet: start from the new value

    @property
    def use_estimate(self) -> bool:
        return bool(self.estimator.params.use_hte)

    def hover_thrust(self) -> float:
        """Normalised hover thrust to fly on: the estimate once valid (MPC_USE_HTE = 1)."""
        est = self.estimator
        return est.hover_thrust if est.valid and self.use_estimate else self._thr_hover

    def status(self) -> HoverThrustEstimatorStatus:
        return self.estimator.status()

    def update(self, dt_s: float, armed: bool, in_air: bool, thrust_frac: float, q_wxyz,
               accel_frd_mps2, vel_ned_mps) -> None:
        """``thrust_frac``: the collective thrust setpoint, normalised; ``accel_frd_mps2`` the
        accelerometer's specific force."""
        if not armed:
            if self._was_armed:
                self.estimator.reset()
            self._was_armed = False
            return
        self._was_armed = True
        w, x, y, z = q_wxyz
        r20, r21, r22 = 2.0 * (x * z - w * y), 2.0 * (y * z + w * x), w * w - x * x - y * y + z * z
        fx, fy, fz = accel_frd_mps2
        acc_up = -(r20 * fx + r21 * fy + r22 * fz + GRAVITY_MPS2)
        vertical = thrust_frac * r22 if math.isfinite(thrust_frac) else math.nan
        self.estimator.update(dt_s, vertical, acc_up, vel_ned_mps, in_air)
