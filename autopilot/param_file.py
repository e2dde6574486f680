"""Parameters that survive a restart: one JSON file, written atomically, names checked on load.

Every parameter is written, so a file is complete and readable by a person. Unknown names
or bad values in the file are errors and nothing is applied (the store keeps what it had), as
with every other file we read.
"""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from quadsitl.paramspec import ParamError, ParamStore


class ParamFile:
    def __init__(self, directory: str):
        self.path = Path(directory) / "parameters.json"

    def save(self, store: ParamStore) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=".parameters.")
        try:
            with os.fdopen(fd, "w") as f:
                json.dump({"version": 1, "parameters": store.values()}, f, indent=1,
                          sort_keys=True)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise

    def load_into(self, store: ParamStore) -> bool:
        """Apply the file's values; False if there is no file. ParamError names what is wrong."""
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
