"""The live view from the real stack: a real WebSocket client speaking Foxglove's protocol to
``python -m autopilot --foxglove-port``, while the simulator flies the vehicle."""
from __future__ import annotations

import glob
import json
import math
import socket
import subprocess
import sys

import pytest

from quadsitl.flightlog import topics
from quadsitl.flightlog.reader import read_log
from quadsitl.ports import instance_ports
from tests.conftest import REPO, free_instance
from tests.foxglove_client import FoxgloveClient, free_tcp_port
from tests.stack import MAV, Vehicle, autopilot_args

pytestmark = [pytest.mark.integration, pytest.mark.slow]
NAN = float("nan")
RECORDED = (topics.ESTIMATOR_STATE, topics.CONTROL_CASCADE, topics.TRUTH_STATE, topics.EVENTS,
            topics.MISSION_PLAN, topics.RECORDER_STATS, topics.TF, topics.VEHICLE_POSE,
            topics.TRUTH_POSE, topics.SETPOINT_POSE, topics.MISSION_PATH,
            "/mavlink/sim/in", "/mavlink/sim/out", "/mavlink/gcs/in", "/mavlink/gcs/out")
SCENE = (topics.VEHICLE_PATH, topics.MISSION_SCENE)


@pytest.fixture
def live_vehicle(spawn):
    """``live_vehicle(*ap_args)`` → (Vehicle, autopilot process, live-view port)."""
    made = []

    def start(*ap_args: str):
        port = free_tcp_port()
        procs = []

        def keep(*args):
            procs.append(spawn(*args))
            return procs[-1]

        v = Vehicle.start(keep, ap_args=("--foxglove-port", str(port), *ap_args))
        made.append(v)
        return v, procs[0], port

    yield start
    for v in made:
        v.close()


@pytest.fixture
def clients():
    made: list[FoxgloveClient] = []

    def connect(port: int) -> FoxgloveClient:
        made.append(FoxgloveClient(port))
        return made[-1]

    yield connect
    for c in made:
        if not c.closed:
            c.close()


def take_off(v: Vehicle, alt_m: float) -> None:
    v.set_param("MIS_TAKEOFF_ALT", alt_m)
    v.wait_prearm_ok()
    assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_ACCEPTED
    assert v.command(MAV.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: v.truth_alt_m() > alt_m - 0.3, 60, "climb")


