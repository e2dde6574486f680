"""QGroundControl ``.params`` files: '#' header lines, then one parameter per line,
tab-separated ``vehicle-id component-id name value type`` (type = MAV_PARAM_TYPE number)."""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

from gcs_scripts.param_client import (NAME_MAX_CHARS, REAL32, TYPE_NAMES, ParamError, ParamValue,
                                      check_value)

COLUMNS = ("vehicle-id", "component-id", "name", "value", "type")


class ParamFileError(Exception):
    """A bad .params file; the message names the file and line."""


@dataclass(frozen=True)
class ParamEntry:
    system: int
    component: int
    name: str
    value: float
    param_type: int
    line: int = 0          # where it was read, for error messages (0: not from a file)


def _int(text: str, column: str, lo: int, hi: int, where: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise ParamFileError(f"{where}: {column} must be an integer, got {text!r}") from None
    if not lo <= v <= hi:
        raise ParamFileError(f"{where}: {column} {v} outside [{lo}, {hi}]")
    return v


def parse_params(text: str, path: str) -> list[ParamEntry]:
    entries: list[ParamEntry] = []
    first_line: dict[str, int] = {}
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        where = f"{path}: line {number}"
        cols = raw.rstrip("\r\n").split("\t")
        if len(cols) != len(COLUMNS):
            raise ParamFileError(f"{where}: expected {len(COLUMNS)} tab-separated columns "
                                 f"({' '.join(COLUMNS)}), got {len(cols)}")
        system = _int(cols[0], "vehicle-id", 1, 255, where)
        component = _int(cols[1], "component-id", 0, 255, where)
        name = cols[2]
        if not name or len(name) > NAME_MAX_CHARS or not name.isprintable() or " " in name:
            raise ParamFileError(f"{where}: bad parameter name {name!r} (1–{NAME_MAX_CHARS} "
                                 "printable characters, no spaces)")
        param_type = _int(cols[4], "type", 0, 255, where)
        if param_type not in TYPE_NAMES:
            raise ParamFileError(f"{where}: unsupported MAV_PARAM_TYPE {param_type} (supported: "
                                 + ", ".join(f"{t} {n}" for t, n in TYPE_NAMES.items()) + ")")
        try:
            value = float(cols[3])
        except ValueError:
            raise ParamFileError(f"{where}: value must be a number, got {cols[3]!r}") from None
        try:
            check_value(name, value, param_type)
        except ParamError as exc:
            raise ParamFileError(f"{where}: {exc}") from None
        if name in first_line:
            raise ParamFileError(f"{where}: {name} already set on line {first_line[name]}")
        first_line[name] = number
        entries.append(ParamEntry(system, component, name, value, param_type, number))
    return entries


def read_params_file(path: str | os.PathLike) -> list[ParamEntry]:
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as f:
            return parse_params(f.read(), path)
    except UnicodeDecodeError as exc:
        raise ParamFileError(f"{path}: not UTF-8 text ({exc.reason})") from None
    except OSError as exc:
        raise ParamFileError(f"{path}: cannot read: {exc.strerror}") from None


def format_params(system: int, values: list[ParamValue]) -> str:
    rows = [f"# Onboard parameters for Vehicle {system}",
            "#",
            "# Stack: PX4 Pro",
            "# Vehicle: Multi-Rotor",
            "#",
            "# Vehicle-Id Component-Id Name Value Type"]
    for p in sorted(values, key=lambda p: (p.component, p.name)):
        if p.param_type == REAL32 and not math.isfinite(p.value):
            raise ParamFileError(f"{p.name}: value {p.value!r} cannot be saved")
        rows.append("\t".join([str(system), str(p.component), p.name, p.text,
                               str(p.param_type)]))
    return "\n".join(rows) + "\n"


def write_params_file(path: str | os.PathLike, system: int, values: list[ParamValue]) -> None:
    path = os.fspath(path)
    text = format_params(system, values)
    try:
        with open(path, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
    except OSError as exc:
        raise ParamFileError(f"{path}: cannot write: {exc.strerror}") from None
