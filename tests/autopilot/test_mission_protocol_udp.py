"""The MAVLink mission protocol against the running autopilot, over real loopback UDP.

The ground station is plain pymavlink, implementing the GCS side of the protocol here: upload
(MISSION_COUNT, answer each MISSION_REQUEST_INT with MISSION_ITEM_INT, the vehicle's final
MISSION_ACK), download (MISSION_REQUEST_LIST, MISSION_REQUEST_INT per item, our MISSION_ACK),
re-sending its last message when the vehicle is silent. Most tests run the autopilot alone
(the mission protocol runs on wall-clock link timers, no simulated time needed); the
MISSION_CURRENT stream needs the simulator too, since it is scheduled in simulated time.
"""
from __future__ import annotations

import dataclasses
import json
import math
import signal
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as MAV

from quadsitl.mission_item import MissionItem
from quadsitl.ports import instance_ports
from tests.autopilot.mission import gcs_side as shared_plans
from tests.conftest import Proc, free_instance
from tests.lossy_proxy import LossyProxy
from tests.stack import autopilot_args, simulator_args

pytestmark = pytest.mark.integration

GCS_SYSID, GCS_COMPID = 255, 190
OTHER_SYSID = 250                      # a second ground station on the same port
LAT0, LON0 = 473977419, 85455938       # PX4's Zürich home, degrees × 1e7
GRA = MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
MIS = MAV.MAV_FRAME_MISSION
NAN = float("nan")
UINT16_MAX = 65535
FENCE, RALLY = MAV.MAV_MISSION_TYPE_FENCE, MAV.MAV_MISSION_TYPE_RALLY


def result_name(value: int) -> str:
    entry = MAV.enums["MAV_MISSION_RESULT"].get(value)
    return entry.name if entry else str(value)


# ---- plans (every value exact in float32, the wire's type) --------------------------------------
def rich_mission() -> list[MissionItem]:
    """Every mission command the vehicle flies, once; a NaN yaw ("keep heading") included."""
    return shared_plans.rich_mission(nan_yaw=True)


def survey(n: int, alt0: float = 10.0) -> list[MissionItem]:
    return [MissionItem(i, GRA, MAV.MAV_CMD_NAV_WAYPOINT, x=LAT0 + 37 * i, y=LON0 - 11 * i,
                        z=alt0 + (i % 9), param2=float(i % 3)) for i in range(n)]


def fence_plan() -> list[MissionItem]:
    """An inclusion square, an exclusion circle and a return point."""
    d = 20000
    corners = [(-d, -d), (-d, d), (d, d), (d, -d)]
    items = [MissionItem(0, MAV.MAV_FRAME_GLOBAL_INT,
                         MAV.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, param1=4.0,
                         x=LAT0 + a, y=LON0 + b, mission_type=FENCE) for a, b in corners]
    items.append(MissionItem(0, MAV.MAV_FRAME_GLOBAL_INT, MAV.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
                             param1=15.0, x=LAT0 - 5000, y=LON0, mission_type=FENCE))
    items.append(MissionItem(0, MAV.MAV_FRAME_GLOBAL_INT, MAV.MAV_CMD_NAV_FENCE_RETURN_POINT,
                             x=LAT0, y=LON0, z=30.0, mission_type=FENCE))
    return [it.with_seq(i) for i, it in enumerate(items)]


rally_plan = shared_plans.rally_plan


def key(item: MissionItem) -> tuple:
    """An item as a comparable tuple: NaN equals NaN (it means "default" in several params)."""
    return tuple("NaN" if isinstance(v, float) and math.isnan(v) else v
                 for v in dataclasses.astuple(item))


def keys(items) -> list[tuple]:
    return [key(it) for it in items]


def as_items(msgs) -> list[MissionItem]:
    """What a download delivered, with the per-download "current" flag cleared."""
    return [dataclasses.replace(MissionItem.from_message(m), current=0) for m in msgs]


# ---- the ground station ------------------------------------------------------------------------
class AutopilotExited(AssertionError):
    """The autopilot process ended while we waited for it to answer."""


