"""QGroundControl ``.plan`` files (JSON, fileType "Plan", version 1) ↔ :class:`MissionPlan`.

Layout as QGroundControl writes it for PX4: ``mission`` (version 2) with SimpleItems whose
``params`` are the seven MAV_CMD parameters (lat/lon in degrees, NaN written as null),
``geoFence`` (version 2) with polygons and circles, ``rallyPoints`` (version 2) with
[lat, lon, alt] points. Fence shapes become MAV_CMD_NAV_FENCE_* items (polygons first, then
circles, the order QGroundControl uploads them) and rally points MAV_CMD_NAV_RALLY_POINT items,
so what the file says is exactly what gets uploaded.
"""
from __future__ import annotations

import json
import math

from gcs_scripts.json_checks import JsonReader
from gcs_scripts.mission_plan import (AMSL_FRAMES, FENCE_FRAME, FRAME_MISSION,
                                      NAV_FENCE_CIRCLE_EXCLUSION, NAV_FENCE_CIRCLE_INCLUSION,
                                      NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
                                      NAV_FENCE_POLYGON_VERTEX_INCLUSION, NAV_RALLY_POINT,
                                      RALLY_FRAME, RELATIVE_ALT_FRAMES, HomePosition,
                                      MissionPlan, check_command_and_frame, check_item,
                                      coordinate_e7,
                                      e7_to_degrees, is_positional, polygon_runs)
from quadsitl.mission_item import (GLOBAL_FRAMES, MISSION_TYPE_FENCE, MISSION_TYPE_MISSION,
                                   MISSION_TYPE_RALLY, MissionItem)

FIRMWARE_PX4 = 12
FIRMWARE_GENERIC = 0
VEHICLE_QUADROTOR = 2
# QGroundControlQmlGlobal::AltMode, saved per SimpleItem.
ALT_MODE_RELATIVE = 1
ALT_MODE_ABSOLUTE = 2

TOP_KEYS = {"fileType", "version", "groundStation", "mission", "geoFence", "rallyPoints"}
MISSION_KEYS = {"version", "firmwareType", "vehicleType", "cruiseSpeed", "hoverSpeed",
                "plannedHomePosition", "items"}
# QGroundControl ≥ 4.2 also saves the plan-wide altitude mode; it does not change any item.
MISSION_OPTIONAL_KEYS = {"globalPlanAltitudeMode"}
ITEM_KEYS = {"type", "autoContinue", "command", "doJumpId", "frame", "params"}
ITEM_ALTITUDE_KEYS = {"Altitude", "AltitudeMode", "AMSLAltAboveTerrain"}


# ---- reading ------------------------------------------------------------------------------
def parse_plan(text: str, path: str) -> MissionPlan:
    r = JsonReader(path)
    doc = r.obj(r.parse(text), "", TOP_KEYS)
    r.exact(doc["fileType"], "fileType", "Plan")
    r.exact(doc["version"], "version", 1)
    r.string(doc["groundStation"], "groundStation")

    m = r.obj(doc["mission"], "mission", MISSION_KEYS, MISSION_OPTIONAL_KEYS)
    r.exact(m["version"], "mission.version", 2)
    firmware = r.integer(m["firmwareType"], "mission.firmwareType")
    if firmware not in (FIRMWARE_PX4, FIRMWARE_GENERIC):
        # Other firmwares number and interpret items differently (ArduPilot: seq 0 is home).
        raise r.error("mission.firmwareType", f"{firmware} is not PX4 ({FIRMWARE_PX4}) or "
                                              f"generic ({FIRMWARE_GENERIC})")
    vehicle = r.integer(m["vehicleType"], "mission.vehicleType")
    if vehicle != VEHICLE_QUADROTOR:
        raise r.error("mission.vehicleType", f"{vehicle} is not a quadrotor "
                                             f"({VEHICLE_QUADROTOR})")
    if "globalPlanAltitudeMode" in m:
        r.integer(m["globalPlanAltitudeMode"], "mission.globalPlanAltitudeMode")
    cruise = _positive(r, m["cruiseSpeed"], "mission.cruiseSpeed")
    hover = _positive(r, m["hoverSpeed"], "mission.hoverSpeed")
    home = _home(r, m["plannedHomePosition"], "mission.plannedHomePosition")
    items = [_simple_item(r, v, i) for i, v in
             enumerate(r.array(m["items"], "mission.items"))]

    fence = _fence(r, doc["geoFence"])
    rally = _rally(r, doc["rallyPoints"])
    plan = MissionPlan(items, fence, rally, home, cruise, hover)
    plan.check(path)    # the whole plan once more: fence polygons complete, numbering
    return plan


