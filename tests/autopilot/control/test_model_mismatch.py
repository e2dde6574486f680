"""The DMC and the predictive-PID composite on a plant that is NOT their model.

The tests beside (test_dmc.py, test_composite.py) check the algorithms on LinearChannelPlant,
the very channel model the DMC predicts with, where an exact prediction and a zero offset hold
by construction. Here the plant is the simulator's full rigid body (simulator.dynamics, in
process, interpreted: no compiler needed) built from an airframe whose inertia and mass are
±20 % off what the controllers assume, and behind an unmodelled first-order motor lag of 10 ms
on top of the 30 ms rotor lag they do model — plus a constant disturbance torque for the
attitude channels (a thrust error is what the mass mismatch already is for altitude).

What the docs claim and what holds there (measured, then bounded with margin):
- dmc.py: the disturbance-acceleration correction (QS_DMC_CORR 2) makes the loop offset-free
  against constant input disturbances; the rate-only correction (1) leaves an offset. Both hold:
  the error left after 4–6 s is below 1.3e-4° / 1e-4 m with CORR 2, 0.48° / 0.14 m with CORR 1.
- composite.py: the DMC takes over once the PID brought the error inside the threshold (0.27°,
  0.27 m) and removes the PID's steady-state error. Holds; but a torque whose PID offset
  (τ/kp) exceeds 0.27° waits for the PID's slow integral (kp/ki = 10 s) before the DMC takes
  over: 0.02 N·m left 0.29° and the DMC took over at 2.3 s, 0.05 N·m at ≈ 9 s (measured), so
  the composite's attitude case uses 0.015 N·m (0.235°).
- Not claimed here, because it does not hold: an unmodelled lag of 20 ms or more. Measured
  on this plant, the DMC alone loses stability at 15–20 ms (0.8–1.2× inertia) and the composite
  oscillates at 20 ms and diverges at 30 ms; 10 ms is flown with the margins below.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from autopilot.control.cascade import AttitudeOverride, TrajectorySetpoint
from autopilot.control.composite import (BRANCH_MPC, BRANCH_PID, MODE_COMPOSITE, MODE_MPC,
                                         CompositeCascade, CompositeParams)
from autopilot.control.dmc import DmcParams
from quadsitl.airframe import GRAVITY_MPS2
from quadsitl.step_metrics import step_metrics
from simulator.dynamics import IU_CMD, IU_TORQUE, Stepper
from tests.autopilot.control.sim_plant import AF, DT, hover_at, state_of

LAG_S = 0.010          # the motor lag the controllers' models lack
Z0 = -200.0            # high above the ground: the plant's feet never touch it


def plant(k_inertia: float, k_mass: float) -> Stepper:
    """The simulator's dynamics for quad_x_450 with its inertia and mass scaled."""
    b = AF.body
    body = replace(b, mass_kg=b.mass_kg * k_mass,
                   inertia_xx_kgm2=b.inertia_xx_kgm2 * k_inertia,
                   inertia_yy_kgm2=b.inertia_yy_kgm2 * k_inertia,
                   inertia_zz_kgm2=b.inertia_zz_kgm2 * k_inertia)
    return Stepper(replace(AF, body=body), DT, 4, compiled=False)


def controller(mode: int, corr: int = 2) -> CompositeCascade:
    """The composite (or its DMC alone) built on the NOMINAL airframe."""
    return CompositeCascade(AF, replace(CompositeParams(), mode=mode),
                            replace(DmcParams(), corr=corr))


def fly(s: Stepper, c: CompositeCascade, sp: TrajectorySetpoint, seconds: float,
        override: AttitudeOverride | None = None, torque_nm=(0.0, 0.0, 0.0)):
    """Closed loop at 250 Hz through the lag; (states per tick, controller statuses)."""
    hover_at(s, Z0)
    s.u[IU_TORQUE] = torque_nm
    a = -math.expm1(-DT / LAG_S)
    cmd = np.array(s.u[IU_CMD])
    xs, sts = [], []
    for _ in range(int(round(seconds / DT))):
        if override is None:
            st = c.update(state_of(s), sp, DT)
        else:
            st = c.update(state_of(s), sp, DT, override=override)
        cmd += a * (np.asarray(st.motor_cmd) - cmd)
        s.u[IU_CMD] = cmd
        s.step()
        xs.append(s.x.copy())
        sts.append(st)
    return np.array(xs), sts


