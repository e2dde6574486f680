"""Parameter declarations: checks, tables and the live store."""
from __future__ import annotations

from dataclasses import dataclass

import pytest

from quadsitl.paramspec import (ParamError, ParamStore, from_mapping, param, param_table,
                                with_param)


@dataclass(frozen=True)
class Gains:
    kp: float = param("TST_KP", 2.0, 0.0, 10.0, "1/s", "proportional gain")
    mode: int = param("TST_MODE", 1, 0, 3, "", "a mode switch", is_int=True)


@dataclass(frozen=True)
class Other:
    rate_hz: float = param("TST_RATE", 50.0, 1.0, 400.0, "Hz", "loop rate")


def test_table_maps_mavlink_names_to_fields_with_bounds_and_units():
    table = param_table(Gains)
    assert set(table) == {"TST_KP", "TST_MODE"}
    assert table["TST_KP"].field_name == "kp" and table["TST_KP"].unit == "1/s"
    assert (table["TST_KP"].min, table["TST_KP"].max, table["TST_KP"].default) == (0.0, 10.0, 2.0)


def test_with_param_returns_a_changed_copy_and_checks_the_value():
    g = Gains()
    assert with_param(g, "TST_KP", 3).kp == 3.0 and g.kp == 2.0
    with pytest.raises(ParamError, match="outside"):
        with_param(g, "TST_KP", 11.0)
    with pytest.raises(ParamError, match="integer"):
        with_param(g, "TST_MODE", 1.5)


def test_from_mapping_rejects_unknown_names():
    assert from_mapping(Gains, {"TST_KP": 4.0}).kp == 4.0
    with pytest.raises(ParamError, match="TST_NOPE"):
        from_mapping(Gains, {"TST_NOPE": 1.0})


def test_declarations_reject_long_names_and_defaults_out_of_bounds():
    with pytest.raises(ValueError, match="16 characters"):
        param("TST_A_VERY_LONG_NAME", 1.0, 0.0, 2.0, "", "too long")
    with pytest.raises(ValueError, match="outside"):
        param("TST_X", 5.0, 0.0, 2.0, "", "bad default")


def test_store_sets_by_name_and_keeps_the_old_value_on_error():
    store = ParamStore({"gains": Gains, "other": Other})
    assert store.names == ["TST_KP", "TST_MODE", "TST_RATE"]
    assert store.set("TST_RATE", 100) == 100.0 and store.other.rate_hz == 100.0
    for bad in (float("nan"), float("inf"), 1e9, "7", True):
        with pytest.raises(ParamError):
            store.set("TST_RATE", bad)
    assert store.get("TST_RATE") == 100.0
    assert store.index("TST_RATE") == 2 and "TST_KP" in store


def test_store_refuses_a_name_declared_by_two_components():
    with pytest.raises(ValueError, match="declared twice"):
        ParamStore({"a": Gains, "b": Gains})
