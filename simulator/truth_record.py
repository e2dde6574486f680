"""The simulator's own ground-truth record (``--truth-log FILE``): every physics tick's full
state, bit for bit, so two runs can be compared exactly (same seed → same bytes, whatever the
speed factor). Nothing wall-clock goes in: only simulated time and simulated quantities.

Format: the 8-byte magic ``QSTRUTH1``, a little-endian uint32 count of state values per record,
then one record per tick: int64 simulated time in µs, the state vector (float64: position NED m,
velocity NED m/s, quaternion wxyz, body rates FRD rad/s, rotor speeds rad/s) after the tick, and
the four motor commands (float64, [0, 1]) the tick integrated.
"""
from __future__ import annotations

import struct
from typing import BinaryIO, Iterator

MAGIC = b"QSTRUTH1"
N_MOTORS = 4


class TruthRecordError(ValueError):
    """Not a truth record, or a record cut short."""


class TruthRecorder:
    def __init__(self, path: str, n_state: int):
        self._rec = struct.Struct(f"<q{n_state + N_MOTORS}d")
        self._f: BinaryIO = open(path, "wb")   # buffered: one write per tick is cheap
        self._f.write(MAGIC + struct.pack("<I", n_state))

    def write(self, t_us: int, state, motor_cmd) -> None:
        self._f.write(self._rec.pack(t_us, *state, *motor_cmd))

    def close(self) -> None:
        self._f.close()


def read_records(path: str) -> Iterator[tuple[int, bytes]]:
    """(t_us, the record's bytes) per tick; TruthRecordError on a bad or cut file."""
    with open(path, "rb") as f:
        head = f.read(len(MAGIC) + 4)
        if len(head) < len(MAGIC) + 4 or head[:len(MAGIC)] != MAGIC:
            raise TruthRecordError(f"{path}: not a truth record")
        (n_state,) = struct.unpack("<I", head[len(MAGIC):])
        size = 8 + 8 * (n_state + N_MOTORS)
        while chunk := f.read(size):
            if len(chunk) != size:
                raise TruthRecordError(f"{path}: last record cut short")
            yield struct.unpack_from("<q", chunk)[0], chunk


def unpack(record: bytes) -> tuple[int, tuple[float, ...]]:
    """(t_us, state values followed by the motor commands) of one record."""
    n = (len(record) - 8) // 8
    values = struct.unpack(f"<q{n}d", record)
    return values[0], values[1:]
