"""Quaternion attitude P law with hand-worked errors for known rotations."""
from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.control import _fmath as fm
from autopilot.control.attitude_control import AttitudeControl, AttitudeControlParams
from quadsitl import rotation as rot

LEVEL = (1.0, 0.0, 0.0, 0.0)   # the identity quaternion: level, facing north


def params(**kw) -> AttitudeControlParams:
    base = dict(roll_p=6.5, pitch_p=6.5, yaw_p=2.8, yaw_weight=0.4, rollrate_max_degps=220.0,
                pitchrate_max_degps=220.0, yawrate_max_degps=200.0)
    base.update(kw)
    return AttitudeControlParams(**base)


def q_euler(r, p, y):
    return tuple(rot.quat_from_euler(r, p, y))


def test_float_helpers_match_quadsitl_rotation():
    rng = np.random.default_rng(1)
    for _ in range(20):
        a = rot.quat_normalize(rng.standard_normal(4))
        b = rot.quat_normalize(rng.standard_normal(4))
        assert fm.quat_mul(tuple(a), tuple(b)) == pytest.approx(tuple(rot.quat_multiply(a, b)))
        r = rot.dcm_from_quat(a)
        assert fm.quat_dcm_z(tuple(a)) == pytest.approx(tuple(r[:, 2]))
        assert fm.quat_world_z_in_body(tuple(a)) == pytest.approx(tuple(r[2, :]))
        assert fm.quat_from_axes(tuple(r[:, 0]), tuple(r[:, 1]), tuple(r[:, 2])) == pytest.approx(
            tuple(rot.quat_from_dcm(r)))
        assert fm.yaw_from_quat(tuple(a)) == pytest.approx(rot.euler_from_quat(a)[2])
        src, dst = rng.standard_normal(3), rng.standard_normal(3)
        qs = np.asarray(fm.quat_from_two_vectors(tuple(src), tuple(dst)))
        out = rot.dcm_from_quat(qs) @ src
        assert out / np.linalg.norm(out) == pytest.approx(dst / np.linalg.norm(dst))
    # antiparallel corner case still gives a valid 180° rotation
    q = np.asarray(fm.quat_from_two_vectors((0.0, 0.0, 1.0), (0.0, 0.0, -1.0)))
    assert rot.dcm_from_quat(q) @ np.array([0, 0, 1.0]) == pytest.approx((0, 0, -1.0))


def test_roll_error_gives_roll_rate_by_gain():
    att = AttitudeControl(params())
    st = att.update(LEVEL, q_euler(0.2, 0.0, 0.0))
    # 2·sin(0.1)·6.5 = 2·0.0998334·6.5 = 1.2978342
    assert st.rates_sp_frd_radps == pytest.approx((6.5 * 2 * math.sin(0.1), 0.0, 0.0))
    assert st.rates_sp_frd_radps[0] == pytest.approx(1.2978342, abs=1e-6)


def test_pitch_error_gives_pitch_rate_by_gain():
    att = AttitudeControl(params(pitch_p=5.0))
    st = att.update(LEVEL, q_euler(0.0, -0.1, 0.0))
    assert st.rates_sp_frd_radps == pytest.approx((0.0, -5.0 * 2 * math.sin(0.05), 0.0))


def test_yaw_error_is_weighted_then_gain_compensated():
    att = AttitudeControl(params(yaw_p=2.8, yaw_weight=0.4))
    st = att.update(LEVEL, q_euler(0.0, 0.0, 0.5))
    # only 0.4·0.5 = 0.2 rad demanded, gain 2.8 / 0.4 = 7: 7·2·sin(0.1) = 1.397667
    assert st.rates_sp_frd_radps == pytest.approx((0.0, 0.0, 7.0 * 2 * math.sin(0.1)))
    assert st.rates_sp_frd_radps[2] == pytest.approx(1.397667, abs=1e-6)


