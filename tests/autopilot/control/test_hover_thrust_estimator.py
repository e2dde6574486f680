"""Hover thrust estimator (PX4 zero-order hover thrust EKF): hand-worked updates and a closed
loop on a plant that differs from the estimator's model (thrust lag, noise)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.control.hover_thrust_estimator import (HoverThrustEstimator,
                                                      HoverThrustEstimatorParams,
                                                      HoverThrustEstimatorStatus)
from quadsitl.airframe import GRAVITY_MPS2 as G
from quadsitl.paramspec import param_table

STILL = (0.0, 0.0, 0.0)


def converged(h: float = 0.5, seconds: float = 10.0, dt: float = 0.02,
              **kw) -> HoverThrustEstimator:
    """An estimator fed exact hover samples (T = h, a = 0) until P and R have settled."""
    est = HoverThrustEstimator(HoverThrustEstimatorParams(**kw))
    est.reset(h)
    for _ in range(int(round(seconds / dt))):
        est.update(dt, h, 0.0, STILL, True)
    return est


# -- closed loop -------------------------------------------------------------------------------

def simulate_hover(dt: float, seed: int, h_true: float = 0.3, h0: float = 0.5,
                   duration_s: float = 10.0, lag_s: float = 0.03, noise_mps2: float = 0.3):
    """1-D vertical plant a_up = g·(T_actual/h_true − 1) with T_actual a first-order lag (τ = 30 ms)
    of the command, measured with white noise σ = 0.3 m/s². Altitude hold: P on position
    (1/s) → PI on velocity (4/s, 2/s²), T = ĥ·(1 + a_cmd/g) with ĥ the estimator's current value.
    The estimator sees the commanded (not the lagged) thrust. Returns (t, ĥ, valid) per sample."""
    rng = np.random.default_rng(seed)
    est = HoverThrustEstimator(HoverThrustEstimatorParams(thr_range=0.3))  # range [0.2, 0.8]
    est.reset(h0)
    z = v = integ = 0.0                   # z up, m
    thrust = h0
    decay = math.exp(-dt / lag_s)
    out = []
    for i in range(int(round(duration_s / dt))):
        hover = est.status().hover_thrust
        e_v = 1.0 * (0.0 - z) - v
        a_cmd = 4.0 * e_v + integ
        integ += 2.0 * e_v * dt
        t_cmd = min(1.0, max(0.05, hover * (1.0 + a_cmd / G)))
        thrust = t_cmd + (thrust - t_cmd) * decay
        a = G * (thrust / h_true - 1.0)
        est.update(dt, t_cmd, a + rng.normal(0.0, noise_mps2), (0.0, 0.0, -v), True)
        z += v * dt + 0.5 * a * dt * dt
        v += a * dt
        s = est.status()
        out.append(((i + 1) * dt, s.hover_thrust, s.valid))
    return out


@pytest.mark.parametrize("dt", [0.004, 0.01, 0.02])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_converges_within_5_percent_of_true_hover_in_10_s_on_lagged_noisy_plant(dt, seed):
    hist = simulate_hover(dt, seed)
    rel = [abs(h - 0.3) / 0.3 for _, h, _ in hist]
    assert rel[-1] < 0.05
    last_5s = rel[-int(round(5.0 / dt)):]
    assert max(last_5s) < 0.05            # stays there, not just passing through
    assert rel[-1] < 0.01                 # measured: ≤ 0.25 % at t = 10 s
    assert hist[-1][2] is True            # and is reported valid
    t_valid = next(t for t, _, ok in hist if ok)
    assert 2.0 <= t_valid <= 3.0          # measured: 2.0–2.1 s (2 s hold after P < 0.001)


# -- one update, hand-worked -------------------------------------------------------------------

def test_one_update_kalman_gain_state_and_variance_are_hand_worked():
    # h = 0.5, P = 0.1² = 0.01, R = 5 (reset value), Q·dt² = (1e-4·0.02)² = 4e-12
    est = HoverThrustEstimator(HoverThrustEstimatorParams(ht_noise=0.0001, ht_err_init=0.1))
    est.update(0.02, 0.5, 1.0, STILL, True)       # T = h, measured 1 m/s² up
    s = est.status()
    # H = −g·T/h² = −9.80665·0.5/0.25 = −19.6133;  H² = 384.68154
    # S = H²·P + R = 3.8468154 + 5 = 8.8468154
    # ν = 1 − g·(0.5/0.5 − 1) = 1
    # K = P·H/S = −0.196133/8.8468154 = −0.0221699
    # h⁺ = 0.5 + K·ν = 0.4778301;  P⁺ = (1 − K·H)·P = (1 − 0.4348249)·0.01 = 0.0056518
    # test ratio = ν²/(3²·S) = 1/79.62134 = 0.0125594
    assert s.innovation == pytest.approx(1.0)
    assert s.innovation_variance == pytest.approx(8.8468154, rel=1e-6)
    assert s.hover_thrust == pytest.approx(0.4778301, rel=1e-6)
    assert s.variance == pytest.approx(0.0056518, rel=1e-4)
    assert s.innovation_test_ratio == pytest.approx(0.0125594, rel=1e-5)
    assert s.fused is True and s.valid is False


def test_above_vz_threshold_px4_inflates_measurement_noise_hand_worked():
    # |v_z| = 3 m/s, HTE_VZ_THR = 2: c = 3 − 2 + 1 = 2, R·c² = 5·4 = 20
    est = HoverThrustEstimator(HoverThrustEstimatorParams(ht_noise=0.0001))
    est.update(0.02, 0.5, 1.0, (0.0, 0.0, 3.0), True)
    s = est.status()
    # S = 3.8468154 + 20 = 23.8468154;  K = −0.196133/23.8468154 = −0.0082247
    assert s.innovation_variance == pytest.approx(23.8468154, rel=1e-6)
    assert s.hover_thrust == pytest.approx(0.5 - 0.0082247, rel=1e-6)


def test_above_vxy_threshold_px4_inflates_measurement_noise():
    # |v_xy| = 5 (3-4-5) over HTE_VXY_THR = 3: c = 3, R·c² = 45
    est = HoverThrustEstimator(HoverThrustEstimatorParams(ht_noise=0.0001, vxy_thr_mps=3.0))
    est.update(0.02, 0.5, 1.0, (3.0, -4.0, 0.0), True)
    assert est.status().innovation_variance == pytest.approx(3.8468154 + 45.0, rel=1e-6)


# -- gating and conditions ---------------------------------------------------------------------

def test_innovation_gate_rejects_a_10_mps2_spike():
    est = converged(0.5)
    before = est.status()
    assert before.accel_noise_var == pytest.approx(1.0, abs=0.05)
    est.update(0.02, 0.5, 10.0, STILL, True)
    s = est.status()
    # ν = 10, S ≈ R ≈ 1: ratio ≈ 100/9 ≫ 1
    assert s.innovation == pytest.approx(10.0)
    assert s.innovation_test_ratio > 10.0
    assert s.fused is False
    assert s.hover_thrust == before.hover_thrust
    assert s.valid is True                # one rejected sample does not invalidate


def test_innovation_gate_passes_a_2_mps2_sample():
    est = converged(0.5)
    est.update(0.02, 0.5, 2.0, STILL, True)
    s = est.status()
    assert s.fused is True and s.innovation_test_ratio < 1.0
    assert s.hover_thrust < 0.5


def test_sustained_rejections_bump_variance_and_reacquire_a_jumped_hover_thrust():
    est = converged(0.5)
    p0 = est.status().variance
    acc = G * (0.5 / 0.35 - 1.0)          # hover thrust jumped to 0.35, thrust still 0.5
    ratios, variances = [], []
    for _ in range(500):                  # 10 s at 50 Hz
        est.update(0.02, 0.5, acc, STILL, True)
        ratios.append(est.status().innovation_test_ratio)
        variances.append(est.status().variance)
    assert ratios[0] > 1.0                # rejected at first
    assert max(variances) > 10 * p0       # recovery bumped P
    assert est.status().hover_thrust == pytest.approx(0.35, rel=0.05)


def test_no_update_when_landed_and_valid_drops():
    est = converged(0.5)
    before = est.status()
    assert before.valid
    est.update(0.02, 0.3, 5.0, STILL, False)
    s = est.status()
    assert s.valid is False
    assert (s.hover_thrust, s.variance, s.innovation, s.accel_noise_var) == (
        before.hover_thrust, before.variance, before.innovation, before.accel_noise_var)


def test_validity_needs_p_below_0_001_held_for_2_s_again_after_landing():
    est = HoverThrustEstimator()
    first_small = first_valid = None
    for i in range(300):
        est.update(0.02, 0.5, 0.0, STILL, True)
        s = est.status()
        if first_small is None and s.variance < 1e-3:
            first_small = i
        if first_valid is None and s.valid:
            first_valid = i
    assert first_small is not None and first_valid - first_small == 100   # 100 · 0.02 s = 2 s
    est.update(0.02, 0.5, 0.0, STILL, False)
    assert est.status().valid is False
    for _ in range(100):                  # the first starts the 2 s, 99 more reach 1.98 s
        est.update(0.02, 0.5, 0.0, STILL, True)
    assert est.status().valid is False
    est.update(0.02, 0.5, 0.0, STILL, True)
    assert est.status().valid is True


def test_hard_velocity_gate_skips_update_above_vz_or_vxy_threshold():
    p = HoverThrustEstimatorParams(v_gate=1)
    for vel in [(0.0, 0.0, 2.5), (0.0, 0.0, -2.5), (8.0, 7.0, 0.0)]:   # |v_xy| = 10.6
        est = HoverThrustEstimator(p)
        before = est.status()
        est.update(0.02, 0.5, 1.0, vel, True)
        assert est.status() == before, vel
    est = HoverThrustEstimator(p)
    est.update(0.02, 0.5, 1.0, (6.0, 7.0, 1.9), True)                 # below both
    assert est.status().hover_thrust < 0.5


@pytest.mark.parametrize("args", [
    (math.nan, 0.5, 1.0, STILL), (0.02, math.nan, 1.0, STILL), (0.02, 0.5, math.nan, STILL),
    (0.02, 0.5, math.inf, STILL), (0.02, 0.5, 1.0, (0.0, math.nan, 0.0)),
    (0.02, 0.5, 1.0, (0.0, 0.0, math.inf)), (0.0, 0.5, 1.0, STILL), (-0.02, 0.5, 1.0, STILL),
    (1.5, 0.5, 1.0, STILL), (0.02, -0.1, 1.0, STILL), (0.02, 1.2, 1.0, STILL),
    (0.02, 0.5, 1.0, None), (0.02, 0.5, 1.0, (0.0, 0.0)),
])
def test_non_finite_or_invalid_inputs_are_ignored(args):
    est = converged(0.5)
    before = est.status()
    est.update(*args, True)
    assert est.status() == before
    assert all(math.isfinite(x) for x in (before.hover_thrust, before.variance))


# -- reset and limits --------------------------------------------------------------------------

def test_reset_restores_initial_state():
    p = HoverThrustEstimatorParams(ht_err_init=0.2, thr_hover=0.45)
    est = HoverThrustEstimator(p)
    fresh = est.status()
    assert fresh == HoverThrustEstimatorStatus(0.45, 0.2 ** 2, 0.0, 0.0, 0.0, 5.0, False, False)
    for _ in range(400):
        est.update(0.02, 0.4, 0.3, STILL, True)
    assert est.status() != fresh
    est.reset()
    assert est.status() == fresh
    est.reset(0.6)
    assert est.status().hover_thrust == 0.6 and est.status().variance == 0.2 ** 2


def test_estimate_clamped_to_thr_hover_plus_minus_range_within_mpc_thr_hover_bounds():
    est = HoverThrustEstimator(HoverThrustEstimatorParams(thr_range=0.2))   # PX4's 0.5 ± 0.2
    assert est.bounds() == pytest.approx((0.3, 0.7))
    est.reset(0.05)
    assert est.status().hover_thrust == pytest.approx(0.3)
    est.reset(0.95)
    assert est.status().hover_thrust == pytest.approx(0.7)
    est.reset(math.nan)
    assert est.status().hover_thrust == 0.5
    est.reset()
    acc = G * (0.3 / 0.25 - 1.0)                        # the vehicle really hovers at 0.25
    for _ in range(1000):
        est.update(0.02, 0.3, acc, STILL, True)
        assert est.status().hover_thrust >= 0.3 - 1e-12
    assert est.status().hover_thrust == pytest.approx(0.3)
    wide = HoverThrustEstimator(HoverThrustEstimatorParams(thr_hover=0.75, thr_range=0.4))
    assert wide.bounds() == pytest.approx((0.35, 0.8))  # MPC_THR_HOVER's max 0.8
    low = HoverThrustEstimator(HoverThrustEstimatorParams(thr_hover=0.15, thr_range=0.4))
    assert low.bounds() == pytest.approx((0.1, 0.55))   # and its min 0.1


def test_the_default_range_lets_any_sensible_frame_be_learned():
    # 0.5 ± 0.4 within MPC_THR_HOVER's bounds: a racer at 0.25 and a heavy lifter at 0.65 fit
    assert HoverThrustEstimator().bounds() == pytest.approx((0.1, 0.8))


def test_parameters_are_px4_named_with_px4_defaults_but_a_wider_range():
    table = param_table(HoverThrustEstimatorParams)
    assert {n: (s.default, s.min, s.max) for n, s in table.items()} == {
        "HTE_HT_NOISE": (0.0036, 0.0001, 1.0), "HTE_ACC_GATE": (3.0, 1.0, 10.0),
        "HTE_HT_ERR_INIT": (0.1, 0.0, 1.0), "HTE_VXY_THR": (10.0, 1.0, 20.0),
        "HTE_VZ_THR": (2.0, 1.0, 10.0), "HTE_THR_RANGE": (0.4, 0.01, 0.7),
        "MPC_USE_HTE": (1, 0, 1), "QS_HTE_V_GATE": (0, 0, 1)}
    assert "MPC_THR_HOVER" not in table                 # owned by PositionControlParams
