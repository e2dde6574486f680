"""Strapdown integration of one IMU interval, shared by the EKF and the output predictor.

This runs twice per IMU sample at 250 Hz, so it works on Python floats: for 3- and 4-vectors
that is several times cheaper than numpy's per-call overhead.
"""
from __future__ import annotations

import math

import numpy as np

GRAVITY_MPS2 = 9.80665


def strapdown_step(q: np.ndarray, vel_ned_mps: np.ndarray, pos_ned_m: np.ndarray,
                   rate_frd_radps: np.ndarray, accel_frd_mps2: np.ndarray, dt_s: float):
    """Advance attitude, velocity and position over ``dt_s`` with the (bias-corrected) rate and
    specific force held constant across the interval.

    Returns ``(q_new, vel_new, pos_new, dcm, force_ned)``: ``dcm`` (nested lists) is body→NED at
    the start of the interval and ``force_ned`` the specific force in NED averaged over it,
    which the covariance prediction linearises about.
    """
    qw, qx, qy, qz = q.tolist()
    tx, ty, tz = (rate_frd_radps * dt_s).tolist()
    ax, ay, az = accel_frd_mps2.tolist()

    # Exp of the rotation vector: exact for a constant body rate, so attitude picks up no
    # integration error however the interval is chosen.
    angle = math.sqrt(tx * tx + ty * ty + tz * tz)
    if angle > 1e-6:
        c = math.cos(0.5 * angle)
        s = math.sin(0.5 * angle) / angle
    else:  # Taylor series: sin(x/2)/x and cos(x/2) without the 0/0.
        c = 1.0 - angle * angle / 8.0
        s = 0.5 - angle * angle / 48.0
    dw, dx, dy, dz = c, tx * s, ty * s, tz * s
    nw = qw * dw - qx * dx - qy * dy - qz * dz
    nx = qw * dx + qx * dw + qy * dz - qz * dy
    ny = qw * dy - qx * dz + qy * dw + qz * dx
    nz = qw * dz + qx * dy - qy * dx + qz * dw
    norm = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    q_new = np.array((nw * norm, nx * norm, ny * norm, nz * norm))

    # Body→NED at the start of the interval.
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)

    # The body turns by θ during the interval, so the mean of R(t)·a is R0·(a + ½ θ × a) to
    # second order; without this, a rotating vehicle sees a spurious sideways acceleration.
    bx = ax + 0.5 * (ty * az - tz * ay)
    by = ay + 0.5 * (tz * ax - tx * az)
    bz = az + 0.5 * (tx * ay - ty * ax)
    fn = r00 * bx + r01 * by + r02 * bz
    fe = r10 * bx + r11 * by + r12 * bz
    fd = r20 * bx + r21 * by + r22 * bz

    dv = np.array((fn * dt_s, fe * dt_s, (fd + GRAVITY_MPS2) * dt_s))
    vel_new = vel_ned_mps + dv
    # Trapezoid: exact for the constant acceleration assumed over the interval.
    pos_new = pos_ned_m + (vel_ned_mps + 0.5 * dv) * dt_s
    dcm = [[r00, r01, r02], [r10, r11, r12], [r20, r21, r22]]
    return q_new, vel_new, pos_new, dcm, (fn, fe, fd)
