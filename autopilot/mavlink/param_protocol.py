"""MAVLink parameter protocol over a ParamStore, with PX4's bytewise encoding.

INT32 parameters travel as their four bytes in the float field (PX4 and QGroundControl's
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE); REAL32 as the float. A PARAM_SET that is out
of range, of the wrong type or for an unknown name changes nothing: the current value is sent
back (so the sender sees the set did not take) with a STATUSTEXT saying why.
"""
from __future__ import annotations

import struct
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink2

from quadsitl.paramspec import ParamError, ParamStore


def encode_value(value: float, is_int: bool) -> tuple[float, int]:
    if is_int:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0], mavlink2.MAV_PARAM_TYPE_INT32
    return float(value), mavlink2.MAV_PARAM_TYPE_REAL32


def decode_value(raw: float, param_type: int) -> float:
    if param_type in (mavlink2.MAV_PARAM_TYPE_INT32, mavlink2.MAV_PARAM_TYPE_UINT32,
                      mavlink2.MAV_PARAM_TYPE_INT16, mavlink2.MAV_PARAM_TYPE_UINT16,
                      mavlink2.MAV_PARAM_TYPE_INT8, mavlink2.MAV_PARAM_TYPE_UINT8):
        fmt = "<I" if param_type == mavlink2.MAV_PARAM_TYPE_UINT32 else "<i"
        return float(struct.unpack(fmt, struct.pack("<f", raw))[0])
    return float(raw)


class ParamProtocol:
    """Answers PARAM_* messages; ``on_change(name)`` runs after every accepted set."""

    def __init__(self, store: ParamStore, on_change: Callable[[str], None] | None = None):
        self.store = store
        self.on_change = on_change or (lambda name: None)

    def value_message(self, name: str) -> mavlink2.MAVLink_param_value_message:
        spec = self.store.spec(name)
        raw, ptype = encode_value(self.store.get(name), spec.is_int)
        return mavlink2.MAVLink_param_value_message(name.encode(), raw, ptype,
                                                    len(self.store.names), self.store.index(name))

    def handle(self, msg) -> tuple[list, list[str]]:
        """(messages to send back, warning texts) for one PARAM_* message."""
        t = msg.get_type()
        if t == "PARAM_REQUEST_LIST":
            return [self.value_message(n) for n in self.store.names], []
        if t == "PARAM_REQUEST_READ":
            name = msg.param_id
            if 0 <= msg.param_index < len(self.store.names):
                name = self.store.names[msg.param_index]
            if name in self.store:
                return [self.value_message(name)], []
            return [], [f"Unknown parameter {name}"]
        if t == "PARAM_SET":
            name = msg.param_id
            if name not in self.store:
                return [], [f"Unknown parameter {name}"]
            try:
                self.store.set(name, decode_value(msg.param_value, msg.param_type))
            except ParamError as exc:
                return [self.value_message(name)], [str(exc)]
            self.on_change(name)
            return [self.value_message(name)], []
        return [], []
