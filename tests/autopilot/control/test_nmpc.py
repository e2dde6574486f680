"""NMPC (the NMPC chapter): the 12-state model against the simulator's physics, the solver's bounds
and blocking, a 1 m step on the simulator's dynamics, and the watchdog falling back to the PID."""
from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
import pytest

from autopilot.control.cascade import TrajectorySetpoint
from autopilot.control.nmpc import (ACTIVE_NMPC, ACTIVE_PID, NmpcCascade, NmpcParams,
                                    NmpcSolver, nmpc_model, state_from_vehicle)
from quadsitl.airframe import GRAVITY_MPS2
from quadsitl.rotation import quat_from_euler
from simulator.dynamics import IU_CMD, IU_EFF, N_INPUT, N_STATE, derivative_function
from tests.autopilot.control.sim_plant import AF, DT, fly, hover_at, new_stepper, state_of

T_HOVER = AF.body.mass_kg * GRAVITY_MPS2 / 4


def test_model_is_at_rest_at_hover_thrust():
    f = nmpc_model(AF)
    x = np.zeros(12)
    x[8] = 0.7                                        # any heading
    assert np.abs(np.asarray(f(x, [T_HOVER] * 4))).max() < 1e-12


def test_model_matches_the_simulator_physics_off_hover():
    # tilted, moving and turning, unequal rotor thrusts with zero net rotor momentum
    eul = (0.2, -0.15, 0.6)
    rates = np.array([0.3, -0.2, 0.1])
    vel = np.array([1.0, -0.5, 0.3])
    t = np.array([3.0, 4.0, 4.5, 2.5])                # ccw 1, 2 and cw 3, 4: 7 N each pair
    omega = np.sqrt(t / AF.rotor.thrust_coeff_nprs2)
    x_sim = np.zeros(N_STATE)
    x_sim[0:3] = (1.0, 2.0, -20.0)
    x_sim[3:6] = vel
    x_sim[6:10] = quat_from_euler(*eul)
    x_sim[10:13] = rates
    x_sim[13:17] = omega
    u_sim = np.zeros(N_INPUT)
    u_sim[IU_CMD] = omega / AF.rotor.max_speed_radps    # rotors at their commanded speed
    u_sim[IU_EFF] = 1.0
    xdot_sim = np.asarray(derivative_function(AF)(x_sim, u_sim)[0]).ravel()
    x = np.concatenate([x_sim[0:6], eul, rates])
    xdot = np.asarray(nmpc_model(AF)(x, t)).ravel()
    assert xdot[0:6] == pytest.approx(xdot_sim[0:6], abs=1e-9)       # velocity, acceleration
    # rotor gyroscopic torque ω × h_r is left out of the NMPC model; here Σ(−s·ω) differs from
    # zero only through the unequal speeds within each pair
    assert xdot[9:12] == pytest.approx(xdot_sim[10:13], abs=0.05)
    h = AF.rotor.inertia_kgm2 * (-omega[0] - omega[1] + omega[2] + omega[3])
    gyro = -np.cross(rates, [0.0, 0.0, h]) / np.array(AF.inertia_diag_kgm2)
    assert xdot[9:12] + gyro == pytest.approx(xdot_sim[10:13], abs=1e-9)


def test_six_state_cost_drops_velocities_and_rates():
    w = NmpcSolver(AF, NmpcParams(states=6)).weights
    assert w[3:6].tolist() == [0.0] * 3 and w[9:12].tolist() == [0.0] * 3
    assert (w[0:3] > 0).all() and (w[6:9] > 0).all()


def test_plan_is_blocked_after_the_control_horizon_and_within_bounds():
    p = NmpcParams()
    s = NmpcSolver(AF, p, clock=time.perf_counter)
    x0 = np.zeros(12)
    ref = np.zeros(12)
    ref[0] = 1.0
    u_prev = np.full(4, T_HOVER)
    res = s.solve(x0, ref, u_prev)
    assert res.ok and res.plan_n.shape == (2, 4)
    d = p.dthrust_max_nps * p.ts_s
    assert np.abs(res.plan_n[0] - u_prev).max() <= d + 1e-9
    assert np.abs(res.plan_n[1] - res.plan_n[0]).max() <= d + 1e-9
    assert (res.plan_n >= 0.0).all() and (res.plan_n <= AF.max_rotor_thrust_n + 1e-9).all()
    # to fly +x (north) it pitches nose down: rear rotors (2, 4) above the front ones (1, 3)
    u0 = res.u0_n
    assert u0[1] + u0[3] > u0[0] + u0[2]
    assert res.solve_time_s > 0.0 and res.iterations >= 1


