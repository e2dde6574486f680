"""Flight logs from the real stack: recorded in flight, read with the mcap reader, downloaded
over MAVLink with pymavlink byte for byte, and still readable after a SIGKILL."""
from __future__ import annotations

import glob
import json
import math
import os
import signal
import time

import pytest

from gcs_scripts import log_download
from gcs_scripts.link import connect
from quadsitl.flightlog import topics
from quadsitl.flightlog.reader import read_log
from quadsitl.ports import instance_ports
from tests.stack import MAV, Vehicle

pytestmark = [pytest.mark.integration, pytest.mark.slow]
NAN = float("nan")
TICK_HZ = 250.0


@pytest.fixture
def logging_vehicle(spawn):
    """``logging_vehicle(log_dir)`` → (Vehicle, autopilot process); closed at the end."""
    made = []

    def start(log_dir: str, cores: set[int] | None = None,
              ap_args: tuple[str, ...] = ()) -> tuple[Vehicle, object]:
        procs = []

        def keep(*args):
            p = spawn(*args)
            procs.append(p)
            return p

        v = Vehicle.start(keep, ap_args=("--log-dir", log_dir, *ap_args), cores=cores)
        made.append(v)
        return v, procs[0]

    yield start
    for v in made:
        v.close()


def closed_log(path: str):
    """The log if its writer has finished it (summary and index written), else None."""
    log = read_log(path)
    return None if log.truncated else log


def take_off(v: Vehicle, alt_m: float = 3.0) -> None:
    v.set_param("MIS_TAKEOFF_ALT", alt_m)
    v.wait_prearm_ok()
    assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_ACCEPTED
    assert v.command(MAV.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: v.truth_alt_m() > alt_m - 0.3, 60, "climb")


def test_a_flight_is_logged_with_every_topic_monotonic_times_and_truth_matching(logging_vehicle,
                                                                                 tmp_path):
    v, _ = logging_vehicle(str(tmp_path))
    take_off(v)
    v.fly_for(5.0)
    assert v.command(MAV.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN) == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: not v.armed, 90, "landed and disarmed")
    files = glob.glob(str(tmp_path / "*.mcap"))
    assert len(files) == 1, files                                   # one file per flight
    # The disarming tick closes the file: its writer thread adds the summary and index.
    log = v.wait(lambda: closed_log(files[0]), 20, "the log file closed")
    names = log.topics()
    for t in (topics.ESTIMATOR_STATE, topics.CONTROL_CASCADE, topics.TRUTH_STATE, topics.EVENTS,
              topics.TF, topics.VEHICLE_POSE, "/mavlink/sim/in", "/mavlink/sim/out",
              "/mavlink/gcs/in", "/mavlink/gcs/out"):
        assert t in names, t
    times = [m.log_time_ns for m in log.messages]
    assert times == sorted(times)
    est = log.decoded(topics.ESTIMATOR_STATE)
    span_s = (est[-1][0] - est[0][0]) * 1e-9
    assert span_s > 10.0
    assert len(est) == pytest.approx(span_s * TICK_HZ, rel=0.02)    # one per control tick
    # An actuator datagram at every tick.
    out_times = {m.log_time_ns for m in log.by_topic("/mavlink/sim/out")
                 if m.log_time_ns >= est[0][0]}
    assert len(out_times) == pytest.approx(len(est), rel=0.02)
    # The datagrams kept from just before arming (the pre-roll) keep their own times: the
    # arming command came before the first armed tick, the file begins with them.
    arm = [t for t, d in log.decoded("/mavlink/gcs/in") if d["name"] == "COMMAND_LONG"]
    assert arm and arm[0] < est[0][0]       # the first: arming (then take-off, land)
    assert len({m.log_time_ns for m in log.messages if m.log_time_ns < est[0][0]}) > 20
    stats = [d for _, d in log.decoded(topics.RECORDER_STATS)]
    assert stats and all(d["time_regressions"] == 0 for d in stats)   # nothing clamped
    # Ground truth and the estimate, logged in the same NED frame, move together through the
    # climb and the descent. They differ by a near-constant offset: the GPS error of the
    # local origin (PX4's EKF origin is its first fix too) and the GPS's slow drift.
    truth = dict(log.decoded(topics.TRUTH_STATE))
    diffs = [[a - b for a, b in zip(e["pos_ned_m"], truth[t_ns]["pos_ned_m"])]
             for t_ns, e in est if t_ns in truth]
    assert len(diffs) > 100
    for axis in range(3):
        d = [row[axis] for row in diffs]
        mean = sum(d) / len(d)
        spread = math.sqrt(sum((x - mean) ** 2 for x in d) / len(d))
        assert abs(mean) < 1.5 and spread < 0.3, (axis, mean, spread)
    assert max(-row["pos_ned_m"][2] for _, row in truth.items()) > 2.7   # the climb is in it
    events = [d["text"] for _, d in log.decoded(topics.EVENTS)]
    assert any("Armed" in t or "armed" in t for t in events)