def upload(v: Vehicle, plan: str) -> None:
    r = subprocess.run([sys.executable, "-m", "gcs_scripts.upload_mission", "--connect",
                        f"udpout:127.0.0.1:{instance_ports(v.instance).gcs}", plan], cwd=REPO,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr


def first_time_above(samples, rise_m: float) -> float:
    """The time (s) an altitude series [(t_s, alt_m)] first rises ``rise_m`` above its start."""
    start = samples[0][1]
    return next(t for t, alt in samples if alt - start > rise_m)


def test_a_client_sees_the_recorded_topics_and_a_3d_scene_that_follows_the_climb(
        live_vehicle, clients):
    v, _, port = live_vehicle()                       # live view only: no --log-dir
    client = clients(port)
    assert client.subprotocol == "foxglove.sdk.v1"
    info = client.wait(lambda: client.server_info, 10.0, "serverInfo")  # the reader thread's
    assert "time" in info["capabilities"]
    chans = client.wait_channels(RECORDED + SCENE)
    assert chans[topics.VEHICLE_POSE]["schemaName"] == "foxglove.PoseInFrame"
    assert chans[topics.TF]["schemaName"] == "foxglove.FrameTransforms"
    assert chans[topics.VEHICLE_PATH]["schemaName"] == "foxglove.SceneUpdate"
    assert chans[topics.MISSION_SCENE]["schemaName"] == "foxglove.SceneUpdate"
    assert all(c["encoding"] == "json" and c["schemaEncoding"] == "jsonschema"
               for c in chans.values())
    v.wait_prearm_ok()
    upload(v, "mission_files/quadrotor_model_square.plan")    # before subscribing: latched, re-sent
    watched = (topics.VEHICLE_POSE, topics.TRUTH_POSE, topics.SETPOINT_POSE, topics.TF,
               topics.VEHICLE_PATH, topics.MISSION_SCENE, topics.MISSION_PLAN, topics.EVENTS)
    client.subscribe(watched)
    client.wait(lambda: client.messages, 30, "the first messages")
    take_off(v, 3.0)
    v.fly_for(2.0)

    # The mission came although it was sent before the client subscribed.
    [(_, plan)] = client.received(topics.MISSION_PLAN)[-1:]
    assert [it["command"] for it in plan["items"]] == [22, 16, 16, 16, 16, 21]
    scene = client.received(topics.MISSION_SCENE)[-1][1]["entities"][0]
    assert len(scene["spheres"]) == 6 and len(scene["lines"][0]["points"]) == 6
    corners = [(p["x"], p["y"]) for p in scene["lines"][0]["points"]]
    assert max(x for x, _ in corners) - min(x for x, _ in corners) == pytest.approx(10, abs=0.5)

    # The pose follows the climb as the ground truth does, at the same simulated time.
    poses = [(t * 1e-9, -m["pose"]["position"]["z"]) for t, m in
             client.received(topics.VEHICLE_POSE)]
    assert len(poses) > 100
    truth = [(t, -d) for t, _, _, d in v.truth]
    pose_gain = poses[-1][1] - poses[0][1]
    truth_gain = truth[-1][1] - truth[0][1]
    assert pose_gain > 2.5 and pose_gain == pytest.approx(truth_gain, abs=0.5)
    assert first_time_above(poses, 1.5) == pytest.approx(first_time_above(truth, 1.5), abs=0.5)
    # /truth/pose is the truth in the EKF's frame (its origin is the first, erroneous GPS
    # fix): the same climb as the simulator reports, offset by a constant.
    truth_alts = [-m["pose"]["position"]["z"] for _, m in client.received(topics.TRUTH_POSE)]
    assert truth_alts[-1] - truth_alts[0] == pytest.approx(truth_gain, abs=0.2)
    # The setpoint: the take-off target, 3 m above where the vehicle stood.
    sp_alt = -client.received(topics.SETPOINT_POSE)[-1][1]["pose"]["position"]["z"]
    assert sp_alt - poses[0][1] == pytest.approx(3.0, abs=0.4)
    # /tf carries map → ned → base_link_frd, the chain the 3D panel needs.
    frames = {(tf["parent_frame_id"], tf["child_frame_id"])
              for _, m in client.received(topics.TF)[-20:] for tf in m["transforms"]}
    assert {("map", "ned"), ("ned", "base_link_frd"), ("ned", "truth_frd")} <= frames
    # The flown path: a line from the ground up to the hover. It is sent a few times a wall
    # second, whatever the speed: on a fast host the climb takes less than that period.
    def path_line():
        paths = client.received(topics.VEHICLE_PATH)
        return paths[-1][1]["entities"][0]["lines"][0]["points"] if paths else []

    v.wait(lambda: -min((p["z"] for p in path_line()), default=0.0) - poses[0][1] > 2.5,
           10, "a flown path up to the hover")
    assert len(path_line()) >= 5
    assert any("armed" in e["text"].lower() for _, e in client.received(topics.EVENTS))
    # Log time is simulated time and never runs backwards on the connection.
    times = client.log_times()
    assert times == sorted(times)
    assert times[-1] * 1e-9 == pytest.approx(v.sim_time_s(), abs=5.0)
    # And the server's clock, which the app plays by, is that simulated time too.
    clock = client.server_times
    assert len(clock) > 5 and clock == sorted(clock)
    assert clock[-1] * 1e-9 == pytest.approx(v.sim_time_s(), abs=5.0)


def test_the_vehicle_flies_without_clients_and_shrugs_off_one_that_vanishes(
        live_vehicle, clients, tmp_path):
    v, ap, port = live_vehicle("--log-dir", str(tmp_path))   # live view and the log
    take_off(v, 3.0)                                  # nobody connected
    hover = v.fly_for(2.0)
    assert all(abs(-d - 3.0) < 0.3 for _, _, _, d in hover)

    # A client subscribes to everything (every MAVLink frame too), sends nonsense, then its
    # TCP connection is reset mid-stream, as when the app is killed.
    greedy = clients(port)
    greedy.wait_channels(RECORDED)
    greedy.subscribe(sorted(greedy.channels))
    greedy.wait(lambda: len(greedy.messages) > 500, 30, "a stream of messages")
    greedy.ws.send("not json {")                                    # and it misbehaves first
    greedy.ws.send(b"\x07 binary garbage")
    greedy.ws.send(json.dumps({"op": "subscribe",
                               "subscriptions": [{"id": 999, "channelId": 123456}]}))
    greedy.drop()
    marks = len(v.log)
    hover = v.fly_for(3.0)
    assert ap.popen.poll() is None, "the autopilot is still running"
    assert all(abs(-d - 3.0) < 0.3 for _, _, _, d in hover), "and still holding 3 m"
    assert sum(m.get_type() == "HEARTBEAT" for m in v.log[marks:]) >= 2
    assert not any("error" in t.lower() for t in v.texts), v.texts

    # The server still serves the next client.
    again = clients(port)
    again.wait_channels([topics.VEHICLE_POSE])
    again.subscribe([topics.VEHICLE_POSE])
    again.wait(lambda: len(again.messages) > 10, 30, "poses for a new client")
    assert -again.received(topics.VEHICLE_POSE)[-1][1]["pose"]["position"]["z"] > 2.0

    assert v.command(MAV.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN) == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: not v.armed, 90, "landed and disarmed")
    [path] = glob.glob(str(tmp_path / "*.mcap"))
    log = v.wait(lambda: (lg := read_log(path)) and not lg.truncated and lg, 20,
                 "the log file closed")
    assert {topics.VEHICLE_POSE, topics.SETPOINT_POSE, topics.ESTIMATOR_STATE} <= log.topics()
    assert not set(SCENE) & log.topics(), "the scene topics are live only"
    times = [m.log_time_ns for m in log.messages]
    assert times == sorted(times)
    assert math.isfinite(log.decoded(topics.ESTIMATOR_STATE)[-1][1]["pos_ned_m"][2])


def test_a_taken_port_stops_the_autopilot_at_start_with_a_reason(spawn):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        ap = spawn(*autopilot_args(free_instance(), quiet=False, foxglove_port=port))
        ap.popen.wait(30)   # exits by itself, or the wait times out and the test fails
        code, out = ap.stop()
    assert code == 2, out
    assert f"live view on port {port}" in out and "in use" in out, out