class MissionGcs:
    """A pymavlink ground station on ``udpout:127.0.0.1:port`` speaking the mission protocol to
    vehicle ``target_sysid``. ``retry_s``: re-send the last message after this much silence."""

    def __init__(self, port: int, target_sysid: int, sysid: int = GCS_SYSID,
                 compid: int = GCS_COMPID, retry_s: float = 0.5):
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid,
                                               source_component=compid, dialect="common")
        self.sysid, self.compid, self.target_sysid = sysid, compid, target_sysid
        self.retry_s = retry_s
        self.log: list = []       # every message from the vehicle, in arrival order
        self.resends = 0

    def close(self) -> None:
        self.conn.close()

    @property
    def texts(self) -> list[str]:
        return [m.text for m in self.log if m.get_type() == "STATUSTEXT"]

    def send(self, msg) -> None:
        self.conn.mav.send(msg)

    def hello(self) -> None:
        self.conn.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def for_me(self, m) -> bool:
        return (getattr(m, "target_system", None), getattr(m, "target_component", None)) == \
            (self.sysid, self.compid)

    def wait(self, predicate, timeout_s: float):
        """The first message from the vehicle meeting ``predicate`` within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            m = self.conn.recv_match(blocking=True, timeout=left)
            if m is None or m.get_type() == "BAD_DATA":
                continue
            if m.get_srcSystem() != self.target_sysid:
                continue
            self.log.append(m)
            if predicate(m):
                return m

    def wait_mission(self, types, mission_type: int | None, timeout_s: float, **fields):
        """The next ``types`` message addressed to us (of ``mission_type``, matching
        ``fields``)."""
        types = (types,) if isinstance(types, str) else tuple(types)

        def match(m):
            return (m.get_type() in types and self.for_me(m)
                    and (mission_type is None or m.mission_type == mission_type)
                    and all(getattr(m, k) == v for k, v in fields.items()))
        return self.wait(match, timeout_s)

    def text_seen(self, prefix: str, since: int = 0, timeout_s: float = 2.0) -> bool:
        """Whether a STATUSTEXT starting with ``prefix`` came after index ``since`` of the log
        (or comes within the timeout)."""
        if any(m.get_type() == "STATUSTEXT" and m.text.startswith(prefix)
               for m in self.log[since:]):
            return True
        return self.wait(lambda m: m.get_type() == "STATUSTEXT" and m.text.startswith(prefix),
                         timeout_s) is not None

    def drain(self, seconds: float) -> list:
        """Everything that arrives in the next ``seconds``."""
        start = len(self.log)
        self.wait(lambda m: False, seconds)
        return self.log[start:]

    def connect(self, proc=None, timeout_s: float = 30.0) -> None:
        """Say hello (HEARTBEAT, and a PING, which the vehicle answers at once) until the
        vehicle answers. Not by waiting for its heartbeat alone: without a simulator the
        autopilot heartbeats on wall time only while its sockets are quiet (see the last
        test), and on a shared machine another vehicle's API stream may land on ours."""
        deadline = time.monotonic() + timeout_s
        ping = 0
        while time.monotonic() < deadline:
            self.hello()
            ping += 1
            self.conn.mav.ping_send(int(time.time() * 1e6), ping, 0, 0)
            if self.wait(lambda m: m.get_type() == "HEARTBEAT"
                         or (m.get_type() == "PING" and self.for_me(m)), 0.3) is not None:
                return
            if proc is not None and proc.popen.poll() is not None:
                raise AutopilotExited(f"autopilot exited: {proc.stop()}")
        raise AssertionError("no heartbeat from the vehicle")

    # ---- message builders, addressed to the vehicle's autopilot component -------------------
    @property
    def T(self) -> tuple[int, int]:
        return (self.target_sysid, 1)

    def count_msg(self, n: int, mission_type: int = 0):
        return MAV.MAVLink_mission_count_message(*self.T, n, mission_type)

    def item_msg(self, item: MissionItem):
        return MAV.MAVLink_mission_item_int_message(*self.T, **item.to_message_fields())

    def ack_msg(self, result: int = MAV.MAV_MISSION_ACCEPTED, mission_type: int = 0):
        return MAV.MAVLink_mission_ack_message(*self.T, result, mission_type)

    # ---- whole transactions ---------------------------------------------------------------------
    def upload(self, items, mission_type: int = 0, timeout_s: float = 30.0,
               count: int | None = None, restart_on_cancel: bool = True, pending=None):
        """Upload ``items``; returns (the vehicle's MISSION_ACK, the seqs it requested, in
        order). Re-sends the last message after ``retry_s`` of silence; starts over if the
        vehicle cancels (OPERATION_CANCELLED), as QGroundControl does. ``pending``: carry on
        an upload already begun, answering this MISSION_REQUEST_INT first (no MISSION_COUNT)."""
        requests: list[int] = []
        self.request_times: list[tuple[int, float]] = []
        n = len(items) if count is None else count
        last = self.count_msg(n, mission_type)
        if pending is None:
            self.send(last)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m, pending = pending, None
            if m is None:
                m = self.wait_mission(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"),
                                      mission_type, min(self.retry_s, deadline - time.monotonic()))
            if m is None:
                self.resends += 1
                self.send(last)
                continue
            if m.get_type() == "MISSION_ACK":
                if m.type == MAV.MAV_MISSION_OPERATION_CANCELLED and restart_on_cancel:
                    last = self.count_msg(n, mission_type)
                    self.send(last)
                    continue
                return m, requests
            assert 0 <= m.seq < len(items), f"vehicle requested item {m.seq} of {n}"
            requests.append(m.seq)
            self.request_times.append((m.seq, time.monotonic()))
            last = self.item_msg(items[m.seq])
            self.send(last)
        raise AssertionError(f"upload did not end in {timeout_s} s; requests {requests[-10:]}")

    def upload_ok(self, items, mission_type: int = 0, **kw) -> None:
        ack, _ = self.upload(items, mission_type, **kw)
        assert ack.type == MAV.MAV_MISSION_ACCEPTED, (result_name(ack.type), self.texts[-3:])
        assert ack.mission_type == mission_type

    def download(self, mission_type: int = 0, legacy: bool = False, send_ack: bool = True,
                 timeout_s: float = 30.0) -> list:
        """The vehicle's list as the item messages it sent, in order. ``legacy``: ask with the
        deprecated MISSION_REQUEST instead of MISSION_REQUEST_INT."""
        deadline = time.monotonic() + timeout_s

        def exchange(msg, types, **fields):
            while time.monotonic() < deadline:
                self.send(msg)
                m = self.wait_mission(types, mission_type,
                                      min(self.retry_s, deadline - time.monotonic()), **fields)
                if m is not None:
                    return m
                self.resends += 1
            raise AssertionError(f"download did not end in {timeout_s} s")

        count = exchange(MAV.MAVLink_mission_request_list_message(*self.T, mission_type),
                         "MISSION_COUNT")
        got = []
        request = (MAV.MAVLink_mission_request_message if legacy
                   else MAV.MAVLink_mission_request_int_message)
        for seq in range(count.count):
            got.append(exchange(request(*self.T, seq, mission_type),
                                ("MISSION_ITEM_INT", "MISSION_ITEM"), seq=seq))
        if send_ack:
            self.send(self.ack_msg(MAV.MAV_MISSION_ACCEPTED, mission_type))
        return got

    def download_items(self, mission_type: int = 0, **kw) -> list[MissionItem]:
        return as_items(self.download(mission_type, **kw))


# ---- fixtures ----------------------------------------------------------------------------------
@dataclasses.dataclass
class Autopilot:
    instance: int
    proc: object
    gcs: MissionGcs
    sim: object = None

    @property
    def sysid(self) -> int:
        return 1 + self.instance

    @property
    def port(self) -> int:
        return instance_ports(self.instance).gcs

    def station(self, sysid: int = OTHER_SYSID, compid: int = GCS_COMPID, **kw) -> MissionGcs:
        g = MissionGcs(self.port, self.sysid, sysid, compid, **kw)
        g.connect(self.proc)
        return g


