"""The whole cascade on a 6-DOF plant (rigid body + rotor lag + translation), noisy estimates."""
from __future__ import annotations

import math
import time
from dataclasses import fields

import numpy as np
import pytest

from autopilot.control import (AttitudeControlParams, CascadedPid, CascadeGains, CascadeParams,
                               MixerParams, PositionControlParams, RateControlParams,
                               TrajectorySetpoint, VehicleState)
from quadsitl.paramspec import from_mapping, param_table
from quadsitl.rotation import euler_from_quat

DT = 0.004
NAN = math.nan


def fly(cascade, plant, setpoint_at, seconds, rng=None, gyro_sigma=0.0, pos_sigma=0.0,
        pos_tau_s=1.0, vel_sigma=0.0, corrupt=None):
    """Run the loop at 250 Hz. Position estimate error: first-order coloured noise of standard
    deviation ``pos_sigma`` (an EKF's smoothed GPS error), velocity and gyro white noise."""
    rng = rng if rng is not None else np.random.default_rng(0)
    a = DT / pos_tau_s
    pos_err = np.zeros(3)
    log, cmds = [], []
    for k in range(int(seconds / DT)):
        t = k * DT
        pos_err += a * (-pos_err) + pos_sigma * math.sqrt(2 * a) * rng.standard_normal(3)
        state = VehicleState(tuple(np.asarray(plant.pos) + pos_err),
                             tuple(np.asarray(plant.vel) + vel_sigma * rng.standard_normal(3)),
                             tuple(plant.q),
                             tuple(np.asarray(plant.w) + gyro_sigma * rng.standard_normal(3)))
        sp = setpoint_at(t)
        if corrupt is not None:
            state, sp = corrupt(k, state, sp)
        st = cascade.update(state, sp, DT, landed=False)
        cmds.append(st.motor_cmd)
        plant.step(st.motor_cmd, DT)
        log.append((*plant.pos, *euler_from_quat(np.array(plant.q))))
    return np.array(log), np.array(cmds)


def test_hover_at_setpoint_commands_equal_hover_motors(airframe):
    c = CascadedPid(airframe)
    st = c.update(VehicleState((0, 0, -5), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0)),
                  TrajectorySetpoint(pos_ned_m=(0, 0, -5), yaw_rad=0.0), DT)
    # m·g / 4 of 7.3548 N per rotor: sqrt(14.709975 / 29.4192) = 0.707116
    assert st.motor_cmd == pytest.approx([0.707116] * 4, abs=1e-6)
    assert st.position.thrust_sp_n == pytest.approx(1.5 * 9.80665)
    assert st.torque_sp_frd_nm == pytest.approx((0.0, 0.0, 0.0))


def test_takeoff_to_5m_and_hold_within_0_3m_with_noisy_estimates(airframe, quadrotor):
    plant = quadrotor(airframe)
    c = CascadedPid(airframe)
    sp = TrajectorySetpoint(pos_ned_m=(0.0, 0.0, -5.0), yaw_rad=0.0)
    log, cmds = fly(c, plant, lambda t: sp, 40.0, gyro_sigma=0.003, pos_sigma=0.1,
                    vel_sigma=0.05)
    t = np.arange(len(log)) * DT
    z = -log[:, 2]
    assert t[np.argmax(z > 4.7)] < 4.0                       # up in under 4 s
    assert z.max() < 5.4
    hold = t >= 10.0                                         # 30 s hold
    err = np.linalg.norm(log[hold, :3] - np.array([0.0, 0.0, -5.0]), axis=1)
    assert err.max() < 0.3
    assert np.abs(log[hold, 3:5]).max() < math.radians(5.0)  # calm attitude
    assert np.isfinite(cmds).all()


def test_hold_within_0_5m_when_a_5mps_wind_sets_in(airframe, quadrotor):
    plant = quadrotor(airframe, pos=(0.0, 0.0, -5.0))
    c = CascadedPid(airframe)
    sp = TrajectorySetpoint(pos_ned_m=(0.0, 0.0, -5.0), yaw_rad=0.0)

    def setpoint_at(t):
        # 5 m/s wind on 0.25 N/(m/s) drag → 1.25 N on 1.5 kg, from t = 2 s, diagonal
        plant.disturbance_mps2 = (0.589, 0.589, 0.0) if t >= 2.0 else (0.0, 0.0, 0.0)
        return sp
    log, _ = fly(c, plant, setpoint_at, 20.0, gyro_sigma=0.003, pos_sigma=0.1, vel_sigma=0.05)
    err = np.linalg.norm(log[:, :3] - np.array([0.0, 0.0, -5.0]), axis=1)
    assert err.max() < 0.5
    assert err[-500:].max() < 0.3


