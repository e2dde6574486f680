"""Setpoints of the autonomous modes: takeoff climb, position hold, landing descent.

PX4 trajectory_setpoint semantics (NaN = not controlled). Takeoff ramps the height setpoint at
MPC_TKO_SPEED with a matching velocity feed-forward so the vehicle climbs without overshoot;
landing holds the horizontal position and descends at MPC_LAND_SPEED under velocity control.
"""
from __future__ import annotations

import math

from autopilot.control.cascade import TrajectorySetpoint, VehicleState
from autopilot.modes import FlightMode
from autopilot.vehicle_params import NavigationParams
from quadsitl.rotation import euler_from_quat

NAN = float("nan")
TAKEOFF_BRAKE_MPS2 = 0.5


class Navigator:
    def __init__(self, params: NavigationParams | None = None):
        self.params = params or NavigationParams()
        self.hold_ned_m = (0.0, 0.0, 0.0)
        self.hold_yaw_rad = 0.0
        self.takeoff_target_z_m = 0.0
        self._z_sp = 0.0

    def enter(self, mode: FlightMode, state: VehicleState, takeoff_target_z_m: float = NAN):
        """Capture what the new mode holds: the present position and heading."""
        self.hold_yaw_rad = euler_from_quat(state.q_wxyz)[2]
        x, y, z = (float(v) for v in state.pos_ned_m)
        if mode == FlightMode.TAKEOFF:
            self.takeoff_target_z_m = takeoff_target_z_m
            self.hold_ned_m = (x, y, takeoff_target_z_m)
            self._z_sp = z
        elif mode == FlightMode.LOITER and self.hold_ned_m[2] == self.takeoff_target_z_m \
                and abs(z - self.takeoff_target_z_m) < 2 * self.params.takeoff_acceptance_m:
            pass  # keep the takeoff point exactly, not wherever the climb ended
        else:
            self.hold_ned_m = (x, y, z)

    def takeoff_reached(self, state: VehicleState) -> bool:
        return abs(float(state.pos_ned_m[2]) - self.takeoff_target_z_m) \
            < self.params.takeoff_acceptance_m and self._z_sp == self.takeoff_target_z_m

    def update(self, mode: FlightMode, dt_s: float) -> TrajectorySetpoint:
        p = self.params
        x, y, z = self.hold_ned_m
        if mode == FlightMode.TAKEOFF:
            # Climb at MPC_TKO_SPEED, braking at TAKEOFF_BRAKE_MPS2 into the target so the
            # setpoint arrives with zero speed (a ramp that stops dead overshoots).
            remaining = self.takeoff_target_z_m - self._z_sp
            speed = min(p.takeoff_speed_mps, math.sqrt(2.0 * TAKEOFF_BRAKE_MPS2 * abs(remaining)))
            step = speed * dt_s
            if abs(remaining) <= step or abs(remaining) < 1e-3:
                self._z_sp = self.takeoff_target_z_m
                vz = 0.0
            else:
                self._z_sp += math.copysign(step, remaining)
                vz = math.copysign(speed, remaining)
            return TrajectorySetpoint(pos_ned_m=(x, y, self._z_sp), vel_ned_mps=(0.0, 0.0, vz),
                                      yaw_rad=self.hold_yaw_rad)
        if mode == FlightMode.LAND:
            return TrajectorySetpoint(pos_ned_m=(x, y, NAN), vel_ned_mps=(NAN, NAN, p.land_speed_mps),
                                      yaw_rad=self.hold_yaw_rad)
        return TrajectorySetpoint(pos_ned_m=(x, y, z), vel_ned_mps=(0.0, 0.0, 0.0),
                                  yaw_rad=self.hold_yaw_rad)
