"""quadsitl.launcher: the vehicle's two command lines, free instances, a real start and stop,
and that nobody else writes those command lines."""
from __future__ import annotations

import ast
import os
import socket
import sys
import time

import pytest
from pymavlink import mavutil

from quadsitl.launcher import (VehicleSpec, autopilot_command, free_instance, pin_prefix,
                               process_name, python_args, release_instance, simulator_command,
                               start_vehicle, stop_vehicle, vehicle_commands)
from quadsitl.ports import held_instances, instance_ports
from tests.conftest import REPO
from tests.conftest import free_instance as a_test_instance

PY = sys.executable
# Away from the tests' vehicles (20..59), tests/quadsitl/test_ports.py's (240..243), the
# experiments' (100…), campaigns' (140…) and the bench's (200…).
BLOCK = range(250, 254)


def test_a_bare_spec_gives_the_instance_only():
    ap, sim = vehicle_commands(VehicleSpec(7))
    assert ap == [PY, "-m", "autopilot", "--instance", "7"]
    assert sim == [PY, "-m", "simulator", "--instance", "7"]


def test_every_option_lands_where_the_launchers_had_it():
    spec = VehicleSpec(instance=3, airframe="quad_x_250", speed="max", seed=5,
                       home=(47.0, 8.5, 400), wind="1,2,0", sim_params={"SIM_BAT_START": 80},
                       controller=2, params={"MPC_XY_CRUISE": 3.0}, storage_dir="/s",
                       log_dir="/l", foxglove_port=8766, quiet=True, ap_args=("--log-queue", "9"),
                       sim_args=("--duration", "0"))
    assert autopilot_command(spec) == [
        PY, "-m", "autopilot", "--instance", "3", "--airframe", "quad_x_250",
        "--storage-dir", "/s", "--quiet", "--param", "QS_CTRL=2",
        "--param", "MPC_XY_CRUISE=3.0", "--log-dir", "/l", "--foxglove-port", "8766",
        "--log-queue", "9"]
    assert simulator_command(spec) == [
        PY, "-m", "simulator", "--instance", "3", "--speed", "max", "--airframe", "quad_x_250",
        "--seed", "5", "--quiet", "--home", "47.0,8.5,400.0", "--wind", "1,2,0",
        "--param", "SIM_BAT_START=80", "--duration", "0"]
    assert spec.ports == (4563, 14583, 14603, 18573) and spec.sysid == 4
    assert spec.ports.gcs == 18573 and spec.ports.control == 14603


def test_params_as_text_keep_their_order_and_the_simulator_may_fly_another_airframe():
    spec = VehicleSpec(0, airframe="a.toml", sim_airframe="b.toml", speed=2.5, wind=(1, 0, 0),
                       params=["B=2", "A=1"])
    ap, sim = vehicle_commands(spec)
    assert ap == [PY, "-m", "autopilot", "--instance", "0", "--airframe", "a.toml",
                  "--param", "B=2", "--param", "A=1"]
    assert sim == [PY, "-m", "simulator", "--instance", "0", "--speed", "2.5",
                   "--airframe", "b.toml", "--wind", "1.0,0.0,0.0"]


def test_cores_put_both_processes_under_taskset_from_their_start():
    ap, sim = vehicle_commands(VehicleSpec(41, quiet=True, cores={1, 0}))
    assert ap == ["taskset", "-c", "0,1", PY, "-m", "autopilot", "--instance", "41", "--quiet"]
    assert sim == ["taskset", "-c", "0,1", PY, "-m", "simulator", "--instance", "41", "--quiet"]
    assert pin_prefix(None) == [] and pin_prefix([3]) == ["taskset", "-c", "3"]
    assert python_args(ap) == ["-m", "autopilot", "--instance", "41", "--quiet"]
    assert process_name(ap) == "autopilot" and process_name(sim) == "simulator"


@pytest.fixture
def leases():
    yield
    for i in held_instances():
        release_instance(i)


