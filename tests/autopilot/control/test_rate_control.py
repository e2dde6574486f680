"""Body-rate PID: hand-worked steps, D filter, anti-windup, landed handling, bad samples."""
from __future__ import annotations

import math

import pytest

from autopilot.control.rate_control import RateControl, RateControlParams

DT = 0.004
I_FACTOR_1 = 1.0 - (1.0 / math.radians(400.0)) ** 2   # PX4 I reduction at 1 rad/s of error


def params(**kw) -> RateControlParams:
    base = dict(rollrate_p=10.0, rollrate_i=5.0, rollrate_d=0.2, rollrate_ff=0.0, rollrate_k=1.0,
                rr_int_lim=30.0, pitchrate_p=10.0, pitchrate_i=5.0, pitchrate_d=0.2,
                pitchrate_ff=0.0, pitchrate_k=1.0, pr_int_lim=30.0, yawrate_p=4.0, yawrate_i=2.0,
                yawrate_d=0.0, yawrate_ff=0.0, yawrate_k=1.0, yr_int_lim=5.0,
                dgyro_cutoff_hz=0.0)
    base.update(kw)
    return RateControlParams(**base)


def test_pid_step_with_known_dt():
    rc = RateControl(params())
    s1 = rc.update((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), DT)
    # P·e = 10; integrator and D start at zero
    assert s1.ang_acc_sp_frd_radps2 == pytest.approx((10.0, 0.0, 0.0))
    # I after the step: (1 − (1/6.98132)²)·5·1·0.004 = 0.0195897
    assert s1.rate_int_frd_radps2[0] == pytest.approx(I_FACTOR_1 * 5.0 * 1.0 * DT)
    assert s1.rate_int_frd_radps2[0] == pytest.approx(0.0195897, abs=1e-7)
    s2 = rc.update((0.1, 0.0, 0.0), (1.0, 0.0, 0.0), DT)
    # 10·0.9 + 0.0195897 − 0.2·(0.1 / 0.004) = 9 + 0.0195897 − 5 = 4.0195897
    assert s2.ang_acc_sp_frd_radps2[0] == pytest.approx(4.0195897, abs=1e-7)


def test_yaw_and_pitch_axes_use_their_own_gains():
    rc = RateControl(params(pitchrate_p=7.0, yawrate_p=3.0))
    st = rc.update((0.0, 0.0, 0.0), (0.0, -0.5, 0.25), DT)
    assert st.ang_acc_sp_frd_radps2 == pytest.approx((0.0, -3.5, 0.75))


def test_k_scales_p_i_and_d_but_not_feed_forward():
    rc = RateControl(params(rollrate_k=2.0, rollrate_ff=3.0))
    s1 = rc.update((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), DT)
    assert s1.ang_acc_sp_frd_radps2[0] == pytest.approx(2.0 * 10.0 + 3.0 * 1.0)
    assert s1.rate_int_frd_radps2[0] == pytest.approx(2.0 * I_FACTOR_1 * 5.0 * DT)
    s2 = rc.update((0.1, 0.0, 0.0), (1.0, 0.0, 0.0), DT)
    assert s2.ang_acc_sp_frd_radps2[0] == pytest.approx(
        2.0 * (10.0 * 0.9 - 0.2 * 25.0) + s1.rate_int_frd_radps2[0] + 3.0)


def test_d_acts_on_measurement_only_no_setpoint_kick():
    rc = RateControl(params(rollrate_i=0.0))
    rc.update((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), DT)
    st = rc.update((0.0, 0.0, 0.0), (2.0, 0.0, 0.0), DT)
    assert st.ang_acc_sp_frd_radps2[0] == pytest.approx(20.0)


def test_d_low_pass_first_order():
    rc = RateControl(params(rollrate_p=0.0, rollrate_i=0.0, rollrate_d=0.2, dgyro_cutoff_hz=30.0))
    rc.update((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), DT)
    st = rc.update((0.1, 0.0, 0.0), (0.0, 0.0, 0.0), DT)
    # α = dt / (dt + 1/(2π·30)) = 0.004 / 0.0093052 = 0.429869; ω̇ = 25·α = 10.7467
    alpha = DT / (DT + 1.0 / (2.0 * math.pi * 30.0))
    assert alpha == pytest.approx(0.429869, abs=1e-6)
    assert st.ang_acc_frd_radps2[0] == pytest.approx(25.0 * alpha)
    assert st.ang_acc_sp_frd_radps2[0] == pytest.approx(-0.2 * 25.0 * alpha)


def test_integrator_clamped_to_int_lim():
    rc = RateControl(params(rollrate_i=500.0, rr_int_lim=2.0))
    for _ in range(200):
        st = rc.update((0.0, 0.0, 0.0), (0.5, 0.0, 0.0), DT)
    assert st.rate_int_frd_radps2[0] == pytest.approx(2.0)


def test_integrator_frozen_while_allocator_saturated_in_error_direction():
    rc = RateControl(params())
    sat_pos = (True, False, False)
    for _ in range(50):
        st = rc.update((0.0, 0.0, 0.0), (1.0, 0.0, -1.0), DT, sat_pos=sat_pos,
                       sat_neg=(False, False, True))
    assert st.rate_int_frd_radps2[0] == 0.0
    assert st.rate_int_frd_radps2[2] == 0.0
    # a negative roll error unwinds through a positive saturation
    st = rc.update((0.0, 0.0, 0.0), (-1.0, 0.0, 0.0), DT, sat_pos=sat_pos)
    assert st.rate_int_frd_radps2[0] == pytest.approx(-I_FACTOR_1 * 5.0 * DT)


def test_landed_resets_and_freezes_integrator():
    rc = RateControl(params())
    for _ in range(10):
        rc.update((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), DT)
    assert all(v > 0 for v in rc.status().rate_int_frd_radps2)
    st = rc.update((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), DT, landed=True)
    assert st.rate_int_frd_radps2 == (0.0, 0.0, 0.0)
    st = rc.update((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), DT, landed=True)
    assert st.rate_int_frd_radps2 == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_sample_holds_last_output(bad):
    rc = RateControl(params())
    good = rc.update((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), DT)
    st = rc.update((bad, 0.0, 0.0), (1.0, 0.0, 0.0), DT)
    assert not st.valid
    assert st.ang_acc_sp_frd_radps2 == good.ang_acc_sp_frd_radps2
    st = rc.update((0.0, 0.0, 0.0), (0.0, bad, 0.0), DT)
    assert not st.valid and st.ang_acc_sp_frd_radps2 == good.ang_acc_sp_frd_radps2
    # the next good sample restarts differentiation (no spike from the gap)
    st = rc.update((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), DT)
    assert st.valid and st.ang_acc_frd_radps2 == (0.0, 0.0, 0.0)


def test_reset_clears_state():
    rc = RateControl(params())
    rc.update((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), DT)
    rc.update((0.3, 0.0, 0.0), (1.0, 0.0, 0.0), DT)
    rc.reset()
    st = rc.update((0.3, 0.0, 0.0), (1.0, 0.0, 0.0), DT)
    assert st.ang_acc_sp_frd_radps2[0] == pytest.approx(10.0 * 0.7)
