"""MAVSDK (the `mavsdk` package's native binding) flies the vehicle as it would a real PX4:
connect on the API link, health all OK, upload a mission, arm, start, finish, RTL, disarm."""
from __future__ import annotations

import asyncio
import math

import pytest

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission import MissionAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.mission import MissionItem, MissionPlan  # noqa: E402

from quadsitl.ports import api_peer_port  # noqa: E402
from tests.conftest import free_instance  # noqa: E402
from tests.stack import autopilot_args, simulator_args  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.slow]
HOME_LAT, HOME_LON = 47.397742, 8.545594


def offset(north_m: float, east_m: float) -> tuple[float, float]:
    return (HOME_LAT + north_m / 111_194.9,
            HOME_LON + east_m / (111_194.9 * math.cos(math.radians(HOME_LAT))))


async def first(gen, predicate, timeout_s: float):
    async def scan():
        async for value in gen:
            if predicate(value):
                return value
    return await asyncio.wait_for(scan(), timeout_s)


async def fly_square_mission(instance: int) -> dict:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{api_peer_port(instance)}")
        system = await sdk.first_autopilot(timeout_s=30.0)
        assert system is not None, "MAVSDK did not discover the autopilot"
        telemetry, action, mission = (TelemetryAsync(system), ActionAsync(system),
                                      MissionAsync(system))
        health = await first(telemetry.subscribe_health(),
                             lambda h: h.is_global_position_ok and h.is_home_position_ok
                             and h.is_local_position_ok and h.is_armable
                             and h.is_gyrometer_calibration_ok
                             and h.is_accelerometer_calibration_ok
                             and h.is_magnetometer_calibration_ok, 60)
        items = []
        for north, east in ((10, 0), (10, 10), (0, 10), (0, 0)):
            lat, lon = offset(north, east)
            items.append(MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=5.0,
                                     speed_m_s=5.0, is_fly_through=False, loiter_time_s=0.0,
                                     acceptance_radius_m=1.0))
        await mission.upload_mission(MissionPlan(items))
        downloaded = await mission.download_mission()
        assert len(downloaded.mission_items) == 4
        assert downloaded.mission_items[1].latitude_deg == pytest.approx(offset(10, 10)[0],
                                                                         abs=1e-7)
        await action.arm()
        await mission.start_mission()
        progress = await first(mission.subscribe_mission_progress(),
                               lambda p: p.total == 4 and p.current == 4, 240)
        assert await mission.is_mission_finished()
        at_end = await first(telemetry.subscribe_position(), lambda p: True, 10)
        await action.return_to_launch()
        await first(telemetry.subscribe_armed(), lambda armed: not armed, 300)
        home = await first(telemetry.subscribe_position(), lambda p: True, 10)
        return {"health": health, "progress": progress, "at_end": at_end, "home": home}


def test_mavsdk_uploads_and_flies_a_mission_then_returns_and_disarms(spawn):
    i = free_instance()
    spawn(*autopilot_args(i, "--param", "RTL_RETURN_ALT=10", "--param", "RTL_DESCEND_ALT=6"))
    spawn(*simulator_args(i))
    r = asyncio.run(fly_square_mission(i))
    assert r["at_end"].relative_altitude_m == pytest.approx(5.0, abs=1.0)
    assert r["home"].latitude_deg == pytest.approx(HOME_LAT, abs=2e-5)  # ~2 m
    assert r["home"].longitude_deg == pytest.approx(HOME_LON, abs=3e-5)
    assert abs(r["home"].relative_altitude_m) < 0.5