@pytest.fixture
def start_autopilot(spawn):
    """``start_autopilot(*args, instance=None)``: an autopilot alone (no simulator) and a
    connected ground station; everything is closed at the end."""
    stations: list[MissionGcs] = []

    def start(*args: str, instance: int | None = None, sim: bool = False) -> Autopilot:
        for attempt in range(3):
            i = free_instance() if instance is None else instance
            proc = spawn(*autopilot_args(i, *args))
            gcs = MissionGcs(instance_ports(i).gcs, 1 + i)
            stations.append(gcs)
            try:
                gcs.connect(proc)
            except AutopilotExited as exc:
                # Another suite on this machine took the same free instance between our
                # check and the autopilot's bind: take another one.
                if instance is not None or "Address already in use" not in str(exc) \
                        or attempt == 2:
                    raise
                continue
            sim_proc = None
            if sim:
                sim_proc = spawn(*simulator_args(i, speed="5"))
            return Autopilot(i, proc, gcs, sim_proc)
        raise AssertionError("unreachable")

    yield start
    for g in stations:
        g.close()


@pytest.fixture
def ap(start_autopilot) -> Autopilot:
    return start_autopilot()


@pytest.fixture(scope="module")
def shared_ap():
    """One autopilot for tests that each begin by uploading their own plan and end with the
    transfer over (the bad-item cases): saves a process start per case."""
    for attempt in range(3):
        i = free_instance()
        proc = Proc(autopilot_args(i))
        gcs = MissionGcs(instance_ports(i).gcs, 1 + i)
        try:
            gcs.connect(proc)
            break
        except AutopilotExited as exc:
            gcs.close()
            proc.stop()
            if "Address already in use" not in str(exc) or attempt == 2:
                raise
    try:
        yield Autopilot(i, proc, gcs)
    finally:
        gcs.close()
        proc.stop()


# ---- round trips -----------------------------------------------------------------------------
def test_mission_fence_and_rally_lists_round_trip_item_for_item(ap):
    plans = {0: rich_mission(), FENCE: fence_plan(), RALLY: rally_plan()}
    for mission_type, items in plans.items():
        ap.gcs.upload_ok(items, mission_type)
    for mission_type, items in plans.items():
        msgs = ap.gcs.download(mission_type)
        assert all(m.get_type() == "MISSION_ITEM_INT" for m in msgs)
        assert all((m.target_system, m.target_component) == (GCS_SYSID, GCS_COMPID)
                   for m in msgs)
        assert keys(as_items(msgs)) == keys(items), f"mission_type {mission_type}"
    # The download flags the current mission item (0 after an upload), and nothing in the
    # other lists.
    assert [m.current for m in ap.gcs.download(0)] == [1] + [0] * 12
    assert all(m.current == 0 for m in ap.gcs.download(FENCE) + ap.gcs.download(RALLY))


def test_a_new_upload_replaces_the_whole_list(ap):
    ap.gcs.upload_ok(survey(20))
    ap.gcs.upload_ok(survey(4, alt0=50.0))
    assert keys(ap.gcs.download_items()) == keys(survey(4, alt0=50.0))


# ---- errors: precise result, previous list intact ----------------------------------------------
def _bad(item: MissionItem, **changes) -> MissionItem:
    return dataclasses.replace(item, **changes)


BAD_ITEMS = {
    # name: (replacement for item 3 of a 6-waypoint survey, expected MAV_MISSION_RESULT)
    "frame_local_ned": (lambda it: _bad(it, frame=MAV.MAV_FRAME_LOCAL_NED),
                        MAV.MAV_MISSION_UNSUPPORTED_FRAME),
    "command_do_set_servo": (lambda it: _bad(it, frame=MIS, command=MAV.MAV_CMD_DO_SET_SERVO,
                                             x=0, y=0, z=0.0),
                             MAV.MAV_MISSION_UNSUPPORTED),
    "latitude_91_deg": (lambda it: _bad(it, x=91 * 10**7), MAV.MAV_MISSION_INVALID_PARAM5_X),
    "longitude_minus_181_deg": (lambda it: _bad(it, y=-181 * 10**7),
                                MAV.MAV_MISSION_INVALID_PARAM6_Y),
    "negative_hold_time": (lambda it: _bad(it, param1=-1.0), MAV.MAV_MISSION_INVALID_PARAM1),
    "jump_past_the_end": (lambda it: MissionItem(it.seq, MIS, MAV.MAV_CMD_DO_JUMP, param1=6.0,
                                                 param2=1.0),
                          MAV.MAV_MISSION_INVALID_PARAM1),
    "jump_to_itself": (lambda it: MissionItem(it.seq, MIS, MAV.MAV_CMD_DO_JUMP, param1=3.0,
                                              param2=1.0),
                       MAV.MAV_MISSION_INVALID_PARAM1),
    "waypoint_altitude_nan": (lambda it: _bad(it, z=NAN), MAV.MAV_MISSION_INVALID_PARAM7),
}


@pytest.mark.parametrize("case", list(BAD_ITEMS))
def test_bad_item_is_refused_with_its_precise_result_and_the_old_mission_kept(shared_ap,
                                                                            case):
    ap = shared_ap
    ap.gcs.drain(0.05)  # nothing left over from the case before
    make_bad, expected = BAD_ITEMS[case]
    before = rich_mission()
    ap.gcs.upload_ok(before)
    bad = survey(6)
    bad[3] = make_bad(bad[3])
    mark = len(ap.gcs.log)
    ack, requests = ap.gcs.upload(bad)
    assert result_name(ack.type) == result_name(expected)
    assert ack.mission_type == 0
    # Refused at the bad item: nothing after it is asked for. (A request may come twice when
    # a loaded machine delays our answer past the vehicle's 250 ms retry.)
    assert sorted(set(requests)) == [0, 1, 2, 3] and requests[-1] == 3
    assert ap.gcs.text_seen("Mission rejected", since=mark)  # the operator is told why
    assert keys(ap.gcs.download_items()) == keys(before)


