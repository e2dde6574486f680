"""ControllerRegistry: who flies an offboard attitude target, and hand-overs between controllers."""
from __future__ import annotations

import math

from autopilot.control.cascade import AttitudeOverride, CascadedPid, TrajectorySetpoint
from autopilot.control.nmpc import ACTIVE_NMPC, NmpcParams
from autopilot.control.composite import CompositeParams
from autopilot.control.dmc import DmcParams
from autopilot.control.registry import ControllerRegistry
from tests.autopilot.control.sim_plant import AF, DT, hover_at, new_stepper, state_of

LEVEL = AttitudeOverride((1.0, 0.0, 0.0, 0.0), (math.nan,) * 3, 0.5 * 4 * AF.max_rotor_thrust_n)
RATES = AttitudeOverride((math.nan,) * 4, (0.0, 0.0, 0.6), LEVEL.thrust_n)


def registry(index: int) -> ControllerRegistry:
    r = ControllerRegistry(CascadedPid(AF))
    r.set_params(CompositeParams(), DmcParams(), NmpcParams(budget_ms=1000.0))
    r.select(index, None)
    return r


def test_the_composite_flies_attitude_targets_and_hands_body_rates_to_the_cascade():
    r = registry(1)
    assert r.flies(LEVEL)
    assert not r.flies(RATES)


def test_the_nmpc_leaves_attitude_targets_to_the_cascade():
    assert not registry(2).flies(LEVEL)
    assert not registry(0).flies(LEVEL)


def test_after_the_cascade_flew_an_attitude_target_the_nmpc_starts_from_its_thrusts():
    s = new_stepper()
    hover_at(s)
    r = registry(2)
    pid = r.cascade
    # the cascade flies a hard climb (95 % thrust) in place of the NMPC
    pid.override = AttitudeOverride(LEVEL.q_sp_wxyz, LEVEL.rates_sp_frd_radps,
                                    0.95 * 4 * AF.max_rotor_thrust_n)
    for _ in range(25):
        st = pid.update_attitude(state_of(s), DT)
        r.note_pid(st)
        s.u[0:4] = st.motor_cmd
        s.step()
    assert r.report.flying == "pid" and r.report.selected == "nmpc"
    last = st.mixer.rotor_thrust_n
    pid.override = None
    hold = TrajectorySetpoint(pos_ned_m=tuple(s.x[0:3]), yaw_rad=0.0)
    nst = r.update(state_of(s), hold, DT, landed=False, armed=True)
    assert nst.active == ACTIVE_NMPC and nst.nmpc_ran
    # its first plan moves from the cascade's thrusts by at most its rate limit, not from hover
    du = NmpcParams().dthrust_max_nps * NmpcParams().ts_s
    for got, was in zip(nst.rotor_thrust_sp_n, last):
        assert abs(got - was) <= du + 1e-6
    assert min(nst.rotor_thrust_sp_n) > AF.body.mass_kg * 9.81 / 4 + 0.5   # not hover's
