"""``quadsitl fly``: a whole headless mission with its summary, and the checks that must fail
before anything is started. ``quadsitl run`` keeps its options."""
from __future__ import annotations

import json
import os
import socket

import pytest

from quadsitl.ports import instance_ports
from quadsitl_app.cli import build_parser
from tests.conftest import REPO, free_instance
from tests.launcher import quadsitl

SQUARE = os.path.join(REPO, "mission_files", "square.plan")
HOVER = os.path.join(REPO, "mission_files", "quadrotor_model_hover_1m.plan")


@pytest.mark.integration
@pytest.mark.slow
def test_square_mission_completes_and_writes_a_summary(tmp_path):
    report = tmp_path / "report"
    i = free_instance()
    code, out, err = quadsitl("fly", SQUARE, "--instance", str(i), "--report", str(report),
                              "--timeout", "240")
    assert code == 0, out + err
    assert "mission completed" in out and "Traceback" not in err
    s = json.loads((report / "summary.json").read_text(encoding="utf-8"))
    assert s["completed"] is True and s["exit_code"] == 0
    assert s["mission_file"] == SQUARE and s["items"] == 6
    assert s["settings"]["speed"] == "max" and s["settings"]["instance"] == i
    assert [r["seq"] for r in s["reached"]] == [0, 1, 2, 3, 4, 5]
    assert s["reached"][-1]["command"] == "MAV_CMD_NAV_LAND"
    # Every waypoint was reached within the vehicle's acceptance radius (NAV_ACC_RAD 2 m),
    # by its own estimate and by the simulator's truth (GPS error allowed for).
    for r in s["reached"]:
        assert r["estimate"]["distance_m"] < 2.5, r
        assert r["truth"]["distance_m"] < 4.0, r
    assert s["max_distance_at_reached_m"]["truth"] == max(
        r["truth"]["distance_m"] for r in s["reached"])
    assert 0 < s["flight_sim_duration_s"] <= s["sim_time_end_s"]
    assert s["wall_duration_s"] > 0 and s["flight_wall_duration_s"] > 0
    td = s["touchdown"]
    assert td["count"] >= 1 and 0 < td["max_speed_mps"] < 2.0
    final = s["final_position"]
    assert abs(final["estimate"]["rel_alt_m"]) < 0.5
    n, e, d = final["truth"]["ned_from_start_m"]
    assert abs(d) < 0.2 and (n * n + e * e) ** 0.5 < 3.0   # landed back at home (square)
    assert s["processes"] == {"autopilot": 0, "simulator": 0}
    assert (report / "autopilot.log").exists() and (report / "simulator.log").exists()
    # The flight log, its analysis and the plots people look at.
    logs = list((report / "logs").glob("*.mcap"))
    assert len(logs) == 1
    a = s["analysis"]
    assert a["truncated"] is False and a["duration_s"] > 20
    assert a["topics"]["/estimator/state"] > 20 * 250 * 0.9
    assert json.loads((report / "analysis.json").read_text(encoding="utf-8"))["name"] == a["name"]
    for png in ("path_3d", "position", "attitude", "motors", "estimator_error"):
        f = report / f"{png}.png"
        assert f.exists() and f.stat().st_size > 20_000, png
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_field_exits_2_naming_the_item_without_starting_anything(tmp_path):
    with open(HOVER, encoding="utf-8") as f:
        plan = json.load(f)
    plan["mission"]["items"][2]["frame"] = 99
    bad = tmp_path / "bad.plan"
    bad.write_text(json.dumps(plan), encoding="utf-8")
    report = tmp_path / "report"
    i = free_instance()
    # The instance's GCS port held by us: a vehicle cannot be started on it, and a start
    # attempt (even the port check before one) would be refused naming the port instead of
    # the file. Proves the order without a wall-clock bound (which a slow host stretches).
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", instance_ports(i).gcs))
        code, out, err = quadsitl("fly", str(bad), "--instance", str(i),
                                  "--report", str(report), timeout_s=120)
    assert code == 2
    assert f"quadsitl fly: error: {bad}: mission.items[2]: unsupported frame 99" in err
    assert "in use" not in err
    assert "Traceback" not in err and "started" not in out
    # Nothing was started: no process logs, no summary.
    assert not report.exists() or not list(report.iterdir())


def test_busy_instance_exits_2_naming_the_port(tmp_path):
    i = free_instance()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", instance_ports(i).gcs))
        code, out, err = quadsitl("fly", HOVER, "--instance", str(i), timeout_s=60)
    assert code == 2
    gcs = instance_ports(i).gcs
    assert f"instance {i}: UDP port {gcs} (GCS link) on 127.0.0.1 is in use" in err
    assert "started" not in out


@pytest.mark.parametrize("args,message", [
    (["--param", "MPC_XY_CRUISE"], "--param: expected NAME=VALUE"),
    (["--airframe", "no_such_frame"], "unknown airframe 'no_such_frame'"),
    (["--timeout", "0"], "--timeout must be > 0"),
    (["--home", "10,20,100"], "mission item 0 is 4295.8 km from the simulated home 10,20"),
])
def test_bad_options_exit_2_before_starting(args, message):
    code, out, err = quadsitl("fly", HOVER, "--instance", str(free_instance()), *args,
                              timeout_s=60)
    assert code == 2 and message in err and "started" not in out


def test_missing_file_and_bad_speed_are_clear_errors(tmp_path):
    code, _, err = quadsitl("fly", str(tmp_path / "nope.plan"), timeout_s=60)
    assert code == 2 and "nope.plan: cannot read" in err and "Traceback" not in err
    code, _, err = quadsitl("fly", HOVER, "--speed", "fast", timeout_s=60)
    assert code == 2 and "speed must be a positive number or 'max'" in err


def test_run_keeps_its_options_and_fly_defaults_to_max_speed():
    run = build_parser().parse_args(["run"])
    assert (run.speed, run.instance, run.count, run.storage_dir) == ("1", 0, 1, ".quadsitl")
    fly = build_parser().parse_args(["fly", "m.plan"])
    assert (fly.speed, fly.mission_file, fly.report, fly.storage_dir) == \
        ("max", "m.plan", None, None)
