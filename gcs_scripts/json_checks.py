"""Typed reads of parsed JSON that name the offending path (``mission.items[3].params[4]``).

JSON's own types are looser than a plan's: ``true`` is an int in Python, ``NaN`` is accepted
by ``json`` by default, and duplicate keys silently keep the last one. Each of those hides a
broken file, so they are errors here.
"""
from __future__ import annotations

import json
import math

from gcs_scripts.mission_plan import MissionFileError


def _kind(value) -> str:
    if value is None:
        return "null"
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
            list: "an array", dict: "an object"}.get(type(value), type(value).__name__)


class JsonReader:
    """Checks against one file; ``where`` arguments are paths inside the document."""

    def __init__(self, path: str):
        self.path = path

    def error(self, where: str, message: str) -> MissionFileError:
        return MissionFileError(f"{self.path}: {where}: {message}" if where
                                else f"{self.path}: {message}")

    def parse(self, text: str):
        def no_constants(name):
            raise ValueError(f"{name} is not JSON; write null for a missing number")

        def no_duplicates(pairs):
            out = {}
            for key, value in pairs:
                if key in out:
                    raise ValueError(f"key {key!r} appears twice in one object")
                out[key] = value
            return out

        try:
            return json.loads(text, parse_constant=no_constants, object_pairs_hook=no_duplicates)
        except json.JSONDecodeError as exc:
            raise self.error(f"line {exc.lineno} column {exc.colno}",
                             f"invalid JSON: {exc.msg}") from None
        except ValueError as exc:
            raise self.error("", f"invalid JSON: {exc}") from None

    def obj(self, value, where: str, required: set[str], optional: set[str] = frozenset()) -> dict:
        if not isinstance(value, dict):
            raise self.error(where, f"expected an object, got {_kind(value)}")
        unknown = sorted(set(value) - required - optional)
        if unknown:
            raise self.error(where, f"unknown key {unknown[0]!r} (allowed: "
                                    f"{', '.join(sorted(required | optional))})")
        missing = sorted(required - set(value))
        if missing:
            raise self.error(where, f"missing key {missing[0]!r}")
        return value

    def array(self, value, where: str, length: int | None = None) -> list:
        if not isinstance(value, list):
            raise self.error(where, f"expected an array, got {_kind(value)}")
        if length is not None and len(value) != length:
            raise self.error(where, f"expected {length} elements, got {len(value)}")
        return value

    def number(self, value, where: str, null_is_nan: bool = False) -> float:
        if value is None and null_is_nan:
            return math.nan
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            allowed = "a number or null" if null_is_nan else "a number"
            raise self.error(where, f"expected {allowed}, got {_kind(value)}")
        if not math.isfinite(float(value)):
            # Only an overflowing literal such as 1e999 gets here: JSON has no infinity.
            raise self.error(where, f"number {value!r} is out of range")
        return float(value)

    def integer(self, value, where: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(where, f"expected an integer, got {_kind(value)} {value!r}")
        return value

    def boolean(self, value, where: str) -> bool:
        if not isinstance(value, bool):
            raise self.error(where, f"expected true or false, got {_kind(value)} {value!r}")
        return value

    def string(self, value, where: str) -> str:
        if not isinstance(value, str):
            raise self.error(where, f"expected a string, got {_kind(value)}")
        return value

    def exact(self, value, where: str, expected) -> None:
        """An integer/string field that must have one value (file versions, fileType)."""
        got = self.string(value, where) if isinstance(expected, str) else self.integer(value, where)
        if got != expected:
            raise self.error(where, f"expected {expected!r}, got {got!r}")
