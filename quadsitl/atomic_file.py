"""Files a crash cannot tear: write beside, fsync, rename over, fsync the directory."""
from __future__ import annotations

import glob
import os
import tempfile


def _temporaries(path: str) -> str:
    directory = os.path.dirname(os.path.abspath(path))
    return os.path.join(glob.escape(directory),
                        "." + glob.escape(os.path.basename(path)) + ".*.tmp")


def remove_leftovers(path: str) -> int:
    """Delete the temporary files a write of ``path`` killed half-way left beside it (the file
    itself is whole: old or new); how many. Call before reading ``path``, from its one owner."""
    n = 0
    for tmp in glob.glob(_temporaries(path)):
        try:
            os.unlink(tmp)
            n += 1
        except FileNotFoundError:
            pass
    return n


def write_atomic(path: str, data: bytes, dir_mode: int = 0o777) -> None:
    """After a crash at any point ``path`` holds the old content or ``data``, never half. The
    temporary file (mode 0600, as mkstemp makes it) keeps that mode when renamed."""
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, mode=dir_mode, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp",
                               dir=directory)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    dir_fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
