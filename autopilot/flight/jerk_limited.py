"""Jerk-limited setpoint motion: a point whose velocity follows a commanded velocity with the
norms of jerk and acceleration bounded, and the speed laws that make it stop (or slow to a
corner speed) exactly where it should.

PX4's auto modes (FlightTaskAuto) shape their setpoints the same way in spirit: a velocity
wanted from the distance to go is smoothed by a jerk-limited filter (MPC_JERK_AUTO,
MPC_ACC_HOR), and the speed at a pass-through waypoint is bounded by the turn it has to make
within the acceptance radius. This is our own small formulation of that idea, in vector form
so the limits hold for the norms (not per axis). Pure: numbers in, numbers out, ``dt_s``
passed in.
"""
from __future__ import annotations

import math

Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)


def _norm(v) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def _brake_distance_m(v0_mps: float, vf_mps: float, acc_mps2: float, jerk_mps3: float) -> float:
    """Distance to slow from ``v0`` to ``vf`` (≤ v0), starting and ending with zero
    acceleration, on the jerk-limited profile (jerk ramp, constant deceleration, ramp). The
    profile is symmetric in time, so the mean speed is (v0 + vf) / 2."""
    dv = v0_mps - vf_mps
    if dv <= 0.0:
        return 0.0
    if dv >= acc_mps2 * acc_mps2 / jerk_mps3:
        t_s = dv / acc_mps2 + acc_mps2 / jerk_mps3
    else:                       # the deceleration never reaches acc: a triangle of jerk
        t_s = 2.0 * math.sqrt(dv / jerk_mps3)
    return 0.5 * (v0_mps + vf_mps) * t_s


def stop_speed_mps(distance_m: float, final_speed_mps: float, acc_mps2: float,
                   jerk_mps3: float) -> float:
    """The largest speed from which the jerk-limited braking reaches ``final_speed_mps``
    within ``distance_m`` (the inverse of the brake distance, which grows with the speed)."""
    vf = max(0.0, final_speed_mps)
    if distance_m <= 0.0:
        return vf
    a, j = acc_mps2, jerk_mps3
    # Long braking (the deceleration saturates): d = (v0² − vf²)/(2a) + (v0 + vf)·a/(2j),
    # a quadratic in v0.
    b = a * a / j
    c = vf * b - vf * vf - 2.0 * a * distance_m
    v0 = 0.5 * (-b + math.sqrt(b * b - 4.0 * c))
    if v0 - vf >= b:
        return v0
    # Short braking (a triangle of jerk): with x = √((v0 − vf)/j) the distance is
    # d = (v0 + vf)·x = j·x³ + 2·vf·x, a cubic with one real root (Cardano, in the form
    # without cancellation: x = A − P/(3A)), polished by one Newton step.
    p_ = 2.0 * vf / j
    q_half = 0.5 * distance_m / j
    big = (q_half + math.sqrt(q_half * q_half + (p_ / 3.0) ** 3)) ** (1.0 / 3.0)
    x = big - p_ / (3.0 * big)
    x -= (j * x * x * x + 2.0 * vf * x - distance_m) / (3.0 * j * x * x + 2.0 * vf)
    return min(vf + j * x * x, vf + b)


def corner_speed_mps(dir_in, dir_out, acc_mps2: float, radius_m: float) -> float:
    """Speed at a pass-through waypoint: the arc tangent to both legs that fits within
    ``radius_m`` of the corner has radius R = radius·tan(α/2) (α the angle between the legs
    at the waypoint, π for a straight line), and the centripetal limit gives v = √(a·R).
    Unit vectors in; +inf when the path goes straight on."""
    cos_turn = max(-1.0, min(1.0, sum(a * b for a, b in zip(dir_in, dir_out))))
    turn_rad = math.acos(cos_turn)              # 0 straight on, π a full reversal
    alpha = math.pi - turn_rad
    if turn_rad < 1e-6:
        return math.inf
    if alpha < 1e-6:
        return 0.0
    return math.sqrt(acc_mps2 * radius_m * math.tan(0.5 * alpha))


def speed_limit_along(direction, xy_speed_mps: float, up_speed_mps: float,
                      down_speed_mps: float) -> float:
    """The largest speed along unit ``direction`` (NED) whose horizontal part stays within
    ``xy_speed`` and vertical part within the climb (up) or descent (down) rate."""
    h = math.hypot(direction[0], direction[1])
    z = direction[2]
    limit = math.inf
    if h > 1e-9:
        limit = xy_speed_mps / h
    if abs(z) > 1e-9:
        limit = min(limit, (up_speed_mps if z < 0.0 else down_speed_mps) / abs(z))
    return limit


