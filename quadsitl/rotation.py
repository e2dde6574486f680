"""Quaternion and rotation helpers shared by simulator and autopilot.

Convention everywhere in quadsitl: Hamilton quaternions stored as ``[w, x, y, z]``, and an
attitude quaternion ``q`` rotates body-frame (FRD) vectors into the navigation frame (NED):
``v_ned = dcm_from_quat(q) @ v_frd``. Euler angles are PX4's 3-2-1 (yaw, pitch, roll).
"""
from __future__ import annotations

import math

import numpy as np


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b (apply b first, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_normalize(q: np.ndarray) -> np.ndarray:
    return np.asarray(q, dtype=float) / math.sqrt(float(np.dot(q, q)))


def dcm_from_quat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix body→NED of a unit quaternion."""
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def quat_from_dcm(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (w ≥ 0) of a rotation matrix, Shepperd's method for stability."""
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    qa = quat_normalize(np.array(q))
    return qa if qa[0] >= 0.0 else -qa


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Quaternion of 3-2-1 Euler angles (yaw about z, then pitch about y, then roll about x)."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])


def euler_from_quat(q: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in rad of a unit quaternion, 3-2-1 sequence."""
    w, x, y, z = q
    sin_pitch = 2 * (w * y - z * x)
    if abs(sin_pitch) > 1.0 - 1e-12:
        # Gimbal lock: only yaw ∓ roll is defined; as PX4 does, put it all into yaw.
        pitch = math.copysign(math.pi / 2, sin_pitch)
        yaw = math.atan2(-2 * (x * y - w * z), 1 - 2 * (x * x + z * z))
        return 0.0, pitch, yaw
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(sin_pitch)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def euler_rpy(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a unit quaternion, 3-2-1: euler_from_quat on plain floats
    (the flight log's encoder calls it for every attitude it writes)."""
    sin_pitch = 2.0 * (w * y - z * x)
    if abs(sin_pitch) > 1.0 - 1e-12:
        return (0.0, math.copysign(math.pi / 2, sin_pitch),
                math.atan2(-2.0 * (x * y - w * z), 1.0 - 2.0 * (x * x + z * z)))
    return (math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)),
            math.asin(sin_pitch),
            math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def quat_from_rotvec(rotvec_rad: np.ndarray) -> np.ndarray:
    """Quaternion of a rotation vector (axis × angle)."""
    angle = math.sqrt(float(np.dot(rotvec_rad, rotvec_rad)))
    if angle < 1e-12:
        return quat_normalize(np.array([1.0, *(0.5 * np.asarray(rotvec_rad))]))
    axis = np.asarray(rotvec_rad) / angle
    return np.array([math.cos(angle / 2), *(math.sin(angle / 2) * axis)])


def rotvec_from_quat(q: np.ndarray) -> np.ndarray:
    """Rotation vector (axis × angle, angle in [0, π]) of a unit quaternion."""
    qq = q if q[0] >= 0 else -np.asarray(q)
    s = math.sqrt(float(np.dot(qq[1:], qq[1:])))
    if s < 1e-12:
        return 2.0 * np.asarray(qq[1:], dtype=float)
    angle = 2.0 * math.atan2(s, qq[0])
    return angle * np.asarray(qq[1:]) / s