def test_horizontal_step_with_yaw_setpoint(airframe, quadrotor):
    plant = quadrotor(airframe, pos=(0.0, 0.0, -5.0))
    c = CascadedPid(airframe)
    sp = TrajectorySetpoint(pos_ned_m=(2.0, -1.0, -5.0), yaw_rad=1.0)
    log, _ = fly(c, plant, lambda t: sp, 8.0)
    assert log[-1, :3] == pytest.approx((2.0, -1.0, -5.0), abs=0.05)
    assert log[-1, 5] == pytest.approx(1.0, abs=0.02)
    overshoot = max(log[:, 0].max() - 2.0, -1.0 - log[:, 1].min())
    assert overshoot < 0.2


def test_yaw_rate_only_setpoint_turns_at_that_rate(airframe, quadrotor):
    plant = quadrotor(airframe, pos=(0.0, 0.0, -5.0))
    c = CascadedPid(airframe)
    sp = TrajectorySetpoint(pos_ned_m=(0.0, 0.0, -5.0), yaw_rad=NAN, yaw_rate_radps=0.5)
    fly(c, plant, lambda t: sp, 2.0)
    assert plant.w[2] == pytest.approx(0.5, abs=0.03)


def test_decimated_position_loop_still_holds(airframe, quadrotor):
    plant = quadrotor(airframe, pos=(0.0, 0.0, -4.0))
    gains = CascadeGains(cascade=CascadeParams(pos_loop_div=5))
    c = CascadedPid(airframe, gains)
    sp = TrajectorySetpoint(pos_ned_m=(1.0, 0.0, -5.0), yaw_rad=0.0)
    ran = []
    for _ in range(7):
        st = c.update(VehicleState(plant.pos, plant.vel, plant.q, plant.w), sp, DT)
        ran.append(st.pos_ran)
    # At once after a reset (there is no position output yet), then every 5th call.
    assert ran == [True, False, False, False, False, True, False]
    log, _ = fly(c, plant, lambda t: sp, 10.0)
    assert log[-1, :3] == pytest.approx((1.0, 0.0, -5.0), abs=0.05)


def test_nan_states_and_setpoints_never_reach_the_motors(airframe, quadrotor):
    plant = quadrotor(airframe, pos=(0.0, 0.0, -5.0))
    c = CascadedPid(airframe)
    rng = np.random.default_rng(7)
    good = TrajectorySetpoint(pos_ned_m=(0.0, 0.0, -5.0), yaw_rad=0.0)

    def corrupt(k, state, sp):
        if k >= 1500:                       # last 2 s clean: must recover
            return state, sp
        bad = [NAN, math.inf, -math.inf][k % 3]
        field = rng.integers(0, 9)

        def vec(v, i):
            return tuple(bad if j == i else x for j, x in enumerate(v))

        i = int(rng.integers(0, 3))
        if field == 0:
            state = VehicleState(vec(state.pos_ned_m, i), state.vel_ned_mps, state.q_wxyz,
                                 state.rates_frd_radps)
        elif field == 1:
            state = VehicleState(state.pos_ned_m, vec(state.vel_ned_mps, i), state.q_wxyz,
                                 state.rates_frd_radps)
        elif field == 2:
            state = VehicleState(state.pos_ned_m, state.vel_ned_mps, vec(state.q_wxyz, i),
                                 state.rates_frd_radps)
        elif field == 3:
            state = VehicleState(state.pos_ned_m, state.vel_ned_mps, state.q_wxyz,
                                 vec(state.rates_frd_radps, i))
        elif field == 4:
            sp = TrajectorySetpoint(pos_ned_m=vec(sp.pos_ned_m, i), yaw_rad=sp.yaw_rad)
        elif field == 5:
            sp = TrajectorySetpoint(pos_ned_m=sp.pos_ned_m, vel_ned_mps=(bad, bad, bad),
                                    acc_ned_mps2=vec((0.0, 0.0, 0.0), i), yaw_rad=bad)
        elif field == 6:
            sp = TrajectorySetpoint()       # nothing controlled at all
        elif field == 7:
            state = VehicleState((NAN,) * 3, (NAN,) * 3, (NAN,) * 4, (NAN,) * 3)
        return state, sp

    # corrupt one sample in 4 so the vehicle stays flyable
    log, cmds = fly(c, plant, lambda t: good, 8.0,
                    corrupt=lambda k, s, p: corrupt(k, s, p) if k % 4 == 0 else (s, p))
    assert np.isfinite(cmds).all()
    assert ((cmds >= 0.0) & (cmds <= 1.0)).all()
    assert np.isfinite(log).all()
    assert np.linalg.norm(log[-1, :3] - np.array([0.0, 0.0, -5.0])) < 0.5


