"""Closed-loop step responses of the tuned default gains against simple plants, per axis.

Position (x, y, z): PositionControl on a double integrator driven by the acceleration its thrust
vector produces (a = T_ned / m + g). Attitude (roll, pitch, yaw): AttitudeControl → RateControl →
torque = I·α → Mixer → motor commands → rigid body with first-order rotor lag τ = 0.03 s, at the
250 Hz IMU rate.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.control import (AttitudeControl, Mixer, PositionControl, RateControl)
from quadsitl.airframe import GRAVITY_MPS2 as G
from quadsitl.rotation import euler_from_quat, quat_from_euler

DT = 0.004
NAN3 = (math.nan, math.nan, math.nan)


def step_metrics(y: np.ndarray, target: float, band: float = 0.05):
    """(overshoot fraction, 90 % rise time, settling time into ±band·|target|)."""
    t = (np.arange(len(y)) + 1) * DT
    r = y / target
    outside = np.nonzero(np.abs(r - 1.0) > band)[0]
    settle = t[outside[-1]] if len(outside) else 0.0
    rise = t[np.argmax(r >= 0.9)]
    return r.max() - 1.0, rise, settle


def run_position(airframe, plant, sp, seconds, disturbance=(0.0, 0.0, 0.0)):
    pc = PositionControl(airframe)
    m = airframe.body.mass_kg
    log = []
    for _ in range(int(seconds / DT)):
        st = pc.update(plant.pos, plant.vel, sp, NAN3, NAN3, 0.0, 0.0, DT)
        acc = [st.thrust_sp_ned_n[i] / m + disturbance[i] for i in range(3)]
        acc[2] += G
        plant.step(acc, DT)
        log.append(list(plant.pos))
    return np.array(log)


@pytest.mark.parametrize("axis, step", [(0, 1.0), (1, -1.0)])
def test_horizontal_position_step_settles_with_small_overshoot(airframe, double_integrator,
                                                              axis, step):
    sp = [0.0, 0.0, 0.0]
    sp[axis] = step
    log = run_position(airframe, double_integrator(), sp, 8.0)
    overshoot, rise, settle = step_metrics(log[:, axis], step)
    assert overshoot < 0.10
    assert rise < 2.0
    assert settle < 4.0
    assert abs(log[-1, axis] - step) < 0.02
    assert np.abs(log[:, 1 - axis]).max() < 1e-9     # no cross-coupling
    assert np.abs(log[:, 2]).max() < 1e-9


@pytest.mark.parametrize("step", [-1.0, 1.0])
def test_vertical_position_step_settles_without_overshoot(airframe, double_integrator, step):
    log = run_position(airframe, double_integrator(), (0.0, 0.0, step), 6.0)
    overshoot, rise, settle = step_metrics(log[:, 2], step)
    assert overshoot < 0.03
    assert rise < 2.0
    assert settle < 3.0


def test_takeoff_to_5m_respects_climb_speed_limit(airframe, double_integrator):
    plant = double_integrator()
    log = run_position(airframe, plant, (0.0, 0.0, -5.0), 10.0)
    vz = np.diff(log[:, 2]) / DT
    assert -3.3 < vz.min() < -2.9                    # MPC_Z_VEL_MAX_UP 3 m/s, ≤ 10 % overshoot
    assert abs(log[-1, 2] + 5.0) < 0.02
    assert -log[:, 2].min() <= 5.0 * 1.03            # ≤ 3 % overshoot of the altitude


def test_constant_wind_force_is_integrated_out(airframe, double_integrator):
    # 5 m/s wind on 0.25 N/(m/s) drag: 1.25 N / 1.5 kg = 0.833 m/s², plus a vertical push
    log = run_position(airframe, double_integrator(), (0.0, 0.0, 0.0), 25.0,
                       disturbance=(0.833, -0.4, 0.5))
    assert np.abs(log[-1]).max() < 0.01
    assert np.abs(log[:, :2]).max() < 0.5


def run_attitude(airframe, plant, q_sp, seconds):
    att, rate, mix = AttitudeControl(), RateControl(), Mixer(airframe)
    inertia = airframe.inertia_diag_kgm2
    hover = airframe.body.mass_kg * G
    log = []
    for _ in range(int(seconds / DT)):
        a = att.update(plant.q, q_sp)
        ms = mix.status()
        r = rate.update(plant.w, a.rates_sp_frd_radps, DT, False, ms.sat_pos, ms.sat_neg)
        acc = r.ang_acc_sp_frd_radps2
        m = mix.update(hover, tuple(i * v for i, v in zip(inertia, acc)))
        plant.step(m.motor_cmd, DT)
        log.append(euler_from_quat(np.array(plant.q)))
    return np.array(log)


@pytest.mark.parametrize("axis, step, max_settle_s, final_tol", [
    (0, 0.2, 0.5, 0.01), (1, -0.2, 0.5, 0.01),
    # yaw: the rate integrator, wound during the deceleration, unwinds slowly (PI zero at
    # −I/P): within 5 % by 0.8 s, still 1.2 % short at 3 s
    (2, 0.5, 1.0, 0.02)])
def test_attitude_step_through_mixer_and_motor_lag(airframe, rigid_body, axis, step,
                                                   max_settle_s, final_tol):
    e = [0.0, 0.0, 0.0]
    e[axis] = step
    log = run_attitude(airframe, rigid_body(airframe), tuple(quat_from_euler(*e)), 3.0)
    overshoot, rise, settle = step_metrics(log[:, axis], step)
    assert overshoot < 0.10
    assert settle < max_settle_s
    assert abs(log[-1, axis] - step) < final_tol * abs(step)
    others = [i for i in range(3) if i != axis]
    assert np.abs(log[:, others]).max() < 0.02


def test_constant_disturbance_torque_is_rejected_by_rate_integrator(airframe, rigid_body):
    plant = rigid_body(airframe)
    plant.disturbance_nm = (0.1, -0.1, 0.02)
    log = run_attitude(airframe, plant, (1.0, 0.0, 0.0, 0.0), 8.0)
    assert np.abs(log[-1]).max() < 0.005
    assert np.abs(log[:, :2]).max() < 0.1


def test_rate_integrator_stops_growing_while_the_mixer_saturates(airframe):
    # Low collective (4 N) can give at most 0.159 m · 4 N = 0.636 N·m of roll; ask for far more
    # (P 20 · 3 rad/s · 0.018 kg·m² = 1.08 N·m) on a vehicle that cannot turn.
    rate, mix = RateControl(), Mixer(airframe)
    first = None
    for k in range(200):
        ms = mix.status()
        r = rate.update((0.0, 0.0, 0.0), (3.0, 0.0, 0.0), DT, False, ms.sat_pos, ms.sat_neg)
        m = mix.update(4.0, (0.018 * r.ang_acc_sp_frd_radps2[0], 0.0, 0.0))
        if k == 0:
            first = r.rate_int_frd_radps2[0]
    assert m.sat_pos[0]
    assert m.torque_frd_nm[0] == pytest.approx(0.159 * 4.0)
    # only the very first step (before any saturation report) integrated
    assert r.rate_int_frd_radps2[0] == pytest.approx(first)
    assert first < 0.3
