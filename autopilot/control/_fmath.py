"""Scalar 3-vector and quaternion helpers on plain Python floats, for the hot control path.

The cascade runs once per 250 Hz IMU sample and must cost well under 100 µs; numpy spends ~1 µs
per call on 3-element arrays, plain float arithmetic ~30 ns per operation. Conventions are those
of ``quadsitl.rotation`` (Hamilton, ``[w, x, y, z]``, q rotates body FRD → NED), which the tests
check these helpers against. AttitudeControl inlines some of them (quat_dcm_z,
quat_world_z_in_body, quat_from_two_vectors) to save the call overhead; quat_inv_mul and
quat_mul_z it shares with its compiled form (inner_loop_kernel), which calls them on casadi
symbols.
"""
from __future__ import annotations

import math

from autopilot.estimator import fastquat

NAN = float("nan")
NAN3 = (NAN, NAN, NAN)
ZERO3 = (0.0, 0.0, 0.0)
_isfinite = math.isfinite


def vec3(v) -> tuple[float, float, float]:
    """Any 3-sequence (tuple, list, ndarray) as a tuple of Python floats; None → all NaN."""
    if v is None:
        return NAN3
    a, b, c = v
    return float(a), float(b), float(c)


def quat4(q) -> tuple[float, float, float, float]:
    w, x, y, z = q
    return float(w), float(x), float(y), float(z)


def finite3(v) -> bool:
    return _isfinite(v[0]) and _isfinite(v[1]) and _isfinite(v[2])




quat_mul = fastquat.mul  # Hamilton product a ⊗ b on float tuples, shared with the estimator




def quat_inv_mul(a, b):
    """a⁻¹ ⊗ b for a unit quaternion ``a``. Plain arithmetic, so it takes floats or casadi
    symbols alike: the attitude law and its compiled form (inner_loop_kernel) share it."""
    w, x, y, z = a
    bw, bx, by, bz = b
    return (w * bw + x * bx + y * by + z * bz,
            w * bx - x * bw - y * bz + z * by,
            w * by + x * bz - y * bw - z * bx,
            w * bz - x * by + y * bx - z * bw)


def quat_mul_z(q, cw, sz):
    """q ⊗ (cw, 0, 0, sz): a turn about the body z axis appended (floats or casadi symbols)."""
    rw, rx, ry, rz = q
    return rw * cw - rz * sz, rx * cw + ry * sz, ry * cw - rx * sz, rz * cw + rw * sz


def quat_normalized(q):
    """Unit quaternion, or None if q is not finite or has (near) zero norm."""
    w, x, y, z = q
    n2 = w * w + x * x + y * y + z * z
    if not (_isfinite(n2) and n2 > 1e-12):
        return None
    inv = 1.0 / math.sqrt(n2)
    return (w * inv, x * inv, y * inv, z * inv)




def quat_dcm_z(q):
    """Third column of the body→NED matrix: the body z axis expressed in NED."""
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


def quat_world_z_in_body(q):
    """Third row of the body→NED matrix: the NED z axis expressed in body FRD."""
    w, x, y, z = q
    return (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))


def yaw_from_quat(q) -> float:
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quat_from_two_vectors(src, dst, eps: float = 1e-5):
    """Shortest-arc rotation taking direction src onto dst (PX4 matrix::Quaternion(src, dst))."""
    sx, sy, sz = src
    dx, dy, dz = dst
    cx, cy, cz = sy * dz - sz * dy, sz * dx - sx * dz, sx * dy - sy * dx
    dot = sx * dx + sy * dy + sz * dz
    if math.sqrt(cx * cx + cy * cy + cz * cz) < eps and dot < 0.0:
        # 180° apart: rotate about the axis most orthogonal to src.
        ax, ay, az = abs(sx), abs(sy), abs(sz)
        if ax < ay:
            e = (1.0, 0.0, 0.0) if ax < az else (0.0, 0.0, 1.0)
        else:
            e = (0.0, 1.0, 0.0) if ay < az else (0.0, 0.0, 1.0)
        cx, cy, cz = sy * e[2] - sz * e[1], sz * e[0] - sx * e[2], sx * e[1] - sy * e[0]
        w = 0.0
    else:
        w = dot + math.sqrt((sx * sx + sy * sy + sz * sz) * (dx * dx + dy * dy + dz * dz))
    n = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    return (w / n, cx / n, cy / n, cz / n)


def quat_from_axes(bx, by, bz):
    """Unit quaternion (w ≥ 0) of the rotation whose matrix has columns bx, by, bz (Shepperd)."""
    r00, r10, r20 = bx
    r01, r11, r21 = by
    r02, r12, r22 = bz
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        q = ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        q = ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        q = ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0.0:
        n = -n
    return (w / n, x / n, y / n, z / n)