def test_fully_non_finite_inputs_give_finite_commands_every_time(airframe):
    c = CascadedPid(airframe)
    state = VehicleState((NAN,) * 3, (NAN,) * 3, (NAN,) * 4, (NAN,) * 3)
    position_runs = 0
    for _ in range(20):
        st = c.update(state, TrajectorySetpoint(), NAN)
        assert all(math.isfinite(v) and 0.0 <= v <= 1.0 for v in st.motor_cmd)
        assert not st.attitude.valid and not st.rate.valid
        if st.pos_ran:  # the first call, then every QS_POS_LOOP_DIV-th
            position_runs += 1
            assert not st.position.valid
    assert position_runs == len(range(0, 20, c.params.pos_loop_div))


def test_disarmed_gives_zeros_and_clears_integrators(airframe):
    c = CascadedPid(airframe)
    state = VehicleState((0, 0, 0), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0))
    sp = TrajectorySetpoint(pos_ned_m=(1.0, 1.0, -1.0), yaw_rad=0.5)
    for _ in range(50):
        c.update(state, sp, DT)
    assert any(v != 0 for v in c.status().position.vel_int_ned_mps2)
    st = c.update(state, sp, DT, armed=False)
    assert st.motor_cmd == (0.0, 0.0, 0.0, 0.0)
    assert st.rate.rate_int_frd_radps2 == (0.0, 0.0, 0.0)
    # The position loop's own integrator at its next run (every QS_POS_LOOP_DIV samples).
    for _ in range(c.params.pos_loop_div):
        if st.pos_ran:
            break
        st = c.update(state, sp, DT, armed=False)
    assert st.pos_ran and st.position.vel_int_ned_mps2 == (0.0, 0.0, 0.0)


def test_landed_holds_every_integrator_at_zero(airframe):
    c = CascadedPid(airframe)
    state = VehicleState((0, 0, 0), (0, 0, 0), (1, 0, 0, 0), (0.1, -0.1, 0.1))
    sp = TrajectorySetpoint(pos_ned_m=(0.0, 0.0, -5.0), yaw_rad=1.0)
    for _ in range(50):
        st = c.update(state, sp, DT, landed=True)
        assert st.position.vel_int_ned_mps2 == (0.0, 0.0, 0.0)
        assert st.rate.rate_int_frd_radps2 == (0.0, 0.0, 0.0)


def test_status_carries_every_intermediate_setpoint(airframe):
    c = CascadedPid(airframe)
    st = c.update(VehicleState((0, 0, -5), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0)),
                  TrajectorySetpoint(pos_ned_m=(1.0, 0.0, -5.0), yaw_rad=0.0), DT)
    assert st.position.vel_sp_ned_mps[0] == pytest.approx(1.0)      # MPC_XY_P = 1
    assert st.position.acc_sp_ned_mps2[0] > 0.0
    assert st.attitude.rates_sp_frd_radps[1] < 0.0                  # nose down to go north
    assert st.rate.ang_acc_sp_frd_radps2[1] < 0.0
    assert st.torque_sp_frd_nm[1] == pytest.approx(0.018 * st.rate.ang_acc_sp_frd_radps2[1])
    assert st.mixer.rotor_thrust_n[0] < st.mixer.rotor_thrust_n[1]  # front-right < rear-left


