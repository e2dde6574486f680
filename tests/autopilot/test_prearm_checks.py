"""Pre-arm checks on the real stack: each failing check refuses arming with its reason (in the
COMMAND_ACK result, a STATUSTEXT and SYS_STATUS's pre-arm bit); clearing it allows arming."""
from __future__ import annotations

import pytest

from quadsitl.modes import FlightMode
from gcs_scripts import mission_client
from gcs_scripts.link import Link
from quadsitl.mission_item import MISSION_TYPE_FENCE, MissionItem
from tests.stack import MAV, Vehicle

pytestmark = [pytest.mark.integration, pytest.mark.slow]
PREARM_BIT = MAV.MAV_SYS_STATUS_PREARM_CHECK


def prearm_bit(v: Vehicle) -> bool:
    return bool(v.last["SYS_STATUS"].onboard_control_sensors_health & PREARM_BIT)


def refused(v: Vehicle, reason: str) -> None:
    """Arming is refused with ``reason``, and SYS_STATUS says pre-arm fails."""
    v.wait(lambda: "SYS_STATUS" in v.last and not prearm_bit(v), 30, "pre-arm failing")
    # Other checks may fail first while the estimator settles after the fault: ask again
    # until this one is the reason; every attempt must be refused.
    for _ in range(60):
        v.texts.clear()
        result = v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert result in (MAV.MAV_RESULT_DENIED, MAV.MAV_RESULT_TEMPORARILY_REJECTED)
        try:
            v.wait(lambda: any(reason in t for t in v.texts), 1.0, f"the reason {reason!r}")
            break
        except AssertionError:
            continue
    else:
        raise AssertionError(f"arming never refused for {reason!r}; last texts {v.texts}")
    assert not v.armed and not prearm_bit(v)


def allowed(v: Vehicle, disarm: bool = True) -> None:
    """With the cause gone, arming works (then disarm again for the next check)."""
    v.wait_prearm_ok(60)
    v.texts.clear()
    result = v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert result == MAV.MAV_RESULT_ACCEPTED, v.texts
    v.wait(lambda: v.armed, 10, "armed")
    if not disarm:
        return
    assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0) == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: not v.armed, 10, "disarmed")


def link(v: Vehicle) -> Link:
    return Link(conn=v.gcs, url="test", target_system=v.sysid, target_component=1)


def test_each_failing_check_refuses_arming_with_its_reason_until_cleared(vehicle_factory):
    v = vehicle_factory(sim_args=("--param", "SIM_BAT_START=14"))
    # Battery at 14 %, below BAT_LOW_THR (15 %).
    refused(v, "Preflight Fail: battery low")
    v.set_param("BAT_LOW_THR", 0.13)
    allowed(v)

    # A sensor fails: the compass stops sending.
    v.set_sim_param("SIM_MAG_FAIL", 1)
    refused(v, "Preflight Fail: compass not healthy")
    v.set_sim_param("SIM_MAG_FAIL", 0)
    allowed(v)

    # Too few satellites for a trustworthy fix.
    v.set_sim_param("SIM_GPS_SATS", 4)
    refused(v, "GPS satellites 4 < 6")
    v.set_sim_param("SIM_GPS_SATS", 12)
    allowed(v)

    # Inside an exclusion zone of the uploaded fence.
    hp = v.last.get("HOME_POSITION") or v.wait_message("HOME_POSITION")
    zone = [MissionItem(0, MAV.MAV_FRAME_GLOBAL_INT, MAV.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
                        param1=30.0, x=hp.latitude, y=hp.longitude,
                        mission_type=MISSION_TYPE_FENCE)]
    mission_client.upload(link(v), zone, mission_type=MISSION_TYPE_FENCE)
    refused(v, "Arming denied: in an exclusion zone")
    mission_client.clear(link(v), mission_type=MISSION_TYPE_FENCE)
    allowed(v)

    # Arming in MISSION needs a mission: select MISSION with one, then clear it.
    mission = [MissionItem(0, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV.MAV_CMD_NAV_WAYPOINT,
                           x=hp.latitude + 500, y=hp.longitude, z=5.0)]
    mission_client.upload(link(v), mission)
    main, sub = FlightMode.MISSION.value
    assert v.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                     main, sub) == MAV.MAV_RESULT_ACCEPTED
    mission_client.clear(link(v))
    v.texts.clear()
    assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_DENIED
    v.wait(lambda: "Arming denied: no valid mission" in v.texts, 5, "the mission reason")
    mission_client.upload(link(v), mission)
    allowed(v, disarm=False)   # armed in MISSION, it takes off: the mission is flying
    v.wait(lambda: v.truth_alt_m() > 1.0, 30, "the mission's takeoff")
