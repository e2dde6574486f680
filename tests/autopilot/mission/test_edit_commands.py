"""Partial write, clear, set current, MISSION_CURRENT and MISSION_ITEM_REACHED."""
from __future__ import annotations

import pytest

from quadsitl.mission_item import MISSION_TYPE_FENCE, MISSION_TYPE_MISSION, MISSION_TYPE_RALLY
from tests.autopilot.mission.gcs_side import (M, fence_plan, rally_plan, survey_mission,
                                              waypoint)


def partial(gcs, start, end, items, mission_type=MISSION_TYPE_MISSION):
    """MISSION_WRITE_PARTIAL_LIST then the requested items; returns the final replies."""
    replies = gcs.send(M.MAVLink_mission_write_partial_list_message(1, 1, start, end,
                                                                    mission_type))
    by_seq = {it.seq: it for it in items}
    for _ in range(len(items) + 1):
        kinds = [r.get_type() for r in replies]
        if "MISSION_ACK" in kinds:
            return replies
        (req,) = replies
        replies = gcs.send(gcs.item(by_seq[req.seq]))
    raise AssertionError("partial write did not end")


def ack_of(replies):
    (ack,) = [r for r in replies if r.get_type() == "MISSION_ACK"]
    return ack


def test_partial_write_replaces_only_the_given_range(gcs, store):
    old = survey_mission(5)
    gcs.upload(old)
    new = [waypoint(1, alt_m=50.0), waypoint(2, alt_m=60.0)]
    assert ack_of(partial(gcs, 1, 2, new)).type == M.MAV_MISSION_ACCEPTED
    assert list(store.items(MISSION_TYPE_MISSION)) == [old[0], *new, old[3], old[4]]


def test_partial_write_to_the_end_with_minus_one(gcs, store):
    old = survey_mission(4)
    gcs.upload(old)
    new = [waypoint(2, alt_m=70.0), waypoint(3, alt_m=80.0)]
    assert ack_of(partial(gcs, 2, -1, new)).type == M.MAV_MISSION_ACCEPTED
    assert list(store.items(MISSION_TYPE_MISSION)) == [*old[:2], *new]


def test_partial_write_just_past_the_end_appends(gcs, store):
    old = survey_mission(3)
    gcs.upload(old)
    extra = waypoint(3, alt_m=33.0)
    assert ack_of(partial(gcs, 3, 3, [extra])).type == M.MAV_MISSION_ACCEPTED
    assert list(store.items(MISSION_TYPE_MISSION)) == [*old, extra]


def test_partial_write_keeps_the_current_item(gcs, store):
    gcs.upload(survey_mission(5))
    gcs.send(M.MAVLink_mission_set_current_message(1, 1, 3))
    partial(gcs, 0, 0, [waypoint(0, alt_m=5.0)])
    assert store.current_seq == 3


@pytest.mark.parametrize("start, end", [(4, 4), (2, 1), (0, 5), (-5, 1), (3, -1)])
def test_partial_write_outside_the_list_is_invalid_sequence(gcs, store, start, end):
    old = survey_mission(3)
    gcs.upload(old)
    ack = ack_of(gcs.send(M.MAVLink_mission_write_partial_list_message(1, 1, start, end, 0)))
    assert ack.type == M.MAV_MISSION_INVALID_SEQUENCE
    assert list(store.items(MISSION_TYPE_MISSION)) == old
    assert not gcs.proto.upload_in_progress


def test_partial_write_with_a_bad_item_keeps_the_list(gcs, store):
    old = survey_mission(3)
    gcs.upload(old)
    assert ack_of(partial(gcs, 1, 1, [waypoint(1, hold_s=-2.0)])).type == \
        M.MAV_MISSION_INVALID_PARAM1
    assert list(store.items(MISSION_TYPE_MISSION)) == old


def test_partial_write_respects_capacity(gcs, store):
    store.capacity[MISSION_TYPE_RALLY] = 3
    gcs.upload(rally_plan(3), MISSION_TYPE_RALLY)
    ack = ack_of(gcs.send(M.MAVLink_mission_write_partial_list_message(1, 1, 3, 3, 2)))
    assert ack.type == M.MAV_MISSION_NO_SPACE


def fill_all(gcs):
    gcs.upload(survey_mission(3))
    gcs.upload(fence_plan(), MISSION_TYPE_FENCE)
    gcs.upload(rally_plan(), MISSION_TYPE_RALLY)


