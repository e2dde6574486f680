"""Strapdown integration of one IMU interval, shared by the EKF and the output predictor.

The output predictor runs it at every 250 Hz IMU sample, so it works on Python floats in and
out (fastquat): for 3- and 4-vectors that is several times cheaper than numpy's per-call
overhead, and so is not converting between the two.
"""
from __future__ import annotations

from autopilot.estimator import fastquat

GRAVITY_MPS2 = 9.80665


def strapdown_step(q, vel_pos_ned, rate_frd_radps, accel_frd_mps2, dt_s: float):
    """Advance attitude ``q`` and ``vel_pos_ned`` = [vel_ned_mps (3), pos_ned_m (3)] over
    ``dt_s`` with the (bias-corrected) rate and specific force held constant across the
    interval. Every argument is a sequence of Python floats (tuple or list).

    Returns ``(q_new, vel_pos_new, dcm, force_ned)`` as tuples: ``dcm`` (row tuples) is
    body→NED at the start of the interval and ``force_ned`` the specific force in NED averaged
    over it, which the covariance prediction linearises about.
    """
    rx, ry, rz = rate_frd_radps
    tx, ty, tz = rx * dt_s, ry * dt_s, rz * dt_s
    ax, ay, az = accel_frd_mps2
    vn, ve, vd, pn, pe, pd = vel_pos_ned

    # Exp of the rotation vector: exact for a constant body rate, so attitude picks up no
    # integration error however the interval is chosen.
    q_new = fastquat.normalized(fastquat.mul(q, fastquat.exp_rotvec(tx, ty, tz)))

    dcm = fastquat.dcm_rows(q)
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = dcm
    # The body turns by θ during the interval, so the mean of R(t)·a is R0·(a + ½ θ × a) to
    # second order; without this, a rotating vehicle sees a spurious sideways acceleration.
    bx = ax + 0.5 * (ty * az - tz * ay)
    by = ay + 0.5 * (tz * ax - tx * az)
    bz = az + 0.5 * (tx * ay - ty * ax)
    fn = r00 * bx + r01 * by + r02 * bz
    fe = r10 * bx + r11 * by + r12 * bz
    fd = r20 * bx + r21 * by + r22 * bz

    dvn, dve, dvd = fn * dt_s, fe * dt_s, (fd + GRAVITY_MPS2) * dt_s
    # Position by the trapezoid: exact for the constant acceleration assumed over the interval.
    vel_pos_new = (vn + dvn, ve + dve, vd + dvd,
                   pn + (vn + 0.5 * dvn) * dt_s,
                   pe + (ve + 0.5 * dve) * dt_s,
                   pd + (vd + 0.5 * dvd) * dt_s)
    return q_new, vel_pos_new, dcm, (fn, fe, fd)
