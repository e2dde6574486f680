"""Hand-worked checks of the estimator's pieces: integration, covariance algebra, fusion maths,
heading model, alignment, averaging and parameters."""
from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.estimator import (BaroSample, Ekf, EkfParams, GpsSample, ImuSample, MagSample)
from autopilot.estimator import fastquat
from autopilot.estimator.alignment import GroundAlignment
from autopilot.estimator.averaging import WindowAverager
from autopilot.estimator.covariance import ErrorCovariance
from autopilot.estimator.heading import heading_innovation
from autopilot.estimator.state import BBIAS, ERROR_STATE_NAMES, N_ERR, POS, VEL
from autopilot.estimator.strapdown import GRAVITY_MPS2, strapdown_step
from quadsitl.paramspec import ParamError, from_mapping, param_table
from quadsitl.rotation import (dcm_from_quat, quat_conjugate, quat_from_euler, quat_from_rotvec,
                               quat_multiply, rotvec_from_quat)

DT = 0.004
FIELD_NED = np.array([0.216, 0.009, 0.424])


def quat_angle(a, b) -> float:
    return float(np.linalg.norm(rotvec_from_quat(quat_multiply(quat_conjugate(a), b))))


# ---------------------------------------------------------------- strapdown integration

def test_constant_body_rate_integrates_to_the_exact_attitude():
    q0 = quat_from_euler(0.3, -0.2, 1.0)
    rate = np.array([0.4, -0.7, 1.3])
    q, vp = q0.copy(), np.zeros(6)
    for _ in range(500):
        q, vp, _, _ = strapdown_step(q, vp, rate, np.zeros(3), DT)
    exact = quat_multiply(q0, quat_from_rotvec(rate * 500 * DT))
    assert quat_angle(q, exact) < 1e-12


def test_constant_specific_force_integrates_velocity_and_position_exactly():
    q0 = quat_from_euler(0.1, 0.2, -0.5)
    force_frd = np.array([1.0, -0.5, -9.0])
    v0, p0 = np.array([1.0, 2.0, -0.5]), np.array([10.0, -3.0, -20.0])
    q, vp = q0.copy(), np.concatenate([v0, p0])
    n = 250
    for _ in range(n):
        q, vp, _, _ = strapdown_step(q, vp, np.zeros(3), force_frd, DT)
    t = n * DT
    acc = dcm_from_quat(q0) @ force_frd + np.array([0.0, 0.0, GRAVITY_MPS2])
    np.testing.assert_allclose(vp[:3], v0 + acc * t, atol=1e-12)
    np.testing.assert_allclose(vp[3:], p0 + v0 * t + 0.5 * acc * t * t, atol=1e-10)


def test_ekf_prediction_without_aiding_equals_the_closed_form_solution():
    """Free fall (the accelerometer reads zero) while tumbling at known rates: the output must
    be the closed-form attitude, v = g·t and p = ½·g·t², through the delayed EKF, the fake
    position hold and the output predictor alike."""
    ekf = Ekf()
    q0 = quat_from_euler(0.2, 0.1, 2.0)
    ekf.reset(q_wxyz=q0)
    rate = np.array([0.5, -0.3, 0.8])
    n = 1000
    for k in range(1, n + 1):
        ekf.update_imu(ImuSample(k * DT, np.zeros(3), rate), DT)
    out = ekf.output()
    t = n * DT
    assert quat_angle(out.q_wxyz, quat_multiply(q0, quat_from_rotvec(rate * t))) < 1e-10
    np.testing.assert_allclose(out.vel_ned_mps, [0.0, 0.0, GRAVITY_MPS2 * t], atol=1e-9)
    np.testing.assert_allclose(out.pos_ned_m, [0.0, 0.0, 0.5 * GRAVITY_MPS2 * t * t], atol=1e-9)
    np.testing.assert_allclose(out.rates_frd_radps, rate)
    # The EKF itself is one fusion horizon (EKF2_GPS_DELAY) behind the output.
    t_ekf, q_ekf, _ = ekf.ekf_state()
    assert t - t_ekf == pytest.approx(0.11, abs=DT)
    assert quat_angle(q_ekf, quat_multiply(q0, quat_from_rotvec(rate * t_ekf))) < 1e-10


