"""DMC (the predictive-PID paper): step model, dynamic matrix and gain by hand, S_uns, the QP, the
prediction, and why integrating plants need more than the textbook output correction."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from autopilot.control.channel_models import ChannelModel, LinearChannelPlant
from autopilot.control.dmc import Dmc, DmcParams, dmc_gain, dynamic_matrix, shift_matrix
from quadsitl.airframe import load_airframe

AF = load_airframe()
PITCH = ChannelModel.for_airframe(AF, "pitch")
DT = 0.004


def test_pitch_channel_comes_from_the_airframe():
    assert (PITCH.inertia, PITCH.tau_s, PITCH.k_act, PITCH.lead_s) == (0.018, 0.03, 1.0, 0.0)
    # the predictive-PID paper's literal form K/(J·τ·s²(τs+1)): K = τ gives the same channel
    assert ChannelModel.from_paper("pitch", 0.03, 0.018, 0.03).b == pytest.approx(PITCH.b)


def test_yaw_channel_carries_the_rotor_reaction_zero():
    yaw = ChannelModel.for_airframe(AF, "yaw")
    # T_z = J_r / (2·d·ω₀) = 6e−5 / (2 · 1.45e−7 · 635.9)
    w0 = math.sqrt(1.5 * 9.80665 / (4 * 9.08e-6))
    assert yaw.lead_s == pytest.approx(6e-5 / (2 * 1.45e-7 * w0))
    assert yaw.lead_s == pytest.approx(0.325, abs=1e-3)


def test_step_coefficients_are_the_sampled_step_response():
    a = PITCH.step_coefficients(0.02, 3)
    b, tau = 1.0 / 0.018, 0.03
    by_hand = [b * (t * t / 2 - tau * t + tau * tau * (1 - math.exp(-t / tau)))
               for t in (0.02, 0.04, 0.06)]
    assert a == pytest.approx(by_hand, rel=1e-12)
    assert a[0] == pytest.approx(0.00210692, abs=1e-8)
    # … and the exact ZOH simulation of the channel under a unit step
    plant = LinearChannelPlant(PITCH)
    sim = []
    for _ in range(3):
        for _ in range(5):
            plant.step(1.0, DT)
        sim.append(plant.y)
    assert sim == pytest.approx(list(a), rel=1e-9)


def test_dynamic_matrix_and_unconstrained_gain_for_p3_m2_by_hand():
    a = np.array([1.0, 3.0, 6.0])
    assert dynamic_matrix(a, 3, 2) == pytest.approx(np.array([[1, 0], [3, 1], [6, 3]]))
    # AᵀA + I = [[47, 21], [21, 11]], det 76, inverse [[11, −21], [−21, 47]] / 76;
    # K = (AᵀA + I)⁻¹Aᵀ: rows [11, 12, 3] / 76 and [−21, −16, 15] / 76
    k, d = dmc_gain(a, 3, 2, q=1.0, r=1.0)
    assert k == pytest.approx(np.array([[11, 12, 3], [-21, -16, 15]]) / 76.0)
    assert d == pytest.approx([11 / 76, 12 / 76, 3 / 76])
    # weights: q = 2, r = 1 → AᵀQA + R = [[93, 42], [42, 21]], det 189
    _, d2 = dmc_gain(a, 3, 2, q=2.0, r=1.0)
    assert d2 == pytest.approx(2.0 * (21 * a - 42 * np.array([0, 1, 3])) / 189.0)


@pytest.mark.parametrize("r, last_row", [(0, [0, 0, 0, 0, 1]), (1, [0, 0, 0, -1, 2]),
                                         (2, [0, 0, 1, -3, 3])])
def test_shift_matrix_last_row_extrapolates_the_integrators(r, last_row):
    s = shift_matrix(5, r)
    assert s[:4] == pytest.approx(np.eye(5, k=1)[:4])
    assert s[4] == pytest.approx(last_row)


def test_shift_of_a_double_integrator_free_response_is_exact():
    squares = np.array([1.0, 4.0, 9.0, 16.0, 25.0])          # (i+1)²
    assert shift_matrix(5, 2) @ squares == pytest.approx([4, 9, 16, 25, 36])
    assert shift_matrix(5, 0) @ squares == pytest.approx([4, 9, 16, 25, 25])   # textbook


def dmc(**kw) -> Dmc:
    limits = {k: kw.pop(k) for k in ("u_min", "u_max", "du_max") if k in kw}
    return Dmc(PITCH, replace(DmcParams(), **kw), **limits)


def test_first_move_from_rest_is_d_times_the_setpoint():
    c = dmc(corr=0, qp=0)
    du = c.plan(0.1, 0.0, 0.0, 0.0)              # free response at rest: ŷ₀ = 0
    assert du == pytest.approx(0.1 * c.d.sum())
    assert c.d == pytest.approx(dmc_gain(c.a, 10, 2, 1.0, 1e-3)[1])


def test_qp_equals_the_closed_form_when_the_bounds_are_slack():
    free, qp = dmc(corr=0, qp=0), dmc(corr=0, qp=2, u_min=-5.0, u_max=5.0, du_max=5.0)
    for w, y in ((0.1, 0.0), (0.1, 0.001), (-0.05, 0.02)):
        a, b = free.plan(w, y, 0.0, 0.0), qp.plan(w, y, 0.0, 0.0)
        assert qp.status().qp_used and qp.status().qp_ok
        assert b == pytest.approx(a, abs=1e-9)
        free.record_move(a)
        qp.record_move(b)


def test_qp_respects_the_input_and_rate_bounds_when_they_bind():
    c = dmc(corr=0, qp=1, u_min=-0.3, u_max=0.3, du_max=0.2)
    unconstrained = dmc(corr=0, qp=0).plan(0.2, 0.0, 0.0, 0.0)
    assert unconstrained > 0.5                               # far outside the bounds
    du = c.plan(0.2, 0.0, 0.0, 0.0)
    st = c.status()
    assert st.bounds_active and st.qp_used and st.qp_ok
    assert du == pytest.approx(0.2, abs=1e-9)                # at the rate bound
    # starting near the input bound, the input bound binds instead
    c2 = dmc(corr=0, qp=1, u_min=-0.3, u_max=0.3, du_max=0.2)
    assert c2.plan(0.2, 0.0, 0.0, 0.25) == pytest.approx(0.05, abs=1e-9)


def test_closed_loop_with_bounds_never_violates_them():
    c = dmc(u_min=-0.25, u_max=0.25, du_max=0.1)
    plant = LinearChannelPlant(PITCH)
    us = []
    for k in range(750):
        if k % 5 == 0:
            us.append(c.update(math.radians(10.0), plant.y, plant.ydot))
        plant.step(c.output, DT)
    us = np.array(us)
    assert us.max() <= 0.25 + 1e-12 and us.min() >= -0.25 - 1e-12
    assert np.abs(np.diff(us)).max() <= 0.1 + 1e-12
    # both bounds were reached, so both were enforced
    assert us.max() == pytest.approx(0.25) and np.abs(np.diff(us)).max() == pytest.approx(0.1)
    assert abs(plant.y - math.radians(10.0)) < 1e-4


def test_prediction_is_exact_on_its_own_model_when_another_controller_moves_the_input():
    # Self-consistency check: the plant IS the DMC's model, so an exact prediction is what the
    # bookkeeping must give — of moves made at arbitrary IMU samples between DMC steps (as the
    # composite's PID makes them). How it fares on a plant that is not its model:
    # test_model_mismatch.py.
    c = dmc(corr=0)
    plant = LinearChannelPlant(PITCH)
    rng = np.random.default_rng(3)
    u, since, worst = 0.0, math.inf, 0.0
    for k in range(400):
        since += DT
        if since >= 0.02 - DT / 2:
            c.plan(0.0, plant.y, plant.ydot, u)
            since = 0.0
            worst = max(worst, abs(c.status().pred_error))
        du = 0.01 * rng.standard_normal() if k < 200 else 0.0
        u += du
        c.record_move(du, since)
        plant.step(u, DT)
    assert worst < 1e-9
    assert abs(plant.y) > 0.01                               # the moves did move the plant


def run_input_disturbance(corr: int, seconds: float = 10.0) -> np.ndarray:
    c = dmc(corr=corr, u_min=-1.0, u_max=1.0)
    plant = LinearChannelPlant(PITCH)
    err = []
    for k in range(int(seconds / DT)):
        if k * DT >= 2.0:
            plant.input_disturbance = 0.05                   # N·m, from t = 2 s
        if k % 5 == 0:
            c.update(0.1, plant.y, plant.ydot)
        plant.step(c.output, DT)
        err.append(0.1 - plant.y)
    return np.array(err)


def test_textbook_correction_cannot_hold_an_integrating_plant_against_a_torque():
    # output-offset correction = IMC of a double integrator: the model's free response drifts
    err = run_input_disturbance(corr=0)
    assert abs(err[-1]) > 0.5


def test_rate_correction_holds_it_with_an_offset():
    err = run_input_disturbance(corr=1)
    assert 1e-3 < abs(err[-1]) < 0.05
    assert np.abs(np.diff(err[-250:])).max() < 1e-9          # settled, with the offset


def test_disturbance_acceleration_correction_is_offset_free_on_its_own_model_plus_a_torque():
    # the mechanism, on the model itself plus a torque step (the offset-free claim on the
    # simulator's rigid body with ±20 % inertia and mass and an unmodelled lag:
    # test_model_mismatch.py)
    err = run_input_disturbance(corr=2)
    assert abs(err[-1]) < 1e-6
    assert np.abs(err[int(2.0 / DT):]).max() < 0.01          # rad, while rejecting it


def test_output_step_disturbance_is_removed_by_every_correction_on_its_own_model():
    # self-consistency: an output offset is exactly what every correction models
    for corr in (0, 1, 2):
        c = dmc(corr=corr, u_min=-1.0, u_max=1.0)
        plant = LinearChannelPlant(PITCH)
        for k in range(1000):
            if k * DT >= 2.0:
                plant.output_disturbance = math.radians(1.0)
            if k % 5 == 0:
                c.update(0.1, plant.y, plant.ydot)
            plant.step(c.output, DT)
        assert abs(plant.y - 0.1) < 1e-6


def test_non_finite_measurement_keeps_time_alignment_and_does_not_move():
    a, b = dmc(corr=0), dmc(corr=0)
    for c in (a, b):
        c.record_move(c.plan(0.1, 0.0, 0.0, 0.0))
    assert a.plan(0.1, math.nan, 0.0, 0.0) == 0.0 and not a.status().valid
    b.plan(0.1, float(b.y_pred[0]), 0.0, 0.0)                # the twin sees the predicted y
    b_next = b.y_pred.copy()
    assert a.y_pred == pytest.approx(b_next, abs=1e-12)


def test_horizons_must_fit():
    with pytest.raises(ValueError):
        dmc(model_n=5, horizon_p=10)
    with pytest.raises(ValueError):
        dmc(horizon_m=4, horizon_p=3)