class JerkLimitedPoint:
    """The moving setpoint. ``step(vel_target)`` steers its velocity toward the target with
    |jerk| ≤ ``jerk_mps3`` and |acceleration| ≤ ``acc_mps2`` (Euclidean norms), so the
    position controller gets a setpoint it can follow and feed-forwards that are consistent.

    The wanted acceleration is the braking law of a jerk-limited double integrator toward
    the target velocity, √(J·|Δv|) (half the jerk, √(2·J·|Δv|), would ramp the acceleration
    to zero just as the velocity arrives; half leaves the other half of J to follow a moving
    target and to hand over to the linear law), capped by A and, for the last few mm/s, by
    |Δv|/τ so the sampled law settles instead of chattering (where the two laws meet, the
    linear one asks for exactly J). On top rides the feed-forward of how fast the target
    velocity itself changes, so a braking curve or a turn is followed, not trailed. The sum
    is capped at A and its change per step at J·dt: the limits hold for every step, and the
    speed never exceeds the largest target speed asked for."""

    def __init__(self, pos_ned_m, vel_ned_mps=ZERO3, jerk_mps3: float = 4.0,
                 acc_mps2: float = 3.0):
        self.jerk_mps3 = jerk_mps3
        self.acc_mps2 = acc_mps2
        self.reset(pos_ned_m, vel_ned_mps)

    def reset(self, pos_ned_m, vel_ned_mps=ZERO3, acc_ned_mps2=ZERO3) -> None:
        """Start afresh from this state (the vehicle's, on entry or resume)."""
        self.pos_ned_m: Vec3 = tuple(float(v) for v in pos_ned_m)
        self.vel_ned_mps: Vec3 = tuple(float(v) for v in vel_ned_mps)
        self.acc_ned_mps2: Vec3 = tuple(float(v) for v in acc_ned_mps2)
        self.jerk_ned_mps3: Vec3 = ZERO3
        self._last_target: Vec3 | None = None

    @property
    def speed_mps(self) -> float:
        return _norm(self.vel_ned_mps)

    def step(self, vel_target_ned_mps, dt_s: float) -> None:
        # Written out per axis (the outer loop runs it at 125 Hz; 3-element comprehensions
        # cost more than the arithmetic), in the order of operations of the vector form.
        if dt_s <= 0.0:
            return
        sqrt = math.sqrt
        j_max, a_max = self.jerk_mps3, self.acc_mps2
        v0, v1, v2 = self.vel_ned_mps
        a0, a1, a2 = self.acc_ned_mps2
        t0, t1, t2 = (float(c) for c in vel_target_ned_mps)
        # Feed-forward: how fast the wanted velocity itself moves (a braking curve, a turn),
        # so the point rides the curve instead of trailing it by a²/J.
        last = self._last_target
        self._last_target = (t0, t1, t2)
        if last is None:
            f0 = f1 = f2 = 0.0
        else:
            f0, f1, f2 = (t0 - last[0]) / dt_s, (t1 - last[1]) / dt_s, (t2 - last[2]) / dt_s
        ff_n = sqrt(f0 * f0 + f1 * f1 + f2 * f2)
        if ff_n > a_max:
            f0, f1, f2 = f0 * a_max / ff_n, f1 * a_max / ff_n, f2 * a_max / ff_n
        e0, e1, e2 = t0 - v0, t1 - v1, t2 - v2
        e_n = sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        tau_s = max(4.0 * dt_s, 0.05)
        w0, w1, w2 = f0, f1, f2
        if e_n > 1e-12:
            a_mag = min(a_max, sqrt(j_max * e_n), e_n / tau_s)
            w0, w1, w2 = f0 + e0 / e_n * a_mag, f1 + e1 / e_n * a_mag, f2 + e2 / e_n * a_mag
        w_n = sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        if w_n > a_max:
            w0, w1, w2 = w0 * a_max / w_n, w1 * a_max / w_n, w2 * a_max / w_n
        d0, d1, d2 = w0 - a0, w1 - a1, w2 - a2
        da_n = sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        da_max = j_max * dt_s
        if da_n > da_max:           # the jerk limit: change the acceleration at most J·dt
            d0, d1, d2 = d0 * da_max / da_n, d1 * da_max / da_n, d2 * da_max / da_n
        n0, n1, n2 = a0 + d0, a1 + d1, a2 + d2
        a_n = sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        if a_n > a_max:             # only if the limit was lowered under way
            n0, n1, n2 = n0 * a_max / a_n, n1 * a_max / a_n, n2 * a_max / a_n
        u0 = v0 + 0.5 * (a0 + n0) * dt_s
        u1 = v1 + 0.5 * (a1 + n1) * dt_s
        u2 = v2 + 0.5 * (a2 + n2) * dt_s
        p0, p1, p2 = self.pos_ned_m
        self.pos_ned_m = (p0 + 0.5 * (v0 + u0) * dt_s, p1 + 0.5 * (v1 + u1) * dt_s,
                          p2 + 0.5 * (v2 + u2) * dt_s)
        self.jerk_ned_mps3 = (d0 / dt_s, d1 / dt_s, d2 / dt_s)
        self.acc_ned_mps2 = (n0, n1, n2)
        self.vel_ned_mps = (u0, u1, u2)
