"""quadsitl.mavlink_udp on a real loopback socket: every kind of broken datagram is refused,
counted in its own category, never raised, and the next good message still comes through."""
from __future__ import annotations

import random
import socket
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from quadsitl.mavlink_fast import HIL_SENSOR
from quadsitl.mavlink_udp import MavlinkUdp
from tests.reliability import hostile


@pytest.fixture
def link():
    ep = MavlinkUdp("udpin", "127.0.0.1", 0, 1, 1)
    yield ep
    ep.close()


@pytest.fixture
def sender():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    yield s
    s.close()


def receive_all(link: MavlinkUdp, expect_datagrams: int) -> list:
    out, deadline = [], time.monotonic() + 5.0
    while link.counters.datagrams_in < expect_datagrams and time.monotonic() < deadline:
        out += link.receive()
    return out


def good_heartbeat(mav) -> bytes:
    return hostile.frame(mav, mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))


@pytest.mark.parametrize("kind", hostile.FRAMING)
def test_each_framing_fault_is_counted_in_its_category(link, sender, kind):
    builder, counter = hostile.KINDS[kind]
    mav, rng = hostile.packer(), random.Random(7)
    addr = link.sock.getsockname()
    for _ in range(20):
        sender.sendto(builder(mav, rng, 1), addr)
    sender.sendto(good_heartbeat(mav), addr)
    msgs = receive_all(link, 21)
    c = link.counters
    assert getattr(c, counter) == 20, c
    assert c.rejected() == 20 and c.bad_datagrams == 20
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"]


def test_fault_and_good_frame_in_one_datagram(link, sender):
    """A bad frame ahead of a good one costs only itself: the framer resynchronises."""
    mav = hostile.packer()
    data = hostile.bad_crc(mav, None, 1) + good_heartbeat(mav)
    sender.sendto(data, link.sock.getsockname())
    msgs = receive_all(link, 1)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
    assert link.counters.bad_crc == 1 and link.counters.rejected() == 1


def test_empty_datagram_counts_as_truncated(link, sender):
    sender.sendto(b"", link.sock.getsockname())
    assert receive_all(link, 1) == []
    assert link.counters.truncated == 1


def test_fast_path_faults_go_to_the_counting_path(link, sender):
    """The hot-path codec's ids (HIL_SENSOR): a bad CRC or an oversized length is refused and
    counted, not decoded."""
    good = HIL_SENSOR.frame(0, 250, 1, 1000, *([0.0] * 13), 0x1FFF, 0)
    bad = bytearray(good)
    bad[-2] ^= 1
    big = bytearray(good[:-2])
    big[1] = HIL_SENSOR.full_len + 10
    big += bytes(HIL_SENSOR.full_len + 10 - (len(big) - 10))
    from fastcrc.crc16 import mcrf4xx
    big += mcrf4xx(HIL_SENSOR.crc_extra_byte, mcrf4xx(bytes(big[1:]))).to_bytes(2, "little")
    addr = link.sock.getsockname()
    for d in (bytes(bad), bytes(big), good):
        sender.sendto(d, addr)
    msgs = receive_all(link, 3)
    assert [m.get_type() for m in msgs] == ["HIL_SENSOR"] and msgs[0].time_usec == 1000
    assert link.counters.bad_crc == 1 and link.counters.oversized == 1


def test_garbage_sender_does_not_become_a_peer(link, sender):
    """Telemetry goes to who sent us something we took: a sender of garbage (or a spoofed
    source) earns nothing."""
    mav = hostile.packer()
    sender.sendto(hostile.garbage(mav, random.Random(1), 1), link.sock.getsockname())
    receive_all(link, 1)
    assert link.peer is None
    sender.sendto(good_heartbeat(mav), link.sock.getsockname())
    receive_all(link, 2)
    assert link.peer == sender.getsockname()


def test_random_bytes_never_raise_and_every_refusal_is_counted(link, sender):
    rng = random.Random(3)
    addr = link.sock.getsockname()
    for i in range(1, 301):
        # Biased towards frame starts so the framer's deeper branches are reached.
        data = bytearray(rng.randrange(256) for _ in range(rng.randint(0, 400)))
        for _ in range(rng.randint(0, 4)):
            if data:
                data[rng.randrange(len(data))] = rng.choice((0xFD, 0xFE))
        bad_before = link.counters.bad_datagrams
        sender.sendto(bytes(data), addr)
        msgs = receive_all(link, i)
        assert link.counters.datagrams_in == i
        # Nothing decoded from it: then it was refused, and counted.
        assert msgs or link.counters.bad_datagrams == bad_before + 1
