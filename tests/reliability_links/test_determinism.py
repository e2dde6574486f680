"""Same seed → the same flight, bit for bit, at every speed factor (interfaces.md, "Time").

The ground station's commands arrive at a wall-clock moment, which is a different simulated
moment at each speed. So the flight is commanded the way Gazebo is driven: the simulator holds at
SIM_PAUSE_T (its clock, and the autopilot's with it, stops; the autopilot still answers the
ground station), the mission is uploaded, the vehicle armed and the mission started, and only
then does the simulation go on: every command acts from the same tick. Everything else that
runs on wall time in the autopilot (link timers, telemetry coalescing, the flight log's chunks)
must not reach the control outputs: the motor commands are in the compared record too.

Compared: the simulator's truth record (every tick's full float64 state and the motor commands
it integrated, ``--truth-log``) and the autopilot's flight log's ground-truth samples (the
/truth/state messages of the MCAP, their log times and bytes, not the file, which holds wall
clock metadata). A 40 s mission flight (take-off, three sides of the square, a held corner) at
--speed 10 and at --speed max; --speed 1 on a 6 s flight (the take-off, climbing through 8 m:
at wall rate that is the costly one), compared with the same seconds of the max-speed run (a
shorter run is a prefix: the simulator stops at --duration, nothing before that depends on it).
"""
from __future__ import annotations

import json
import math
import signal
from pathlib import Path

import pytest
from mcap.reader import make_reader

from gcs_scripts import mission_client
from quadsitl.mission_item import MissionItem
from simulator.truth_record import read_records, unpack
from tests.reliability_links.pair import GRA, LAT0, LON0, link, start_pair, wait_exit
from tests.stack import MAV

pytestmark = [pytest.mark.integration, pytest.mark.slow]

SEED = 7
PAUSE_S = 10.0          # simulated; the estimator has converged and pre-arm passes by 7 s
FLIGHT_S = 40.0
SHORT_FLIGHT_S = 6.0
TICK_S = 0.004


def loop_mission() -> list[MissionItem]:
    """Take off to 10 m, a 30 m square twice round (with a held corner), land at home:
    longer than a minute, so it is still flying when the simulator stops (the first lap
    ends ≈ 46 s after the start)."""
    d_lat, d_lon = 2700, 4000              # ≈ 30 m each way
    corners = [(d_lat, 0), (d_lat, d_lon), (0, d_lon), (0, 0)]
    items = [MissionItem(0, GRA, MAV.MAV_CMD_NAV_TAKEOFF, x=LAT0, y=LON0, z=10.0)]
    for lap in range(2):
        for k, (dn, de) in enumerate(corners):
            hold_s = 2.0 if (lap, k) == (0, 1) else 0.0
            items.append(MissionItem(len(items), GRA, MAV.MAV_CMD_NAV_WAYPOINT, param1=hold_s,
                                     x=LAT0 + dn, y=LON0 + de, z=10.0 + 2.0 * lap))
    items.append(MissionItem(len(items), GRA, MAV.MAV_CMD_NAV_LAND, x=LAT0, y=LON0, z=0.0))
    return items


def fly(spawn, out: Path, speed: str, flight_s: float) -> tuple[Path, Path]:
    """One commanded flight; (its truth record, its flight-log directory)."""
    truth, logs = out / f"truth-{speed}.bin", out / f"logs-{speed}"
    pair = start_pair(spawn, speed=speed,
                      ap_args=("--log-dir", str(logs), "--param", "MIS_TAKEOFF_ALT=10"),
                      sim_args=("--seed", str(SEED), "--truth-log", str(truth),
                                "--param", f"SIM_PAUSE_T={PAUSE_S}",
                                "--duration", str(PAUSE_S + flight_s)))
    v = pair.vehicle
    try:
        v.wait(lambda: v.sim_values.get("PAUSED") == 1.0, 120, "the simulator's pause")
        assert abs(v.sim_values["TIME_S"] - PAUSE_S) < TICK_S
        v.wait_prearm_ok(5.0)   # (its state at the pause: the clock stands still)
        mission_client.upload(link(v), loop_mission())
        assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_ACCEPTED
        assert v.command(MAV.MAV_CMD_MISSION_START, 0, 0) == MAV.MAV_RESULT_ACCEPTED
        assert v.set_sim_param("SIM_PAUSE_T", 0.0) == 0.0
        assert wait_exit(pair.sim, 60.0 + 3.0 * flight_s, v) == 0
    finally:
        v.close()
    rc, output = pair.ap.stop(signal.SIGTERM)
    assert rc == 0, output
    return truth, logs