def test_free_instance_skips_taken_ports_leases_and_the_taken_set(leases):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", instance_ports(BLOCK[0]).gcs))    # somebody's GCS link
        assert free_instance(BLOCK) == BLOCK[1]                 # leased to us now
        assert free_instance(BLOCK) == BLOCK[2]                 # so not given twice
        assert free_instance(BLOCK, taken={BLOCK[3]}) is None   # the rest are taken
        release_instance(BLOCK[2])
        assert free_instance(BLOCK, start_at=BLOCK[3]) == BLOCK[3]    # round from start_at
        assert free_instance(BLOCK, start_at=BLOCK[3]) == BLOCK[2]    # and round the end
        t0 = time.monotonic()
        assert free_instance(BLOCK, wait_s=0.3, retry_s=0.05) is None
        assert time.monotonic() - t0 >= 0.3                    # it asked again meanwhile


@pytest.mark.integration
def test_a_started_vehicle_answers_a_heartbeat_and_stops_cleanly(tmp_path):
    spec = VehicleSpec(a_test_instance(), speed="max", quiet=True,
                       storage_dir=str(tmp_path / "state"))
    with open(tmp_path / "out.txt", "w") as out:
        procs = start_vehicle(spec, out, out, cwd=REPO)
        try:
            assert [process_name(p.args) for p in procs] == ["autopilot", "simulator"]
            gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{spec.ports.gcs}",
                                             source_system=255, source_component=190)
            try:
                hb, deadline = None, time.monotonic() + 120
                while hb is None and time.monotonic() < deadline:
                    assert all(p.poll() is None for p in procs), (tmp_path / "out.txt").read_text()
                    gcs.mav.heartbeat_send(6, 8, 0, 0, 0)     # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID
                    hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
                assert hb is not None and hb.get_srcSystem() == spec.sysid
            finally:
                gcs.close()
        finally:
            codes = stop_vehicle(procs)
    assert codes == [0, 0], (tmp_path / "out.txt").read_text()


# ---- nobody else writes the command lines ---------------------------------------------------
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SKIP_DIRS = {".venv", "build", "dist", ".git", "campaigns", "mission_files", "__pycache__"}
ALLOWED = {"quadsitl/launcher.py", "quadsitl/ports.py", "tests/quadsitl/test_launcher.py",
           "tests/quadsitl/test_ports.py"}


def _sources():
    for d, dirs, files in os.walk(ROOT):
        dirs[:] = [x for x in dirs if x not in SKIP_DIRS and not x.startswith(".")]
        for f in files:
            if f.endswith(".py"):
                path = os.path.join(d, f)
                rel = os.path.relpath(path, ROOT).replace(os.sep, "/")
                if rel not in ALLOWED:
                    yield rel, path


def _module_runs(tree) -> list[int]:
    """Lines of a ``"-m", "autopilot"`` / ``"-m", "simulator"`` pair in a list, tuple or call."""
    hits = []
    for node in ast.walk(tree):
        items = node.elts if isinstance(node, (ast.List, ast.Tuple)) else \
            node.args if isinstance(node, ast.Call) else None
        if not items:
            continue
        for a, b in zip(items, items[1:]):
            if isinstance(a, ast.Constant) and a.value == "-m" and isinstance(b, ast.Constant) \
                    and b.value in ("autopilot", "simulator"):
                hits.append(a.lineno)
    return hits


def test_the_check_finds_a_hand_written_command_line():
    tree = ast.parse('p = Popen([sys.executable, "-m", "autopilot", "--instance", "0"])\n'
                     'spawn("-m", "simulator")\n')
    assert sorted(_module_runs(tree)) == [1, 2]


def test_no_module_outside_the_launcher_writes_a_vehicle_command_line():
    found = []
    for rel, path in _sources():
        with open(path, encoding="utf-8") as f:
            found += [f"{rel}:{line}" for line in _module_runs(ast.parse(f.read(), rel))]
    assert found == [], "build these with quadsitl.launcher: " + ", ".join(found)
