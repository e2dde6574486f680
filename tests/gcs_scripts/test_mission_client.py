"""The mission protocol client against the in-test vehicle peer: upload, download, clear for
mission/fence/rally; NACKs reported with their MAV_MISSION_RESULT; lost and duplicated
messages recovered."""
from __future__ import annotations

import os

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs_scripts import mission_client
from gcs_scripts.link import connect
from gcs_scripts.mission_client import MissionTransferError
from gcs_scripts.mission_file import read_mission_file
from tests.conftest import REPO, wait_for
from tests.gcs_scripts.compare import same_items
from tests.gcs_scripts.mission_peer import MissionProtocolTestPeer
from tests.gcs_scripts.test_mission_file_roundtrip import HOME, full_fence, full_rally

# For transfers where nothing is lost: the peer answers within milliseconds, so a long
# timeout costs nothing, and a loaded host cannot make it expire into a resend (which the
# exact message counts below would see). Loss tests set their own, shorter timeouts.
FAST = {"timeout_s": 2.0, "retries": 5}
SQUARE = read_mission_file(os.path.join(REPO, "mission_files",
                                         "quadrotor_model_square.plan")).mission


@pytest.fixture
def vehicle():
    """(test peer, client link to it)."""
    with MissionProtocolTestPeer() as peer, connect(peer.url, timeout_s=5) as link:
        yield peer, link


def test_upload_stores_every_item_in_order(vehicle):
    peer, link = vehicle
    mission_client.upload(link, SQUARE, **FAST)
    assert same_items(peer.lists[0], SQUARE, float32=True)
    assert peer.requests_sent == list(range(len(SQUARE)))
    assert peer.items_received == list(range(len(SQUARE)))
    assert all(m.target_system == 1 for m in peer.of_type("MISSION_ITEM_INT"))


def test_download_returns_what_was_uploaded_and_acks(vehicle):
    peer, link = vehicle
    mission_client.upload(link, SQUARE, **FAST)
    back = mission_client.download(link, **FAST)
    assert same_items(back, SQUARE, float32=True)
    acks = wait_for(lambda: peer.of_type("MISSION_ACK"), 2.0)     # our ACK ends the transfer
    assert [a.type for a in acks] == [mavlink2.MAV_MISSION_ACCEPTED]


def test_fence_and_rally_go_to_their_own_lists(vehicle):
    peer, link = vehicle
    mission_client.upload(link, SQUARE, 0, **FAST)
    mission_client.upload(link, full_fence(), 1, **FAST)
    mission_client.upload(link, full_rally(), 2, **FAST)
    assert [len(peer.lists[t]) for t in (0, 1, 2)] == [len(SQUARE), 9, 2]
    got = mission_client.download_plan(link, home=HOME, **FAST)
    assert same_items(got.fence, full_fence(), float32=True)
    assert same_items(got.rally, full_rally(), float32=True)
    assert {m.mission_type for m in peer.of_type("MISSION_COUNT")} == {0, 1, 2}


def test_nack_of_the_count_is_reported_by_name(vehicle):
    peer, link = vehicle
    peer.nack_count = mavlink2.MAV_MISSION_NO_SPACE
    with pytest.raises(MissionTransferError, match="mission upload: vehicle answered "
                                                   "MAV_MISSION_NO_SPACE") as err:
        mission_client.upload(link, SQUARE, **FAST)
    assert err.value.result_name == "MAV_MISSION_NO_SPACE"
    assert peer.lists[0] == []


def test_nack_of_an_item_stops_the_upload(vehicle):
    peer, link = vehicle
    peer.nack_item = (2, mavlink2.MAV_MISSION_INVALID_PARAM4)
    with pytest.raises(MissionTransferError, match="MAV_MISSION_INVALID_PARAM4"):
        mission_client.upload(link, SQUARE, **FAST)
    assert peer.items_received == [0, 1, 2]


def test_dropped_request_is_recovered_by_our_retry(vehicle):
    """The vehicle's request for item 2 is lost and it does not re-request by itself: after our
    timeout we resend item 1, which it treats as out of sequence and asks for 2 again."""
    peer, link = vehicle
    peer.re_request = False
    peer.drop_request_seqs = {2}
    mission_client.upload(link, SQUARE, timeout_s=0.2, retries=3)
    assert peer.items_received.count(1) >= 2      # item 1 again: our retry
    assert same_items(peer.lists[0], SQUARE, float32=True)


