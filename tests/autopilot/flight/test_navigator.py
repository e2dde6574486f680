"""Navigator setpoints: takeoff climb profile, hold, landing descent."""
from __future__ import annotations

import math

import pytest

from autopilot.control.cascade import VehicleState
from quadsitl.modes import FlightMode
from autopilot.flight.navigator import TAKEOFF_BRAKE_MPS2, Navigator, braking_distance_m
from autopilot.flight.vehicle_params import NavigationParams


def state_at(x, y, z, yaw=0.0) -> VehicleState:
    q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    return VehicleState((x, y, z), (0.0, 0.0, 0.0), q, (0.0, 0.0, 0.0))


def test_takeoff_climbs_at_takeoff_speed_and_arrives_with_zero_speed():
    nav = Navigator(NavigationParams(takeoff_speed_mps=1.5))
    nav.enter(FlightMode.TAKEOFF, state_at(1.0, 2.0, 0.0, yaw=0.5), takeoff_target_z_m=-5.0)
    speeds, zs = [], []
    for _ in range(int(10 / 0.004)):
        sp = nav.update(FlightMode.TAKEOFF, 0.004)
        speeds.append(-sp.vel_ned_mps[2])
        zs.append(sp.pos_ned_m[2])
        assert sp.pos_ned_m[0:2] == (1.0, 2.0) and sp.yaw_rad == pytest.approx(0.5)
    assert max(speeds) == pytest.approx(1.5)
    assert zs[-1] == -5.0 and speeds[-1] == 0.0
    assert all(b <= a + 1e-12 for a, b in zip(zs, zs[1:]))  # monotonic climb, no overshoot
    # Braking: at 0.5 m to go the speed is √(2·a·0.5) = 0.707 m/s.
    k = next(i for i, z in enumerate(zs) if z <= -4.5)
    assert speeds[k] == pytest.approx(math.sqrt(2 * TAKEOFF_BRAKE_MPS2 * 0.5), abs=0.02)


def test_takeoff_is_reached_only_near_the_target_with_the_setpoint_there():
    nav = Navigator()
    nav.enter(FlightMode.TAKEOFF, state_at(0, 0, 0), takeoff_target_z_m=-5.0)
    assert not nav.takeoff_reached(state_at(0, 0, -4.9))  # setpoint still climbing
    for _ in range(5000):
        nav.update(FlightMode.TAKEOFF, 0.004)
    assert nav.takeoff_reached(state_at(0, 0, -4.9))
    assert not nav.takeoff_reached(state_at(0, 0, -4.5))


def test_hold_keeps_the_position_and_heading_of_entry():
    nav = Navigator()
    nav.enter(FlightMode.LOITER, state_at(3.0, -4.0, -10.0, yaw=-1.0))
    sp = nav.update(FlightMode.LOITER, 0.004)
    assert sp.pos_ned_m == (3.0, -4.0, -10.0) and sp.vel_ned_mps == (0.0, 0.0, 0.0)
    assert sp.yaw_rad == pytest.approx(-1.0)


def test_land_holds_horizontal_position_and_descends_at_land_speed():
    nav = Navigator(NavigationParams(land_speed_mps=0.7))
    nav.enter(FlightMode.LAND, state_at(3.0, -4.0, -10.0))
    sp = nav.update(FlightMode.LAND, 0.004)
    assert sp.pos_ned_m[0:2] == (3.0, -4.0) and math.isnan(sp.pos_ned_m[2])
    assert sp.vel_ned_mps[2] == 0.7 and math.isnan(sp.vel_ned_mps[0])


def moving_state_at(x, y, z, vel_ned_mps, yaw=0.0) -> VehicleState:
    q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    return VehicleState((x, y, z), vel_ned_mps, q, (0.0, 0.0, 0.0))


def test_braking_distance_is_px4s_estimate():
    # 5 m/s at 3 m/s²: 25 / 6 + 5 · 0.6 = 7.1667 m; at rest nothing.
    assert braking_distance_m(5.0, 3.0) == pytest.approx(25 / 6 + 3.0)
    assert braking_distance_m(0.0, 3.0) == 0.0


def test_hold_entered_at_speed_brakes_into_the_stop_ahead_without_flying_back():
    """Holding the entry point would fly back the whole braking distance (7.2 m here). The
    jerk-limited setpoint brakes into the stop ahead instead, and never turns back."""
    p = NavigationParams(acc_hor_mps2=3.0, jerk_auto_mps3=4.0)
    nav = Navigator(p)
    # 5 m/s on a course of 30° east of north (3, 4 m/s: course atan2(e, n)).
    vn, ve = 5.0 * math.cos(math.radians(30)), 5.0 * math.sin(math.radians(30))
    nav.enter(FlightMode.LOITER, moving_state_at(10.0, 20.0, -8.0, (vn, ve, 0.0), yaw=0.3))
    d = braking_distance_m(5.0, 3.0)
    expected = (10.0 + d * math.cos(math.radians(30)), 20.0 + d * math.sin(math.radians(30)), -8.0)
    assert nav.hold_ned_m == pytest.approx(expected)
    along, speeds, accs = [], [], []
    sp = nav.update(FlightMode.LOITER, 0.004)
    assert math.hypot(*sp.vel_ned_mps[:2]) == pytest.approx(5.0, abs=0.05)  # starts at speed
    for _ in range(int(12 / 0.004)):
        sp = nav.update(FlightMode.LOITER, 0.004)
        along.append(math.hypot(sp.pos_ned_m[0] - 10.0, sp.pos_ned_m[1] - 20.0))
        speeds.append(math.hypot(*sp.vel_ned_mps[:2]))
        if sp.acc_ned_mps2[0] == sp.acc_ned_mps2[0]:
            accs.append(math.hypot(*sp.acc_ned_mps2[:2]))
        assert sp.yaw_rad == pytest.approx(0.3)
    assert sp.pos_ned_m == pytest.approx(expected) and sp.vel_ned_mps == (0.0, 0.0, 0.0)
    assert max(along) <= d + 0.05                 # no overshoot of the stop
    assert all(b >= a - 1e-6 for a, b in zip(along, along[1:]))   # never back
    assert max(speeds) <= 5.0 + 1e-9 and max(accs) <= 3.0 + 1e-9
    assert next(i for i, v in enumerate(speeds) if v < 0.05) * 0.004 < 6.0


def test_hold_entered_slowly_holds_where_it_is():
    nav = Navigator()
    nav.enter(FlightMode.LOITER, moving_state_at(3.0, -4.0, -10.0, (0.1, 0.0, 0.0)))
    sp = nav.update(FlightMode.LOITER, 0.004)
    assert sp.pos_ned_m == (3.0, -4.0, -10.0) and sp.vel_ned_mps == (0.0, 0.0, 0.0)
