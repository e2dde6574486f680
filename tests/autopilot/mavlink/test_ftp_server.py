"""autopilot.ftp_server: MAVLink FTP answered by a vehicle with no files, byte by byte."""
from __future__ import annotations

import pytest

from autopilot.mavlink import ftp_server as ftp


def answer(opcode: int, seq: int = 7, session: int = 3, data: bytes = b""):
    out = ftp.reply(ftp.request(seq, opcode, session, data))
    assert out is not None and len(out) == ftp.PAYLOAD_LEN
    return ftp.decode(out)


def test_opening_a_file_is_file_not_found_with_the_next_sequence_number():
    assert answer(ftp.OP_OPEN_FILE_RO, data=b"@PARAM/param.pck") == (
        8, 3, ftp.OP_NAK, 1, ftp.OP_OPEN_FILE_RO, bytes((ftp.ERR_FILE_NOT_FOUND,)))


@pytest.mark.parametrize("opcode, err", [
    (ftp.OP_LIST_DIRECTORY, ftp.ERR_FILE_NOT_FOUND),
    (ftp.OP_CALC_FILE_CRC32, ftp.ERR_FILE_NOT_FOUND),
    (ftp.OP_REMOVE_FILE, ftp.ERR_FILE_NOT_FOUND), (ftp.OP_RENAME, ftp.ERR_FILE_NOT_FOUND),
    (ftp.OP_CREATE_FILE, ftp.ERR_FILE_PROTECTED), (ftp.OP_OPEN_FILE_WO, ftp.ERR_FILE_PROTECTED),
    (ftp.OP_CREATE_DIRECTORY, ftp.ERR_FILE_PROTECTED),
    (ftp.OP_READ_FILE, ftp.ERR_INVALID_SESSION), (ftp.OP_BURST_READ_FILE, ftp.ERR_INVALID_SESSION),
    (ftp.OP_WRITE_FILE, ftp.ERR_INVALID_SESSION),
    (ftp.OP_TERMINATE_SESSION, ftp.ERR_INVALID_SESSION), (99, ftp.ERR_UNKNOWN_COMMAND)])
def test_each_request_gets_its_nak(opcode, err):
    assert answer(opcode) == (8, 3, ftp.OP_NAK, 1, opcode, bytes((err,)))


def test_none_and_reset_sessions_are_acked_without_data():
    for opcode in (ftp.OP_NONE, ftp.OP_RESET_SESSIONS):
        assert answer(opcode) == (8, 3, ftp.OP_ACK, 0, opcode, b"")


def test_a_resent_request_gets_the_same_response_and_the_sequence_wraps():
    req = ftp.request(65535, ftp.OP_OPEN_FILE_RO, data=b"/fs/microsd/x")
    assert ftp.reply(req) == ftp.reply(req)
    assert ftp.decode(ftp.reply(req))[0] == 0


def test_responses_are_not_answered_and_a_truncated_payload_is_read_as_zeros():
    assert ftp.reply(ftp.request(1, ftp.OP_ACK)) is None
    assert ftp.reply(ftp.request(1, ftp.OP_NAK)) is None
    # MAVLink 2 drops the payload's trailing zeros: seq 5, session 0, opcode 4 (OpenFileRO).
    assert ftp.decode(ftp.reply(bytes((5, 0, 0, ftp.OP_OPEN_FILE_RO)))) == (
        6, 0, ftp.OP_NAK, 1, ftp.OP_OPEN_FILE_RO, bytes((ftp.ERR_FILE_NOT_FOUND,)))
