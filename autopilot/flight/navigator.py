"""Setpoints of the autonomous modes: takeoff, hold (and reposition), land, RTL, mission.

PX4 trajectory_setpoint semantics (NaN = not controlled). Takeoff, hold, reposition and RTL
move along a LineSegment: the setpoint travels at the mode's speed and brakes into its end,
with velocity feed-forward; the mission's jerk-limited moves are the MissionExecutor's.
Landing holds the horizontal position and descends at MPC_LAND_SPEED under velocity control.

Hold entered at speed (a paused mission, HOLD from a move) stops ahead, as PX4's multirotor
Loiter does: the hold point is the braking distance ahead along the course over ground,
v·(v / (2·MPC_ACC_HOR) + 0.6 s) (PX4's estimate: a jerk-limited stop with an acceleration ramp
of 0.6·MPC_JERK_AUTO), and a jerk-limited setpoint starting at the vehicle's velocity brakes
into it. Holding where the switch happened would overshoot and fly back.
"""
from __future__ import annotations

import math

from autopilot.control.cascade import TrajectorySetpoint, VehicleState
from autopilot.flight.jerk_limited import JerkLimitedPoint
from autopilot.flight.mission_executor import MissionExecutor
from quadsitl.modes import FlightMode
from autopilot.flight.trajectory import LineSegment, MotionLimits, arrived, velocity_toward
from autopilot.flight.vehicle_params import NavigationParams
from quadsitl.rotation import euler_from_quat

NAN = float("nan")
TAKEOFF_BRAKE_MPS2 = 0.5
BRAKE_RAMP_S = 0.6        # PX4's braking estimate: the deceleration ramps up in 0.6 s
BRAKE_MIN_MPS = 0.2       # slower than this, hold where the vehicle is


def braking_distance_m(speed_mps: float, acc_mps2: float) -> float:
    """How far a multirotor at ``speed_mps`` travels while it brakes to a stop (PX4's
    estimate for its Loiter: constant deceleration ``acc_mps2`` after a ramp)."""
    return speed_mps * (speed_mps / (2.0 * acc_mps2) + BRAKE_RAMP_S)


