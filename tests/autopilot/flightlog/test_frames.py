"""Frames out of datagrams by their headers; decoding them later gives the messages back."""
from __future__ import annotations

from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.dialects.v20 import common as mavlink2

from quadsitl.flightlog.frames import decode_frame, split_frames


def _v2(msg, seq: int = 0, sysid: int = 1, compid: int = 1) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    return msg.pack(mav)


def test_several_frames_in_one_datagram_come_out_in_order_with_their_headers():
    a = _v2(mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3), seq=7, sysid=5, compid=9)
    b = _v2(mavlink2.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
    frames, skipped = split_frames(a + b)
    assert skipped == 0
    assert [(f.msgid, f.name, f.sysid, f.compid) for f in frames] == [
        (0, "HEARTBEAT", 5, 9), (30, "ATTITUDE", 1, 1)]
    assert frames[0].seq == 7 and frames[0].raw == a and frames[1].raw == b


def test_a_recorded_frame_decodes_to_the_message_sent():
    raw = _v2(mavlink2.MAVLink_attitude_message(1234, 0.5, -0.25, 3.0, 0.0, 0.0, 0.0))
    m = decode_frame(split_frames(raw)[0][0].raw)
    assert m.get_type() == "ATTITUDE" and m.time_boot_ms == 1234 and m.pitch == -0.25


def test_mavlink1_frames_are_split_too():
    mav = mavlink1.MAVLink(None, srcSystem=3, srcComponent=4)
    raw = mavlink1.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav)
    frames, skipped = split_frames(raw)
    assert skipped == 0 and [(f.msgid, f.sysid, f.compid) for f in frames] == [(0, 3, 4)]


def test_signed_frames_keep_their_signature():
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.signing.secret_key = bytes(32)
    mav.signing.link_id = 0
    mav.signing.sign_outgoing = True
    raw = mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav)
    frames, _ = split_frames(raw + raw)
    assert len(frames) == 2 and frames[0].raw == raw and len(raw) == 12 + 9 + 13


def test_garbage_and_a_torn_last_frame_are_skipped_and_counted():
    good = _v2(mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3))
    frames, skipped = split_frames(b"\x00\x01" + good + good[:5])
    assert len(frames) == 1 and skipped == 2 + 5


def test_a_corrupt_frame_decodes_to_none_not_an_exception():
    raw = bytearray(_v2(mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)))
    raw[-1] ^= 0xFF   # CRC
    assert decode_frame(bytes(raw)) is None
