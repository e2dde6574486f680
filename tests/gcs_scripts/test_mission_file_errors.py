"""Malformed mission files: each problem is a MissionFileError naming the file and the item
(JSON path) or line, never a traceback or a silently wrong mission."""
from __future__ import annotations

import copy
import json
import re

import pytest

from gcs_scripts.mission_file import MissionFileError, parse_mission_text

PLAN = {
    "fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
    "mission": {
        "version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": 15, "hoverSpeed": 5,
        "plannedHomePosition": [47.397742, 8.545594, 488],
        "items": [
            {"type": "SimpleItem", "autoContinue": True, "command": 22, "doJumpId": 1,
             "frame": 6, "params": [0, 0, 0, None, 47.397742, 8.545594, 5],
             "Altitude": 5, "AltitudeMode": 1, "AMSLAltAboveTerrain": None},
            {"type": "SimpleItem", "autoContinue": True, "command": 16, "doJumpId": 2,
             "frame": 6, "params": [0, 0, 0, None, 47.397832, 8.545594, 5]},
            {"type": "SimpleItem", "autoContinue": True, "command": 21, "doJumpId": 3,
             "frame": 6, "params": [0, 0, 0, None, 47.397832, 8.545594, 0]},
        ]},
    "geoFence": {"version": 2, "polygons": [
        {"inclusion": True, "version": 1,
         "polygon": [[47.39, 8.54], [47.40, 8.54], [47.40, 8.55]]}],
        "circles": [{"inclusion": False, "version": 1,
                     "circle": {"center": [47.3977, 8.5456], "radius": 5}}]},
    "rallyPoints": {"version": 2, "points": [[47.398, 8.546, 10]]},
}


def set_at(doc, path, value):
    *parents, last = path
    for key in parents:
        doc = doc[key]
    if value is DELETE:
        del doc[last]
    else:
        doc[last] = value


DELETE = object()
ITEMS = ("mission", "items")

# (id, path to change, new value, expected text in the error after "bad.plan: ")
PLAN_CASES = [
    ("latitude_above_90", (*ITEMS, 1, "params", 4), 91.0,
     r"mission\.items\[1\]\.params\[4\]: latitude 91.0 deg is outside ±90"),
    ("longitude_below_minus_180", (*ITEMS, 1, "params", 5), -180.5,
     r"mission\.items\[1\]\.params\[5\]: longitude -180.5 deg is outside ±180"),
    ("null_latitude", (*ITEMS, 1, "params", 4), None,
     r"mission\.items\[1\]\.params\[4\]: expected a number, got null"),
    ("string_param", (*ITEMS, 1, "params", 0), "2",
     r"mission\.items\[1\]\.params\[0\]: expected a number or null, got a string"),
    ("six_params", (*ITEMS, 1, "params"), [0, 0, 0, 0, 47.3, 8.5],
     r"mission\.items\[1\]\.params: expected 7 elements, got 6"),
    ("unknown_item_key", (*ITEMS, 1, "speed"), 3,
     r"mission\.items\[1\]: unknown key 'speed'"),
    ("unknown_top_key", ("comment",), "hi", r"unknown key 'comment'"),
    ("unknown_mission_key", ("mission", "author"), "me", r"mission: unknown key 'author'"),
    ("missing_item_key", (*ITEMS, 1, "frame"), DELETE, r"mission\.items\[1\]: missing key 'frame'"),
    ("unsupported_command", (*ITEMS, 1, "command"), 31000,
     r"mission\.items\[1\]: unsupported command 31000"),
    ("unsupported_frame", (*ITEMS, 1, "frame"), 1, r"mission\.items\[1\]: unsupported frame 1"),
    ("position_in_mission_frame", (*ITEMS, 1, "frame"), 2,
     r"mission\.items\[1\]: MAV_CMD_NAV_WAYPOINT carries a position, so its frame must be"),
    ("float_command", (*ITEMS, 1, "command"), 16.0,
     r"mission\.items\[1\]\.command: expected an integer"),
    ("int_autocontinue", (*ITEMS, 1, "autoContinue"), 1,
     r"mission\.items\[1\]\.autoContinue: expected true or false, got an integer 1"),
    ("complex_item", (*ITEMS, 1), {"type": "ComplexItem", "complexItemType": "survey"},
     r"mission\.items\[1\]: ComplexItem 'survey' is not supported"),
    ("altitude_disagrees", (*ITEMS, 0, "Altitude"), 6,
     r"mission\.items\[0\]\.Altitude: 6.0 differs from params\[6\] 5.0"),
    ("terrain_altitude_mode", (*ITEMS, 0, "AltitudeMode"), 3,
     r"mission\.items\[0\]\.AltitudeMode: 3 does not match frame 6"),
    ("wrong_file_type", ("fileType",), "Mission", r"fileType: expected 'Plan', got 'Mission'"),
    ("wrong_mission_version", ("mission", "version"), 1,
     r"mission\.version: expected 2, got 1"),
    ("ardupilot_firmware", ("mission", "firmwareType"), 3,
     r"mission\.firmwareType: 3 is not PX4"),
    ("short_home", ("mission", "plannedHomePosition"), [47.39, 8.54],
     r"mission\.plannedHomePosition: expected 3 elements, got 2"),
    ("negative_hover_speed", ("mission", "hoverSpeed"), -1,
     r"mission\.hoverSpeed: must be > 0 m/s"),
    ("two_vertex_polygon", ("geoFence", "polygons", 0, "polygon"), [[47.39, 8.54], [47.4, 8.54]],
     r"geoFence\.polygons\[0\]\.polygon: a polygon needs ≥ 3 vertices, got 2"),
    ("vertex_latitude", ("geoFence", "polygons", 0, "polygon", 2, 0), -95,
     r"geoFence\.polygons\[0\]\.polygon\[2\]\[0\]: latitude -95.0 deg is outside ±90"),
    ("zero_radius_circle", ("geoFence", "circles", 0, "circle", "radius"), 0,
     r"geoFence\.circles\[0\]\.circle\.radius: must be > 0 m"),
    ("rally_longitude", ("rallyPoints", "points", 0, 1), 200,
     r"rallyPoints\.points\[0\]\[1\]: longitude 200.0 deg is outside ±180"),
    ("items_not_array", (*ITEMS,), {}, r"mission\.items: expected an array, got an object"),
]


