"""MAVLink frames out of raw datagram bytes, by their headers alone (no CRC, no decoding).

Recording must be cheap: the recorder keeps each frame's bytes as they were and reads only the
header (message id, system, component, sequence); decoding waits for whoever reads the log
(:func:`decode_frame`).
"""
from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import development as _dialect

MAGIC_V2 = 0xFD
MAGIC_V1 = 0xFE
_SIGNED = 0x01          # MAVLink 2 incompat flag: a 13-byte signature follows the CRC
_SIGNATURE_LEN = 13

# Message names by id (the development dialect is a superset of common).
NAMES: dict[int, str] = {mid: cls.msgname for mid, cls in _dialect.mavlink_map.items()}


@dataclass(frozen=True, slots=True)
class Frame:
    msgid: int
    sysid: int
    compid: int
    seq: int
    raw: bytes

    @property
    def name(self) -> str:
        return NAMES.get(self.msgid, f"MSG_{self.msgid}")


def split_frames(data: bytes) -> tuple[list[Frame], int]:
    """(frames, bytes skipped): every complete frame in ``data``, in order. Bytes that are not
    a frame start, and a frame cut short at the end, are skipped and counted."""
    frames: list[Frame] = []
    n = len(data)
    i = 0
    skipped = 0
    while i < n:
        magic = data[i]
        if magic == MAGIC_V2 and i + 10 <= n:
            length = 12 + data[i + 1] + (_SIGNATURE_LEN if data[i + 2] & _SIGNED else 0)
            if i + length > n:
                break
            msgid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
            frames.append(Frame(msgid, data[i + 5], data[i + 6], data[i + 4],
                                bytes(data[i:i + length])))
            i += length
        elif magic == MAGIC_V1 and i + 6 <= n:
            length = 8 + data[i + 1]
            if i + length > n:
                break
            frames.append(Frame(data[i + 5], data[i + 3], data[i + 4], data[i + 2],
                                bytes(data[i:i + length])))
            i += length
        elif magic in (MAGIC_V1, MAGIC_V2):
            break  # a header cut short
        else:
            i += 1
            skipped += 1
    return frames, skipped + (n - i)


class FrameDecoder:
    """pymavlink messages from recorded frames (CRC checked): None for a frame that does not
    decode (corrupt, or a message this dialect does not know)."""

    def __init__(self, dialect=_dialect):
        self._mav = dialect.MAVLink(None)
        self._mav.robust_parsing = True

    def decode(self, raw: bytes):
        try:
            return self._mav.decode(bytearray(raw))
        except Exception:  # noqa: BLE001 — pymavlink raises assorted types on bad frames
            return None


_default_decoder: FrameDecoder | None = None


def decode_frame(raw: bytes):
    """One recorded frame as a pymavlink message, or None (see FrameDecoder)."""
    global _default_decoder
    if _default_decoder is None:
        _default_decoder = FrameDecoder()
    return _default_decoder.decode(raw)