class Navigator:
    def __init__(self, params: NavigationParams | None = None):
        self.params = params or NavigationParams()
        self.hold_ned_m = (0.0, 0.0, 0.0)
        self.hold_yaw_rad = 0.0
        self.takeoff_target_z_m = 0.0
        self.home_ned_m = (0.0, 0.0, 0.0)
        self.rally_ne_m: list[tuple[float, float]] = []   # uploaded rally points (north, east)
        self.rtl_destination_ned_m = self.home_ned_m
        self.mission: MissionExecutor | None = None
        self._segment: LineSegment | None = None
        self._brake: JerkLimitedPoint | None = None   # hold entered at speed: braking into it
        self._sp = (0.0, 0.0, 0.0)
        self._rtl_phase = ""
        self._landing = False

    # ---- mode entry ---------------------------------------------------------------------
    def enter(self, mode: FlightMode, state: VehicleState, takeoff_target_z_m: float = NAN,
              mission: MissionExecutor | None = None, mission_index: int = 0,
              landed: bool = False) -> None:
        """Set up the new mode from the present position and heading."""
        self.hold_yaw_rad = euler_from_quat(state.q_wxyz)[2]
        here = tuple(float(v) for v in state.pos_ned_m)
        p = self.params
        self._landing = False
        self._segment = None
        self._brake = None
        if mode == FlightMode.TAKEOFF:
            self.takeoff_target_z_m = takeoff_target_z_m
            self.hold_ned_m = (here[0], here[1], takeoff_target_z_m)
            self._segment = LineSegment(here, self.hold_ned_m, p.takeoff_speed_mps,
                                        TAKEOFF_BRAKE_MPS2)
        elif mode == FlightMode.LOITER:
            if not (self.hold_ned_m[2] == self.takeoff_target_z_m and self._near(here, 0.6)):
                self._hold_ahead(here, state.vel_ned_mps)  # not just after a takeoff
        elif mode == FlightMode.LAND:
            self.hold_ned_m = here
        elif mode == FlightMode.RTL:
            self._sp = here
            self._start_rtl(here)
        elif mode == FlightMode.MISSION and mission is not None:
            self.mission = mission
            mission.home_ned_m = self.home_ned_m
            mission.params = p          # parameters changed while paused count on resume
            mission.start(mission_index, here, self.hold_yaw_rad, landed,
                          self.home_ned_m[2] - p.takeoff_alt_m)
        self._sp = here if self._segment is None else self._segment.start

    def hold_at(self, state: VehicleState) -> None:
        """Hold exactly where the vehicle is, whatever its speed (a fence breach: braking on
        would carry it further out)."""
        self._brake = None
        self._segment = None
        self.hold_ned_m = self._sp = tuple(float(v) for v in state.pos_ned_m)

    def _hold_ahead(self, here, vel_ned_mps) -> None:
        """Hold where a stop from the present velocity ends (see the module docstring)."""
        vn, ve, vd = (float(v) for v in vel_ned_mps)
        speed = math.hypot(vn, ve)
        if not speed >= BRAKE_MIN_MPS:      # also NaN: no velocity known
            self.hold_ned_m = here
            return
        p = self.params
        d = braking_distance_m(speed, p.acc_hor_mps2) / speed
        self.hold_ned_m = (here[0] + vn * d, here[1] + ve * d, here[2])
        self._brake = JerkLimitedPoint(here, (vn, ve, vd), jerk_mps3=p.jerk_auto_mps3,
                                       acc_mps2=p.acc_hor_mps2)

    def _braking_setpoint(self, dt_s: float) -> TrajectorySetpoint:
        p, pt, hold = self.params, self._brake, self.hold_ned_m
        limits = MotionLimits(max(p.cruise_speed_mps, pt.speed_mps), p.auto_up_mps,
                              p.auto_down_mps, p.acc_hor_mps2, p.jerk_auto_mps3)
        pt.step(velocity_toward(pt.pos_ned_m, hold, 0.0, limits, speed_mps=pt.speed_mps), dt_s)
        if arrived(pt, hold):
            self._brake = None
            return TrajectorySetpoint(pos_ned_m=hold, vel_ned_mps=(0.0, 0.0, 0.0),
                                      yaw_rad=self.hold_yaw_rad)
        return TrajectorySetpoint(pos_ned_m=pt.pos_ned_m, vel_ned_mps=pt.vel_ned_mps,
                                  acc_ned_mps2=pt.acc_ned_mps2, yaw_rad=self.hold_yaw_rad)

    def _near(self, here, dist_m: float) -> bool:
        return math.dist(here, self.hold_ned_m) < dist_m

    def reposition(self, target_ned_m, state: VehicleState, speed_mps: float = NAN) -> None:
        """Fly to ``target_ned_m`` and hold there (DO_REPOSITION in HOLD)."""
        here = tuple(float(v) for v in state.pos_ned_m)
        speed = speed_mps if math.isfinite(speed_mps) and speed_mps > 0 else \
            self.params.cruise_speed_mps
        self._segment = LineSegment(here, target_ned_m, speed, self.params.acc_hor_mps2 / 2)
        self._brake = None
        self.hold_ned_m = tuple(float(v) for v in target_ned_m)

    # ---- RTL ----------------------------------------------------------------------------
    def _start_rtl(self, here) -> None:
        """Return to the nearest safe point, home or a rally point (PX4's RTL_TYPE 0); the
        ground there is taken at home's height (flat ground: no terrain model)."""
        p = self.params
        home_z = self.home_ned_m[2]
        places = [self.home_ned_m[:2]] + list(self.rally_ne_m)
        n, e = min(places, key=lambda ne: math.hypot(ne[0] - here[0], ne[1] - here[1]))
        self.rtl_destination_ned_m = (n, e, home_z)
        climb_z = min(here[2], home_z - p.rtl_return_alt_m)
        self._rtl_phase = "climb"
        self._segment = LineSegment(here, (here[0], here[1], climb_z), p.auto_up_mps,
                                    TAKEOFF_BRAKE_MPS2)

    def _rtl_next(self) -> None:
        p = self.params
        end = self._segment.end
        home = self.rtl_destination_ned_m
        if self._rtl_phase == "climb":
            self._rtl_phase = "return"
            self._segment = LineSegment(end, (home[0], home[1], end[2]), p.cruise_speed_mps,
                                        p.acc_hor_mps2 / 2)
        elif self._rtl_phase == "return":
            self._rtl_phase = "descend"
            descend_z = max(end[2], home[2] - p.rtl_descend_alt_m)
            self._segment = LineSegment(end, (home[0], home[1], descend_z), p.auto_down_mps,
                                        TAKEOFF_BRAKE_MPS2)
        elif self._rtl_phase == "descend":
            self._rtl_phase = "land"
            self.hold_ned_m = end
            self._landing = True

    # ---- queries ------------------------------------------------------------------------
    def takeoff_reached(self, state: VehicleState) -> bool:
        return (abs(float(state.pos_ned_m[2]) - self.takeoff_target_z_m)
                < self.params.takeoff_acceptance_m
                and self._segment is not None and self._segment.done)

    @property
    def rtl_landing(self) -> bool:
        return self._rtl_phase == "land"

    # ---- setpoints ----------------------------------------------------------------------
    def _land_setpoint(self) -> TrajectorySetpoint:
        x, y, _ = self.hold_ned_m
        return TrajectorySetpoint(pos_ned_m=(x, y, NAN),
                                  vel_ned_mps=(NAN, NAN, self.params.land_speed_mps),
                                  yaw_rad=self.hold_yaw_rad)

    def update(self, mode: FlightMode, dt_s: float, pos_ned_m=None,
               landed: bool = False, yaw_rad: float = NAN) -> TrajectorySetpoint:
        """The setpoint of ``mode``; the vehicle's position and heading (NaN: unknown) judge
        the mission's progress."""
        if mode == FlightMode.LAND or (mode == FlightMode.RTL and self._landing):
            return self._land_setpoint()
        if mode == FlightMode.MISSION and self.mission is not None:
            return self.mission.update(pos_ned_m if pos_ned_m is not None else self._sp,
                                       landed, dt_s, yaw_rad)
        if self._segment is not None and mode in (FlightMode.TAKEOFF, FlightMode.LOITER,
                                                  FlightMode.RTL):
            self._sp, vel = self._segment.step(dt_s)
            if mode == FlightMode.RTL and self._segment.done:
                self._rtl_next()
            return TrajectorySetpoint(pos_ned_m=self._sp, vel_ned_mps=vel,
                                      yaw_rad=self.hold_yaw_rad)
        if self._brake is not None and mode == FlightMode.LOITER:
            return self._braking_setpoint(dt_s)
        return TrajectorySetpoint(pos_ned_m=self.hold_ned_m, vel_ned_mps=(0.0, 0.0, 0.0),
                                  yaw_rad=self.hold_yaw_rad)


