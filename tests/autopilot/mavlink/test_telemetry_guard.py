"""Nothing in telemetry can kill the flight stack: a value that does not fit its MAVLink field
is clamped (or the message skipped), counted, and said once; never raised."""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.mavlink import telemetry
from quadsitl.modes import FlightMode
from autopilot.mavlink.streams import GCS_RATES_HZ, Stream
from quadsitl.mavlink_fast import HIL_ACTUATOR_CONTROLS
from quadsitl.mavlink_udp import MavlinkUdp

NAN = float("nan")


def _link() -> MavlinkUdp:
    return MavlinkUdp("udpin", "127.0.0.1", 0, 1, 1)


def _pending(link: MavlinkUdp) -> list:
    parser = mavlink2.MAVLink(None)
    return parser.parse_buffer(bytes(link._pending)) or []


def test_a_time_past_uint32_is_clamped_counted_and_said_once(capsys):
    link = _link()
    try:
        # the old crash: time_boot_ms of a Unix-epoch clock (struct.error in pack)
        for value in (1.0, 2.0, 3.0):
            link.queue(telemetry.named_value_float(1_798_000_000_000, "QS_CTRL", value))
        assert link.counters.clamped_out == 3 and link.counters.dropped_out == 0
        msgs = _pending(link)
        values = [m for m in msgs if m.get_type() == "NAMED_VALUE_FLOAT"]
        assert [(m.time_boot_ms, m.value) for m in values] == [(2**32 - 1, v) for v in (1, 2, 3)]
        assert [m.name for m in values] == ["QS_CTRL"] * 3
        texts = [m.text for m in msgs if m.get_type() == "STATUSTEXT"]
        assert texts == ["NAMED_VALUE_FLOAT out of range: clamped"]   # once
        seqs = [m.get_seq() for m in msgs]
        assert seqs == list(range(len(msgs)))      # the notice takes a number of its own
        err = capsys.readouterr().err
        assert err.count("NAMED_VALUE_FLOAT.time_boot_ms out of range") == 1
    finally:
        link.close()


def test_integer_fields_take_nan_inf_and_fractions_floats_beyond_float32():
    link = _link()
    try:
        link.queue(mavlink2.MAVLink_global_position_int_message(
            -5, NAN, math.inf, 3.6, -math.inf, 0, 0, 0, 36000))
        link.queue(mavlink2.MAVLink_attitude_message(0, 1e39, -1e39, NAN, 0.0, 0.0, 0.0))
        gpi, _, att, _ = _pending(link)
        assert (gpi.time_boot_ms, gpi.lat, gpi.lon, gpi.alt, gpi.relative_alt) \
            == (0, 0, 2**31 - 1, 4, -2**31)
        assert att.roll > 3.4e38 and att.pitch < -3.4e38 and math.isnan(att.yaw)
        assert link.counters.clamped_out == 2
    finally:
        link.close()


def test_the_hot_path_codec_is_guarded_too():
    link = _link()
    try:
        link.queue_fast(HIL_ACTUATOR_CONTROLS, 2**64, [0.5] * 16, 129, 1)   # past the u64
        [m, _] = _pending(link)
        assert m.time_usec == 2**64 - 1 and list(m.controls) == [0.5] * 16
        assert link.counters.clamped_out == 1
    finally:
        link.close()


def _snapshot(**changes) -> telemetry.Snapshot:
    base = dict(
        time_us=12_345_678, armed=True, mode=FlightMode.LOITER, landed=False,
        pos_ned_m=(NAN,) * 3, vel_ned_mps=(NAN,) * 3, roll_rad=NAN, pitch_rad=NAN,
        yaw_rad=NAN, rates_frd_radps=(NAN,) * 3, q_wxyz=(NAN,) * 4, lat_deg=NAN, lon_deg=NAN,
        alt_amsl_m=NAN, home=(NAN, NAN, NAN, 0.0, 0.0, 0.0), sensors_present=0x2F,
        sensors_healthy=0x2F, prearm_ok=False, battery_v=NAN, battery_a=NAN, battery_pct=-1,
        system_status=mavlink2.MAV_STATE_ACTIVE, motor_cmd=(NAN,) * 4, thrust_sp_frac=NAN)
    base.update(changes)
    return telemetry.Snapshot(**base)


def test_a_message_that_cannot_be_built_is_skipped_and_counted_not_raised(capsys):
    """A diverged estimate (NaN everywhere): the builders that need integers of it cannot
    make their message; the stream goes on with the others."""
    link = _link()
    try:
        stream = Stream(link, GCS_RATES_HZ)
        for t_us in (0, 1_000_000, 2_000_000):
            stream.emit(_snapshot(time_us=t_us))
        sent = {m.get_type() for m in _pending(link)}
        assert {"HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED"} <= sent   # floats: NaN is fine
        for skipped in ("GLOBAL_POSITION_INT", "HOME_POSITION", "VFR_HUD", "SYS_STATUS",
                        "SERVO_OUTPUT_RAW"):
            assert skipped not in sent
        c = link.counters
        assert c.dropped_out >= 3 * 5
        texts = [m.text for m in _pending(link) if m.get_type() == "STATUSTEXT"]
        assert "GLOBAL_POSITION_INT out of range: skipped" in texts
        assert len(texts) == len(set(texts))       # each said once
        err = capsys.readouterr().err
        assert err.count("GLOBAL_POSITION_INT out of range") == 1
        # nothing to say is nothing: builders return None when they have no message
        link.queue(telemetry.home_position(_snapshot(home=None)))
    finally:
        link.close()


def test_builders_say_what_they_could_not_build():
    bad = telemetry.global_position_int(_snapshot())
    assert isinstance(bad, telemetry.Unbuilt) and bad.get_type() == "GLOBAL_POSITION_INT"
    assert isinstance(bad.error, ValueError)
    good = telemetry.attitude(_snapshot())
    assert good.get_type() == "ATTITUDE"
