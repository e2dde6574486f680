"""A setpoint that travels a straight line at a cruise speed and brakes into its end point.

The speed along the line is min(cruise, √(2·a·distance left)), so the setpoint arrives with
zero speed without overshoot; its velocity is the feed-forward for the position controller.
Takeoff, waypoints, return-to-launch and reposition all move their setpoint this way.
"""
from __future__ import annotations

import math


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
