"""Quaternion / DCM / Euler / rotation-vector helpers (Hamilton [w, x, y, z], body FRD → NED)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from quadsitl.rotation import (
    dcm_from_quat,
    euler_from_quat,
    quat_conjugate,
    quat_from_dcm,
    quat_from_euler,
    quat_from_rotvec,
    quat_multiply,
    quat_normalize,
    rotvec_from_quat,
)

RNG_SEED = 1234
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def _random_quats(n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(RNG_SEED)
    return [quat_normalize(q) for q in rng.normal(size=(n, 4))]


def _same_rotation(q1, q2, atol=1e-12) -> bool:
    """q and −q are the same rotation."""
    return bool(np.allclose(q1, q2, atol=atol) or np.allclose(q1, -np.asarray(q2), atol=atol))


def _axis_quat(axis: str, angle_rad: float) -> np.ndarray:
    v = {"x": [1.0, 0, 0], "y": [0, 1.0, 0], "z": [0, 0, 1.0]}[axis]
    return np.array([math.cos(angle_rad / 2), *(math.sin(angle_rad / 2) * np.array(v))])


# --- Euler ----------------------------------------------------------------------------------

def test_euler_round_trip() -> None:
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(500):
        roll = rng.uniform(-math.pi, math.pi)
        pitch = rng.uniform(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3)
        yaw = rng.uniform(-math.pi, math.pi)
        q = quat_from_euler(roll, pitch, yaw)
        assert float(np.dot(q, q)) == pytest.approx(1.0, abs=1e-14)
        assert euler_from_quat(q) == pytest.approx((roll, pitch, yaw), abs=1e-9)


def test_quat_euler_quat_round_trip_near_gimbal_lock() -> None:
    qs = _random_quats(300)
    qs += [quat_from_euler(0.3, math.radians(p), -1.1) for p in (89.9, 89.999, 89.9999)]
    qs += [quat_from_euler(-2.0, math.radians(p), 0.7) for p in (-89.9, -89.999, -89.9999)]
    for q in qs:
        # Close to ±90° pitch roll and yaw become ill-conditioned, but the rotation must
        # still come back.
        q2 = quat_from_euler(*euler_from_quat(q))
        np.testing.assert_allclose(dcm_from_quat(q2), dcm_from_quat(q), atol=1e-9)


@pytest.mark.parametrize(("roll", "pitch", "yaw"),
                         [(0.3, math.pi / 2, -1.1), (-2.0, -math.pi / 2, 0.7)])
def test_quat_euler_quat_round_trip_at_gimbal_lock(roll, pitch, yaw) -> None:
    q = quat_from_euler(roll, pitch, yaw)
    q2 = quat_from_euler(*euler_from_quat(q))
    np.testing.assert_allclose(dcm_from_quat(q2), dcm_from_quat(q), atol=1e-7)


def test_euler_is_yaw_then_pitch_then_roll() -> None:
    # 3-2-1: q = qz(yaw) ⊗ qy(pitch) ⊗ qx(roll).
    roll, pitch, yaw = 0.4, -0.25, 2.1
    expected = quat_multiply(_axis_quat("z", yaw),
                             quat_multiply(_axis_quat("y", pitch), _axis_quat("x", roll)))
    np.testing.assert_allclose(quat_from_euler(roll, pitch, yaw), expected, atol=1e-15)


# --- DCM ------------------------------------------------------------------------------------

def test_dcm_is_proper_rotation() -> None:
    for q in _random_quats(100):
        r = dcm_from_quat(q)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-14)


def test_dcm_quat_round_trip() -> None:
    qs = _random_quats(500)
    # Force every branch of Shepperd's method: trace < 0 with x, y or z dominant, and the
    # exact half-turns where w = 0.
    for axis in "xyz":
        for angle in (math.pi, 0.999 * math.pi, -0.95 * math.pi, 2.5):
            qs.append(_axis_quat(axis, angle))
    qs.append(quat_normalize(np.array([0.0, 1.0, 1.0, 1.0])))
    qs.append(IDENTITY)
    for q in qs:
        q2 = quat_from_dcm(dcm_from_quat(q))
        assert q2[0] >= 0.0
        assert float(np.dot(q2, q2)) == pytest.approx(1.0, abs=1e-14)
        assert _same_rotation(q2, q)
        np.testing.assert_allclose(dcm_from_quat(q2), dcm_from_quat(q), atol=1e-13)


# --- Body → NED semantics -------------------------------------------------------------------

def test_yaw_90_maps_forward_to_east() -> None:
    r = dcm_from_quat(quat_from_euler(0.0, 0.0, math.pi / 2))
    np.testing.assert_allclose(r @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)   # fwd → E
    np.testing.assert_allclose(r @ [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], atol=1e-15)  # right → S
    np.testing.assert_allclose(r @ [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], atol=1e-15)   # down → D


def test_pitch_up_and_roll_right() -> None:
    # +pitch is nose up: forward goes to up (−D).
    r = dcm_from_quat(quat_from_euler(0.0, math.pi / 2, 0.0))
    np.testing.assert_allclose(r @ [1.0, 0.0, 0.0], [0.0, 0.0, -1.0], atol=1e-15)
    # +roll is right wing down: body right goes to down.
    r = dcm_from_quat(quat_from_euler(math.pi / 2, 0.0, 0.0))
    np.testing.assert_allclose(r @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], atol=1e-15)


# --- Composition ----------------------------------------------------------------------------

def test_quat_multiply_matches_matrix_product() -> None:
    qs = _random_quats(200)
    for a, b in zip(qs[::2], qs[1::2]):
        np.testing.assert_allclose(dcm_from_quat(quat_multiply(a, b)),
                                   dcm_from_quat(a) @ dcm_from_quat(b), atol=1e-14)


def test_quat_multiply_applies_right_operand_first() -> None:
    yaw90, pitch90 = _axis_quat("z", math.pi / 2), _axis_quat("y", math.pi / 2)
    v = np.array([1.0, 0.0, 0.0])
    # pitch first: x → −z, then yaw leaves −z alone.
    np.testing.assert_allclose(dcm_from_quat(quat_multiply(yaw90, pitch90)) @ v, [0, 0, -1],
                               atol=1e-15)
    # yaw first: x → y, then pitch about y leaves y alone.
    np.testing.assert_allclose(dcm_from_quat(quat_multiply(pitch90, yaw90)) @ v, [0, 1, 0],
                               atol=1e-15)


def test_conjugate_is_inverse() -> None:
    for q in _random_quats(50):
        np.testing.assert_allclose(quat_multiply(q, quat_conjugate(q)), IDENTITY, atol=1e-15)
        np.testing.assert_allclose(dcm_from_quat(quat_conjugate(q)), dcm_from_quat(q).T,
                                   atol=1e-15)


# --- Rotation vectors -----------------------------------------------------------------------

def test_rotvec_round_trip() -> None:
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(500):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(0.0, math.pi - 1e-6)
        v = angle * axis
        q = quat_from_rotvec(v)
        assert float(np.dot(q, q)) == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose(rotvec_from_quat(q), v, atol=1e-12)


@pytest.mark.parametrize("v", [[0.0, 0.0, 0.0], [1e-13, -2e-13, 5e-14], [1e-9, 0.0, 0.0]])
def test_rotvec_tiny_angles(v) -> None:
    q = quat_from_rotvec(np.array(v))
    assert q[0] == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(rotvec_from_quat(q), v, atol=1e-20, rtol=1e-9)


def test_rotvec_semantics() -> None:
    # Rotation vector (0, 0, π/2) is +90° yaw, same as the Euler helper.
    q = quat_from_rotvec(np.array([0.0, 0.0, math.pi / 2]))
    assert _same_rotation(q, quat_from_euler(0.0, 0.0, math.pi / 2))
    # Angles beyond π come back as the equivalent shorter rotation about the opposite axis.
    v = rotvec_from_quat(quat_from_rotvec(np.array([0.0, 1.5 * math.pi, 0.0])))
    np.testing.assert_allclose(v, [0.0, -0.5 * math.pi, 0.0], atol=1e-12)
    # And a quaternion with w < 0 gives the same rotation vector as its negation.
    q = _random_quats(1)[0]
    np.testing.assert_allclose(rotvec_from_quat(q), rotvec_from_quat(-q), atol=1e-15)
