"""Stick input and the stick modes (autopilot.flight.manual_control): MANUAL_CONTROL decoding,
the loss timer, POSCTL velocity/hold, ALTCTL tilt as acceleration, altitude and yaw hold."""
from __future__ import annotations

import math

import pytest

from autopilot.control.cascade import VehicleState
from autopilot.control.position_control import PositionControlParams
from autopilot.flight.manual_control import (
    CENTRED, MAX_YAW_LEAD_RAD, NO_LOCAL_POSITION, NO_MANUAL_CONTROL, AltitudeControlTask,
    ManualControlInput, ManualControlParams, PositionControlTask, Sticks, deadzone, expo,
    manual_entry_refusal, sticks_from_manual_control)
from quadsitl.paramspec import param_specs
from quadsitl.rotation import euler_from_quat

NAN = float("nan")
DT = 0.01


def state_at(x=1.0, y=2.0, z=-10.0, yaw_deg=0.0, vel=(0.0, 0.0, 0.0)) -> VehicleState:
    return state_yaw(x, y, z, math.radians(yaw_deg), vel)


def state_yaw(x, y, z, yaw_rad, vel=(0.0, 0.0, 0.0)) -> VehicleState:
    h = yaw_rad / 2
    return VehicleState((x, y, z), vel, (math.cos(h), 0.0, 0.0, math.sin(h)), (0.0, 0.0, 0.0))


def task(kind=PositionControlTask, state=None, **params):
    t = kind(ManualControlParams(**params), PositionControlParams())
    t.reset(state or state_at())
    return t


def is_nan(*v) -> bool:
    return all(math.isnan(c) for c in v)


# ---- MANUAL_CONTROL -----------------------------------------------------------------------------
def test_manual_control_fields_map_to_normalised_sticks():
    s = sticks_from_manual_control(1000, -500, 750, 250, buttons=3)
    assert (s.pitch, s.roll, s.throttle, s.yaw, s.buttons) == (1.0, -0.5, 0.75, 0.25, 3)
    assert s.invalid_axes == ()


def test_throttle_500_is_centre_and_0_is_bottom():
    assert sticks_from_manual_control(0, 0, 500, 0).throttle == 0.5
    assert sticks_from_manual_control(0, 0, 0, 0).throttle == 0.0


@pytest.mark.parametrize("fields,axis", [
    ((32767, 0, 500, 0), "x"), ((0, 32767, 500, 0), "y"), ((0, 0, 32767, 0), "z"),
    ((0, 0, 500, 32767), "r"), ((1500, 0, 500, 0), "x"), ((0, 0, -100, 0), "z"),
    ((0, 0, 1001, 0), "z"), ((0, -1001, 500, 0), "y"),
])
def test_unused_or_out_of_range_axis_reads_centred(fields, axis):
    s = sticks_from_manual_control(*fields)
    assert s.invalid_axes == (axis,)
    assert (s.pitch, s.roll, s.throttle, s.yaw) == (0.0, 0.0, 0.5, 0.0)


def test_manual_control_is_lost_after_com_rc_loss_t():
    m = ManualControlInput()
    assert not m.present(0.0) and not m.lost(0.0)      # never had a pilot: not "lost"
    m.on_manual_control(1.0, 0, 0, 800, 0)
    assert m.present(1.5) and not m.lost(1.5)
    assert not m.present(1.51) and m.lost(1.51)
    assert m.sticks(1.2).throttle == 0.8 and m.sticks(1.6) == CENTRED


def test_manual_control_loss_counts_in_the_slower_of_sim_and_link_clocks():
    m = ManualControlInput()
    m.on_manual_control(10.0, 0, 0, 500, 0, link_s=100.0)
    assert m.present(20.0, 100.3)          # simulation 10x ahead of the joystick's clock
    assert m.present(10.3, 150.0)          # simulation paused
    assert not m.present(20.0, 100.6) and m.lost(20.0, 100.6)


def test_message_with_no_valid_axis_is_no_proof_of_a_pilot():
    m = ManualControlInput()
    m.on_manual_control(1.0, 32767, 32767, 32767, 32767)
    assert not m.present(1.0)