def test_fence_polygon_missing_a_vertex_is_invalid_param1_after_the_last_item(ap):
    ap.gcs.upload_ok(fence_plan(), FENCE)
    broken = [it for it in fence_plan() if it.seq != 3]  # square declaring 4 vertices, 3 sent
    broken = [it.with_seq(i) for i, it in enumerate(broken)]
    ack, requests = ap.gcs.upload(broken, FENCE)
    assert result_name(ack.type) == "MAV_MISSION_INVALID_PARAM1"
    assert sorted(set(requests)) == list(range(len(broken)))  # a list check: all items taken
    assert keys(ap.gcs.download_items(FENCE)) == keys(fence_plan())


@pytest.mark.slow
def test_capacity_is_2000_mission_items_and_one_more_is_no_space(ap):
    full = survey(2000)
    ap.gcs.upload_ok(full)
    ack, requests = ap.gcs.upload(survey(2001))
    assert result_name(ack.type) == "MAV_MISSION_NO_SPACE"
    assert requests == []  # refused on MISSION_COUNT, before any item
    ap.gcs.send(MAV.MAVLink_mission_request_list_message(*ap.gcs.T, 0))
    count = ap.gcs.wait_mission("MISSION_COUNT", 0, 5.0)
    assert count is not None and count.count == 2000
    for seq in (0, 1234, 1999):  # spot checks: the full list is still the stored one
        ap.gcs.send(MAV.MAVLink_mission_request_int_message(*ap.gcs.T, seq, 0))
        m = ap.gcs.wait_mission("MISSION_ITEM_INT", 0, 5.0, seq=seq)
        assert m is not None and key(as_items([m])[0]) == key(full[seq])
    ap.gcs.send(ap.gcs.ack_msg())


def test_too_many_fence_and_rally_points_are_no_space_and_the_lists_kept(ap):
    ap.gcs.upload_ok(fence_plan(), FENCE)
    ap.gcs.upload_ok(rally_plan(), RALLY)
    for mission_type, capacity in ((FENCE, 256), (RALLY, 32)):
        ack, requests = ap.gcs.upload([], mission_type, count=capacity + 1)
        assert result_name(ack.type) == "MAV_MISSION_NO_SPACE" and requests == []
        assert ack.mission_type == mission_type
    assert keys(ap.gcs.download_items(FENCE)) == keys(fence_plan())
    assert keys(ap.gcs.download_items(RALLY)) == keys(rally_plan())


def test_out_of_order_item_is_dropped_and_the_expected_one_re_requested(ap):
    items = survey(5)
    g = ap.gcs
    g.send(g.count_msg(5))
    first = g.wait_mission("MISSION_REQUEST_INT", 0, 5.0)
    assert first is not None and first.seq == 0
    # Answer with item 2 (and a wrong version of it): the vehicle must ask for 0 again at once,
    # not wait for its 250 ms retry — so before it answers the PING sent right after, which
    # it does at once, in turn (order, not a wall-time window: a loaded host is slow to both).
    g.send(g.item_msg(_bad(items[2], z=99.0)))
    g.conn.mav.ping_send(int(time.time() * 1e6), 100, 0, 0)   # (connect's PINGs count from 1)
    again = g.wait(lambda m: g.for_me(m) and (m.get_type() == "MISSION_REQUEST_INT"
                                              or m.get_type() == "PING" and m.seq == 100), 5.0)
    assert again is not None and again.get_type() == "MISSION_REQUEST_INT", again
    assert again.seq == 0
    ack, requests = g.upload(items, pending=again)  # the same upload carries on
    assert ack.type == MAV.MAV_MISSION_ACCEPTED
    assert sorted(set(requests)) == [0, 1, 2, 3, 4] and requests == sorted(requests)
    assert keys(g.download_items()) == keys(items)  # the stray item 2 left no trace


def _answers_until_ping(g: MissionGcs, ping: int) -> list:
    """The mission messages for us that come before the vehicle's answer to PING ``ping``
    (it answers at once, after everything it was sent before)."""
    got = []
    while True:
        m = g.wait(lambda m: g.for_me(m) and m.get_type() in (
            "MISSION_REQUEST_INT", "MISSION_ACK", "PING"), 5.0)
        assert m is not None, f"vehicle silent; so far {got}"
        if m.get_type() == "PING":
            if m.seq == ping:
                return got
            continue
        got.append(m)


def test_duplicated_items_are_ignored_and_each_item_is_asked_for_once(ap):
    items = survey(8)
    g = ap.gcs
    g.send(g.count_msg(len(items)))
    m = g.wait_mission("MISSION_REQUEST_INT", 0, 5.0)
    asked, answers = [], []
    while m is not None and m.get_type() == "MISSION_REQUEST_INT":
        asked.append(m.seq)
        g.send(g.item_msg(items[m.seq]))
        g.send(g.item_msg(items[m.seq]))  # every item twice, as a link that duplicates
        g.conn.mav.ping_send(int(time.time() * 1e6), 100 + len(asked), 0, 0)
        # What the pair brought before the PING's answer: the next request (or the ACK). The
        # vehicle's own 250 ms retry of this same item, if we were slow, is no answer to it.
        got = [x for x in _answers_until_ping(g, 100 + len(asked))
               if x.get_type() == "MISSION_ACK" or x.seq > m.seq]
        answers.append([x.get_type() for x in got])
        m = got[0] if got else g.wait_mission(("MISSION_REQUEST_INT", "MISSION_ACK"), 0, 2.0)
    assert m is not None and m.type == MAV.MAV_MISSION_ACCEPTED
    assert sorted(set(asked)) == list(range(len(items))) and asked == sorted(asked)
    # A duplicate does not double the exchange: each pair got one request for the next item.
    # The last pair's duplicate comes after the upload ended: it gets the same answer (the
    # vehicle takes it for a GCS that lost our MISSION_ACK).
    assert answers == [["MISSION_REQUEST_INT"]] * (len(items) - 1) + [["MISSION_ACK"] * 2], \
        answers
    assert keys(g.download_items()) == keys(items)


