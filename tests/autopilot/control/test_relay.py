"""The relay probe (autopilot/control/relay.py) alone and in the cascade on the simulator's
dynamics: its limit cycle predicts the P gain at which the roll loop goes unstable."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from autopilot.control.attitude_control import AttitudeControlParams
from autopilot.control.cascade import CascadedPid, CascadeGains, TrajectorySetpoint
from autopilot.control.position_control import PositionControlParams
from autopilot.control.relay import Relay
from tests.autopilot.control.sim_plant import AF, DT, hover_at, new_stepper, state_of


def test_the_relay_switches_only_beyond_its_hysteresis():
    r = Relay()
    assert r.output(0.0, 2.0, 0.1) == 2.0            # starts on the + side
    assert r.output(-0.05, 2.0, 0.1) == 2.0          # inside the band: stays
    assert r.output(-0.11, 2.0, 0.1) == -2.0
    assert r.output(0.09, 2.0, 0.1) == -2.0
    assert r.output(0.2, 2.0, 0.1) == 2.0


def _fly(attitude=None, position=None, seconds=6.0, kick_roll_rate=0.0):
    s = new_stepper()
    hover_at(s)
    gains = CascadeGains(position=position or PositionControlParams.for_airframe(AF),
                         attitude=attitude or AttitudeControlParams())
    c = CascadedPid(AF, gains)
    sp = TrajectorySetpoint(pos_ned_m=(0.0, 0.0, -10.0), yaw_rad=0.0)
    t, roll, vz = [], [], []
    for k in range(int(seconds / DT)):
        if k == int(1.0 / DT):
            s.x[10] += kick_roll_rate
        st = c.update(state_of(s), sp, DT)
        s.u[0:4] = st.motor_cmd
        s.step()
        w, x, y, z = s.x[6:10]
        t.append(k * DT)
        roll.append(math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))
        vz.append(s.x[5])
    return np.array(t), np.array(roll), np.array(vz)


def _cycle(t, y):
    """(amplitude of a sinusoid with y's RMS, period from upward zero crossings)."""
    y = y - y.mean()
    up = np.nonzero(np.diff(np.sign(y)) > 0)[0]
    return math.sqrt(2.0) * float(y.std()), float(np.mean(np.diff(t[up])))


def test_the_roll_relay_finds_the_gain_at_which_the_roll_loop_goes_unstable():
    d = 0.5
    t, roll, _ = _fly(attitude=replace(AttitudeControlParams(), roll_relay_radps=d,
                                       relay_hyst_rad=0.001))
    late = t > 2.0
    a, tu = _cycle(t[late], roll[late])
    ku = 4 * d / (math.pi * a)
    assert 0.2 < tu < 0.5 and 15.0 < ku < 45.0      # beyond MC_ROLL_P's maximum of 12
    for scale, grows in ((0.75, False), (1.3, True)):
        t, roll, _ = _fly(attitude=replace(AttitudeControlParams(), roll_p=scale * ku),
                          seconds=5.0, kick_roll_rate=0.5)
        early = np.ptp(roll[(t > 1.1) & (t < 1.6)])
        late = np.ptp(roll[t > 4.0])
        assert (late > early) == grows, (scale, early, late)


def test_the_vertical_velocity_relay_makes_a_limit_cycle_and_off_flies_the_p_term():
    on = replace(PositionControlParams.for_airframe(AF), z_relay_mps2=2.0,
                 z_relay_hyst_mps=0.005)
    t, _, vz = _fly(position=on, seconds=4.0)
    a, tu = _cycle(t[t > 2.0], vz[t > 2.0])
    assert 0.005 < a < 0.1 and 0.05 < tu < 0.3
    t, _, vz = _fly(seconds=4.0)
    assert np.ptp(vz[t > 2.0]) < 1e-3                 # no relay: still
