"""MissionStore: capacity, plan ids, atomic persistence, strict loading."""
from __future__ import annotations

import dataclasses
import json
import os

import pytest

from autopilot.mission import MissionProtocol, MissionStore, MissionStoreError, NoSpaceError
from quadsitl.mission_item import MISSION_TYPE_FENCE, MISSION_TYPE_MISSION, MISSION_TYPE_RALLY
from tests.autopilot.mission.gcs_side import (M, Gcs, fence_plan, rally_plan, rich_mission,
                                              survey_mission)


def full_store(directory=None) -> MissionStore:
    s = MissionStore(directory=directory)
    nan_yaw = dataclasses.replace(rich_mission()[2], param4=float("nan"))
    mission = rich_mission()
    mission[2] = nan_yaw
    s.replace(MISSION_TYPE_MISSION, mission)
    s.replace(MISSION_TYPE_FENCE, fence_plan())
    s.replace(MISSION_TYPE_RALLY, rally_plan())
    s.set_current(4)
    return s


def same_items(a, b) -> bool:
    """Equality that treats NaN parameters as equal (NaN means "default" in MAV_CMDs)."""
    def key(it):
        return tuple("nan" if isinstance(v, float) and v != v else v
                     for v in dataclasses.astuple(it))
    return [key(x) for x in a] == [key(x) for x in b]


def test_save_then_load_into_a_new_store_is_identical(tmp_path):
    s = full_store()
    s.save(tmp_path)
    t = MissionStore()
    t.load(tmp_path)
    for mt in (MISSION_TYPE_MISSION, MISSION_TYPE_FENCE, MISSION_TYPE_RALLY):
        assert same_items(t.items(mt), s.items(mt))
        assert t.opaque_id(mt) == s.opaque_id(mt) != 0
    assert t.current_seq == 4
    assert sorted(os.listdir(tmp_path)) == ["fence.json", "mission.json", "rally.json"]


def test_files_are_standard_json(tmp_path):
    full_store().save(tmp_path)
    text = (tmp_path / "mission.json").read_text()
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard constant {c}"))
    assert '"NaN"' in text


def test_every_accepted_upload_is_persisted_before_it_is_acknowledged(tmp_path):
    store = MissionStore(directory=tmp_path)
    gcs = Gcs(MissionProtocol(store, 1, 1))
    plan = survey_mission(7)
    assert gcs.upload(plan).type == M.MAV_MISSION_ACCEPTED
    assert gcs.upload(rally_plan(), MISSION_TYPE_RALLY).type == M.MAV_MISSION_ACCEPTED
    rebooted = MissionStore()
    rebooted.load(tmp_path)
    assert list(rebooted.items(MISSION_TYPE_MISSION)) == plan
    assert list(rebooted.items(MISSION_TYPE_RALLY)) == rally_plan()
    assert not [n for n in os.listdir(tmp_path) if n.endswith(".tmp")]  # no temp files left


def test_failed_persist_rejects_the_upload_and_keeps_the_old_list(tmp_path):
    store = MissionStore(directory=tmp_path)
    gcs = Gcs(MissionProtocol(store, 1, 1))
    old = survey_mission(3)
    gcs.upload(old)
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("")
    store.directory = str(blocker / "sub")  # cannot be created: writes fail with an OSError
    ack = gcs.upload(survey_mission(5))
    assert ack.type == M.MAV_MISSION_ERROR
    assert list(store.items(MISSION_TYPE_MISSION)) == old


def test_missing_directory_or_files_load_as_empty(tmp_path):
    s = MissionStore()
    s.load(tmp_path / "never-written")
    assert [s.count(t) for t in (0, 1, 2)] == [0, 0, 0]


@pytest.mark.parametrize("damage", [
    lambda d: d.__setitem__("surprise", 1),
    lambda d: d["items"][0].__setitem__("colour", "red"),
    lambda d: d["items"][1].pop("command"),
    lambda d: d["items"][1].__setitem__("x", "47.39"),
    lambda d: d["items"][1].__setitem__("x", 2**40),
    lambda d: d["items"][1].__setitem__("seq", 7),
    lambda d: d["items"][1].__setitem__("frame", 1),            # valid JSON, invalid plan
    lambda d: d.__setitem__("mission_type", 2),
    lambda d: d.__setitem__("format_version", 99),
    lambda d: d.__setitem__("current_seq", 500),
], ids=["top-level-key", "item-key", "missing-key", "wrong-type", "out-of-int32", "bad-seq",
        "unsupported-frame", "wrong-type-file", "future-version", "current-outside"])
