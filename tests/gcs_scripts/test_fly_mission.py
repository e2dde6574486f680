"""``python -m gcs_scripts.fly_mission``: against the real vehicle (autopilot + simulator over
loopback UDP) for a full flight, a refused arming and a timeout; against the mission test peer
for a refused upload; a bad file before any link."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs_scripts.fly_mission import distance_to_go_m, main
from gcs_scripts.progress import Position
from quadsitl import mission_item as mi
from quadsitl.ports import instance_ports
from tests.conftest import REPO
from tests.gcs_scripts.mission_peer import MissionProtocolTestPeer
from tests.stack import Vehicle

HOVER = os.path.join(REPO, "mission_files", "quadrotor_model_hover_1m.plan")


def run_tool(instance: int, *args: str, timeout_s: float = 240.0) -> subprocess.CompletedProcess:
    """The tool as an operator runs it, output to a pipe (so: plain lines)."""
    return subprocess.run([sys.executable, "-m", "gcs_scripts.fly_mission", "--connect",
                           f"udpout:127.0.0.1:{instance_ports(instance).gcs}", *args],
                          cwd=REPO, capture_output=True, text=True, timeout=timeout_s)


@pytest.mark.integration
@pytest.mark.slow
def test_hover_mission_flies_to_completion_showing_item_progress(spawn):
    # Plain output prints a status line at most once a wall second: paced at 5× real time,
    # the ~25 s mission lasts long enough for several.
    v = Vehicle.start(spawn, speed="5")
    v.close()   # the tool is the ground station now
    r = run_tool(v.instance, HOVER, "--timeout", "180")
    assert r.returncode == 0, r.stdout + r.stderr
    out = r.stdout
    assert "uploaded to system" in out and "3 mission items" in out
    assert "\narmed\n" in out and "mission started: 3 items" in out
    for i, cmd in ((1, "NAV_TAKEOFF"), (2, "NAV_LOITER_TIME"), (3, "NAV_LAND")):
        assert f"reached item {i} of 3 {cmd}" in out
    progress = [line for line in out.splitlines() if re.match(r"item \d of 3 ", line)]
    assert progress, out
    assert any("m to go" in line and "AUTO.MISSION" in line for line in progress)
    assert "mission complete" in out
    assert out.rstrip().endswith("mission completed; landed and disarmed")
    # Not a terminal: plain lines only, no carriage returns or escape sequences.
    assert "\r" not in out and "\x1b" not in out
    assert "Traceback" not in r.stderr


@pytest.mark.integration
@pytest.mark.slow
def test_refused_arming_exits_1_with_the_vehicles_reason(spawn):
    v = Vehicle.start(spawn, sim_args=("--param", "SIM_GPS_DISABLE=1"))
    v.close()
    r = run_tool(v.instance, HOVER, "--timeout", "3")
    assert r.returncode == 1, r.stdout + r.stderr
    err = r.stderr.strip()
    assert "arming refused: MAV_RESULT_DENIED: Preflight Fail: no 3D GPS fix" in err
    assert "Traceback" not in err and len(err.splitlines()) == 1
    assert "waiting for pre-arm checks" in r.stdout


@pytest.mark.integration
@pytest.mark.slow
def test_timeout_exits_3_saying_where_the_vehicle_was(spawn):
    # At real-time speed the 10 s hover cannot be over within 4 s of starting.
    v = Vehicle.start(spawn, speed="1")
    v.wait_prearm_ok()
    v.close()
    r = run_tool(v.instance, HOVER, "--timeout", "4")
    assert r.returncode == 3, r.stdout + r.stderr
    assert re.search(r"timed out after 4 s: item \d of 3 ", r.stderr), r.stderr
    assert "Traceback" not in r.stderr


def test_refused_upload_exits_1_naming_the_mission_result(capsys):
    with MissionProtocolTestPeer() as peer:
        peer.nack_count = mavlink2.MAV_MISSION_NO_SPACE
        assert main(["--connect", peer.url, "--heartbeat-timeout", "5", HOVER]) == 1
        assert not peer.of_type("COMMAND_LONG")   # never asked to arm
    err = capsys.readouterr().err
    assert "upload refused: mission upload: vehicle answered MAV_MISSION_NO_SPACE" in err
    assert "Traceback" not in err


def test_bad_file_exits_2_naming_the_item_before_any_link(tmp_path, capsys):
    with open(HOVER, encoding="utf-8") as f:
        plan = json.load(f)
    plan["mission"]["items"][1]["params"][0] = -5.0   # NAV_LOITER_TIME for -5 s
    bad = tmp_path / "bad.plan"
    bad.write_text(json.dumps(plan), encoding="utf-8")
    with MissionProtocolTestPeer() as peer:
        assert main(["--connect", peer.url, str(bad)]) == 2
        assert not peer.received
    err = capsys.readouterr().err
    assert f"{bad}: mission.items[1]: MAV_CMD_NAV_LOITER_TIME param1" in err
    assert "Traceback" not in err


def test_missing_vehicle_exits_1(capsys):
    with MissionProtocolTestPeer(heartbeat_after_s=3600) as silent:
        assert main(["--connect", silent.url, "--heartbeat-timeout", "0.3", HOVER]) == 1
    assert "no HEARTBEAT from a vehicle" in capsys.readouterr().err


def test_help_names_the_exit_statuses():
    r = subprocess.run([sys.executable, "-m", "gcs_scripts.fly_mission", "--help"], cwd=REPO,
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 0 and "--connect URL" in r.stdout and "--rtl-at-end" in r.stdout
    assert "3 timeout" in r.stdout


HOME = (47.397742, 8.545594, 488.0)


def item(command, lat=HOME[0], lon=HOME[1], z=5.0, frame=6):
    return mi.MissionItem(0, frame, command, x=round(lat * 1e7), y=round(lon * 1e7), z=z)


def at(rel_alt_m, lat=HOME[0], lon=HOME[1]):
    return Position(0, lat, lon, HOME[2] + rel_alt_m, rel_alt_m)


def test_distance_to_go():
    north_10m = HOME[0] + 10 / 111_200
    # A waypoint: straight-line distance, horizontal and vertical together.
    assert distance_to_go_m(item(mi.NAV_WAYPOINT, lat=north_10m), at(5.0)) == \
        pytest.approx(10.0, rel=2e-3)
    assert distance_to_go_m(item(mi.NAV_WAYPOINT, z=8.0), at(4.0)) == pytest.approx(4.0)
    # AMSL frame.
    assert distance_to_go_m(item(mi.NAV_WAYPOINT, z=HOME[2] + 3.0, frame=5), at(1.0)) == \
        pytest.approx(2.0)
    # A takeoff climbs where it is; a landing ends on the ground.
    assert distance_to_go_m(item(mi.NAV_TAKEOFF, lat=north_10m), at(1.5)) == pytest.approx(3.5)
    assert distance_to_go_m(item(mi.NAV_LAND, z=0.0), at(2.0)) == pytest.approx(2.0)
    # No place: no distance.
    assert distance_to_go_m(mi.MissionItem(0, 2, mi.DO_CHANGE_SPEED), at(1.0)) is None
    assert distance_to_go_m(item(mi.NAV_WAYPOINT), None) is None