def test_entry_refusal_needs_sticks_and_for_posctl_a_position():
    m = ManualControlInput()
    assert manual_entry_refusal(m, 0.0, needs_position=False) == NO_MANUAL_CONTROL
    m.on_manual_control(0.0, 0, 0, 500, 0)
    assert manual_entry_refusal(m, 0.1, needs_position=False, position_ok=False) == ""
    assert manual_entry_refusal(m, 0.1, needs_position=True, position_ok=False) == \
        NO_LOCAL_POSITION


# ---- stick shaping ------------------------------------------------------------------------------
def test_deadzone_zeroes_the_centre_and_keeps_full_scale():
    assert deadzone(0.1, 0.1) == 0.0 and deadzone(-0.05, 0.1) == 0.0
    assert deadzone(0.55, 0.1) == pytest.approx(0.5)
    assert deadzone(1.0, 0.1) == 1.0 and deadzone(-1.0, 0.1) == -1.0


def test_expo_softens_the_middle_and_keeps_the_ends():
    assert expo(0.5, 0.6) == pytest.approx(0.275)      # 0.4·0.5 + 0.6·0.125
    assert expo(1.0, 0.6) == 1.0 and expo(0.5, 0.0) == 0.5


# ---- POSCTL -------------------------------------------------------------------------------------
def test_posctl_centred_sticks_hold_position_altitude_and_heading():
    t = task(state=state_at(1.0, 2.0, -10.0, yaw_deg=30.0))
    sp = t.update(CENTRED, state_at(1.0, 2.0, -10.0, yaw_deg=30.0), DT)
    assert sp.pos_ned_m == (1.0, 2.0, -10.0)
    assert sp.vel_ned_mps == (0.0, 0.0, 0.0)
    assert sp.yaw_rad == pytest.approx(math.radians(30.0)) and sp.yaw_rate_radps == 0.0


@pytest.mark.parametrize("yaw_deg,vel", [(0.0, (10.0, 0.0)), (90.0, (0.0, 10.0)),
                                         (180.0, (-10.0, 0.0))])
def test_posctl_full_forward_flies_mpc_vel_manual_along_the_heading(yaw_deg, vel):
    st = state_at(yaw_deg=yaw_deg)
    t = task(state=st)
    sp = t.update(Sticks(pitch=1.0), st, DT)
    assert sp.vel_ned_mps[:2] == pytest.approx(vel, abs=1e-9)
    assert is_nan(*sp.pos_ned_m[:2])


def test_posctl_full_right_heading_north_flies_east():
    t = task()
    sp = t.update(Sticks(roll=1.0), state_at(), DT)
    assert sp.vel_ned_mps[:2] == pytest.approx((0.0, 10.0), abs=1e-9)


def test_posctl_half_stick_goes_through_dead_zone_and_expo():
    # 0.55 → dead zone 0.1 → 0.5 → expo 0.6 → 0.275 → × 10 m/s
    t = task()
    sp = t.update(Sticks(pitch=0.55), state_at(), DT)
    assert sp.vel_ned_mps[0] == pytest.approx(2.75)


def test_posctl_stick_inside_dead_zone_holds():
    t = task()
    sp = t.update(Sticks(pitch=0.08, roll=-0.09, throttle=0.54), state_at(), DT)
    assert sp.pos_ned_m == (1.0, 2.0, -10.0) and sp.vel_ned_mps == (0.0, 0.0, 0.0)


def test_posctl_diagonal_full_stick_is_no_faster_than_straight():
    t = task()
    sp = t.update(Sticks(pitch=1.0, roll=1.0), state_at(), DT)
    assert math.hypot(*sp.vel_ned_mps[:2]) == pytest.approx(10.0)


