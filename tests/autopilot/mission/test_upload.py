"""Mission upload (GCS → vehicle): round trips, every rejection with the old list intact,
duplicates, out-of-order items, busy and unsafe denials, legacy MISSION_ITEM."""
from __future__ import annotations

import dataclasses

import pytest

from autopilot.mission import MissionProtocol, MissionStore
from quadsitl.mission_item import MISSION_TYPE_FENCE, MISSION_TYPE_MISSION, MISSION_TYPE_RALLY
from tests.autopilot.mission.gcs_side import (LAT0_E7, PLANS, M, Gcs, downloaded_items,
                                              fence_plan, rich_mission, survey_mission, waypoint)

ALL_TYPES = (MISSION_TYPE_MISSION, MISSION_TYPE_FENCE, MISSION_TYPE_RALLY)


def only(replies, msg_type):
    found = [r for r in replies if r.get_type() == msg_type]
    assert len(found) == 1, [r.get_type() for r in replies]
    return found[0]


def start_upload(gcs, n, mission_type=MISSION_TYPE_MISSION, now_s=0.0):
    (req,) = gcs.send(gcs.count(n, mission_type), now_s)
    assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == 0
    return req


def feed(gcs, items, upto, now_s=0.0):
    """Sends items[0:upto] in order, checking each is answered by the next request."""
    for it in items[:upto]:
        (req,) = gcs.send(gcs.item(it), now_s)
        assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == it.seq + 1


@pytest.mark.parametrize("mission_type", ALL_TYPES)
def test_upload_then_download_gives_back_the_same_list(gcs, store, mission_type):
    plan = PLANS[mission_type]()
    ack = gcs.upload(plan, mission_type)
    assert ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == mission_type
    assert (ack.target_system, ack.target_component) == (255, 190)
    assert list(store.items(mission_type)) == plan
    assert store.opaque_id(mission_type) != 0
    assert downloaded_items(gcs.download(mission_type)) == plan
    for other in set(ALL_TYPES) - {mission_type}:
        assert store.count(other) == 0  # the three lists are independent


def test_a_new_upload_replaces_the_list_and_changes_its_opaque_id(gcs, store):
    gcs.upload(survey_mission(5))
    first_id = store.opaque_id(MISSION_TYPE_MISSION)
    gcs.upload(survey_mission(3))
    assert store.count(MISSION_TYPE_MISSION) == 3
    assert store.opaque_id(MISSION_TYPE_MISSION) not in (0, first_id)
    gcs.upload(survey_mission(5))
    assert store.opaque_id(MISSION_TYPE_MISSION) == first_id  # same content, same id


def test_count_zero_clears_the_list_and_is_accepted(gcs, store):
    gcs.upload(survey_mission(4))
    (ack,) = gcs.send(gcs.count(0))
    assert ack.get_type() == "MISSION_ACK" and ack.type == M.MAV_MISSION_ACCEPTED
    assert store.count(MISSION_TYPE_MISSION) == 0 and store.opaque_id(MISSION_TYPE_MISSION) == 0


def test_item_flagged_current_becomes_the_current_item(gcs, store):
    plan = survey_mission(4)
    plan[2] = dataclasses.replace(plan[2], current=1)
    gcs.upload(plan)
    assert store.current_seq == 2
    assert [m.current for m in gcs.download()] == [0, 0, 1, 0]


@pytest.mark.parametrize("mission_type, capacity", [(MISSION_TYPE_MISSION, 2000),
                                                    (MISSION_TYPE_FENCE, 256),
                                                    (MISSION_TYPE_RALLY, 32)])
def test_more_items_than_capacity_is_no_space_and_keeps_the_list(gcs, store, mission_type,
                                                                  capacity):
    plan = PLANS[mission_type]()
    gcs.upload(plan, mission_type)
    replies = gcs.send(gcs.count(capacity + 1, mission_type))
    ack = only(replies, "MISSION_ACK")
    assert ack.type == M.MAV_MISSION_NO_SPACE and ack.mission_type == mission_type
    assert list(store.items(mission_type)) == plan
    assert not gcs.proto.upload_in_progress


