"""Fixtures for the autopilot's end-to-end tests."""
from __future__ import annotations

import pytest

from tests.stack import Vehicle


@pytest.fixture
def vehicle_factory(spawn):
    """``vehicle_factory(sim_args=…, ap_args=…)`` starts a vehicle; all are closed at the end."""
    made = []

    def make(**kwargs) -> Vehicle:
        v = Vehicle.start(spawn, **kwargs)
        made.append(v)
        return v

    yield make
    failures = []
    for v in made:
        try:
            v.close()          # and no disarm in the air (Vehicle.assert_no_mid_air_disarm)
        except AssertionError as exc:
            failures.append(str(exc))
    assert not failures, failures
