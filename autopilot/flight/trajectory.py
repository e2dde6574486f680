"""Setpoint motion of the autonomous modes.

``LineSegment``: a setpoint that travels a straight line at a cruise speed and brakes into its
end point, speed min(cruise, √(2·a·distance left)) (takeoff, return-to-launch, reposition).

``velocity_toward`` + ``JerkLimitedPoint`` (autopilot/jerk_limited.py): the mission's smooth
moves. The wanted velocity points at the target with the jerk-limited braking law (down to the
corner speed of a pass-through waypoint, or to rest); the jerk-limited point follows it, so
position, velocity and acceleration setpoints stay within MPC_JERK_AUTO / MPC_ACC_HOR /
MPC_XY_CRUISE and are consistent feed-forwards for the position controller.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.flight.jerk_limited import JerkLimitedPoint, speed_limit_along, stop_speed_mps


class LineSegment:
    def __init__(self, start_ned_m, end_ned_m, speed_mps: float, brake_mps2: float):
        self.start = tuple(float(v) for v in start_ned_m)
        self.end = tuple(float(v) for v in end_ned_m)
        self.speed_mps = speed_mps
        self.brake_mps2 = brake_mps2
        d = [e - s for s, e in zip(self.start, self.end)]
        self.length_m = math.sqrt(sum(c * c for c in d))
        self._dir = tuple(c / self.length_m for c in d) if self.length_m > 0 else (0.0, 0.0, 0.0)
        self.travelled_m = 0.0

    @property
    def done(self) -> bool:
        return self.travelled_m >= self.length_m

    @property
    def remaining_m(self) -> float:
        return self.length_m - self.travelled_m

    def step(self, dt_s: float) -> tuple[tuple, tuple]:
        """Advance by ``dt_s``; (position setpoint, velocity feed-forward)."""
        left = self.length_m - self.travelled_m
        speed = min(self.speed_mps, math.sqrt(2.0 * self.brake_mps2 * max(left, 0.0)))
        step = speed * dt_s
        if step >= left or left < 1e-3:
            self.travelled_m = self.length_m
            return self.end, (0.0, 0.0, 0.0)
        self.travelled_m += step
        pos = tuple(s + c * self.travelled_m for s, c in zip(self.start, self._dir))
        return pos, tuple(c * speed for c in self._dir)


# ---- smooth (jerk-limited) moves: the mission's waypoints ---------------------------------
@dataclass(frozen=True)
class MotionLimits:
    """The envelope of a smooth move (NavigationParams' PX4 values, or a mission's changes)."""
    xy_speed_mps: float
    up_speed_mps: float
    down_speed_mps: float
    acc_mps2: float
    jerk_mps3: float


# Below this distance to a stop point the wanted speed is distance/τ instead of the braking
# law (whose slope is infinite at zero): the last centimetres close exponentially, no chatter.
FINAL_APPROACH_TAU_S = 0.4
ARRIVED_M = 0.02
ARRIVED_MPS = 0.05


def velocity_toward(pos_ned_m, target_ned_m, exit_speed_mps: float, limits: MotionLimits,
                    slow_down_m: float = 0.0,
                    speed_mps: float = 0.0) -> tuple[float, float, float]:
    """The velocity a smooth setpoint at ``pos`` wants in order to reach ``target`` at
    ``exit_speed`` (0 = stop there): straight at it, at the speed limits of its direction,
    braking (jerk-limited) so that it is down to the exit speed ``slow_down_m`` before the
    target (the turn of a pass-through waypoint starts there).

    ``speed_mps``, the setpoint's present speed, makes it brake as if it were A/(2J) seconds
    further on: the braking law assumes the deceleration starts at once, while the point needs
    A/J to ramp up to it. Without that lead it fell behind the law, reached zero speed with
    its deceleration still on and turned back before the stop (0.26 m at MPC_ACC_HOR 3,
    MPC_JERK_AUTO 4; 8.9 m back and 2.6 m past at 8 and 4 from 15 m/s); with it, no case of
    a grid of limits, speeds and distances turns back or overshoots."""
    p0, p1, p2 = pos_ned_m
    g0, g1, g2 = target_ned_m
    t0, t1, t2 = g0 - p0, g1 - p1, g2 - p2
    d = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    if d < 1e-9:
        return (0.0, 0.0, 0.0)
    u = (t0 / d, t1 / d, t2 / d)
    cap = speed_limit_along(u, limits.xy_speed_mps, limits.up_speed_mps, limits.down_speed_mps)
    exit_mps = min(max(exit_speed_mps, 0.0), cap)
    lead_m = max(speed_mps, 0.0) * limits.acc_mps2 / (2.0 * limits.jerk_mps3)
    speed = min(cap, stop_speed_mps(max(d - slow_down_m - lead_m, 0.0), exit_mps,
                                    limits.acc_mps2, limits.jerk_mps3))
    if exit_mps <= 0.0:
        speed = min(speed, d / FINAL_APPROACH_TAU_S)
    return (u[0] * speed, u[1] * speed, u[2] * speed)


def arrived(point: JerkLimitedPoint, target_ned_m) -> bool:
    """The smooth setpoint has come to rest on ``target``."""
    return math.dist(point.pos_ned_m, target_ned_m) < ARRIVED_M and \
        point.speed_mps < ARRIVED_MPS