def test_a_lockstep_flight_sharing_one_cpu_is_logged_whole(logging_vehicle, tmp_path):
    """Simulator, autopilot and the log's writer thread on one CPU at full speed: the writer
    gets the CPU only when the loop lets it. Without the lockstep catch-up its queue filled
    and the log lost seconds at a time (the 120 s bench mission: 13,604 items dropped in 55
    gaps over 0.1 s). A queue of 300 items (default 20,000) fills within this flight on any
    host (2,000 filled 5 s after take-off on a loaded host, and not in 15 s on a fast one
    with a CPU to itself, when nothing was tested). The catch-up waits for
    the writer as long as it takes (≤ 0.1 s a tick), so nothing is dropped however slow the
    host or busy the core beside: measured so with a busy process on the same core."""
    v, _ = logging_vehicle(str(tmp_path), cores={0},
                           ap_args=("--log-queue", "300"))
    take_off(v, 3.0)
    v.fly_for(15.0)
    v.mid_air_disarm_expected = True     # the log ends with the motors cut in the air
    assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: not v.armed, 30, "disarm")
    [path] = glob.glob(str(tmp_path / "*.mcap"))
    log = v.wait(lambda: closed_log(path), 60, "the log file closed")
    stamps_ns = [t for t, _ in log.decoded(topics.ESTIMATOR_STATE)]
    span_s = (stamps_ns[-1] - stamps_ns[0]) * 1e-9
    assert span_s > 15.0
    assert len(stamps_ns) == pytest.approx(span_s * TICK_HZ, rel=0.01)
    assert max(b - a for a, b in zip(stamps_ns, stamps_ns[1:])) < 3e9 / TICK_HZ
    stats = log.decoded(topics.RECORDER_STATS)[-1][1]
    assert stats["dropped"] == 0 and stats["catch_up_s"] > 0.0, stats


def test_the_log_downloads_over_mavlink_byte_for_byte(logging_vehicle, tmp_path):
    v, _ = logging_vehicle(str(tmp_path))
    take_off(v, 2.0)
    v.mid_air_disarm_expected = True     # the log ends with the motors cut in the air
    assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == MAV.MAV_RESULT_ACCEPTED
    v.wait(lambda: not v.armed, 30, "disarm")
    [path] = glob.glob(str(tmp_path / "*.mcap"))
    # Disarming closes the file, but its writer thread adds the summary and index in wall
    # time: a download started before that gets the file as it was (a shorter, open log).
    v.wait(lambda: closed_log(path), 20, "the log file closed")
    link = connect(f"udpout:127.0.0.1:{instance_ports(v.instance).gcs}", timeout_s=10)
    try:
        logs = log_download.list_logs(link)
        assert len(logs) == 1 and logs[0].size == os.path.getsize(path)
        data = log_download.download_log(link, logs[0])
    finally:
        link.close()
    with open(path, "rb") as f:
        assert data == f.read()


def test_sigkill_mid_flight_loses_at_most_about_the_last_second(logging_vehicle, tmp_path):
    v, ap = logging_vehicle(str(tmp_path))
    take_off(v, 3.0)
    samples = []                       # (wall time, simulated time) as the flight goes on
    deadline = time.monotonic() + 6.0
    while time.monotonic() < deadline:
        v.pump()
        samples.append((time.monotonic(), v.sim_time_s()))
    killed_at = time.monotonic()
    ap.popen.send_signal(signal.SIGKILL)
    ap.popen.wait(10)
    [path] = glob.glob(str(tmp_path / "*.mcap"))
    log = read_log(path)
    assert log.truncated
    last_s = max(m.log_time_ns for m in log.messages) * 1e-9
    # Everything up to ~1 s of wall time before the kill is in the file (1 s flush period),
    # with 2 s more for a loaded host to schedule the writer (it lost 2.3 s with 1.5).
    sim_then = max(s for w, s in samples if w <= killed_at - 3.0)
    assert last_s >= sim_then
    assert len(log.decoded(topics.ESTIMATOR_STATE)) > 250
    json.loads(log.by_topic(topics.ESTIMATOR_STATE)[-1].data)       # whole messages only
