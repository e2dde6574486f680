"""``QGC WPL 110`` text missions (``.waypoints``, as QGroundControl, MAVProxy and Mission Planner
write them) ↔ :class:`MissionPlan`.

One item per line, tab-separated: index, current, frame, command, param1–4, x (lat), y (lon),
z (alt), autocontinue. Line 0 is the home position (MAV_CMD_NAV_WAYPOINT, frame GLOBAL, AMSL
altitude); on PX4 it is not uploaded, so file index N is mission seq N − 1. The format carries
only flight-plan items: fences and rally points need a ``.plan``.
"""
from __future__ import annotations

import math

from gcs_scripts.mission_plan import (FRAME_GLOBAL, NAV_WAYPOINT, HomePosition, MissionFileError,
                                      MissionPlan, check_command_and_frame, check_item,
                                      coordinate_e7, e7_to_degrees)
from quadsitl.mission_item import GLOBAL_FRAMES, MISSION_TYPE_MISSION, MissionItem

HEADER = "QGC WPL 110"
COLUMNS = ("index", "current", "frame", "command", "param1", "param2", "param3", "param4",
           "x/latitude", "y/longitude", "z/altitude", "autocontinue")


def parse_wpl(text: str, path: str) -> MissionPlan:
    lines = text.splitlines()
    if not lines or lines[0].strip() != HEADER:
        got = lines[0].strip() if lines else ""
        raise MissionFileError(f"{path}: line 1: expected the header {HEADER!r}, got {got!r}")
    home: HomePosition | None = None
    items: list[MissionItem] = []
    expected_index = 0
    for number, raw in enumerate(lines[1:], start=2):
        line = raw.rstrip("\r\n")
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        where = f"{path}: line {number}"
        cols = line.split("\t")
        if len(cols) != len(COLUMNS):
            raise MissionFileError(f"{where}: expected {len(COLUMNS)} tab-separated columns "
                                   f"({', '.join(COLUMNS)}), got {len(cols)}")
        index, current, frame, command = (_int(c, name, where) for c, name in
                                          zip(cols[:4], COLUMNS[:4]))
        params = [_float(c, name, where) for c, name in zip(cols[4:11], COLUMNS[4:11])]
        autocontinue = _int(cols[11], COLUMNS[11], where)
        if index != expected_index:
            raise MissionFileError(f"{where}: index {index} out of order, expected "
                                   f"{expected_index}")
        expected_index += 1
        if index == 0:
            home = _home(command, frame, params[4:7], where)
            continue
        check_command_and_frame(command, frame, MISSION_TYPE_MISSION, where)
        x, y = _xy(frame, params[4], params[5], where)
        item = MissionItem(index - 1, frame, command, current, autocontinue, *params[:4], x, y,
                           params[6], MISSION_TYPE_MISSION)
        check_item(item, MISSION_TYPE_MISSION, where)
        items.append(item)
    if home is None:
        raise MissionFileError(f"{path}: no home line (index 0) after the header")
    return MissionPlan(items, (), (), home)


def _int(text: str, name: str, where: str) -> int:
    try:
        return int(text.strip())
    except ValueError:
        raise MissionFileError(f"{where}: {name} must be an integer, got {text!r}") from None


def _float(text: str, name: str, where: str) -> float:
    try:
        return float(text.strip())
    except ValueError:
        raise MissionFileError(f"{where}: {name} must be a number, got {text!r}") from None


def _xy(frame: int, x: float, y: float, where: str) -> tuple[int, int]:
    """Columns 9/10 as MISSION_ITEM_INT x/y: degE7 in global frames, else plain integers."""
    if frame in GLOBAL_FRAMES:
        try:
            return coordinate_e7(x, 90.0, "latitude"), coordinate_e7(y, 180.0, "longitude")
        except ValueError as exc:
            raise MissionFileError(f"{where}: {exc}") from None
    for value, name in ((x, "x"), (y, "y")):
        if not math.isfinite(value) or value != int(value):
            raise MissionFileError(f"{where}: {name} must be a whole number in frame {frame} "
                                   f"(MISSION_ITEM_INT carries it as an integer), got {value!r}")
    return int(x), int(y)


def _home(command: int, frame: int, lat_lon_alt: list[float], where: str) -> HomePosition:
    if command != NAV_WAYPOINT or frame != FRAME_GLOBAL:
        raise MissionFileError(f"{where}: line 0 is the home position: command {NAV_WAYPOINT} "
                               f"in frame {FRAME_GLOBAL} (AMSL), got command {command} in "
                               f"frame {frame}")
    home = HomePosition(*lat_lon_alt)
    home.check(where)
    return home


def _number(value: float) -> str:
    # Shortest text that reads back to the same double (NaN as "nan", which QGC reads too).
    return "nan" if math.isnan(value) else repr(float(value))


def format_wpl(plan: MissionPlan, where: str = "plan") -> str:
    plan.check(where)
    if plan.fence or plan.rally:
        raise MissionFileError(f"{where}: {HEADER} holds flight-plan items only; save fence "
                               f"and rally items in a .plan file")
    home = plan.home or HomePosition(0.0, 0.0, 0.0)
    rows = [HEADER, "\t".join(["0", "1", str(FRAME_GLOBAL), str(NAV_WAYPOINT), "0", "0", "0", "0",
                               _number(home.lat_deg), _number(home.lon_deg),
                               _number(home.alt_amsl_m), "1"])]
    for item in plan.mission:
        if item.frame in GLOBAL_FRAMES:
            x, y = _number(e7_to_degrees(item.x)), _number(e7_to_degrees(item.y))
        else:
            x, y = str(item.x), str(item.y)
        rows.append("\t".join([str(item.seq + 1), str(item.current), str(item.frame),
                               str(item.command), _number(item.param1), _number(item.param2),
                               _number(item.param3), _number(item.param4), x, y,
                               _number(item.z), str(item.autocontinue)]))
    return "\n".join(rows) + "\n"
