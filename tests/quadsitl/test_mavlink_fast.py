"""The hot-path codec is byte-identical to pymavlink both ways, and refuses what it cannot take."""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from quadsitl import mavlink_fast as fast

SENSOR = (123_456_789, 0.1, -0.2, -9.81, 0.01, -0.02, 0.03, 0.21, 0.01, 0.42, 1013.25, 0.0,
          488.0, 15.0, 0x1FFF, 0)

# ATTITUDE as a hand-written definition, to compare with pymavlink's generated class.
ATTITUDE_DEF = fast.MessageDefinition("ATTITUDE", 30, [
    ("uint32_t", "time_boot_ms", 0), ("float", "roll", 0), ("float", "pitch", 0),
    ("float", "yaw", 0), ("float", "rollspeed", 0), ("float", "pitchspeed", 0),
    ("float", "yawspeed", 0)])
ATTITUDE_VALUES = (1234, 0.1, -0.2, 0.3, 0.01, 0.02, -0.03)


def pymavlink_frame(msg, seq=7, sysid=1, compid=1) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    return bytes(msg.pack(mav))


def parse_with_pymavlink(data: bytes):
    parser = mavlink2.MAVLink(None)
    msgs = parser.parse_buffer(data)
    assert msgs is not None and len(msgs) == 1
    return msgs[0]


def test_hil_sensor_frame_is_byte_identical_to_pymavlink():
    ours = fast.HIL_SENSOR.frame(7, 1, 1, *SENSOR)
    assert ours == pymavlink_frame(mavlink2.MAVLink_hil_sensor_message(*SENSOR))


def test_actuator_controls_with_array_match_pymavlink():
    values = (42_000, [0.5, 0.25, 0.75, 1.0] + [0.0] * 12, 129, 1)
    ours = fast.HIL_ACTUATOR_CONTROLS.frame(200, 3, 1, *values)
    theirs = pymavlink_frame(mavlink2.MAVLink_hil_actuator_controls_message(*values), 200, 3, 1)
    assert ours == theirs


@pytest.mark.parametrize("codec, cls, values", [
    (fast.HIL_GPS, mavlink2.MAVLink_hil_gps_message,   # the simulator's fix, extensions zero
     (5_000_000, 3, 473_977_420, 85_455_940, 488_120, 70, 120, 153, -140, 55, -3, 15_860, 12,
      0, 0)),
    (fast.HIL_STATE_QUATERNION, mavlink2.MAVLink_hil_state_quaternion_message,
     (5_004_000, [0.99, 0.01, -0.02, 0.1], 0.01, -0.02, 0.3, 473_977_420, 85_455_940, 498_120,
      -140, 55, -3, 151, 151, 12, -8, -1002)),
])
def test_the_simulators_gps_and_truth_frames_are_byte_identical_to_pymavlink(codec, cls, values):
    assert codec.frame(9, 1, 1, *values) == pymavlink_frame(cls(*values), 9)


def test_trailing_zero_fields_are_cut_from_the_payload_as_mavlink2_requires():
    values = SENSOR[:12] + (0.0, 0.0, 0, 0)   # diff_pressure … id all zero: the wire tail
    ours = fast.HIL_SENSOR.frame(5, 1, 1, *values)
    assert ours == pymavlink_frame(mavlink2.MAVLink_hil_sensor_message(*values), seq=5)
    assert ours[1] == fast.HIL_SENSOR.full_len - 4 * 4 - 1
    m = fast.HIL_SENSOR.decode(ours[fast.HEADER_LEN:-2], 0, 1, 1)
    assert (m.pressure_alt, m.temperature, m.fields_updated, m.id) == (0.0, 0.0, 0, 0)


def test_pymavlink_frames_decode_to_the_same_fields():
    frame = pymavlink_frame(mavlink2.MAVLink_hil_sensor_message(*SENSOR), seq=9, sysid=4,
                            compid=2)
    frames = fast.split_frames(frame)
    assert frames == [(0, len(frame), mavlink2.MAVLINK_MSG_ID_HIL_SENSOR)]
    m = fast.HIL_SENSOR.decode(frame[fast.HEADER_LEN:-2], frame[4], frame[5], frame[6])
    ref = parse_with_pymavlink(frame)
    assert m.get_type() == "HIL_SENSOR"
    assert (m.get_srcSystem(), m.get_srcComponent(), m.get_seq()) == (4, 2, 9)
    for name in ref.fieldnames:
        assert getattr(m, name) == getattr(ref, name), name


