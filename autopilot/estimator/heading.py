"""Magnetic heading: the direction of the horizontal field, compared with the declination.

Only one scalar of the 3-axis reading is fused (PX4's heading fusion, EKF2_MAG_TYPE = 1): the
measured field strength and dip never enter. Hard-iron offsets are not estimated (that needs
3-axis fusion with body-field states, observable only while yawing); an uncorrected offset b
shows up as a heading error of about b / horizontal field.

The field is levelled with the filter's own attitude, so the measured heading depends on the
tilt estimate as well as on yaw: with the field dipping at inclination I, a tilt error ε about
the horizontal field direction turns the vertical component into a heading error of
ε·tan I — about 2ε at Zurich. The Jacobian below carries that term; with a yaw-only Jacobian
the filter would take every such error for a yaw error and hold yaw wrong by twice its tilt
error while reporting a tiny yaw variance.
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


def heading_innovation(q_wxyz: np.ndarray, field_frd_gauss: np.ndarray, declination_rad: float,
                       tan_inclination: float) -> tuple[float, np.ndarray] | None:
    """(innovation, ∂innovation/∂δθ_ned) of one magnetometer reading at attitude ``q_wxyz``,
    or None when the reading holds no usable heading.

    With the field rotated into NED by the estimated attitude, m = R̂ m_frd, a correct estimate
    puts it at atan2(m_e, m_n) = declination, so the innovation is declination − atan2(m_e, m_n).
    For q_true = Exp(δθ) ⊗ q̂ the levelled field is m ≈ m_true − δθ × m_true, which gives
        innovation ≈ δθ_d − tan I · (cos D · δθ_n + sin D · δθ_e).
    The Jacobian is taken from the *reference* field (declination D, inclination I), not from
    the reading: a Jacobian built from the noisy reading is correlated with the innovation's
    own noise, and that correlation alone walks the tilt estimate away by degrees.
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
    return innov, np.array((-tan_inclination * math.cos(declination_rad),
                            -tan_inclination * math.sin(declination_rad), 1.0))
