"""End to end: two processes over real UDP, lockstep at max speed, EKF on, a pymavlink
ground station flies takeoff → hold → land like an operator, judged on ground truth."""
from __future__ import annotations

import math

import pytest

from quadsitl.modes import FlightMode
from tests.stack import MAV, Vehicle

pytestmark = [pytest.mark.integration, pytest.mark.slow]
NAN = float("nan")


def takeoff_hold_land(v: Vehicle, hold_tolerance_m: float) -> dict:
    assert v.set_param("MIS_TAKEOFF_ALT", 5.0) == 5.0
    v.wait_prearm_ok()
    assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: v.armed, 10, "armed heartbeat")
    assert v.command(MAV.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, NAN) \
        == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: v.custom_mode == FlightMode.LOITER.custom_mode and v.truth_alt_m() > 4.0,
           120, "takeoff complete (HOLD)")
    v.fly_for(3.0)  # let the end of the climb settle
    assert v.truth_alt_m() == pytest.approx(5.0, abs=0.3), v.truth[-400::40]
    hold = v.fly_for(30.0)
    assert hold[-1][0] - hold[0][0] >= 29.5
    centre = [sum(s[k] for s in hold) / len(hold) for k in (1, 2)]
    worst_alt = max(abs(-s[3] - 5.0) for s in hold)
    worst_xy = max(math.hypot(s[1] - centre[0], s[2] - centre[1]) for s in hold)
    assert worst_alt < hold_tolerance_m, f"altitude left 5 m by {worst_alt:.2f} m"
    assert worst_xy < hold_tolerance_m, f"position wandered {worst_xy:.2f} m"
    assert v.command(MAV.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN) == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: v.custom_mode == FlightMode.LAND.custom_mode, 10, "LAND mode")
    v.wait(lambda: not v.armed, 120, "auto-disarm after landing")
    landed = v.wait_message("EXTENDED_SYS_STATE")
    assert landed.landed_state == MAV.MAV_LANDED_STATE_ON_GROUND
    assert abs(v.truth_alt_m()) < 0.05
    return {"worst_alt": worst_alt, "worst_xy": worst_xy}


def test_takeoff_to_five_metres_hold_thirty_seconds_land_and_disarm(vehicle_factory):
    v = vehicle_factory()
    takeoff_hold_land(v, hold_tolerance_m=0.3)
    assert "Takeoff complete" in v.texts


def test_hold_in_five_metre_per_second_wind(vehicle_factory):
    v = vehicle_factory(sim_args=("--wind", "5,0,0"))
    takeoff_hold_land(v, hold_tolerance_m=0.5)
