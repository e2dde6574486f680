"""Bytewise parameter encoding and QGroundControl .params files (errors name the line)."""
from __future__ import annotations

import struct

import pytest

from gcs_scripts.param_client import (INT8, INT32, REAL32, UINT8, UINT16, ParamValue, decode,
                                      encode, format_real32)
from gcs_scripts.param_file import ParamEntry, ParamFileError, format_params, parse_params


def test_int32_travels_as_its_bytes_not_as_a_float_value():
    raw = encode(5_000_000, INT32)
    assert struct.pack("<f", raw) == struct.pack("<i", 5_000_000)
    assert decode(raw, INT32) == 5_000_000.0
    assert decode(encode(-7, INT8), INT8) == -7.0
    assert decode(encode(255, UINT8), UINT8) == 255.0
    assert decode(encode(40_000, UINT16), UINT16) == 40_000.0
    assert encode(2.5, REAL32) == 2.5


def test_real32_prints_as_typed():
    assert [format_real32(v) for v in (2.5, 0.1, 10.0, 1e-5, 0.30000001192092896)] == [
        "2.5", "0.1", "10.0", "1e-05", "0.3"]


GOOD = ("# Onboard parameters for Vehicle 1\n#\n# Vehicle-Id Component-Id Name Value Type\n"
        "1\t1\tMIS_TAKEOFF_ALT\t2.5\t9\n1\t1\tEKF2_REQ_NSATS\t6\t6\n")


def test_qgroundcontrol_params_file_is_read_and_written_identically():
    entries = parse_params(GOOD, "v.params")
    assert entries == [ParamEntry(1, 1, "MIS_TAKEOFF_ALT", 2.5, REAL32, 4),
                       ParamEntry(1, 1, "EKF2_REQ_NSATS", 6.0, INT32, 5)]
    values = [ParamValue(e.name, e.value, e.param_type, i, 2, e.component)
              for i, e in enumerate(entries)]
    text = format_params(1, values)
    assert text.startswith("# Onboard parameters for Vehicle 1\n")
    assert text.endswith("1\t1\tEKF2_REQ_NSATS\t6\t6\n1\t1\tMIS_TAKEOFF_ALT\t2.5\t9\n")
    assert {(e.name, e.value, e.param_type) for e in parse_params(text, "w.params")} == {
        (e.name, e.value, e.param_type) for e in entries}


@pytest.mark.parametrize("line,message", [
    ("1\t1\tMIS_TAKEOFF_ALT\t2.5", r"expected 5 tab-separated columns .* got 4"),
    ("1 1 MIS_TAKEOFF_ALT 2.5 9", r"expected 5 tab-separated columns"),
    ("x\t1\tMIS_TAKEOFF_ALT\t2.5\t9", r"vehicle-id must be an integer, got 'x'"),
    ("0\t1\tMIS_TAKEOFF_ALT\t2.5\t9", r"vehicle-id 0 outside \[1, 255\]"),
    ("1\t1\tMIS_TAKEOFF_ALT\tfast\t9", r"value must be a number, got 'fast'"),
    ("1\t1\tMIS_TAKEOFF_ALT\tnan\t9", r"value must be finite"),
    ("1\t1\tEKF2_REQ_NSATS\t6.5\t6", r"INT32 needs a whole number"),
    ("1\t1\tSOME_BYTE\t300\t1", r"UINT8 needs a whole number in \[0, 255\]"),
    ("1\t1\tMIS_TAKEOFF_ALT\t2.5\t10", r"unsupported MAV_PARAM_TYPE 10"),
    ("1\t1\tA_NAME_THAT_IS_TOO_LONG\t1\t9", r"bad parameter name"),
    ("1\t1\tEKF2_REQ_NSATS\t7\t6", r"EKF2_REQ_NSATS already set on line 5"),
], ids=["four_columns", "spaces", "text_sysid", "sysid_0", "text_value", "nan", "int_fraction",
        "uint8_range", "real64_type", "long_name", "duplicate"])
def test_bad_params_line_is_named(line, message):
    with pytest.raises(ParamFileError, match=r"^v\.params: line 6: (\w+: )?" + message):
        parse_params(GOOD + line + "\n", "v.params")
