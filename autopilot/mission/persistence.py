"""The on-disk form of one stored list: a strict JSON file, written atomically.

Strict on reading because a half-understood plan is worse than none: an unknown or missing key,
a wrong type or an out-of-range field is an error naming the file and the field. Non-finite
floats (NaN means "default" in several MAV_CMD parameters) are written as the strings "NaN",
"Infinity", "-Infinity" so that the file stays standard JSON.
"""
from __future__ import annotations

import json
import math
from dataclasses import fields

from quadsitl.atomic_file import remove_leftovers, write_atomic
from quadsitl.mission_item import MissionItem

FORMAT = "quadsitl-mission-list"
FORMAT_VERSION = 1
FILE_NAMES = {0: "mission.json", 1: "fence.json", 2: "rally.json"}

_INT_FIELDS = {  # name: (min, max) as the MISSION_ITEM_INT field types allow
    "seq": (0, 65535), "frame": (0, 255), "command": (0, 65535), "current": (0, 255),
    "autocontinue": (0, 255), "x": (-2**31, 2**31 - 1), "y": (-2**31, 2**31 - 1),
    "mission_type": (0, 255)}
_FLOAT_FIELDS = ("param1", "param2", "param3", "param4", "z")
_ITEM_KEYS = frozenset(f.name for f in fields(MissionItem))
_NONFINITE = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}


class PersistenceError(ValueError):
    """A file that cannot be read as a stored list; the message says which and why."""


def _encode_float(v: float):
    if math.isnan(v):
        return "NaN"
    if math.isinf(v):
        return "Infinity" if v > 0 else "-Infinity"
    return float(v)


def encode_list(mission_type: int, items, current_seq: int | None) -> dict:
    doc = {"format": FORMAT, "format_version": FORMAT_VERSION, "mission_type": mission_type}
    if current_seq is not None:
        doc["current_seq"] = current_seq
    doc["items"] = [{name: (_encode_float(getattr(it, name)) if name in _FLOAT_FIELDS
                            else int(getattr(it, name))) for name in sorted(_ITEM_KEYS)}
                    for it in items]
    return doc


def _int_field(where: str, name: str, value, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise PersistenceError(f"{where}: {name} must be an integer in [{lo}, {hi}], "
                               f"got {value!r}")
    return value


def _float_field(where: str, name: str, value) -> float:
    if isinstance(value, str) and value in _NONFINITE:
        return _NONFINITE[value]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PersistenceError(f"{where}: {name} must be a number, got {value!r}")
    return float(value)


def _check_keys(where: str, got, required: set[str], optional: set[str] = frozenset()) -> None:
    if not isinstance(got, dict):
        raise PersistenceError(f"{where}: expected an object")
    unknown = set(got) - required - optional
    missing = required - set(got)
    if unknown:
        raise PersistenceError(f"{where}: unknown key(s) {sorted(unknown)}")
    if missing:
        raise PersistenceError(f"{where}: missing key(s) {sorted(missing)}")


def decode_list(doc, mission_type: int, where: str) -> tuple[list[MissionItem], int | None]:
    """(items, current_seq or None) from a parsed file; raises PersistenceError."""
    optional = {"current_seq"} if mission_type == 0 else set()
    _check_keys(where, doc, {"format", "format_version", "mission_type", "items"}, optional)
    if doc["format"] != FORMAT or doc["format_version"] != FORMAT_VERSION:
        raise PersistenceError(f"{where}: not a {FORMAT} v{FORMAT_VERSION} file")
    if doc["mission_type"] != mission_type:
        raise PersistenceError(f"{where}: holds mission_type {doc['mission_type']!r}, "
                               f"expected {mission_type}")
    if not isinstance(doc["items"], list):
        raise PersistenceError(f"{where}: items must be a list")
    items = []
    for i, raw in enumerate(doc["items"]):
        at = f"{where} item {i}"
        _check_keys(at, raw, set(_ITEM_KEYS))
        kw = {name: _int_field(at, name, raw[name], *_INT_FIELDS[name]) for name in _INT_FIELDS}
        kw.update({name: _float_field(at, name, raw[name]) for name in _FLOAT_FIELDS})
        items.append(MissionItem(**kw))
    current = doc.get("current_seq")
    if current is not None:
        current = _int_field(where, "current_seq", current, 0, 65535)
    return items, current


def _reject_constant(name: str):
    raise PersistenceError(f"bare {name} is not JSON")


def read_json(path: str):
    """The parsed file, None if it does not exist; PersistenceError if it is not JSON. The
    temporaries of writes killed half-way are removed first."""
    remove_leftovers(path)
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as exc:
        raise PersistenceError(f"{path}: cannot read ({exc})") from exc
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except (ValueError, RecursionError) as exc:
        raise PersistenceError(f"{path}: corrupt JSON ({exc})") from exc


def write_json_atomic(path: str, doc) -> None:
    """``doc`` as JSON, atomically (quadsitl.atomic_file): after a crash at any point the file
    is the old one or the new one, never half."""
    write_atomic(path, (json.dumps(doc, indent=1, allow_nan=False) + "\n").encode("utf-8"))