def test_dropped_request_is_recovered_by_the_vehicles_re_request(vehicle):
    peer, link = vehicle
    peer.drop_request_seqs = {0, 3}
    # The vehicle re-requests after 0.3 s, long before our 3 s timeout would resend, and not
    # so soon that a loaded host's slow answer to a request that did arrive looks lost.
    peer.request_timeout_s = 0.3
    mission_client.upload(link, SQUARE, timeout_s=3.0, retries=2)
    assert peer.items_received == list(range(len(SQUARE)))
    assert same_items(peer.lists[0], SQUARE, float32=True)


def test_duplicate_requests_are_answered_again(vehicle):
    peer, link = vehicle
    peer.duplicate_request_seqs = {1, 4}
    mission_client.upload(link, SQUARE, **FAST)
    # Every request gets its item; the second copy of item 1 is out of sequence for the
    # vehicle, which re-requests 2, and so on: more traffic, same result.
    assert peer.items_received.count(1) >= 2 and peer.items_received.count(4) >= 2
    assert sorted(set(peer.items_received)) == list(range(len(SQUARE)))
    assert same_items(peer.lists[0], SQUARE, float32=True)


def test_legacy_mission_request_is_answered_with_mission_item_int(vehicle):
    peer, link = vehicle
    peer.legacy_requests = True
    mission_client.upload(link, SQUARE, **FAST)
    assert not peer.of_type("MISSION_ITEM")
    assert len(peer.of_type("MISSION_ITEM_INT")) == len(SQUARE)


def test_empty_upload_is_accepted_without_item_requests(vehicle):
    peer, link = vehicle
    mission_client.upload(link, SQUARE, **FAST)
    mission_client.upload(link, [], **FAST)
    assert peer.lists[0] == []


def test_unanswered_count_is_resent_then_fails(vehicle):
    peer, link = vehicle
    peer.drop_request_seqs = {0}
    peer.re_request = False
    mission_client.upload(link, SQUARE, timeout_s=0.15, retries=2)   # recovered by a resend
    assert len(peer.of_type("MISSION_COUNT")) >= 2
    with MissionProtocolTestPeer(heartbeat_period_s=0.05) as mute:
        mute.handle = lambda m: None                                 # hears nothing at all
        with connect(mute.url, timeout_s=5) as mute_link:
            with pytest.raises(MissionTransferError, match="no request for item 0 after 3 tries"):
                mission_client.upload(mute_link, SQUARE, timeout_s=0.1, retries=2)
            wait_for(lambda: len(mute.of_type("MISSION_COUNT")) >= 3, 5.0)   # all taken in
            assert len(mute.of_type("MISSION_COUNT")) == 3


def test_download_resends_a_request_whose_item_was_lost(vehicle):
    peer, link = vehicle
    mission_client.upload(link, SQUARE, **FAST)
    peer.drop_item_seqs = {3}
    back = mission_client.download(link, timeout_s=0.15, retries=3)
    assert same_items(back, SQUARE, float32=True)
    asked = [m.seq for m in peer.of_type("MISSION_REQUEST_INT")]
    assert asked.count(3) >= 2


def test_download_nack_is_reported(vehicle):
    peer, link = vehicle
    peer.nack_download = mavlink2.MAV_MISSION_DENIED
    with pytest.raises(MissionTransferError, match="mission download: vehicle answered "
                                                   "MAV_MISSION_DENIED"):
        mission_client.download(link, **FAST)


def test_clear_empties_one_list_and_reports_a_nack(vehicle):
    peer, link = vehicle
    mission_client.upload(link, SQUARE, **FAST)
    mission_client.upload(link, full_rally(), 2, **FAST)
    mission_client.clear(link, 0, **FAST)
    assert peer.lists[0] == [] and len(peer.lists[2]) == 2
    peer.nack_clear = mavlink2.MAV_MISSION_ERROR
    with pytest.raises(MissionTransferError, match="rally clear: vehicle answered "
                                                   "MAV_MISSION_ERROR"):
        mission_client.clear(link, 2, **FAST)


def test_a_repeated_ack_of_an_upload_does_not_end_the_next_transfer(vehicle):
    peer, link = vehicle
    peer.duplicate_request_seqs = {len(SQUARE) - 1}     # last item twice: the vehicle ACKs twice
    mission_client.upload(link, SQUARE, **FAST)
    # Whether the second request is answered depends on whether it arrives before the ACK
    # that ends the upload; either way the list is complete and the next transfers work.
    assert peer.items_received.count(len(SQUARE) - 1) in (1, 2)
    assert len(peer.lists[0]) == len(SQUARE)
    assert same_items(mission_client.download(link, **FAST), SQUARE, float32=True)
    mission_client.upload(link, SQUARE[:3], **FAST)
    assert len(peer.lists[0]) == 3
