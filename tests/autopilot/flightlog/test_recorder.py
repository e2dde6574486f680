"""The recorder writes MCAP that the mcap library (and so Foxglove) reads back as recorded."""
from __future__ import annotations

import math
import os
import time
from collections import Counter

import numpy as np
import pytest
from mcap.reader import make_reader

from autopilot.flightlog import Recorder, log_file_name
from quadsitl.modes import FlightMode
from quadsitl.flightlog import topics
from quadsitl.flightlog.reader import read_log
from quadsitl.rotation import dcm_from_quat
from tests.autopilot.flightlog.recording import HOME, strict_json


def _recorder(tmp_path, clock, **kw) -> Recorder:
    kw.setdefault("utc_clock", lambda: 1_796_000_000.0)
    return Recorder(str(tmp_path), 1, wall_clock=clock, start_thread=False, **kw)


def _only_file(tmp_path) -> str:
    files = sorted(os.listdir(tmp_path))
    assert len(files) == 1, files
    return os.path.join(tmp_path, files[0])


def test_a_flight_reads_back_with_the_mcap_reader_topics_counts_and_monotonic_times(
        tmp_path, flight, clock):
    rec = _recorder(tmp_path, clock, viz_every=5)
    rec.set_origin(*HOME)
    rec.mission_plan(0, [], [])
    flight.fly(rec, 0, 500)
    flight.fly(rec, 500, 1, armed=False)
    rec.close()

    with open(_only_file(tmp_path), "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None, "a clean stop writes the summary and index"
        msgs = [(ch.topic, m.log_time, sc.encoding, ch.message_encoding, m.data)
                for sc, ch, m in reader.iter_messages(log_time_order=False)]
    counts = Counter(t for t, *_ in msgs)
    assert counts[topics.ESTIMATOR_STATE] == 501
    assert counts[topics.CONTROL_CASCADE] == 501
    assert counts[topics.TRUTH_STATE] == 501
    assert counts["/mavlink/sim/in"] == 2 * 501
    assert counts["/mavlink/sim/out"] == 500, "the disarm tick closes the file before it"
    assert counts[topics.VEHICLE_POSE] == 101          # every 5th tick
    assert counts[topics.TRUTH_POSE] == 101
    assert counts[topics.MISSION_PLAN] == 1
    assert all(enc == "jsonschema" and menc == "json" for _, _, enc, menc, _ in msgs)
    times = [t for _, t, *_ in msgs]
    assert times == sorted(times), "file order is log-time order"
    assert times[-1] == 4000 * 501 * 1000, "log time is simulated time in ns"
    for *_, data in msgs:
        strict_json(data)   # valid JSON, no NaN


def test_tick_topics_carry_the_estimate_setpoints_and_motor_commands(tmp_path, flight, clock):
    rec = _recorder(tmp_path, clock)
    rec.set_origin(*HOME)
    flight.fly(rec, 0, 10)
    rec.close()
    log = read_log(_only_file(tmp_path))
    est = log.decoded(topics.ESTIMATOR_STATE)[-1][1]
    assert est["t_s"] == pytest.approx(0.04)
    assert len(est["cov_diag"]) == 16 and len(est["pos_std_ned_m"]) == 3
    cas = log.decoded(topics.CONTROL_CASCADE)[-1][1]
    assert cas["mode"] == "MISSION" and cas["armed"] is True and cas["controller"] == "pid"
    assert cas["trajectory"]["pos_ned_m"] == [0, 0, -5]
    assert cas["trajectory"]["vel_ned_mps"] == [None, None, None], "NaN setpoint → null"
    assert len(cas["motor_cmd"]) == 4 and len(cas["position"]["q_sp_wxyz"]) == 4
    assert cas["cycle_s"] == pytest.approx(0.0003)
    truth = log.decoded(topics.TRUTH_STATE)[-1][1]
    assert truth["pos_ned_m"][2] == pytest.approx(-1.0, abs=1e-3), "truth in the EKF's NED"
    assert truth["vel_ned_mps"] == [0.5, 0, -0.1]


def test_the_fast_cascade_encoding_matches_the_status_objects(tmp_path, flight, clock):
    rec = _recorder(tmp_path, clock)
    st = flight.cascade.update(flight.state, flight.setpoint, 0.004, landed=False, armed=True)
    rec.tick(4000, flight.ekf.output(), flight.setpoint, st, st.motor_cmd, FlightMode.MISSION,
             True, False)
    rec.close()
    cas = read_log(_only_file(tmp_path)).decoded(topics.CONTROL_CASCADE)[0][1]
    np.testing.assert_allclose(cas["position"]["thrust_sp_ned_n"], st.position.thrust_sp_ned_n,
                               rtol=1e-6)
    np.testing.assert_allclose(cas["mixer"]["rotor_thrust_n"], st.mixer.rotor_thrust_n,
                               rtol=1e-6)
    np.testing.assert_allclose(cas["motor_cmd"], st.motor_cmd, rtol=1e-6)


def test_a_controller_status_of_another_shape_is_logged_generically(tmp_path, flight, clock):
    rec = _recorder(tmp_path, clock)

    class MpcStatus:
        __dataclass_fields__ = {"horizon": None}
        horizon = 18

    rec.tick(4000, flight.ekf.output(), flight.setpoint, MpcStatus(), (0.5,) * 4, "OFFBOARD",
             True, False, controller="nmpc", branch="mpc", solve_s=0.002)
    rec.close()
    cas = read_log(_only_file(tmp_path)).decoded(topics.CONTROL_CASCADE)[0][1]
    assert cas["controller"] == "nmpc" and cas["solve_s"] == 0.002
    assert cas["cascade"] == {"horizon": 18}


def test_an_unencodable_item_is_skipped_and_counted_not_fatal(tmp_path, flight, clock):
    rec = _recorder(tmp_path, clock)
    rec.tick(4000, object(), flight.setpoint, None, (0.0,) * 4, "MISSION", True, False)
    flight.fly(rec, 1, 3)
    rec.close()
    assert rec.encode_errors >= 1
    assert len(read_log(_only_file(tmp_path)).by_topic(topics.ESTIMATOR_STATE)) == 3


def test_one_file_per_flight_named_by_utc_time_and_vehicle(tmp_path, flight, clock):
    utc = iter([1_796_000_000.0, 1_796_000_100.0])
    rec = Recorder(str(tmp_path), 3, wall_clock=clock, utc_clock=lambda: next(utc),
                   start_thread=False)
    flight.fly(rec, 0, 5, armed=False)            # on the ground: nothing recorded
    assert os.listdir(tmp_path) == []
    flight.fly(rec, 5, 5)                         # armed
    flight.fly(rec, 10, 5, armed=False)           # disarmed: the file is closed
    flight.fly(rec, 15, 5)                        # armed again: a second file
    rec.close()
    assert sorted(os.listdir(tmp_path)) == [log_file_name(1_796_000_000.0, 3),
                                            log_file_name(1_796_000_100.0, 3)]
    assert log_file_name(1_796_000_000.0, 3) == "2026-11-30_00-53-20_sys3.mcap"
    first = read_log(os.path.join(tmp_path, log_file_name(1_796_000_000.0, 3)))
    assert not first.truncated
    assert len(first.by_topic(topics.ESTIMATOR_STATE)) == 6   # 5 armed ticks + the disarm tick
    kinds = [e["kind"] for _, e in first.decoded(topics.EVENTS)]
    assert kinds[0] == "log_start" and "armed" in kinds


def test_the_arming_command_before_the_armed_tick_is_in_the_file(tmp_path, flight, clock):
    rec = _recorder(tmp_path, clock)
    rec.datagram("gcs", "in", 0, b"\xfe\x00\x00\xff\xbe\x00\x00\x00")   # a frame, pre-arm
    rec.event(0, "statustext", "Armed by external command")
    flight.fly(rec, 0, 2)
    rec.close()
    log = read_log(_only_file(tmp_path))
    assert len(log.by_topic("/mavlink/gcs/in")) == 1
    assert any(e["text"] == "Armed by external command" for _, e in log.decoded(topics.EVENTS))


def test_split_run_records_from_the_start_without_arming(tmp_path, flight, clock):
    rec = _recorder(tmp_path, clock, split="run")
    flight.fly(rec, 0, 4, armed=False)
    rec.close()
    assert len(read_log(_only_file(tmp_path)).by_topic(topics.ESTIMATOR_STATE)) == 4


def test_a_full_queue_drops_and_counts_instead_of_blocking(tmp_path, flight, clock):
    rec = _recorder(tmp_path, clock, queue_max=10)
    flight.fly(rec, 0, 20, pump=False)
    assert rec.status().dropped > 0
    rec.close()
    st = rec.status()
    assert st.queued == 0 and st.written > 0


def test_catch_up_brings_the_queue_down_to_the_low_water_mark(tmp_path, flight, clock):
    rec = _recorder(tmp_path, clock, queue_max=1000)
    flight.fly(rec, 0, 130, pump=False)         # 3 items a tick (+ the start): 391
    assert rec.status().queued > 390 and not rec.behind  # behind past 40 % of the bound
    flight.fly(rec, 130, 5, pump=False)
    assert rec.behind
    rec.catch_up(timeout_s=1.0)                  # down to 10 % of the bound
    assert rec.status().queued <= 100 and not rec.behind and rec.status().dropped == 0
    assert rec.status().written > 0
    rec.close()


def test_catch_up_on_the_writer_thread_waits_for_it(tmp_path, flight):
    rec = Recorder(str(tmp_path), 1, utc_clock=lambda: 1_796_000_000.0)   # its own thread
    flight.fly(rec, 0, 400, pump=False)
    waited_s = rec.catch_up(0, timeout_s=10.0)
    assert rec.status().queued == 0 and waited_s == rec.catch_up_s and waited_s < 10.0
    rec.close()


def test_a_full_disk_stops_the_log_not_the_vehicle_and_says_so_once(tmp_path, flight, clock):
    rec = _recorder(tmp_path, clock, open_file=lambda path: open("/dev/full", "wb"))
    flight.fly(rec, 0, 3)                      # the start flush fails: ENOSPC
    flight.fly(rec, 3, 300, clock=clock, wall_step_s=0.01)
    err = rec.take_error()
    assert err == "Logging stopped: disk full"
    assert rec.take_error() is None, "reported once, for one STATUSTEXT"
    assert rec.status().lost > 0 and rec.status().error == err
    rec.close()


def test_truth_is_logged_without_position_until_the_origin_is_known(tmp_path, flight, clock):
    rec = _recorder(tmp_path, clock)
    flight.fly(rec, 0, 2)
    rec.set_origin(*HOME)
    flight.fly(rec, 2, 2)
    rec.close()
    truth = [d for _, d in read_log(_only_file(tmp_path)).decoded(topics.TRUTH_STATE)]
    assert truth[0]["pos_ned_m"] == [None, None, None]
    assert truth[-1]["pos_ned_m"][2] == pytest.approx(-1.0, abs=1e-3)


def test_the_3d_panel_frames_show_ned_positions_upright_in_the_map_frame(tmp_path, flight,
                                                                          clock):
    rec = _recorder(tmp_path, clock)
    flight.fly(rec, 0, 1)
    rec.close()
    log = read_log(_only_file(tmp_path))
    tf = log.decoded(topics.TF)[0][1]["transforms"]
    assert [(t["parent_frame_id"], t["child_frame_id"]) for t in tf] == [
        ("map", "ned"), ("ned", "base_link_frd")]
    r = tf[0]["rotation"]
    dcm = dcm_from_quat(np.array([r["w"], r["x"], r["y"], r["z"]]))
    # A point 1 m north, 2 m east, 3 m down is at east 2, north 1, up −3 in the ENU map.
    np.testing.assert_allclose(dcm @ np.array([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0], atol=1e-12)
    with open(_only_file(tmp_path), "rb") as f:
        schemas = {ch.topic: sc.name for sc, ch, _ in make_reader(f).iter_messages()}
    assert schemas[topics.TF] == "foxglove.FrameTransforms"
    assert schemas[topics.VEHICLE_POSE] == "foxglove.PoseInFrame"


def test_a_killed_recorder_leaves_all_but_the_last_second_readable(tmp_path, flight, clock):
    """Kill simulated by copying the file's bytes while it is still being written."""
    rec = _recorder(tmp_path, clock, flush_period_s=1.0)
    rec.set_origin(*HOME)
    # 1000 ticks, 5 ms of wall time each: flushes at 1 s, 2 s, 3 s, 4 s of wall time.
    flight.fly(rec, 0, 1000, clock=clock, wall_step_s=0.005)
    with open(rec.active_path, "rb") as f:
        snapshot = f.read()
    flight.fly(rec, 1000, 10, clock=clock, wall_step_s=0.005)
    killed = tmp_path / "killed.mcap"
    killed.write_bytes(snapshot)
    log = read_log(str(killed))
    assert log.truncated
    est = log.by_topic(topics.ESTIMATOR_STATE)
    # Wall time 5 s over 1000 ticks (4 s of simulated time): the last flush at 4 s of wall
    # time came at tick 800, so at most 1 s of wall time (200 ticks) is missing.
    assert 800 <= len(est) <= 1000
    t = [m.log_time_ns for m in est]
    assert t == sorted(t) and t[0] == 4_000_000
    assert log.metadata["quadsitl"]["sysid"] == "1"
    rec.close()


def test_a_flush_happens_each_wall_second_even_when_no_data_comes(tmp_path, flight, clock):
    rec = Recorder(str(tmp_path), 1, start_thread=True, flush_period_s=0.2)
    try:
        flight.fly(rec, 0, 3, pump=False)
        deadline = time.monotonic() + 5.0
        n = 0
        while time.monotonic() < deadline:
            if os.path.exists(rec.active_path):
                n = len(read_log(rec.active_path).by_topic(topics.ESTIMATOR_STATE))
            if n == 3:
                break
            time.sleep(0.05)
        assert n == 3, "the writer thread flushes on its own wall clock"
    finally:
        rec.close()
    assert not read_log(_only_file(tmp_path)).truncated


def test_times_never_run_backwards_within_a_file(tmp_path, flight, clock):
    rec = _recorder(tmp_path, clock)
    flight.fly(rec, 10, 2)
    rec.datagram("gcs", "in", 1000, b"\xfe\x00\x00\xff\xbe\x00\x00\x00")   # stale time
    rec.pump()
    rec.close()
    with open(_only_file(tmp_path), "rb") as f:
        times = [m.log_time for _, _, m in make_reader(f).iter_messages(log_time_order=False)]
    assert times == sorted(times)
    assert not math.isnan(times[-1])


CHILD = """
import sys, time
from autopilot.flightlog import Recorder
from tests.autopilot.flightlog.recording import Flight
rec = Recorder(sys.argv[1], 1, split="run", flush_period_s=1.0)
flight = Flight()
i = 0
while True:
    flight.fly(rec, i, 1, pump=False)
    i += 1
    if i % 25 == 0:
        print(i, flush=True)
    time.sleep(0.004)
"""


def test_sigkill_mid_flight_loses_at_most_about_a_second(tmp_path):
    import signal
    import subprocess
    import sys
    repo = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(
        os.path.abspath(__file__)))))
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(tmp_path)], cwd=repo,
                             stdout=subprocess.PIPE, text=True)
    try:
        started = None
        ticks = 0
        for line in child.stdout:
            ticks = int(line)
            started = started or time.monotonic()
            if time.monotonic() - started > 5.0:
                break
        # Ticks done by now; 1 s of wall time at this pace is how many ticks?
        pace = ticks / (time.monotonic() - started)
        child.send_signal(signal.SIGKILL)
        child.wait(5)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        child.stdout.close()
    log = read_log(_only_file(tmp_path))
    assert log.truncated, "no summary: the process never got to write one"
    n = len(log.by_topic(topics.ESTIMATOR_STATE))
    # Lost: what came after the last flush (≤ 1 s of wall time), the child's output not yet
    # read, and 2 s more for a loaded host to schedule the writer; never the whole 5 s.
    assert ticks - 3.0 * pace - 25 <= n, (n, ticks, pace)


def test_the_null_recorder_takes_every_call_and_writes_nothing(tmp_path, flight):
    from autopilot.flightlog import NullRecorder
    rec = NullRecorder()
    flight.fly(rec, 0, 3, pump=False)
    rec.event(0, "statustext", "x")
    rec.mission_plan(0, [])
    rec.set_origin(*HOME)
    rec.close()
    assert rec.take_error() is None and not rec.status().recording
    assert os.listdir(tmp_path) == []