@pytest.mark.parametrize("predict_us, per_step", [(10000, 3), (8000, 2), (4000, 1),
                                                   (6000, 2), (100000, 25)])
def test_filter_steps_combine_the_sample_count_nearest_ekf2_predict_us(predict_us, per_step):
    """PX4's ImuDownSampler: round(EKF2_PREDICT_US / IMU period), halves up, so 10 ms of 4 ms
    samples are 3 (12 ms steps, ≈ 83 Hz). Zero delays: the filter time is the newest sample
    of the last complete step."""
    dt_s = 0.004
    ekf = Ekf(EkfParams(gps_delay_ms=0.0, baro_delay_ms=0.0, mag_delay_ms=0.0,
                        predict_us=predict_us))
    ekf.reset(q_wxyz=np.array([1.0, 0.0, 0.0, 0.0]))
    times = []
    for k in range(1, 5 * per_step):      # one sample short of a fifth step
        ekf.update_imu(ImuSample(k * dt_s, np.array([0.0, 0.0, -GRAVITY_MPS2]), np.zeros(3)),
                       dt_s)
        times.append(ekf.ekf_state()[0])
    # (Before its first step the filter stands at the first sample's start, 0.)
    steps = sorted({round(t / dt_s) for t in times if t is not None} - {0})
    assert steps == [per_step * i for i in range(1, 5)]


# ---------------------------------------------------------------- covariance algebra

def _noiseless_covariance() -> ErrorCovariance:
    return ErrorCovariance(0.0, 0.0, 0.0, 0.0, 0.0)


LEVEL = fastquat.dcm_rows((1.0, 0.0, 0.0, 0.0))
HOVER_FORCE_NED = (0.0, 0.0, -GRAVITY_MPS2)


def test_velocity_uncertainty_grows_position_uncertainty_quadratically():
    cov = _noiseless_covariance()
    var = np.zeros(N_ERR)
    var[VEL] = 0.04
    cov.reset(var)
    n = 100
    for _ in range(n):
        cov.predict(LEVEL, HOVER_FORCE_NED, DT)
    # δp_k = δp_0 + k·dt·δv exactly, so var = (k·dt)²·σv² and cov(p, v) = k·dt·σv².
    np.testing.assert_allclose(cov.diag[POS], 0.04 * (n * DT) ** 2, rtol=1e-12)
    np.testing.assert_allclose(cov.P[POS.start, VEL.start], 0.04 * n * DT, rtol=1e-12)


def test_gyro_bias_uncertainty_grows_attitude_then_velocity_uncertainty():
    cov = _noiseless_covariance()
    var = np.zeros(N_ERR)
    var[9:12] = 1e-4  # σ_bg = 0.01 rad/s
    cov.reset(var)
    n = 250
    for _ in range(n):
        cov.predict(LEVEL, HOVER_FORCE_NED, DT)
    t = n * DT
    # δθ = −b·t (level, so R = I); a tilt then tips gravity: δv_n = −g ∫δθ_e, δv_e = g ∫δθ_n.
    np.testing.assert_allclose(cov.diag[0:3], 1e-4 * t * t, rtol=1e-12)
    # First-order discretisation: Σ_{j<k} j·dt² instead of t²/2; exact sum below.
    s = sum(j for j in range(n)) * DT * DT
    np.testing.assert_allclose(cov.diag[3:5], 1e-4 * (GRAVITY_MPS2 * s) ** 2, rtol=1e-9)
    assert cov.diag[5] == 0.0  # a level vehicle's vertical velocity does not feel tilt


