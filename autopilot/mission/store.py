"""The vehicle's three stored lists (mission, geofence, rally points) and the current mission
index, with capacity limits, plan ids and persistence.

Lists are immutable tuples swapped whole: a reader (a download in progress, the navigator)
holding one keeps a consistent plan whatever is uploaded meanwhile. With a ``directory`` every
change is written to disk *before* it is applied in memory, so memory and disk never disagree
on a successful change and a failed write changes nothing.
"""
from __future__ import annotations

import math
import os
import struct
import zlib
from collections.abc import Iterable, Sequence

from autopilot.mission import persistence
from autopilot.mission.validate import MISSION_TYPES, validate_list
from quadsitl.mission_item import MISSION_TYPE_MISSION, MissionItem

# PX4's defaults are of this order (dataman: 2000 waypoints, 256 fence points, 32 rally
# points); beyond them an upload is refused with MAV_MISSION_NO_SPACE.
DEFAULT_CAPACITY = {0: 2000, 1: 256, 2: 32}


class MissionStoreError(Exception):
    """A list could not be stored or loaded; the store is unchanged."""


class NoSpaceError(MissionStoreError):
    """More items than the capacity of that list."""


def plan_id(items: Sequence[MissionItem]) -> int:
    """MAVLink's opaque_id for a list: 0 for an empty list (the spec's "no plan"), otherwise a
    CRC-32 of the content, so it changes whenever the content changes (as PX4's)."""
    if not items:
        return 0
    crc = 0
    for it in items:
        p = [float("nan") if math.isnan(v) else v  # one NaN bit pattern: same plan, same id
             for v in (it.param1, it.param2, it.param3, it.param4, it.z)]
        crc = zlib.crc32(struct.pack("<HBHBBddddiidB", it.seq, it.frame, it.command, it.current,
                                     it.autocontinue, p[0], p[1], p[2], p[3], it.x, it.y, p[4],
                                     it.mission_type), crc)
    return crc or 1


