"""MAVLink FTP (FILE_TRANSFER_PROTOCOL) answered by a vehicle that holds no files — pure.

Ground stations try FTP before the older protocols: MAVProxy asks for ``@PARAM/param.pck``
first and, with no answer, waits out its retries (≈ 10 s at every connection) before it asks
for the parameter list. The spec: "the Drone (server) responds either with an ACK containing
the requested information, or a NAK containing an error". This server has no file system, so
every path is "file not found", writing is refused and there is never an open session; a
station falls back at once, as it does against a PX4 without the file it wants.

``reply(payload)`` maps a request's 251-byte payload to the response payload (None for a
response: ACK/NAK are not requests). Stateless, so a request re-sent with the same sequence
number gets the same response, as the spec asks.
"""
from __future__ import annotations

import struct

PAYLOAD_LEN = 251
# seq_number u16, session u8, opcode u8, size u8, req_opcode u8, burst_complete u8, padding u8,
# offset u32, then data.
_HEADER = struct.Struct("<HBBBBBBI")

OP_NONE, OP_TERMINATE_SESSION, OP_RESET_SESSIONS, OP_LIST_DIRECTORY, OP_OPEN_FILE_RO, \
    OP_READ_FILE, OP_CREATE_FILE, OP_WRITE_FILE, OP_REMOVE_FILE, OP_CREATE_DIRECTORY, \
    OP_REMOVE_DIRECTORY, OP_OPEN_FILE_WO, OP_TRUNCATE_FILE, OP_RENAME, OP_CALC_FILE_CRC32, \
    OP_BURST_READ_FILE = range(16)
OP_ACK, OP_NAK = 128, 129

ERR_INVALID_SESSION = 4
ERR_UNKNOWN_COMMAND = 7
ERR_FILE_PROTECTED = 9
ERR_FILE_NOT_FOUND = 10

_NOT_FOUND = {OP_LIST_DIRECTORY, OP_OPEN_FILE_RO, OP_REMOVE_FILE, OP_REMOVE_DIRECTORY,
              OP_TRUNCATE_FILE, OP_RENAME, OP_CALC_FILE_CRC32}
_PROTECTED = {OP_CREATE_FILE, OP_CREATE_DIRECTORY, OP_OPEN_FILE_WO}
_SESSION = {OP_TERMINATE_SESSION, OP_READ_FILE, OP_WRITE_FILE, OP_BURST_READ_FILE}


def reply(payload: bytes) -> bytes | None:
    """The response payload to one request payload (shorter ones are zero-padded, as MAVLink 2
    truncates trailing zeros), or None if ``payload`` is itself a response."""
    payload = bytes(payload).ljust(_HEADER.size, b"\0")
    seq, session, opcode, _size, _req, _burst, _pad, _offset = _HEADER.unpack_from(payload)
    if opcode in (OP_ACK, OP_NAK):
        return None
    if opcode in (OP_NONE, OP_RESET_SESSIONS):   # "None: ignored, always ACKed"; no sessions
        return _response((seq + 1) & 0xFFFF, session, OP_ACK, opcode, b"")
    if opcode in _NOT_FOUND:
        err = ERR_FILE_NOT_FOUND
    elif opcode in _PROTECTED:
        err = ERR_FILE_PROTECTED
    elif opcode in _SESSION:
        err = ERR_INVALID_SESSION
    else:
        err = ERR_UNKNOWN_COMMAND
    return _response((seq + 1) & 0xFFFF, session, OP_NAK, opcode, bytes((err,)))


def _response(seq: int, session: int, opcode: int, req_opcode: int, data: bytes) -> bytes:
    head = _HEADER.pack(seq, session, opcode, len(data), req_opcode, 0, 0, 0)
    return (head + data).ljust(PAYLOAD_LEN, b"\0")


def request(seq: int, opcode: int, session: int = 0, data: bytes = b"") -> bytes:
    """A request payload (for tests and tools): ``data`` a path, say."""
    return (_HEADER.pack(seq, session, opcode, len(data), 0, 0, 0, 0) + data).ljust(
        PAYLOAD_LEN, b"\0")


def decode(payload: bytes) -> tuple[int, int, int, int, int, bytes]:
    """(seq, session, opcode, size, req_opcode, data) of a payload."""
    payload = bytes(payload).ljust(_HEADER.size, b"\0")
    seq, session, opcode, size, req, _burst, _pad, _offset = _HEADER.unpack_from(payload)
    return seq, session, opcode, size, req, payload[_HEADER.size:_HEADER.size + size]