def test_second_ground_station_is_denied_while_an_upload_is_in_progress(ap):
    before = rich_mission()
    ap.gcs.upload_ok(before)
    other = ap.station(sysid=OTHER_SYSID)
    try:
        new = survey(5)
        g = ap.gcs
        g.send(g.count_msg(len(new)))
        r = g.wait_mission("MISSION_REQUEST_INT", 0, 5.0, seq=0)
        assert r is not None
        g.send(g.item_msg(new[0]))
        next_request = g.wait_mission("MISSION_REQUEST_INT", 0, 5.0, seq=1)
        assert next_request is not None
        # Mid-upload, the second station tries to upload, and to clear: both DENIED, to it.
        other.send(other.count_msg(3))
        denied = other.wait_mission("MISSION_ACK", 0, 5.0)
        assert denied is not None and result_name(denied.type) == "MAV_MISSION_DENIED"
        other.send(MAV.MAVLink_mission_clear_all_message(*other.T, 0))
        denied = other.wait_mission("MISSION_ACK", 0, 5.0)
        assert denied is not None and result_name(denied.type) == "MAV_MISSION_DENIED"
        assert other.wait_mission("MISSION_REQUEST_INT", 0, 0.3) is None  # never asked
        # Downloads are never blocked: the second station still reads the old mission.
        assert keys(other.download_items()) == keys(before)
        # The first upload was not disturbed: it carries on from item 1 and completes.
        ack, requests = g.upload(new, pending=next_request)
        assert ack.type == MAV.MAV_MISSION_ACCEPTED and requests[0] == 1 and 0 not in requests
        assert keys(g.download_items()) == keys(new)
        # Once it is over, the second station may upload.
        other.upload_ok(survey(3, alt0=40.0))
        assert keys(g.download_items()) == keys(survey(3, alt0=40.0))
    finally:
        other.close()


def test_lost_final_upload_ack_is_answered_again_and_the_next_transactions_work(ap):
    items = survey(6)
    g = ap.gcs
    g.send(g.count_msg(len(items)))
    for seq in range(len(items)):
        r = g.wait_mission("MISSION_REQUEST_INT", 0, 5.0, seq=seq)
        assert r is not None
        g.send(g.item_msg(items[seq]))
    assert g.wait_mission("MISSION_ACK", 0, 5.0) is not None  # ... which we "lose":
    time.sleep(0.6)  # the GCS's timeout, then it re-sends its last item
    g.send(g.item_msg(items[-1]))
    again = g.wait_mission("MISSION_ACK", 0, 5.0)
    assert again is not None and again.type == MAV.MAV_MISSION_ACCEPTED
    assert keys(g.download_items()) == keys(items)
    g.upload_ok(rich_mission())
    assert keys(g.download_items()) == keys(rich_mission())


def test_download_without_the_final_ack_leaves_the_vehicle_ready_for_an_upload(ap):
    g = ap.gcs
    g.upload_ok(survey(4))
    assert keys(g.download_items(send_ack=False)) == keys(survey(4))
    g.upload_ok(rich_mission())  # at once: no lingering download session gets in the way
    assert keys(g.download_items(send_ack=False)) == keys(rich_mission())
    g.upload_ok(fence_plan(), FENCE)
    assert keys(g.download_items(FENCE)) == keys(fence_plan())


def test_clear_all_empties_one_list_or_all_of_them(ap):
    g = ap.gcs
    g.upload_ok(rich_mission())
    g.upload_ok(fence_plan(), FENCE)
    g.upload_ok(rally_plan(), RALLY)
    g.send(MAV.MAVLink_mission_clear_all_message(*g.T, 0))
    ack = g.wait_mission("MISSION_ACK", 0, 5.0)
    assert ack is not None and ack.type == MAV.MAV_MISSION_ACCEPTED
    assert g.download(0) == []
    assert keys(g.download_items(FENCE)) == keys(fence_plan())  # the others untouched
    assert keys(g.download_items(RALLY)) == keys(rally_plan())
    g.send(MAV.MAVLink_mission_clear_all_message(*g.T, MAV.MAV_MISSION_TYPE_ALL))
    ack = g.wait_mission("MISSION_ACK", MAV.MAV_MISSION_TYPE_ALL, 5.0)
    assert ack is not None and ack.type == MAV.MAV_MISSION_ACCEPTED
    assert [len(g.download(t)) for t in (0, FENCE, RALLY)] == [0, 0, 0]


def test_set_current_is_answered_with_mission_current_and_shows_in_the_download(ap):
    g = ap.gcs
    items = rich_mission()
    g.upload_ok(items)
    g.send(MAV.MAVLink_mission_set_current_message(*g.T, 4))
    cur = g.wait(lambda m: m.get_type() == "MISSION_CURRENT", 5.0)
    assert cur is not None and (cur.seq, cur.total) == (4, len(items))
    assert [m.current for m in g.download(0)] == [0, 0, 0, 0, 1] + [0] * 8
    # Out of range: refused with a STATUSTEXT (the spec), the current item stays.
    g.send(MAV.MAVLink_mission_set_current_message(*g.T, len(items)))
    text = g.wait(lambda m: m.get_type() == "STATUSTEXT", 5.0)
    assert text is not None and "current" in text.text.lower()
    assert not any(m.get_type() == "MISSION_CURRENT" and m.seq == len(items) for m in g.log)
    assert [m.current for m in g.download(0)] == [0, 0, 0, 0, 1] + [0] * 8


