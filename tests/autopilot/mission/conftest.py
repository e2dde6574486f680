"""Fixtures: a fresh store, the protocol over it, and one ground station."""
from __future__ import annotations

import pytest

from autopilot.mission import MissionProtocol, MissionStore
from tests.autopilot.mission.gcs_side import VEHICLE_COMPID, VEHICLE_SYSID, Gcs


@pytest.fixture
def store():
    return MissionStore()


@pytest.fixture
def proto(store):
    return MissionProtocol(store, VEHICLE_SYSID, VEHICLE_COMPID)


@pytest.fixture
def gcs(proto):
    return Gcs(proto)
