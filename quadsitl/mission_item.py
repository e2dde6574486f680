"""One mission item as MAVLink carries it (MISSION_ITEM_INT), shared by the vehicle's mission
store and the ground-station tools, so a file, an upload and a download mean the same thing.

Global frames carry latitude/longitude as degrees × 1e7 in ``x``/``y``; local frames metres
× 1e4 (MISSION_ITEM_INT's convention). ``z`` is a float altitude (m) in the frame's datum.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

MISSION_TYPE_MISSION = 0
MISSION_TYPE_FENCE = 1
MISSION_TYPE_RALLY = 2


@dataclass(frozen=True)
class MissionItem:
    seq: int
    frame: int          # MAV_FRAME
    command: int        # MAV_CMD
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = MISSION_TYPE_MISSION

    def with_seq(self, seq: int) -> "MissionItem":
        return replace(self, seq=seq)

    @property
    def lat_deg(self) -> float:
        return self.x * 1e-7

    @property
    def lon_deg(self) -> float:
        return self.y * 1e-7

    def to_message_fields(self) -> dict:
        """Keyword arguments of pymavlink's MISSION_ITEM_INT (less target system/component)."""
        return {"seq": self.seq, "frame": self.frame, "command": self.command,
                "current": self.current, "autocontinue": self.autocontinue,
                "param1": self.param1, "param2": self.param2, "param3": self.param3,
                "param4": self.param4, "x": self.x, "y": self.y, "z": self.z,
                "mission_type": self.mission_type}

    @classmethod
    def from_message(cls, m) -> "MissionItem":
        """From a MISSION_ITEM_INT (or a legacy MISSION_ITEM, converted to the INT form)."""
        x, y = m.x, m.y
        if m.get_type() == "MISSION_ITEM":
            scale = 1e7 if m.frame in GLOBAL_FRAMES else 1e4
            x, y = int(round(m.x * scale)), int(round(m.y * scale))
        return cls(m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1, m.param2,
                   m.param3, m.param4, int(x), int(y), float(m.z),
                   getattr(m, "mission_type", MISSION_TYPE_MISSION))


# MAV_FRAME values whose x/y are latitude/longitude.
GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})  # GLOBAL, GLOBAL_RELATIVE_ALT, GLOBAL_INT,
#                                                 GLOBAL_RELATIVE_ALT_INT, GLOBAL_TERRAIN_ALT(_INT)

# MAV_CMD numbers the mission executor and validators speak (MAVLink common.xml).
NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TURNS = 18
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
NAV_DELAY = 93
CONDITION_DELAY = 112
CONDITION_YAW = 115
DO_JUMP = 177
DO_CHANGE_SPEED = 178
DO_SET_HOME = 179
NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
NAV_FENCE_CIRCLE_INCLUSION = 5003
NAV_FENCE_CIRCLE_EXCLUSION = 5004
NAV_RALLY_POINT = 5100
FRAME_GLOBAL = 0
FRAME_MISSION = 2              # "no frame": params 5–7 are plain numbers
FRAME_GLOBAL_RELATIVE_ALT = 3
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
POLYGON_COMMANDS = frozenset({NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                              NAV_FENCE_POLYGON_VERTEX_EXCLUSION})
RELATIVE_ALT_FRAMES = frozenset({FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT})
AMSL_FRAMES = frozenset({FRAME_GLOBAL, FRAME_GLOBAL_INT})


def polygon_runs(items) -> tuple[list[tuple[int, int, int]], int | None]:
    """Fence polygons as (command, first index, vertex count), and the index of the first
    vertex whose polygon is broken (None when every polygon is param1 consecutive vertices of
    one kind, all declaring that count). The vehicle and the ground tools word the error."""
    runs, i = [], 0
    while i < len(items):
        first = items[i]
        if first.command not in POLYGON_COMMANDS:
            i += 1
            continue
        n = int(first.param1)
        group = items[i:i + n]
        if n < 1 or len(group) < n or any(v.command != first.command
                                          or v.param1 != first.param1 for v in group):
            return runs, i
        runs.append((first.command, i, n))
        i += n
    return runs, None
