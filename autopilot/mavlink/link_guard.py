"""What the node checks on a ground-station message before a handler sees it.

Routing first (MAVLink's rules: a message for another system is not ours; 0 is broadcast).
Then values no handler could use: ±inf in any float field (MAVLink gives NaN meanings, such
as "unchanged", but never inf) and stick axes outside MANUAL_CONTROL's ±1000 (INT16_MAX marks
an unused axis). A refusal names the LinkCounters field it counts in and whether the message
still goes to its handler: those whose protocols answer a bad value with their own NACK
(COMMAND_ACK DENIED from the node, PARAM_VALUE with the old value, MISSION_ACK INVALID_PARAM)
and MANUAL_CONTROL, whose handler reads a bad axis as centred.
"""
from __future__ import annotations

import math

WRONG_TARGET, BAD_VALUES = "wrong_target", "bad_values"
ANSWERED = frozenset({"COMMAND_LONG", "COMMAND_INT", "PARAM_SET", "MISSION_ITEM",
                      "MISSION_ITEM_INT", "MANUAL_CONTROL"})
UNUSED_AXIS = 32767
_isinf = math.isinf


def target_system(m) -> int | None:
    if m.get_type() == "MANUAL_CONTROL":
        return m.target
    return getattr(m, "target_system", None)


def has_inf(m) -> bool:
    for name in m.fieldnames:
        v = getattr(m, name)
        if type(v) is float:
            if _isinf(v):
                return True
        elif type(v) is list and v and type(v[0]) is float:
            if any(_isinf(x) for x in v):
                return True
    return False


def _axes_out_of_range(m) -> bool:
    return any(not (-1000 <= v <= 1000) and v != UNUSED_AXIS for v in (m.x, m.y, m.z, m.r))


def refusal(m, sysid: int) -> tuple[str, bool] | None:
    """None if ``m`` may be handled as it is, else (counter, whether it is still handled)."""
    target = target_system(m)
    if target is not None and target not in (0, sysid):
        return WRONG_TARGET, False
    t = m.get_type()
    if has_inf(m) or (t == "PARAM_SET" and m.param_type == 9 and math.isnan(m.param_value)):
        return BAD_VALUES, t in ANSWERED      # 9: MAV_PARAM_TYPE_REAL32
    if t == "MANUAL_CONTROL" and _axes_out_of_range(m):
        return BAD_VALUES, True
    return None