@pytest.mark.parametrize("mission_type", [MISSION_TYPE_MISSION, MISSION_TYPE_FENCE,
                                          MISSION_TYPE_RALLY])
def test_clear_all_clears_only_its_type(gcs, store, mission_type):
    fill_all(gcs)
    before = {t: store.items(t) for t in (0, 1, 2)}
    (ack,) = gcs.send(M.MAVLink_mission_clear_all_message(1, 1, mission_type))
    assert ack.get_type() == "MISSION_ACK" and ack.type == M.MAV_MISSION_ACCEPTED
    assert ack.mission_type == mission_type
    assert (ack.target_system, ack.target_component) == (255, 190)
    for t in (0, 1, 2):
        assert store.items(t) == (() if t == mission_type else before[t])
    assert store.opaque_id(mission_type) == 0


def test_clear_all_with_type_all_clears_every_list(gcs, store):
    fill_all(gcs)
    (ack,) = gcs.send(M.MAVLink_mission_clear_all_message(1, 1, M.MAV_MISSION_TYPE_ALL))
    assert ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == M.MAV_MISSION_TYPE_ALL
    assert [store.count(t) for t in (0, 1, 2)] == [0, 0, 0]


def test_clear_all_denied_for_one_type_clears_nothing(gcs, proto, store):
    fill_all(gcs)
    proto.deny_upload_reason[MISSION_TYPE_FENCE] = "fence in use"
    replies = gcs.send(M.MAVLink_mission_clear_all_message(1, 1, M.MAV_MISSION_TYPE_ALL))
    assert ack_of(replies).type == M.MAV_MISSION_DENIED
    assert [store.count(t) for t in (0, 1, 2)] == [3, len(fence_plan()), 3]


def test_set_current_answers_mission_current(gcs, proto, store):
    changed = []
    proto.on_current_changed = changed.append
    gcs.upload(survey_mission(5))
    (cur,) = gcs.send(M.MAVLink_mission_set_current_message(1, 1, 3))
    assert cur.get_type() == "MISSION_CURRENT"
    assert (cur.seq, cur.total) == (3, 5)
    assert store.current_seq == 3 and changed == [3]
    assert [m.current for m in gcs.download()] == [0, 0, 0, 1, 0]


def test_set_current_out_of_range_is_told_by_statustext_and_changes_nothing(gcs, store):
    gcs.upload(survey_mission(5))
    gcs.send(M.MAVLink_mission_set_current_message(1, 1, 2))
    (text,) = gcs.send(M.MAVLink_mission_set_current_message(1, 1, 5))
    assert text.get_type() == "STATUSTEXT" and "5" in text.text
    assert store.current_seq == 2


def test_mission_current_message_reports_state_and_no_mission(proto, gcs):
    from tests.autopilot.mission.gcs_side import Wire
    wire = Wire(1, 1)
    empty = wire.carry(proto.mission_current_message(M.MISSION_STATE_NOT_STARTED, 2))
    assert (empty.seq, empty.total, empty.mission_state) == (0, 65535, M.MISSION_STATE_NO_MISSION)
    gcs.upload(survey_mission(4))
    cur = wire.carry(proto.mission_current_message(M.MISSION_STATE_ACTIVE, 1))
    assert (cur.seq, cur.total, cur.mission_state, cur.mission_mode) == \
        (0, 4, M.MISSION_STATE_ACTIVE, 1)
    again = wire.carry(proto.mission_current_message())  # last state kept
    assert again.mission_state == M.MISSION_STATE_ACTIVE
    reached = wire.carry(proto.item_reached_message(2))
    assert reached.get_type() == "MISSION_ITEM_REACHED" and reached.seq == 2


def test_list_changes_are_reported_to_the_node(gcs, proto):
    changed = []
    proto.on_list_changed = changed.append
    gcs.upload(survey_mission(2))
    gcs.upload(fence_plan(), MISSION_TYPE_FENCE)
    gcs.send(M.MAVLink_mission_clear_all_message(1, 1, MISSION_TYPE_MISSION))
    gcs.upload([waypoint(0, hold_s=-1.0)])  # rejected: no change reported
    assert changed == [MISSION_TYPE_MISSION, MISSION_TYPE_FENCE, MISSION_TYPE_MISSION]
