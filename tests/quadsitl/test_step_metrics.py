"""Step-response metrics (the NMPC chapter's definitions) on hand-computed synthetic responses."""
from __future__ import annotations

import math

import numpy as np
import pytest

from quadsitl.step_metrics import (itae, overshoot_pct, recovery, rise_time, settling_time,
                                   steady_state_error, step_metrics)

T_FIRST = 0.5


def first_order():
    """y = 1 − exp(−t/T), T = 0.5 s, sampled every ms for 10 s."""
    t = np.linspace(0.0, 10.0, 10001)
    return t, 1.0 - np.exp(-t / T_FIRST)


def triangle(sign: float = 1.0):
    """Rises at 1.3/s to 1.3 at t = 1 s, falls at 0.6/s to 1.0 at t = 1.5 s, then holds (3 s),
    sampled every 10 ms; ``sign`` = −1 mirrors it into a negative step."""
    t = np.linspace(0.0, 3.0, 301)
    y = np.where(t <= 1.0, 1.3 * t, np.where(t <= 1.5, 1.3 - 0.6 * (t - 1.0), 1.0))
    return t, sign * y


def test_first_order_rise_time_is_t_ln10_to_the_sample():
    t, y = first_order()
    # 1 − e^(−t/T) = 0.9 at t = T·ln 10 = 1.15129 s; the first sample at or beyond is 1.152 s
    assert rise_time(t, y, 1.0) == pytest.approx(1.152, abs=1e-9)


def test_first_order_settles_into_2_percent_at_t_ln50():
    t, y = first_order()
    # e^(−t/T) ≤ 0.02 from t = T·ln 50 = 1.95601 s → first sample inside for good: 1.957 s
    assert settling_time(t, y, 1.0) == pytest.approx(1.957, abs=1e-9)


def test_first_order_has_no_overshoot_and_no_steady_state_error():
    t, y = first_order()
    assert overshoot_pct(t, y, 1.0) == 0.0
    # mean of e^(−t/T) over the last second: below e^(−18) ≈ 1.5e−8
    assert abs(steady_state_error(t, y, 1.0)) < 2e-8


def test_first_order_itae_is_t_squared():
    t, y = first_order()
    # ∫0^10 t·e^(−t/T) dt = T²·(1 − (1 + 10/T)·e^(−10/T)) = 0.25·(1 − 21·e^(−20))
    exact = T_FIRST ** 2 * (1.0 - (1.0 + 10.0 / T_FIRST) * math.exp(-10.0 / T_FIRST))
    assert itae(t, y, 1.0) == pytest.approx(exact, rel=1e-5)


def test_triangle_overshoot_rise_and_settling():
    t, y = triangle()
    m = step_metrics(t, y, 1.0)
    # 1.3·t ≥ 0.9 from t = 0.692 s → sample 0.70 s; peak 1.3 → 30 %
    assert m.rise_time_s == pytest.approx(0.70, abs=1e-9)
    assert m.overshoot_pct == pytest.approx(30.0, abs=1e-9)
    # falls into ≤ 1.02 when 1.3 − 0.6·(t − 1) ≤ 1.02 ⇔ t ≥ 1.4667 → sample 1.47 s
    assert m.settling_time_s == pytest.approx(1.47, abs=1e-9)
    assert m.steady_state_error == 0.0


def test_triangle_itae_by_pieces():
    t, y = triangle()
    a = 1.0 / 1.3                                   # where the rise crosses the setpoint
    i1 = a * a / 2.0 - 1.3 * a ** 3 / 3.0           # ∫0^a t·(1 − 1.3t)
    i2 = 1.3 * (1.0 - a ** 3) / 3.0 - (1.0 - a * a) / 2.0   # ∫a^1 t·(1.3t − 1)
    i3 = 0.9 * (1.5 ** 2 - 1.0) / 2.0 - 0.6 * (1.5 ** 3 - 1.0) / 3.0   # ∫1^1.5 t·(0.9 − 0.6t)
    assert i1 + i2 + i3 == pytest.approx(0.21807, abs=1e-5)
    assert itae(t, y, 1.0) == pytest.approx(i1 + i2 + i3, abs=2e-4)   # trapezoid, 10 ms


