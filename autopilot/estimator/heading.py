"""Magnetic heading as a yaw observation.

Heading-only fusion (PX4's EKF2_MAG_TYPE = 1) rather than 3-axis field fusion: the field is
rotated into NED with the filter's own tilt, so only its horizontal direction is used and a
magnetic disturbance can corrupt yaw but never roll or pitch, which GPS velocity keeps honest.
"""
from __future__ import annotations

import math

import numpy as np

from autopilot.estimator import fastquat

# Below this fraction of the total field the horizontal part is too small to give a heading
# (near the magnetic poles, or a sample that is mostly disturbance).
_MIN_HORIZONTAL_FRACTION = 0.1


def wrap_pi(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def heading_innovation(q_wxyz: np.ndarray, field_frd_gauss: np.ndarray,
                       declination_rad: float) -> tuple[float, np.ndarray] | None:
    """(measured − predicted yaw, ∂yaw/∂δθ_ned) for one magnetometer reading at attitude
    ``q_wxyz``, or None when the reading holds no usable heading.

    With the field rotated into NED by the estimated attitude, m_ned = R m_frd, a correct
    estimate puts it at atan2(m_e, m_n) = declination; any excess is the yaw error, so the
    innovation is declination − atan2(m_e, m_n).
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = fastquat.dcm_rows(q_wxyz.tolist())
    bx, by, bz = field_frd_gauss.tolist()
    mn = r00 * bx + r01 * by + r02 * bz
    me = r10 * bx + r11 * by + r12 * bz
    md = r20 * bx + r21 * by + r22 * bz
    horizontal_sq = mn * mn + me * me
    if not horizontal_sq > _MIN_HORIZONTAL_FRACTION ** 2 * (horizontal_sq + md * md):
        return None
    innov = wrap_pi(declination_rad - math.atan2(me, mn))
    # yaw = atan2(R10, R00); perturbing R by (I + [δθ]×) gives this gradient. It is (0, 0, 1)
    # when level; the tilt terms matter only when pitched.
    d = r00 * r00 + r10 * r10
    if d < 1e-6:  # pitched ±90°: yaw is undefined
        return None
    return innov, np.array((-r00 * r20 / d, -r10 * r20 / d, 1.0))
