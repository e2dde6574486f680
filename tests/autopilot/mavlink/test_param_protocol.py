"""Parameter protocol: bytewise INT32 encoding, rejected sets keep the value and say why."""
from __future__ import annotations

import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.mavlink.param_protocol import ParamProtocol, decode_value, encode_value
from quadsitl.paramspec import ParamStore, param


@dataclass(frozen=True)
class Demo:
    alt_m: float = param("MIS_TAKEOFF_ALT", 2.5, 0.0, 80.0, "m", "takeoff altitude")
    count: int = param("QS_COUNT", 3, 0, 100, "", "a count", is_int=True)


def protocol():
    changed = []
    return ParamProtocol(ParamStore({"demo": Demo}), changed.append), changed


def test_int32_values_travel_as_their_bytes():
    raw, ptype = encode_value(7, is_int=True)
    assert ptype == mavlink2.MAV_PARAM_TYPE_INT32
    assert struct.pack("<f", raw) == struct.pack("<i", 7)
    assert decode_value(raw, mavlink2.MAV_PARAM_TYPE_INT32) == 7.0
    assert encode_value(2.5, is_int=False) == (2.5, mavlink2.MAV_PARAM_TYPE_REAL32)


def test_list_sends_every_parameter_with_count_and_index():
    proto, _ = protocol()
    replies, _ = proto.handle(mavlink2.MAVLink_param_request_list_message(1, 1))
    assert [r.param_id for r in replies] == ["MIS_TAKEOFF_ALT", "QS_COUNT"]
    assert [(r.param_count, r.param_index) for r in replies] == [(2, 0), (2, 1)]


def test_accepted_set_echoes_the_new_value_and_notifies():
    proto, changed = protocol()
    replies, warnings = proto.handle(mavlink2.MAVLink_param_set_message(
        1, 1, b"MIS_TAKEOFF_ALT", 5.0, mavlink2.MAV_PARAM_TYPE_REAL32))
    assert replies[0].param_value == 5.0 and not warnings and changed == ["MIS_TAKEOFF_ALT"]


def test_out_of_range_set_returns_the_unchanged_value_and_a_reason():
    proto, changed = protocol()
    replies, warnings = proto.handle(mavlink2.MAVLink_param_set_message(
        1, 1, b"MIS_TAKEOFF_ALT", 500.0, mavlink2.MAV_PARAM_TYPE_REAL32))
    assert replies[0].param_value == 2.5 and "outside" in warnings[0] and not changed


def test_unknown_parameter_is_reported_not_created():
    proto, _ = protocol()
    replies, warnings = proto.handle(mavlink2.MAVLink_param_set_message(
        1, 1, b"NOPE_PARAM", 1.0, mavlink2.MAV_PARAM_TYPE_REAL32))
    assert replies == [] and "NOPE_PARAM" in warnings[0]
