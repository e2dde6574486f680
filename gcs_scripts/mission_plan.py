"""A plan as the ground station holds it: mission, geofence and rally items plus the planned home,
and the checks every item must pass whatever file or link it came from.

Items are the shared :class:`quadsitl.mission_item.MissionItem` (MISSION_ITEM_INT semantics:
lat/lon as degrees × 1e7 in ``x``/``y``), so a file, an upload and a download compare equal.
We support the subset of MAV_CMD and MAV_FRAME a PX4 multicopter flies; anything else is an
error rather than something silently passed to a vehicle that would reject or misfly it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from quadsitl.mission_item import (  # noqa: F401 — re-exported for the file readers
    AMSL_FRAMES, CONDITION_DELAY, DO_CHANGE_SPEED, DO_JUMP, FRAME_GLOBAL, FRAME_GLOBAL_INT,
    FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_MISSION, GLOBAL_FRAMES,
    MISSION_TYPE_FENCE, MISSION_TYPE_MISSION, MISSION_TYPE_RALLY, NAV_DELAY,
    NAV_FENCE_CIRCLE_EXCLUSION, NAV_FENCE_CIRCLE_INCLUSION, NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    NAV_FENCE_POLYGON_VERTEX_INCLUSION, NAV_LAND, NAV_LOITER_TIME, NAV_LOITER_TURNS,
    NAV_LOITER_UNLIM, NAV_RALLY_POINT, NAV_RETURN_TO_LAUNCH, NAV_TAKEOFF, NAV_WAYPOINT,
    POLYGON_COMMANDS, RELATIVE_ALT_FRAMES, MissionItem)
from quadsitl.mission_item import polygon_runs as split_polygons


class MissionFileError(Exception):
    """Bad mission data; the message names the file and the line or item."""


SUPPORTED_FRAMES = {
    FRAME_GLOBAL: "MAV_FRAME_GLOBAL",
    FRAME_MISSION: "MAV_FRAME_MISSION",
    FRAME_GLOBAL_RELATIVE_ALT: "MAV_FRAME_GLOBAL_RELATIVE_ALT",
    FRAME_GLOBAL_INT: "MAV_FRAME_GLOBAL_INT",
    FRAME_GLOBAL_RELATIVE_ALT_INT: "MAV_FRAME_GLOBAL_RELATIVE_ALT_INT",
}
# command -> (name, mission type it belongs to, whether x/y/z are a position)
COMMANDS: dict[int, tuple[str, int, bool]] = {
    NAV_WAYPOINT: ("MAV_CMD_NAV_WAYPOINT", MISSION_TYPE_MISSION, True),
    NAV_LOITER_UNLIM: ("MAV_CMD_NAV_LOITER_UNLIM", MISSION_TYPE_MISSION, True),
    NAV_LOITER_TURNS: ("MAV_CMD_NAV_LOITER_TURNS", MISSION_TYPE_MISSION, True),
    NAV_LOITER_TIME: ("MAV_CMD_NAV_LOITER_TIME", MISSION_TYPE_MISSION, True),
    NAV_RETURN_TO_LAUNCH: ("MAV_CMD_NAV_RETURN_TO_LAUNCH", MISSION_TYPE_MISSION, False),
    NAV_LAND: ("MAV_CMD_NAV_LAND", MISSION_TYPE_MISSION, True),
    NAV_TAKEOFF: ("MAV_CMD_NAV_TAKEOFF", MISSION_TYPE_MISSION, True),
    NAV_DELAY: ("MAV_CMD_NAV_DELAY", MISSION_TYPE_MISSION, False),
    CONDITION_DELAY: ("MAV_CMD_CONDITION_DELAY", MISSION_TYPE_MISSION, False),
    DO_JUMP: ("MAV_CMD_DO_JUMP", MISSION_TYPE_MISSION, False),
    DO_CHANGE_SPEED: ("MAV_CMD_DO_CHANGE_SPEED", MISSION_TYPE_MISSION, False),
    NAV_FENCE_POLYGON_VERTEX_INCLUSION: ("MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION",
                                         MISSION_TYPE_FENCE, True),
    NAV_FENCE_POLYGON_VERTEX_EXCLUSION: ("MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION",
                                         MISSION_TYPE_FENCE, True),
    NAV_FENCE_CIRCLE_INCLUSION: ("MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION", MISSION_TYPE_FENCE, True),
    NAV_FENCE_CIRCLE_EXCLUSION: ("MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION", MISSION_TYPE_FENCE, True),
    NAV_RALLY_POINT: ("MAV_CMD_NAV_RALLY_POINT", MISSION_TYPE_RALLY, True),
}
CIRCLE_COMMANDS = frozenset({NAV_FENCE_CIRCLE_INCLUSION, NAV_FENCE_CIRCLE_EXCLUSION})
MISSION_TYPES = (MISSION_TYPE_MISSION, MISSION_TYPE_FENCE, MISSION_TYPE_RALLY)
MISSION_TYPE_NAMES = {MISSION_TYPE_MISSION: "mission", MISSION_TYPE_FENCE: "fence",
                      MISSION_TYPE_RALLY: "rally"}

# Frames we write: relative altitude for flight items and rally points (QGC and PX4 read rally
# altitudes relative to home), AMSL-framed for fence vertices whose altitude PX4 ignores.
WAYPOINT_FRAME = FRAME_GLOBAL_RELATIVE_ALT_INT
RALLY_FRAME = FRAME_GLOBAL_RELATIVE_ALT_INT
FENCE_FRAME = FRAME_GLOBAL_INT

INT32_MIN, INT32_MAX = -2**31, 2**31 - 1


def command_name(command: int) -> str:
    return COMMANDS[command][0] if command in COMMANDS else f"MAV_CMD {command}"


def is_positional(command: int) -> bool:
    return COMMANDS[command][2]


def coordinate_e7(value_deg: float, limit_deg: float, what: str) -> int:
    """Degrees as MISSION_ITEM_INT carries them; ValueError unless a real coordinate."""
    if not math.isfinite(value_deg):
        raise ValueError(f"{what} must be a finite number, got {value_deg!r}")
    if not -limit_deg <= value_deg <= limit_deg:
        raise ValueError(f"{what} {value_deg!r} deg is outside ±{limit_deg:g}")
    return int(round(value_deg * 1e7))


def degrees_to_e7(value_deg: float, limit_deg: float, what: str, where: str) -> int:
    try:
        return coordinate_e7(value_deg, limit_deg, what)
    except ValueError as exc:
        raise MissionFileError(f"{where}: {exc}") from None


def e7_to_degrees(value_e7: int) -> float:
    # Division (not × 1e-7) gives the double nearest the decimal, so 473977420 prints 47.397742.
    return value_e7 / 1e7


@dataclass(frozen=True)
class HomePosition:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float

    def check(self, where: str) -> None:
        degrees_to_e7(self.lat_deg, 90.0, "home latitude", where)
        degrees_to_e7(self.lon_deg, 180.0, "home longitude", where)
        if not math.isfinite(self.alt_amsl_m):
            raise MissionFileError(f"{where}: home altitude must be a finite number")


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def check_command_and_frame(command: int, frame: int, mission_type: int, where: str) -> None:
    """The command is one we support, in the right list, with a frame that fits it. Parsers
    call this before they interpret params 5–7, whose meaning depends on the frame."""
    if command not in COMMANDS:
        raise MissionFileError(f"{where}: unsupported command {command} (supported: "
                               + ", ".join(f"{c} {n[0][8:]}" for c, n in COMMANDS.items()) + ")")
    name, kind, positional = COMMANDS[command]
    if kind != mission_type:
        raise MissionFileError(
            f"{where}: {name} is a {MISSION_TYPE_NAMES[kind]} item, found among "
            f"{MISSION_TYPE_NAMES.get(mission_type, mission_type)} items")
    if frame not in SUPPORTED_FRAMES:
        raise MissionFileError(f"{where}: unsupported frame {frame} (supported: "
                               + ", ".join(f"{f} {n}" for f, n in SUPPORTED_FRAMES.items()) + ")")
    if positional and frame not in GLOBAL_FRAMES:
        raise MissionFileError(f"{where}: {name} carries a position, so its frame must be a "
                               f"global one, not {SUPPORTED_FRAMES[frame]}")


def check_item(item: MissionItem, mission_type: int, where: str) -> None:
    """Raise MissionFileError (prefixed by ``where``) unless ``item`` is one we can fly/store."""
    check_command_and_frame(item.command, item.frame, mission_type, where)
    name = COMMANDS[item.command][0]
    if item.mission_type != mission_type:
        raise MissionFileError(f"{where}: mission_type {item.mission_type} among "
                               f"{MISSION_TYPE_NAMES.get(mission_type, mission_type)} items")
    for flag in ("current", "autocontinue"):
        if getattr(item, flag) not in (0, 1):
            raise MissionFileError(f"{where}: {flag} must be 0 or 1, got {getattr(item, flag)!r}")
    for i in range(1, 5):
        value = getattr(item, f"param{i}")
        # NaN is MAVLink's "use the vehicle's default" (e.g. yaw); infinity never means anything.
        if not _is_number(value) or math.isinf(value):
            raise MissionFileError(f"{where}: param{i} must be a number or NaN, got {value!r}")
    if not _is_number(item.z) or not math.isfinite(item.z):
        raise MissionFileError(f"{where}: altitude/param7 must be a finite number, got {item.z!r}")
    for axis in ("x", "y"):
        v = getattr(item, axis)
        if isinstance(v, bool) or not isinstance(v, int) or not INT32_MIN <= v <= INT32_MAX:
            raise MissionFileError(f"{where}: {axis} must be a 32-bit integer, got {v!r}")
    if item.frame in GLOBAL_FRAMES:
        degrees_to_e7(item.x / 1e7, 90.0, "latitude", where)
        degrees_to_e7(item.y / 1e7, 180.0, "longitude", where)
    _check_command_params(item, name, where)


def _check_command_params(item: MissionItem, name: str, where: str) -> None:
    c = item.command
    if c in POLYGON_COMMANDS and not (item.param1 >= 3 and item.param1 == int(item.param1)):
        raise MissionFileError(f"{where}: {name} param1 is the polygon's vertex count, an "
                               f"integer ≥ 3, got {item.param1!r}")
    if c in CIRCLE_COMMANDS and not (math.isfinite(item.param1) and item.param1 > 0):
        raise MissionFileError(f"{where}: {name} param1 is the radius in m, > 0, "
                               f"got {item.param1!r}")
    if c in (NAV_LOITER_TIME, CONDITION_DELAY) and not item.param1 >= 0:
        raise MissionFileError(f"{where}: {name} param1 is a time in s, ≥ 0, got {item.param1!r}")


def polygon_runs(fence: tuple[MissionItem, ...], where: str) -> list[tuple[int, int, int]]:
    """(command, first index, vertex count) of each polygon; errors if a run is broken."""
    runs, broken = split_polygons(fence)
    if broken is not None:
        count = int(fence[broken].param1)
        raise MissionFileError(f"{where} fence item {broken}: polygon of {count} vertices is "
                               f"not followed by {count - 1} more vertices of the same polygon")
    return runs


@dataclass(frozen=True)
class MissionPlan:
    """Everything a ground station plans for one vehicle; items in upload order (seq = index)."""
    mission: tuple[MissionItem, ...] = ()
    fence: tuple[MissionItem, ...] = ()
    rally: tuple[MissionItem, ...] = ()
    home: HomePosition | None = None
    cruise_speed_mps: float = 15.0      # QGroundControl's defaults; used for its time estimates
    hover_speed_mps: float = 5.0

    def __post_init__(self) -> None:
        for name in ("mission", "fence", "rally"):
            object.__setattr__(self, name, tuple(getattr(self, name)))

    def items(self, mission_type: int) -> tuple[MissionItem, ...]:
        return {MISSION_TYPE_MISSION: self.mission, MISSION_TYPE_FENCE: self.fence,
                MISSION_TYPE_RALLY: self.rally}[mission_type]

    def check(self, where: str) -> None:
        """Every item valid for its list, numbered 0.. in order, polygons complete."""
        if self.home is not None:
            self.home.check(f"{where} planned home")
        for mission_type in MISSION_TYPES:
            label = MISSION_TYPE_NAMES[mission_type]
            for i, item in enumerate(self.items(mission_type)):
                if item.seq != i:
                    raise MissionFileError(f"{where} {label} item {i}: seq is {item.seq}, "
                                           f"expected {i}")
                check_item(item, mission_type, f"{where} {label} item {i}")
        polygon_runs(self.fence, where)
        for name in ("cruise_speed_mps", "hover_speed_mps"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise MissionFileError(f"{where}: {name} must be a number > 0, got {v!r}")
