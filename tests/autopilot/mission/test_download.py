"""Mission download (vehicle → GCS): counts, items, legacy requests, snapshots, lost ACKs."""
from __future__ import annotations

from quadsitl.mission_item import MISSION_TYPE_FENCE, MISSION_TYPE_MISSION, MISSION_TYPE_RALLY
from tests.autopilot.mission.gcs_side import (M, Gcs, downloaded_items, fence_plan, rally_plan,
                                              survey_mission)


def test_empty_list_downloads_as_count_zero(gcs):
    for t in (MISSION_TYPE_MISSION, MISSION_TYPE_FENCE, MISSION_TYPE_RALLY):
        (count,) = gcs.send(gcs.request_list(t))
        assert count.get_type() == "MISSION_COUNT"
        assert (count.count, count.mission_type) == (0, t)
        assert (count.target_system, count.target_component) == (255, 190)


def test_legacy_mission_request_is_answered_with_mission_item_int(gcs):
    plan = survey_mission(3)
    gcs.upload(plan)
    gcs.send(gcs.request_list())
    (item,) = gcs.send(M.MAVLink_mission_request_message(1, 1, 2, MISSION_TYPE_MISSION))
    assert item.get_type() == "MISSION_ITEM_INT"
    assert (item.seq, item.x, item.y, item.z) == (2, plan[2].x, plan[2].y, plan[2].z)


def test_request_beyond_the_list_is_invalid_sequence(gcs):
    gcs.upload(survey_mission(2))
    gcs.send(gcs.request_list())
    replies = gcs.send(gcs.request_int(2))
    (ack,) = [r for r in replies if r.get_type() == "MISSION_ACK"]
    assert ack.type == M.MAV_MISSION_INVALID_SEQUENCE


def test_re_requested_item_is_sent_again(gcs):
    gcs.upload(survey_mission(3))
    gcs.send(gcs.request_list())
    first = gcs.send(gcs.request_int(1))
    again = gcs.send(gcs.request_int(1))  # as if the first MISSION_ITEM_INT had been lost
    assert first[0].seq == again[0].seq == 1 and first[0].x == again[0].x


def test_download_in_progress_keeps_its_snapshot_across_an_upload(proto):
    reader, writer = Gcs(proto, 255, 190, "gcs-link"), Gcs(proto, 245, 158, "api-link")
    old, new = survey_mission(4), survey_mission(2)
    writer.upload(old)
    (count,) = reader.send(reader.request_list())
    assert count.count == 4
    assert writer.upload(new).type == M.MAV_MISSION_ACCEPTED  # downloads do not block uploads
    got = [reader.send(reader.request_int(s))[0] for s in range(4)]
    assert downloaded_items(got) == old  # consistent with the MISSION_COUNT it was given
    assert downloaded_items(reader.download()) == new


def test_lost_download_ack_does_not_break_the_next_upload(proto, store):
    gcs = Gcs(proto)
    gcs.upload(survey_mission(3))
    gcs.download(send_ack=False)  # the final MISSION_ACK never arrives
    plan = survey_mission(5)
    assert gcs.upload(plan).type == M.MAV_MISSION_ACCEPTED
    assert list(store.items(MISSION_TYPE_MISSION)) == plan
    other = Gcs(proto, 245, 158, "api-link")
    other.download(send_ack=False)
    assert gcs.upload(survey_mission(2)).type == M.MAV_MISSION_ACCEPTED  # nor another's


def test_lost_download_ack_does_not_break_the_next_download(gcs):
    gcs.upload(fence_plan(), MISSION_TYPE_FENCE)
    gcs.upload(rally_plan(), MISSION_TYPE_RALLY)
    gcs.download(MISSION_TYPE_FENCE, send_ack=False)
    assert downloaded_items(gcs.download(MISSION_TYPE_RALLY)) == rally_plan()
    assert downloaded_items(gcs.download(MISSION_TYPE_FENCE)) == fence_plan()


def test_idle_download_snapshot_expires(proto):
    gcs = Gcs(proto)
    gcs.upload(survey_mission(3))
    gcs.send(gcs.request_list(), now_s=0.0)
    gcs.upload(survey_mission(1))
    proto.tick(proto.session_timeout_s + 1.0)
    # With the snapshot gone the stored list answers: item 2 no longer exists.
    replies = gcs.send(gcs.request_int(2), now_s=proto.session_timeout_s + 1.0)
    assert [r.type for r in replies if r.get_type() == "MISSION_ACK"] == \
        [M.MAV_MISSION_INVALID_SEQUENCE]


def test_upload_partner_asking_for_a_download_abandons_its_upload(gcs, proto):
    gcs.send(gcs.count(3))
    (count,) = gcs.send(gcs.request_list())
    assert count.count == 0
    assert not proto.upload_in_progress
    assert proto.tick(5.0) == []
