"""Mixer signs against PX4 quad-X order and saturation priorities, hand-worked for quad_x_450.

PX4 quad-X (airframe 4001): motor 1 front-right CCW, 2 rear-left CCW, 3 front-left CW,
4 rear-right CW; arms at |x| = |y| = 0.159 m, d/b = 1.45e-7 / 9.08e-6 = 0.0159692 m,
T_max = 9.08e-6 · 900² = 7.3548 N per rotor.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.control.mixer import Mixer, MixerParams, effectiveness_matrix
from quadsitl.airframe import GRAVITY_MPS2 as G

T_MAX = 9.08e-6 * 900.0 ** 2
ARM = 0.159
K = 1.45e-7 / 9.08e-6
HOVER_N = 1.5 * G
M1, M2, M3, M4 = range(4)


@pytest.fixture
def mixer(airframe):
    return Mixer(airframe)


def deltas(st):
    return np.asarray(st.rotor_thrust_n) - HOVER_N / 4


def test_airframe_is_px4_quad_x(airframe):
    placements = [(r.x_m > 0, r.y_m > 0, r.spin) for r in airframe.rotors]
    assert placements == [(True, True, "ccw"), (False, False, "ccw"),
                          (True, False, "cw"), (False, True, "cw")]


def test_pure_thrust_is_equal_on_all_rotors(mixer):
    st = mixer.update(HOVER_N, (0.0, 0.0, 0.0))
    assert st.rotor_thrust_n == pytest.approx([HOVER_N / 4] * 4)
    # 3.67749 N of 7.3548 N → sqrt(0.5) = 0.70711
    assert st.motor_cmd == pytest.approx([math.sqrt(HOVER_N / 4 / T_MAX)] * 4)
    assert st.motor_cmd[0] == pytest.approx(0.70711, abs=1e-5)


def test_positive_roll_raises_left_motors_2_and_3(mixer):
    st = mixer.update(HOVER_N, (0.1, 0.0, 0.0))
    d = 0.1 / (4 * ARM)   # 0.157233 N
    assert deltas(st) == pytest.approx([-d, +d, +d, -d])
    assert st.torque_frd_nm == pytest.approx((0.1, 0.0, 0.0), abs=1e-12)


def test_positive_pitch_raises_front_motors_1_and_3(mixer):
    st = mixer.update(HOVER_N, (0.0, 0.1, 0.0))
    d = 0.1 / (4 * ARM)
    assert deltas(st) == pytest.approx([+d, -d, +d, -d])


def test_positive_yaw_raises_ccw_motors_1_and_2(mixer):
    st = mixer.update(HOVER_N, (0.0, 0.0, 0.01))
    d = 0.01 / (4 * K)    # 0.156552 N
    assert d == pytest.approx(0.156552, abs=1e-6)
    assert deltas(st) == pytest.approx([+d, +d, -d, -d])
    assert st.torque_frd_nm == pytest.approx((0.0, 0.0, 0.01), abs=1e-12)


def test_allocation_inverts_the_effectiveness(airframe, mixer):
    b = effectiveness_matrix(airframe)
    assert b @ mixer.allocation == pytest.approx(np.eye(4))
    demand = (15.0, 0.05, -0.08, 0.02)
    st = mixer.update(demand[0], demand[1:])
    assert (st.thrust_n, *st.torque_frd_nm) == pytest.approx(demand)
    assert st.sat_pos == (False, False, False) and st.sat_neg == (False, False, False)
    assert not st.thrust_sat_hi and not st.thrust_sat_lo


def test_command_is_sqrt_of_thrust_fraction(mixer):
    st = mixer.update(4 * 0.25 * T_MAX, (0.0, 0.0, 0.0))
    assert st.motor_cmd == pytest.approx([0.5] * 4)
    assert mixer.thrust_to_command(T_MAX) == 1.0
    assert mixer.thrust_to_command(-1.0) == 0.0


def test_high_collective_with_big_roll_keeps_roll_and_drops_collective(mixer):
    # 7 N per rotor + roll 1 N·m (±1.57233 N): the left rotors would need 8.57 N > 7.3548 N
    st = mixer.update(28.0, (1.0, 0.0, 0.0))
    d = 1.0 / (4 * ARM)
    assert st.torque_frd_nm == pytest.approx((1.0, 0.0, 0.0), abs=1e-9)
    assert st.rotor_thrust_n == pytest.approx([T_MAX - 2 * d, T_MAX, T_MAX, T_MAX - 2 * d])
    # collective drops to 4·T_max − 4·d = 23.1299 N
    assert st.thrust_n == pytest.approx(4 * T_MAX - 4 * d)
    assert st.thrust_n == pytest.approx(23.1299, abs=1e-4)
    assert st.thrust_sat_hi
    assert st.sat_pos == (False, False, False) and st.sat_neg == (False, False, False)


def test_airmode_off_never_raises_thrust_so_low_collective_cuts_roll(airframe):
    mixer = Mixer(airframe, MixerParams(airmode=0))
    # 1 N per rotor and roll ±1.57233 N per rotor: the right rotors would go negative
    st = mixer.update(4.0, (1.0, 0.0, 0.0))
    assert st.thrust_n <= 4.0 + 1e-9
    assert 0.0 < st.torque_frd_nm[0] < 1.0
    assert st.sat_pos[0]
    # with roll/pitch airmode the collective is raised instead and the roll is delivered
    air = Mixer(airframe, MixerParams(airmode=1))
    st = air.update(4.0, (1.0, 0.0, 0.0))
    assert st.torque_frd_nm[0] == pytest.approx(1.0)
    # right rotors at 0, left at 2·1.57233 N: collective raised to 6.2893 N
    assert st.thrust_sat_lo and st.thrust_n == pytest.approx(4 * 1.0 / (4 * ARM))


def test_yaw_is_cut_first_to_keep_roll(mixer):
    # hover thrust, roll 1 N·m, yaw 0.5 N·m (would need ±7.8 N per rotor)
    st = mixer.update(HOVER_N, (1.0, 0.0, 0.5))
    assert st.torque_frd_nm[0] == pytest.approx(1.0, abs=1e-9)
    assert st.torque_frd_nm[1] == pytest.approx(0.0, abs=1e-9)
    assert 0.0 < st.torque_frd_nm[2] < 0.5
    assert st.sat_pos == (False, False, True)
    assert all(0.0 <= t <= T_MAX for t in st.rotor_thrust_n)
    # PX4's 15 % yaw headroom may cost a little collective, never roll
    assert 0.99 * HOVER_N <= st.thrust_n <= HOVER_N


def test_yaw_cut_at_high_collective_before_roll_and_pitch(mixer):
    st = mixer.update(26.0, (0.4, -0.4, -0.3))
    assert st.torque_frd_nm[:2] == pytest.approx((0.4, -0.4), abs=1e-9)
    assert -0.3 < st.torque_frd_nm[2] <= 0.0
    assert st.sat_neg[2] and not st.sat_neg[1] and not st.sat_pos[0]
    assert all(0.0 <= t <= T_MAX + 1e-12 for t in st.rotor_thrust_n)


def test_disarmed_gives_all_zeros(mixer):
    st = mixer.update(HOVER_N, (0.1, 0.1, 0.1), armed=False)
    assert st.motor_cmd == (0.0, 0.0, 0.0, 0.0) and not st.armed


@pytest.mark.parametrize("thrust, torque", [
    (math.nan, (0.0, 0.0, 0.0)), (HOVER_N, (0.0, math.inf, 0.0)), (-math.inf, (0.0, 0.0, 0.0)),
])
def test_non_finite_demand_gives_zeros_and_flag(mixer, thrust, torque):
    st = mixer.update(thrust, torque)
    assert st.motor_cmd == (0.0, 0.0, 0.0, 0.0)
    assert not st.valid


def test_commands_always_within_unit_interval(mixer):
    rng = np.random.default_rng(3)
    for _ in range(300):
        f = rng.uniform(-5.0, 40.0)
        tq = rng.normal(0.0, 1.0, 3) * np.array([2.0, 2.0, 0.5])
        st = mixer.update(f, tuple(tq))
        assert all(0.0 <= c <= 1.0 for c in st.motor_cmd)


# ---- a failed rotor -----------------------------------------------------------------------------
def test_failed_rotor_gets_nothing_and_the_rest_hold_thrust_roll_and_pitch_without_yaw(mixer):
    # Quad-X without motor 1 (front right): force and roll/pitch balance leave one solution,
    # T2 = 0 and T3 = T4 = F/2 — the two rotors opposite each other carry everything
    # (hand-worked from τx = 0.159·(T2 + T3 − T4), τy = 0.159·(−T2 + T3 − T4)).
    mixer.set_failed_rotor(0)
    st = mixer.update(12.0, (0.0, 0.0, 0.0))
    assert st.rotor_thrust_n == pytest.approx((0.0, 0.0, 6.0, 6.0), abs=1e-9)
    assert st.thrust_n == pytest.approx(12.0)
    assert st.torque_frd_nm[:2] == pytest.approx((0.0, 0.0), abs=1e-9)
    # Yaw is given up: its demand changes nothing, the uncompensated drag torque remains.
    yawing = mixer.update(12.0, (0.0, 0.0, 0.3))
    assert yawing.rotor_thrust_n == pytest.approx(st.rotor_thrust_n)
    assert yawing.torque_frd_nm[2] < 0.0          # two CW rotors: the body yaws CCW
    # Roll still works, through rotors 2 and 4: T2 + T3 − T4 = 0.1/0.159, −T2 + T3 − T4 = 0,
    # T2 + T3 + T4 = 12 → T2 = 0.3145, T3 = 6, T4 = 5.6855.
    rolled = mixer.update(12.0, (0.1, 0.0, 0.0))
    t2 = 0.1 / ARM / 2
    assert rolled.rotor_thrust_n == pytest.approx((0.0, t2, 6.0, 6.0 - t2), abs=1e-9)
    assert rolled.torque_frd_nm[:2] == pytest.approx((0.1, 0.0), abs=1e-9)


def test_all_rotors_again_after_the_failure_is_cleared(mixer):
    healthy = mixer.update(14.7, (0.01, -0.02, 0.005)).rotor_thrust_n
    mixer.set_failed_rotor(2)
    assert mixer.update(14.7, (0.01, -0.02, 0.005)).rotor_thrust_n[2] == 0.0
    mixer.set_failed_rotor(None)
    assert mixer.update(14.7, (0.01, -0.02, 0.005)).rotor_thrust_n == pytest.approx(healthy)


# ---- thrust model: THR_MDL_FAC ------------------------------------------------------------------
def test_thr_mdl_fac_is_declared_as_px4_with_default_one():
    from quadsitl.paramspec import param_table
    spec = param_table(MixerParams)["THR_MDL_FAC"]
    assert (spec.default, spec.min, spec.max, spec.field_name) == (1.0, 0.0, 1.0,
                                                                   "thrust_model_factor")
    assert MixerParams().thrust_model_factor == 1.0


def test_default_commands_are_bit_identical_to_sqrt_of_thrust_fraction(mixer):
    rng = np.random.default_rng(11)
    inv = 1.0 / T_MAX
    for _ in range(300):
        st = mixer.update(rng.uniform(-5.0, 40.0), tuple(rng.normal(0.0, 1.0, 3)))
        assert st.motor_cmd == tuple(math.sqrt(a * inv) for a in st.rotor_thrust_n)
        for a in st.rotor_thrust_n:
            t = a / T_MAX
            want = 0.0 if not t > 0.0 else (1.0 if t >= 1.0 else math.sqrt(t))
            assert mixer.thrust_to_command(a) == want


def test_linear_thrust_model_hover_command_is_the_thrust_fraction(airframe):
    mixer = Mixer(airframe, MixerParams(thrust_model_factor=0.0))
    st = mixer.update(HOVER_N, (0.0, 0.0, 0.0))
    # 3.67749 N of 7.3548 N → 0.500013, linear in thrust
    assert st.motor_cmd == pytest.approx([HOVER_N / 4 / T_MAX] * 4, rel=1e-15)
    assert st.motor_cmd[0] == pytest.approx(0.500013, abs=1e-6)
    assert mixer.thrust_to_command(0.5 * T_MAX) == pytest.approx(0.5, rel=1e-15)


def test_intermediate_thrust_model_hand_worked(airframe):
    # f = 0.5, T = 0.375·T_max: 0.5·c² + 0.5·c = 0.375 → c = 0.5
    mixer = Mixer(airframe, MixerParams(thrust_model_factor=0.5))
    assert mixer.thrust_to_command(0.375 * T_MAX) == pytest.approx(0.5, rel=1e-14)
    st = mixer.update(4 * 0.375 * T_MAX, (0.0, 0.0, 0.0))
    assert st.motor_cmd == pytest.approx([0.5] * 4, rel=1e-14)


@pytest.mark.parametrize("f", [0.0, 0.1, 0.35, 0.5, 0.8, 0.999, 1.0])
def test_thrust_model_inversion_round_trip(airframe, f):
    """thrust → command (mixer) → thrust (the simulator's model: T_max·(f·c² + (1−f)·c))."""
    mixer = Mixer(airframe, MixerParams(thrust_model_factor=f))
    for t in np.linspace(0.0, T_MAX, 41):
        c = mixer.thrust_to_command(t)
        assert 0.0 <= c <= 1.0
        assert T_MAX * (f * c * c + (1 - f) * c) == pytest.approx(t, rel=1e-12, abs=1e-15)
    rng = np.random.default_rng(7)
    for _ in range(200):
        st = mixer.update(rng.uniform(0.0, 30.0), tuple(rng.normal(0.0, 0.3, 3)))
        for c, a in zip(st.motor_cmd, st.rotor_thrust_n):
            assert 0.0 <= c <= 1.0
            assert T_MAX * (f * c * c + (1 - f) * c) == pytest.approx(a, rel=1e-12, abs=1e-15)
            assert c == pytest.approx(mixer.thrust_to_command(a), rel=1e-15, abs=1e-300)


def test_thrust_model_factor_can_change_in_flight(airframe):
    mixer = Mixer(airframe)
    q = mixer.update(HOVER_N, (0.0, 0.0, 0.0)).motor_cmd
    mixer.params = MixerParams(thrust_model_factor=0.0)
    lin = mixer.update(HOVER_N, (0.0, 0.0, 0.0)).motor_cmd
    assert q[0] == pytest.approx(0.707116, abs=1e-6) and lin[0] == pytest.approx(0.500013, abs=1e-6)
    mixer.params = MixerParams()
    assert mixer.update(HOVER_N, (0.0, 0.0, 0.0)).motor_cmd == q


def test_mixer_params_for_airframe_take_its_thrust_model():
    from quadsitl.airframe import hover_command, load_airframe
    assert MixerParams.for_airframe(load_airframe()) == MixerParams()
    lin = load_airframe("quad_x_linear")
    p = MixerParams.for_airframe(lin, airmode=1)
    assert (p.thrust_model_factor, p.airmode) == (0.0, 1)
    hover_n = lin.body.mass_kg * G
    cmd = Mixer(lin, p).update(hover_n, (0.0, 0.0, 0.0)).motor_cmd
    assert cmd == pytest.approx([hover_command(lin)] * 4, rel=1e-12)


def test_compiled_inner_loop_commands_follow_the_thrust_model(airframe):
    """The compiled kernel (inner_loop_kernel) computes sqrt(T/T_max); with THR_MDL_FAC ≠ 1 its
    adopted commands are the thrust model's, as the Python path's, sample by sample."""
    from autopilot.control import CascadeGains, CascadedPid, TrajectorySetpoint, VehicleState
    from tests.compiler_gate import require_c_compiler
    require_c_compiler()
    gains = CascadeGains(mixer=MixerParams(thrust_model_factor=0.0))
    python = CascadedPid(airframe, gains)
    kernel = CascadedPid(airframe, gains, compiled=True)
    assert kernel.compiled
    rng = np.random.default_rng(2)
    for _ in range(300):
        state = VehicleState(tuple(rng.normal(0, 1, 3)), tuple(rng.normal(0, 1, 3)),
                             (1.0, 0.0, 0.0, 0.0), tuple(rng.normal(0, 0.5, 3)))
        sp = TrajectorySetpoint(pos_ned_m=tuple(rng.normal(0, 2, 3)), yaw_rad=0.0)
        a = python.update(state, sp, 0.004)
        b = kernel.update(state, sp, 0.004)
        assert b.mixer is kernel.mixer.status()
        assert b.motor_cmd == pytest.approx(a.motor_cmd, rel=1e-9, abs=1e-12)
        for c, t in zip(b.motor_cmd, b.mixer.rotor_thrust_n):
            assert c == pytest.approx(t / T_MAX, rel=1e-12, abs=1e-15)   # linear, not sqrt
    assert kernel._kernel.runs > 250