def test_negative_step_uses_the_step_direction():
    t, y = triangle(-1.0)
    m = step_metrics(t, y, -1.0)
    assert m.overshoot_pct == pytest.approx(30.0, abs=1e-9)
    assert m.rise_time_s == pytest.approx(0.70, abs=1e-9)
    assert m.settling_time_s == pytest.approx(1.47, abs=1e-9)


def test_step_at_a_later_time_measures_from_the_step_and_its_initial_value():
    t, y = triangle()
    # the same response shifted by 2 s after a constant 5 before, stepping 5 → 6
    t2 = np.concatenate([np.linspace(0.0, 1.99, 200), t + 2.0])
    y2 = np.concatenate([np.full(200, 5.0), y + 5.0])
    m = step_metrics(t2, y2, 6.0, t0=2.0)
    assert m.rise_time_s == pytest.approx(0.70, abs=1e-9)
    assert m.overshoot_pct == pytest.approx(30.0, abs=1e-9)
    assert m.settling_time_s == pytest.approx(1.47, abs=1e-9)


def test_a_response_still_oscillating_at_the_end_has_no_settling_time():
    t = np.linspace(0.0, 5.0, 501)
    y = 1.0 + 0.1 * np.cos(2.0 * math.pi * t)     # ends at 1.1, outside ±0.02
    assert math.isnan(settling_time(t, y, 1.0, y0=0.0))


def test_a_too_short_final_stay_in_the_band_can_be_refused():
    t = np.linspace(0.0, 5.0, 501)
    y = np.where(t < 4.8, 1.5, 1.0)               # inside only for the last 0.2 s
    assert settling_time(t, y, 1.0, y0=0.0) == pytest.approx(4.8, abs=1e-9)
    assert math.isnan(settling_time(t, y, 1.0, y0=0.0, min_hold_s=0.5))


def test_a_response_that_never_gets_there_has_no_rise_time():
    t = np.linspace(0.0, 5.0, 501)
    y = 0.5 * (1.0 - np.exp(-t))
    assert math.isnan(rise_time(t, y, 1.0))


def test_steady_state_error_is_setpoint_minus_the_tail_mean():
    t = np.linspace(0.0, 4.0, 401)
    y = np.where(t < 3.0, 0.0, np.where(t < 3.5, 0.9, 0.95))
    # last second: t ≥ 3.0 → 50 samples of 0.9 (3.00 … 3.49) and 51 of 0.95 (3.50 … 4.00)
    expected = 1.0 - (50 * 0.9 + 51 * 0.95) / 101
    assert steady_state_error(t, y, 1.0, tail_s=1.0) == pytest.approx(expected, abs=1e-12)


def test_recovery_after_a_disturbance():
    # regulating at 10; at t = 5 s the output jumps to 11 and decays back linearly in 0.5 s
    t = np.linspace(0.0, 8.0, 801)
    y = np.where(t < 5.0, 10.0, np.where(t < 5.5, 11.0 - 2.0 * (t - 5.0), 10.0))
    r = recovery(t, y, 10.0, 5.0, ref_size=10.0)
    assert r.peak_deviation == pytest.approx(1.0)
    # within 2 % of 10 (0.2): 1 − 2(t − 5) ≤ 0.2 ⇔ t ≥ 5.4 → 0.40 s (first sample inside)
    assert r.recovery_time_s == pytest.approx(0.40, abs=1e-9)


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError):
        step_metrics([0.0, 1.0], [0.0], 1.0)
    with pytest.raises(ValueError):
        step_metrics([0.0, 1.0, 2.0], [0.0, 1.0, 1.0], 1.0, t0=5.0)