def test_process_noise_adds_the_per_sample_variances():
    cov = ErrorCovariance(0.003, 0.03, 4e-5, 0.006, 0.005)
    cov.reset(np.zeros(N_ERR))
    cov.predict(LEVEL, HOVER_FORCE_NED, DT)
    d = cov.diag
    np.testing.assert_allclose(d[0:3], (0.003 * DT) ** 2)
    np.testing.assert_allclose(d[3:6], (0.03 * DT) ** 2)
    np.testing.assert_allclose(d[9:12], 4e-5 ** 2 * DT)
    np.testing.assert_allclose(d[12:15], 0.006 ** 2 * DT)
    np.testing.assert_allclose(d[BBIAS], 0.005 ** 2 * DT)


def test_scalar_baro_fusion_gives_the_hand_computed_gain_and_covariance():
    """P_dd = 4, P_bb = 1, R = 1, h = −p_d + b ⇒ S = 4 + 1 + 1 = 6,
    K_d = −4/6, K_b = 1/6, P_dd' = 4 − 16/6, P_bb' = 1 − 1/6, P_db' = −(−4·1)/6."""
    cov = _noiseless_covariance()
    var = np.ones(N_ERR)
    var[POS.start + 2] = 4.0
    cov.reset(var)
    h = np.zeros(N_ERR)
    h[POS.start + 2], h[BBIAS] = -1.0, 1.0
    ratio, dx = cov.fuse_scalar(h, innov=0.6, r_var=1.0, gate_sd=5.0)
    d, b = POS.start + 2, BBIAS
    assert ratio == pytest.approx(0.6 ** 2 / (25.0 * 6.0))
    assert dx[d] == pytest.approx(-4.0 / 6.0 * 0.6)
    assert dx[b] == pytest.approx(1.0 / 6.0 * 0.6)
    assert np.count_nonzero(dx) == 2
    assert cov.P[d, d] == pytest.approx(4.0 - 16.0 / 6.0)
    assert cov.P[b, b] == pytest.approx(1.0 - 1.0 / 6.0)
    assert cov.P[d, b] == pytest.approx(4.0 / 6.0)
    assert cov.P[0, 0] == 1.0


def test_scalar_fusion_outside_the_gate_leaves_the_covariance_alone():
    cov = _noiseless_covariance()
    cov.reset(np.ones(N_ERR))
    before = cov.P.copy()
    h = np.zeros(N_ERR)
    h[6] = 1.0
    ratio, dx = cov.fuse_scalar(h, innov=20.0, r_var=1.0, gate_sd=5.0)  # S = 2, 400/(25·2) = 8
    assert ratio == pytest.approx(8.0)
    assert dx is None
    np.testing.assert_array_equal(cov.P, before)


def test_joint_fusion_equals_sequential_scalar_fusions():
    rng = np.random.default_rng(3)
    a = rng.standard_normal((N_ERR, N_ERR))
    p0 = a @ a.T + np.eye(N_ERR)
    idx = np.array([6, 7, 8, 3, 4, 5])
    innov = rng.standard_normal(6)
    r = rng.uniform(0.1, 1.0, 6)

    joint = _noiseless_covariance()
    joint.P[...] = p0
    dx_joint = joint.fuse_direct(idx, innov, r)

    seq = _noiseless_covariance()
    seq.P[...] = p0
    dx_seq = np.zeros(N_ERR)
    for i, y, rv in zip(idx, innov, r):
        h = np.zeros(N_ERR)
        h[i] = 1.0
        # Later measurements see the state corrected by the earlier ones.
        _, dx = seq.fuse_scalar(h, y - dx_seq[i], rv, gate_sd=1e6)
        dx_seq += dx
    np.testing.assert_allclose(dx_joint, dx_seq, atol=1e-10)
    np.testing.assert_allclose(joint.P, seq.P, atol=1e-10)


# ---------------------------------------------------------------- heading model

