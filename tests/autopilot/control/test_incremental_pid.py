"""Incremental PID (the predictive-PID paper): hand-worked increments, equality with the positional
form on the predictive-PID paper's pitch channel, limits without windup, bumpless init, landed and
bad samples."""
from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.control.channel_models import ChannelModel, LinearChannelPlant
from autopilot.control.incremental_pid import IncrementalPid, IncrementalPidParams

INF = 1e9


def pid(**kw) -> IncrementalPid:
    base = dict(kp=1.2, ki=0.5, kd=0.1, out_min=-INF, out_max=INF, rate_max=0.0, d_on_meas=0)
    base.update(kw)
    return IncrementalPid(IncrementalPidParams(**base))


def test_increments_are_the_papers_formula_with_dt_scaled_gains():
    # the predictive-PID paper: Δu = Kp·Δe + Ki·e + Kd·(e − 2e₁ + e₂) with per-sample
    # Ki = ki·dt = 0.25 and Kd = kd/dt = 0.2 at dt = 0.5 s; errors 1, 0.5, 0.2 from rest
    # (e₋₁ = e₋₂ = 0)
    c = pid()
    assert c.update(1.0, 0.0, 0.5) == pytest.approx(1.2 + 0.25 + 0.2)           # 1.65
    assert c.update(1.0, 0.5, 0.5) == pytest.approx(1.65 - 0.6 + 0.125 - 0.3)   # 0.875
    assert c.update(1.0, 0.8, 0.5) == pytest.approx(0.875 - 0.36 + 0.05 + 0.04)  # 0.605
    st = c.status()
    assert (st.du_p, st.du_i, st.du_d) == pytest.approx((-0.36, 0.05, 0.04))


def positional(kp, ki, kd, e, dts, rate=None):
    """u_k = kp·e_k + ki·Σ e_j·dt_j + kd·(e_k − e_{k−1})/dt_k  (or − kd·ẏ_k), from rest."""
    out, integ, e1 = [], 0.0, 0.0
    for k, (ek, dt) in enumerate(zip(e, dts)):
        integ += ki * ek * dt
        d = -kd * rate[k] if rate is not None else kd * (ek - e1) / dt
        out.append(kp * ek + integ + d)
        e1 = ek
    return out


def closed_loop(law, dts, setpoint):
    plant = LinearChannelPlant(ChannelModel(name="pitch", inertia=0.018, tau_s=0.03))
    us, es, rates = [], [], []
    for dt in dts:
        es.append(setpoint - plant.y)
        rates.append(plant.ydot)
        u = law(setpoint, plant.y, plant.ydot, dt)
        us.append(u)
        plant.step(u, dt)
    return np.array(us), es, rates


@pytest.mark.parametrize("dts", [np.full(750, 0.004),
                                 np.tile([0.004, 0.006, 0.003], 250)])   # varying dt too
def test_incremental_and_positional_forms_give_the_same_outputs_on_the_pitch_channel(dts):
    kp, ki, kd, sp = 5.0, 0.5, 0.5, math.radians(10.0)
    c = pid(kp=kp, ki=ki, kd=kd)
    u_inc, e, _ = closed_loop(lambda w, y, yd, dt: c.update(w, y, dt), dts, sp)
    # the positional law on its own copy of the plant
    state = {"i": 0.0, "e1": 0.0}

    def pos_law(w, y, yd, dt):
        ek = w - y
        state["i"] += ki * ek * dt
        u = kp * ek + state["i"] + kd * (ek - state["e1"]) / dt
        state["e1"] = ek
        return u
    u_pos, e_pos, _ = closed_loop(pos_law, dts, sp)
    assert np.abs(u_inc - u_pos).max() < 1e-9
    assert np.abs(np.array(e) - np.array(e_pos)).max() < 1e-12
    assert abs(u_inc).max() > 1.0          # a real transient, not a trivial sequence
    assert positional(kp, ki, kd, e, dts) == pytest.approx(list(u_inc), abs=1e-9)