def test_posctl_brakes_after_release_and_locks_where_it_stopped():
    t = task()
    t.update(Sticks(pitch=1.0), state_at(), DT)
    fast = state_at(5.0, 2.0, -10.0, vel=(5.0, 0.0, 0.0))
    sp = t.update(CENTRED, fast, DT)
    assert is_nan(*sp.pos_ned_m[:2]) and sp.vel_ned_mps[:2] == (0.0, 0.0)   # braking
    slow = state_at(8.0, 2.1, -10.0, vel=(0.5, 0.0, 0.0))
    sp = t.update(CENTRED, slow, DT)
    assert sp.pos_ned_m[:2] == (8.0, 2.1)
    sp = t.update(CENTRED, state_at(8.3, 2.1, -10.0), DT)
    assert sp.pos_ned_m[:2] == (8.0, 2.1)                                   # stays locked


def test_throttle_up_climbs_at_mpc_z_vel_max_up_and_down_descends_at_dn():
    t = task()
    up = t.update(Sticks(throttle=1.0), state_at(), DT)
    assert up.vel_ned_mps[2] == pytest.approx(-3.0) and math.isnan(up.pos_ned_m[2])
    down = t.update(Sticks(throttle=0.0), state_at(), DT)
    assert down.vel_ned_mps[2] == pytest.approx(1.5)


def test_three_quarter_throttle_climbs_through_dead_zone_and_expo():
    # stick 0.5 up → dead zone: 0.444 → expo: 0.2305 → × 3 m/s
    t = task()
    sp = t.update(Sticks(throttle=0.75), state_at(), DT)
    assert sp.vel_ned_mps[2] == pytest.approx(-0.691358, abs=1e-6)


def test_altitude_locks_when_throttle_is_centred_and_climb_has_stopped():
    t = task()
    t.update(Sticks(throttle=1.0), state_at(), DT)
    sp = t.update(CENTRED, state_at(z=-15.0, vel=(0.0, 0.0, -2.0)), DT)
    assert math.isnan(sp.pos_ned_m[2]) and sp.vel_ned_mps[2] == 0.0
    sp = t.update(CENTRED, state_at(z=-16.0, vel=(0.0, 0.0, -0.3)), DT)
    assert sp.pos_ned_m[2] == -16.0


def test_invalid_throttle_axis_holds_altitude():
    t = task()
    sp = t.update(sticks_from_manual_control(0, 0, 32767, 0), state_at(), DT)
    assert sp.pos_ned_m[2] == -10.0 and sp.vel_ned_mps[2] == 0.0


def test_respects_the_position_controller_vertical_limits():
    t = PositionControlTask(ManualControlParams(), PositionControlParams(z_vel_max_up_mps=1.0))
    t.reset(state_at())
    assert t.update(Sticks(throttle=1.0), state_at(), DT).vel_ned_mps[2] == pytest.approx(-1.0)


# ---- yaw ----------------------------------------------------------------------------------------
def test_full_yaw_stick_turns_at_mpc_man_y_max():
    t = task(man_yaw_tau_s=0.0)
    yaw = 0.0
    for _ in range(100):                     # 1 s, the vehicle following its setpoint
        sp = t.update(Sticks(yaw=1.0), state_yaw(1.0, 2.0, -10.0, yaw), DT)
        yaw = sp.yaw_rad
    assert sp.yaw_rate_radps == pytest.approx(math.radians(150.0))
    assert yaw == pytest.approx(math.radians(150.0), abs=1e-9)


def test_yaw_holds_when_stick_is_centred_even_if_the_heading_drifts():
    t = task(man_yaw_tau_s=0.0)
    t.update(Sticks(yaw=1.0), state_at(), DT)
    held = t.update(CENTRED, state_at(), DT).yaw_rad
    for drift_deg in (1.0, 2.0, -3.0):
        sp = t.update(CENTRED, state_at(yaw_deg=drift_deg), DT)
        assert sp.yaw_rad == held and sp.yaw_rate_radps == 0.0


def test_yaw_rate_stick_is_low_passed_by_mpc_man_y_tau():
    t = task(man_yaw_tau_s=0.08)
    sp = t.update(Sticks(yaw=1.0), state_at(), DT)
    assert sp.yaw_rate_radps == pytest.approx(math.radians(150.0) * DT / (0.08 + DT))


