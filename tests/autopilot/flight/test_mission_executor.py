"""The mission executor on its own, with a vehicle that follows the setpoint (optionally a
few hundred milliseconds behind): pass-through vs hold, DO_JUMP counts, DO_CHANGE_SPEED,
DO_SET_HOME, CONDITION_YAW, NAV_LOITER_TURNS geometry, NAV_LOITER_UNLIM and resume."""
from __future__ import annotations

import math
from collections import deque
from dataclasses import replace

import pytest

from autopilot.control.cascade import VehicleState
from autopilot.flight.mission_executor import MissionExecutor
from autopilot.flight.mission_heading import Heading
from quadsitl.modes import FlightMode
from autopilot.flight.navigator import Navigator
from autopilot.flight.orbit import Orbit
from autopilot.flight.vehicle_params import NavigationParams
from quadsitl import mission_item as mi

NAN = float("nan")
DT = 0.008
P = NavigationParams()


def to_ned(item):
    """Items in these tests carry north/east in centimetres (x, y) and height (z)."""
    return (item.x / 100.0, item.y / 100.0, -item.z)


def wp(seq, n, e, alt=10.0, hold=0.0, cmd=mi.NAV_WAYPOINT, p2=0.0, p3=0.0, p4=NAN):
    return mi.MissionItem(seq, mi.FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, param1=hold, param2=p2,
                          param3=p3, param4=p4, x=round(n * 100), y=round(e * 100), z=alt)


def do(seq, cmd, p1=0.0, p2=0.0, p3=0.0, p4=0.0):
    return mi.MissionItem(seq, mi.FRAME_MISSION, cmd, param1=p1, param2=p2, param3=p3,
                          param4=p4)


class Flight:
    """Runs an executor against a vehicle at the setpoint ``lag_s`` ago."""

    def __init__(self, items, start_ned=(0.0, 0.0, -10.0), yaw=0.0, lag_s=0.0, params=P,
                 landed=False):
        self.ex = MissionExecutor(items, params, to_ned)
        self.ex.start(0, start_ned, yaw, landed=landed)
        self.pos = tuple(start_ned)
        self.t = 0.0
        self.lag = deque([self.pos] * max(1, int(lag_s / DT)))
        self.log = []          # (t, setpoint, vehicle position, phase, index)
        self.reached = []      # (t, seq, vehicle position, setpoint speed)

    def run(self, t_max_s: float, until=None):
        end = self.t + t_max_s
        while self.t < end and not self.ex.finished:
            landing = self.ex.landing
            sp = self.ex.update(self.pos, landed=landing and self.pos[2] >= -0.01, dt_s=DT)
            self.t += DT
            if landing:      # velocity-controlled descent
                z = min(0.0, self.pos[2] + sp.vel_ned_mps[2] * DT)
                self.pos = (self.pos[0], self.pos[1], z)
            else:
                self.lag.append(sp.pos_ned_m)
                self.pos = self.lag.popleft()
            speed = math.hypot(*sp.vel_ned_mps[:2]) if not landing else 0.0
            for seq in self.ex.take_reached():
                self.reached.append((self.t, seq, self.pos, speed))
            self.log.append((self.t, sp, self.pos, self.ex.phase, self.ex.index))
            if until is not None and until(self):
                return
        return

    def seqs(self):
        return [r[1] for r in self.reached]


def test_pass_through_waypoint_keeps_speed_and_a_hold_waypoint_stops():
    items = [wp(0, 0, 0), wp(1, 40, 0), wp(2, 70, 30, hold=2.0), wp(3, 100, 30)]
    f = Flight(items, lag_s=0.2)
    f.run(120)
    assert f.ex.finished and f.seqs() == [0, 1, 2, 3]
    by_seq = {r[1]: r for r in f.reached}
    # 45° turn at 1: corner speed √(3·2·tan 67.5°) = 3.81 m/s, 76 % of the 5 m/s cruise.
    t1, _, pos1, v1 = by_seq[1]
    assert v1 == pytest.approx(math.sqrt(3 * 2 * math.tan(math.radians(67.5))), abs=0.3)
    assert v1 > 0.5 * P.cruise_speed_mps
    assert math.hypot(pos1[0] - 40, pos1[1]) <= P.acceptance_radius_m
    # Over the turn the setpoint never slows below the corner speed by much.
    turn = [math.hypot(*s[1].vel_ned_mps[:2]) for s in f.log if t1 - 1 <= s[0] <= t1 + 1]
    assert min(turn) > 0.8 * v1
    # Waypoint 2 (hold 2 s): the setpoint is at rest on it for the hold.
    t2 = by_seq[2][0]
    still = [s for s in f.log if t2 - 2.0 + DT <= s[0] <= t2 - DT]
    assert still and all(math.hypot(*s[1].vel_ned_mps[:2]) < 0.06 for s in still)
    assert all(math.dist(s[1].pos_ned_m, (70, 30, -10)) < 0.03 for s in still)
    assert by_seq[2][3] < 0.06


