"""The recorder feeds the live view (a fake sink here, the real SDK server at the end): the same
messages as the file, with or without one, never the pre-roll twice, monotonic log times, and
nothing encoded that nobody watches. And the scene's flown and planned paths."""
from __future__ import annotations

import json
import math
import os
import time

import pytest

from autopilot.flightlog import Recorder
from autopilot.flightlog.live_view import LiveView
from autopilot.flightlog.scene import FlownPath, flown_path_update, planned_path_update
from quadsitl.modes import FlightMode
from quadsitl.flightlog import topics
from quadsitl.flightlog.reader import read_log
from tests.autopilot.flightlog.recording import HOME, strict_json
from tests.foxglove_client import FoxgloveClient, free_tcp_port


class FakeLive:
    """LiveView's interface to the recorder, keeping what it is given."""

    def __init__(self, watched=None):
        self.watched = watched          # topics a client subscribes to (None: all)
        self.writes: list[tuple[str, int, bytes]] = []
        self.poses: list = []
        self.flights = 0
        self.plans: list = []
        self.polls = 0
        self.closed = False

    def wants(self, topic: str) -> bool:
        return self.watched is None or topic in self.watched

    def write(self, topic, t_ns, data):
        self.writes.append((topic, t_ns, data))

    def vehicle_pose(self, pos):
        self.poses.append(tuple(pos))

    def new_flight(self):
        self.flights += 1

    def plan(self, points):
        self.plans.append(points)

    def poll(self):
        self.polls += 1

    def close(self):
        self.closed = True

    def topics(self) -> list[str]:
        return [t for t, _, _ in self.writes]


def _recorder(log_dir, clock, live, **kw) -> Recorder:
    return Recorder(log_dir, 1, wall_clock=clock, utc_clock=lambda: 1_796_000_000.0,
                    start_thread=False, live=live, **kw)


def test_live_only_records_no_file_and_feeds_ticks_while_disarmed(tmp_path, flight, clock):
    live = FakeLive()
    rec = _recorder(None, clock, live)
    rec.set_origin(*HOME)
    flight.fly(rec, 0, 10, armed=False, mode=FlightMode.LOITER)
    flight.fly(rec, 10, 10)
    rec.close()
    assert os.listdir(tmp_path) == []
    counts = {t: live.topics().count(t) for t in set(live.topics())}
    assert counts[topics.ESTIMATOR_STATE] == 20 and counts[topics.CONTROL_CASCADE] == 20
    assert counts["/mavlink/sim/in"] == 40 and counts[topics.TRUTH_STATE] == 20
    assert counts[topics.VEHICLE_POSE] == 4 and len(live.poses) == 4     # every 5th tick
    assert live.flights == 1, "arming starts a new flown path"
    assert live.closed and live.polls > 0
    times = [t for _, t, _ in live.writes]
    assert times == sorted(times)
    for _, _, data in live.writes:
        strict_json(data)


def test_with_a_file_the_live_view_gets_the_same_messages_and_the_preroll_once(tmp_path,
                                                                                flight, clock):
    live = FakeLive()
    rec = _recorder(str(tmp_path), clock, live)
    rec.datagram("gcs", "in", 0, b"\xfe\x00\x00\xff\xbe\x00\x00\x00")   # before arming
    flight.fly(rec, 0, 3, armed=False)
    flight.fly(rec, 3, 20)
    flight.fly(rec, 23, 1, armed=False)
    rec.close()
    [name] = os.listdir(tmp_path)
    log = read_log(os.path.join(tmp_path, name))
    assert len(log.by_topic("/mavlink/gcs/in")) == 1, "the pre-roll is in the file"
    assert live.topics().count("/mavlink/gcs/in") == 1, "and went live once, when it came"
    times = [t for _, t, _ in live.writes]
    assert times == sorted(times)
    # Every message of the file went live too, byte for byte (but the pre-roll, which the
    # file stamps at its start, and the file's own log_start event).
    start_ns = log.messages[0].log_time_ns
    live_msgs = {(t, ts, d) for t, ts, d in live.writes}
    file_msgs = [(m.topic, m.log_time_ns, m.data) for m in log.messages
                 if m.log_time_ns > start_ns]
    assert len(file_msgs) > 100
    assert [m[:2] for m in file_msgs if m not in live_msgs] == []
    assert topics.SETPOINT_POSE in log.topics(), "the setpoint pose is in the file too"


def test_nothing_is_encoded_for_topics_nobody_watches(tmp_path, flight, clock):
    live = FakeLive(watched={topics.VEHICLE_POSE})
    rec = _recorder(None, clock, live)
    rec.set_origin(*HOME)
    flight.fly(rec, 0, 50)
    rec.close()
    written = set(live.topics())
    assert topics.VEHICLE_POSE in written
    for t in (topics.ESTIMATOR_STATE, topics.CONTROL_CASCADE, topics.TRUTH_STATE,
              "/mavlink/sim/in", "/mavlink/sim/out", topics.TF):
        assert t not in written, t
    assert len(live.poses) == 10, "the flown path grows whether or not anyone watches"