def test_filtered_yaw_rate_settles_to_zero_so_the_heading_holds_exactly():
    t = task()                                          # MPC_MAN_Y_TAU = 0.08 s
    yaw = 0.0
    for _ in range(20):
        yaw = t.update(Sticks(yaw=1.0), state_yaw(1.0, 2.0, -10.0, yaw), DT).yaw_rad
    for _ in range(200):                                # 2 s centred: the filter decays
        sp = t.update(CENTRED, state_yaw(1.0, 2.0, -10.0, yaw), DT)
    held = sp.yaw_rad
    sp = t.update(CENTRED, state_yaw(1.0, 2.0, -10.0, yaw), DT)
    assert sp.yaw_rate_radps == 0.0 and sp.yaw_rad == held


def test_yaw_setpoint_does_not_wind_up_ahead_of_a_vehicle_that_cannot_turn():
    t = task(man_yaw_tau_s=0.0)
    for _ in range(200):
        sp = t.update(Sticks(yaw=1.0), state_at(), DT)   # heading stuck at 0
    assert sp.yaw_rad == pytest.approx(MAX_YAW_LEAD_RAD)


def test_yaw_setpoint_wraps_across_180_deg():
    st = state_at(yaw_deg=179.0)
    t = task(man_yaw_tau_s=0.0, state=st)
    sp = t.update(Sticks(yaw=1.0), st, 0.1)              # +15° → −166°
    assert sp.yaw_rad == pytest.approx(math.radians(-166.0))


# ---- ALTCTL -------------------------------------------------------------------------------------
@pytest.mark.parametrize("yaw_deg,acc", [(0.0, (6.866690, 0.0)), (90.0, (0.0, 6.866690))])
def test_altctl_full_forward_asks_g_tan_mpc_man_tilt_max_along_the_heading(yaw_deg, acc):
    st = state_at(yaw_deg=yaw_deg)
    t = task(AltitudeControlTask, state=st)
    sp = t.update(Sticks(pitch=1.0), st, DT)
    assert sp.acc_ned_mps2[:2] == pytest.approx(acc, abs=1e-5)   # 9.80665 · tan 35°
    assert is_nan(*sp.pos_ned_m[:2], *sp.vel_ned_mps[:2], sp.acc_ned_mps2[2])


def test_altctl_half_stick_is_half_the_tilt():
    t = task(AltitudeControlTask)
    sp = t.update(Sticks(roll=-0.5), state_at(), DT)    # 17.5° to the left: west
    assert sp.acc_ned_mps2[:2] == pytest.approx((0.0, -3.092025), abs=1e-5)


def test_altctl_centred_sticks_level_out_and_hold_altitude():
    t = task(AltitudeControlTask)
    sp = t.update(CENTRED, state_at(vel=(3.0, 0.0, 0.0)), DT)
    assert sp.acc_ned_mps2[:2] == (0.0, 0.0)
    assert sp.pos_ned_m[2] == -10.0 and sp.vel_ned_mps[2] == 0.0


def test_altctl_throttle_climbs_like_posctl():
    t = task(AltitudeControlTask)
    assert t.update(Sticks(throttle=1.0), state_at(), DT).vel_ned_mps[2] == pytest.approx(-3.0)


def test_reset_takes_the_present_heading():
    st = state_at(yaw_deg=-45.0)
    t = task(AltitudeControlTask, state=st)
    assert t.yaw_sp_rad == pytest.approx(euler_from_quat(st.q_wxyz)[2])


# ---- parameters ---------------------------------------------------------------------------------
def test_manual_params_have_px4_names_and_defaults():
    d = {s.name: s.default for s in param_specs(ManualControlParams)}
    assert d == {"COM_RC_LOSS_T": 0.5, "MPC_VEL_MANUAL": 10.0, "MPC_MAN_TILT_MAX": 35.0,
                 "MPC_MAN_Y_MAX": 150.0, "MPC_MAN_Y_TAU": 0.08, "MPC_HOLD_DZ": 0.1,
                 "MPC_XY_MAN_EXPO": 0.6, "MPC_Z_MAN_EXPO": 0.6, "MPC_YAW_EXPO": 0.6,
                 "MPC_HOLD_MAX_XY": 0.8, "MPC_HOLD_MAX_Z": 0.6}
