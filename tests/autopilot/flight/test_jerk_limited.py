"""The jerk-limited setpoint: braking and corner-speed laws by hand, and the limits of jerk,
acceleration and speed never exceeded on a stop-to-stop move, a climb and a corner."""
from __future__ import annotations

import math

import pytest

from autopilot.flight.jerk_limited import (JerkLimitedPoint, _brake_distance_m, corner_speed_mps,
                                    speed_limit_along, stop_speed_mps)
from autopilot.flight.trajectory import MotionLimits, arrived, velocity_toward

DT = 0.008          # the navigator's 125 Hz
J, A, V = 4.0, 3.0, 5.0
LIMITS = MotionLimits(V, 1.5, 1.0, A, J)


def norm(v) -> float:
    return math.sqrt(sum(c * c for c in v))


def test_stop_speed_by_hand():
    # Long braking: d = v²/(2a) + v·a/(2j) → v² + 2.25·v − 60 = 0 at d = 10 m.
    assert stop_speed_mps(10.0, 0.0, A, J) == pytest.approx(
        0.5 * (-2.25 + math.sqrt(2.25 ** 2 + 240.0)), abs=1e-9)   # 6.702 m/s
    assert stop_speed_mps(10.0, 0.0, A, J) == pytest.approx(6.7023, abs=1e-4)
    # Short braking (Δv < a²/j, the deceleration never saturates): d = v·√(v/j) → 0.5 m at
    # v = 1 m/s (v^1.5 = 2·0.5).
    assert stop_speed_mps(0.5, 0.0, A, J) == pytest.approx(1.0, abs=1e-6)
    # Down to a final speed: the distance of the answer is the distance asked.
    v0 = stop_speed_mps(10.0, 2.0, A, J)
    assert _brake_distance_m(v0, 2.0, A, J) == pytest.approx(10.0, abs=1e-6)
    assert stop_speed_mps(0.0, 2.0, A, J) == 2.0 and stop_speed_mps(-1.0, 0.0, A, J) == 0.0


@pytest.mark.parametrize("vf", [0.0, 0.3, 1.0, 2.0])
@pytest.mark.parametrize("d", [1e-3, 0.05, 0.4, 1.5, 3.0])
def test_short_braking_speed_brakes_exactly_the_distance_asked(d, vf):
    # The closed form must invert the brake distance wherever the deceleration stays
    # under A (Δv < a²/j = 2.25 m/s here).
    v0 = stop_speed_mps(d, vf, A, J)
    if v0 - vf < A * A / J:
        assert _brake_distance_m(v0, vf, A, J) == pytest.approx(d, rel=1e-12)
    assert v0 > vf


def test_corner_speed_by_hand():
    # 90° turn within 2 m: arc radius 2·tan(45°) = 2 m, v = √(3·2) = 2.449 m/s.
    assert corner_speed_mps((1, 0, 0), (0, 1, 0), A, 2.0) == pytest.approx(math.sqrt(6.0))
    # 36.87° turn (3-4-5): α = 143.13°, tan(71.57°) = 3 → √(3·2·3) = 4.243 m/s.
    assert corner_speed_mps((1, 0, 0), (0.8, 0.6, 0), A, 2.0) == pytest.approx(
        math.sqrt(18.0), rel=1e-6)
    assert corner_speed_mps((1, 0, 0), (1, 0, 0), A, 2.0) == math.inf
    assert corner_speed_mps((1, 0, 0), (-1, 0, 0), A, 2.0) == 0.0


def test_speed_limit_along_a_direction():
    assert speed_limit_along((1, 0, 0), 5.0, 1.5, 1.0) == 5.0
    assert speed_limit_along((0, 0, -1), 5.0, 1.5, 1.0) == 1.5   # up (NED: −z)
    assert speed_limit_along((0, 0, 1), 5.0, 1.5, 1.0) == 1.0
    # 45° climb: horizontal 5/cos45 = 7.07, vertical 1.5/sin45 = 2.12 → 2.12.
    s = math.sqrt(0.5)
    assert speed_limit_along((s, 0, -s), 5.0, 1.5, 1.0) == pytest.approx(1.5 / s)


def test_velocity_step_respects_jerk_and_acceleration_and_does_not_overshoot():
    p = JerkLimitedPoint((0, 0, 0), jerk_mps3=J, acc_mps2=A)
    speeds, prev_a = [], (0.0, 0.0, 0.0)
    for _ in range(int(6.0 / DT)):
        p.step((V, 0.0, 0.0), DT)
        assert norm(p.acc_ned_mps2) <= A + 1e-9
        assert norm([(a - b) / DT for a, b in zip(p.acc_ned_mps2, prev_a)]) <= J + 1e-6
        prev_a = p.acc_ned_mps2
        speeds.append(p.vel_ned_mps[0])
    assert max(speeds) <= V + 1e-6
    assert speeds[-1] == pytest.approx(V, abs=1e-3)
    # Time-optimal would be v/a + a/j = 2.42 s; the half-jerk braking law is a bit slower.
    t_95 = next(i for i, s in enumerate(speeds) if s > 0.95 * V) * DT
    assert 1.9 < t_95 < 3.2