def test_bad_mission_file_is_an_error_and_only_that_list_is_not_loaded(tmp_path, damage):
    good = full_store()
    good.save(tmp_path)
    doc = json.loads((tmp_path / "mission.json").read_text())
    damage(doc)
    (tmp_path / "mission.json").write_text(json.dumps(doc))
    s = MissionStore()
    with pytest.raises(MissionStoreError, match="mission.json"):
        s.load(tmp_path)
    # The bad list stays as it was (empty); the good fence and rally files still load, each
    # whole: a corrupt file must not throw away the other lists.
    assert s.count(0) == 0, "nothing of the bad list half-loaded"
    assert [s.count(t) for t in (1, 2)] == [good.count(1), good.count(2)]


@pytest.mark.parametrize("content", [b"{\"format\": \"quadsitl-mi", b"\xff\xfe\x00garbage",
                                     b"[1, 2, 3]", b"NaN", b""])
def test_corrupt_file_is_an_error_and_only_its_list_stays_as_it_was(tmp_path, content):
    good = full_store()
    good.save(tmp_path)
    (tmp_path / "rally.json").write_bytes(content)  # the last file read: the others were fine
    s = MissionStore()
    with pytest.raises(MissionStoreError, match="rally.json"):
        s.load(tmp_path)
    assert [s.count(t) for t in (0, 1, 2)] == [good.count(0), good.count(1), 0]
    loaded = full_store()
    before = {t: loaded.items(t) for t in (0, 1, 2)}
    with pytest.raises(MissionStoreError):
        loaded.load(tmp_path)
    # A loaded store keeps the list whose file is bad, and reloads the good ones unchanged
    # (compared by repr: the items hold NaN yaw, and NaN != NaN).
    assert {t: repr(loaded.items(t)) for t in (0, 1, 2)} == {t: repr(v) for t, v in before.items()}


def test_capacity_beyond_limit_raises_no_space_and_changes_nothing():
    s = MissionStore(capacity={0: 2, 1: 0, 2: 0})
    s.replace(MISSION_TYPE_MISSION, survey_mission(2))
    with pytest.raises(NoSpaceError):
        s.replace(MISSION_TYPE_MISSION, survey_mission(3))
    assert s.count(MISSION_TYPE_MISSION) == 2


def test_items_out_of_sequence_are_refused():
    s = MissionStore()
    with pytest.raises(MissionStoreError):
        s.replace(MISSION_TYPE_MISSION, [survey_mission(2)[1]])
    with pytest.raises(MissionStoreError):
        s.replace(MISSION_TYPE_FENCE, survey_mission(1))  # mission items in the fence list


def test_opaque_id_is_zero_when_empty_and_follows_content():
    s = MissionStore()
    assert s.opaque_id(MISSION_TYPE_MISSION) == 0
    s.replace(MISSION_TYPE_MISSION, survey_mission(3))
    a = s.opaque_id(MISSION_TYPE_MISSION)
    changed = survey_mission(3)
    changed[1] = dataclasses.replace(changed[1], z=changed[1].z + 1.0)
    s.replace(MISSION_TYPE_MISSION, changed)
    assert s.opaque_id(MISSION_TYPE_MISSION) not in (0, a)
    s.replace(MISSION_TYPE_MISSION, survey_mission(3))
    assert s.opaque_id(MISSION_TYPE_MISSION) == a


def test_set_current_out_of_range_is_refused():
    s = MissionStore()
    assert not s.set_current(0)
    s.replace(MISSION_TYPE_MISSION, survey_mission(3))
    assert s.set_current(2) and s.current_seq == 2
    assert not s.set_current(3) and s.current_seq == 2
    s.replace(MISSION_TYPE_MISSION, survey_mission(1))
    assert s.current_seq == 0  # a new mission starts from its first item
