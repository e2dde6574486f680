"""Line segments: cruise speed, braking profile, arrival without overshoot; the smooth moves'
wanted velocity (the jerk-limited point itself: test_jerk_limited.py)."""
from __future__ import annotations

import math

import pytest

from autopilot.flight.trajectory import LineSegment, MotionLimits, velocity_toward


def test_setpoint_cruises_then_brakes_and_stops_exactly_at_the_end():
    seg = LineSegment((0, 0, -5), (30, 40, -5), speed_mps=5.0, brake_mps2=1.0)
    assert seg.length_m == 50.0
    speeds, positions = [], []
    while not seg.done:
        pos, vel = seg.step(0.01)
        speeds.append(math.hypot(vel[0], vel[1]))
        positions.append(pos)
    assert max(speeds) == pytest.approx(5.0)
    assert positions[-1] == (30.0, 40.0, -5.0) and speeds[-1] == 0.0
    # Direction 3-4-5 throughout, never past the end.
    assert all(abs(p[0] * 4 - p[1] * 3) < 1e-9 and p[0] <= 30.0 for p in positions)
    # 5 m/s cruise, braking from 12.5 m out at 1 m/s²: 7.5 s + 5 s ≈ 12.5 s.
    assert len(positions) * 0.01 == pytest.approx(12.5, abs=0.3)


def test_zero_length_segment_is_done_at_once():
    seg = LineSegment((1, 2, 3), (1, 2, 3), 5.0, 1.0)
    assert seg.done
    assert seg.step(0.01) == ((1.0, 2.0, 3.0), (0.0, 0.0, 0.0))


def test_velocity_toward_by_hand():
    lim = MotionLimits(5.0, 1.5, 1.0, 3.0, 4.0)
    # Far away: the cruise speed, straight at it.
    assert velocity_toward((0, 0, 0), (100, 0, 0), 0.0, lim) == pytest.approx((5.0, 0, 0))
    # 1 m to go: short jerk-limited braking, d = v·√(v/j) → v = 2^(2/3) = 1.587 m/s.
    assert velocity_toward((0, 0, 0), (1, 0, 0), 0.0, lim)[0] == pytest.approx(2 ** (2 / 3))
    # 0.2 m to go: the final approach d/τ = 0.2/0.4 = 0.5 m/s (braking law would allow 0.54).
    assert velocity_toward((0, 0, 0), (0.2, 0, 0), 0.0, lim)[0] == pytest.approx(0.5)
    # Passing through at 3 m/s, the turn 2 m out: at 2 m the exit speed itself.
    assert velocity_toward((0, 0, 0), (2, 0, 0), 3.0, lim, slow_down_m=2.0)[0] == \
        pytest.approx(3.0)
    # Straight up: the climb rate; a 3-4 diagonal: both components in proportion.
    assert velocity_toward((0, 0, 0), (0, 0, -100), 0.0, lim) == pytest.approx((0, 0, -1.5))
    v = velocity_toward((0, 0, -5), (30, 40, -5), 0.0, lim)
    assert v == pytest.approx((3.0, 4.0, 0.0))
    assert velocity_toward((1, 2, 3), (1, 2, 3), 0.0, lim) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("acc, jerk, cruise, v0, dist", [
    (3.0, 4.0, 5.0, 0.0, 20.0),      # PX4's defaults: turned back 0.26 m before the lead
    (3.0, 4.0, 5.0, 5.0, 7.17),      # HOLD entered at 5 m/s: its braking distance
    (8.0, 4.0, 15.0, 0.0, 60.0),     # a slow jerk for the acceleration: 8.9 m back, 2.6 m past
    (5.0, 10.0, 10.0, 0.0, 20.0),
    (15.0, 80.0, 15.0, 15.0, 20.0),
    (0.5, 1.0, 2.0, 0.0, 1.0),
])
def test_a_jerk_limited_stop_never_turns_back_nor_passes_the_target(acc, jerk, cruise, v0,
                                                                      dist):
    from autopilot.flight.jerk_limited import JerkLimitedPoint
    from autopilot.flight.trajectory import arrived
    limits = MotionLimits(cruise, 3.0, 1.5, acc, jerk)
    pt = JerkLimitedPoint((0.0, 0.0, 0.0), (v0, 0.0, 0.0), jerk, acc)
    xs = []
    for _ in range(int(60 / 0.004)):
        want = velocity_toward(pt.pos_ned_m, (dist, 0.0, 0.0), 0.0, limits, speed_mps=pt.speed_mps)
        pt.step(want, 0.004)
        xs.append(pt.pos_ned_m[0])
        if arrived(pt, (dist, 0.0, 0.0)):
            break
    assert arrived(pt, (dist, 0.0, 0.0))
    assert all(b >= a - 1e-9 for a, b in zip(xs, xs[1:]))      # never back
    assert max(xs) <= dist + 1e-6                               # never past
