"""Quaternion arithmetic on Python floats for the 250 Hz paths.

Same convention as quadsitl.rotation (Hamilton [w, x, y, z], body FRD → NED), which is the
reference these are tested against; numpy's per-call overhead dominates for 4-vectors, so
these take and return plain tuples.
"""
from __future__ import annotations

import math


def exp_rotvec(x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """Unit quaternion of the rotation vector (x, y, z) [rad]."""
    angle = math.sqrt(x * x + y * y + z * z)
    if angle > 1e-6:
        c = math.cos(0.5 * angle)
        s = math.sin(0.5 * angle) / angle
    else:  # Taylor series of cos(a/2) and sin(a/2)/a: no 0/0 at zero rotation.
        c = 1.0 - angle * angle / 8.0
        s = 0.5 - angle * angle / 48.0
    return c, x * s, y * s, z * s


def mul(a, b) -> tuple[float, float, float, float]:
    """Hamilton product a ⊗ b (apply b first, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def normalized(q) -> tuple[float, float, float, float]:
    w, x, y, z = q
    n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    return w * n, x * n, y * n, z * n


def log(q) -> tuple[float, float, float]:
    """Rotation vector of a unit quaternion, angle in [0, π]."""
    w, x, y, z = q
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-9:
        return 2.0 * x, 2.0 * y, 2.0 * z
    k = 2.0 * math.atan2(s, w) / s
    return x * k, y * k, z * k


def dcm_rows(q):
    """Body→NED rotation matrix as three row tuples."""
    w, x, y, z = q
    return ((1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)),
            (2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)),
            (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)))
