"""Position control laws with hand-worked values (explicit parameters, not the tuned defaults)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.control.position_control import (PositionControl, PositionControlParams,
                                                bodyz_to_attitude, constrain_xy,
                                                hover_thrust_normalized, thrust_to_attitude)
from quadsitl.airframe import GRAVITY_MPS2 as G
from quadsitl.rotation import dcm_from_quat, euler_from_quat

NAN3 = (math.nan, math.nan, math.nan)
# quad_x_450: 4 rotors × 9.08e-6 · 900² = 4 × 7.3548 N
MAX_THRUST_N = 4 * 9.08e-6 * 900.0 ** 2
HOVER_N = 1.5 * G


def params(**kw) -> PositionControlParams:
    base = dict(xy_p=1.0, z_p=1.0, xy_vel_p_acc=2.0, xy_vel_i_acc=1.0, xy_vel_d_acc=0.0,
                z_vel_p_acc=4.0, z_vel_i_acc=2.0, z_vel_d_acc=0.0, xy_vel_max_mps=5.0,
                z_vel_max_up_mps=3.0, z_vel_max_dn_mps=1.5, acc_hor_max_mps2=5.0,
                tiltmax_air_deg=45.0, thr_hover=0.5, thr_min=0.12, thr_max=1.0,
                thr_xy_marg=0.3, veld_lp_hz=0.0, acc_decouple=1, xy_vel_i_lim_mps2=3.0,
                z_vel_i_lim_mps2=9.8)
    base.update(kw)
    return PositionControlParams(**base)


def ctl(airframe, **kw) -> PositionControl:
    return PositionControl(airframe, params(**kw))


def tilt_deg(q) -> float:
    r = dcm_from_quat(np.asarray(q))
    return math.degrees(math.acos(r[2, 2]))


def test_hover_thrust_param_is_the_normalised_weight(airframe):
    # 1.5 kg · 9.80665 / 29.4192 N
    assert hover_thrust_normalized(airframe) == pytest.approx(14.709975 / 29.4192, rel=1e-9)
    thr_hover = PositionControlParams.for_airframe(airframe).thr_hover
    assert thr_hover == pytest.approx(0.500013, abs=1e-6)
    pc = PositionControl(airframe)
    assert pc.max_thrust_n == pytest.approx(MAX_THRUST_N)


def test_position_error_gives_velocity_setpoint_by_gain(airframe):
    pc = ctl(airframe, xy_p=0.5, z_p=0.8)
    st = pc.update((1.0, 2.0, -3.0), (0.0, 0.0, 0.0), (2.0, 1.0, -2.5), NAN3, NAN3, 0.0, 0.0, 0.01)
    # (pos_sp − pos) ⊙ (0.5, 0.5, 0.8) = (0.5, −0.5, 0.4)
    assert st.vel_sp_ned_mps == pytest.approx((0.5, -0.5, 0.4))


def test_velocity_feed_forward_adds_to_the_position_term(airframe):
    pc = ctl(airframe)
    st = pc.update((0, 0, 0), (0, 0, 0), (1.0, 0.0, 0.0), (0.5, 0.25, -0.5), NAN3, 0.0, 0.0, 0.01)
    assert st.vel_sp_ned_mps == pytest.approx((1.5, 0.25, -0.5))


def test_constrain_xy_keeps_the_priority_vector():
    # the sum fits: unchanged
    assert constrain_xy((1.0, 0.0), (0.0, 1.0), 5.0) == pytest.approx((1.0, 1.0))
    # v0 alone exceeds: v0 scaled to the limit, v1 dropped
    assert constrain_xy((6.0, 8.0), (1.0, 0.0), 5.0) == pytest.approx((3.0, 4.0))
    # v0 = (3, 0) kept, v1 = (0, 10) shortened to 4 so that |(3, 4)| = 5
    assert constrain_xy((3.0, 0.0), (0.0, 10.0), 5.0) == pytest.approx((3.0, 4.0))


def test_horizontal_velocity_limit_prefers_position_error_over_feed_forward(airframe):
    pc = ctl(airframe, xy_vel_max_mps=5.0)
    st = pc.update((0, 0, 0), (0, 0, 0), (3.0, 0.0, 0.0), (0.0, 10.0, 0.0), NAN3, 0.0, 0.0, 0.01)
    assert st.vel_sp_ned_mps[:2] == pytest.approx((3.0, 4.0))


def test_vertical_velocity_limits_up_and_down(airframe):
    pc = ctl(airframe, z_vel_max_up_mps=3.0, z_vel_max_dn_mps=1.5)
    up = pc.update((0, 0, 0), (0, 0, 0), (0, 0, -10.0), NAN3, NAN3, 0.0, 0.0, 0.01)
    assert up.vel_sp_ned_mps[2] == pytest.approx(-3.0)
    dn = pc.update((0, 0, 0), (0, 0, 0), (0, 0, 10.0), NAN3, NAN3, 0.0, 0.0, 0.01)
    assert dn.vel_sp_ned_mps[2] == pytest.approx(1.5)


def test_velocity_pid_step_with_known_dt(airframe):
    pc = ctl(airframe, xy_vel_p_acc=2.0, xy_vel_i_acc=1.0, z_vel_p_acc=4.0, z_vel_i_acc=2.0)
    vel_sp = (1.0, 0.0, -0.5)
    s1 = pc.update((0, 0, 0), (0, 0, 0), NAN3, vel_sp, NAN3, 0.0, 0.0, 0.01)
    # P only on the first step: (2·1, 0, 4·(−0.5))
    assert s1.acc_sp_ned_mps2 == pytest.approx((2.0, 0.0, -2.0))
    # integrators after it: I·e·dt = (1·1·0.01, 0, 2·(−0.5)·0.01)
    assert s1.vel_int_ned_mps2 == pytest.approx((0.01, 0.0, -0.01))
    s2 = pc.update((0, 0, 0), (0.5, 0, 0), NAN3, vel_sp, NAN3, 0.0, 0.0, 0.01)
    # x: 2·0.5 + 0.01 = 1.01; z: −2 − 0.01
    assert s2.acc_sp_ned_mps2 == pytest.approx((1.01, 0.0, -2.01))


def test_velocity_d_term_uses_the_acceleration_estimate(airframe):
    pc = ctl(airframe, xy_vel_p_acc=2.0, xy_vel_d_acc=0.2, z_vel_d_acc=0.5)
    st = pc.update((0, 0, 0), (0, 0, 0), NAN3, (1.0, 0.0, 0.0), NAN3, 0.0, 0.0, 0.01,
                   acc_ned_mps2=(0.5, 0.0, 1.0))
    # x: 2·1 − 0.2·0.5 = 1.9 ; z: −0.5·1.0
    assert st.acc_sp_ned_mps2 == pytest.approx((1.9, 0.0, -0.5))


def test_velocity_d_term_differentiates_velocity_without_estimate(airframe):
    pc = ctl(airframe, xy_vel_p_acc=2.0, xy_vel_i_acc=0.0, xy_vel_d_acc=0.2, veld_lp_hz=0.0)
    pc.update((0, 0, 0), (0, 0, 0), NAN3, (1.0, 0.0, 0.0), NAN3, 0.0, 0.0, 0.01)
    st = pc.update((0, 0, 0), (0.1, 0, 0), NAN3, (1.0, 0.0, 0.0), NAN3, 0.0, 0.0, 0.01)
    # v̇ = 0.1 / 0.01 = 10 m/s²; 2·0.9 − 0.2·10 = −0.2
    assert st.acc_sp_ned_mps2[0] == pytest.approx(-0.2)


def test_acceleration_feed_forward_alone_passes_through(airframe):
    pc = ctl(airframe)
    st = pc.update((0, 0, 0), (0, 0, 0), NAN3, NAN3, (1.0, -2.0, 0.5), 0.0, 0.0, 0.01)
    assert st.valid
    assert st.acc_sp_ned_mps2 == pytest.approx((1.0, -2.0, 0.5))


def test_hover_at_setpoint_gives_weight_and_level_attitude(airframe):
    pc = PositionControl(airframe)  # MPC_THR_HOVER from the airframe
    st = pc.update((0, 0, -5), (0, 0, 0), (0, 0, -5), NAN3, NAN3, 0.0, 0.0, 0.004)
    assert st.thrust_sp_n == pytest.approx(HOVER_N, rel=1e-12)
    assert st.thrust_sp_ned_n == pytest.approx((0.0, 0.0, -HOVER_N))
    assert st.q_sp_wxyz == pytest.approx((1.0, 0.0, 0.0, 0.0))


def test_forward_acceleration_pitches_nose_down_with_thrust_over_cos(airframe):
    pc = ctl(airframe)
    a = G * math.tan(math.radians(20.0))
    q, thrust_n, vec = pc.acceleration_to_attitude((a, 0.0, 0.0), 0.0)
    roll, pitch, yaw = euler_from_quat(np.asarray(q))
    assert (roll, pitch, yaw) == pytest.approx((0.0, math.radians(-20.0), 0.0), abs=1e-12)
    # hover 0.5 of 29.4192 N, divided by cos 20°
    assert thrust_n == pytest.approx(0.5 * MAX_THRUST_N / math.cos(math.radians(20.0)))
    assert vec[0] > 0.0 and vec[2] < 0.0


def test_north_acceleration_facing_east_rolls_left(airframe):
    pc = ctl(airframe)
    a = G * math.tan(math.radians(20.0))
    q, _, _ = pc.acceleration_to_attitude((a, 0.0, 0.0), math.pi / 2)
    roll, pitch, yaw = euler_from_quat(np.asarray(q))
    assert (roll, pitch, yaw) == pytest.approx((math.radians(-20.0), 0.0, math.pi / 2), abs=1e-12)


def test_attitude_from_acceleration_generalises_the_papers_formula(airframe):
    # the quadrotor modelling paper's eq. (4) in NED: θ = atan(−a_f / (g − a_z)),
    # φ = atan(cos θ · a_r / (g − a_z)), a_f / a_r the acceleration along / across the heading ψ
    # (vertical coupling: DECOUPLE = 0)
    pc = ctl(airframe, acc_decouple=0)
    ax, ay, az, psi = 1.2, -0.7, -0.5, 0.8
    a_f = ax * math.cos(psi) + ay * math.sin(psi)
    a_r = -ax * math.sin(psi) + ay * math.cos(psi)
    theta = math.atan(-a_f / (G - az))
    phi = math.atan(math.cos(theta) * a_r / (G - az))
    q, _, vec = pc.acceleration_to_attitude((ax, ay, az), psi)
    roll, pitch, yaw = euler_from_quat(np.asarray(q))
    assert (roll, pitch, yaw) == pytest.approx((phi, theta, psi), abs=1e-12)
    # and the thrust vector produces that acceleration with hover thrust ≙ g (m = 1.5 kg)
    acc = np.asarray(vec) / 1.5 / (0.5 * MAX_THRUST_N / HOVER_N) + np.array([0, 0, G])
    assert acc == pytest.approx((ax, ay, az), abs=1e-9)


def test_bodyz_to_attitude_aligns_body_z_and_heading():
    bz = np.array([0.2, -0.3, 0.9])
    q = bodyz_to_attitude(tuple(bz), 1.0)
    r = dcm_from_quat(np.asarray(q))
    assert r[:, 2] == pytest.approx(bz / np.linalg.norm(bz))
    assert math.atan2(r[1, 0], r[0, 0]) == pytest.approx(1.0)
    q2, mag = thrust_to_attitude((0.0, 0.0, -2.0), 0.0)
    assert q2 == pytest.approx((1.0, 0.0, 0.0, 0.0)) and mag == pytest.approx(2.0)


def test_tilt_is_limited_to_tiltmax_and_flags_xy_saturation(airframe):
    pc = ctl(airframe, tiltmax_air_deg=30.0, acc_hor_max_mps2=15.0)
    st = pc.update((0, 0, 0), (0, 0, 0), NAN3, NAN3, (12.0, 0.0, 0.0), 0.0, 0.0, 0.01)
    assert tilt_deg(st.q_sp_wxyz) == pytest.approx(30.0)
    # collective keeps the vertical thrust at hover: 0.5·29.4192 / cos 30°
    assert st.thrust_sp_n == pytest.approx(0.5 * MAX_THRUST_N / math.cos(math.radians(30.0)))
    assert st.thrust_sp_ned_n[2] == pytest.approx(-0.5 * MAX_THRUST_N)
    assert st.sat_xy


def test_horizontal_acceleration_is_limited_by_acc_hor_max(airframe):
    pc = ctl(airframe, acc_hor_max_mps2=2.0)
    st = pc.update((0, 0, 0), (0, 0, 0), NAN3, NAN3, (3.0, 4.0, 0.0), 0.0, 0.0, 0.01)
    assert st.acc_sp_ned_mps2 == pytest.approx((1.2, 1.6, 0.0))
    assert st.sat_xy


def test_vertical_priority_keeps_only_the_horizontal_margin(airframe):
    pc = ctl(airframe, thr_max=1.0, thr_xy_marg=0.3, thr_hover=0.5)
    # strong climb (a_z = −3g → normalised −2.0) plus a horizontal demand
    st = pc.update((0, 0, 0), (0, 0, 0), NAN3, NAN3, (3.0, 0.0, -3 * G), 0.0, 0.0, 0.01)
    tx, ty, tz = np.asarray(st.thrust_sp_ned_n) / MAX_THRUST_N
    # vertical: −sqrt(1 − 0.3²); horizontal gets the rest: sqrt(1 − 0.91) = 0.3
    assert (tx, ty, tz) == pytest.approx((0.3, 0.0, -math.sqrt(0.91)))
    assert st.sat_z and st.sat_xy


def test_minimum_thrust_is_kept_in_a_fast_descent(airframe):
    pc = ctl(airframe, thr_min=0.12)
    st = pc.update((0, 0, 0), (0, 0, 0), NAN3, NAN3, (0.0, 0.0, 2 * G), 0.0, 0.0, 0.01)
    assert st.thrust_sp_n == pytest.approx(0.12 * MAX_THRUST_N)


def test_z_integrator_frozen_while_thrust_saturated_in_error_direction(airframe):
    pc = ctl(airframe, z_vel_p_acc=15.0, z_vel_i_acc=2.0)
    # climb demand 3 m/s with P 15 → a_z = −45 m/s²: thrust at MPC_THR_MAX
    for _ in range(50):
        st = pc.update((0, 0, 0), (0, 0, 0), NAN3, (0.0, 0.0, -3.0), NAN3, 0.0, 0.0, 0.01)
    assert st.sat_z
    assert st.vel_int_ned_mps2[2] == 0.0
    # an unsaturated demand integrates: 2 · (−0.1) · 0.01 per step
    pc.reset()
    st = pc.update((0, 0, 0), (0, 0, 0), NAN3, (0.0, 0.0, -0.1), NAN3, 0.0, 0.0, 0.01)
    assert not st.sat_z
    assert st.vel_int_ned_mps2[2] == pytest.approx(-0.002)


def test_xy_integrator_frozen_while_acceleration_saturated(airframe):
    pc = ctl(airframe, xy_vel_p_acc=2.0, xy_vel_i_acc=1.0, acc_hor_max_mps2=2.0)
    for _ in range(100):
        st = pc.update((0, 0, 0), (0, 0, 0), NAN3, (5.0, 0.0, 0.0), NAN3, 0.0, 0.0, 0.01)
    assert st.sat_xy
    assert st.vel_int_ned_mps2[:2] == (0.0, 0.0)
    # saturated positive (2·(−0.25) + 3 = 2.5 > 2) with a negative error: integrates (unwinds)
    pc._int_x = 3.0
    st = pc.update((0, 0, 0), (0.25, 0, 0), NAN3, (0.0, 0.0, 0.0), NAN3, 0.0, 0.0, 0.01)
    assert st.sat_xy
    assert st.vel_int_ned_mps2[0] == pytest.approx(3.0 - 1.0 * 0.25 * 0.01)


def test_xy_integrator_clamped_by_norm(airframe):
    pc = ctl(airframe, xy_vel_p_acc=2.0, xy_vel_i_acc=60.0, xy_vel_i_lim_mps2=3.0,
             acc_hor_max_mps2=15.0, tiltmax_air_deg=60.0)
    for _ in range(200):
        st = pc.update((0, 0, 0), (0, 0, 0), NAN3, (0.06, 0.08, 0.0), NAN3, 0.0, 0.0, 0.01)
    assert math.hypot(*st.vel_int_ned_mps2[:2]) == pytest.approx(3.0)
    assert st.vel_int_ned_mps2[:2] == pytest.approx((1.8, 2.4))


def test_landed_resets_and_holds_integrators_at_zero(airframe):
    pc = ctl(airframe)
    for _ in range(20):
        pc.update((0, 0, 0), (0, 0, 0), NAN3, (0.5, 0.5, -0.5), NAN3, 0.0, 0.0, 0.01)
    assert all(v != 0.0 for v in pc.status().vel_int_ned_mps2)
    for _ in range(5):
        st = pc.update((0, 0, 0), (0, 0, 0), NAN3, (0.5, 0.5, -0.5), NAN3, 0.0, 0.0, 0.01,
                       landed=True)
        assert st.vel_int_ned_mps2 == (0.0, 0.0, 0.0)


def test_invalid_dt_does_not_integrate(airframe):
    pc = ctl(airframe)
    for dt in (0.0, -0.01, math.nan, math.inf):
        st = pc.update((0, 0, 0), (0, 0, 0), NAN3, (0.5, 0.5, -0.5), NAN3, 0.0, 0.0, dt)
        assert not st.dt_ok
        assert st.vel_int_ned_mps2 == (0.0, 0.0, 0.0)
        assert st.acc_sp_ned_mps2 == pytest.approx((1.0, 1.0, -2.0))


def _all_finite(st) -> bool:
    vals = [*st.acc_sp_ned_mps2, *st.thrust_sp_ned_n, st.thrust_sp_n, *st.q_sp_wxyz,
            st.yaw_sp_rad, *st.vel_int_ned_mps2]
    return all(math.isfinite(v) for v in vals)


def test_nan_position_estimate_triggers_velocity_hold_failsafe(airframe):
    pc = ctl(airframe)
    st = pc.update((math.nan, 0, 0), (0.2, 0, 0), (1, 0, -5), NAN3, NAN3, 0.0, 0.0, 0.01)
    assert not st.valid and st.failsafe
    assert st.vel_sp_ned_mps == (0.0, 0.0, 0.0)
    assert _all_finite(st)


def test_nan_velocity_estimate_levels_and_descends_slightly(airframe):
    pc = ctl(airframe, thr_hover=0.5)
    st = pc.update(NAN3, NAN3, (1, 0, -5), NAN3, NAN3, 0.0, 0.0, 0.01)
    assert st.failsafe and _all_finite(st)
    assert st.q_sp_wxyz == pytest.approx((1.0, 0.0, 0.0, 0.0))
    # PX4 failsafe a_z = +0.3 m/s²: thrust (0.5 − 0.3·0.5/g)·29.4192
    assert st.thrust_sp_n == pytest.approx((0.5 - 0.3 * 0.5 / G) * MAX_THRUST_N)


@pytest.mark.parametrize("sp", [
    (NAN3, NAN3, NAN3),                              # nothing controlled
    ((1.0, math.nan, -5.0), NAN3, NAN3),             # x without y
    (NAN3, (math.inf, 0.0, 0.0), NAN3),              # infinite velocity setpoint
])
def test_incomplete_or_non_finite_setpoints_are_rejected(airframe, sp):
    pc = ctl(airframe)
    st = pc.update((0, 0, -5), (0, 0, 0), *sp, 0.0, 0.0, 0.01)
    assert not st.valid and _all_finite(st)


def test_nan_yaw_setpoint_holds_current_yaw(airframe):
    pc = ctl(airframe)
    st = pc.update((0, 0, 0), (0, 0, 0), (0, 0, 0), NAN3, NAN3, math.nan, 0.7, 0.01)
    assert st.yaw_sp_rad == pytest.approx(0.7)
    st = pc.update((0, 0, 0), (0, 0, 0), (0, 0, 0), NAN3, NAN3, math.nan, math.nan, 0.01)
    assert st.yaw_sp_rad == pytest.approx(0.7)
    assert euler_from_quat(np.asarray(st.q_sp_wxyz))[2] == pytest.approx(0.7)


def test_huge_inputs_stay_finite(airframe):
    pc = PositionControl(airframe)
    st = pc.update((1e300, -1e300, 1e300), (1e300, 0, 0), (0, 0, 0), (1e308, 0, 0),
                   (1e308, 1e308, 1e308), 1e300, 0.0, 0.01)
    assert _all_finite(st)


def test_a_new_hover_thrust_moves_the_integrator_not_the_thrust(airframe):
    # Climbing at 1 m/s short of its setpoint: a = 4·(−1) + 0 = −4 m/s² (NED), thrust
    # 0.5·(−4/g − 1)·T_max. At h' = 0.3 the same thrust needs a' = g + (0.5/0.3)(a − g).
    pc = ctl(airframe)
    before = pc.update((0, 0, -5), (0, 0, 0), NAN3, (0, 0, -1.0), NAN3, 0.0, 0.0, 0.004)
    pc.set_hover_thrust(0.3)
    assert pc.hover_thrust == 0.3
    # (the first step also integrated −1 m/s · 2/s · 4 ms = −0.008 m/s²)
    a_new = G + (0.5 / 0.3) * (-4.0 - G) - 0.008
    after = pc.update((0, 0, -5), (0, 0, 0), NAN3, (0, 0, -1.0), NAN3, 0.0, 0.0, 1e-9)
    assert after.acc_sp_ned_mps2[2] == pytest.approx(a_new, abs=1e-6)
    assert after.thrust_sp_n == pytest.approx(before.thrust_sp_n, rel=1e-3)


def test_hovering_on_a_learned_hover_thrust_needs_no_integrator(airframe):
    pc = ctl(airframe)
    pc.set_hover_thrust(0.3)
    pc.reset()                      # a new flight: the integrator starts from zero
    st = pc.update((0, 0, -5), (0, 0, 0), (0, 0, -5), NAN3, NAN3, 0.0, 0.0, 0.004)
    assert st.thrust_sp_n == pytest.approx(0.3 * MAX_THRUST_N, rel=1e-12)


def test_a_hover_thrust_outside_zero_to_one_is_ignored(airframe):
    pc = ctl(airframe)
    for bad in (math.nan, 0.0, 1.0, -0.2, math.inf):
        pc.set_hover_thrust(bad)
        assert pc.hover_thrust == 0.5