def test_the_setpoint_pose_carries_position_and_heading_and_skips_free_axes(tmp_path, flight,
                                                                            clock):
    live = FakeLive()
    rec = _recorder(None, clock, live)
    from autopilot.control.cascade import TrajectorySetpoint
    flight.setpoint = TrajectorySetpoint(pos_ned_m=(1.0, 2.0, -5.0), yaw_rad=math.pi / 2)
    flight.fly(rec, 0, 5)
    flight.setpoint = TrajectorySetpoint(vel_ned_mps=(0.0, 0.0, -1.0))   # position free
    flight.fly(rec, 5, 5)
    rec.close()
    poses = [json.loads(d) for t, _, d in live.writes if t == topics.SETPOINT_POSE]
    assert len(poses) == 1
    p, q = poses[0]["pose"]["position"], poses[0]["pose"]["orientation"]
    assert (p["x"], p["y"], p["z"]) == (1.0, 2.0, -5.0)
    assert q["w"] == pytest.approx(math.sqrt(0.5)) and q["z"] == pytest.approx(math.sqrt(0.5))


def test_a_recorder_needs_a_directory_or_a_live_view(clock):
    with pytest.raises(ValueError):
        Recorder(None, 1, wall_clock=clock, start_thread=False)


# ---- the scene --------------------------------------------------------------------------------
def test_the_flown_path_keeps_points_by_distance_and_halves_when_full():
    path = FlownPath(spacing_m=1.0, max_points=10)
    for i in range(100):
        path.add((i * 0.1, 0.0, -1.0))          # 10 m in 0.1 m steps
    assert len(path.points) == 10               # one a metre (and the first)
    assert path.line()[-1] == pytest.approx((9.9, 0.0, -1.0)), "it ends where the vehicle is"
    for i in range(100, 300):
        path.add((i * 0.1, 0.0, -1.0))
    assert len(path.points) <= 10 and path.spacing_m > 1.0
    assert path.points[0] == (0.0, 0.0, -1.0), "the start stays"
    path.add((math.nan, 0.0, 0.0))
    assert path.line()[-1][0] == pytest.approx(29.9), "non-finite positions are ignored"


def test_scene_updates_are_foxglove_scene_json_in_the_ned_frame():
    msg = strict_json(flown_path_update(1_500_000_000, [(0, 0, 0), (1, 2, -3)]))
    [ent] = msg["entities"]
    assert ent["frame_id"] == topics.FRAME_NED and ent["timestamp"] == {"sec": 1,
                                                                         "nsec": 500_000_000}
    [line] = ent["lines"]
    assert line["type"] == 0 and line["points"][1] == {"x": 1, "y": 2, "z": -3}
    plan = strict_json(planned_path_update(0, [(0, 0, -5), None, (10, 0, -5), (math.nan,) * 3]))
    [ent] = plan["entities"]
    assert len(ent["lines"][0]["points"]) == 2 and len(ent["spheres"]) == 2
    assert strict_json(flown_path_update(0, []))["entities"][0]["lines"] == []


# ---- the real server ------------------------------------------------------------------------
def test_the_sdk_server_advertises_the_topics_and_resends_latched_ones_on_subscribe():
    live = LiveView(free_tcp_port())
    try:
        client = FoxgloveClient(live.port, timeout_s=10)
        chans = client.wait_channels([topics.VEHICLE_POSE, topics.MISSION_SCENE,
                                      topics.VEHICLE_PATH, topics.TF], 10)
        assert chans[topics.VEHICLE_POSE]["schemaName"] == "foxglove.PoseInFrame"
        assert chans[topics.VEHICLE_PATH]["schemaName"] == "foxglove.SceneUpdate"
        assert all(c["encoding"] == "json" and c["schemaEncoding"] == "jsonschema"
                   for c in chans.values())
        live.plan([(0.0, 0.0, -5.0), (10.0, 0.0, -5.0)])   # before anyone subscribed
        client.subscribe([topics.MISSION_SCENE, topics.VEHICLE_POSE])
        deadline = time.monotonic() + 10
        while not client.received(topics.MISSION_SCENE) and time.monotonic() < deadline:
            live.poll()
            time.sleep(0.02)
        [(_, scene)] = client.received(topics.MISSION_SCENE)
        assert len(scene["entities"][0]["spheres"]) == 2
        live.write(topics.VEHICLE_POSE, 2_000, b'{"n":1}')
        live.write(topics.VEHICLE_POSE, 1_000, b'{"n":2}')     # earlier: clamped, counted
        client.wait(lambda: len(client.messages) >= 3, 10, "poses")
        assert client.log_times(topics.VEHICLE_POSE) == [2_000, 2_000]
        assert live.time_regressions == 1
        client.drop()
        live.write(topics.VEHICLE_POSE, 3_000, b'{"n":3}')     # nobody there: no error
        assert live.errors == 0
    finally:
        live.close()


def test_a_taken_port_is_an_error_not_a_hang():
    live = LiveView(free_tcp_port())
    try:
        with pytest.raises(RuntimeError):
            LiveView(live.port)
        with pytest.raises(ValueError):
            LiveView(70000)
    finally:
        live.close()
