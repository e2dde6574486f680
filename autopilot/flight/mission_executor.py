"""MISSION mode: walks the uploaded items, producing setpoints and progress events.

Moves are smooth: one jerk-limited setpoint (autopilot/jerk_limited.py) flies the whole
mission, steered by the wanted velocity of the item in hand (autopilot/trajectory.py), within
MPC_XY_CRUISE, MPC_Z_V_AUTO_UP/DN, MPC_ACC_HOR and MPC_JERK_AUTO. As in PX4:

- a waypoint is reached within its acceptance radius (param2, or NAV_ACC_RAD when 0)
  horizontally and NAV_MC_ALT_RAD vertically, judged on the vehicle's position;
- a waypoint with hold time 0 followed by another place to fly to is passed through: the
  setpoint slows to the corner speed √(a·r·tan(α/2)) of the turn that fits in the acceptance
  radius and turns on at once (no stop); with a hold time it stops there and waits param1 s
  (MISSION_ITEM_REACHED is sent when the item is done, after the hold, as PX4 does);
- param4 yaw (deg) is flown at MPC_YAWRAUTO_MAX and waited for (within MIS_YAW_ERR, at most
  MIS_YAW_TMT, as CONDITION_YAW's heading); NaN leaves the heading to MPC_YAW_MODE;
- param3 (pass radius) is a fixed-wing's orbit side and, as in PX4's multicopter, unused;
- a NAV_TAKEOFF met in the air is flown as a waypoint.
A pass-through setpoint that has gone a whole acceptance radius past its waypoint without
the vehicle getting inside (it cannot keep up) moves on anyway rather than turn back.

Items: NAV_WAYPOINT, NAV_TAKEOFF, NAV_LAND, NAV_RETURN_TO_LAUNCH (asks the node for RTL),
NAV_LOITER_TIME, NAV_LOITER_UNLIM (holds until the operator moves on: MISSION_SET_CURRENT or
a mode change), NAV_LOITER_TURNS (autopilot/orbit.py; joined from a stop at the nearest point
of its circle), NAV_DELAY, CONDITION_DELAY (hold for param1 s; NAV_DELAY's time-of-day form,
param1 = −1, needs a UTC clock this vehicle has not got and does not wait), CONDITION_YAW
(hold and turn), DO_CHANGE_SPEED, DO_JUMP (param2 repeats, −1 for ever), DO_SET_HOME
(``home_request`` for the node). A mission started on the ground climbs straight up first when
it does not begin with NAV_TAKEOFF. Resume: ``start`` at the item the executor was flying
continues it (hold time left, turns flown, jump counts kept).
"""
from __future__ import annotations

import math
from collections.abc import Callable

from autopilot.control.cascade import TrajectorySetpoint
from autopilot.flight.jerk_limited import JerkLimitedPoint, corner_speed_mps
from autopilot.flight.mission_heading import Heading, wrap_pi
from autopilot.flight.orbit import Orbit
from autopilot.flight.trajectory import MotionLimits, arrived, velocity_toward
from autopilot.flight.vehicle_params import NavigationParams
from quadsitl import mission_item as mi

NAN = float("nan")
# Items a pass-through waypoint may turn onto without stopping: the next place to fly to.
FLY_ON_COMMANDS = frozenset({mi.NAV_WAYPOINT, mi.NAV_LOITER_TIME, mi.NAV_LOITER_UNLIM,
                             mi.NAV_LOITER_TURNS})
# Items run at once, on the way to the next one.
INSTANT_COMMANDS = frozenset({mi.DO_CHANGE_SPEED, mi.DO_SET_HOME, mi.DO_JUMP})
FACE_TARGET_MIN_M = 1.0      # closer than this horizontally, MPC_YAW_MODE 0 keeps the heading
ALONG_TRACK_MIN_MPS = 0.5    # slower than this, MPC_YAW_MODE 3 keeps the heading

def _unit(v):
    n = math.sqrt(sum(c * c for c in v))
    return tuple(c / n for c in v) if n > 1e-9 else None


