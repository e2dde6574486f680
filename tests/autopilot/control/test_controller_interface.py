"""One interface for the three flight controllers: ``reset`` / ``update`` / ``status``, and a
status with the same fields (autopilot.control.CONTROLLER_FIELDS) whichever flies."""
from __future__ import annotations

import math
import time

import pytest

from autopilot.control import CONTROLLER_FIELDS
from autopilot.control.cascade import CascadedPid, TrajectorySetpoint
from autopilot.control.composite import CompositeCascade
from autopilot.control.nmpc import NmpcCascade, NmpcParams
from tests.autopilot.control.sim_plant import AF, DT, hover_at, new_stepper, state_of

BUILDERS = {
    "pid": lambda: CascadedPid(AF),
    "composite": lambda: CompositeCascade(AF),
    "nmpc": lambda: NmpcCascade(AF, NmpcParams(budget_ms=1000.0), clock=time.perf_counter),
}
HOLD = TrajectorySetpoint(pos_ned_m=(0.0, 0.0, -10.0))


@pytest.mark.parametrize("name", list(BUILDERS))
def test_every_controller_answers_update_with_the_common_status_fields(name):
    s = new_stepper()
    hover_at(s)
    ctrl = BUILDERS[name]()
    assert ctrl.status() is None                    # nothing flown yet
    st = ctrl.update(state_of(s), HOLD, DT, landed=False, armed=True)
    assert ctrl.status() is st
    for field in CONTROLLER_FIELDS:
        assert hasattr(st, field), (name, field)
    assert len(st.motor_cmd) == 4 and all(0.0 <= c <= 1.0 for c in st.motor_cmd)
    assert st.armed and not st.landed
    # hovering at 10 m: the collective carries the weight, whoever computes it
    assert st.thrust_sp_n == pytest.approx(AF.body.mass_kg * 9.80665, rel=0.15)
    assert len(st.torque_sp_frd_nm) == 3
    assert isinstance(st.solved, bool)
    if name == "nmpc":
        assert st.solved and st.solve_time_s > 0.0             # it solved, on the clock given
        assert all(math.isnan(v) for v in st.torque_sp_frd_nm)  # it plans thrusts, no torque
    else:
        assert not st.solved and math.isnan(st.solve_time_s)
        assert all(math.isfinite(v) for v in st.torque_sp_frd_nm)
    ctrl.reset()
    assert ctrl.status() is None
