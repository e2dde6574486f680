"""The mission's heading setpoint: turned at a rate toward the heading an item asks for
(waypoint param4, CONDITION_YAW) or, when none, toward the one MPC_YAW_MODE gives; and PX4's
rule for when an asked heading counts as reached (MIS_YAW_ERR, MIS_YAW_TMT). Pure."""
from __future__ import annotations

import math

from autopilot.flight.vehicle_params import NavigationParams

NAN = float("nan")
YAW_DONE_RAD = math.radians(0.5)


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class Heading:
    def __init__(self, params: NavigationParams, yaw_rad: float = 0.0):
        self.params = params
        self.yaw_sp_rad = yaw_rad
        self.goal_rad = NAN          # asked by the item; NaN: free (MPC_YAW_MODE)
        self.turning = False         # a CONDITION_YAW is being flown
        self._turn_left_rad = 0.0
        self._direction = 0          # +1 clockwise, −1 counter-clockwise, 0 shortest
        self._rate_radps = 0.0

    def clear(self) -> None:
        self.goal_rad = NAN
        self.turning = False

    def face(self, goal_rad: float) -> None:
        """A waypoint's param4: turn the shortest way at MPC_YAWRAUTO_MAX."""
        self.goal_rad = wrap_pi(goal_rad)
        self.turning = False

    def condition_yaw(self, angle_deg: float, rate_degps: float, direction: int,
                      relative: bool) -> None:
        """CONDITION_YAW: angle (deg), rate (deg/s, 0 = MPC_YAWRAUTO_MAX), direction (−1
        counter-clockwise, 0 shortest, 1 clockwise), absolute or relative to the heading."""
        angle = math.radians(angle_deg)
        if relative:
            # A relative turn goes the way it says (clockwise when 0), however large.
            self._direction = -1 if direction < 0 else 1
            goal = self.yaw_sp_rad + self._direction * angle
            self._turn_left_rad = angle
        else:
            goal = angle
            self._direction = direction
            delta = wrap_pi(goal - self.yaw_sp_rad)
            if direction > 0 and delta < 0.0:
                delta += 2.0 * math.pi
            elif direction < 0 and delta > 0.0:
                delta -= 2.0 * math.pi
            self._turn_left_rad = abs(delta)
        self.goal_rad = wrap_pi(goal)
        self._rate_radps = math.radians(rate_degps if rate_degps > 0.0
                                        else self.params.yaw_rate_auto_degps)
        self.turning = True

    @property
    def turn_done(self) -> bool:
        return self._turn_left_rad <= YAW_DONE_RAD

    def ok(self, vehicle_yaw_rad: float, since_commanded_s: float) -> bool:
        """An asked heading is reached: the vehicle's (the setpoint's when not known) within
        MIS_YAW_ERR, or MIS_YAW_TMT gone by since it was commanded (0 never waits, −1
        always waits). True when nothing is asked."""
        if not math.isfinite(self.goal_rad):
            return True
        if self.turning and not self.turn_done:
            return False
        timeout_s = self.params.yaw_timeout_s
        if timeout_s == 0.0 or 0.0 < timeout_s <= since_commanded_s:
            return True
        yaw = vehicle_yaw_rad if math.isfinite(vehicle_yaw_rad) else self.yaw_sp_rad
        return abs(wrap_pi(yaw - self.goal_rad)) <= math.radians(self.params.yaw_error_deg)

    def step(self, dt_s: float, free_goal_rad: float = NAN) -> float:
        """Turn the setpoint for ``dt_s``; ``free_goal_rad`` is MPC_YAW_MODE's heading (NaN
        keeps the present one) and counts only when the item asks for none."""
        if self.turning:
            turn = min(self._rate_radps * dt_s, self._turn_left_rad)
            self._turn_left_rad -= turn
            direction = self._direction or (
                1 if wrap_pi(self.goal_rad - self.yaw_sp_rad) >= 0.0 else -1)
            self.yaw_sp_rad = wrap_pi(self.yaw_sp_rad + direction * turn)
            if self.turn_done:
                self.yaw_sp_rad = self.goal_rad
            return self.yaw_sp_rad
        goal = self.goal_rad if math.isfinite(self.goal_rad) else free_goal_rad
        if math.isfinite(goal):
            step = math.radians(self.params.yaw_rate_auto_degps) * dt_s
            delta = wrap_pi(goal - self.yaw_sp_rad)
            self.yaw_sp_rad = wrap_pi(self.yaw_sp_rad + max(-step, min(step, delta)))
        return self.yaw_sp_rad
