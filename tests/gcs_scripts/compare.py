"""Item comparison for tests: NaN parameters are equal to NaN (they mean "vehicle default"),
and float parameters may be compared at float32 precision (what MAVLink carries)."""
from __future__ import annotations

import math
import struct
from dataclasses import astuple


def _f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


def same_item(a, b, float32: bool = False) -> bool:
    for x, y in zip(astuple(a), astuple(b)):
        if isinstance(x, float) or isinstance(y, float):
            if math.isnan(x) and math.isnan(y):
                continue
            if float32:
                x, y = _f32(x), _f32(y)
            if x != y:
                return False
        elif x != y:
            return False
    return True


def same_items(a, b, float32: bool = False) -> bool:
    return len(a) == len(b) and all(same_item(x, y, float32) for x, y in zip(a, b))