def test_derivative_on_measurement_matches_the_positional_form_too():
    kp, ki, kd, sp = 5.0, 0.5, 0.5, math.radians(10.0)
    dts = np.full(500, 0.004)
    c = pid(kp=kp, ki=ki, kd=kd, d_on_meas=1)
    u_inc, e, rates = closed_loop(lambda w, y, yd, dt: c.update(w, y, dt, yd), dts, sp)
    assert positional(kp, ki, kd, e, dts, rates) == pytest.approx(list(u_inc), abs=1e-9)


def test_derivative_on_measurement_has_no_setpoint_kick():
    c = pid(kp=0.0, ki=0.0, kd=1.0, d_on_meas=1)
    assert c.update(10.0, 0.0, 0.01, 0.0) == 0.0
    e = pid(kp=0.0, ki=0.0, kd=1.0, d_on_meas=0)
    assert e.update(10.0, 0.0, 0.01) == pytest.approx(1000.0)    # kd·Δe/dt


def test_output_clamp_stops_integration_and_releases_at_once():
    c = pid(kp=0.0, ki=2.0, kd=0.0, out_max=1.0)
    outs = [c.update(1.0, 0.0, 0.1) for _ in range(30)]           # +0.2 per step
    assert outs[:5] == pytest.approx([0.2, 0.4, 0.6, 0.8, 1.0])
    assert outs[-1] == 1.0 and c.status().clamped
    # the error reverses: the very next output leaves the limit (nothing wound up)
    assert c.update(-1.0, 0.0, 0.1) == pytest.approx(0.8)


def test_rate_limit_cuts_the_increment():
    c = pid(kp=10.0, ki=0.0, kd=0.0, rate_max=1.0)
    assert c.update(1.0, 0.0, 0.1) == pytest.approx(0.1)          # Δu 10 → 1 u/s · 0.1 s
    st = c.status()
    assert st.du_raw == pytest.approx(10.0) and st.clamped
    assert c.update(1.0, 0.0, 0.1) == pytest.approx(0.1)          # no P increment left over


def test_saturation_flags_drop_increments_in_that_direction_only():
    c = pid(kp=0.0, ki=1.0, kd=0.0)
    assert c.update(1.0, 0.0, 0.1, sat_hi=True) == 0.0
    assert c.update(-1.0, 0.0, 0.1, sat_hi=True) == pytest.approx(-0.1)
    assert c.update(-1.0, 0.0, 0.1, sat_lo=True) == pytest.approx(-0.1)


def test_bumpless_init_continues_from_the_given_output_without_a_kick():
    c = pid(kp=3.0, ki=1.0, kd=0.5)
    c.update(1.0, 0.0, 0.01)
    c.bumpless_init(0.7)
    # error 0.3 at the switch: only the integral increment ki·dt·e = 0.003 is added
    assert c.update(1.0, 0.7, 0.01) == pytest.approx(0.703)
    assert c.update(1.0, 0.7, 0.01) == pytest.approx(0.706)


def test_landed_freezes_the_integral_term_only():
    c = pid(kp=2.0, ki=1.0, kd=0.0)
    c.update(1.0, 0.0, 0.1)                                        # 2 + 0.1
    assert c.update(1.0, 0.0, 0.1, landed=True) == pytest.approx(2.1)
    assert c.update(1.0, 0.5, 0.1, landed=True) == pytest.approx(2.1 - 1.0)   # P still acts
    assert c.update(1.0, 0.5, 0.1) == pytest.approx(1.1 + 0.05)


@pytest.mark.parametrize("bad", [dict(setpoint=math.nan), dict(measurement=math.inf),
                                 dict(dt_s=math.nan), dict(dt_s=0.0),
                                 dict(measurement_rate=math.nan)])
def test_non_finite_inputs_hold_the_output_and_the_history(bad):
    a, b = pid(d_on_meas=1), pid(d_on_meas=1)
    for c in (a, b):
        c.update(1.0, 0.0, 0.01, 0.0)
    good = dict(setpoint=1.0, measurement=0.2, dt_s=0.01, measurement_rate=0.5)
    held = a.update(**{**good, **bad})
    assert held == b.output and not a.status().valid
    # afterwards it continues exactly as the twin that never saw the bad sample
    assert a.update(**good) == pytest.approx(b.update(**good), abs=1e-15)


def test_limits_must_be_ordered():
    with pytest.raises(ValueError):
        pid(out_min=1.0, out_max=0.0)
