"""TEST PEER for the mission client: the vehicle side of the MAVLink mission protocol as the
spec describes it (mavlink.io/en/services/mission.html), with switchable faults. Not the
autopilot's mission store (autopilot/mission/, tested against the real vehicle elsewhere).

Upload: MISSION_COUNT → MISSION_REQUEST_INT(0..n-1), re-requested every ``request_timeout_s``
(if ``re_request``); an out-of-sequence item is dropped and the expected one re-requested; a
repeat of the last item after completion is answered with the ACK again (as PX4 does).
Download: MISSION_REQUEST_LIST → MISSION_COUNT, MISSION_REQUEST(_INT) → MISSION_ITEM_INT.
"""
from __future__ import annotations

import time

from pymavlink.dialects.v20 import common as mavlink2

from quadsitl.mission_item import MissionItem
from tests.gcs_scripts.peer_link import LoopbackTestPeer

ACCEPTED = mavlink2.MAV_MISSION_ACCEPTED


class MissionProtocolTestPeer(LoopbackTestPeer):
    def __init__(self, **kwargs):
        self.lists: dict[int, list[MissionItem]] = {0: [], 1: [], 2: []}
        # Faults, set by the test before it starts a transfer.
        self.nack_count: int | None = None           # answer MISSION_COUNT with this result
        self.nack_item: tuple[int, int] | None = None  # (seq, result): refuse that item
        self.drop_request_seqs: set[int] = set()     # first request for these seqs is lost
        self.duplicate_request_seqs: set[int] = set()  # these requests are sent twice
        self.re_request = True                       # the vehicle's own re-request timer
        # The vehicle's re-request timer. The spec's item timeout is 250 ms, but a re-request
        # the client did not need (a loaded host's delay) shows in the exact counts the tests
        # check; the tests of the timer set the spec's value or shorter.
        self.request_timeout_s = 1.0
        self.legacy_requests = False                 # ask with MISSION_REQUEST
        self.drop_item_seqs: set[int] = set()        # download: first request not answered
        self.nack_download: int | None = None        # answer MISSION_REQUEST_LIST with this
        self.nack_clear: int | None = None
        # What happened.
        self.requests_sent: list[int] = []
        self.items_received: list[int] = []
        self._rx: dict | None = None                 # upload in progress
        self._done: tuple[int, int] | None = None    # (mission_type, count) of the last upload
        super().__init__(**kwargs)

    def _ack(self, result: int, mission_type: int) -> None:
        self.send(mavlink2.MAVLink_mission_ack_message(255, 190, result, mission_type))

    def _request(self, seq: int, now_s: float | None = None) -> None:
        rx = self._rx
        rx["asked_at"] = now_s if now_s is not None else rx.get("asked_at", 0.0)
        if seq in self.drop_request_seqs:
            self.drop_request_seqs.discard(seq)      # lost on the way: the client never sees it
            return
        cls = (mavlink2.MAVLink_mission_request_message if self.legacy_requests
               else mavlink2.MAVLink_mission_request_int_message)
        for _ in range(2 if seq in self.duplicate_request_seqs else 1):
            self.requests_sent.append(seq)
            self.send(cls(255, 190, seq, rx["type"]))
        self.duplicate_request_seqs.discard(seq)

    def tick(self, now_s: float) -> None:
        rx = self._rx
        if rx is not None and self.re_request and now_s - rx["asked_at"] > self.request_timeout_s:
            self._request(rx["next"], now_s)

    def handle(self, m) -> None:
        t = m.get_type()
        now = time.monotonic()
        if t == "MISSION_COUNT":
            if self.nack_count is not None:
                self._ack(self.nack_count, m.mission_type)
                return
            if m.count == 0:
                self.lists[m.mission_type] = []
                self._ack(ACCEPTED, m.mission_type)
                return
            self._rx = {"type": m.mission_type, "count": m.count, "next": 0, "items": []}
            self._request(0, now)
        elif t == "MISSION_ITEM_INT":
            self.items_received.append(m.seq)
            rx = self._rx
            if rx is None:
                if self._done == (m.mission_type, m.seq + 1):
                    self._ack(ACCEPTED, m.mission_type)   # our ACK was lost: repeat it
                return
            if self.nack_item is not None and m.seq == self.nack_item[0]:
                self._rx = None
                self._ack(self.nack_item[1], rx["type"])
                return
            if m.seq != rx["next"]:
                self._request(rx["next"], now)            # out of sequence: ask again
                return
            rx["items"].append(MissionItem.from_message(m))
            rx["next"] += 1
            if rx["next"] == rx["count"]:
                self.lists[rx["type"]] = rx["items"]
                self._done = (rx["type"], rx["count"])
                self._rx = None
                self._ack(ACCEPTED, rx["type"])
            else:
                self._request(rx["next"], now)
        elif t == "MISSION_REQUEST_LIST":
            if self.nack_download is not None:
                self._ack(self.nack_download, m.mission_type)
                return
            self.send(mavlink2.MAVLink_mission_count_message(
                255, 190, len(self.lists[m.mission_type]), m.mission_type))
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            items = self.lists[m.mission_type]
            if m.seq in self.drop_item_seqs:
                self.drop_item_seqs.discard(m.seq)
                return
            if not 0 <= m.seq < len(items):
                self._ack(mavlink2.MAV_MISSION_INVALID_SEQUENCE, m.mission_type)
                return
            self.send(mavlink2.MAVLink_mission_item_int_message(
                255, 190, **items[m.seq].to_message_fields()))
        elif t == "MISSION_CLEAR_ALL":
            if self.nack_clear is not None:
                self._ack(self.nack_clear, m.mission_type)
                return
            self.lists[m.mission_type] = []
            self._ack(ACCEPTED, m.mission_type)
