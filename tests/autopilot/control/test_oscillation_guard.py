"""The oscillation guard: P and D come down on a rate loop that rings, not on manoeuvres; and a
450-configured cascade holds a 250-class frame (6.8× the roll, 9.5× the yaw authority per
inertia) on the simulator's rigid body, where it rings without the guard."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from autopilot.control.cascade import CascadedPid, CascadeGains, TrajectorySetpoint
from autopilot.control.oscillation_guard import (OscillationGuard, OscillationGuardParams,
                                                 max_angular_acceleration_radps2)
from quadsitl.airframe import load_airframe
from simulator.dynamics import Stepper
from tests.autopilot.control.sim_plant import DT, state_of

MAX = (130.0, 130.0, 7.3)     # quad_x_450, hand-worked below


def test_largest_angular_acceleration_of_the_450():
    # roll: 7.3548 N × (4 × 0.159 m) / 2 / 0.018 kg·m²; yaw: 1.45e-7 × 900² × 2 / 0.032
    roll, pitch, yaw = max_angular_acceleration_radps2(load_airframe("quad_x_450"))
    assert roll == pytest.approx(7.3548 * 0.636 / 2 / 0.018, rel=1e-4)
    assert pitch == pytest.approx(roll)
    assert yaw == pytest.approx(1.45e-7 * 810000 * 2 / 0.032, rel=1e-6)


def test_a_loop_ringing_at_the_sample_rate_loses_its_gain_down_to_the_floor():
    g = OscillationGuard(MAX)
    for k in range(int(2.0 / DT)):                 # ±10 rad/s² in yaw: 1.4 × the axis limit
        g.update((0.0, 0.0, 10.0 if k % 2 else -10.0), DT, True)
    assert g.scales[0] == 1.0 and g.scales[1] == 1.0
    assert g.scales[2] == pytest.approx(0.05, abs=0.02)


def test_a_manoeuvre_step_or_a_slow_swing_keeps_the_gains():
    g = OscillationGuard(MAX)
    for k in range(int(3.0 / DT)):
        t = k * DT
        yaw = 7.0 if t > 0.5 else 0.0                       # a saturating yaw step
        roll = 60.0 * math.sin(2 * math.pi * 2.0 * t)       # a 2 Hz swing at half the limit
        g.update((roll, 0.0, yaw), DT, True)
    assert g.scales == (1.0, 1.0, 1.0)


def test_the_gain_recovers_once_quiet_to_below_where_it_rang_and_never_on_the_ground():
    g = OscillationGuard(MAX, OscillationGuardParams(recover_s=10.0))
    for k in range(int(2.0 / DT)):
        g.update((0.0, 0.0, 10.0 if k % 2 else -10.0), DT, True)
    low = g.scales[2]
    for _ in range(int(1.0 / DT)):
        assert not g.update((0.0, 0.0, 10.0), DT, False)     # landed: held
    g.frozen = True
    for k in range(int(1.0 / DT)):
        assert not g.update((0.0, 0.0, 10.0 if k % 2 else -10.0), DT, True)
    g.frozen = False
    for _ in range(int(10.0 / DT)):                          # one time constant of quiet
        g.update((0.0, 0.0, 0.0), DT, True)
    # towards 0.5 (the ceiling: half the full gain it first rang at)
    assert g.scales[2] == pytest.approx(0.5 - (0.5 - low) / math.e, abs=0.05)
    for _ in range(int(100.0 / DT)):
        g.update((0.0, 0.0, 0.0), DT, True)
    assert g.scales[2] == pytest.approx(0.5, abs=0.02)
    g.reset()
    assert g.scales == (1.0, 1.0, 1.0)


def hover_250(guard: OscillationGuardParams, seconds: float):
    """The 450's cascade on the 250's rigid body, holding (0, 0, −50): positions, commands."""
    af = load_airframe("quad_x_250")
    s = Stepper(af, DT, 4, compiled=False)
    s.x[:] = 0.0
    s.x[2], s.x[6] = -50.0, 1.0
    s.x[13:17] = af.hover_speed_radps
    s.u[:] = 0.0
    s.u[13:17] = 1.0
    c = CascadedPid(load_airframe("quad_x_450"), CascadeGains(oscillation=guard))
    c.position.set_hover_thrust(0.2269)    # as the hover thrust estimator learns it in flight
    c.position.reset()                     # (a fresh integrator: no thrust to carry over)
    sp = TrajectorySetpoint(pos_ned_m=(0.0, 0.0, -50.0), yaw_rad=0.0)
    pos, cmds = [], []
    for _ in range(int(seconds / DT)):
        st = c.update(state_of(s), sp, DT)
        s.u[0:4] = st.motor_cmd
        s.step()
        pos.append(s.x[0:3].copy())
        cmds.append(st.motor_cmd)
    return np.array(pos), np.array(cmds), c


def test_a_450_configured_cascade_holds_a_250_frame_with_the_guard_and_rings_without():
    off = replace(OscillationGuardParams(), amp_frac=0.0)
    _, cmds_off, _ = hover_250(off, 3.0)
    pos, cmds, c = hover_250(OscillationGuardParams(), 6.0)

    def ringing(cm):
        return float(np.abs(np.diff(cm[-250:], axis=0)).mean())

    # Without the guard the commands jump by tens of percent from one sample to the next…
    assert ringing(cmds_off) > 0.1, ringing(cmds_off)
    # … with it they settle, and the 250 holds its place.
    assert ringing(cmds) < 0.01, ringing(cmds)
    assert np.abs(pos[-500:] - (0.0, 0.0, -50.0)).max() < 0.1
    assert c.guard.scales[2] < 0.6         # the yaw axis (9.5× its authority) rang


def test_each_new_bout_of_ringing_lowers_the_ceiling_the_gain_returns_to():
    g = OscillationGuard(MAX, OscillationGuardParams(recover_s=1.0))

    def ring(seconds):
        for k in range(int(seconds / DT)):
            g.update((0.0, 0.0, 10.0 if k % 2 else -10.0), DT, True)

    def quiet(seconds):
        for _ in range(int(seconds / DT)):
            g.update((0.0, 0.0, 0.0), DT, True)
    ring(0.2)
    quiet(20.0)
    assert g.scales[2] == pytest.approx(0.5, abs=0.02)     # rang at 1.0
    ring(0.2)
    quiet(20.0)
    assert g.scales[2] == pytest.approx(0.25, abs=0.02)    # rang again at 0.5