def test_do_set_mission_current_is_acknowledged_and_out_of_range_fails(ap):
    """MAV_CMD_DO_SET_MISSION_CURRENT (what MAVProxy's "wp set" sends): the current item
    moves and MISSION_CURRENT follows the ACK; −1 keeps the item; out of range is FAILED and
    the current item stays (the spec)."""
    g = ap.gcs
    items = rich_mission()
    g.upload_ok(items)

    def command(seq, reset=0.0):
        mark = len(g.log)
        g.conn.mav.command_long_send(ap.sysid, 1, MAV.MAV_CMD_DO_SET_MISSION_CURRENT, 0,
                                     seq, reset, 0, 0, 0, 0, 0)
        ack = g.wait(lambda m: m.get_type() == "COMMAND_ACK"
                     and m.command == MAV.MAV_CMD_DO_SET_MISSION_CURRENT, 5.0)
        assert ack is not None
        return ack.result, mark

    result, mark = command(3)
    assert result == MAV.MAV_RESULT_ACCEPTED
    cur = g.wait(lambda m: m.get_type() == "MISSION_CURRENT" and g.log.index(m) >= mark, 5.0)
    assert cur is not None and (cur.seq, cur.total) == (3, len(items))
    assert command(-1, reset=1.0)[0] == MAV.MAV_RESULT_ACCEPTED
    assert command(len(items))[0] == MAV.MAV_RESULT_FAILED
    assert [m.current for m in g.download(0)] == [0, 0, 0, 1] + [0] * 9


def test_legacy_mission_request_is_answered_with_mission_item_int(ap):
    g = ap.gcs
    g.upload_ok(rich_mission())
    msgs = g.download(0, legacy=True)
    assert [m.get_type() for m in msgs] == ["MISSION_ITEM_INT"] * len(rich_mission())
    assert not any(m.get_type() == "MISSION_ITEM" for m in g.log)
    assert keys(as_items(msgs)) == keys(rich_mission())


