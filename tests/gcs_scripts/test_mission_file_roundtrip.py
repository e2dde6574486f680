"""Mission files: .plan and QGC WPL 110 read what QGroundControl/MAVProxy write, and
write(read(f)) keeps every item."""
from __future__ import annotations

import json
import math

import pytest

from gcs_scripts.mission_file import (HomePosition, MissionFileError, MissionPlan,
                                      parse_mission_text, read_mission_file, write_mission_file)
from quadsitl.mission_item import MissionItem
from tests.gcs_scripts.compare import same_items

NAN = math.nan
HOME = HomePosition(47.397742, 8.545594, 488.0)
LAT, LON = 473977420, 85455940


def full_mission() -> list[MissionItem]:
    return [
        MissionItem(0, 6, 22, param4=NAN, x=LAT, y=LON, z=5.0),
        MissionItem(1, 6, 16, param1=2.0, param2=0.5, param4=90.0, x=LAT + 900, y=LON, z=7.5),
        MissionItem(2, 2, 178, param1=1.0, param2=3.25, param3=-1.0),          # DO_CHANGE_SPEED
        MissionItem(3, 3, 19, param1=10.0, param3=2.0, param4=NAN, x=LAT, y=LON + 1300, z=5.0),
        MissionItem(4, 0, 16, autocontinue=0, x=LAT - 12, y=LON - 34, z=493.0),  # AMSL frame
        MissionItem(5, 2, 177, param1=2.0, param2=1.0),                        # DO_JUMP
        MissionItem(6, 2, 112, param1=3.0),                                    # CONDITION_DELAY
        MissionItem(7, 6, 21, param4=NAN, x=LAT, y=LON, z=0.0),
    ]


def full_fence() -> list[MissionItem]:
    square = [(LAT - 1000, LON - 1000), (LAT + 1000, LON - 1000), (LAT + 1000, LON + 1000),
              (LAT - 1000, LON + 1000)]
    hole = [(LAT, LON), (LAT + 100, LON), (LAT, LON + 100)]
    items = [MissionItem(i, 5, 5001, param1=4.0, x=x, y=y, mission_type=1)
             for i, (x, y) in enumerate(square)]
    items += [MissionItem(4 + i, 5, 5002, param1=3.0, x=x, y=y, mission_type=1)
              for i, (x, y) in enumerate(hole)]
    items += [MissionItem(7, 5, 5003, param1=150.0, x=LAT, y=LON, mission_type=1),
              MissionItem(8, 5, 5004, param1=12.5, x=LAT + 500, y=LON, mission_type=1)]
    return items


def full_rally() -> list[MissionItem]:
    return [MissionItem(0, 6, 5100, x=LAT + 2000, y=LON, z=15.0, mission_type=2),
            MissionItem(1, 6, 5100, x=LAT, y=LON - 2000, z=20.0, mission_type=2)]


def test_plan_round_trip_keeps_mission_fence_and_rally_items(tmp_path):
    plan = MissionPlan(full_mission(), full_fence(), full_rally(), HOME, 12.0, 4.0)
    path = tmp_path / "full.plan"
    write_mission_file(plan, path)
    back = read_mission_file(path)
    assert same_items(back.mission, plan.mission)
    assert same_items(back.fence, plan.fence)
    assert same_items(back.rally, plan.rally)
    assert (back.home, back.cruise_speed_mps, back.hover_speed_mps) == (HOME, 12.0, 4.0)
    again = tmp_path / "again.plan"
    write_mission_file(back, again)
    assert again.read_text() == path.read_text()


def test_plan_file_has_qgroundcontrol_layout(tmp_path):
    path = tmp_path / "m.plan"
    write_mission_file(MissionPlan(full_mission(), full_fence(), full_rally(), HOME), path)
    doc = json.loads(path.read_text())
    assert (doc["fileType"], doc["version"], doc["groundStation"]) == ("Plan", 1, "QGroundControl")
    m = doc["mission"]
    assert (m["version"], m["firmwareType"], m["vehicleType"]) == (2, 12, 2)
    assert m["plannedHomePosition"] == [47.397742, 8.545594, 488.0]
    takeoff = m["items"][0]
    assert takeoff == {"type": "SimpleItem", "autoContinue": True, "command": 22,
                       "doJumpId": 1, "frame": 6,
                       "params": [0.0, 0.0, 0.0, None, 47.397742, 8.545594, 5.0],
                       "Altitude": 5.0, "AltitudeMode": 1, "AMSLAltAboveTerrain": None}
    assert "Altitude" not in m["items"][2]           # DO_CHANGE_SPEED has no position
    fence = doc["geoFence"]
    assert [p["inclusion"] for p in fence["polygons"]] == [True, False]
    assert [len(p["polygon"]) for p in fence["polygons"]] == [4, 3]
    assert fence["circles"][1] == {"inclusion": False, "version": 1,
                                   "circle": {"center": [47.397792, 8.545594], "radius": 12.5}}
    assert doc["rallyPoints"]["points"][0] == [47.397942, 8.545594, 15.0]