def test_array_fields_decode_as_lists():
    values = (1, [0.1 * i for i in range(16)], 129, 1)
    frame = fast.HIL_ACTUATOR_CONTROLS.frame(0, 1, 1, *values)
    m = fast.HIL_ACTUATOR_CONTROLS.decode(frame[fast.HEADER_LEN:-2], 0, 1, 1)
    assert m.controls == pytest.approx(values[1], abs=1e-7)
    assert (m.mode, m.flags, m.time_usec) == (129, 1, 1)
    assert parse_with_pymavlink(frame).controls == m.controls


def test_several_frames_in_one_datagram_are_all_found():
    a = fast.HIL_SENSOR.frame(1, 1, 1, *SENSOR)
    b = pymavlink_frame(mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3))
    c = fast.HIL_SENSOR.frame(2, 1, 1, *SENSOR)
    frames = fast.split_frames(a + b + c)
    assert [f[2] for f in frames] == [107, 0, 107]
    assert frames[1] == (len(a), len(a) + len(b), 0)


@pytest.mark.parametrize("damage", ["crc", "truncated", "signed", "v1", "empty_tail"])
def test_anything_unusual_is_left_to_pymavlink(damage):
    frame = bytearray(fast.HIL_SENSOR.frame(1, 1, 1, *SENSOR))
    if damage == "crc":
        frame[20] ^= 0xFF
    elif damage == "truncated":
        frame = frame[:-3]
    elif damage == "signed":
        frame[2] = 0x01
    elif damage == "v1":
        frame[0] = 0xFE
    else:
        frame = frame + b"\xfd"
    assert fast.split_frames(bytes(frame)) is None


def test_nan_survives_the_round_trip():
    values = list(SENSOR)
    values[1] = math.nan
    frame = fast.HIL_SENSOR.frame(0, 1, 1, *values)
    m = fast.HIL_SENSOR.decode(frame[fast.HEADER_LEN:-2], 0, 1, 1)
    assert math.isnan(m.xacc) and m.zacc == pytest.approx(-9.81)


@pytest.mark.parametrize("cls", [mavlink2.MAVLink_attitude_message,
                                 mavlink2.MAVLink_hil_actuator_controls_message,
                                 mavlink2.MAVLink_gps_raw_int_message,
                                 mavlink2.MAVLink_autopilot_version_message])
def test_crc_extra_from_a_definition_matches_the_generated_dialect(cls):
    types = dict(zip(cls.fieldnames, cls.fieldtypes))
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    base = cls.fieldnames[:len(cls.fieldnames) - _n_extensions(cls)]
    fields = [(types[n], n, lengths[n]) for n in base]
    assert fast.crc_extra(cls.msgname, fields) == cls.crc_extra


def _n_extensions(cls) -> int:
    # pymavlink lists extension fields last in fieldnames; the XML marks where they start.
    return {"GPS_RAW_INT": 6, "AUTOPILOT_VERSION": 1}.get(cls.msgname, 0)


def test_protocol_version_definition_has_the_published_seed_and_layout():
    d = fast.PROTOCOL_VERSION_DEF
    assert d.crc_extra == 217  # MAVLINK_MSG_ID_PROTOCOL_VERSION_CRC in mavlink/c_library_v2
    assert d.unpacker.size == 22 and d.id == 300
    frame = fast.PROTOCOL_VERSION.frame(0, 1, 1, 200, 100, 200, [1] * 8, [2] * 8)
    assert fast.split_frames(frame) == [(0, len(frame), 300)]
    m = fast.PROTOCOL_VERSION.decode(frame[fast.HEADER_LEN:-2], 0, 1, 1)
    assert (m.version, m.min_version, m.max_version) == (200, 100, 200)
    assert m.spec_version_hash == [1] * 8 and m.library_version_hash == [2] * 8


def test_a_definition_encodes_as_pymavlink_does():
    d, values = ATTITUDE_DEF, ATTITUDE_VALUES
    ours = fast.FastCodec(d).frame(3, 1, 1, *values)
    assert ours == pymavlink_frame(mavlink2.MAVLink_attitude_message(*values), seq=3)


