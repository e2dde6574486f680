"""gcs_scripts.experiments.metrics on hand-made signals with known answers."""
from __future__ import annotations

import numpy as np
import pytest

from gcs_scripts.experiments.metrics import lag_s


def circle(t):
    """A 3 m circle at 0.8 rad/s (2.4 m/s), positions (n, 2)."""
    t = np.asarray(t, dtype=float)
    return np.column_stack([3.0 * np.cos(0.8 * t), 3.0 * np.sin(0.8 * t)])


@pytest.mark.parametrize("delay_s", [0.0, 0.37, 1.25, -0.2])
def test_lag_of_a_delayed_circle_is_its_delay(delay_s):
    t = np.arange(2.0, 12.0, 0.004)            # 250 Hz samples, off the reference grid
    y = circle(t - delay_s)
    assert lag_s(t, y, circle) == pytest.approx(delay_s, abs=1e-9)


def test_lag_is_found_through_noise_and_an_offset():
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 15.0, 0.004)
    y = circle(t - 0.6) + 0.05 + rng.normal(0.0, 0.1, (len(t), 2))
    assert lag_s(t, y, circle) == pytest.approx(0.6, abs=0.02)
