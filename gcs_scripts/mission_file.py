"""Read and write mission files: QGroundControl ``.plan`` (JSON) and ``QGC WPL 110`` text.

    plan = read_mission_file("mission_files/quadrotor_model_square.plan")
    write_mission_file(plan, "/tmp/square.waypoints")

The format follows the file name (``.plan``; ``.waypoints``/``.txt``/``.mission``); other names
are recognised by their first character (``{``) or header. Every problem is a
:class:`MissionFileError` naming the file and the line or item.
"""
from __future__ import annotations

import os

from gcs_scripts.mission_plan import HomePosition, MissionFileError, MissionPlan
from gcs_scripts.qgc_plan import format_plan, parse_plan
from gcs_scripts.qgc_wpl import HEADER as WPL_HEADER
from gcs_scripts.qgc_wpl import format_wpl, parse_wpl

__all__ = ["HomePosition", "MissionFileError", "MissionPlan", "read_mission_file",
           "write_mission_file", "parse_mission_text", "format_mission_text"]

PLAN_SUFFIXES = (".plan",)
WPL_SUFFIXES = (".waypoints", ".txt", ".mission")


def _format_of(path: str, text: str | None = None) -> str:
    lower = str(path).lower()
    if lower.endswith(PLAN_SUFFIXES):
        return "plan"
    if lower.endswith(WPL_SUFFIXES):
        return "wpl"
    if text is not None:
        head = text.lstrip()
        if head.startswith("{"):
            return "plan"
        if head.startswith("QGC WPL"):
            return "wpl"
    raise MissionFileError(f"{path}: unknown mission file format (expected a .plan file or "
                           f"{WPL_HEADER!r} text such as .waypoints)")


def parse_mission_text(text: str, path: str) -> MissionPlan:
    """A plan from file contents; ``path`` picks the format and names errors."""
    return parse_plan(text, path) if _format_of(path, text) == "plan" else parse_wpl(text, path)


def format_mission_text(plan: MissionPlan, path: str) -> str:
    return format_plan(plan, path) if _format_of(path) == "plan" else format_wpl(plan, path)


def read_mission_file(path: str | os.PathLike) -> MissionPlan:
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except UnicodeDecodeError as exc:
        raise MissionFileError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") \
            from None
    except OSError as exc:
        raise MissionFileError(f"{path}: cannot read: {exc.strerror}") from None
    return parse_mission_text(text, path)


def write_mission_file(plan: MissionPlan, path: str | os.PathLike) -> None:
    """Write ``plan`` in the format the file name says; the file is replaced atomically."""
    path = os.fspath(path)
    text = format_mission_text(plan, path)
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        with open(tmp, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
        os.replace(tmp, path)
    except OSError as exc:
        raise MissionFileError(f"{path}: cannot write: {exc.strerror}") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
