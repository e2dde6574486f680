"""gcs_scripts.link: connection URLs, waiting for the vehicle's heartbeat, and the client side
of the MAVLink command protocol (against the in-test command peer)."""
from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs_scripts.link import LinkError, command_long, connect, pymavlink_device
from tests.conftest import wait_for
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
        waited = time.monotonic() - started
        at = list(silent.heartbeat_times)
    # The timeout cannot expire early (a deadline on the monotonic clock); late only by
    # however long a loaded host takes to wake us, so the upper bound is generous: it is
    # there to catch a wait that ignores the timeout (twice it, or forever).
    assert 3.0 <= waited < 6.0, waited
    # A vehicle just starting misses the first hello: ten a second while it may be starting,
    # then MAVLink's 1 Hz. Told apart by the gaps between the hellos as the peer heard them,
    # not by their wall-clock times (a loaded host shifts those; a gap of 0.1 s and one of
    # 1 s stay far apart): short gaps first, then only long ones.
    gaps = [b - a for a, b in zip(at, at[1:])]
    burst = next((k for k, g in enumerate(gaps) if g > 0.5), len(gaps))
    fast, slow = at[:burst + 1], at[burst + 1:]
    assert len(fast) >= 7, at                        # ~10 in the first second (5 if at 5 Hz)
    assert fast[-1] - fast[0] < 1.5, at              # for one second, not for two
    assert 1 <= len(slow) <= 3, at                   # then on at 1 Hz until the 3 s are over
    assert all(g > 0.8 for g in gaps[burst:]), at    # never faster again after the burst


def test_refused_tcp_connection_is_a_link_error():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(LinkError, match=f"cannot open tcp:127.0.0.1:{port}"):
        connect(f"tcp:127.0.0.1:{port}", timeout_s=1)


# The peer answers in a thread of this process within milliseconds; a timeout that a loaded
# host's scheduling could outlast would turn "answered once" into a resend. 1 s costs nothing
# where the peer answers, and the tests of lost commands pay it only per loss.
def run_command(script, timeout_s=1.0, retries=3, heard=0):
    """(CommandAck or LinkError, peer); ``heard``: wait until the peer has taken in that many
    COMMAND_LONGs before it closes (it drops what is still unread then)."""
    with CommandProtocolTestPeer(script) as peer, connect(peer.url, timeout_s=5) as link:
        try:
            result = command_long(link, ARM, [1], timeout_s, retries)
        except LinkError as exc:
            result = exc
        wait_for(lambda: len(peer.commands) >= heard, 5.0)
        return result, peer


def test_command_answered_at_once_is_sent_once():
    result, peer = run_command([[ack(ACCEPTED)]])
    assert result.accepted and result.result_name == "MAV_RESULT_ACCEPTED"
    assert (result.attempts, peer.commands) == (1, [(ARM, 0)])


def test_unanswered_command_is_resent_with_confirmation_counting_up():
    result, peer = run_command([LOST, LOST, [ack(ACCEPTED)]], timeout_s=0.5)
    assert result.accepted and result.attempts == 3
    assert peer.commands == [(ARM, 0), (ARM, 1), (ARM, 2)]


def test_in_progress_stops_resending_and_waits_for_the_final_result():
    # Progress every 0.3 s, final result after 0.9 s: longer than one 0.75 s timeout, while
    # each report comes 0.45 s before the timeout would (room for a loaded host's delays).
    script = [[ack(IN_PROGRESS, 0.0, 10), ack(IN_PROGRESS, 0.3, 50), ack(IN_PROGRESS, 0.6, 90),
               ack(ACCEPTED, 0.9, 100)]]
    result, peer = run_command(script, timeout_s=0.75)
    assert result.accepted and result.progress == 100
    assert peer.commands == [(ARM, 0)]


def test_refusal_is_returned_with_its_name_not_retried():
    result, peer = run_command([[ack(mavlink2.MAV_RESULT_DENIED)]])
    assert (result.result, result.result_name) == (2, "MAV_RESULT_DENIED") and not result.accepted
    assert len(peer.commands) == 1


def test_no_ack_after_all_retries_raises_naming_the_command():
    result, peer = run_command([LOST] * 10, timeout_s=0.2, retries=2, heard=3)
    assert isinstance(result, LinkError)
    assert "MAV_CMD_COMPONENT_ARM_DISARM: no COMMAND_ACK after 3 attempts" in str(result)
    assert [c for _, c in peer.commands] == [0, 1, 2]


def test_in_progress_then_silence_raises():
    result, _ = run_command([[ack(IN_PROGRESS, 0.0, 30)]], timeout_s=0.5)
    assert isinstance(result, LinkError) and "in progress (30 %)" in str(result)
