"""The failsafe state machine: which conditions start, with which action, once each."""
from __future__ import annotations

import math

from autopilot.flight.failsafe import Action, Failsafe, FailsafeInputs, FailsafeParams

AIR = dict(armed=True, in_air=True)


def names(triggers) -> list[str]:
    return [t.name for t in triggers]


def test_data_link_loss_acts_once_after_its_timeout_and_only_when_a_gcs_was_seen():
    fs = Failsafe(FailsafeParams(dl_loss_s=10.0, dl_action=2))
    assert fs.update(FailsafeInputs(**AIR, gcs_seen=False, gcs_silence_s=99.0), 0.01) == []
    assert fs.update(FailsafeInputs(**AIR, gcs_seen=True, gcs_silence_s=9.9), 0.01) == []
    started = fs.update(FailsafeInputs(**AIR, gcs_seen=True, gcs_silence_s=10.1), 0.01)
    assert [(t.name, t.action) for t in started] == [("datalink", Action.RTL)]
    assert started[0].texts == ("Failsafe activated: no ground station link", "Failsafe: Return")
    # Still lost: no second action. Back, then lost again: acts again.
    assert fs.update(FailsafeInputs(**AIR, gcs_seen=True, gcs_silence_s=11.0), 0.01) == []
    assert fs.update(FailsafeInputs(**AIR, gcs_seen=True, gcs_silence_s=0.5), 0.01) == []
    assert names(fs.update(FailsafeInputs(**AIR, gcs_seen=True, gcs_silence_s=12.0), 0.01)) \
        == ["datalink"]


def test_data_link_loss_disabled_by_default():
    fs = Failsafe()
    assert fs.update(FailsafeInputs(**AIR, gcs_seen=True, gcs_silence_s=1e6), 0.01) == []


def test_battery_levels_escalate_with_com_low_bat_act_3_and_never_fall_back_in_flight():
    fs = Failsafe(FailsafeParams(bat_action=3))
    seq = []
    for frac in (0.5, 0.14, 0.2, 0.06, 0.08, 0.04):
        seq += [(t.name, t.action) for t in fs.update(FailsafeInputs(**AIR, battery_frac=frac),
                                                      0.01)]
    assert seq == [("battery_low", Action.WARN), ("battery_critical", Action.RTL),
                   ("battery_emergency", Action.LAND)]
    assert fs.emergency


def test_battery_action_2_lands_at_critical_and_0_only_warns():
    land = Failsafe(FailsafeParams(bat_action=2))
    assert [t.action for t in land.update(FailsafeInputs(**AIR, battery_frac=0.06), 0.01)] \
        == [Action.LAND]
    warn = Failsafe(FailsafeParams(bat_action=0))
    assert [t.action for t in warn.update(FailsafeInputs(**AIR, battery_frac=0.04), 0.01)] \
        == [Action.WARN]
    assert not warn.any_active and warn.prearm_failure() == ""


def test_unknown_battery_is_no_failsafe():
    fs = Failsafe()
    assert fs.update(FailsafeInputs(**AIR, battery_frac=math.nan), 0.01) == []


def test_fence_breach_uses_gf_action_and_blocks_arming_on_the_ground():
    fs = Failsafe(FailsafeParams(gf_action=5))
    started = fs.update(FailsafeInputs(armed=False, in_air=False,
                                       fence_breach="in an exclusion zone"), 0.01)
    assert [(t.name, t.action) for t in started] == [("fence", Action.LAND)]
    assert fs.prearm_failure() == "Arming denied: in an exclusion zone"
    fs.update(FailsafeInputs(armed=False, in_air=False), 0.01)
    assert fs.prearm_failure() == ""
    none = Failsafe(FailsafeParams(gf_action=0))
    assert none.update(FailsafeInputs(**AIR, fence_breach="outside the fence"), 0.01) == []


def test_position_loss_lands_after_com_pos_fs_delay_only_where_a_position_is_needed():
    fs = Failsafe(FailsafeParams(pos_loss_s=1.0))
    lost = FailsafeInputs(**AIR, position_ok=False)
    out = []
    for _ in range(99):
        out += fs.update(lost, 0.01)
    assert out == []                                   # 0.99 s
    assert [(t.name, t.action) for t in fs.update(lost, 0.01)] == [("position", Action.LAND)]
    other = Failsafe(FailsafeParams(pos_loss_s=0.0))
    assert other.update(FailsafeInputs(**AIR, position_ok=False, needs_position=False),
                        0.01) == []


def test_a_motor_is_degraded_then_lost_after_qs_mot_det_t_and_stays_declared():
    fs = Failsafe(FailsafeParams(motor_detect_s=0.1))
    healthy = (1.0, 0.98, math.nan, 1.02)
    for _ in range(50):
        assert fs.update(FailsafeInputs(**AIR, motor_eff=healthy), 0.01) == []
    half = (1.0, 0.5, 1.0, 1.0)
    out = []
    for _ in range(10):
        out += fs.update(FailsafeInputs(**AIR, motor_eff=half), 0.01)
    assert [(t.name, t.reason, t.motor) for t in out] == [("motor_degraded", "motor 2 degraded", 2)]
    dead = (1.0, 0.05, 1.0, 1.0)
    out = []
    for _ in range(10):
        out += fs.update(FailsafeInputs(**AIR, motor_eff=dead), 0.01)
    assert [(t.name, t.motor_lost, t.action) for t in out] == [("motor_lost", True, Action.LAND)]
    # Declared until reset, whatever the estimate says afterwards (it stops judging a rotor
    # commanded to nothing).
    assert fs.update(FailsafeInputs(**AIR, motor_eff=healthy), 0.01) == []
    assert fs.motor_failed is not None and fs.emergency


def test_motors_are_not_judged_on_the_ground_or_with_fd_act_en_0():
    fs = Failsafe(FailsafeParams(motor_detect_s=0.05))
    for _ in range(20):
        assert fs.update(FailsafeInputs(armed=True, in_air=False, motor_eff=(0.0,) * 4), 0.01) \
            == []
    off = Failsafe(FailsafeParams(motor_detect=0, motor_detect_s=0.05))
    for _ in range(20):
        assert off.update(FailsafeInputs(**AIR, motor_eff=(0.0,) * 4), 0.01) == []


def test_termination_is_the_most_severe_and_latches():
    fs = Failsafe(FailsafeParams(gf_action=2))
    started = fs.update(FailsafeInputs(**AIR, terminate=True, fence_breach="outside the fence"),
                        0.01)
    assert [t.action for t in started] == [Action.TERMINATE, Action.HOLD]
    fs.update(FailsafeInputs(**AIR), 0.01)
    assert fs.terminated and "termination" in fs.active