def test_acceptance_radius_from_param2_and_waiting_for_a_lagging_vehicle():
    # param2 = 5 m; the vehicle trails the setpoint by 0.5 s. The item is reached only with
    # the vehicle inside 5 m (not the setpoint alone).
    items = [wp(0, 0, 0), wp(1, 40, 0, p2=5.0), wp(2, 40, 40)]
    f = Flight(items, lag_s=0.5)
    f.run(60)
    (t1, _, pos1, _), = [r for r in f.reached if r[1] == 1]
    d = math.hypot(pos1[0] - 40, pos1[1])
    assert 4.0 < d <= 5.0
    # With param2 = 0 it is NAV_ACC_RAD (2 m).
    f = Flight([wp(0, 0, 0), wp(1, 40, 0), wp(2, 40, 40)], lag_s=0.5)
    f.run(60)
    (_, _, pos1, _), = [r for r in f.reached if r[1] == 1]
    assert 1.0 < math.hypot(pos1[0] - 40, pos1[1]) <= 2.0


def test_do_jump_repeats_then_goes_on_and_forever_keeps_looping():
    items = [wp(0, 0, 0), wp(1, 10, 0), do(2, mi.DO_JUMP, 0, 2), wp(3, 10, 10)]
    f = Flight(items)
    f.run(200)
    assert f.ex.finished
    assert f.seqs() == [0, 1, 2, 0, 1, 2, 0, 1, 2, 3]
    forever = [wp(0, 0, 0), wp(1, 10, 0), do(2, mi.DO_JUMP, 0, -1), wp(3, 10, 10)]
    f = Flight(forever)
    f.run(200)
    assert not f.ex.finished and f.seqs().count(2) >= 5 and 3 not in f.seqs()


def test_do_jump_loop_without_a_place_to_fly_ends_instead_of_hanging():
    items = [do(0, mi.DO_CHANGE_SPEED, 1, 3.0), do(1, mi.DO_JUMP, 0, -1)]
    ex = MissionExecutor(items, P, to_ned)
    ex.start(0, (0, 0, -10), 0.0)
    assert ex.finished


def test_do_change_speed_sets_cruise_and_minus_two_restores_the_default():
    items = [wp(0, 0, 0), do(1, mi.DO_CHANGE_SPEED, 1, 2.0), wp(2, 40, 0),
             do(3, mi.DO_CHANGE_SPEED, 1, -2.0), wp(4, 80, 0),
             do(5, mi.DO_CHANGE_SPEED, 2, 1.0), wp(6, 80, 0, alt=20.0)]
    f = Flight(items)
    f.run(200)
    assert f.ex.finished

    def top(seq_from, seq_to, k):
        t0 = next(r[0] for r in f.reached if r[1] == seq_from)
        t1 = next(r[0] for r in f.reached if r[1] == seq_to)
        vs = [s[1].vel_ned_mps for s in f.log if t0 < s[0] <= t1]
        return max(math.hypot(v[0], v[1]) if k == "xy" else -v[2] for v in vs)

    assert top(1, 2, "xy") == pytest.approx(2.0, abs=0.01)
    assert top(3, 4, "xy") == pytest.approx(P.cruise_speed_mps, abs=0.01)
    assert top(5, 6, "z") == pytest.approx(1.0, abs=0.01)   # climb rate type


