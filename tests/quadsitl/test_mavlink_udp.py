"""quadsitl.mavlink_udp's sending side on a real loopback socket."""
from __future__ import annotations

import socket

from pymavlink.dialects.v20 import common as mavlink2

from quadsitl.mavlink_fast import HIL_SENSOR
from quadsitl.mavlink_udp import MavlinkUdp


def test_every_message_sent_gets_the_next_sequence_number_as_pymavlink_send_does():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    ep = MavlinkUdp("udpout", "127.0.0.1", rx.getsockname()[1], 1, 1)
    try:
        ep.mav.seq = 254                               # and it wraps at 256
        hb = mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
        ep.queue(hb)
        ep.queue_fast(HIL_SENSOR, 0, *([0.0] * 13), 0, 0)
        ep.queue(hb)
        ep.flush()
        data = rx.recv(65535)
        parser = mavlink2.MAVLink(None)
        msgs = parser.parse_buffer(data)
        assert [m.get_seq() for m in msgs] == [254, 255, 0]
    finally:
        ep.close()
        rx.close()
