"""autopilot.streams: simulated-time schedules, and the wall-time cap of default streams on a
fast link, on a real UDP socket (the link the autopilot's API streams go out on)."""
from __future__ import annotations

import socket

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.mavlink.streams import Stream
from quadsitl.mavlink_udp import MavlinkUdp
from tests.autopilot.mavlink.test_telemetry import snapshot


class WallClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def run(stream, clock, sim_s: float, speed: float) -> None:
    """``sim_s`` of 4 ms ticks, the wall clock advancing 4 ms / ``speed`` a tick."""
    for k in range(int(round(sim_s * 250))):
        clock.t += 0.004 / speed
        stream.emit(snapshot(time_us=4000 * (k + 1)))
        stream.link.flush()


def received(rx) -> dict[str, int]:
    parser, counts = mavlink2.MAVLink(None), {}
    while True:
        try:
            data = rx.recv(65535)
        except BlockingIOError:
            return counts
        for m in parser.parse_buffer(data) or []:
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1


def pair():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    rx.setblocking(False)
    return rx, MavlinkUdp("udpout", "127.0.0.1", rx.getsockname()[1], 1, 1)


def test_default_rates_run_in_simulated_time_and_the_cap_binds_only_above_real_time():
    rates = {"ATTITUDE": 50.0, "HEARTBEAT": 1.0}
    for speed, cap, lo, hi in ((1.0, 4.0, 101, 101), (16.0, 0.0, 101, 101), (16.0, 4.0, 20, 26)):
        rx, link = pair()
        clock = WallClock()
        try:
            run(Stream(link, rates, cap, clock), clock, 2.0, speed)
            got = received(rx)
        finally:
            link.close()
            rx.close()
        # ticks 4 ms … 2 s, both ends due: 101 ATTITUDE uncapped; at 16× real time the
        # 0.125 wall s allow 4 × 50 per wall second, about 25; HEARTBEAT (at 0, 1 and 2 s) is
        # never capped
        assert lo <= got["ATTITUDE"] <= hi, (speed, cap, got)
        assert got["HEARTBEAT"] == 3, (speed, cap, got)


def test_a_rate_asked_for_by_set_message_interval_is_never_capped():
    rx, link = pair()
    clock = WallClock()
    try:
        s = Stream(link, {"ATTITUDE": 50.0}, 4.0, clock)
        assert s.set_interval(mavlink2.MAVLINK_MSG_ID_ATTITUDE, 4000) == \
            mavlink2.MAV_RESULT_ACCEPTED                         # every IMU sample
        run(s, clock, 1.0, 16.0)
        assert received(rx)["ATTITUDE"] == 250                  # 4 ms … 1 s
        assert s.set_interval(mavlink2.MAVLINK_MSG_ID_ATTITUDE, 0) == \
            mavlink2.MAV_RESULT_ACCEPTED                         # back to the default: capped
        assert "ATTITUDE" not in s.requested
    finally:
        link.close()
        rx.close()



def test_a_cap_lifted_mid_run_lets_every_message_through_from_the_next_tick():
    rx, link = pair()
    clock = WallClock()
    try:
        s = Stream(link, {"ATTITUDE": 50.0}, 4.0, clock)
        run(s, clock, 1.0, 16.0)
        assert 10 <= received(rx)["ATTITUDE"] <= 14       # 4 × 50 per wall second, 1/16 s
        s.wall_cap = 0.0            # QS_TLM_API_WCAP set to 0 while held messages wait
        for k in range(250, 500):   # the second simulated second
            clock.t += 0.004 / 16.0
            s.emit(snapshot(time_us=4000 * (k + 1)))
            link.flush()
        assert received(rx)["ATTITUDE"] == 50
    finally:
        link.close()
        rx.close()