def test_zero_yaw_weight_demands_thrust_direction_only():
    att = AttitudeControl(params(yaw_weight=0.0))
    st = att.update(LEVEL, q_euler(0.0, 0.0, 0.5))
    assert st.rates_sp_frd_radps == pytest.approx((0.0, 0.0, 0.0))
    st = att.update(LEVEL, q_euler(0.2, 0.0, 0.5))
    # the reduced attitude: tilt the body z by 0.2 rad; in body axes of the current (level,
    # yaw 0) attitude the desired z after yaw 0.5 and roll 0.2 is reached by a rotation about
    # the axis (cos 0.5, sin 0.5, 0)
    w = st.rates_sp_frd_radps
    assert w[2] == pytest.approx(0.0, abs=1e-12)
    assert math.hypot(w[0], w[1]) == pytest.approx(6.5 * 2 * math.sin(0.1))
    assert math.atan2(w[1], w[0]) == pytest.approx(0.5)


def test_error_is_expressed_in_body_axes():
    att = AttitudeControl(params())
    q = q_euler(0.0, 0.0, math.pi / 2)               # facing east
    qd = tuple(rot.quat_multiply(np.asarray(q), rot.quat_from_euler(0.2, 0.0, 0.0)))
    st = att.update(q, qd)                            # body roll of 0.2 rad from there
    assert st.rates_sp_frd_radps == pytest.approx((6.5 * 2 * math.sin(0.1), 0.0, 0.0), abs=1e-12)


def test_yawspeed_feed_forward_is_about_ned_z_in_body_axes():
    att = AttitudeControl(params())
    q = q_euler(0.3, 0.0, 0.0)
    st = att.update(q, q, 1.0)
    # NED z in body axes of a roll φ: (0, sin φ, cos φ)
    assert st.rates_sp_frd_radps == pytest.approx((0.0, math.sin(0.3), math.cos(0.3)))


def test_rate_setpoints_are_limited():
    att = AttitudeControl(params(rollrate_max_degps=220.0, yawrate_max_degps=30.0))
    st = att.update(LEVEL, q_euler(1.0, 0.0, 0.0))
    assert st.rates_sp_frd_radps[0] == pytest.approx(math.radians(220.0))
    st = att.update(LEVEL, q_euler(0.0, 0.0, -2.0))
    assert st.rates_sp_frd_radps[2] == pytest.approx(-math.radians(30.0))


def test_upside_down_setpoint_gives_finite_rates():
    att = AttitudeControl(params())
    for qd in (q_euler(math.pi, 0.0, 0.0), q_euler(0.0, math.pi, 0.3), (0.0, 0.0, 0.0, 1.0)):
        st = att.update(LEVEL, qd)
        assert all(math.isfinite(v) for v in st.rates_sp_frd_radps)
        assert st.valid


def test_antipodal_quaternions_give_the_same_rates():
    att = AttitudeControl(params())
    qd = q_euler(0.3, -0.2, 1.0)
    a = att.update(LEVEL, qd).rates_sp_frd_radps
    b = att.update((-1.0, 0.0, 0.0, 0.0), tuple(-np.asarray(qd))).rates_sp_frd_radps
    assert a == pytest.approx(b)


def test_non_finite_attitude_holds_last_rates_and_flags():
    att = AttitudeControl(params())
    good = att.update(LEVEL, q_euler(0.2, 0.0, 0.0))
    for bad in ((math.nan, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), (math.inf, 1.0, 0.0, 0.0)):
        st = att.update(bad, q_euler(0.2, 0.0, 0.0))
        assert not st.valid
        assert st.rates_sp_frd_radps == good.rates_sp_frd_radps


def test_non_finite_setpoint_holds_the_last_valid_setpoint():
    att = AttitudeControl(params())
    good = att.update(LEVEL, q_euler(0.2, 0.0, 0.0))
    st = att.update(LEVEL, (math.nan, 0.0, 0.0, 0.0))
    assert not st.valid
    assert st.rates_sp_frd_radps == pytest.approx(good.rates_sp_frd_radps)
    att.reset()
    st = att.update(LEVEL, (math.nan,) * 4)   # nothing to hold: zero error
    assert st.rates_sp_frd_radps == (0.0, 0.0, 0.0)