def test_exactly_capacity_items_fit(store):
    proto = MissionProtocol(MissionStore(capacity={0: 3, 1: 0, 2: 0}), 1, 1)
    assert Gcs(proto).upload(survey_mission(3)).type == M.MAV_MISSION_ACCEPTED


def reject_at(gcs, store, good, bad_index, bad_item, mission_type=MISSION_TYPE_MISSION):
    """Upload ``good`` with item ``bad_index`` replaced; returns the final ACK."""
    before = store.items(mission_type)
    plan = list(good)
    plan[bad_index] = bad_item
    start_upload(gcs, len(plan), mission_type)
    feed(gcs, plan, bad_index)
    replies = gcs.send(gcs.item(plan[bad_index]))
    ack = only(replies, "MISSION_ACK")
    assert only(replies, "STATUSTEXT").text  # the operator is told why
    assert store.items(mission_type) == before, "the previous list must stay intact"
    assert not gcs.proto.upload_in_progress
    return ack


@pytest.fixture
def stored(gcs, store):
    plan = survey_mission(6)
    gcs.upload(plan)
    return plan


GOOD = survey_mission(5)


@pytest.mark.parametrize("bad, result", [
    (waypoint(2, frame=M.MAV_FRAME_LOCAL_NED), M.MAV_MISSION_UNSUPPORTED_FRAME),
    (waypoint(2, frame=M.MAV_FRAME_BODY_FRD), M.MAV_MISSION_UNSUPPORTED_FRAME),
    (waypoint(2, frame=M.MAV_FRAME_MISSION), M.MAV_MISSION_UNSUPPORTED_FRAME),  # needs lat/lon
    (waypoint(2, command=M.MAV_CMD_DO_SET_SERVO), M.MAV_MISSION_UNSUPPORTED),
    (waypoint(2, command=M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION), M.MAV_MISSION_UNSUPPORTED),
    (waypoint(2, command=M.MAV_CMD_NAV_RALLY_POINT), M.MAV_MISSION_UNSUPPORTED),
    (waypoint(2, hold_s=-1.0), M.MAV_MISSION_INVALID_PARAM1),
    (waypoint(2, hold_s=float("nan")), M.MAV_MISSION_INVALID_PARAM1),
    (waypoint(2, north_e7=91 * 10**7 - LAT0_E7), M.MAV_MISSION_INVALID_PARAM5_X),
    (dataclasses.replace(waypoint(2), y=-181 * 10**7), M.MAV_MISSION_INVALID_PARAM6_Y),
    (waypoint(2, alt_m=float("nan")), M.MAV_MISSION_INVALID_PARAM7),
    (waypoint(2, command=M.MAV_CMD_NAV_LOITER_TIME, hold_s=-5.0), M.MAV_MISSION_INVALID_PARAM1),
    (waypoint(2, mission_type=MISSION_TYPE_FENCE), M.MAV_MISSION_INVALID),
], ids=["local-frame", "body-frame", "mission-frame-waypoint", "do-set-servo", "fence-in-mission",
        "rally-in-mission", "negative-hold", "nan-hold", "lat-91", "lon-minus-181", "nan-alt",
        "negative-loiter-time", "mission-type-mismatch"])
def test_bad_item_is_rejected_with_its_precise_result(gcs, store, stored, bad, result):
    ack = reject_at(gcs, store, GOOD, 2, bad)
    assert ack.type == result
    assert ack.mission_type == MISSION_TYPE_MISSION
    assert list(store.items(MISSION_TYPE_MISSION)) == stored


@pytest.mark.parametrize("target", [5.0, -1.0, 2.5, 3.0])  # 5 items: 0..4; 3 is the jump itself
def test_do_jump_outside_the_mission_is_invalid_param1(gcs, store, stored, target):
    bad = dataclasses.replace(waypoint(3), frame=M.MAV_FRAME_MISSION,
                              command=M.MAV_CMD_DO_JUMP, param1=target, param2=1.0, x=0, y=0)
    assert reject_at(gcs, store, GOOD, 3, bad).type == M.MAV_MISSION_INVALID_PARAM1
    assert list(store.items(MISSION_TYPE_MISSION)) == stored