def test_heading_innovation_is_the_yaw_error_when_level():
    q_true = quat_from_euler(0.0, 0.0, 0.7)
    field_frd = dcm_from_quat(q_true).T @ FIELD_NED
    decl = math.atan2(FIELD_NED[1], FIELD_NED[0])
    tan_i = FIELD_NED[2] / math.hypot(FIELD_NED[0], FIELD_NED[1])
    q_est = quat_from_euler(0.0, 0.0, 0.7 - 0.05)
    innov, _ = heading_innovation(q_est, field_frd, decl, tan_i)
    assert innov == pytest.approx(0.05, abs=1e-9)


def test_heading_jacobian_matches_finite_differences_including_tilt():
    """innovation(δθ) for q_est = Exp(−δθ) ⊗ q_true, perfect magnetometer: its slope in every
    NED axis must be the Jacobian — tilt about north shows up ×tan I."""
    q_true = quat_from_euler(0.05, -0.08, 2.1)
    field_frd = dcm_from_quat(q_true).T @ FIELD_NED
    decl = math.atan2(FIELD_NED[1], FIELD_NED[0])
    tan_i = FIELD_NED[2] / math.hypot(FIELD_NED[0], FIELD_NED[1])
    _, jac = heading_innovation(q_true, field_frd, decl, tan_i)
    eps = 1e-6
    for axis in range(3):
        d = np.zeros(3)
        d[axis] = eps
        q_est = quat_multiply(quat_from_rotvec(-d), q_true)
        innov, _ = heading_innovation(q_est, field_frd, decl, tan_i)
        assert innov / eps == pytest.approx(jac[axis], abs=1e-4)
    assert jac[0] == pytest.approx(-tan_i * math.cos(decl))


def test_heading_from_a_vertical_field_is_refused():
    q = quat_from_euler(0.0, 0.0, 0.0)
    assert heading_innovation(q, np.array([0.001, 0.0, 0.5]), 0.0, 1.0) is None


# ---------------------------------------------------------------- alignment, averaging

def test_ground_alignment_levels_from_accel_and_takes_heading_from_the_magnetometer():
    roll, pitch, yaw = math.radians(4.0), math.radians(-7.0), math.radians(123.0)
    q_true = quat_from_euler(roll, pitch, yaw)
    r = dcm_from_quat(q_true)
    decl = math.atan2(FIELD_NED[1], FIELD_NED[0])
    align = GroundAlignment(window_s=0.5)
    for _ in range(125):
        align.add_imu(r.T @ np.array([0.0, 0.0, -GRAVITY_MPS2]), np.zeros(3), DT)
        align.add_mag(r.T @ FIELD_NED)
        align.add_baro(2.5)
    assert align.ready
    q, height, tan_i = align.solve(decl)
    assert quat_angle(q, q_true) < 1e-9
    assert height == pytest.approx(2.5)
    assert tan_i == pytest.approx(FIELD_NED[2] / math.hypot(FIELD_NED[0], FIELD_NED[1]))


def test_ground_alignment_restarts_when_the_vehicle_moves():
    align = GroundAlignment(window_s=0.5)
    still = np.array([0.0, 0.0, -GRAVITY_MPS2])
    for k in range(125):
        rate = np.array([0.0, 0.0, 0.5]) if k == 100 else np.zeros(3)  # a turn at 0.4 s
        align.add_imu(still, rate, DT)
        align.add_mag(FIELD_NED)
    assert not align.ready
    for _ in range(101):
        align.add_imu(still, np.zeros(3), DT)
    assert align.ready


def test_window_average_is_stamped_at_the_mean_sample_time():
    avg = WindowAverager(0.02, 1)
    out = []
    for k in range(10):
        out += avg.add(k * DT, np.array([float(k)]))
    assert [n for _, _, n in out] == [5, 5]
    (t0, v0, _), (t1, v1, _) = out
    assert t0 == pytest.approx(2 * DT) and v0[0] == pytest.approx(2.0)
    assert t1 == pytest.approx(7 * DT) and v1[0] == pytest.approx(7.0)