def _positive(r: JsonReader, value, where: str) -> float:
    v = r.number(value, where)
    if not v > 0:
        raise r.error(where, f"must be > 0 m/s, got {v!r}")
    return v


def _lat_lon(r: JsonReader, lat, lon, where: str, first: int = 0) -> tuple[int, int]:
    """Degrees at ``where[first]``, ``where[first + 1]`` as degE7, range-checked."""
    out = []
    for k, (value, limit, what) in enumerate(((lat, 90.0, "latitude"),
                                              (lon, 180.0, "longitude"))):
        at = f"{where}[{first + k}]"
        try:
            out.append(coordinate_e7(r.number(value, at), limit, what))
        except ValueError as exc:
            raise r.error(at, str(exc)) from None
    return out[0], out[1]


def _home(r: JsonReader, value, where: str) -> HomePosition:
    lat, lon, alt = r.array(value, where, 3)
    x, y = _lat_lon(r, lat, lon, where)
    return HomePosition(e7_to_degrees(x), e7_to_degrees(y), r.number(alt, f"{where}[2]"))


def _simple_item(r: JsonReader, value, index: int) -> MissionItem:
    where = f"mission.items[{index}]"
    if isinstance(value, dict) and value.get("type") == "ComplexItem":
        kind = value.get("complexItemType", "?")
        raise r.error(where, f"ComplexItem {kind!r} is not supported; in QGroundControl use "
                             f"'Convert to simple items' (or fly it as waypoints) and save again")
    v = r.obj(value, where, ITEM_KEYS, ITEM_ALTITUDE_KEYS)
    r.exact(v["type"], f"{where}.type", "SimpleItem")
    autocontinue = r.boolean(v["autoContinue"], f"{where}.autoContinue")
    command = r.integer(v["command"], f"{where}.command")
    frame = r.integer(v["frame"], f"{where}.frame")
    jump_id = r.integer(v["doJumpId"], f"{where}.doJumpId")
    if jump_id < 0:
        raise r.error(f"{where}.doJumpId", f"must be ≥ 0, got {jump_id}")
    params = r.array(v["params"], f"{where}.params", 7)
    check_command_and_frame(command, frame, MISSION_TYPE_MISSION, f"{r.path}: {where}")
    p1_4 = [r.number(p, f"{where}.params[{k}]", null_is_nan=True) for k, p in
            enumerate(params[:4])]
    # params 5–7 travel as MISSION_ITEM_INT x, y (integers) and z: no NaN there.
    if frame in GLOBAL_FRAMES:
        x, y = _lat_lon(r, params[4], params[5], f"{where}.params", first=4)
    else:
        x = _integral(r, params[4], f"{where}.params[4]")
        y = _integral(r, params[5], f"{where}.params[5]")
    z = r.number(params[6], f"{where}.params[6]")
    item = MissionItem(index, frame, command, 0, int(autocontinue), *p1_4, x, y, z,
                       MISSION_TYPE_MISSION)
    check_item(item, MISSION_TYPE_MISSION, f"{r.path}: {where}")
    _check_altitude_keys(r, v, item, where)
    return item