@pytest.mark.parametrize("path,value,message", [c[1:] for c in PLAN_CASES],
                         ids=[c[0] for c in PLAN_CASES])
def test_bad_plan_names_file_and_item(path, value, message):
    doc = copy.deepcopy(PLAN)
    set_at(doc, path, value)
    with pytest.raises(MissionFileError) as err:
        parse_mission_text(json.dumps(doc, indent=4), "bad.plan")
    assert re.search("^bad\\.plan: .*" + message, str(err.value)), str(err.value)


def test_the_unmodified_plan_is_valid():
    plan = parse_mission_text(json.dumps(PLAN), "good.plan")
    assert (len(plan.mission), len(plan.fence), len(plan.rally)) == (3, 4, 1)


@pytest.mark.parametrize("text,message", [
    ('{"fileType": "Plan",\n "version": 1,\n "x": NaN}', r"NaN is not JSON"),
    ('{"fileType": "Plan",\n "version": 1,\n', r"line 3 column 1: invalid JSON"),
    ('{"fileType": "Plan", "fileType": "Plan"}', r"key 'fileType' appears twice"),
    ('[]', r"expected an object, got an array"),
], ids=["nan_token", "truncated", "duplicate_key", "not_an_object"])
def test_broken_json_names_file_and_position(text, message):
    with pytest.raises(MissionFileError, match="^bad\\.plan: .*" + message):
        parse_mission_text(text, "bad.plan")


GOOD_WPL = [
    "QGC WPL 110",
    "0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488.0\t1",
    "1\t0\t6\t22\t0\t0\t0\tnan\t47.397742\t8.545594\t5.0\t1",
    "2\t0\t6\t16\t0\t0\t0\tnan\t47.397832\t8.545594\t5.0\t1",
    "3\t0\t6\t21\t0\t0\t0\tnan\t47.397832\t8.545594\t0.0\t1",
]


def replace_column(line: int, column: int, value: str) -> list[str]:
    lines = list(GOOD_WPL)
    cols = lines[line - 1].split("\t")
    cols[column] = value
    lines[line - 1] = "\t".join(cols)
    return lines


WPL_CASES = [
    ("wrong_header", ["QGC WPL 100", *GOOD_WPL[1:]], r"line 1: expected the header 'QGC WPL 110'"),
    ("empty_file", [], r"line 1: expected the header"),
    ("eleven_columns", [*GOOD_WPL[:3], GOOD_WPL[3].rsplit("\t", 1)[0], GOOD_WPL[4]],
     r"line 4: expected 12 tab-separated columns .* got 11"),
    ("spaces_not_tabs", [*GOOD_WPL[:2], GOOD_WPL[2].replace("\t", " "), *GOOD_WPL[3:]],
     r"line 3: expected 12 tab-separated columns"),
    ("text_command", replace_column(3, 3, "WAYPOINT"), r"line 3: command must be an integer"),
    ("decimal_comma", replace_column(4, 4, "1,5"), r"line 4: param1 must be a number, got '1,5'"),
    ("latitude_91", replace_column(4, 8, "91.0"), r"line 4: latitude 91.0 deg is outside ±90"),
    ("longitude_minus_181", replace_column(4, 9, "-181"),
     r"line 4: longitude -181.0 deg is outside ±180"),
    ("unsupported_command", replace_column(4, 3, "999"), r"line 4: unsupported command 999"),
    ("unsupported_frame", replace_column(4, 2, "4"), r"line 4: unsupported frame 4"),
    ("index_out_of_order", replace_column(4, 0, "5"), r"line 4: index 5 out of order, expected 2"),
    ("nan_altitude", replace_column(4, 10, "nan"),
     r"line 4: altitude/param7 must be a finite number"),
    ("infinite_param", replace_column(4, 4, "inf"), r"line 4: param1 must be a number or NaN"),
    ("autocontinue_2", replace_column(4, 11, "2"), r"line 4: autocontinue must be 0 or 1"),
    ("home_not_a_waypoint", replace_column(2, 3, "22"),
     r"line 2: line 0 is the home position"),
    ("home_latitude", replace_column(2, 8, "-90.5"), r"line 2: home latitude -90.5 deg"),
    ("fence_item", replace_column(4, 3, "5001"),
     r"line 4: MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION is a fence item"),
    ("no_home", GOOD_WPL[:1], r"no home line"),
]


@pytest.mark.parametrize("lines,message", [c[1:] for c in WPL_CASES],
                         ids=[c[0] for c in WPL_CASES])
def test_bad_waypoints_name_file_and_line(lines, message):
    with pytest.raises(MissionFileError) as err:
        parse_mission_text("\n".join(lines) + "\n", "bad.waypoints")
    assert re.search("^bad\\.waypoints: .*" + message, str(err.value)), str(err.value)


def test_the_unmodified_waypoints_are_valid():
    assert len(parse_mission_text("\n".join(GOOD_WPL), "good.waypoints").mission) == 3