def truth_samples(logs: Path) -> list[tuple[int, bytes]]:
    """(log time, message bytes) of the /truth/state samples of the flight in its MCAP file.
    Not those of the file's pre-roll: it is the last N datagrams before arming, and how many
    of them were ground-station traffic depends on wall time (it is logging, not flying)."""
    [path] = sorted(logs.glob("*.mcap"))   # one flight: armed once, never disarmed
    with open(path, "rb") as f:
        return [(msg.log_time, msg.data) for _, _, msg in
                make_reader(f).iter_messages(topics=["/truth/state"])
                if json.loads(msg.data)["t_s"] > PAUSE_S]


@pytest.fixture(scope="module")
def max_speed_run(tmp_path_factory):
    """The reference: the 40 s flight at --speed max (its own processes, stopped at the end)."""
    from tests.conftest import Proc
    procs: list[Proc] = []

    def spawn(*args):
        procs.append(Proc(list(args)))
        return procs[-1]

    try:
        yield fly(spawn, tmp_path_factory.mktemp("max"), "max", FLIGHT_S)
    finally:
        for p in procs:
            p.stop()


def test_40_s_mission_flight_is_bit_identical_at_speed_10_and_at_max(spawn, tmp_path,
                                                                     max_speed_run):
    truth_max, logs_max = max_speed_run
    truth_10, logs_10 = fly(spawn, tmp_path, "10", FLIGHT_S)
    a, b = list(read_records(truth_10)), list(read_records(truth_max))
    assert len(a) == len(b) == round((PAUSE_S + FLIGHT_S) / TICK_S)
    first_difference = next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), None)
    assert first_difference is None, f"runs differ from t={a[first_difference][0]} us on"
    # Not two vehicles idling: it took off, flew the square and was in the air at the end.
    states = [unpack(r)[1] for _, r in b]
    north, east, down = ([s[i] for s in states] for i in range(3))
    assert min(down) < -9.0 and down[-1] < -5.0
    assert max(north) > 25.0 and max(east) > 25.0
    assert max(math.fsum(s[17:21]) for s in states) > 1.0   # the motors were commanded
    # The autopilot's flight log holds the same ground truth, sample for sample.
    log_a, log_b = truth_samples(logs_10), truth_samples(logs_max)
    assert len(log_a) > 45 * FLIGHT_S       # HIL_STATE_QUATERNION at 50 Hz, from arming on
    assert log_a == log_b


def test_a_flight_at_speed_1_is_the_same_as_those_seconds_at_max(spawn, tmp_path,
                                                                 max_speed_run):
    truth_max, logs_max = max_speed_run
    truth_1, logs_1 = fly(spawn, tmp_path, "1", SHORT_FLIGHT_S)
    a = list(read_records(truth_1))
    assert len(a) == round((PAUSE_S + SHORT_FLIGHT_S) / TICK_S)
    b = list(read_records(truth_max))[:len(a)]
    assert a == b
    assert unpack(a[-1][1])[1][2] < -5.0   # above 5 m by then: it flew
    log_a = truth_samples(logs_1)
    log_b = [s for s in truth_samples(logs_max) if s[0] <= log_a[-1][0]]
    assert len(log_a) > 45 * SHORT_FLIGHT_S and log_a == log_b