class MissionExecutor:
    """``to_ned(item)`` converts an item's position to the local frame (node's geodesy)."""

    def __init__(self, items: list, params: NavigationParams,
                 to_ned: Callable[[mi.MissionItem], tuple[float, float, float]],
                 home_ned_m=(0.0, 0.0, 0.0)):
        self.items = list(items)
        self.params = params
        self.to_ned = to_ned
        self.home_ned_m = tuple(float(v) for v in home_ned_m)
        self.index = 0
        self.cruise_mps = params.cruise_speed_mps   # DO_CHANGE_SPEED (item or command) moves it
        self.up_mps = params.auto_up_mps
        self.down_mps = params.auto_down_mps
        self.reached: list[int] = []     # MISSION_ITEM_REACHED to send
        self.finished = False            # ran past the last item
        self.wants_rtl = False
        self.landing = False
        self.home_request: tuple[float, float, float] | None = None  # DO_SET_HOME, NED
        self.started = False
        self.phase = ""                  # what the current item is doing (for tests, logs)
        self.point: JerkLimitedPoint | None = None
        self.orbit: Orbit | None = None
        self._target = None
        self._leg_dir = None
        self._exit_mps = 0.0
        self._radius_m = params.acceptance_radius_m
        self._turn_m = self._radius_m       # where a pass-through turn begins (≤ the radius)
        self._leg_len_m = 0.0
        self._hold_left_s = 0.0
        self._climb_z_m = NAN
        self._jump_counts: dict[int, int] = {}
        self._pos = (0.0, 0.0, 0.0)      # the vehicle's last position
        self._yaw = NAN                  # and heading (NaN: not told)
        self._airborne = False           # a NAV_TAKEOFF met in the air is a waypoint (PX4)
        self._item_s = 0.0               # since the current item was commanded
        self.heading = Heading(params)

    # ---- entry, resume, operator's jumps ------------------------------------------------
    def start(self, index: int, pos_ned_m, yaw_rad: float, landed: bool = False,
              takeoff_z_m: float = NAN) -> None:
        """Begin at item ``index`` from the vehicle's place. The item this executor was
        flying continues where it was (resume after a pause). On the ground with no
        NAV_TAKEOFF next, climb straight up first (to ``takeoff_z_m`` or the item's
        height, whichever is higher), as PX4 does."""
        here = tuple(float(v) for v in pos_ned_m)
        self._pos = here
        resume = self.started and not self.finished and index == self.index
        self.started = True
        self.wants_rtl = False
        self.point = JerkLimitedPoint(here, jerk_mps3=self.params.jerk_auto_mps3,
                                      acc_mps2=self.params.acc_hor_mps2)
        self.heading.params = self.params
        self.heading.yaw_sp_rad = yaw_rad
        self._airborne = not landed
        self.index = max(0, min(index, len(self.items)))
        if not resume:
            self.finished = False
        self._begin_item(resume=resume)
        item = self.current
        if landed and item is not None and item.command != mi.NAV_TAKEOFF \
                and self._target is not None and not self.finished:
            z = self._target[2]
            self._climb_z_m = min(z, takeoff_z_m) if math.isfinite(takeoff_z_m) else z
            self.phase = "climb"
            self._target = (here[0], here[1], self._climb_z_m)
            self._exit_mps = 0.0

    def set_current(self, index: int) -> None:
        """MISSION_SET_CURRENT in flight: fly item ``index`` next, from where the setpoint is
        (no jolt: it keeps its velocity and turns there smoothly)."""
        self.index = max(0, min(index, len(self.items)))
        self.finished = False
        if self.point is not None:
            self._begin_item()

    def reset_jumps(self) -> None:
        """Every DO_JUMP's repeats from the start again (a mission reset by the operator)."""
        self._jump_counts.clear()

    @property
    def taking_off(self) -> bool:
        return self.phase in ("climb", "takeoff")

    @property
    def implicit_takeoff(self) -> bool:
        return self.phase == "climb"

    @property
    def current(self) -> mi.MissionItem | None:
        return self.items[self.index] if 0 <= self.index < len(self.items) else None

    # ---- items --------------------------------------------------------------------------
    def _begin_item(self, resume: bool = False) -> None:
        """Start the current item; DO_ items act at once and are run through."""
        self.landing = False
        self._target = None
        self.heading.clear()
        guard = 4 * len(self.items) + 4   # jumps among DO_ items only could loop for ever
        while (item := self.current) is not None and guard > 0:
            guard -= 1
            c = item.command
            if c == mi.DO_JUMP:
                done = self._jump_counts.get(item.seq, 0)
                repeats = int(item.param2)
                self.reached.append(item.seq)
                if repeats < 0 or done < repeats:
                    self._jump_counts[item.seq] = done + 1
                    self.index = int(item.param1)
                else:
                    self.index += 1
                continue
            if c in INSTANT_COMMANDS:
                self._do(item)
                self.reached.append(item.seq)
                self.index += 1
                continue
            if c == mi.NAV_RETURN_TO_LAUNCH:
                # The mission ends here; return-to-launch mode flies the rest (as PX4).
                self.reached.append(item.seq)
                self.wants_rtl = True
                self.finished = True
                self.phase = "rtl"
                return
            self._start(item, resume)
            return
        self.finished = True
        self.phase = "finished"

    def _do(self, item: mi.MissionItem) -> None:
        p = self.params
        if item.command == mi.DO_CHANGE_SPEED:
            # param1: 0 airspeed / 1 ground speed (both the horizontal cruise for a
            # multicopter), 2 climb rate, 3 descent rate; param2 −2 = back to the default,
            # −1 (or 0, which would stall the mission) = unchanged.
            kind, speed = int(item.param1), item.param2
            default = {2: p.auto_up_mps, 3: p.auto_down_mps}.get(kind, p.cruise_speed_mps)
            value = default if speed == -2.0 else (speed if speed > 0.0 else None)
            if value is not None:
                if kind == 2:
                    self.up_mps = value
                elif kind == 3:
                    self.down_mps = value
                else:
                    self.cruise_mps = value
        elif item.command == mi.DO_SET_HOME:
            here = self._pos if item.param1 == 1 else self.to_ned(item)
            if all(math.isfinite(v) for v in here):
                self.home_ned_m = tuple(float(v) for v in here)
                self.home_request = self.home_ned_m

    def _start(self, item: mi.MissionItem, resume: bool) -> None:
        """A NAV or CONDITION item that takes time: where to fly, and how it ends."""
        p, c = self.params, item.command
        sp = self.point.pos_ned_m
        self._exit_mps = 0.0
        self._item_s = 0.0
        self._radius_m = p.acceptance_radius_m
        if not resume:
            self._hold_left_s = max(0.0, item.param1) if c in (
                mi.NAV_WAYPOINT, mi.NAV_LOITER_TIME, mi.NAV_DELAY, mi.CONDITION_DELAY) else 0.0
            self.orbit = None
        if c in (mi.NAV_DELAY, mi.CONDITION_DELAY, mi.CONDITION_YAW):
            self.phase = "delay" if c != mi.CONDITION_YAW else "yaw"
            self._target = sp
            if c == mi.CONDITION_YAW:
                self.heading.condition_yaw(item.param1, item.param2, int(item.param3),
                                           int(item.param4) == 1)
            return
        target = list(self.to_ned(item))
        if c == mi.NAV_TAKEOFF:
            if not math.isfinite(target[2]):
                target[2] = self.home_ned_m[2] - p.takeoff_alt_m
            if self._airborne and (item.x or item.y):
                self.phase = "fly"            # already flying: a waypoint (as PX4)
            else:
                target[0], target[1] = sp[0], sp[1]
                self.phase = "takeoff"
        elif c == mi.NAV_LAND:
            if item.x == 0 and item.y == 0:
                target[0], target[1] = sp[0], sp[1]
            target[2] = sp[2]  # go there at the present height, then descend
            self.phase = "fly"
        else:
            self.phase = "fly"
            if c == mi.NAV_WAYPOINT and item.param2 > 0.0:
                self._radius_m = item.param2
        if c == mi.NAV_LOITER_TURNS:
            if self.orbit is None:
                r = abs(item.param3) if math.isfinite(item.param3) and item.param3 != 0.0 \
                    else p.loiter_radius_m
                clockwise = not (math.isfinite(item.param3) and item.param3 < 0.0)
                self.orbit = Orbit(target, r, clockwise, item.param1, self.cruise_mps,
                                   p.acc_hor_mps2)
            target = list(self.orbit.entry_point(sp))
        if c in (mi.NAV_WAYPOINT, mi.NAV_LOITER_UNLIM) and math.isfinite(item.param4):
            self.heading.face(math.radians(item.param4))
        self._target = tuple(target)
        self._leg_dir = _unit([t - s for s, t in zip(sp, target)])
        self._leg_len_m = math.dist(sp, target)
        self._turn_m = self._radius_m
        if c == mi.NAV_WAYPOINT and item.param1 <= 0.0:
            self._exit_mps = self._corner_speed(self._target)

    def _next_place(self) -> tuple[float, float, float] | None:
        """Where the item after the current one flies, if it is a place to fly on to
        (through DO_ items and jumps, without using up the jumps)."""
        counts = dict(self._jump_counts)
        i = self.index + 1
        for _ in range(4 * len(self.items) + 4):
            if not 0 <= i < len(self.items):
                return None
            item = self.items[i]
            if item.command == mi.DO_JUMP:
                done, repeats = counts.get(item.seq, 0), int(item.param2)
                if repeats < 0 or done < repeats:
                    counts[item.seq] = done + 1
                    i = int(item.param1)
                else:
                    i += 1
                continue
            if item.command in (mi.DO_CHANGE_SPEED, mi.DO_SET_HOME):
                i += 1
                continue
            if item.command not in FLY_ON_COMMANDS:
                return None
            place = tuple(self.to_ned(item))
            if item.command == mi.NAV_LOITER_TURNS:
                return None    # joins its circle from a stop: the entry depends on the approach
            return place if all(math.isfinite(v) for v in place) else None
        return None

    def _corner_speed(self, target) -> float:
        nxt = self._next_place()
        if nxt is None or self._leg_dir is None:
            return 0.0
        out = _unit([n - t for t, n in zip(target, nxt)])
        if out is None:
            return 0.0
        # The turn starts and ends within half of either leg: waypoints closer together than
        # the acceptance radius (a circle drawn with many points) would otherwise each be
        # given the speed of a lone corner, and their turns add up to one the vehicle cannot
        # fly at that speed (an r = 5 m circle of 18 points went 8 m wide).
        # Such turns follow each other without a straight between them, and the jerk limit
        # keeps the lateral acceleration from building up in time: half of MPC_ACC_HOR there
        # (measured on that circle: 3.2 m wide with all of it, 0.1 m with half).
        self._turn_m = min(self._radius_m, 0.5 * self._leg_len_m, 0.5 * math.dist(target, nxt))
        acc = self.params.acc_hor_mps2 * (0.5 if self._turn_m < self._radius_m else 1.0)
        v = corner_speed_mps(self._leg_dir, out, acc, self._turn_m)
        return min(v, self.cruise_mps)

    def _advance(self) -> None:
        self.reached.append(self.current.seq)
        self.index += 1
        self._begin_item()

    # ---- the step -----------------------------------------------------------------------
    def _limits(self) -> MotionLimits:
        p = self.params
        up = p.takeoff_speed_mps if self.taking_off else self.up_mps
        return MotionLimits(self.cruise_mps, up, self.down_mps, p.acc_hor_mps2,
                            p.jerk_auto_mps3)

    def _inside(self, pos, target, radius_m: float, alt_m: float) -> bool:
        return math.hypot(pos[0] - target[0], pos[1] - target[1]) <= radius_m and \
            abs(pos[2] - target[2]) <= alt_m

    def update(self, pos_ned_m, landed: bool, dt_s: float,
               yaw_rad: float = NAN) -> TrajectorySetpoint:
        """One step: the vehicle's position (and heading, NaN when not known) in, the
        setpoint out; reached items collect in ``reached``."""
        self._pos = tuple(float(v) for v in pos_ned_m)
        self._yaw = yaw_rad
        pt = self.point
        if pt is None or self.finished or self.wants_rtl or self._target is None:
            here = pt.pos_ned_m if pt is not None else self._pos
            return TrajectorySetpoint(pos_ned_m=here, vel_ned_mps=(0.0, 0.0, 0.0),
                                      yaw_rad=self.heading.yaw_sp_rad)
        if self.landing:
            if landed:
                self.reached.append(self.current.seq)
                self.index += 1
                self.finished = True
                self.phase = "finished"
            x, y, _ = pt.pos_ned_m
            return TrajectorySetpoint(pos_ned_m=(x, y, NAN),
                                      vel_ned_mps=(NAN, NAN, self.params.land_speed_mps),
                                      yaw_rad=self.heading.yaw_sp_rad)
        self._item_s += dt_s
        self._move(dt_s)
        self._progress(dt_s)
        if self._target is not None and not self.finished:
            self._steer_yaw(dt_s)
        pt = self.point
        return TrajectorySetpoint(pos_ned_m=pt.pos_ned_m, vel_ned_mps=pt.vel_ned_mps,
                                  acc_ned_mps2=pt.acc_ned_mps2, yaw_rad=self.heading.yaw_sp_rad)

    def _move(self, dt_s: float) -> None:
        pt, limits = self.point, self._limits()
        pt.jerk_mps3, pt.acc_mps2 = limits.jerk_mps3, limits.acc_mps2
        if self.phase == "orbit":
            want = self.orbit.velocity(pt.pos_ned_m)
        elif self._exit_mps > 0.0 and self._leg_dir is not None and \
                self._along_to_go(pt.pos_ned_m) <= self._turn_m:
            # In the turn's reach: hold the corner speed along the leg until the vehicle is
            # inside the acceptance radius too (it trails the setpoint a little).
            want = tuple(c * self._exit_mps for c in self._leg_dir)
        else:
            want = velocity_toward(pt.pos_ned_m, self._target, self._exit_mps, limits,
                                   slow_down_m=self._turn_m if self._exit_mps > 0 else 0.0,
                                   speed_mps=pt.speed_mps)
        pt.step(want, dt_s)
        if self.orbit is not None and self.phase == "orbit":
            self.orbit.track(pt.pos_ned_m)

    def _along_to_go(self, pos) -> float:
        return sum((t - q) * u for q, t, u in zip(pos, self._target, self._leg_dir))

    def _progress(self, dt_s: float) -> None:
        item, p, pt = self.current, self.params, self.point
        phase = self.phase
        if phase == "climb":
            if arrived(pt, self._target) and \
                    abs(self._pos[2] - self._climb_z_m) < p.takeoff_acceptance_m:
                self._airborne = True
                self._start(item, resume=True)   # now fly to the item from up here
        elif phase == "takeoff":
            if arrived(pt, self._target) and \
                    abs(self._pos[2] - self._target[2]) < p.takeoff_acceptance_m:
                self._airborne = True
                self._advance()
        elif phase == "delay":
            self._hold_left_s -= dt_s
            if self._hold_left_s <= 0.0:
                self._advance()
        elif phase == "yaw":
            if self._heading_ok():
                self._advance()
        elif phase == "hold":
            self._hold_left_s -= dt_s
            if self._hold_left_s <= 0.0:
                self._advance()
        elif phase == "orbit":
            if self.orbit.done:
                self._advance()
        elif phase == "fly":
            inside = self._inside(self._pos, self._target, self._radius_m, p.alt_acceptance_m)
            if self._exit_mps > 0.0:
                sp_in = self._inside(pt.pos_ned_m, self._target, self._turn_m,
                                     p.alt_acceptance_m)
                overshot = self._along_to_go(pt.pos_ned_m) < -self._turn_m
                if inside and sp_in and not self._heading_ok():
                    self._exit_mps = 0.0  # the asked heading is not there yet: stop and wait
                elif (inside and sp_in) or overshot:
                    self._advance()       # pass through: the point turns onto the next leg
                return
            if not (inside and arrived(pt, self._target) and self._heading_ok()):
                return
            c = item.command
            if c == mi.NAV_LAND:
                self.landing = True
                self.phase = "land"
            elif c == mi.NAV_LOITER_UNLIM:
                self.phase = "loiter"      # until the operator moves on
            elif c == mi.NAV_LOITER_TURNS:
                self.phase = "orbit"
                self.orbit.track(pt.pos_ned_m)
            elif self._hold_left_s > 0.0:
                self.phase = "hold"
            else:
                self._advance()

    def _heading_ok(self) -> bool:
        return self.heading.ok(self._yaw, self._item_s)

    def _steer_yaw(self, dt_s: float) -> None:
        free = NAN if math.isfinite(self.heading.goal_rad) else self._mode_yaw()
        self.heading.step(dt_s, free)

    def _mode_yaw(self) -> float:
        """MPC_YAW_MODE's heading, NaN to keep the present one."""
        mode, pt = self.params.yaw_mode, self.point
        if self.phase in ("climb", "takeoff", "delay", "land", "loiter", "hold"):
            return NAN
        if mode == 3:
            v = pt.vel_ned_mps
            return math.atan2(v[1], v[0]) if math.hypot(v[0], v[1]) > ALONG_TRACK_MIN_MPS \
                else NAN
        if mode in (1, 2):
            h = self.home_ned_m
            dn, de = h[0] - self._pos[0], h[1] - self._pos[1]
            if math.hypot(dn, de) < FACE_TARGET_MIN_M:
                return NAN
            yaw = math.atan2(de, dn)
            return yaw if mode == 1 else wrap_pi(yaw + math.pi)
        target = self.orbit.centre_ned_m if self.phase == "orbit" else self._target
        dn, de = target[0] - pt.pos_ned_m[0], target[1] - pt.pos_ned_m[1]
        return math.atan2(de, dn) if math.hypot(dn, de) > FACE_TARGET_MIN_M else NAN

    def take_reached(self) -> list[int]:
        out, self.reached = self.reached, []
        return out
