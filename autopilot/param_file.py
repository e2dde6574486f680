"""Parameters that survive a restart: one JSON file, written atomically, names checked on load.

Every parameter is written, so a file is complete and readable by a person. Unknown names
or bad values in the file are errors and nothing is applied (the store keeps what it had), as
with every other file we read.
"""
from __future__ import annotations

import json
from pathlib import Path

from autopilot.mission.persistence import write_json_atomic
from quadsitl.atomic_file import remove_leftovers
from quadsitl.paramspec import ParamError, ParamStore


class ParamFile:
    def __init__(self, directory: str):
        self.path = Path(directory) / "parameters.json"

    def save(self, store: ParamStore) -> None:
        """Old file or new one after a crash at any point, never a torn one: temporary file,
        fsync, rename, fsync of the directory (the rename itself must reach the disk)."""
        values = store.values()
        write_json_atomic(str(self.path), {"parameters": dict(sorted(values.items())),
                                           "version": 1})

    def load_into(self, store: ParamStore) -> bool:
        """Apply the file's values; False if there is no file. ParamError names what is wrong."""
        remove_leftovers(str(self.path))
        if not self.path.exists():
            return False
        try:
            doc = json.loads(self.path.read_text())
        except (OSError, ValueError) as exc:
            raise ParamError(f"{self.path}: unreadable: {exc}") from exc
        if not isinstance(doc, dict) or set(doc) != {"version", "parameters"} \
                or doc["version"] != 1 or not isinstance(doc["parameters"], dict):
            raise ParamError(f"{self.path}: expected {{'version': 1, 'parameters': {{...}}}}")
        values = doc["parameters"]
        unknown = sorted(n for n in values if n not in store)
        if unknown:
            raise ParamError(f"{self.path}: unknown parameter(s) {', '.join(unknown)}")
        before = store.values()
        try:
            for name, value in values.items():
                store.set(name, value)
        except ParamError as exc:
            for name, value in before.items():
                store.set(name, value)
            raise ParamError(f"{self.path}: {exc}") from exc
        return True
