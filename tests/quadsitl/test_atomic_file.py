"""quadsitl.atomic_file: whole files, and the leftovers of a write killed half-way."""
from __future__ import annotations

import os

from quadsitl.atomic_file import remove_leftovers, write_atomic


def test_a_write_replaces_the_file_whole_and_leaves_nothing_beside_it(tmp_path):
    path = tmp_path / "sub" / "parameters.json"
    write_atomic(str(path), b"old")
    write_atomic(str(path), b"new")
    assert path.read_bytes() == b"new"
    assert sorted(os.listdir(path.parent)) == ["parameters.json"]
    assert oct(path.stat().st_mode & 0o777) == "0o600"       # mkstemp's mode, kept


def test_leftovers_of_a_killed_write_are_removed_and_nothing_else(tmp_path):
    path = tmp_path / "parameters.json"
    write_atomic(str(path), b"whole")
    for name in (".parameters.json.abc123.tmp", ".parameters.json.x.tmp",   # killed writes
                 ".mission.json.abc.tmp", "parameters.json.bak", "other.tmp"):
        (tmp_path / name).write_bytes(b"half")
    assert remove_leftovers(str(path)) == 2
    assert sorted(os.listdir(tmp_path)) == [".mission.json.abc.tmp", "other.tmp",
                                            "parameters.json", "parameters.json.bak"]
    assert path.read_bytes() == b"whole"