def _integral(r: JsonReader, value, where: str) -> int:
    f = r.number(value, where)
    if f != int(f):
        raise r.error(where, f"must be a whole number (MISSION_ITEM_INT carries it as an "
                             f"integer), got {f!r}")
    return int(f)


def _check_altitude_keys(r: JsonReader, v: dict, item: MissionItem, where: str) -> None:
    """QGroundControl repeats param7 in Altitude and encodes the frame in AltitudeMode; a file
    where they disagree was edited by hand and we cannot tell which one was meant."""
    present = ITEM_ALTITUDE_KEYS & set(v)
    if not present:
        return
    if present != ITEM_ALTITUDE_KEYS:
        raise r.error(where, f"missing key {sorted(ITEM_ALTITUDE_KEYS - present)[0]!r} "
                             "(Altitude, AltitudeMode and AMSLAltAboveTerrain go together)")
    altitude = r.number(v["Altitude"], f"{where}.Altitude")
    mode = r.integer(v["AltitudeMode"], f"{where}.AltitudeMode")
    r.number(v["AMSLAltAboveTerrain"], f"{where}.AMSLAltAboveTerrain", null_is_nan=True)
    expected = (ALT_MODE_RELATIVE if item.frame in RELATIVE_ALT_FRAMES else
                ALT_MODE_ABSOLUTE if item.frame in AMSL_FRAMES else None)
    if mode != expected:
        raise r.error(f"{where}.AltitudeMode", f"{mode} does not match frame {item.frame} "
                      f"(expected {expected}; terrain modes are not supported)")
    if not math.isclose(altitude, item.z, rel_tol=0.0, abs_tol=1e-6):
        raise r.error(f"{where}.Altitude", f"{altitude!r} differs from params[6] {item.z!r}")