def test_do_set_home_current_position_or_the_items_place():
    here = (3.0, 4.0, -10.0)
    ex = MissionExecutor([do(0, mi.DO_SET_HOME, 1), wp(1, 3, 4)], P, to_ned)
    ex.start(0, here, 0.0)
    assert ex.home_request == here and ex.home_ned_m == here
    assert ex.take_reached() == [0]
    there = mi.MissionItem(0, mi.FRAME_GLOBAL_RELATIVE_ALT_INT, mi.DO_SET_HOME, param1=0,
                           x=1500, y=-700, z=2.0)
    ex = MissionExecutor([there, wp(1, 3, 4)], P, to_ned)
    ex.start(0, here, 0.0)
    assert ex.home_request == (15.0, -7.0, -2.0)


def test_condition_yaw_absolute_relative_direction_and_rate():
    def yaw_run(item, yaw0_deg):
        f = Flight([wp(0, 0, 0), item, wp(2, 0, 0)], yaw=math.radians(yaw0_deg))
        f.run(60, until=lambda fl: fl.ex.index == 2)
        ys = [(s[0], math.degrees(s[1].yaw_rad)) for s in f.log if s[3] == "yaw"]
        t_turn = ys[-1][0] - ys[0][0]
        return f, ys, t_turn

    # Absolute 90° at 30°/s the shortest way from 0°: 3 s, ends on 90°.
    f, ys, t_turn = yaw_run(do(1, mi.CONDITION_YAW, 90, 30, 0, 0), 0.0)
    assert t_turn == pytest.approx(3.0, abs=0.05)
    assert f.log[-1][1].yaw_rad == pytest.approx(math.radians(90))
    assert all(0 <= y <= 90.0 + 1e-6 for _, y in ys)
    # Absolute 90° counter-clockwise from 0°: the long way, 270° at 30°/s = 9 s through −90°.
    f, ys, t_turn = yaw_run(do(1, mi.CONDITION_YAW, 90, 30, -1, 0), 0.0)
    assert t_turn == pytest.approx(9.0, abs=0.05)
    assert any(abs(y + 90.0) < 1.0 for _, y in ys)
    assert f.log[-1][1].yaw_rad == pytest.approx(math.radians(90))
    # Relative +45° clockwise from 100°, rate 0 = MPC_YAWRAUTO_MAX (45°/s): 1 s, to 145°.
    f, ys, t_turn = yaw_run(do(1, mi.CONDITION_YAW, 45, 0, 1, 1), 100.0)
    assert t_turn == pytest.approx(1.0, abs=0.05)
    assert f.log[-1][1].yaw_rad == pytest.approx(math.radians(145))
    # The vehicle holds its place meanwhile.
    assert all(math.dist(s[1].pos_ned_m, (0, 0, -10)) < 0.05 for s in f.log if s[3] == "yaw")


def test_waypoint_yaw_param4_and_yaw_mode_face_the_waypoint():
    f = Flight([wp(0, 0, 0), wp(1, 0, 30, p4=-90.0)])   # east of us, but yaw −90° asked
    f.run(60)
    assert f.log[-1][1].yaw_rad == pytest.approx(math.radians(-90))
    f = Flight([wp(0, 0, 0), wp(1, 0, 30)])   # NaN: MPC_YAW_MODE 0 faces it (east, 90°)
    f.run(3.0)
    assert f.log[-1][1].yaw_rad == pytest.approx(math.radians(90), abs=1e-6)
    # ... turned at MPC_YAWRAUTO_MAX: 90° takes 2 s.
    at_1s = next(s for s in f.log if s[0] >= 1.0)
    assert math.degrees(at_1s[1].yaw_rad) == pytest.approx(45.0, abs=0.5)


def test_orbit_geometry_by_hand():
    o = Orbit((20.0, 0.0, -10.0), 5.0, clockwise=True, turns=1, speed_mps=5.0, acc_mps2=3.0)
    assert o.speed_mps == pytest.approx(math.sqrt(0.5 * 3.0 * 5.0))   # 2.74 m/s
    assert o.entry_point((30.0, 0.0, -10.0)) == (25.0, 0.0, -10.0)
    assert o.entry_point((20.0, 0.0, -3.0)) == (25.0, 0.0, -10.0)   # over the centre: north
    v = o.speed_mps
    # Due north of the centre, clockwise (seen from above) is eastward.
    assert o.velocity((25.0, 0.0, -10.0)) == pytest.approx((0.0, v, 0.0))
    # One metre outside: pulled in at 1 m/s; one metre low: up at 1 m/s.
    assert o.velocity((26.0, 0.0, -9.0)) == pytest.approx((-1.0, v, -1.0))
    ccw = Orbit((20.0, 0.0, -10.0), 5.0, clockwise=False, turns=1, speed_mps=5.0,
                acc_mps2=3.0)
    assert ccw.velocity((20.0, 5.0, -10.0)) == pytest.approx((v, 0.0, 0.0))   # east → north


