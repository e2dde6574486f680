"""Land detector: takeoff seen at once, landing only after the rest conditions hold."""
from __future__ import annotations

from autopilot.land_detector import LandDetector
from autopilot.vehicle_params import LandDetectorParams

HOVER_N = 14.7
STILL = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def test_starts_landed_and_stays_landed_while_disarmed():
    ld = LandDetector()
    assert ld.landed
    assert ld.update(False, 30.0, HOVER_N, (0, 0, -3.0), (0, 0, 0), 0.004)


def test_takeoff_is_detected_when_thrust_would_lift_the_vehicle():
    ld = LandDetector()
    assert ld.update(True, 0.5 * HOVER_N, HOVER_N, *STILL, 0.004)
    assert not ld.update(True, 0.95 * HOVER_N, HOVER_N, *STILL, 0.004)


def test_hovering_at_hover_thrust_is_not_landed():
    ld = LandDetector()
    ld.update(True, HOVER_N, HOVER_N, *STILL, 0.004)
    for _ in range(2500):
        assert not ld.update(True, HOVER_N, HOVER_N, *STILL, 0.004)


def test_resting_with_low_thrust_lands_after_the_trigger_time():
    ld = LandDetector(LandDetectorParams(trigger_s=0.7))
    ld.update(True, HOVER_N, HOVER_N, *STILL, 0.004)
    for _ in range(int(0.68 / 0.004)):
        assert not ld.update(True, 0.5 * HOVER_N, HOVER_N, *STILL, 0.004)
    for _ in range(10):
        ld.update(True, 0.5 * HOVER_N, HOVER_N, *STILL, 0.004)
    assert ld.landed


def test_a_bounce_or_a_descent_never_counts_as_landed():
    ld = LandDetector(LandDetectorParams(trigger_s=0.7))
    ld.update(True, HOVER_N, HOVER_N, *STILL, 0.004)
    for k in range(1000):
        moving = k % 100 < 30  # short rests interrupted by motion
        vel = (0.0, 0.0, 0.7) if moving else (0.0, 0.0, 0.0)
        assert not ld.update(True, 0.5 * HOVER_N, HOVER_N, vel, (0, 0, 0), 0.004)
