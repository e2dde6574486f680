"""Gyro calibration: the offsets are the still vehicle's mean rate; motion fails it."""
from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.flight.calibration import CAL_DURATION_S, GyroCalibration

DT = 0.004


def run(samples, t0=10.0):
    cal = GyroCalibration(t0)
    steps = []
    for k, g in enumerate(samples):
        steps.append(cal.add(t0 + (k + 1) * DT, g))
        if steps[-1].done:
            break
    return steps


def test_still_vehicle_gives_its_mean_rate_as_offsets():
    rng = np.random.default_rng(1)
    bias = np.array([0.02, -0.01, 0.005])
    samples = bias + rng.normal(0.0, 0.003, (1000, 3))
    steps = run(samples)
    last = steps[-1]
    assert last.done and not last.failure
    n = len(steps)
    assert n == int(round(CAL_DURATION_S / DT))              # stops after 2 s of samples
    np.testing.assert_allclose(last.offsets_radps, samples[:n].mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(last.offsets_radps, bias, atol=0.001)


def test_progress_climbs_from_zero_to_one_hundred():
    steps = run([(0.0, 0.0, 0.0)] * 1000)
    pct = [s.progress_pct for s in steps]
    assert pct == sorted(pct) and pct[0] == 0 and pct[-1] == 100
    assert pct[len(pct) // 2] == pytest.approx(50, abs=1)


def test_a_turn_during_calibration_fails_it():
    samples = [(0.0, 0.0, 0.0)] * 100 + [(0.0, 0.0, 0.5)]
    last = run(samples)[-1]
    assert last.done and "motion" in last.failure and last.offsets_radps == ()


def test_vibration_above_the_scatter_limit_fails_it():
    rng = np.random.default_rng(2)
    last = run(rng.normal(0.0, 0.08, (1000, 3)).clip(-0.19, 0.19))[-1]
    assert last.done and "motion" in last.failure


def test_a_non_finite_sample_fails_it_and_nothing_more_is_taken():
    cal = GyroCalibration(0.0)
    step = cal.add(DT, (math.nan, 0.0, 0.0))
    assert step.done and "finite" in step.failure
    with pytest.raises(RuntimeError):
        cal.add(2 * DT, (0.0, 0.0, 0.0))
