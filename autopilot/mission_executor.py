"""MISSION mode: walks the uploaded items, producing setpoints and progress events.

NAV items are flown as line segments at MPC_XY_CRUISE (braking into each waypoint; smooth
pass-through is issue #7's); a waypoint is reached within NAV_ACC_RAD horizontally and
NAV_MC_ALT_RAD vertically once the setpoint has arrived, then its hold time runs in simulated
time. The executor asks for RTL or reports completion; the node turns that into modes.
"""
from __future__ import annotations

import math
from collections.abc import Callable

from autopilot.control.cascade import TrajectorySetpoint
from autopilot.trajectory import LineSegment
from autopilot.vehicle_params import NavigationParams
from quadsitl import mission_item as mi

NAN = float("nan")
VERTICAL_BRAKE_MPS2 = 0.5


class MissionExecutor:
    """``to_ned(item)`` converts an item's position to the local frame (node's geodesy)."""

    def __init__(self, items: list, params: NavigationParams,
                 to_ned: Callable[[mi.MissionItem], tuple[float, float, float]]):
        self.items = list(items)
        self.params = params
        self.to_ned = to_ned
        self.index = 0
        self.cruise_mps = params.cruise_speed_mps
        self.reached: list[int] = []     # MISSION_ITEM_REACHED to send
        self.finished = False            # ran past the last item
        self.wants_rtl = False
        self.landing = False
        self._segment: LineSegment | None = None
        self._hold_left_s = 0.0
        self._arrived = False
        self._sp = None
        self._yaw = NAN
        self._jump_counts: dict[int, int] = {}
        self.implicit_takeoff: LineSegment | None = None

    def start(self, index: int, pos_ned_m, yaw_rad: float, landed: bool = False,
              takeoff_z_m: float = NAN) -> None:
        """Begin at item ``index``. On the ground with no NAV_TAKEOFF next, climb straight up
        first (to ``takeoff_z_m`` or the item's height, whichever is higher), as PX4 does."""
        self.index = max(0, min(index, len(self.items)))
        self._sp = tuple(float(v) for v in pos_ned_m)
        self._yaw = yaw_rad
        self._begin_item()
        item = self.current
        if landed and item is not None and item.command != mi.NAV_TAKEOFF \
                and self._segment is not None:
            z = min(self._segment.end[2], takeoff_z_m) if math.isfinite(takeoff_z_m) \
                else self._segment.end[2]
            self.implicit_takeoff = LineSegment(self._sp, (self._sp[0], self._sp[1], z),
                                                self.params.takeoff_speed_mps,
                                                VERTICAL_BRAKE_MPS2)

    @property
    def taking_off(self) -> bool:
        item = self.current
        return self.implicit_takeoff is not None or (
            item is not None and item.command == mi.NAV_TAKEOFF)

    @property
    def current(self) -> mi.MissionItem | None:
        return self.items[self.index] if 0 <= self.index < len(self.items) else None

    def _begin_item(self) -> None:
        """Start the current item; DO_/CONDITION_ items that act at once are run through."""
        self._segment = None
        self._arrived = False
        self.landing = False
        while (item := self.current) is not None:
            c = item.command
            if c == mi.DO_CHANGE_SPEED:
                if item.param2 > 0:
                    self.cruise_mps = item.param2
            elif c == mi.DO_JUMP:
                done = self._jump_counts.get(item.seq, 0)
                if done < int(item.param2):
                    self._jump_counts[item.seq] = done + 1
                    self.reached.append(item.seq)
                    self.index = int(item.param1)
                    continue
            elif c == mi.NAV_RETURN_TO_LAUNCH:
                # The mission ends here; return-to-launch mode flies the rest (as PX4).
                self.reached.append(item.seq)
                self.wants_rtl = True
                self.finished = True
                return
            elif c in (mi.NAV_WAYPOINT, mi.NAV_TAKEOFF, mi.NAV_LAND, mi.NAV_LOITER_TIME,
                       mi.NAV_LOITER_UNLIM, mi.NAV_LOITER_TURNS):
                self._start_nav(item)
                return
            elif c in (mi.NAV_DELAY, mi.CONDITION_DELAY):
                self._segment = LineSegment(self._sp, self._sp, 1.0, 1.0)
                self._hold_left_s = max(0.0, item.param1)
                return
            self.reached.append(item.seq)
            self.index += 1
        self.finished = True

    def _start_nav(self, item: mi.MissionItem) -> None:
        p = self.params
        target = list(self.to_ned(item))
        if item.command == mi.NAV_TAKEOFF:
            target[0], target[1] = self._sp[0], self._sp[1]
            speed, brake = p.takeoff_speed_mps, VERTICAL_BRAKE_MPS2
        elif item.command == mi.NAV_LAND:
            if item.x == 0 and item.y == 0:
                target[0], target[1] = self._sp[0], self._sp[1]
            target[2] = self._sp[2]  # go there at the present height, then descend
            speed, brake = self.cruise_mps, p.acc_hor_mps2 / 2
        else:
            speed, brake = self.cruise_mps, p.acc_hor_mps2 / 2
        if item.command in (mi.NAV_WAYPOINT, mi.NAV_LOITER_TIME):
            self._hold_left_s = max(0.0, item.param1)
        else:
            self._hold_left_s = 0.0
        if not item.command == mi.NAV_TAKEOFF and math.isfinite(item.param4) \
                and item.command == mi.NAV_WAYPOINT:
            self._yaw = math.radians(item.param4)
        self._segment = LineSegment(self._sp, target, speed, brake)

    def _advance(self) -> None:
        self.reached.append(self.current.seq)
        self.index += 1
        self._begin_item()

    def update(self, pos_ned_m, landed: bool, dt_s: float) -> TrajectorySetpoint:
        if self.finished or self.wants_rtl or self._segment is None:
            return TrajectorySetpoint(pos_ned_m=self._sp, vel_ned_mps=(0.0, 0.0, 0.0),
                                      yaw_rad=self._yaw)
        item = self.current
        if self.implicit_takeoff is not None:
            self._sp, vel = self.implicit_takeoff.step(dt_s)
            if self.implicit_takeoff.done and abs(float(pos_ned_m[2]) - self._sp[2]) \
                    < self.params.takeoff_acceptance_m:
                self.implicit_takeoff = None
                self._start_nav(item)  # now fly to the item from up here
            return TrajectorySetpoint(pos_ned_m=self._sp, vel_ned_mps=vel, yaw_rad=self._yaw)
        if self.landing:
            if landed:
                self.reached.append(item.seq)
                self.index += 1
                self.finished = True
            return TrajectorySetpoint(pos_ned_m=(self._sp[0], self._sp[1], NAN),
                                      vel_ned_mps=(NAN, NAN, self.params.land_speed_mps),
                                      yaw_rad=self._yaw)
        self._sp, vel = self._segment.step(dt_s)
        if self._segment.done:
            if item.command == mi.NAV_LAND:
                self.landing = True
            elif item.command in (mi.NAV_LOITER_UNLIM, mi.NAV_LOITER_TURNS):
                pass  # hold here until the operator moves on (turns: issue #7)
            elif item.command in (mi.NAV_DELAY, mi.CONDITION_DELAY):
                self._hold_left_s -= dt_s
                if self._hold_left_s <= 0.0:
                    self._advance()
            else:
                p = self.params
                dx, dy, dz = (float(a) - b for a, b in zip(pos_ned_m, self._segment.end))
                radius = p.takeoff_acceptance_m if item.command == mi.NAV_TAKEOFF \
                    else p.acceptance_radius_m
                inside = math.hypot(dx, dy) <= max(radius, 0.3) and abs(dz) <= (
                    p.takeoff_acceptance_m if item.command == mi.NAV_TAKEOFF
                    else p.alt_acceptance_m)
                if inside or self._arrived:
                    self._arrived = True
                    self._hold_left_s -= dt_s
                    if self._hold_left_s <= 0.0:
                        self._advance()
        return TrajectorySetpoint(pos_ned_m=self._sp, vel_ned_mps=vel, yaw_rad=self._yaw)

    def take_reached(self) -> list[int]:
        out, self.reached = self.reached, []
        return out
