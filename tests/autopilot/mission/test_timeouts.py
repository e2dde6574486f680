"""Vehicle-side timers: re-sent requests, abort after the retries, late items after an abort."""
from __future__ import annotations

from quadsitl.mission_item import MISSION_TYPE_MISSION
from tests.autopilot.mission.gcs_side import M, survey_mission


def test_unanswered_request_is_re_sent_after_the_retry_interval(gcs, proto):
    gcs.send(gcs.count(3), now_s=10.0)
    assert proto.tick(10.0 + 0.9 * proto.retry_interval_s) == []
    (req,) = gcs.receive(proto.tick(10.0 + proto.retry_interval_s))
    assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == 0
    assert (req.target_system, req.target_component) == (255, 190)
    # Progress restarts the timer for the next request.
    gcs.send(gcs.item(survey_mission(3)[0]), now_s=10.3)
    assert proto.tick(10.3 + 0.9 * proto.retry_interval_s) == []
    (req,) = gcs.receive(proto.tick(10.3 + proto.retry_interval_s))
    assert req.seq == 1


def test_upload_is_cancelled_after_the_retries_and_the_old_list_kept(gcs, proto, store):
    old = survey_mission(4)
    gcs.upload(old)
    gcs.send(gcs.count(3), now_s=0.0)
    gcs.send(gcs.item(survey_mission(3)[0]), now_s=0.0)
    resent, now, final, dt = [], 0.0, [], 0.01
    while proto.upload_in_progress and now < 60.0:
        now += dt
        for msg in gcs.receive(proto.tick(now)):
            (resent if msg.get_type() == "MISSION_REQUEST_INT" else final).append(msg)
    assert len(resent) == proto.max_retries and {r.seq for r in resent} == {1}
    acks = [m for m in final if m.get_type() == "MISSION_ACK"]
    assert len(acks) == 1 and acks[0].type == M.MAV_MISSION_OPERATION_CANCELLED
    # Given up one retry interval after the last re-send (within the tick granularity).
    assert (proto.max_retries + 1) * proto.retry_interval_s <= now + 1e-9
    assert now <= (proto.max_retries + 1) * (proto.retry_interval_s + dt)
    assert list(store.items(MISSION_TYPE_MISSION)) == old
    assert proto.tick(now + 10.0) == []  # nothing more once given up
    # A late item from the given-up upload is told it was cancelled, and a new upload works.
    (late,) = gcs.send(gcs.item(survey_mission(3)[1]), now_s=now + 10.1)
    assert late.get_type() == "MISSION_ACK" and late.type == M.MAV_MISSION_OPERATION_CANCELLED
    assert gcs.upload(survey_mission(2), now_s=now + 10.2).type == M.MAV_MISSION_ACCEPTED


def test_retry_count_and_interval_are_configurable(store):
    from autopilot.mission import MissionProtocol
    from tests.autopilot.mission.gcs_side import Gcs
    proto = MissionProtocol(store, 1, 1, retry_interval_s=1.0, max_retries=2)
    gcs = Gcs(proto)
    gcs.send(gcs.count(1), now_s=0.0)
    kinds = [m.get_type() for t in (0.5, 1.0, 1.5, 2.0, 3.0) for m in gcs.receive(proto.tick(t))]
    assert kinds == ["MISSION_REQUEST_INT", "MISSION_REQUEST_INT", "MISSION_ACK", "STATUSTEXT"]


def test_a_busy_partner_that_vanished_stops_blocking_others_after_the_abort(proto):
    from tests.autopilot.mission.gcs_side import Gcs
    gone, other = Gcs(proto, 255, 190, "gcs-link"), Gcs(proto, 245, 158, "api-link")
    gone.send(gone.count(5), now_s=0.0)
    now = 0.0
    while proto.upload_in_progress:
        now += 0.1
        proto.tick(now)
    assert other.upload(survey_mission(2), now_s=now).type == M.MAV_MISSION_ACCEPTED
