"""The one parameter table (autopilot.flight.param_table): built without a vehicle, its
airframe-derived defaults, and the user documentation listing every parameter it holds."""
from __future__ import annotations

import os
import re

import pytest

from autopilot.flight.param_table import PARAM_GROUPS, default_param_store
from quadsitl.airframe import AirframeError
from quadsitl.paramspec import param_table

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(
    os.path.abspath(__file__)))))


def test_the_store_holds_every_group_and_each_name_once():
    store = default_param_store("quad_x_450")
    names = [n for cls in PARAM_GROUPS.values() for n in param_table(cls)]
    assert len(names) == len(set(names))
    assert sorted(names) == store.names
    assert "QS_CTRL" in store and "MPC_THR_HOVER" in store and "EKF2_GPS_P_NOISE" in store


def test_the_cascade_defaults_come_from_the_airframe():
    """MPC_THR_HOVER is the airframe's own hover thrust: a heavier frame hovers higher."""
    light = default_param_store("quad_x_250").get("MPC_THR_HOVER")
    heavy = default_param_store("quad_x_heavy").get("MPC_THR_HOVER")
    assert 0.05 < light < heavy < 0.95


def test_the_parameter_page_lists_every_autopilot_parameter():
    with open(os.path.join(REPO, "docs", "parameters.md"), encoding="utf-8") as f:
        listed = set(re.findall(r"^\| `([A-Z0-9_]+)` \|", f.read(), flags=re.M))
    missing = [n for n in default_param_store("quad_x_450").names if n not in listed]
    assert missing == [], f"docs/parameters.md does not list {missing}"


def test_an_unknown_airframe_is_a_clear_error():
    with pytest.raises(AirframeError, match="unknown airframe 'no_such_frame'"):
        default_param_store("no_such_frame")