def _signing_mav(timestamp: int = 5_000_000):
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.signing.secret_key = bytes(range(32))
    mav.signing.link_id = 3
    mav.signing.timestamp = timestamp
    mav.signing.sign_outgoing = True
    mav.seq = 9
    return mav


def test_a_message_sent_on_a_signing_link_is_signed_exactly_as_pymavlink_signs_it():
    # PROTOCOL_VERSION (a definition pymavlink no longer has) goes out through this path on a
    # link that may be signing: its frame must carry the same signature pymavlink would give.
    d, values = ATTITUDE_DEF, ATTITUDE_VALUES
    theirs_mav, ours_mav = _signing_mav(), _signing_mav()
    theirs = bytes(mavlink2.MAVLink_attitude_message(*values).pack(theirs_mav))
    ours = fast.EncodedMessage(fast.FastCodec(d), *values).pack(ours_mav)
    assert ours[2] & mavlink2.MAVLINK_IFLAG_SIGNED and len(ours) == len(theirs)
    assert ours == theirs
    assert ours_mav.signing.timestamp == theirs_mav.signing.timestamp == 5_000_001
    # …and a receiver holding the key accepts it.
    rx = mavlink2.MAVLink(None)
    rx.signing.secret_key = bytes(range(32))
    rx.signing.allow_unsigned_callback = lambda mav, msg_id: False
    [m] = rx.parse_buffer(ours)
    assert m.get_type() == "ATTITUDE" and m.get_signed()


def test_a_frame_on_a_link_that_does_not_sign_stays_unsigned():
    mav = _signing_mav()
    mav.signing.sign_outgoing = False
    frame = fast.EncodedMessage(fast.PROTOCOL_VERSION, 200, 100, 200, [0] * 8, [0] * 8).pack(mav)
    assert frame[2] == 0 and fast.split_frames(frame) == [(0, len(frame), 300)]


def test_a_queued_fast_message_takes_one_sequence_number_as_a_pymavlink_one_does():
    from quadsitl.mavlink_udp import MavlinkUdp
    link = MavlinkUdp("udpout", "127.0.0.1", 9, 1, 1)
    try:
        link.queue(mavlink2.MAVLink_attitude_message(*ATTITUDE_VALUES))
        link.queue(fast.EncodedMessage(fast.PROTOCOL_VERSION, 200, 100, 200, [0] * 8, [0] * 8))
        link.queue(mavlink2.MAVLink_attitude_message(*ATTITUDE_VALUES))
        data = bytes(link._pending)
        seqs = [data[start + 4] for start, _, _ in fast.split_frames(data)]
    finally:
        link.close()
    assert seqs == [0, 1, 2]


def test_every_telemetry_stream_and_common_reply_packs_as_pymavlink_packs_it():
    # MavlinkUdp.queue sends pymavlink messages through codec_for: byte for byte the same
    from autopilot.mavlink.streams import BUILDERS
    from tests.autopilot.mavlink.test_telemetry import snapshot
    snap = snapshot(time_us=123_456_000)
    msgs = [b(snap) for b in BUILDERS.values()]
    msgs += [mavlink2.MAVLink_command_ack_message(400, 0, 0, 0, 255, 190),
             mavlink2.MAVLink_mission_item_int_message(1, 190, 3, 3, 16, 0, 1, 0.0, 2.0, 0.0,
                                                       float("nan"), 473_977_420, 85_455_940,
                                                       10.0, 0),
             mavlink2.MAVLink_mission_count_message(255, 190, 12, 0)]
    checked = 0
    for m in msgs:
        if m is None:
            continue
        codec = fast.codec_for(type(m))
        assert codec is not None, m.get_type()
        theirs = pymavlink_frame(m, 42, 1, 1)
        assert codec.frame_of(m, 42, 1, 1) == theirs, m.get_type()
        checked += 1
    assert checked >= len(BUILDERS)
    # text fields (pymavlink encodes them from str) stay with pymavlink
    assert fast.codec_for(mavlink2.MAVLink_statustext_message) is None
    assert fast.codec_for(mavlink2.MAVLink_named_value_float_message) is None
    assert fast.codec_for(fast.EncodedMessage) is None