def test_loiter_turns_flies_the_turns_at_the_radius_then_continues():
    # Two counter-clockwise turns (negative radius) of 6 m around (30, 0), then on to (30, 30).
    items = [wp(0, 0, 0), wp(1, 30, 0, hold=2.0, cmd=mi.NAV_LOITER_TURNS, p3=-6.0),
             wp(2, 30, 30)]
    f = Flight(items)
    f.run(200)
    assert f.ex.finished and f.seqs() == [0, 1, 2]
    orbit = [s for s in f.log if s[3] == "orbit"]
    rho = [math.hypot(s[1].pos_ned_m[0] - 30, s[1].pos_ned_m[1]) for s in orbit]
    assert min(rho) > 5.7 and max(rho) < 6.3
    swept = 0.0
    for a, b in zip(orbit, orbit[1:]):
        ba = math.atan2(a[1].pos_ned_m[1], a[1].pos_ned_m[0] - 30)
        bb = math.atan2(b[1].pos_ned_m[1], b[1].pos_ned_m[0] - 30)
        swept += (bb - ba + math.pi) % (2 * math.pi) - math.pi
    assert math.degrees(swept) == pytest.approx(-720.0, abs=3.0)   # CCW: bearing decreases
    # 2 × 2π × 6 m at √(0.5·3·6) = 3 m/s: 25.1 s, plus getting up to speed.
    duration = orbit[-1][0] - orbit[0][0]
    assert 25.1 <= duration <= 28.0
    # Entered from the approach side: the nearest point of the circle, (24, 0).
    assert math.dist(orbit[0][1].pos_ned_m, (24.0, 0.0, -10.0)) < 0.05
    # Radius 0: NAV_LOITER_RAD.
    f = Flight([wp(0, 0, 0), wp(1, 30, 0, hold=1.0, cmd=mi.NAV_LOITER_TURNS, p3=0.0)])
    f.run(5.0)
    assert f.ex.orbit.radius_m == P.loiter_radius_m and f.ex.orbit.sign == 1.0


def test_loiter_time_holds_and_loiter_unlim_waits_for_the_operator():
    f = Flight([wp(0, 0, 0), wp(1, 20, 0, hold=4.0, cmd=mi.NAV_LOITER_TIME), wp(2, 0, 0)])
    f.run(100)
    held = [s for s in f.log if s[3] == "hold"]
    assert held[-1][0] - held[0][0] == pytest.approx(4.0, abs=0.02)
    f = Flight([wp(0, 0, 0), wp(1, 20, 0, cmd=mi.NAV_LOITER_UNLIM), wp(2, 0, 0)])
    f.run(60)
    assert f.seqs() == [0] and f.ex.phase == "loiter" and not f.ex.finished
    f.ex.set_current(2)           # MISSION_SET_CURRENT: move on
    f.run(60)
    assert f.ex.finished and f.seqs() == [0, 2]


def test_takeoff_land_and_the_implicit_climb_from_the_ground():
    items = [mi.MissionItem(0, mi.FRAME_GLOBAL_RELATIVE_ALT_INT, mi.NAV_TAKEOFF, z=8.0),
             wp(1, 20, 0), mi.MissionItem(2, mi.FRAME_GLOBAL_RELATIVE_ALT_INT, mi.NAV_LAND,
                                          x=2000, y=500, z=0.0)]
    f = Flight(items, start_ned=(0.0, 0.0, 0.0), landed=True)
    assert f.ex.taking_off and f.ex.phase == "takeoff"
    f.run(200)
    assert f.ex.finished and f.seqs() == [0, 1, 2]
    assert f.pos == pytest.approx((20.0, 5.0, 0.0), abs=0.05)
    climb = [-s[1].vel_ned_mps[2] for s in f.log if s[3] == "takeoff"]
    assert max(climb) == pytest.approx(P.takeoff_speed_mps, abs=1e-3)
    # No NAV_TAKEOFF first: climbs straight up to the waypoint's height, then flies.
    f = Flight([wp(0, 20, 0, alt=6.0)], start_ned=(0.0, 0.0, 0.0), landed=True)
    assert f.ex.implicit_takeoff
    f.run(2.0)
    assert all(s[1].pos_ned_m[:2] == (0.0, 0.0) for s in f.log)
    f.run(100)
    assert f.ex.finished and f.pos == pytest.approx((20.0, 0.0, -6.0), abs=0.03)