def test_parameters_are_declared_with_unique_px4_names():
    names = {}
    for cls in (PositionControlParams, AttitudeControlParams, RateControlParams, MixerParams,
                CascadeParams):
        table = param_table(cls)
        assert len(table) == len(fields(cls))          # every field is a declared parameter
        for n in table:
            assert n not in names
            names[n] = cls
    for px4 in ("MPC_XY_P", "MPC_Z_P", "MPC_XY_VEL_P_ACC", "MPC_XY_VEL_I_ACC",
                "MPC_XY_VEL_D_ACC", "MPC_Z_VEL_P_ACC", "MPC_Z_VEL_I_ACC", "MPC_Z_VEL_D_ACC",
                "MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN", "MPC_ACC_HOR_MAX",
                "MPC_TILTMAX_AIR", "MPC_THR_HOVER", "MPC_THR_MIN", "MPC_THR_MAX", "MC_ROLL_P",
                "MC_PITCH_P", "MC_YAW_P", "MC_YAW_WEIGHT", "MC_ROLLRATE_MAX",
                "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX", "MC_ROLLRATE_P", "MC_ROLLRATE_I",
                "MC_ROLLRATE_D", "MC_ROLLRATE_K", "MC_RR_INT_LIM", "MC_PITCHRATE_P",
                "MC_PR_INT_LIM", "MC_YAWRATE_P", "MC_YR_INT_LIM", "MC_AIRMODE"):
        assert px4 in names
    p = from_mapping(RateControlParams, {"MC_ROLLRATE_P": 15.0})
    assert p.rollrate_p == 15.0


def test_parameters_can_change_in_flight_without_reset(airframe):
    c = CascadedPid(airframe)
    state = VehicleState((0, 0, 0), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0))
    sp = TrajectorySetpoint(pos_ned_m=(1.0, 0.0, 0.0), yaw_rad=0.0)
    for _ in range(10):
        c.update(state, sp, DT)
    integ = c.status().position.vel_int_ned_mps2
    c.position.params = PositionControlParams.for_airframe(airframe, xy_p=0.5)
    st = c.update(state, sp, DT)
    for _ in range(c.params.pos_loop_div):    # the position loop's next run takes the gain
        if st.pos_ran:
            break
        st = c.update(state, sp, DT)
    assert st.pos_ran and st.position.vel_sp_ned_mps[0] == pytest.approx(0.5)
    assert st.position.vel_int_ned_mps2[0] > integ[0]


def _reference_work(n: int = 400) -> float:
    """A fixed amount of plain-Python float arithmetic: this host's speed, in the same
    interpreter and under the same load as the cascade timed beside it."""
    acc, x = 0.0, 0.5
    for _ in range(n):
        x = x * 0.999 + 0.001
        acc += x * x
    return acc


def test_cascade_update_costs_less_than_three_units_of_this_hosts_python_work():
    # Wall time, so compared with the host itself, not with a figure from one machine (hosts
    # differ 5×): each cascade update is timed next to a fixed reference workload, samples
    # interleaved so both see the same load, medians compared. Measured 1.50–1.60 reference
    # units (≈ 40 µs against 26 µs here, under a load of 14 on 2 cores); 3 fails only on a
    # clear regression (2×). The absolute speed (20× real time at 250 Hz needs < 200 µs for
    # everything) is what ``python bench/cascade_cost.py`` measures.
    from bench.cascade_cost import _inputs
    n = 2000
    c = CascadedPid()
    states, sps = _inputs(n, numpy_inputs=False)
    for s, sp in zip(states[:300], sps[:300]):      # warm-up
        c.update(s, sp, DT)
    c.reset()
    clock = time.perf_counter_ns
    upd = c.update
    cascade_ns, reference_ns = np.empty(n), np.empty(n)
    for i in range(n):
        t0 = clock()
        upd(states[i], sps[i], DT)
        t1 = clock()
        _reference_work()
        t2 = clock()
        cascade_ns[i], reference_ns[i] = t1 - t0, t2 - t1
    ratio = float(np.median(cascade_ns) / np.median(reference_ns))
    assert ratio < 3.0, (ratio, np.median(cascade_ns) / 1e3, np.median(reference_ns) / 1e3)
