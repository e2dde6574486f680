"""gcs_scripts.link: connection URLs, waiting for the vehicle's heartbeat, and the client side
of the MAVLink command protocol (against the in-test command peer)."""
from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs_scripts.link import LinkError, command_long, connect, pymavlink_device
from tests.gcs_scripts.command_peer import LOST, CommandProtocolTestPeer, ack
from tests.gcs_scripts.peer_link import PEER_COMPID, PEER_SYSID, LoopbackTestPeer

ARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED
IN_PROGRESS = mavlink2.MAV_RESULT_IN_PROGRESS


@pytest.mark.parametrize("url,device,binds", [
    ("udpin:127.0.0.1:14550", "udpin:127.0.0.1:14550", True),
    ("udpout:127.0.0.1:18570", "udpout:127.0.0.1:18570", False),
    ("udp:127.0.0.1:14550", "udpin:127.0.0.1:14550", True),
    ("udp://:14540", "udpin:0.0.0.0:14540", True),
    ("udp://127.0.0.1:14540", "udpin:127.0.0.1:14540", True),
    ("udpin://0.0.0.0:14540", "udpin:0.0.0.0:14540", True),
    ("udpout://127.0.0.1:14580", "udpout:127.0.0.1:14580", False),
    ("tcp:127.0.0.1:5760", "tcp:127.0.0.1:5760", True),
    ("tcp://127.0.0.1:5760", "tcp:127.0.0.1:5760", True),
    ("tcpin://:5760", "tcpin:0.0.0.0:5760", True),
])
def test_connection_urls_map_to_pymavlink_devices(url, device, binds):
    assert pymavlink_device(url) == (device, binds)


@pytest.mark.parametrize("url", ["serial:/dev/ttyS0", "udpout:127.0.0.1", "udpout::14550",
                                 "udpin:127.0.0.1:0", "http://x:80", "udpout:host:port",
                                 "127.0.0.1:14550"])
def test_bad_urls_are_refused_with_the_url_in_the_message(url):
    with pytest.raises(LinkError, match="URL"):
        pymavlink_device(url)


def test_connect_udpout_learns_the_vehicle_ids():
    with LoopbackTestPeer() as peer, connect(peer.url, timeout_s=5) as link:
        assert (link.target_system, link.target_component) == (PEER_SYSID, PEER_COMPID)
        assert peer.of_type("HEARTBEAT")[0].type == mavlink2.MAV_TYPE_GCS


def test_connect_udpin_waits_for_the_vehicle_to_speak_first():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with LoopbackTestPeer(speak_first_to=("127.0.0.1", port)) as peer, \
            connect(f"udpin:127.0.0.1:{port}", timeout_s=5) as link:
        assert link.target_system == PEER_SYSID
        assert peer.peer_addr == ("127.0.0.1", port)


def test_connect_over_tcp():
    with LoopbackTestPeer(transport="tcp") as peer, connect(peer.url, timeout_s=5) as link:
        assert link.target_system == PEER_SYSID


class HeartbeatClock(LoopbackTestPeer):
    """A silent peer that notes when each of the client's heartbeats arrived."""

    def __init__(self, **kwargs):
        self.heartbeat_times: list[float] = []
        super().__init__(**kwargs)

    def handle(self, msg) -> None:
        if msg.get_type() == "HEARTBEAT":
            self.heartbeat_times.append(time.monotonic())


def test_no_heartbeat_is_a_clear_error_and_we_hello_fast_for_a_second_then_at_1_hz():
    with HeartbeatClock(heartbeat_after_s=3600) as silent:
        started = time.monotonic()
        with pytest.raises(LinkError, match=rf"no HEARTBEAT .* on {silent.url} within 3 s"):
            connect(silent.url, timeout_s=3.0)
        assert 2.9 < time.monotonic() - started < 4.0
        at = [t - started for t in silent.heartbeat_times]
    # A vehicle just starting misses the first hello: ten a second while it may be starting,
    # then MAVLink's 1 Hz.
    fast, slow = [t for t in at if t < 1.0], [t for t in at if t >= 1.0]
    assert len(fast) >= 8 and all(b - a < 0.3 for a, b in zip(fast, fast[1:])), at
    assert len(slow) in (1, 2, 3) and all(b - a > 0.9 for a, b in zip(slow, slow[1:])), at


def test_refused_tcp_connection_is_a_link_error():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(LinkError, match=f"cannot open tcp:127.0.0.1:{port}"):
        connect(f"tcp:127.0.0.1:{port}", timeout_s=1)


def run_command(script, timeout_s=0.2, retries=3):
    with CommandProtocolTestPeer(script) as peer, connect(peer.url, timeout_s=5) as link:
        try:
            return command_long(link, ARM, [1], timeout_s, retries), peer
        except LinkError as exc:
            return exc, peer


def test_command_answered_at_once_is_sent_once():
    result, peer = run_command([[ack(ACCEPTED)]])
    assert result.accepted and result.result_name == "MAV_RESULT_ACCEPTED"
    assert (result.attempts, peer.commands) == (1, [(ARM, 0)])


def test_unanswered_command_is_resent_with_confirmation_counting_up():
    result, peer = run_command([LOST, LOST, [ack(ACCEPTED)]])
    assert result.accepted and result.attempts == 3
    assert peer.commands == [(ARM, 0), (ARM, 1), (ARM, 2)]


def test_in_progress_stops_resending_and_waits_for_the_final_result():
    # Progress every 0.25 s, final result after 0.75 s: longer than one 0.5 s timeout.
    script = [[ack(IN_PROGRESS, 0.0, 10), ack(IN_PROGRESS, 0.25, 50), ack(IN_PROGRESS, 0.5, 90),
               ack(ACCEPTED, 0.75, 100)]]
    result, peer = run_command(script, timeout_s=0.5)
    assert result.accepted and result.progress == 100
    assert peer.commands == [(ARM, 0)]


def test_refusal_is_returned_with_its_name_not_retried():
    result, peer = run_command([[ack(mavlink2.MAV_RESULT_DENIED)]])
    assert (result.result, result.result_name) == (2, "MAV_RESULT_DENIED") and not result.accepted
    assert len(peer.commands) == 1


def test_no_ack_after_all_retries_raises_naming_the_command():
    result, peer = run_command([LOST] * 10, timeout_s=0.1, retries=2)
    assert isinstance(result, LinkError)
    assert "MAV_CMD_COMPONENT_ARM_DISARM: no COMMAND_ACK after 3 attempts" in str(result)
    assert [c for _, c in peer.commands] == [0, 1, 2]


def test_in_progress_then_silence_raises():
    result, _ = run_command([[ack(IN_PROGRESS, 0.0, 30)]], timeout_s=0.2)
    assert isinstance(result, LinkError) and "in progress (30 %)" in str(result)