def _fence(r: JsonReader, value) -> list[MissionItem]:
    g = r.obj(value, "geoFence", {"version", "circles", "polygons"})
    r.exact(g["version"], "geoFence.version", 2)
    items: list[MissionItem] = []
    for i, poly in enumerate(r.array(g["polygons"], "geoFence.polygons")):
        where = f"geoFence.polygons[{i}]"
        p = r.obj(poly, where, {"inclusion", "polygon", "version"})
        r.exact(p["version"], f"{where}.version", 1)
        command = (NAV_FENCE_POLYGON_VERTEX_INCLUSION if r.boolean(p["inclusion"],
                   f"{where}.inclusion") else NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
        vertices = r.array(p["polygon"], f"{where}.polygon")
        if len(vertices) < 3:
            raise r.error(f"{where}.polygon", f"a polygon needs ≥ 3 vertices, got "
                                              f"{len(vertices)}")
        for k, vertex in enumerate(vertices):
            vw = f"{where}.polygon[{k}]"
            x, y = _lat_lon(r, *r.array(vertex, vw, 2), vw)
            items.append(MissionItem(len(items), FENCE_FRAME, command, param1=float(len(vertices)),
                                     x=x, y=y, mission_type=MISSION_TYPE_FENCE))
    for i, circle in enumerate(r.array(g["circles"], "geoFence.circles")):
        where = f"geoFence.circles[{i}]"
        c = r.obj(circle, where, {"circle", "inclusion", "version"})
        r.exact(c["version"], f"{where}.version", 1)
        command = (NAV_FENCE_CIRCLE_INCLUSION if r.boolean(c["inclusion"], f"{where}.inclusion")
                   else NAV_FENCE_CIRCLE_EXCLUSION)
        shape = r.obj(c["circle"], f"{where}.circle", {"center", "radius"})
        x, y = _lat_lon(r, *r.array(shape["center"], f"{where}.circle.center", 2),
                        f"{where}.circle.center")
        radius = r.number(shape["radius"], f"{where}.circle.radius")
        if not radius > 0:
            raise r.error(f"{where}.circle.radius", f"must be > 0 m, got {radius!r}")
        items.append(MissionItem(len(items), FENCE_FRAME, command, param1=radius, x=x, y=y,
                                 mission_type=MISSION_TYPE_FENCE))
    return items


def _rally(r: JsonReader, value) -> list[MissionItem]:
    g = r.obj(value, "rallyPoints", {"version", "points"})
    r.exact(g["version"], "rallyPoints.version", 2)
    items = []
    for i, point in enumerate(r.array(g["points"], "rallyPoints.points")):
        where = f"rallyPoints.points[{i}]"
        lat, lon, alt = r.array(point, where, 3)
        x, y = _lat_lon(r, lat, lon, where)
        items.append(MissionItem(i, RALLY_FRAME, NAV_RALLY_POINT, x=x, y=y,
                                 z=r.number(alt, f"{where}[2]"), mission_type=MISSION_TYPE_RALLY))
    return items


# ---- writing ------------------------------------------------------------------------------
def format_plan(plan: MissionPlan, where: str = "plan") -> str:
    """The .plan text of ``plan`` (QGroundControl's layout: sorted keys, 4-space indent)."""
    plan.check(where)
    home = plan.home or HomePosition(0.0, 0.0, 0.0)
    doc = {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "mission": {
            "version": 2,
            "firmwareType": FIRMWARE_PX4,
            "vehicleType": VEHICLE_QUADROTOR,
            "cruiseSpeed": plan.cruise_speed_mps,
            "hoverSpeed": plan.hover_speed_mps,
            "plannedHomePosition": [home.lat_deg, home.lon_deg, home.alt_amsl_m],
            "items": [_item_json(item) for item in plan.mission],
        },
        "geoFence": _fence_json(plan.fence, where),
        "rallyPoints": {"version": 2, "points": [
            [e7_to_degrees(p.x), e7_to_degrees(p.y), p.z] for p in plan.rally]},
    }
    return json.dumps(doc, indent=4, sort_keys=True, allow_nan=False) + "\n"


def _nan_to_null(value: float):
    return None if math.isnan(value) else value


def _item_json(item: MissionItem) -> dict:
    if item.frame in GLOBAL_FRAMES:
        p5, p6 = e7_to_degrees(item.x), e7_to_degrees(item.y)
    else:
        p5, p6 = item.x, item.y
    out = {
        "type": "SimpleItem",
        "autoContinue": bool(item.autocontinue),
        "command": item.command,
        "doJumpId": item.seq + 1,       # QGroundControl numbers items from 1 (0 is home)
        "frame": item.frame,
        "params": [_nan_to_null(item.param1), _nan_to_null(item.param2),
                   _nan_to_null(item.param3), _nan_to_null(item.param4), p5, p6, item.z],
    }
    if is_positional(item.command) and item.frame != FRAME_MISSION:
        out["Altitude"] = item.z
        out["AltitudeMode"] = (ALT_MODE_RELATIVE if item.frame in RELATIVE_ALT_FRAMES
                               else ALT_MODE_ABSOLUTE)
        out["AMSLAltAboveTerrain"] = None
    return out


def _fence_json(fence: tuple[MissionItem, ...], where: str) -> dict:
    polygons = []
    for command, first, count in polygon_runs(fence, where):
        polygons.append({"inclusion": command == NAV_FENCE_POLYGON_VERTEX_INCLUSION, "version": 1,
                         "polygon": [[e7_to_degrees(v.x), e7_to_degrees(v.y)]
                                     for v in fence[first:first + count]]})
    circles = [{"inclusion": c.command == NAV_FENCE_CIRCLE_INCLUSION, "version": 1,
                "circle": {"center": [e7_to_degrees(c.x), e7_to_degrees(c.y)],
                           "radius": c.param1}}
               for c in fence if c.command in (NAV_FENCE_CIRCLE_INCLUSION,
                                               NAV_FENCE_CIRCLE_EXCLUSION)]
    return {"version": 2, "polygons": polygons, "circles": circles}
