"""MAVLink message objects of the mission protocol, built and read.

Fields that newer MAVLink definitions added (MISSION_ACK/MISSION_COUNT ``opaque_id``,
MISSION_CURRENT ``mission_id``/``fence_id``/``rally_points_id``) are filled only when the
installed pymavlink dialect has them: pymavlink 2.4.50's common.xml predates them, and a
field the dialect does not know cannot go on the wire.
"""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.mission.validate import ACCEPTED, POSITION_FRAMES, Verdict
from quadsitl.mission_item import MISSION_TYPE_MISSION, MissionItem

UINT16_MAX = 65535
_INT32 = (-2**31, 2**31 - 1)
# Frames whose x/y a legacy (float) MISSION_ITEM carries in metres, MISSION_ITEM_INT in m × 1e4.
_LOCAL_FRAMES = frozenset({mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_LOCAL_ENU,
                           mavlink2.MAV_FRAME_LOCAL_OFFSET_NED, mavlink2.MAV_FRAME_BODY_NED,
                           mavlink2.MAV_FRAME_BODY_OFFSET_NED})


def _build(cls, **fields):
    """``cls(**fields)`` without the fields this dialect does not define."""
    return cls(**{k: v for k, v in fields.items() if k in cls.fieldnames})


def _legacy_coordinate(value: float, frame: int, n: int, seq: int) -> tuple[int | None, Verdict]:
    """MISSION_ITEM's float x/y into MISSION_ITEM_INT's integer form (degrees × 1e7 for global
    frames, metres × 1e4 for local ones, as-is for MAV_FRAME_MISSION parameters)."""
    result = (mavlink2.MAV_MISSION_INVALID_PARAM5_X if n == 5
              else mavlink2.MAV_MISSION_INVALID_PARAM6_Y)
    if not math.isfinite(value):
        return None, Verdict(result, f"item {seq}: param{n} is not finite")
    scale = 1e7 if frame in POSITION_FRAMES else 1e4 if frame in _LOCAL_FRAMES else 1.0
    scaled = round(value * scale)
    if not _INT32[0] <= scaled <= _INT32[1]:
        return None, Verdict(result, f"item {seq}: param{n} out of range")
    return int(scaled), ACCEPTED


def item_from_message(m) -> tuple[MissionItem | None, Verdict]:
    """A MissionItem from MISSION_ITEM_INT or legacy MISSION_ITEM, or why it cannot be one.

    MISSION_ITEM_INT's x/y are taken as degrees × 1e7 in every global frame, the non-INT
    variants included: that is what PX4 and QGroundControl do (the spec notes the ambiguity)."""
    x, y = m.x, m.y
    if m.get_type() == "MISSION_ITEM":
        x, verdict = _legacy_coordinate(m.x, m.frame, 5, m.seq)
        if not verdict.ok:
            return None, verdict
        y, verdict = _legacy_coordinate(m.y, m.frame, 6, m.seq)
        if not verdict.ok:
            return None, verdict
    item = MissionItem(int(m.seq), int(m.frame), int(m.command), int(m.current),
                       int(m.autocontinue), float(m.param1), float(m.param2), float(m.param3),
                       float(m.param4), int(x), int(y), float(m.z),
                       int(getattr(m, "mission_type", MISSION_TYPE_MISSION)))
    return item, ACCEPTED


def item_message(item: MissionItem, target_system: int, target_component: int,
                 current: bool) -> mavlink2.MAVLink_mission_item_int_message:
    fields = item.to_message_fields()
    fields["current"] = 1 if current else 0  # on download: "is this the current item"
    return mavlink2.MAVLink_mission_item_int_message(target_system, target_component, **fields)


def ack(target_system: int, target_component: int, result: int, mission_type: int,
        opaque_id: int = 0) -> mavlink2.MAVLink_mission_ack_message:
    return _build(mavlink2.MAVLink_mission_ack_message, target_system=target_system,
                  target_component=target_component, type=result, mission_type=mission_type,
                  opaque_id=opaque_id)


def count(target_system: int, target_component: int, n: int, mission_type: int,
          opaque_id: int) -> mavlink2.MAVLink_mission_count_message:
    return _build(mavlink2.MAVLink_mission_count_message, target_system=target_system,
                  target_component=target_component, count=n, mission_type=mission_type,
                  opaque_id=opaque_id)


def request_int(target_system: int, target_component: int, seq: int,
                mission_type: int) -> mavlink2.MAVLink_mission_request_int_message:
    return mavlink2.MAVLink_mission_request_int_message(target_system, target_component, seq,
                                                        mission_type)


def mission_current(seq: int, total: int, mission_state: int, mission_mode: int,
                    ids: dict[str, int]) -> mavlink2.MAVLink_mission_current_message:
    return _build(mavlink2.MAVLink_mission_current_message, seq=seq, total=total,
                  mission_state=mission_state, mission_mode=mission_mode, **ids)


def item_reached(seq: int) -> mavlink2.MAVLink_mission_item_reached_message:
    return mavlink2.MAVLink_mission_item_reached_message(seq)


def statustext(text: str, severity: int = mavlink2.MAV_SEVERITY_WARNING):
    return mavlink2.MAVLink_statustext_message(severity, text.encode()[:50], 0, 0)
