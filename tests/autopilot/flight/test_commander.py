"""Commander: arming checks with reasons, mode changes, automatic transitions and disarms."""
from __future__ import annotations

import pytest

from autopilot.flight.commander import Commander, HealthReport, Result
from quadsitl.modes import FlightMode
from autopilot.flight.vehicle_params import CommanderParams

HEALTHY = HealthReport(True, True, True, True, True, True, True)


def healthy_commander(**params) -> Commander:
    c = Commander(CommanderParams(**params))
    c.health = HEALTHY
    return c


@pytest.mark.parametrize("failing, reason", [
    ("gyro_ok", "gyro"), ("accel_ok", "accelerometer"), ("mag_ok", "compass"),
    ("baro_ok", "barometer"), ("gps_ok", "GPS"), ("estimator_ok", "estimator"),
])
def test_each_failing_prearm_check_refuses_arming_with_its_reason(failing, reason):
    c = Commander()
    c.health = HealthReport(**{**HEALTHY.__dict__, failing: False})
    out = c.arm(landed=True)
    assert out.result == Result.DENIED and reason in out.reason
    assert not c.armed
    assert reason in " ".join(c.take_events())


def test_arming_succeeds_once_checks_pass_and_force_skips_them():
    c = Commander()
    assert c.arm(landed=True, force=True).result == Result.ACCEPTED and c.armed
    c2 = healthy_commander()
    assert c2.arm(landed=True).result == Result.ACCEPTED and c2.armed


def test_disarm_in_flight_is_refused_unless_forced():
    c = healthy_commander()
    c.arm(landed=True)
    out = c.disarm(landed=False)
    assert out.result == Result.DENIED and c.armed
    assert c.disarm(landed=False, force=True).result == Result.ACCEPTED and not c.armed


def test_takeoff_while_disarmed_is_temporarily_rejected():
    c = healthy_commander()
    assert c.takeoff().result == Result.TEMPORARILY_REJECTED
    assert c.mode == FlightMode.LOITER


def test_unsupported_mode_is_denied_and_the_mode_kept():
    c = healthy_commander()
    out = c.set_mode(FlightMode.ACRO)
    assert out.result == Result.DENIED and c.mode == FlightMode.LOITER


def test_takeoff_switches_to_hold_when_its_target_is_reached():
    c = healthy_commander()
    c.arm(landed=True)
    assert c.takeoff().result == Result.ACCEPTED and c.mode == FlightMode.TAKEOFF
    c.update(landed=False, takeoff_reached=False, dt_s=0.004)
    assert c.mode == FlightMode.TAKEOFF
    c.update(landed=False, takeoff_reached=True, dt_s=0.004)
    assert c.mode == FlightMode.LOITER
    assert "Takeoff complete" in c.take_events()


def test_landing_disarms_after_com_disarm_land():
    c = healthy_commander(disarm_land_s=2.0)
    c.arm(landed=True)
    c.takeoff()
    for _ in range(250):
        c.update(landed=False, takeoff_reached=False, dt_s=0.004)
    c.land()
    for _ in range(int(1.9 / 0.004)):
        c.update(landed=True, takeoff_reached=False, dt_s=0.004)
    assert c.armed
    for _ in range(int(0.2 / 0.004)):
        c.update(landed=True, takeoff_reached=False, dt_s=0.004)
    assert not c.armed
    assert any("auto disarm" in e for e in c.take_events())


def test_armed_without_takeoff_disarms_after_com_disarm_prflt():
    c = healthy_commander(disarm_preflight_s=10.0)
    c.arm(landed=True)
    for _ in range(int(9.9 / 0.004)):
        c.update(landed=True, takeoff_reached=False, dt_s=0.004)
    assert c.armed
    for _ in range(50):
        c.update(landed=True, takeoff_reached=False, dt_s=0.004)
    assert not c.armed


def test_land_is_allowed_on_a_degraded_estimate_but_hold_is_not():
    c = healthy_commander()
    c.arm(landed=True)
    c.takeoff()
    c.health = HealthReport(True, True, True, True, False, False, False)
    assert c.set_mode(FlightMode.LOITER).result == Result.TEMPORARILY_REJECTED
    assert c.land().result == Result.ACCEPTED and c.mode == FlightMode.LAND