def test_do_jump_inside_the_mission_is_accepted(gcs, store):
    plan = list(GOOD)
    plan[3] = dataclasses.replace(plan[3], frame=M.MAV_FRAME_MISSION, command=M.MAV_CMD_DO_JUMP,
                                  param1=1.0, param2=2.0, x=0, y=0)
    assert gcs.upload(plan).type == M.MAV_MISSION_ACCEPTED


def test_fence_polygon_with_inconsistent_vertex_count_is_invalid_param1(gcs, store):
    good = fence_plan()
    gcs.upload(good, MISSION_TYPE_FENCE)
    short = [it for it in good if it.seq != 5]  # the triangle loses a vertex: 2 of "3"
    short = [it.with_seq(i) for i, it in enumerate(short)]
    ack = gcs.upload(short, MISSION_TYPE_FENCE)
    assert ack.type == M.MAV_MISSION_INVALID_PARAM1
    assert list(store.items(MISSION_TYPE_FENCE)) == good


def test_fence_polygon_with_too_few_vertices_is_invalid_param1(gcs, store):
    bad = [dataclasses.replace(it, param1=2.0) for it in fence_plan()[4:6]]
    ack = gcs.upload([it.with_seq(i) for i, it in enumerate(bad)], MISSION_TYPE_FENCE)
    assert ack.type == M.MAV_MISSION_INVALID_PARAM1
    assert gcs.proto.store.count(MISSION_TYPE_FENCE) == 0


def test_rejected_item_re_sent_gets_the_same_rejection(gcs, store, stored):
    bad = waypoint(1, hold_s=-1.0)
    start_upload(gcs, 3)
    feed(gcs, GOOD, 1)
    first = only(gcs.send(gcs.item(bad)), "MISSION_ACK")
    (again,) = gcs.send(gcs.item(bad))  # as if our NACK had been lost
    assert again.get_type() == "MISSION_ACK" and again.type == first.type