def test_zero_window_passes_every_sample_through():
    avg = WindowAverager(0.0, 3)
    assert [n for _, _, n in avg.add(0.0, np.ones(3))] == [1]
    assert [n for _, _, n in avg.add(DT, np.ones(3))] == [1]


# ---------------------------------------------------------------- parameters, samples, API

def test_parameters_use_px4_ekf2_names_with_px4_units():
    table = param_table(EkfParams)
    for name in ("EKF2_GYR_NOISE", "EKF2_ACC_NOISE", "EKF2_GYR_B_NOISE", "EKF2_ACC_B_NOISE",
                 "EKF2_GPS_P_NOISE", "EKF2_GPS_V_NOISE", "EKF2_BARO_NOISE", "EKF2_HEAD_NOISE",
                 "EKF2_GPS_DELAY", "EKF2_GPS_P_GATE", "EKF2_GPS_V_GATE", "EKF2_BARO_GATE",
                 "EKF2_HDG_GATE", "EKF2_MAG_DECL", "EKF2_TAU_VEL", "EKF2_TAU_POS",
                 "EKF2_NOAID_TOUT", "EKF2_REQ_NSATS", "EKF2_ABL_LIM"):
        assert name in table, name
    assert table["EKF2_GPS_DELAY"].unit == "ms" and table["EKF2_GPS_DELAY"].default == 110.0
    assert table["EKF2_MAG_DECL"].unit == "deg"
    assert all(len(n) <= 16 for n in table)
    p = from_mapping(EkfParams, {"EKF2_GPS_DELAY": 200, "EKF2_MAG_DECL": 3.0})
    assert p.gps_delay_s == pytest.approx(0.2) and p.fusion_horizon_s == pytest.approx(0.2)
    with pytest.raises(ParamError):
        from_mapping(EkfParams, {"EKF2_GPS_DELAY": 1000})


def test_samples_are_read_only_and_shape_checked():
    s = ImuSample(0.0, [0.0, 0.0, -9.8], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        s.accel_frd_mps2[0] = 1.0
    with pytest.raises(ValueError):
        MagSample(0.0, [0.1, 0.2])
    with pytest.raises(ValueError):
        GpsSample(0.0, [0.0, 0.0], [0.0, 0.0, 0.0], 0.5, 0.7, 3, 10)


def test_set_earth_field_sets_the_declination():
    ekf = Ekf(EkfParams(mag_decl_deg=10.0))
    assert ekf.declination_rad == pytest.approx(math.radians(10.0))
    ekf.set_earth_field(FIELD_NED)
    assert ekf.declination_rad == pytest.approx(math.atan2(0.009, 0.216))
    with pytest.raises(ValueError):
        ekf.set_earth_field([0.0, 0.0, 0.5])


def test_error_state_layout_has_named_unit_tagged_entries():
    assert len(ERROR_STATE_NAMES) == N_ERR
    assert all(n.endswith(("_rad", "_mps", "_m", "_radps", "_mps2")) for n in ERROR_STATE_NAMES)


def test_reset_forgets_alignment_counters_and_state():
    ekf = Ekf()
    ekf.reset(q_wxyz=[1.0, 0.0, 0.0, 0.0])
    ekf.update_imu(ImuSample(0.004, [0.0, 0.0, -9.8], [float("nan"), 0.0, 0.0]), DT)
    ekf.fuse_baro(BaroSample(0.004, float("inf")))
    assert ekf.status().aligned and ekf.status().counters.imu_invalid == 1
    ekf.reset()
    st = ekf.status()
    assert not st.aligned and st.counters.imu_invalid == 0 and st.counters.baro_invalid == 0
    assert not ekf.output().flags.aligned