def test_rtl_item_ends_the_mission_asking_for_rtl():
    ex = MissionExecutor([wp(0, 0, 0), do(1, mi.NAV_RETURN_TO_LAUNCH)], P, to_ned)
    ex.start(1, (0, 0, -10), 0.0)
    assert ex.wants_rtl and ex.finished and ex.take_reached() == [1]


def state_at(pos, yaw=0.0):
    q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    return VehicleState(pos, (0.0, 0.0, 0.0), q, (0.0, 0.0, 0.0))


def test_resume_after_pause_continues_the_item_with_its_hold_time_left():
    """HOLD then MISSION again: the node hands the same executor back (navigator.enter with
    the executor's own index); the hold already waited is not waited again, the item is not
    reported twice, nothing is skipped."""
    items = [wp(0, 0, 0), wp(1, 20, 0, hold=5.0), wp(2, 20, 20)]
    nav = Navigator(P)
    ex = MissionExecutor(items, P, to_ned)
    nav.enter(FlightMode.MISSION, state_at((0.0, 0.0, -10.0)), mission=ex, mission_index=0)
    pos, t, reached = (0.0, 0.0, -10.0), 0.0, []
    hold_t0 = None
    while t < 60 and not (hold_t0 is not None and t - hold_t0 >= 2.0):
        sp = nav.update(FlightMode.MISSION, DT, pos)
        pos, t = sp.pos_ned_m, t + DT
        reached += ex.take_reached()
        if ex.phase == "hold" and hold_t0 is None:
            hold_t0 = t
    assert reached == [0] and ex.index == 1
    # Paused (HOLD) for a while somewhere else nearby, then MISSION again at the same item.
    nav.enter(FlightMode.LOITER, state_at(pos))
    pos = (19.0, 1.0, -10.0)
    nav.enter(FlightMode.MISSION, state_at(pos), mission=ex, mission_index=ex.index)
    held_s = 0.0
    while t < 120 and 1 not in reached:
        sp = nav.update(FlightMode.MISSION, DT, pos)
        pos, t = sp.pos_ned_m, t + DT
        reached += ex.take_reached()
        held_s += DT if ex.phase == "hold" else 0.0
    assert reached == [0, 1]
    # Back to the waypoint first, then the 3 s of hold left, not the whole 5 s again.
    assert held_s == pytest.approx(3.0, abs=0.02)
    # Mid-leg pause: the leg continues to the same waypoint, nothing skipped.
    while t < 120 and 2 not in reached and not ex.finished:
        if ex.phase == "fly" and math.dist(pos, (20, 20, -10)) < 10.0:
            break
        sp = nav.update(FlightMode.MISSION, DT, pos)
        pos, t = sp.pos_ned_m, t + DT
        reached += ex.take_reached()
    nav.enter(FlightMode.MISSION, state_at(pos), mission=ex, mission_index=ex.index)
    while t < 200 and not ex.finished:
        sp = nav.update(FlightMode.MISSION, DT, pos)
        pos, t = sp.pos_ned_m, t + DT
        reached += ex.take_reached()
    assert reached == [0, 1, 2] and math.dist(pos, (20, 20, -10)) < 0.05


def test_starting_at_another_item_begins_it_afresh():
    items = [wp(0, 0, 0), wp(1, 20, 0, hold=5.0), wp(2, 20, 20)]
    ex = MissionExecutor(items, P, to_ned)
    ex.start(0, (0, 0, -10), 0.0)
    ex.start(2, (0, 0, -10), 0.0)
    assert ex.index == 2 and ex.phase == "fly"