def test_a_large_error_drives_the_rate_bound():
    p = NmpcParams(dthrust_max_nps=10.0)
    res = NmpcSolver(AF, p).solve(np.zeros(12), np.array([0, 0, -5.0] + [0.0] * 9),
                                  np.full(4, T_HOVER))
    # 5 m up: every rotor climbs by the full 10 N/s · 0.04 s = 0.4 N in the first sample
    assert res.u0_n == pytest.approx(np.full(4, T_HOVER + 0.4), abs=1e-6)


@pytest.fixture(scope="module")
def stepper():
    return new_stepper()


def test_nmpc_flies_a_1m_step_on_the_simulator(stepper):
    hover_at(stepper)
    # judged on control, not CPU load (the solves timed all the same)
    c = NmpcCascade(AF, NmpcParams(budget_ms=1000.0), clock=time.perf_counter)
    log, sts = fly(stepper, c, TrajectorySetpoint(pos_ned_m=(1.0, 0.0, -10.0), yaw_rad=0.0), 5.0)
    assert all(st.active == ACTIVE_NMPC and not st.fallback for st in sts)
    assert abs(log[-1, 0] - 1.0) < 0.03
    assert log[:, 0].max() < 1.1                          # overshoot < 10 %
    assert np.abs(log[:, 2] + 10.0).max() < 0.1           # altitude held
    assert np.abs(log[:, 1]).max() < 0.01
    solves = [st for st in sts if st.nmpc_ran]
    assert len(solves) == pytest.approx(5.0 / 0.04, abs=1)  # one solve per 0.04 s
    assert all(st.solve_ok and st.solve_time_s > 0.0 for st in solves)
    # commands held between solves
    held = [sts[i].motor_cmd == sts[i - 1].motor_cmd for i in range(1, len(sts))
            if not sts[i].nmpc_ran]
    assert all(held)


class FakeClock:
    def __init__(self, step_s):
        self.t, self.step_s = 0.0, step_s

    def __call__(self):
        self.t += self.step_s
        return self.t


def test_watchdog_falls_back_to_the_pid_when_a_solve_exceeds_the_budget(stepper):
    hover_at(stepper)
    c = NmpcCascade(AF, NmpcParams(budget_ms=10.0), clock=FakeClock(0.02))   # 20 ms solves
    sp = TrajectorySetpoint(pos_ned_m=(0.0, 0.0, -10.0), yaw_rad=0.0)
    log, sts = fly(stepper, c, sp, 2.0)
    first = sts[0]
    assert first.fallback and first.active == ACTIVE_PID and first.nmpc_ran
    assert first.solve_time_s == pytest.approx(0.02)
    assert first.message == "NMPC fallback: solve 20.0 ms > 10.0 ms budget"
    assert c.take_events() == [first.message] and c.take_events() == []
    assert all(st.active == ACTIVE_PID and st.cascade is not None
               and st.pid_reason == "fallback" for st in sts[1:])
    assert all(st.message is None for st in sts[1:])
    assert np.abs(log - (0.0, 0.0, -10.0)).max() < 0.05   # the PID keeps it hovering


def test_a_tiny_budget_trips_the_watchdog_with_the_real_clock(stepper):
    hover_at(stepper)
    c = NmpcCascade(AF, NmpcParams(budget_ms=0.0), clock=time.perf_counter)
    st = c.update(state_of(stepper), TrajectorySetpoint(pos_ned_m=(0.0, 0.0, -10.0)), DT)
    assert st.fallback and st.message.startswith("NMPC fallback: solve")


def test_without_a_clock_no_solve_is_over_budget_and_its_time_is_unknown(stepper):
    """The watchdog's clock is its owner's: none given, only a failed solve hands over."""
    hover_at(stepper)
    c = NmpcCascade(AF, NmpcParams(budget_ms=0.0))
    st = c.update(state_of(stepper), TrajectorySetpoint(pos_ned_m=(0.0, 0.0, -10.0)), DT)
    assert st.nmpc_ran and st.solve_ok and not st.fallback and math.isnan(st.solve_time_s)


