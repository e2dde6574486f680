"""A 100-item upload and its download over a link that drops ~30 % of the messages each way.

The ground station here is a small state machine with its own timeouts and retries, as
QGroundControl's PlanManager has: it answers every request, re-sends its last message when the
vehicle is silent, restarts an upload the vehicle cancelled. Time is simulated (10 ms steps),
so the test is fast and, with a seeded random drop, reproducible.
"""
from __future__ import annotations

import random

import pytest

from autopilot.mission import MissionProtocol, MissionStore
from quadsitl.mission_item import MISSION_TYPE_MISSION
from tests.autopilot.mission.gcs_side import M, Wire, downloaded_items, survey_mission

GCS_SYSID, GCS_COMPID = 255, 190
GCS_TIMEOUT_S = 1.5        # the spec's default timeout ...
GCS_ITEM_TIMEOUT_S = 0.25  # ... and the one for mission item requests
DT_S = 0.01
T = (1, 1)


class GcsUpload:
    def __init__(self, items):
        self.items = items
        self.result = None
        self.restarts = 0
        self._last = None
        self._deadline = 0.0

    def _send(self, msg, now):
        self._last, self._deadline = msg, now + GCS_TIMEOUT_S
        return [msg]

    def start(self, now):
        return self._send(M.MAVLink_mission_count_message(*T, len(self.items), 0), now)

    def on_message(self, m, now):
        t = m.get_type()
        if t == "MISSION_REQUEST_INT" and m.mission_type == 0 and self.result is None:
            return self._send(M.MAVLink_mission_item_int_message(
                *T, **self.items[m.seq].to_message_fields()), now)
        if t == "MISSION_ACK" and self.result is None:
            if m.type == M.MAV_MISSION_OPERATION_CANCELLED:  # vehicle gave up: start over
                self.restarts += 1
                return self.start(now)
            self.result = m
        return []

    def on_tick(self, now):
        if self.result is None and now >= self._deadline:
            return self._send(self._last, now)  # vehicle silent: say the last thing again
        return []

    @property
    def done(self):
        return self.result is not None


class GcsDownload:
    def __init__(self):
        self.count = None
        self.items = []
        self.done = False
        self._last = None
        self._deadline = 0.0

    def _send(self, msg, now):
        item_request = msg.get_type() == "MISSION_REQUEST_INT"
        self._last = msg
        self._deadline = now + (GCS_ITEM_TIMEOUT_S if item_request else GCS_TIMEOUT_S)
        return [msg]

    def start(self, now):
        return self._send(M.MAVLink_mission_request_list_message(*T, 0), now)

    def _request_next(self, now):
        if len(self.items) == self.count:
            self.done = True  # the final ACK is sent once, as the spec has it: it may be lost
            return [M.MAVLink_mission_ack_message(*T, M.MAV_MISSION_ACCEPTED, 0)]
        return self._send(M.MAVLink_mission_request_int_message(*T, len(self.items), 0), now)

    def on_message(self, m, now):
        if self.done:
            return []
        t = m.get_type()
        if t == "MISSION_COUNT" and self.count is None:
            self.count = m.count
            return self._request_next(now)
        if t == "MISSION_ITEM_INT" and self.count is not None and m.seq == len(self.items):
            self.items.append(m)
            return self._request_next(now)
        return []  # duplicates and strays

    def on_tick(self, now):
        if not self.done and now >= self._deadline:
            return self._send(self._last, now)
        return []


def run(proto, gcs, rng, drop_p, now, limit_s=300.0):
    """Steps the GCS machine and the vehicle until the GCS is done; returns (now, stats)."""
    up, down = Wire(GCS_SYSID, GCS_COMPID), Wire(1, 1)
    stats = {"sent": 0, "dropped": 0}

    def lossy(msgs):
        kept = []
        for m in msgs:
            stats["sent"] += 1
            if rng.random() < drop_p:
                stats["dropped"] += 1
            else:
                kept.append(m)
        return kept

    to_vehicle = gcs.start(now)
    end = now + limit_s
    while not gcs.done and now < end:
        to_gcs = []
        for m in lossy(to_vehicle):
            to_gcs += proto.handle(up.carry(m), now, "radio")
        to_gcs += [m for sender, m in proto.tick(now) if sender == "radio"]
        to_vehicle = []
        for m in lossy(to_gcs):
            to_vehicle += gcs.on_message(down.carry(m), now)
        to_vehicle += gcs.on_tick(now)
        now += DT_S
    assert gcs.done, f"did not complete within {limit_s} s of simulated time"
    lossy(to_vehicle)  # a last message (the download's ACK) takes its chance too
    return now, stats


@pytest.mark.parametrize("seed", [1, 2, 3, 4])  # 4 once caught a lost upload ACK
def test_100_item_upload_and_download_complete_over_a_30_percent_lossy_link(seed, tmp_path):
    rng = random.Random(seed)
    store = MissionStore(directory=tmp_path)
    proto = MissionProtocol(store, 1, 1)
    plan = survey_mission(100)

    upload = GcsUpload(plan)
    now, up_stats = run(proto, upload, rng, 0.3, now=0.0)
    assert upload.result.type == M.MAV_MISSION_ACCEPTED
    assert list(store.items(MISSION_TYPE_MISSION)) == plan
    assert 0.2 < up_stats["dropped"] / up_stats["sent"] < 0.4  # the link really was that bad

    download = GcsDownload()
    now, down_stats = run(proto, download, rng, 0.3, now=now)
    assert download.count == 100
    assert downloaded_items(download.items) == plan
    assert 0.2 < down_stats["dropped"] / down_stats["sent"] < 0.4

    # Whether or not the download's ACK got through, the next transaction works.
    second = GcsUpload(survey_mission(10))
    run(proto, second, rng, 0.3, now=now)
    assert second.result.type == M.MAV_MISSION_ACCEPTED
    assert list(store.items(MISSION_TYPE_MISSION)) == survey_mission(10)
    reloaded = MissionStore()
    reloaded.load(tmp_path)
    assert list(reloaded.items(MISSION_TYPE_MISSION)) == survey_mission(10)
