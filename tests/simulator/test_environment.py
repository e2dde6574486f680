"""Wind and disturbances: steady wind, turbulence spread, step disturbance schedule."""
from __future__ import annotations

import numpy as np
import pytest

from simulator.environment import Environment
from simulator.params import SimParamStore


def test_steady_wind_without_turbulence_is_exactly_the_parameters():
    store = SimParamStore()
    store.set("SIM_WIND_N", 5.0)
    store.set("SIM_WIND_E", -2.0)
    env = Environment(store, np.random.default_rng(0))
    assert env.wind_ned_mps(0.004) == [5.0, -2.0, 0.0]


def test_turbulence_has_the_configured_spread_around_the_steady_wind():
    store = SimParamStore()
    store.set("SIM_WIND_N", 3.0)
    store.set("SIM_WIND_TURB", 1.0)
    store.set("SIM_TURB_TAU", 0.5)
    env = Environment(store, np.random.default_rng(0))
    w = np.array([env.wind_ned_mps(0.004) for _ in range(100_000)])  # 400 s ≫ τ
    assert w[:, 0].mean() == pytest.approx(3.0, abs=0.15)
    assert w[:, 1].std() == pytest.approx(1.0, rel=0.15)


def test_step_disturbance_acts_only_inside_its_window():
    store = SimParamStore()
    store.set("SIM_DIST_FN", 2.0)
    store.set("SIM_DIST_TY", 0.3)
    store.set("SIM_DIST_T0", 5.0)
    store.set("SIM_DIST_DUR", 1.0)
    env = Environment(store, np.random.default_rng(0))
    assert env.disturbance(4.99) == ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert env.disturbance(5.0) == ([2.0, 0.0, 0.0], [0.0, 0.3, 0.0])
    assert env.disturbance(6.0) == ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    store.set("SIM_DIST_DUR", 0.0)
    assert env.disturbance(1000.0)[0] == [2.0, 0.0, 0.0]