def test_condition_yaw_waits_for_the_vehicles_heading_within_mis_yaw_err():
    ex = MissionExecutor([wp(0, 0, 0), do(1, mi.CONDITION_YAW, 90, 90, 0, 0), wp(2, 0, 0)],
                         P, to_ned)
    ex.start(0, (0, 0, -10), 0.0)
    here = (0.0, 0.0, -10.0)
    for _ in range(int(5.0 / DT)):             # the vehicle's heading stuck at 0°
        ex.update(here, False, DT, yaw_rad=0.0)
    assert ex.index == 1 and ex.phase == "yaw"
    ex.update(here, False, DT, yaw_rad=math.radians(90 - 13))   # outside 12°
    assert ex.index == 1
    ex.update(here, False, DT, yaw_rad=math.radians(90 - 11))   # inside
    assert ex.take_reached() == [0, 1]


def test_a_waypoint_heading_is_waited_for_until_mis_yaw_tmt():
    items = [wp(0, 0, 0), wp(1, 10, 0, p4=180.0), wp(2, 20, 0)]
    ex = MissionExecutor(items, P, to_ned)
    ex.start(0, (0, 0, -10), 0.0)
    t, pos = 0.0, (0.0, 0.0, -10.0)
    while t < P.yaw_timeout_s - 0.5:          # the vehicle's heading stuck at 0°
        pos = ex.update(pos, False, DT, yaw_rad=0.0).pos_ned_m
        t += DT
    assert ex.index == 1 and math.dist(pos, (10, 0, -10)) < 0.05   # waiting at it
    while t < P.yaw_timeout_s + 0.5:
        pos = ex.update(pos, False, DT, yaw_rad=0.0).pos_ned_m
        t += DT
    assert ex.index == 2          # MIS_YAW_TMT (10 s) gone by: on without the heading


def test_takeoff_item_in_the_air_is_a_waypoint():
    takeoff = mi.MissionItem(0, mi.FRAME_GLOBAL_RELATIVE_ALT_INT, mi.NAV_TAKEOFF, x=1000, y=0,
                             z=10.0)
    f = Flight([takeoff, wp(1, 10, 10)], start_ned=(0.0, 0.0, -10.0), landed=False)
    assert f.ex.phase == "fly"
    f.run(60)
    assert f.ex.finished and f.seqs() == [0, 1]
    assert min(math.dist(s[1].pos_ned_m, (10, 0, -10)) for s in f.log) < 0.05


def test_heading_rule_timeout_zero_never_waits_and_minus_one_always_waits():
    h = Heading(replace(P, yaw_timeout_s=0.0), yaw_rad=0.0)
    h.face(math.pi)
    assert h.ok(0.0, 0.0)                       # MIS_YAW_TMT 0: never waits
    h = Heading(replace(P, yaw_timeout_s=-1.0), yaw_rad=0.0)
    h.face(math.pi)
    assert not h.ok(0.0, 1e6)                   # −1: waits however long
    assert h.ok(math.radians(170.0), 0.0)       # within MIS_YAW_ERR (12°) of 180°
    assert not h.ok(math.radians(160.0), 0.0)
    h.clear()
    assert h.ok(0.0, 0.0)                       # nothing asked


def test_waypoints_closer_than_the_acceptance_radius_fly_their_curve_not_wide_loops():
    """18 points on an r = 5 m circle (1.74 m apart, NAV_ACC_RAD 2 m): each turn must fit in
    half a leg, so the speed stays near √(a·R) and the path near the circle."""
    r_m, n = 5.0, 18
    pts = [(r_m * math.cos(2 * math.pi * k / n), r_m * math.sin(2 * math.pi * k / n))
           for k in range(n + 1)]
    items = [wp(k, nn, ee) for k, (nn, ee) in enumerate(pts)]
    f = Flight(items, start_ned=(r_m, 0.0, -10.0), lag_s=0.2)
    f.run(120.0)
    assert f.ex.finished
    radii = [math.hypot(sp.pos_ned_m[0], sp.pos_ned_m[1]) for _, sp, _, _, _ in f.log]
    assert max(abs(x - r_m) for x in radii) < 0.5
    speeds = [s for *_, s in f.reached[1:-1]]
    assert max(speeds) <= math.sqrt(0.5 * P.acc_hor_mps2 * r_m) * 1.1   # ≈ 2.7 m/s, not 5
    assert min(speeds) > 1.5                                             # nor stop-and-go
