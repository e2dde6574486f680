"""``python -m gcs_scripts.upload_mission`` against the in-test vehicle peer: exit status and
messages for success, a NACK, a bad file and a missing vehicle; every tool's --help."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs_scripts.mission_file import MissionPlan, read_mission_file, write_mission_file
from gcs_scripts.upload_mission import main
from tests.conftest import REPO
from tests.gcs_scripts.compare import same_items
from tests.gcs_scripts.mission_peer import MissionProtocolTestPeer
from tests.gcs_scripts.peer_link import LoopbackTestPeer
from tests.gcs_scripts.test_mission_file_roundtrip import HOME, full_fence, full_mission, full_rally

CIRCLE = os.path.join(REPO, "mission_files", "nmpc_vs_pid_circle_r5.plan")
FAST = ["--timeout", "0.3", "--heartbeat-timeout", "5"]


@pytest.fixture
def peer():
    with MissionProtocolTestPeer() as p:
        yield p


def test_upload_then_download_round_trips_through_the_vehicle(peer, tmp_path, capsys):
    out = tmp_path / "back.waypoints"
    assert main(["--connect", peer.url, *FAST, CIRCLE, "--download", str(out)]) == 0
    sent = read_mission_file(CIRCLE)
    assert same_items(peer.lists[0], sent.mission, float32=True)
    back = read_mission_file(out)
    assert same_items(back.mission, sent.mission, float32=True) and back.home == sent.home
    stdout = capsys.readouterr().out
    assert f"uploaded {CIRCLE} to system 1: 19 mission items" in stdout
    assert f"downloaded to {out}: 19 mission items" in stdout


def test_plan_with_fence_and_rally_uploads_all_three_lists(peer, tmp_path):
    src, out = tmp_path / "full.plan", tmp_path / "back.plan"
    write_mission_file(MissionPlan(full_mission(), full_fence(), full_rally(), HOME), src)
    assert main(["--connect", peer.url, *FAST, str(src), "--download", str(out)]) == 0
    assert [len(peer.lists[t]) for t in (0, 1, 2)] == [8, 9, 2]
    back = read_mission_file(out)
    assert same_items(back.fence, full_fence(), float32=True)
    assert same_items(back.rally, full_rally(), float32=True)


def test_nack_exits_1_with_the_mission_result_name(peer, capsys):
    peer.nack_count = mavlink2.MAV_MISSION_NO_SPACE
    assert main(["--connect", peer.url, *FAST, CIRCLE]) == 1
    err = capsys.readouterr().err
    assert "mission upload: vehicle answered MAV_MISSION_NO_SPACE" in err
    assert "Traceback" not in err


def test_bad_file_exits_2_naming_the_line_before_talking_to_the_vehicle(peer, tmp_path, capsys):
    bad = tmp_path / "bad.waypoints"
    bad.write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.4\t8.5\t488\t1\n"
                   "1\t0\t6\t22\t0\t0\t0\t0\t147.4\t8.5\t5\t1\n")
    assert main(["--connect", peer.url, *FAST, str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}: line 3: latitude 147.4 deg is outside ±90" in err
    assert not peer.of_type("HEARTBEAT") and not peer.of_type("MISSION_COUNT")


def test_missing_vehicle_exits_1_with_a_clear_message(capsys):
    with LoopbackTestPeer(heartbeat_after_s=3600) as silent:
        assert main(["--connect", silent.url, "--heartbeat-timeout", "0.3", CIRCLE]) == 1
    assert "no HEARTBEAT from a vehicle" in capsys.readouterr().err


def test_clear_alone_empties_every_list(peer):
    peer.lists[0] = list(read_mission_file(CIRCLE).mission)
    assert main(["--connect", peer.url, *FAST, "--clear"]) == 0
    assert peer.lists == {0: [], 1: [], 2: []}
    assert {m.mission_type for m in peer.of_type("MISSION_CLEAR_ALL")} == {0, 1, 2}


def test_no_file_and_no_clear_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--connect", "udpout:127.0.0.1:9"])
    assert exc.value.code == 2 and "give a FILE" in capsys.readouterr().err


@pytest.mark.parametrize("tool", ["upload_mission", "params", "make_paper_missions",
                                  "make_seed_missions"])       # the last: the old name
def test_every_tool_has_help(tool):
    r = subprocess.run([sys.executable, "-m", f"gcs_scripts.{tool}", "--help"], cwd=REPO,
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 0 and f"gcs_scripts.{tool}" in r.stdout
    if not tool.startswith("make_"):
        assert "--connect URL" in r.stdout