def fly_to(p: JerkLimitedPoint, target, exit_mps=0.0, limits=LIMITS, t_max_s=60.0):
    """Step the point toward target until it has arrived; the samples of (t, pos, vel, acc,
    jerk)."""
    out, t = [], 0.0
    while t < t_max_s and not arrived(p, target):
        p.step(velocity_toward(p.pos_ned_m, target, exit_mps, limits), DT)
        t += DT
        out.append((t, p.pos_ned_m, p.vel_ned_mps, p.acc_ned_mps2, p.jerk_ned_mps3))
    return out


def test_stop_to_stop_move_stays_in_limits_and_arrives_at_rest_on_the_end():
    p = JerkLimitedPoint((0, 0, -5), jerk_mps3=J, acc_mps2=A)
    samples = fly_to(p, (30.0, 40.0, -5.0))
    assert max(norm(s[2]) for s in samples) == pytest.approx(V, abs=1e-3)   # reaches cruise
    assert all(norm(s[2]) <= V + 1e-6 for s in samples)
    assert all(norm(s[3]) <= A + 1e-9 for s in samples)
    assert all(norm(s[4]) <= J + 1e-6 for s in samples)
    assert max(norm(s[3]) for s in samples) == pytest.approx(A, abs=0.05)   # uses the limit
    # Never past the end along the line (3-4-5 direction), straight on it throughout.
    assert max(0.6 * s[1][0] + 0.8 * s[1][1] for s in samples) <= 50.0 + 1e-3
    assert all(abs(0.8 * s[1][0] - 0.6 * s[1][1]) < 1e-6 for s in samples)
    t_end = samples[-1][0]
    # Time-optimal jerk-limited move: D/V + V/A + A/J = 10 + 1.67 + 0.75 = 12.42 s.
    assert 12.42 <= t_end <= 16.0
    # Then it stays: zero speed and on the target.
    for _ in range(500):
        p.step(velocity_toward(p.pos_ned_m, (30.0, 40.0, -5.0), 0.0, LIMITS), DT)
    assert norm(p.vel_ned_mps) < 1e-3 and math.dist(p.pos_ned_m, (30, 40, -5)) < 1e-3


def test_climb_respects_the_vertical_speed_limits():
    p = JerkLimitedPoint((0, 0, 0), jerk_mps3=J, acc_mps2=A)
    samples = fly_to(p, (0.0, 0.0, -10.0))
    assert max(-s[2][2] for s in samples) == pytest.approx(1.5, abs=1e-3)
    assert all(-s[2][2] <= 1.5 + 1e-6 for s in samples)
    samples = fly_to(p, (0.0, 0.0, -2.0))
    assert max(s[2][2] for s in samples) == pytest.approx(1.0, abs=1e-3)


def test_pass_through_corner_keeps_speed_bounded_by_the_corner_speed():
    """90° corner at (20, 0) with a 2 m radius: slowed to √6 = 2.45 m/s at 2 m out, turned on
    at once toward (20, 20), never stopping, limits held through the turn."""
    p = JerkLimitedPoint((0, 0, 0), jerk_mps3=J, acc_mps2=A)
    corner, nxt = (20.0, 0.0, 0.0), (20.0, 20.0, 0.0)
    v_c = corner_speed_mps((1, 0, 0), (0, 1, 0), A, 2.0)
    t, switched, samples = 0.0, None, []
    while t < 30.0 and not arrived(p, nxt):
        target, exit_mps = (nxt, 0.0) if switched else (corner, v_c)
        p.step(velocity_toward(p.pos_ned_m, target, exit_mps, LIMITS,
                               slow_down_m=0.0 if switched else 2.0), DT)
        t += DT
        samples.append((t, p.pos_ned_m, p.vel_ned_mps, p.acc_ned_mps2, p.jerk_ned_mps3))
        if switched is None and math.dist(p.pos_ned_m, corner) <= 2.0:
            switched = t
    assert switched is not None
    at_switch = next(s for s in samples if s[0] >= switched)
    assert norm(at_switch[2]) == pytest.approx(v_c, abs=0.15)
    turn = [s for s in samples if switched <= s[0] <= switched + 2.0]
    assert min(norm(s[2]) for s in turn) > 0.6 * v_c          # no stop in the corner
    assert all(norm(s[3]) <= A + 1e-9 and norm(s[4]) <= J + 1e-6 for s in samples)
    assert all(norm(s[2]) <= V + 1e-6 for s in samples)
    # The corner is cut, not overshot: closest approach within the 2 m radius, never beyond
    # the corner's north line by more than the turn needs.
    assert min(math.dist(s[1], corner) for s in samples) <= 2.0
    assert max(s[1][0] for s in samples) < 21.0