def test_duplicate_items_are_ignored_and_the_upload_completes(gcs, store):
    plan = survey_mission(6)
    start_upload(gcs, 6)
    for it in plan[:-1]:
        gcs.send(gcs.item(it))
        assert gcs.send(gcs.item(it)) == [], "a duplicate of the item just received"
    replies = gcs.send(gcs.item(plan[-1]))
    assert only(replies, "MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    # After the end, a duplicate of the last item means our ACK may be lost: it is repeated.
    assert only(gcs.send(gcs.item(plan[-1])), "MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert list(store.items(MISSION_TYPE_MISSION)) == plan


def test_out_of_order_item_is_dropped_and_the_expected_one_re_requested(gcs, store):
    plan = survey_mission(6)
    start_upload(gcs, 6)
    feed(gcs, plan, 2)
    for wrong in (plan[4], plan[0]):  # ahead, and far behind
        (req,) = gcs.send(gcs.item(wrong))
        assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == 2
    for it in plan[2:]:
        replies = gcs.send(gcs.item(it))
    assert only(replies, "MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert list(store.items(MISSION_TYPE_MISSION)) == plan


def test_peer_sending_only_wrong_items_is_eventually_cancelled(gcs, proto, store, stored):
    start_upload(gcs, 4)
    wrong = survey_mission(4)[3]
    replies = []
    for _ in range(proto.max_retries + 1):
        replies = gcs.send(gcs.item(wrong))
    assert only(replies, "MISSION_ACK").type == M.MAV_MISSION_OPERATION_CANCELLED
    assert not proto.upload_in_progress
    assert list(store.items(MISSION_TYPE_MISSION)) == stored


def test_lost_final_ack_is_repeated_when_the_last_item_is_re_sent(gcs, proto, store):
    plan = survey_mission(3)
    gcs.upload(plan)
    for now_s in (1.0, 30.0):  # however long the GCS took to notice
        proto.tick(now_s)
        (again,) = gcs.send(gcs.item(plan[-1]), now_s=now_s)
        assert again.get_type() == "MISSION_ACK" and again.type == M.MAV_MISSION_ACCEPTED
    assert gcs.send(gcs.item(plan[0]), now_s=31.0) == []  # not the last item: no transfer
    assert list(store.items(MISSION_TYPE_MISSION)) == plan


def test_malformed_message_is_reported_and_changes_nothing(proto, store, stored):
    # Hand-built objects (no wire, so source ids 0/0) with fields of the wrong type.
    (req,) = proto.handle(M.MAVLink_mission_count_message(1, 1, 2, 0), 0.0, "bench")
    assert req.get_type() == "MISSION_REQUEST_INT"
    bad = M.MAVLink_mission_item_int_message(1, 1, 0, 6, 16, 0, 1, 0, 0, 0, 0, "north", None,
                                             10.0, 0)
    assert [r.get_type() for r in proto.handle(bad, 0.0, "bench")] == ["STATUSTEXT"]
    assert proto.upload_in_progress  # the upload goes on: the item will be re-requested
    bad_count = M.MAVLink_mission_count_message(1, 1, "three", 0)
    assert [r.get_type() for r in proto.handle(bad_count, 0.0, "bench")] == ["STATUSTEXT"]
    assert proto.upload_in_progress
    assert list(store.items(MISSION_TYPE_MISSION)) == stored


def test_own_messages_looped_back_are_ignored(proto):
    looped = Gcs(proto, sysid=1, compid=1)
    assert looped.send(looped.count(3)) == []
    assert not proto.upload_in_progress


def test_second_partner_is_denied_while_an_upload_runs_and_the_first_completes(proto, store,
                                                                               stored):
    qgc, mavsdk = Gcs(proto, 255, 190, "gcs-link"), Gcs(proto, 245, 158, "api-link")
    plan = survey_mission(4)
    start_upload(qgc, 4)
    feed(qgc, plan, 1)
    for msg in (mavsdk.count(2), M.MAVLink_mission_clear_all_message(1, 1, 0),
                M.MAVLink_mission_write_partial_list_message(1, 1, 0, 0, 0)):
        replies = mavsdk.send(msg)
        ack = only(replies, "MISSION_ACK")
        assert ack.type == M.MAV_MISSION_DENIED
        assert (ack.target_system, ack.target_component) == (245, 158)
    assert list(store.items(MISSION_TYPE_MISSION)) == stored
    for it in plan[1:]:
        replies = qgc.send(qgc.item(it))
    assert only(replies, "MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert list(store.items(MISSION_TYPE_MISSION)) == plan


def test_same_ids_on_another_link_are_another_partner(proto, store):
    a, b = Gcs(proto, 255, 190, "gcs-link"), Gcs(proto, 255, 190, "api-link")
    start_upload(a, 2)
    assert only(b.send(b.count(2)), "MISSION_ACK").type == M.MAV_MISSION_DENIED


def test_unsafe_upload_is_denied_with_the_reason_and_the_list_kept(gcs, proto, store, stored):
    proto.deny_upload_reason[MISSION_TYPE_MISSION] = "mission running in flight"
    replies = gcs.send(gcs.count(3))
    assert only(replies, "MISSION_ACK").type == M.MAV_MISSION_DENIED
    assert "mission running in flight" in only(replies, "STATUSTEXT").text
    replies = gcs.send(M.MAVLink_mission_clear_all_message(1, 1, MISSION_TYPE_MISSION))
    assert only(replies, "MISSION_ACK").type == M.MAV_MISSION_DENIED
    assert list(store.items(MISSION_TYPE_MISSION)) == stored
    # Other lists are not covered by the mission's flag.
    assert gcs.upload(fence_plan(), MISSION_TYPE_FENCE).type == M.MAV_MISSION_ACCEPTED


def test_unsafe_flag_raised_during_an_upload_denies_the_swap(gcs, proto, store, stored):
    plan = survey_mission(3)
    start_upload(gcs, 3)
    feed(gcs, plan, 2)
    proto.deny_upload_reason[MISSION_TYPE_MISSION] = "mission running in flight"
    ack = only(gcs.send(gcs.item(plan[2])), "MISSION_ACK")
    assert ack.type == M.MAV_MISSION_DENIED
    assert list(store.items(MISSION_TYPE_MISSION)) == stored


def test_gcs_cancelling_its_upload_keeps_the_old_list(gcs, proto, store, stored):
    start_upload(gcs, 3)
    feed(gcs, survey_mission(3), 1)
    assert gcs.send(gcs.ack(M.MAV_MISSION_OPERATION_CANCELLED)) == []
    assert not proto.upload_in_progress
    assert list(store.items(MISSION_TYPE_MISSION)) == stored
    assert proto.tick(10.0) == []  # no more requests for a cancelled upload


def test_new_count_from_the_same_partner_restarts_the_upload(gcs, store):
    start_upload(gcs, 5)
    feed(gcs, survey_mission(5), 3)
    plan = survey_mission(2)
    assert gcs.upload(plan).type == M.MAV_MISSION_ACCEPTED
    assert list(store.items(MISSION_TYPE_MISSION)) == plan


def test_legacy_mission_item_is_accepted_and_converted(gcs, store):
    start_upload(gcs, 2)
    replies = gcs.send(M.MAVLink_mission_item_message(
        1, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
        47.5, 8.25, 12.0, MISSION_TYPE_MISSION))
    assert only(replies, "MISSION_REQUEST_INT").seq == 1  # still asks in the INT form
    replies = gcs.send(M.MAVLink_mission_item_message(
        1, 1, 1, M.MAV_FRAME_MISSION, M.MAV_CMD_CONDITION_DELAY, 0, 1, 2.0, 0, 0, 0, 0, 0, 0,
        MISSION_TYPE_MISSION))
    assert only(replies, "MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    first, second = store.items(MISSION_TYPE_MISSION)
    assert (first.x, first.y, first.z) == (475000000, 82500000, 12.0)
    assert second.command == M.MAV_CMD_CONDITION_DELAY and second.param1 == 2.0


def test_legacy_mission_item_with_non_finite_latitude_is_invalid_param5(gcs, store, stored):
    start_upload(gcs, 1)
    replies = gcs.send(M.MAVLink_mission_item_message(
        1, 1, 0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
        float("nan"), 8.0, 10.0, MISSION_TYPE_MISSION))
    assert only(replies, "MISSION_ACK").type == M.MAV_MISSION_INVALID_PARAM5_X
    assert list(store.items(MISSION_TYPE_MISSION)) == stored


def test_messages_for_another_vehicle_are_ignored(proto, store):
    other = Gcs(proto)
    assert other.send(M.MAVLink_mission_count_message(2, 1, 3, 0)) == []
    assert other.send(M.MAVLink_mission_count_message(1, 50, 3, 0)) == []
    assert not proto.upload_in_progress


def test_broadcast_target_is_answered(proto):
    (req,) = Gcs(proto).send(M.MAVLink_mission_count_message(0, 0, 1, 0))
    assert req.get_type() == "MISSION_REQUEST_INT"


def test_unknown_mission_type_is_invalid(gcs, store):
    ack = only(gcs.send(gcs.count(2, mission_type=7)), "MISSION_ACK")
    assert ack.type == M.MAV_MISSION_INVALID
    assert not gcs.proto.upload_in_progress


def test_yaw_nan_means_keep_heading_and_is_accepted(gcs, store):
    plan = [dataclasses.replace(waypoint(0), param4=float("nan")),
            dataclasses.replace(waypoint(1, command=M.MAV_CMD_NAV_TAKEOFF), z=float("nan"))]
    assert gcs.upload(plan).type == M.MAV_MISSION_ACCEPTED
    assert store.count(MISSION_TYPE_MISSION) == 2


def test_position_values_are_stored_exactly(gcs, store):
    it = dataclasses.replace(waypoint(0), x=-899999999, y=1799999999)
    gcs.upload([it])
    assert store.items(MISSION_TYPE_MISSION)[0].x == -899999999
    assert store.items(MISSION_TYPE_MISSION)[0].y == 1799999999


def test_rich_mission_survives_the_wire(gcs, store):
    plan = rich_mission()
    gcs.upload(plan)
    assert list(store.items(MISSION_TYPE_MISSION)) == plan
