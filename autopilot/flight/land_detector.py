"""Multicopter land detector: landed when slow, level, and the thrust no longer carries the weight.

Thrust is normalised (1 = all rotors at full thrust) and compared with the hover thrust the
vehicle has learned in flight, never with a mass from a file: a frame lighter than the
configured one hovers on less thrust and must not look landed. As in PX4, ground contact
needs either a descent that is asked for and not happening (the vehicle sits on something) or
thrust far below hover (MPC_THR_MIN + LNDMC_LOW_T_THR·(hover − MPC_THR_MIN)); a vehicle
holding its height is never landed, whatever its hover thrust estimate says.

Takeoff is detected as soon as the commanded thrust would lift the vehicle or it climbs;
landing needs all "at rest on the ground" conditions to hold for LNDMC_TRIG_TIME, so a slow
hover or the bottom of a bounce never counts as landed.
"""
from __future__ import annotations

from dataclasses import dataclass

from autopilot.control.position_control import PositionControlParams
from autopilot.flight.vehicle_params import LandDetectorParams

THR_MIN_DEFAULT = PositionControlParams().thr_min    # MPC_THR_MIN's default, one declaration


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

    def update(self, armed: bool, thrust_frac: float, hover_frac: float, vel_ned_mps,
               rates_frd_radps, dt_s: float, descending: bool = False,
               thr_min_frac: float = THR_MIN_DEFAULT) -> bool:
        """``thrust_frac`` the collective thrust setpoint and ``hover_frac`` the hover thrust,
        both normalised; ``descending``: the velocity setpoint asks to go down (faster than
        1.1 × LNDMC_Z_VEL_MAX, PX4's "in descend")."""
        p = self.params
        if not armed:
            self.landed = True
            self._rest_s = 0.0
            return True
        vz = float(vel_ned_mps[2])
        vxy = (float(vel_ned_mps[0]) ** 2 + float(vel_ned_mps[1]) ** 2) ** 0.5
        rate = sum(float(r) * float(r) for r in rates_frd_radps) ** 0.5
        if self.landed:
            if thrust_frac > 0.9 * hover_frac or vz < -2.0 * p.z_vel_max_mps:
                self.landed = False
                self._rest_s = 0.0
            return self.landed
        low_level = thr_min_frac + p.low_thrust_level * max(0.0, hover_frac - thr_min_frac)
        contact = descending or thrust_frac < low_level
        at_rest = (contact and abs(vz) < p.z_vel_max_mps and vxy < p.xy_vel_max_mps
                   and rate < p.rot_max_radps and thrust_frac < p.low_thrust_frac * hover_frac)
        self._rest_s = self._rest_s + dt_s if at_rest else 0.0
        if self._rest_s >= p.trigger_s:
            self.landed = True
        return self.landed