def test_a_failed_solve_trips_the_watchdog(stepper):
    hover_at(stepper)
    c = NmpcCascade(AF, NmpcParams(budget_ms=1000.0))
    bad = replace(state_of(stepper), pos_ned_m=(math.nan, 0.0, -10.0))
    st = c.update(bad, TrajectorySetpoint(pos_ned_m=(0.0, 0.0, -10.0)), DT)
    assert st.fallback and not st.solve_ok
    assert st.message == "NMPC fallback: non-finite state or reference"


def test_nmpc_is_retried_after_the_retry_time(stepper):
    hover_at(stepper)
    clock = FakeClock(0.02)
    c = NmpcCascade(AF, NmpcParams(budget_ms=10.0, retry_s=0.2), clock=clock)
    sp = TrajectorySetpoint(pos_ned_m=(0.0, 0.0, -10.0), yaw_rad=0.0)
    fly(stepper, c, sp, 0.1)
    assert c.fallback
    clock.step_s = 0.001                                  # solves are fast again
    _, sts = fly(stepper, c, sp, 0.2)
    assert not c.fallback and sts[-1].active == ACTIVE_NMPC
    assert c.take_events()[-1] == "NMPC resumed"


def test_on_the_ground_the_pid_flies_and_disarming_clears_the_fallback(stepper):
    hover_at(stepper)
    c = NmpcCascade(AF, NmpcParams(budget_ms=0.0), clock=time.perf_counter)
    sp = TrajectorySetpoint(pos_ned_m=(0.0, 0.0, -10.0))
    st = c.update(state_of(stepper), sp, DT, landed=True)
    assert st.active == ACTIVE_PID and not st.fallback and not st.nmpc_ran
    assert st.pid_reason == "ground"
    assert c.update(state_of(stepper), sp, DT).fallback          # airborne: solve, too slow
    st = c.update(state_of(stepper), sp, DT, armed=False)
    assert not st.fallback and st.motor_cmd == (0.0,) * 4


def test_the_pid_flies_the_final_descent_of_a_landing(stepper):
    hover_at(stepper, z=-2.0)
    c = NmpcCascade(AF, NmpcParams(budget_ms=1000.0))
    hold = TrajectorySetpoint(pos_ned_m=(0.0, 0.0, -2.0), yaw_rad=0.0)
    land = TrajectorySetpoint(pos_ned_m=(0.0, 0.0, math.nan),
                              vel_ned_mps=(math.nan, math.nan, 0.5), yaw_rad=0.0)
    assert c.update(state_of(stepper), hold, DT).active == ACTIVE_NMPC
    st = c.update(state_of(stepper), land, DT)
    assert st.active == ACTIVE_PID and st.pid_reason == "landing" and not st.fallback
    off = NmpcCascade(AF, NmpcParams(budget_ms=1000.0, pid_landing=0))
    assert off.update(state_of(stepper), land, DT).active == ACTIVE_NMPC


def test_state_vector_uses_321_euler_angles():
    q = quat_from_euler(0.1, -0.2, 2.5)
    x = state_from_vehicle((1, 2, 3), (4, 5, 6), q, (7, 8, 9))
    assert x == pytest.approx([1, 2, 3, 4, 5, 6, 0.1, -0.2, 2.5, 7, 8, 9])


def test_the_reference_preview_tracks_a_circle_without_lag():
    # r = 5 m at 0.5 rad/s (2.5 m/s, the NMPC chapter's circle), the setpoint carrying its velocity
    # and acceleration as a trajectory does. The preview extrapolates them over the horizon; a
    # reference held constant over it trailed the circle by 0.57 s (≈ 1.4 m) in SITL.
    r, w = 5.0, 0.5

    def sp_at(t):
        c, s = math.cos(w * t), math.sin(w * t)
        return TrajectorySetpoint(pos_ned_m=(r * c, r * s, -10.0),
                                  vel_ned_mps=(-r * w * s, r * w * c, 0.0),
                                  acc_ned_mps2=(-r * w * w * c, -r * w * w * s, 0.0), yaw_rad=0.0)
    s = new_stepper()
    hover_at(s)
    s.x[0] = r
    c = NmpcCascade(AF, NmpcParams(budget_ms=1000.0))
    errs = []
    for k in range(int(8.0 / DT)):
        sp = sp_at(k * DT)
        st = c.update(state_of(s), sp, DT)
        s.u[0:4] = st.motor_cmd
        s.step()
        if k * DT > 4.0:                                  # after the start transient
            errs.append(math.dist(s.x[0:3], sp.pos_ned_m))
    assert st.active == ACTIVE_NMPC
    assert math.sqrt(np.mean(np.square(errs))) < 0.1
