"""The predictive-PID paper's composite: the switching rule on scripted error traces, hysteresis
and blend, bumpless switching on the pitch channel, and the whole CompositeCascade flying the
simulator's dynamics."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from autopilot.control.cascade import (AttitudeOverride, CascadedPid, TrajectorySetpoint,
                                       VehicleState)
from autopilot.control.channel_models import ChannelModel, LinearChannelPlant
from autopilot.control.composite import (BRANCH_BLEND, BRANCH_MPC, BRANCH_PID, BRANCH_POS,
                                         MODE_MPC, MODE_PID, CompositeCascade, CompositeParams,
                                         SwitchRule, make_channel)
from autopilot.control.dmc import DmcParams
from quadsitl.step_metrics import step_metrics
from tests.autopilot.control.sim_plant import AF, DT, fly, hover_at, new_stepper, state_of

PID, MPC = BRANCH_PID, BRANCH_MPC


def runs(seq):
    """Run-length compression: [(value, first index), ...]."""
    out = []
    for i, v in enumerate(seq):
        if not out or out[-1][0] != v:
            out.append((v, i))
    return out


def scripted_trace(dt=0.01):
    """|e| over 0..6 s: small (0.1) inside the first 1.5 s, large until 2 s, small until 3 s,
    0.5 until 4 s, then 0.2."""
    t = dt * np.arange(1, int(6.0 / dt) + 1)
    e = np.select([t <= 0.5, t <= 1.0, t <= 2.0, t <= 3.0, t <= 4.0], [1.0, 0.1, 1.0, 0.1, 0.5],
                  0.2)
    return t, e


def test_switch_rule_branch_sequence_on_a_scripted_error_trace():
    rule = SwitchRule(t_pid_s=1.5, threshold=0.27)
    t, e = scripted_trace()
    branches = [rule.update(v, 0.01)[0] for v in e]
    r = runs(branches)
    # PID throughout the first 1.5 s (even while |e| = 0.1 < 0.27 in 0.5–1.0 s), PID while
    # |e| = 1 > 0.27, MPC from 2 s (|e| = 0.1), PID from 3 s (0.5), MPC from 4 s (0.2)
    assert [b for b, _ in r] == [PID, MPC, PID, MPC]
    assert [round(t[i], 2) for _, i in r[1:]] == [2.01, 3.01, 4.01]


def test_a_setpoint_change_restarts_the_pid_window():
    rule = SwitchRule(t_pid_s=1.5, threshold=0.27)
    for _ in range(200):
        rule.update(0.1, 0.01)
    assert rule.branch == MPC
    rule.setpoint_changed()
    seq = [rule.update(0.1, 0.01)[0] for _ in range(200)]
    assert runs(seq) == [(PID, 0), (MPC, 150)]


def test_hysteresis_moves_both_thresholds_apart():
    # h = 0.2: PID → MPC only at |e| ≤ 0.216, MPC → PID only at |e| > 0.324
    plain, hyst = SwitchRule(0.0, 0.27), SwitchRule(0.0, 0.27, hyst=0.2)
    trace = [0.25, 0.2, 0.3, 0.33, 0.25]
    assert [plain.update(v, 0.01)[0] for v in trace] == [MPC, MPC, PID, PID, MPC]
    assert [hyst.update(v, 0.01)[0] for v in trace] == [PID, MPC, MPC, PID, PID]


def test_blend_weight_is_linear_between_the_band_edges():
    rule = SwitchRule(0.0, 0.27, blend=0.5)           # band 0.135 … 0.405
    got = [rule.update(v, 0.01) for v in (0.5, 0.405, 0.27, 0.2025, 0.135, 0.0)]
    assert [lam for _, lam in got] == pytest.approx([0.0, 0.0, 0.5, 0.75, 1.0, 1.0])
    assert [b for b, _ in got] == [PID, PID, BRANCH_BLEND, BRANCH_BLEND, MPC, MPC]


def test_pid_only_and_mpc_only_modes_ignore_the_rule():
    assert SwitchRule(1.5, 0.27, mode=MODE_PID).update(0.0, 10.0) == (PID, 0.0)
    assert SwitchRule(1.5, 0.27, mode=MODE_MPC).update(5.0, 0.001) == (MPC, 1.0)


PITCH = ChannelModel.for_airframe(AF, "pitch")
PITCH_STEP_RAD = math.radians(10.0)


def pitch_channel(**kw):
    cp = replace(CompositeParams(), **kw)
    return make_channel(PITCH, cp.rp_kp, cp.rp_ki, cp.rp_kd, cp.rp_r, DmcParams(), cp,
                        math.radians(cp.e_att_deg), math.radians(cp.spj_att_deg),
                        -cp.rp_umax, cp.rp_umax)


def test_a_p_increment_cut_by_the_torque_limit_is_applied_when_room_returns():
    # kp 5, limit 2.5 N·m: a 0.61 rad error asks 3.05 N·m. Back to 0.3 rad, the output must be
    # the positional P (1.5 N·m), not 2.5 + 5·(0.3 − 0.61) = 0.95 N·m (a lasting offset).
    c = pitch_channel(mode=MODE_PID, rp_ki=0.0, rp_kd=0.0)
    c.update(0.0, 0.0, 0.0, DT)
    assert c.update(0.61, 0.0, 0.0, DT) == pytest.approx(2.5)
    assert c.update(0.30, 0.0, 0.0, DT) == pytest.approx(1.5)
    assert c.update(0.0, 0.0, 0.0, DT) == pytest.approx(0.0, abs=1e-12)


def test_the_i_increment_is_dropped_at_the_limit():
    c = pitch_channel(mode=MODE_PID, rp_kp=0.0, rp_kd=0.0, rp_ki=100.0)
    c.update(0.0, 0.0, 0.0, DT)
    for _ in range(100):                 # 100·0.004·1 rad: 40 N·m asked, 2.5 allowed
        c.update(1.0, 0.0, 0.0, DT)
    assert c.output == pytest.approx(2.5)
    u = c.update(-1.0, 0.0, 0.0, DT)     # comes down at once: nothing wound up
    assert u == pytest.approx(2.5 - 100.0 * DT)


def test_pitch_channel_switches_on_the_degree_threshold_of_the_seed():
    # the same scripted trace, in degrees: the attitude threshold is 0.27°
    c = pitch_channel()
    t, e = scripted_trace(DT)
    seq = []
    for v in e:
        c.update(0.0, -math.radians(v), 0.0, DT)
        seq.append(c.status().branch)
    r = runs(seq)
    assert [b for b, _ in r] == [PID, MPC, PID, MPC]
    assert [t[i] for _, i in r[1:]] == pytest.approx([2.004, 3.004, 4.004], abs=1e-9)


def simulate_channel(c, seconds, setpoint=PITCH_STEP_RAD):
    plant = LinearChannelPlant(PITCH)
    ys, us, br, pe, dm = [], [], [], [], []
    for _ in range(int(seconds / DT)):
        u = c.update(setpoint, plant.y, plant.ydot, DT)
        plant.step(u, DT)
        ys.append(plant.y)
        us.append(u)
        br.append(c.status().branch)
        dm.append(c.status().du_mpc)
        if c.status().dmc_ran:
            pe.append(abs(c.dmc.status().pred_error))
    return np.array(ys), np.array(us), np.array(br), np.array(pe), np.array(dm)


def test_the_switch_is_bumpless_and_the_dmc_takes_over_with_an_exact_prediction_on_its_model():
    # Self-consistency check on LinearChannelPlant, the DMC's own model: there the prediction
    # is exact by construction, so pred_error < 1e-9 checks that every PID move was recorded
    # into it, not that the DMC predicts a real vehicle (test_model_mismatch.py does that).
    ys, us, br, pe, dm = simulate_channel(pitch_channel(), 3.0)
    k = int(np.nonzero(br == MPC)[0][0])
    assert 1.49 < k * DT < 1.51                      # after the PID window
    # the output continues from the PID's last value: the step is the DMC's own move on the
    # shared u (0.016 N·m for the 0.09° left to correct), not a jump to another controller's
    # output level (1 N·m of torque travel in this step)
    assert us[k] - us[k - 1] == pytest.approx(dm[k], abs=1e-15)
    assert abs(dm[k]) < 0.02
    assert pe.max() < 1e-9                           # PID's moves were all in the prediction


def test_composite_keeps_pid_overshoot_and_removes_its_steady_state_error_on_its_model():
    # On the DMC's own model (self-consistency: a zero offset holds by construction); on the
    # simulator's rigid body with ±20 % inertia and mass and an unmodelled motor lag see
    # test_model_mismatch.py.
    y_pid = simulate_channel(pitch_channel(mode=MODE_PID), 5.0)[0]
    y_cmp = simulate_channel(pitch_channel(), 5.0)[0]
    t = DT * np.arange(1, len(y_pid) + 1)
    m_pid = step_metrics(t, y_pid, math.radians(10.0), y0=0.0)
    m_cmp = step_metrics(t, y_cmp, math.radians(10.0), y0=0.0)
    assert m_cmp.overshoot_pct == pytest.approx(m_pid.overshoot_pct, abs=1e-6)
    assert 3.0 < m_pid.overshoot_pct < 7.0           # ≈ 5 %, as the paper's PID
    assert abs(m_pid.steady_state_error) > 1e-4      # rad: the PID's slow integral tail
    assert abs(m_cmp.steady_state_error) < 1e-9


def test_landed_forces_the_pid_branch_with_a_frozen_integral():
    c = pitch_channel(t_pid_s=0.0)
    for _ in range(50):
        c.update(0.001, 0.0, 0.0, DT, landed=True)
    st = c.status()
    assert st.branch == PID
    # only the first sample moved u (P on the step from rest), no integral accumulated
    assert c.output == pytest.approx(5.0 * 0.001, abs=1e-12)


def test_non_finite_inputs_hold_the_output():
    c = pitch_channel()
    c.update(0.1, 0.0, 0.0, DT)
    u = c.output
    assert c.update(math.nan, 0.0, 0.0, DT) == u and not c.status().valid
    assert c.update(0.1, 0.0, math.inf, DT) == u


# -- the whole controller on the simulator's dynamics ----------------------------------------

@pytest.fixture(scope="module")
def stepper():
    return new_stepper()


def test_composite_cascade_flies_position_and_altitude_steps(stepper):
    hover_at(stepper)
    c = CompositeCascade(AF)
    log, sts = fly(stepper, c, TrajectorySetpoint(pos_ned_m=(1.0, 0.0, -11.0), yaw_rad=0.2),
                   8.0)
    assert abs(log[-1, 0] - 1.0) < 0.02 and abs(log[-1, 2] + 11.0) < 0.01
    assert log[:, 0].max() < 1.1 and -log[:, 2].max() < 11.1       # ≤ 10 % overshoot
    branches = np.array([st.branches for st in sts])
    assert (branches[-250:, 0] == MPC).all()                        # altitude settled: DMC
    assert (branches[:375] == PID).all()                            # first 1.5 s: PID


def test_velocity_only_vertical_setpoint_flies_the_position_loop_thrust(stepper):
    hover_at(stepper)
    c = CompositeCascade(AF)
    sp = TrajectorySetpoint(pos_ned_m=(0.0, 0.0, math.nan), vel_ned_mps=(math.nan, math.nan, 0.5),
                            yaw_rad=0.0)
    log, sts = fly(stepper, c, sp, 2.0)
    st = sts[-1]
    assert st.composite.altitude.branch == BRANCH_POS
    assert st.thrust_sp_n == pytest.approx(st.position.thrust_sp_n)
    vz = (log[-1, 2] - log[-26, 2]) / (25 * DT)
    assert vz == pytest.approx(0.5, abs=0.05)                        # descending at 0.5 m/s


def test_non_finite_estimates_never_reach_the_motors(stepper):
    hover_at(stepper)
    c = CompositeCascade(AF)
    sp = TrajectorySetpoint(pos_ned_m=(0.0, 0.0, -10.0), yaw_rad=0.0)
    good = c.update(state_of(stepper), sp, DT)
    nan3 = (math.nan,) * 3
    for bad in (VehicleState((0.0, 0.0, -10.0), (0.0, 0.0, 0.0), (math.nan,) * 4, nan3),
                VehicleState(nan3, nan3, (1.0, 0.0, 0.0, 0.0), (0.0, math.nan, 0.0))):
        st = c.update(bad, sp, DT)
        assert all(math.isfinite(v) for v in st.motor_cmd)
        assert all(math.isfinite(v) for v in st.torque_sp_frd_nm)
    assert st.composite.pitch.u == pytest.approx(good.composite.pitch.u)   # held


def _pitch_quat(pitch):
    return (math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0)


def test_an_attitude_target_replaces_the_position_loop_and_its_thrust_is_flown(stepper):
    hover_at(stepper)
    c = CompositeCascade(AF)
    hold = TrajectorySetpoint(pos_ned_m=(0.0, 0.0, -10.0), yaw_rad=0.0)
    fly(stepper, c, hold, 0.2)                       # the position loop ran: its output exists
    thrust_n = 0.5 * 4 * AF.max_rotor_thrust_n       # the offboard target's thrust
    ov = AttitudeOverride(_pitch_quat(math.radians(10.0)), (math.nan,) * 3, thrust_n)
    pitch, sts = [], []
    for _ in range(int(3.0 / DT)):
        st = c.update(state_of(stepper), hold, DT, override=ov)
        stepper.u[0:4] = st.motor_cmd
        stepper.step()
        w, x, y, z = stepper.x[6:10]
        pitch.append(math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))))
        sts.append(st)
    # the paper's channel flies the step (its 1.5 s PID window, then the DMC) …
    assert math.degrees(pitch[-1]) == pytest.approx(10.0, abs=0.3)
    assert sts[10].composite.pitch.branch == BRANCH_PID
    assert sts[-1].composite.pitch.branch == BRANCH_MPC
    # … with the target's thrust, not the position loop's (which would tilt back to hold x)
    assert sts[-1].thrust_sp_n == pytest.approx(thrust_n)
    assert c.flies(ov)
    assert not c.flies(AttitudeOverride((math.nan,) * 4, (0.0, 0.0, 0.6), thrust_n))


def test_disarmed_outputs_zero_commands(stepper):
    hover_at(stepper)
    st = CompositeCascade(AF).update(state_of(stepper), TrajectorySetpoint(), DT, armed=False)
    assert st.motor_cmd == (0.0, 0.0, 0.0, 0.0)


def test_bumpless_handover_from_the_cascaded_pid(stepper):
    hover_at(stepper)
    pid = CascadedPid(AF)
    sp = TrajectorySetpoint(pos_ned_m=(2.0, 0.0, -10.0), yaw_rad=0.0)
    _, sts = fly(stepper, pid, sp, 0.5)                 # mid-manoeuvre
    last = sts[-1]
    comp = CompositeCascade(AF, position_control=pid.position)
    comp.bumpless_init(last.torque_sp_frd_nm, last.position.thrust_sp_n, stepper.x[6:10])
    first = comp.update(state_of(stepper), sp, DT)
    assert np.abs(np.subtract(first.torque_sp_frd_nm, last.torque_sp_frd_nm)).max() < 0.05
    assert abs(first.thrust_sp_n - last.position.thrust_sp_n) < 0.3
    # without the handover the torque would restart from zero
    cold = CompositeCascade(AF).update(state_of(stepper), sp, DT)
    assert np.abs(np.subtract(cold.torque_sp_frd_nm, last.torque_sp_frd_nm)).max() > 0.05


def test_the_new_parameters_register_next_to_the_cascades():
    from autopilot.control import (AttitudeControlParams, CascadeParams, MixerParams,
                                   PositionControlParams, RateControlParams)
    from autopilot.control.incremental_pid import IncrementalPidParams
    from autopilot.control.nmpc import NmpcParams
    from quadsitl.paramspec import ParamStore, param_specs
    store = ParamStore({"pos": PositionControlParams, "att": AttitudeControlParams,
                        "rate": RateControlParams, "mixer": MixerParams, "cascade": CascadeParams,
                        "composite": CompositeParams, "dmc": DmcParams, "nmpc": NmpcParams,
                        "ipid": IncrementalPidParams})
    ours = [s for cls in (CompositeParams, DmcParams, NmpcParams, IncrementalPidParams)
            for s in param_specs(cls)]
    assert all(s.name.startswith("QS_") and s.unit is not None and s.meaning for s in ours)
    assert store.get("QS_CP_E_ATT") == 0.27 and store.spec("QS_CP_E_ATT").unit == "deg"
    assert store.get("QS_DMC_P") == 10 and store.get("QS_DMC_M") == 2
    assert store.get("QS_NMPC_N") == 18 and store.get("QS_NMPC_NC") == 2