def test_waypoints_round_trip_keeps_items_and_home(tmp_path):
    mission = full_mission()
    mission[1] = MissionItem(1, 6, 16, current=1, param1=2.0, x=LAT + 900, y=LON, z=7.5)
    plan = MissionPlan(mission, home=HOME)
    path = tmp_path / "m.waypoints"
    write_mission_file(plan, path)
    lines = path.read_text().splitlines()
    assert lines[0] == "QGC WPL 110"
    assert lines[1].split("\t") == ["0", "1", "0", "16", "0", "0", "0", "0", "47.397742",
                                    "8.545594", "488.0", "1"]
    assert lines[2].split("\t")[:4] == ["1", "0", "6", "22"]
    back = read_mission_file(path)
    assert same_items(back.mission, plan.mission) and back.home == HOME
    again = tmp_path / "again.waypoints"
    write_mission_file(back, again)
    assert again.read_text() == path.read_text()


def test_plan_and_waypoints_carry_the_same_mission(tmp_path):
    plan = MissionPlan(full_mission(), home=HOME)
    write_mission_file(plan, tmp_path / "a.plan")
    write_mission_file(read_mission_file(tmp_path / "a.plan"), tmp_path / "a.waypoints")
    assert same_items(read_mission_file(tmp_path / "a.waypoints").mission, plan.mission)


def test_reads_a_plan_as_qgroundcontrol_saves_it():
    text = json.dumps({
        "fileType": "Plan", "groundStation": "QGroundControl", "version": 1,
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "mission": {
            "cruiseSpeed": 15, "firmwareType": 12, "globalPlanAltitudeMode": 1, "hoverSpeed": 5,
            "plannedHomePosition": [47.3977419, 8.5455938, 488.0], "vehicleType": 2,
            "version": 2,
            "items": [
                {"AMSLAltAboveTerrain": None, "Altitude": 50, "AltitudeMode": 1,
                 "autoContinue": True, "command": 22, "doJumpId": 1, "frame": 3,
                 "params": [0, 0, 0, None, 47.3977419, 8.5455938, 50], "type": "SimpleItem"},
                {"autoContinue": True, "command": 20, "doJumpId": 2, "frame": 2,
                 "params": [0, 0, 0, 0, 0, 0, 0], "type": "SimpleItem"},
            ]},
    }, indent=4)
    plan = parse_mission_text(text, "qgc.plan")
    assert plan.mission == (MissionItem(0, 3, 22, param4=plan.mission[0].param4, x=473977419,
                                        y=85455938, z=50.0),
                            MissionItem(1, 2, 20))
    assert math.isnan(plan.mission[0].param4)
    assert plan.home == HomePosition(47.3977419, 8.5455938, 488.0)


def test_reads_waypoints_as_mavproxy_writes_them():
    text = ("QGC WPL 110\n"
            "0\t1\t0\t16\t0.000000\t0.000000\t0.000000\t0.000000\t47.397742\t8.545594\t488.0\t1\n"
            "1\t0\t3\t22\t0.00000000\t0.00000000\t0.00000000\t0.00000000\t47.39774200\t"
            "8.54559400\t10.000000\t1\n"
            "2\t0\t3\t21\t0.00000000\t0.00000000\t0.00000000\t0.00000000\t47.39783200\t"
            "8.54559400\t0.000000\t1\r\n")
    plan = parse_mission_text(text, "mavproxy.txt")
    assert plan.mission == (MissionItem(0, 3, 22, x=LAT, y=LON, z=10.0),
                            MissionItem(1, 3, 21, x=LAT + 900, y=LON, z=0.0))


def test_waypoints_cannot_hold_fence_or_rally(tmp_path):
    plan = MissionPlan(full_mission(), full_fence(), (), HOME)
    with pytest.raises(MissionFileError, match=r"fence\.waypoints: .*\.plan"):
        write_mission_file(plan, tmp_path / "fence.waypoints")
    assert not (tmp_path / "fence.waypoints").exists()


def test_unknown_extension_and_missing_file_are_named(tmp_path):
    with pytest.raises(MissionFileError, match=r"m\.kml: unknown mission file format"):
        write_mission_file(MissionPlan(full_mission(), home=HOME), tmp_path / "m.kml")
    with pytest.raises(MissionFileError, match=r"nope\.plan: cannot read"):
        read_mission_file(tmp_path / "nope.plan")
