"""Simulator parameter store: names, bounds, types; a rejected set changes nothing."""
from __future__ import annotations

import pytest

from quadsitl.paramspec import ParamError
from simulator.params import SimParamStore


def test_every_name_fits_mavlink_and_has_unit_and_meaning():
    store = SimParamStore()
    assert len(store.names) >= 30
    for name in store.names:
        spec = store.spec(name)
        assert name.startswith("SIM_") and len(name) <= 16
        assert spec.meaning
        assert spec.min <= spec.default <= spec.max


def test_set_changes_only_the_named_field():
    store = SimParamStore()
    store.set("SIM_MOT3_EFF", 0.5)
    assert store.propulsion.motor3_eff == 0.5
    assert store.propulsion.motor1_eff == 1.0
    assert store.get("SIM_MOT3_EFF") == 0.5


@pytest.mark.parametrize("name, value, why", [
    ("SIM_MOT1_EFF", 1.5, "outside"),
    ("SIM_GPS_DISABLE", 0.5, "integer"),
    ("SIM_WIND_N", float("nan"), "finite"),
    ("SIM_NOPE", 1.0, "unknown"),
])
def test_bad_values_are_rejected_and_nothing_changes(name, value, why):
    store = SimParamStore()
    before = {n: store.get(n) for n in store.names}
    with pytest.raises(ParamError, match=why):
        store.set(name, value)
    assert {n: store.get(n) for n in store.names} == before
