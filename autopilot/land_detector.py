"""Multicopter land detector: landed when slow, level, and the thrust no longer carries the weight.

Takeoff is detected as soon as the commanded thrust would lift the vehicle or it climbs;
landing needs all "at rest on the ground" conditions to hold for LNDMC_TRIG_TIME, so a slow
hover or the bottom of a bounce never counts as landed.
"""
from __future__ import annotations

from dataclasses import dataclass

from autopilot.vehicle_params import LandDetectorParams


@dataclass(frozen=True)
class LandDetectorStatus:
    landed: bool
    ground_contact_s: float  # how long the landed conditions have held


class LandDetector:
    def __init__(self, params: LandDetectorParams | None = None):
        self.params = params or LandDetectorParams()
        self.reset()

    def reset(self, landed: bool = True) -> None:
        self.landed = landed
        self._rest_s = 0.0

    def status(self) -> LandDetectorStatus:
        return LandDetectorStatus(self.landed, self._rest_s)

    def update(self, armed: bool, thrust_n: float, hover_thrust_n: float, vel_ned_mps,
               rates_frd_radps, dt_s: float) -> bool:
        p = self.params
        if not armed:
            self.landed = True
            self._rest_s = 0.0
            return True
        vz = float(vel_ned_mps[2])
        vxy = (float(vel_ned_mps[0]) ** 2 + float(vel_ned_mps[1]) ** 2) ** 0.5
        rate = sum(float(r) * float(r) for r in rates_frd_radps) ** 0.5
        if self.landed:
            if thrust_n > 0.9 * hover_thrust_n or vz < -2.0 * p.z_vel_max_mps:
                self.landed = False
                self._rest_s = 0.0
            return self.landed
        at_rest = (abs(vz) < p.z_vel_max_mps and vxy < p.xy_vel_max_mps and rate < p.rot_max_radps
                   and thrust_n < p.low_thrust_frac * hover_thrust_n)
        self._rest_s = self._rest_s + dt_s if at_rest else 0.0
        if self._rest_s >= p.trigger_s:
            self.landed = True
        return self.landed
