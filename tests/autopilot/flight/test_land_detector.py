"""Land detector: takeoff seen at once, landing only after the rest conditions hold, judged on
normalised thrust against the learned hover thrust, and never while holding height."""
from __future__ import annotations

from autopilot.flight.land_detector import LandDetector
from autopilot.flight.vehicle_params import LandDetectorParams

HOVER = 0.5
STILL = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
DT = 0.004


def test_starts_landed_and_stays_landed_while_disarmed():
    ld = LandDetector()
    assert ld.landed
    assert ld.update(False, 1.0, HOVER, (0, 0, -3.0), (0, 0, 0), DT)


def test_takeoff_is_detected_when_thrust_would_lift_the_vehicle():
    ld = LandDetector()
    assert ld.update(True, 0.5 * HOVER, HOVER, *STILL, DT)
    assert not ld.update(True, 0.95 * HOVER, HOVER, *STILL, DT)


def test_hovering_at_hover_thrust_is_not_landed():
    ld = LandDetector()
    ld.update(True, HOVER, HOVER, *STILL, DT)
    for _ in range(2500):
        assert not ld.update(True, HOVER, HOVER, *STILL, DT, descending=True)


def test_a_descent_that_does_not_happen_with_low_thrust_lands_after_the_trigger_time():
    ld = LandDetector(LandDetectorParams(trigger_s=0.7))
    ld.update(True, HOVER, HOVER, *STILL, DT)
    for _ in range(int(0.68 / DT)):
        assert not ld.update(True, 0.5 * HOVER, HOVER, *STILL, DT, descending=True)
    for _ in range(10):
        ld.update(True, 0.5 * HOVER, HOVER, *STILL, DT, descending=True)
    assert ld.landed


def test_a_light_frame_holding_height_below_the_hover_estimate_is_never_landed():
    # The estimate says 0.5, the frame hovers on 0.3 (< 0.75 × 0.5): without a descent asked
    # for, only thrust under 0.12 + 0.3 × (0.5 − 0.12) = 0.234 counts as ground contact.
    ld = LandDetector()
    ld.update(True, HOVER, HOVER, *STILL, DT)
    for _ in range(int(10.0 / DT)):
        assert not ld.update(True, 0.30, HOVER, *STILL, DT)


def test_thrust_far_below_hover_counts_as_ground_contact_without_a_descent():
    ld = LandDetector(LandDetectorParams(trigger_s=0.7))
    ld.update(True, HOVER, HOVER, *STILL, DT)
    for _ in range(int(0.8 / DT)):
        ld.update(True, 0.23, HOVER, *STILL, DT)      # 0.23 < 0.234
    assert ld.landed


def test_a_bounce_or_a_descent_never_counts_as_landed():
    ld = LandDetector(LandDetectorParams(trigger_s=0.7))
    ld.update(True, HOVER, HOVER, *STILL, DT)
    for k in range(1000):
        moving = k % 100 < 30  # short rests interrupted by motion
        vel = (0.0, 0.0, 0.7) if moving else (0.0, 0.0, 0.0)
        assert not ld.update(True, 0.5 * HOVER, HOVER, vel, (0, 0, 0), DT, descending=True)