@pytest.mark.slow
def test_upload_abandoned_by_a_silent_gcs_is_retried_then_cancelled_and_the_old_list_kept(ap):
    g = ap.gcs
    g.upload_ok(rich_mission())
    new = survey(5)
    g.send(g.count_msg(len(new)))
    assert g.wait_mission("MISSION_REQUEST_INT", 0, 5.0, seq=0) is not None
    g.send(g.item_msg(new[0]))
    # Now silent: the vehicle re-asks for item 1 on its 250 ms timer, then gives up.
    asked, ack = [], None
    deadline = time.monotonic() + 15
    while ack is None and time.monotonic() < deadline:
        m = g.wait_mission(("MISSION_REQUEST_INT", "MISSION_ACK"), 0, 1.0)
        if m is not None and m.get_type() == "MISSION_REQUEST_INT":
            assert m.seq == 1
            asked.append(time.monotonic())
        elif m is not None:
            ack = m
    assert ack is not None and result_name(ack.type) == "MAV_MISSION_OPERATION_CANCELLED"
    assert len(asked) >= 10  # patient: a bad radio link gets many chances
    gaps = sorted(b - a for a, b in zip(asked, asked[1:]))
    assert 0.15 < gaps[len(gaps) // 2] < 0.5  # re-sent at about the spec's 250 ms
    # The GCS wakes up and sends item 1: told again that the upload is over.
    g.send(g.item_msg(new[1]))
    late = g.wait_mission("MISSION_ACK", 0, 5.0)
    assert late is not None and result_name(late.type) == "MAV_MISSION_OPERATION_CANCELLED"
    assert keys(g.download_items()) == keys(rich_mission())


def test_download_of_an_item_past_the_end_is_invalid_sequence(ap):
    g = ap.gcs
    g.upload_ok(survey(3))
    g.send(MAV.MAVLink_mission_request_list_message(*g.T, 0))
    assert g.wait_mission("MISSION_COUNT", 0, 5.0, count=3) is not None
    g.send(MAV.MAVLink_mission_request_int_message(*g.T, 3, 0))
    ack = g.wait_mission(("MISSION_ACK", "MISSION_ITEM_INT"), 0, 5.0)
    assert ack is not None and ack.get_type() == "MISSION_ACK"
    assert result_name(ack.type) == "MAV_MISSION_INVALID_SEQUENCE"
    assert keys(g.download_items()) == keys(survey(3))


def test_mission_count_zero_clears_the_list_and_is_accepted(ap):
    g = ap.gcs
    g.upload_ok(survey(3))
    ack, requests = g.upload([])
    assert ack.type == MAV.MAV_MISSION_ACCEPTED and requests == []
    assert g.download(0) == []


# ---- a lossy link ------------------------------------------------------------------------------
@pytest.mark.slow
def test_100_items_upload_and_download_through_a_link_dropping_30_percent_each_way(ap):
    items = survey(100)
    with LossyProxy(("127.0.0.1", ap.port), drop=0.3, seed=2024) as proxy:
        # The GCS re-sends after 100 ms of silence (loopback's round trip is well under 1 ms,
        # the spec's 250 ms would only make the test longer); the vehicle re-requests after
        # its own 250 ms.
        g = MissionGcs(proxy.port, ap.sysid, compid=191, retry_s=0.1)
        try:
            g.connect(ap.proc)
            ack, requests = g.upload(items, timeout_s=60.0)
            assert ack.type == MAV.MAV_MISSION_ACCEPTED, result_name(ack.type)
            assert set(requests) == set(range(100))
            g.retry_s = 0.05  # downloads are GCS-driven: only our own timer recovers a loss
            got = g.download_items(timeout_s=60.0)
        finally:
            g.close()
        up, down = proxy.stats.up, proxy.stats.down
    assert keys(got) == keys(items)
    assert keys(ap.gcs.download_items()) == keys(items)  # and on a clean link too
    # The link really was that bad, both ways, and the GCS had to retry.
    assert 0.2 < up.drop_rate < 0.4 and 0.2 < down.drop_rate < 0.4, (up, down)
    assert up.dropped >= 50 and down.dropped >= 50, (up, down)
    assert g.resends > 0


# ---- persistence -------------------------------------------------------------------------------
def test_lists_persist_across_an_autopilot_restart(start_autopilot, tmp_path):
    storage = str(tmp_path / "state")
    plans = {0: rich_mission(), FENCE: fence_plan(), RALLY: rally_plan()}
    first = start_autopilot("--storage-dir", storage)
    for mission_type, items in plans.items():
        first.gcs.upload_ok(items, mission_type)
    rc, out = first.proc.stop(signal.SIGTERM)
    assert rc == 0, out
    second = start_autopilot("--storage-dir", storage, instance=first.instance)
    for mission_type, items in plans.items():
        assert keys(second.gcs.download_items(mission_type)) == keys(items), mission_type


CORRUPT_FILES = {
    "truncated_json": '{"format": "quadsitl-mission-list", "format_version": 1, "items": [',
    "not_json": "\x00\x01garbage\ufffd",
    "wrong_shape": json.dumps({"format": "quadsitl-mission-list", "format_version": 1,
                               "mission_type": 0, "items": [{"seq": 0}]}),
    "latitude_out_of_range": json.dumps({
        "format": "quadsitl-mission-list", "format_version": 1, "mission_type": 0,
        "current_seq": 0,
        "items": [{"seq": 0, "frame": 6, "command": 16, "current": 0, "autocontinue": 1,
                   "param1": 0.0, "param2": 0.0, "param3": 0.0, "param4": 0.0,
                   "x": 95 * 10**7, "y": LON0, "z": 10.0, "mission_type": 0}]}),
}


@pytest.mark.parametrize("content", list(CORRUPT_FILES))
def test_corrupt_mission_file_starts_with_an_empty_mission_and_is_replaced_by_an_upload(
        start_autopilot, tmp_path, content):
    storage = tmp_path / "state"
    storage.mkdir()
    (storage / "mission.json").write_text(CORRUPT_FILES[content], encoding="utf-8")
    ap = start_autopilot("--storage-dir", str(storage))
    assert ap.proc.popen.poll() is None  # still running
    assert ap.gcs.download(0) == []
    ap.gcs.upload_ok(survey(3))
    rc, out = ap.proc.stop(signal.SIGTERM)
    assert rc == 0
    assert "mission.json" in out  # the bad file was named on stderr
    again = start_autopilot("--storage-dir", str(storage), instance=ap.instance)
    assert keys(again.gcs.download_items()) == keys(survey(3))


def test_list_that_cannot_be_persisted_is_refused_with_mission_error_and_the_old_one_kept(
        start_autopilot, tmp_path):
    storage = tmp_path / "state"
    ap = start_autopilot("--storage-dir", str(storage))
    ap.gcs.upload_ok(rich_mission())
    # The storage directory turns into a file: nothing can be written there any more.
    for f in storage.iterdir():
        f.unlink()
    storage.rmdir()
    storage.write_text("not a directory", encoding="utf-8")
    ack, requests = ap.gcs.upload(survey(4))
    assert result_name(ack.type) == "MAV_MISSION_ERROR"
    assert sorted(set(requests)) == [0, 1, 2, 3]
    assert ap.gcs.text_seen("Mission not stored")
    assert keys(ap.gcs.download_items()) == keys(rich_mission())  # memory follows the disk


def test_accepted_mission_survives_a_restart_even_if_the_fence_file_is_corrupt(
        start_autopilot, tmp_path):
    """MISSION_ACK ACCEPTED with --storage-dir is a promise that the mission is stored. A
    corrupt fence.json (not the mission's file) must not lose it at the next start."""
    storage = tmp_path / "state"
    storage.mkdir()
    (storage / "fence.json").write_text("{ corrupt", encoding="utf-8")
    ap = start_autopilot("--storage-dir", str(storage))
    ap.gcs.upload_ok(rich_mission())
    rc, _ = ap.proc.stop(signal.SIGTERM)
    assert rc == 0
    again = start_autopilot("--storage-dir", str(storage), instance=ap.instance)
    assert keys(again.gcs.download_items()) == keys(rich_mission())


# ---- MISSION_CURRENT stream (simulated time) ---------------------------------------------------
def stream_window(ap: Autopilot, sim_seconds: float, wall_timeout_s: float = 30.0):
    """MISSION_CURRENT messages streamed over ``sim_seconds`` of simulated time, timed by the
    ATTITUDE stream's time_boot_ms (15 Hz): (sim time of arrival, message) pairs."""
    g = ap.gcs
    g.hello()
    start_ms, now_ms, out = None, None, []
    deadline = time.monotonic() + wall_timeout_s
    last_hello = time.monotonic()
    while time.monotonic() < deadline:
        if time.monotonic() - last_hello > 1.0:
            g.hello()
            last_hello = time.monotonic()
        m = g.wait(lambda m: m.get_type() in ("ATTITUDE", "MISSION_CURRENT"), 1.0)
        if m is None:
            continue
        if m.get_type() == "ATTITUDE":
            now_ms = m.time_boot_ms
            if start_ms is None:
                start_ms = now_ms
            if now_ms - start_ms >= sim_seconds * 1000:
                return out
        elif start_ms is not None:
            out.append((now_ms * 1e-3, m))
    recent = sorted({m.get_type() for m in g.log[-200:]})
    sim = "running" if ap.sim.popen.poll() is None else f"exited: {ap.sim.stop()}"
    raise AssertionError(f"{sim_seconds} s of simulated time did not pass in {wall_timeout_s} s "
                         f"(sim time {start_ms} -> {now_ms} ms; lately heard {recent}; "
                         f"simulator {sim})")


@pytest.mark.slow
def test_mission_current_is_streamed_at_1hz_of_sim_time_with_the_item_count(start_autopilot):
    ap = start_autopilot(sim=True)
    g = ap.gcs
    g.upload_ok(rich_mission())
    window = stream_window(ap, 8.0)
    assert 7 <= len(window) <= 9, [t for t, _ in window]
    assert all(m.total == len(rich_mission()) and m.seq == 0 for _, m in window)
    assert all(m.mission_state == MAV.MISSION_STATE_NOT_STARTED for _, m in window)
    g.upload_ok(survey(3))
    window = stream_window(ap, 3.0)
    assert window and all(m.total == 3 for _, m in window)


def test_streamed_mission_current_follows_mission_set_current(start_autopilot):
    ap = start_autopilot(sim=True)
    g = ap.gcs
    g.upload_ok(rich_mission())
    g.send(MAV.MAVLink_mission_set_current_message(*g.T, 4))
    reply = g.wait(lambda m: m.get_type() == "MISSION_CURRENT" and m.seq == 4, 5.0)
    assert reply is not None
    window = stream_window(ap, 3.0)
    assert window
    # Every MISSION_CURRENT streamed after the change names item 4.
    assert [(m.seq, m.total) for _, m in window] == [(4, 13)] * len(window)


def test_mission_current_answering_set_current_agrees_with_the_stream(start_autopilot):
    """Both are the vehicle's MISSION_CURRENT: a GCS must not see the mission state flip
    between the reply and the 1 Hz stream around it."""
    ap = start_autopilot(sim=True)
    g = ap.gcs
    g.upload_ok(rich_mission())
    before = stream_window(ap, 2.0)
    g.send(MAV.MAVLink_mission_set_current_message(*g.T, 4))
    reply = g.wait(lambda m: m.get_type() == "MISSION_CURRENT" and m.seq == 4, 5.0)
    assert reply is not None
    after = stream_window(ap, 2.0)
    assert before and after
    streamed = {(m.total, m.mission_state, m.mission_mode) for _, m in before + after}
    assert streamed == {(reply.total, reply.mission_state, reply.mission_mode)}, \
        f"stream {streamed}, reply {(reply.total, reply.mission_state, reply.mission_mode)}"


def test_streamed_mission_current_without_a_mission_says_no_mission(start_autopilot):
    ap = start_autopilot(sim=True)
    window = stream_window(ap, 3.0)
    assert window
    # MISSION_CURRENT.total: "0: Not supported, UINT16_MAX if no mission is present".
    assert all(m.mission_state == MAV.MISSION_STATE_NO_MISSION for _, m in window)
    assert all(m.total == UINT16_MAX for _, m in window), [m.total for _, m in window]


def test_mission_mode_starts_from_the_item_set_by_mission_set_current(start_autopilot):
    """MISSION_SET_CURRENT: "Set the mission item with sequence number seq as the current
    item"; the mission then runs from there (PX4: switching to mission mode continues at the
    current item). Switched to mission mode on the ground, disarmed (allowed, as in PX4), the
    vehicle's MISSION_CURRENT must name item 4."""
    ap = start_autopilot(sim=True)
    g = ap.gcs
    g.upload_ok(rich_mission())
    g.send(MAV.MAVLink_mission_set_current_message(*g.T, 4))
    assert g.wait(lambda m: m.get_type() == "MISSION_CURRENT" and m.seq == 4, 5.0) is not None
    deadline = time.monotonic() + 90
    ack = None
    while time.monotonic() < deadline:  # until the position is good enough for mission mode
        g.hello()
        mark = len(g.log)
        g.conn.mav.command_long_send(ap.sysid, 1, MAV.MAV_CMD_DO_SET_MODE, 0,
                                     MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 4, 0, 0, 0, 0)
        ack = g.wait(lambda m: m.get_type() == "COMMAND_ACK"
                     and m.command == MAV.MAV_CMD_DO_SET_MODE, 5.0)
        if ack is not None and ack.result == MAV.MAV_RESULT_ACCEPTED:
            break
        g.wait(lambda m: False, 1.0)
    assert ack is not None and ack.result == MAV.MAV_RESULT_ACCEPTED, g.texts[-3:]
    first = g.wait(lambda m: m.get_type() == "MISSION_CURRENT", 5.0)
    assert first is not None and g.log.index(first) >= mark
    assert (first.seq, first.total) == (4, 13), (first.seq, first.total)


# ---- found on the way ----------------------------------------------------------------------------
@pytest.mark.slow
def test_vehicle_without_simulator_keeps_heartbeating_while_a_peer_talks_fast(ap):
    """Without simulated time the autopilot keeps its links alive with a wall-clock HEARTBEAT
    (node.run: "keep the links alive on wall time"). It must not fall silent just because a
    peer sends more often than the main loop's 50 ms select timeout."""
    quiet = ap.gcs.drain(2.5)
    assert sum(m.get_type() == "HEARTBEAT" for m in quiet) >= 2  # the baseline: ~1 Hz
    # A second station on the same port sending a HEARTBEAT every 2 ms, from its own process
    # (so that our own work here cannot leave gaps in it).
    frame = MAV.MAVLink_heartbeat_message(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0,
                                          0, 3).pack(MAV.MAVLink(None, OTHER_SYSID, 190))
    flooder = subprocess.Popen([sys.executable, "-c", (
        "import socket, sys, time\n"
        "s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)\n"
        f"frame, end = bytes.fromhex('{frame.hex()}'), time.monotonic() + 4.0\n"
        "while time.monotonic() < end:\n"
        f"    s.sendto(frame, ('127.0.0.1', {ap.port}))\n"
        "    time.sleep(0.002)\n")])
    try:
        ap.gcs.wait(lambda m: False, 0.5)  # settle
        start = len(ap.gcs.log)
        ap.gcs.wait(lambda m: False, 3.0)
        beats = sum(m.get_type() == "HEARTBEAT" for m in ap.gcs.log[start:])
    finally:
        flooder.kill()
        flooder.wait(5)
    assert beats >= 2, f"{beats} HEARTBEAT in 3 s while a peer sent at ~500 Hz"