def roll_pitch_deg(xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w, x, y, z = xs[:, 6], xs[:, 7], xs[:, 8], xs[:, 9]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    return np.degrees(roll), np.degrees(pitch)


PITCH_SP_DEG = 10.0
HOLD = TrajectorySetpoint(pos_ned_m=(0.0, 0.0, Z0), yaw_rad=0.0)


def attitude_step(s: Stepper, mode: int, torque_nm: float, corr: int = 2, seconds: float = 4.0):
    """A 10° pitch step (roll and yaw held level) flown as an attitude target, against a
    constant disturbance torque about roll and pitch."""
    c = controller(mode, corr)
    hover_at(s, Z0)
    c.update(state_of(s), HOLD, DT)            # the position loop ran once: its output exists
    h = math.radians(PITCH_SP_DEG) / 2
    ov = AttitudeOverride((math.cos(h), 0.0, math.sin(h), 0.0), (math.nan,) * 3,
                          AF.body.mass_kg * GRAVITY_MPS2)
    xs, sts = fly(s, c, HOLD, seconds, ov, (torque_nm, torque_nm, 0.0))
    roll, pitch = roll_pitch_deg(xs)
    t = DT * np.arange(1, len(pitch) + 1)
    return t, roll, pitch, sts


@pytest.fixture(scope="module")
def plants():
    return {k: plant(k, k) for k in (0.8, 1.2)}


@pytest.mark.parametrize("k", [0.8, 1.2])
def test_dmc_attitude_is_offset_free_against_a_torque_on_a_plant_that_is_not_its_model(plants, k):
    # measured (0.8×, 1.2×): overshoot 15.3 %, 23.0 %; settling (2 %) 0.86 s, 0.55 s; error
    # left in the last second ≤ 1.3e-4° on both axes; roll pushed off level by ≤ 0.57°
    t, roll, pitch, sts = attitude_step(plants[k], MODE_MPC, 0.05)
    assert all(b == BRANCH_MPC for b in sts[-1].branches[1:])           # the DMC flew it
    m = step_metrics(t, pitch, PITCH_SP_DEG, y0=0.0)
    last = t > t[-1] - 1.0
    assert np.abs(pitch[last] - PITCH_SP_DEG).max() < 0.01              # offset-free, deg
    assert np.abs(roll[last]).max() < 0.01
    assert m.overshoot_pct < 35.0
    assert m.settling_time_s < 1.5                                     # NaN (never) fails
    assert np.abs(roll).max() < 2.0                                     # no divergence


def test_without_the_disturbance_estimate_the_dmc_attitude_keeps_an_offset(plants):
    # the contrast that shows the test above can fail: CORR 1 (rate correction only) holds
    # the same torque with an offset (measured 0.48° on both axes, settled)
    t, roll, pitch, _ = attitude_step(plants[1.2], MODE_MPC, 0.05, corr=1)
    last = t > t[-1] - 1.0
    assert np.abs(pitch[last] - PITCH_SP_DEG).min() > 0.2
    assert np.abs(roll[last]).min() > 0.2


@pytest.mark.parametrize("k", [0.8, 1.2])
def test_composite_attitude_hands_to_the_dmc_and_removes_the_pids_offset(plants, k):
    # 0.015 N·m: the PID leaves 0.235° (measured, 1.3–1.5 s), inside the 0.27° threshold, so
    # the DMC takes over right after the 1.5 s PID window. Measured (0.8×, 1.2×): overshoot
    # 9.8 %, 18.9 %; pitch error left in the last second 4.2e-4°, 5.5e-6°
    t, roll, pitch, sts = attitude_step(plants[k], MODE_COMPOSITE, 0.015)
    pitch_branch = np.array([st.composite.pitch.branch for st in sts])
    assert (pitch_branch[t < 1.5] == BRANCH_PID).all()
    assert (pitch_branch[t > 1.6] == BRANCH_MPC).all()
    last = t > t[-1] - 1.0
    assert np.abs(pitch[(t > 1.3) & (t < 1.5)] - PITCH_SP_DEG).min() > 0.1   # PID's offset …
    assert np.abs(pitch[last] - PITCH_SP_DEG).max() < 0.01                    # … removed
    assert np.abs(roll[last]).max() < 0.01
    assert step_metrics(t, pitch, PITCH_SP_DEG, y0=0.0).overshoot_pct < 35.0
    assert np.abs(roll).max() < 2.0


def position_step(s: Stepper, mode: int, corr: int = 2, seconds: float = 6.0):
    """1 m north and 1 m up from hover, yaw to 0.2 rad: the position loop (#3) above the
    composite's altitude channel and attitude channels."""
    sp = TrajectorySetpoint(pos_ned_m=(1.0, 0.0, Z0 - 1.0), yaw_rad=0.2)
    xs, sts = fly(s, controller(mode, corr), sp, seconds)
    t = DT * np.arange(1, len(xs) + 1)
    return t, xs, sts


@pytest.mark.parametrize("mode, k", [(MODE_COMPOSITE, 1.2), (MODE_COMPOSITE, 0.8),
                                     (MODE_MPC, 1.2)], ids=["composite-heavy", "composite-light",
                                                            "dmc-heavy"])
def test_altitude_is_offset_free_on_a_heavier_or_lighter_vehicle(plants, mode, k):
    # ±20 % mass: a ±2.9 N thrust error the altitude model does not know. Measured
    # (composite heavy, light; DMC heavy): overshoot 2.0, 17.8, 22.9 %; settling (2 %)
    # 2.04, 2.35, 2.14 s; altitude error left in the last second ≤ 6e-5 m; north 1 m reached
    # within 0.018 m at 6 s, east and roll ≤ 0.015 m and 4.6°
    t, xs, sts = position_step(plants[k], mode)
    alt = -(xs[:, 2] - Z0)
    last = t > t[-1] - 1.0
    assert all(st.composite.altitude.branch == BRANCH_MPC            # the DMC holds it …
               for st, keep in zip(sts, last) if keep)
    assert np.abs(alt[last] - 1.0).max() < 1e-3                      # … offset-free, m
    m = step_metrics(t, alt, 1.0, y0=0.0)
    assert m.overshoot_pct < 40.0
    assert m.settling_time_s < 4.0
    assert abs(xs[-1, 0] - 1.0) < 0.1 and np.abs(xs[:, 1]).max() < 0.1
    assert np.abs(roll_pitch_deg(xs)[0]).max() < 10.0                   # no divergence


def test_without_the_disturbance_estimate_the_altitude_dmc_keeps_the_mass_error(plants):
    # CORR 1 on the heavy vehicle: 0.138 m low (measured), inside the 0.27 m threshold, so
    # the composite stays on the DMC and never removes it
    t, xs, sts = position_step(plants[1.2], MODE_COMPOSITE, corr=1)
    alt = -(xs[:, 2] - Z0)
    last = t > t[-1] - 1.0
    assert sts[-1].composite.altitude.branch == BRANCH_MPC
    assert np.abs(alt[last] - 1.0).min() > 0.05