class MissionStore:
    def __init__(self, capacity: dict[int, int] | None = None,
                 directory: str | os.PathLike | None = None):
        """``directory``: where every change is persisted (None: memory only)."""
        self.capacity = dict(DEFAULT_CAPACITY if capacity is None else capacity)
        self.directory = None if directory is None else os.fspath(directory)
        self._lists: dict[int, tuple[MissionItem, ...]] = {t: () for t in MISSION_TYPES}
        self._ids: dict[int, int] = {t: 0 for t in MISSION_TYPES}
        self._current_seq = 0

    # ---- reading -------------------------------------------------------------------------------
    def items(self, mission_type: int) -> tuple[MissionItem, ...]:
        return self._lists[mission_type]

    def count(self, mission_type: int) -> int:
        return len(self._lists[mission_type])

    def opaque_id(self, mission_type: int) -> int:
        return self._ids[mission_type]

    @property
    def current_seq(self) -> int:
        """Index of the current mission item (0 when the mission is empty)."""
        return self._current_seq

    # ---- changing ------------------------------------------------------------------------------
    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current mission item; False (and no change) if out of range.
        Not persisted by itself (it moves at every waypoint); ``save`` records it."""
        if not 0 <= seq < len(self._lists[MISSION_TYPE_MISSION]):
            return False
        self._current_seq = seq
        return True

    def _check(self, mission_type: int, items: Sequence[MissionItem]) -> tuple[MissionItem, ...]:
        if mission_type not in self._lists:
            raise MissionStoreError(f"unknown mission_type {mission_type}")
        items = tuple(items)
        if len(items) > self.capacity.get(mission_type, 0):
            raise NoSpaceError(f"{len(items)} items, capacity "
                               f"{self.capacity.get(mission_type, 0)}")
        for i, it in enumerate(items):
            if it.seq != i or it.mission_type != mission_type:
                raise MissionStoreError(f"item {i} has seq {it.seq}, mission_type "
                                        f"{it.mission_type} (expected {i}, {mission_type})")
        return items

    @staticmethod
    def _plan_id(items: Sequence[MissionItem]) -> int:
        try:
            return plan_id(items)
        except (struct.error, TypeError) as exc:  # a field outside its MAVLink type
            raise MissionStoreError(f"item outside the MISSION_ITEM_INT field ranges: {exc}") \
                from exc

    def replace_many(self, lists: dict[int, Iterable[MissionItem]],
                     current_seq: int | None = None) -> None:
        """Replace several lists at once (all or none). ``current_seq`` applies when the mission
        is among them (default 0, clamped to the new list)."""
        checked = {t: self._check(t, items) for t, items in lists.items()}
        ids = {t: self._plan_id(items) for t, items in checked.items()}
        new_current = self._current_seq
        if MISSION_TYPE_MISSION in checked:
            n = len(checked[MISSION_TYPE_MISSION])
            new_current = current_seq if current_seq is not None and 0 <= current_seq < n else 0
        if self.directory is not None:
            try:
                for t, items in checked.items():
                    self._write(self.directory, t, items, new_current)
            except OSError as exc:
                raise MissionStoreError(f"cannot persist to {self.directory}: {exc}") from exc
        for t, items in checked.items():
            self._lists[t] = items
            self._ids[t] = ids[t]
        self._current_seq = new_current

    def replace(self, mission_type: int, items: Iterable[MissionItem],
                current_seq: int | None = None) -> None:
        self.replace_many({mission_type: items}, current_seq)

    def clear(self, mission_type: int) -> None:
        self.replace(mission_type, ())

    # ---- persistence ---------------------------------------------------------------------------
    def _write(self, directory: str, mission_type: int, items, current_seq: int) -> None:
        doc = persistence.encode_list(
            mission_type, items, current_seq if mission_type == MISSION_TYPE_MISSION else None)
        persistence.write_json_atomic(
            os.path.join(directory, persistence.FILE_NAMES[mission_type]), doc)

    def save(self, directory: str | os.PathLike | None = None) -> None:
        """Write every list (and the current index) to ``directory`` (default: the store's)."""
        directory = os.fspath(directory) if directory is not None else self.directory
        if directory is None:
            raise MissionStoreError("no directory to save to")
        try:
            for t in MISSION_TYPES:
                self._write(directory, t, self._lists[t], self._current_seq)
        except OSError as exc:
            raise MissionStoreError(f"cannot save to {directory}: {exc}") from exc

    def load(self, directory: str | os.PathLike | None = None) -> None:
        """Read every list from ``directory`` (default: the store's); a missing file is an empty
        list. Each list loads or not on its own: a bad fence file must not throw away a good
        mission. Bad files are left unapplied (their list keeps what it had) and reported
        together in one MissionStoreError after the good lists were applied."""
        directory = os.fspath(directory) if directory is not None else self.directory
        if directory is None:
            raise MissionStoreError("no directory to load from")
        loaded: dict[int, tuple[MissionItem, ...]] = {}
        errors: list[str] = []
        current = None
        for t in MISSION_TYPES:
            path = os.path.join(directory, persistence.FILE_NAMES[t])
            try:
                doc = persistence.read_json(path)
                if doc is None:
                    loaded[t] = ()
                    continue
                items, cur = persistence.decode_list(doc, t, path)
                verdict = validate_list(items, t)
                if not verdict.ok:
                    raise MissionStoreError(f"{path}: {verdict.reason} (MAV_MISSION_RESULT "
                                            f"{verdict.result})")
                try:
                    checked = self._check(t, items)
                except MissionStoreError as exc:
                    raise MissionStoreError(f"{path}: {exc}") from exc
                if t == MISSION_TYPE_MISSION and cur is not None and items \
                        and not 0 <= cur < len(items):
                    raise MissionStoreError(f"{path}: current_seq {cur} outside the list")
            except (persistence.PersistenceError, MissionStoreError) as exc:
                errors.append(str(exc))
                continue
            loaded[t] = checked
            if t == MISSION_TYPE_MISSION:
                current = (cur if cur is not None else 0) if items else 0
        for t, items in loaded.items():
            self._lists[t] = items
            self._ids[t] = self._plan_id(items)
        if current is not None:
            self._current_seq = current
        if errors:
            raise MissionStoreError("; ".join(errors))
