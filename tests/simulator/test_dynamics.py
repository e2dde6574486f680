"""Rigid-body model: equilibria, signs per axis, gyroscopic term, integrator order, contact."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from quadsitl.airframe import GRAVITY_MPS2, load_airframe
from simulator.dynamics import (IU_CMD, IU_EFF, IX_QUAT, IX_RATE, IX_ROTOR, IX_VEL, N_INPUT,
                                N_STATE, Stepper, derivative_function, resting_state,
                                rk4_function)

AF = load_airframe()
B = AF.rotor.thrust_coeff_nprs2
D = AF.rotor.drag_coeff_nmprs2
W_MAX = AF.rotor.max_speed_radps


def airborne_state(rotor_speeds) -> np.ndarray:
    x = np.zeros(N_STATE)
    x[2] = -50.0
    x[6] = 1.0
    x[IX_ROTOR] = rotor_speeds
    return x


def steady_input(rotor_speeds) -> np.ndarray:
    """Commands that hold the rotors at their present speed (no lag transient)."""
    u = np.zeros(N_INPUT)
    u[IU_CMD] = np.asarray(rotor_speeds) / W_MAX
    u[IU_EFF] = 1.0
    return u


def evaluate(af, x, u):
    xdot, sf, pen, gyro = derivative_function(af)(x, u)
    return (np.asarray(xdot).ravel(), np.asarray(sf).ravel(), float(pen),
            np.asarray(gyro).ravel())


def test_hover_speed_is_where_four_rotors_carry_the_weight():
    # m·g = 4·b·ω²  →  ω = sqrt(1.5 · 9.80665 / (4 · 9.08e-6)) = 636.404 rad/s
    assert AF.hover_speed_radps == pytest.approx(636.404, abs=1e-3)
    w = [AF.hover_speed_radps] * 4
    xdot, sf, _, _ = evaluate(AF, airborne_state(w), steady_input(w))
    np.testing.assert_allclose(xdot[IX_VEL], 0.0, atol=1e-9)
    np.testing.assert_allclose(xdot[IX_RATE], 0.0, atol=1e-9)
    np.testing.assert_allclose(xdot[IX_ROTOR], 0.0, atol=1e-9)
    np.testing.assert_allclose(sf, [0.0, 0.0, -GRAVITY_MPS2], atol=1e-9)


def test_thrust_to_weight_is_about_two():
    assert AF.thrust_to_weight == pytest.approx(2.0, abs=0.05)


def test_free_fall_accelerates_at_g_and_the_imu_feels_nothing():
    no_drag = dataclasses.replace(AF, body=dataclasses.replace(
        AF.body, drag_x_nspm=0.0, drag_y_nspm=0.0, drag_z_nspm=0.0))
    x0 = airborne_state([0.0] * 4)
    u = steady_input([0.0] * 4)
    xdot, sf, _, _ = evaluate(no_drag, x0, u)
    np.testing.assert_allclose(xdot[IX_VEL], [0.0, 0.0, GRAVITY_MPS2], atol=1e-12)
    np.testing.assert_allclose(sf, 0.0, atol=1e-12)
    s = Stepper(no_drag, 0.004, 4)
    s.x[:] = x0
    s.u[:] = u
    for _ in range(250):  # 1 s
        s.step()
    assert s.x[2] == pytest.approx(-50.0 + 0.5 * GRAVITY_MPS2, abs=1e-9)
    assert s.x[5] == pytest.approx(GRAVITY_MPS2, abs=1e-9)


def _torque_response(delta_on: tuple[int, ...], delta_radps: float = 20.0):
    """Angular acceleration when the named motors (1-based) spin faster than hover."""
    w = np.full(4, AF.hover_speed_radps)
    for m in delta_on:
        w[m - 1] += delta_radps
    xdot, _, _, _ = evaluate(AF, airborne_state(w), steady_input(w))
    return xdot[IX_RATE], w


def test_left_motors_roll_right_side_down():
    # Motors 2 (rear-left) and 3 (front-left) at y = −0.159 m: τx = Σ −y·T = 0.318·ΔT.
    wdot, w = _torque_response((2, 3))
    dT = B * (w[1] ** 2 - AF.hover_speed_radps ** 2)
    assert wdot[0] == pytest.approx(2 * 0.159 * dT / AF.body.inertia_xx_kgm2, rel=1e-9)
    assert wdot[0] > 0
    assert wdot[1] == pytest.approx(0.0, abs=1e-9)
    assert wdot[2] == pytest.approx(0.0, abs=1e-9)  # one CCW and one CW: drag torques cancel


def test_front_motors_pitch_nose_up():
    # Motors 1 (front-right) and 3 (front-left) at x = +0.159 m: τy = Σ x·T = 0.318·ΔT.
    wdot, w = _torque_response((1, 3))
    dT = B * (w[0] ** 2 - AF.hover_speed_radps ** 2)
    assert wdot[1] == pytest.approx(2 * 0.159 * dT / AF.body.inertia_yy_kgm2, rel=1e-9)
    assert wdot[1] > 0
    assert wdot[0] == pytest.approx(0.0, abs=1e-9)
    assert wdot[2] == pytest.approx(0.0, abs=1e-9)


def test_ccw_motors_yaw_the_body_clockwise_from_d_omega_squared():
    # Motors 1 and 2 spin CCW; their drag reaction is +d·ω² about +z (down): positive yaw.
    wdot, w = _torque_response((1, 2))
    dQ = D * (w[0] ** 2 - AF.hover_speed_radps ** 2)
    assert wdot[2] == pytest.approx(2 * dQ / AF.body.inertia_zz_kgm2, rel=1e-9)
    assert wdot[2] > 0
    np.testing.assert_allclose(wdot[0:2], 0.0, atol=1e-9)


def test_cw_motors_yaw_the_body_counter_clockwise():
    wdot, _ = _torque_response((3, 4))
    assert wdot[2] < 0


@pytest.mark.parametrize("motor, roll_sign, pitch_sign, yaw_sign", [
    (1, -1, +1, +1),   # front-right CCW
    (2, +1, -1, +1),   # rear-left CCW
    (3, +1, +1, -1),   # front-left CW
    (4, -1, -1, -1),   # rear-right CW
])
def test_each_motor_pushes_the_axes_its_position_and_spin_say(motor, roll_sign, pitch_sign,
                                                              yaw_sign):
    wdot, _ = _torque_response((motor,))
    assert np.sign(wdot[0]) == roll_sign
    assert np.sign(wdot[1]) == pitch_sign
    assert np.sign(wdot[2]) == yaw_sign


def test_gyroscopic_coupling_matches_the_quadrotor_model_equation_1():
    # The quadrotor modelling paper's eq. (1): φ̈ ∋ −(J_r/I_x)·θ̇·Ω,  θ̈ ∋ +(J_r/I_y)·φ̇·Ω,
    # Ω = ω4 + ω3 − ω2 − ω1. In PX4's order motors 3, 4 spin CW and 1, 2 CCW, so Ω is the net CW
    # rotor speed.
    w = np.array([600.0, 610.0, 650.0, 655.0])
    p, q = 0.7, -0.4
    x = airborne_state(w)
    x[IX_RATE] = [p, q, 0.0]
    u = steady_input(w)
    without = dataclasses.replace(AF, rotor=dataclasses.replace(AF.rotor, inertia_kgm2=0.0))
    xdot_j, _, _, gyro = evaluate(AF, x, u)
    xdot_0, _, _, _ = evaluate(without, x, u)
    omega = w[3] + w[2] - w[1] - w[0]
    jr = AF.rotor.inertia_kgm2
    diff = xdot_j[IX_RATE] - xdot_0[IX_RATE]
    assert diff[0] == pytest.approx(-jr / AF.body.inertia_xx_kgm2 * q * omega, rel=1e-9)
    assert diff[1] == pytest.approx(+jr / AF.body.inertia_yy_kgm2 * p * omega, rel=1e-9)
    assert diff[2] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(gyro, [-jr * q * omega, jr * p * omega, 0.0], rtol=1e-9)


def test_rk4_converges_with_fourth_order():
    rk4 = rk4_function(AF)
    x0 = airborne_state([500.0, 700.0, 650.0, 560.0])
    x0[IX_VEL] = [3.0, -1.0, 0.5]
    x0[IX_RATE] = [0.8, -0.5, 0.3]
    u = steady_input([800.0, 520.0, 610.0, 700.0])  # rotors accelerate through the lag
    u[IU_CMD] = [0.9, 0.55, 0.7, 0.75]

    def integrate(h: float, t_end: float = 0.16) -> np.ndarray:
        x = x0.copy()
        for _ in range(int(round(t_end / h))):
            x = np.asarray(rk4(x, u, h)).ravel()
        return x

    reference = integrate(0.16 / 1280)
    errors = [np.linalg.norm(integrate(h) - reference) for h in (0.16 / 20, 0.16 / 40, 0.16 / 80)]
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    for r in ratios:
        assert 13.0 < r < 19.0, (errors, ratios)  # 2⁴ = 16


@pytest.mark.slow
def test_quaternion_norm_is_held_over_ten_minutes_of_flight():
    s = Stepper(AF, 0.004, 4)
    s.x[:] = airborne_state([AF.hover_speed_radps] * 4)
    s.x[2] = -5000.0
    s.u[IU_EFF] = 1.0
    hover = AF.hover_speed_radps / W_MAX
    worst = 0.0
    fastest = 0.0
    for k in range(150_000):  # 600 s at 250 Hz
        t = k * 0.004
        d = 0.02 * math.sin(0.7 * t)
        s.u[IU_CMD] = [hover + d, hover - d, hover + 0.5 * d, hover - 0.3 * d]
        s.step()
        if k % 50 == 0:
            worst = max(worst, abs(float(np.linalg.norm(s.x[IX_QUAT])) - 1.0))
            fastest = max(fastest, float(np.linalg.norm(s.x[IX_RATE])))
    assert worst < 1e-12
    assert np.all(np.isfinite(s.x))
    assert fastest > 1.0  # it really was rotating


def test_vehicle_rests_on_its_feet_and_the_imu_reads_minus_g():
    s = Stepper(AF, 0.004, 4)
    s.x[:] = resting_state(AF)
    s.u[IU_EFF] = 1.0
    z0 = s.x[2]
    for _ in range(2500):  # 10 s with motors off
        s.step()
    assert s.x[2] == pytest.approx(z0, abs=1e-6)
    np.testing.assert_allclose(s.x[IX_VEL], 0.0, atol=1e-6)
    np.testing.assert_allclose(s.specific_force_frd, [0.0, 0.0, -GRAVITY_MPS2], atol=1e-5)


def test_dropped_vehicle_cannot_sink_through_the_ground_and_settles():
    s = Stepper(AF, 0.004, 4)
    s.x[:] = resting_state(AF)
    s.x[2] -= 2.0  # 2 m above its resting height
    s.u[IU_EFF] = 1.0
    deepest = 0.0
    for _ in range(1500):
        s.step()
        deepest = max(deepest, s.penetration_m)
    impact_speed = math.sqrt(2 * GRAVITY_MPS2 * 2.0)
    assert impact_speed > 6.0
    assert deepest < 0.06  # feet compress a few centimetres at 6 m/s, never fall through
    assert s.x[2] == pytest.approx(resting_state(AF)[2], abs=1e-3)
    np.testing.assert_allclose(s.x[IX_VEL], 0.0, atol=1e-3)


def test_full_throttle_lifts_off_and_no_throttle_falls_back():
    s = Stepper(AF, 0.004, 4)
    s.x[:] = resting_state(AF)
    s.u[IU_EFF] = 1.0
    s.u[IU_CMD] = 1.0
    for _ in range(250):
        s.step()
    assert -s.x[2] > 3.0 and s.x[5] < -5.0  # climbing fast after 1 s
    s.u[IU_CMD] = 0.0
    for _ in range(1500):
        s.step()
    assert s.x[2] == pytest.approx(resting_state(AF)[2], abs=0.01)  # back on the ground


def test_compiled_step_matches_the_interpreted_one_over_a_manoeuvre():
    fast, slow = Stepper(AF, 0.004, 4), Stepper(AF, 0.004, 4, compiled=False)
    assert fast.compiled and not slow.compiled   # this machine has a C compiler
    rng = np.random.default_rng(3)
    x0 = airborne_state([600.0] * 4)
    for s in (fast, slow):
        s.x[:] = x0
    for _ in range(500):                          # 2 s of random commands
        u = steady_input(list(rng.uniform(300.0, 800.0, 4)))
        for s in (fast, slow):
            s.u[:] = u
            s.step()
    np.testing.assert_allclose(fast.x, slow.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.specific_force_frd, slow.specific_force_frd, atol=1e-9)
    assert fast.penetration_m == pytest.approx(slow.penetration_m, abs=1e-12)


# -- thrust model (rotor.thrust_model_factor, PX4's THR_MDL_FAC) ----------------------------------

def with_factor(af, f):
    return dataclasses.replace(af, rotor=dataclasses.replace(af.rotor, thrust_model_factor=f))


def rotor_steady_state(af, cmd):
    """Rotor speeds after 1 s (33 τ) at ``cmd``, and the thrust they make, vehicle held aloft."""
    s = Stepper(af, 0.004, 4)
    s.x[:] = airborne_state([0.0] * 4)
    s.u[IU_EFF] = 1.0
    s.u[IU_CMD] = cmd
    for _ in range(250):
        s.x[:6] = airborne_state([0.0] * 4)[:6]   # hold position and velocity: rotors only
        s.step()
    w = s.x[IX_ROTOR].copy()
    return w, af.rotor.thrust_coeff_nprs2 * w * w


def test_quadratic_model_rotor_steady_state_at_half_command():
    # f = 1: ω = 0.5·900 = 450 rad/s, T = 9.08e-6·450² = 1.838700 N = T_max/4
    w, t = rotor_steady_state(AF, 0.5)
    np.testing.assert_allclose(w, 450.0, rtol=1e-9)
    np.testing.assert_allclose(t, 1.838700, rtol=1e-9)


def test_linear_model_rotor_steady_state_at_half_command():
    # f = 0: ω = 900·sqrt(0.5) = 636.3961 rad/s, T = 9.08e-6·900²·0.5 = 3.677400 N = T_max/2
    w, t = rotor_steady_state(with_factor(AF, 0.0), 0.5)
    np.testing.assert_allclose(w, 636.39610, rtol=1e-7)
    np.testing.assert_allclose(t, 3.677400, rtol=1e-9)


def test_intermediate_model_rotor_steady_state_at_half_command():
    # f = 0.5: T/T_max = 0.5·0.25 + 0.5·0.5 = 0.375 → T = 2.758050 N, ω = 900·sqrt(0.375)
    w, t = rotor_steady_state(with_factor(AF, 0.5), 0.5)
    np.testing.assert_allclose(t, 2.758050, rtol=1e-9)
    np.testing.assert_allclose(w, 900.0 * math.sqrt(0.375), rtol=1e-9)


@pytest.mark.parametrize("f", [0.0, 0.5, 1.0])
def test_thrust_model_holds_its_ends(f):
    af = with_factor(AF, f)
    for cmd, w_ss in ((0.0, 0.0), (1.0, W_MAX)):
        x = airborne_state([w_ss] * 4)
        u = np.zeros(N_INPUT)
        u[IU_CMD], u[IU_EFF] = cmd, 1.0
        xdot, _, _, _ = evaluate(af, x, u)
        np.testing.assert_allclose(xdot[IX_ROTOR], 0.0, atol=1e-9)


def test_default_factor_keeps_the_speed_linear_in_the_command_bit_for_bit():
    """f = 1 builds the original expression: ω̇ = (c·ω_max − ω)/τ to the last bit."""
    rng = np.random.default_rng(5)
    fn = derivative_function(AF)
    tau = AF.rotor.time_constant_s
    for _ in range(50):
        cmd = rng.uniform(0.0, 1.0, 4)
        w = rng.uniform(0.0, W_MAX, 4)
        x = airborne_state(w)
        u = np.zeros(N_INPUT)
        u[IU_CMD], u[IU_EFF] = cmd, 1.0
        got = np.asarray(fn(x, u)[0]).ravel()[IX_ROTOR]
        assert got.tolist() == ((cmd * W_MAX - w) / tau).tolist()


def test_compiled_step_matches_the_interpreted_one_with_a_linear_thrust_model():
    af = load_airframe("quad_x_linear")
    fast, slow = Stepper(af, 0.004, 4), Stepper(af, 0.004, 4, compiled=False)
    assert fast.compiled and not slow.compiled
    rng = np.random.default_rng(4)
    x0 = airborne_state([700.0] * 4)
    for s in (fast, slow):
        s.x[:] = x0
    for _ in range(500):
        u = np.zeros(N_INPUT)
        u[IU_CMD] = rng.uniform(0.0, 1.0, 4)
        u[IU_EFF] = 1.0
        for s in (fast, slow):
            s.u[:] = u
            s.step()
    np.testing.assert_allclose(fast.x, slow.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.specific_force_frd, slow.specific_force_frd, atol=1e-9)
