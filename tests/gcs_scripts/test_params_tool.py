"""``python -m gcs_scripts.params`` against the real autopilot and simulator processes over
loopback UDP: get/set, save/load through a .params file, refused and unknown parameters."""
from __future__ import annotations

import subprocess
import sys

import pytest

from gcs_scripts.params import main
from quadsitl.launcher import VehicleSpec, vehicle_commands
from quadsitl.ports import instance_ports
from tests.conftest import REPO, Proc, free_instance

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def url():
    """One vehicle for the module: starting it costs more than all the parameter traffic."""
    i = free_instance()
    procs = [Proc(cmd) for cmd in vehicle_commands(VehicleSpec(i, speed="max", quiet=True))]
    yield f"udpout:127.0.0.1:{instance_ports(i).gcs}"
    for p in procs:
        p.stop()


def params(url, capsys, *args) -> tuple[int, str, str]:
    code = main(["--connect", url, "--heartbeat-timeout", "30", *args])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_set_then_get_takeoff_altitude(url, capsys):
    assert params(url, capsys, "set", "MIS_TAKEOFF_ALT", "7.5")[:2] == (0, "MIS_TAKEOFF_ALT\t7.5\n")
    assert params(url, capsys, "get", "MIS_TAKEOFF_ALT")[:2] == (0, "MIS_TAKEOFF_ALT\t7.5\n")


def test_saved_file_restores_a_changed_value(url, capsys, tmp_path):
    assert params(url, capsys, "set", "MIS_TAKEOFF_ALT", "3.25")[0] == 0
    saved = tmp_path / "vehicle.params"
    code, out, _ = params(url, capsys, "save", str(saved))
    assert code == 0 and out.startswith("saved ")
    lines = saved.read_text().splitlines()
    assert lines[0].startswith("# Onboard parameters for Vehicle ")
    sysid = url.rsplit(":", 1)[1]
    assert f"{int(sysid) - 18570 + 1}\t1\tMIS_TAKEOFF_ALT\t3.25\t9" in lines
    assert params(url, capsys, "set", "MIS_TAKEOFF_ALT", "12")[0] == 0
    code, out, _ = params(url, capsys, "load", str(saved))
    assert code == 0 and ": 1 changed," in out
    assert params(url, capsys, "get", "MIS_TAKEOFF_ALT")[1] == "MIS_TAKEOFF_ALT\t3.25\n"


def test_out_of_range_set_fails_and_leaves_the_value(url, capsys):
    assert params(url, capsys, "set", "MIS_TAKEOFF_ALT", "4")[0] == 0
    code, out, err = params(url, capsys, "set", "MIS_TAKEOFF_ALT", "500")
    assert code == 1 and out == ""
    assert "MIS_TAKEOFF_ALT: vehicle kept 4.0 instead of 500" in err
    assert "outside" in err                      # the vehicle's STATUSTEXT reason
    assert params(url, capsys, "get", "MIS_TAKEOFF_ALT")[1] == "MIS_TAKEOFF_ALT\t4.0\n"


def test_int32_parameters_use_bytewise_encoding(url, capsys):
    code, out, _ = params(url, capsys, "list")
    values = dict(line.split("\t") for line in out.splitlines())
    assert code == 0 and values["EKF2_NOAID_TOUT"] == "5000000"   # a float read would be ~7e-39
    assert params(url, capsys, "set", "EKF2_REQ_NSATS", "7")[1] == "EKF2_REQ_NSATS\t7\n"
    assert params(url, capsys, "get", "EKF2_REQ_NSATS")[1] == "EKF2_REQ_NSATS\t7\n"
    assert params(url, capsys, "set", "EKF2_REQ_NSATS", "6")[0] == 0
    code, _, err = params(url, capsys, "set", "EKF2_REQ_NSATS", "6.5")
    assert code == 1 and "INT32 needs a whole number" in err


def test_unknown_parameter_is_reported(url, capsys):
    # Both requests go unanswered by design; the vehicle's STATUSTEXT saying why must come
    # within them (it comes within milliseconds: 0.6 s each leaves a loaded host room).
    code, _, err = params(url, capsys, "--timeout", "0.6", "--retries", "1", "get", "NOPE_PARAM")
    assert code == 1 and "NOPE_PARAM: no PARAM_VALUE after 2 requests" in err
    assert "Unknown parameter NOPE_PARAM" in err


def test_loading_a_file_with_a_parameter_the_vehicle_lacks_names_the_line(url, capsys, tmp_path):
    f = tmp_path / "other.params"
    f.write_text("# Onboard parameters for Vehicle 1\n1\t1\tMIS_TAKEOFF_ALT\t2.5\t9\n"
                 "1\t1\tNOT_ON_VEHICLE\t1\t6\n")
    code, _, err = params(url, capsys, "load", str(f))
    assert code == 2 and f"{f}: line 3: the vehicle has no parameter NOT_ON_VEHICLE" in err


def test_runs_as_a_module(url):
    r = subprocess.run([sys.executable, "-m", "gcs_scripts.params", "--connect", url,
                        "get", "MPC_TKO_SPEED"], cwd=REPO, capture_output=True, text=True,
                       timeout=60)
    assert (r.returncode, r.stdout, r.stderr) == (0, "MPC_TKO_SPEED\t1.5\n", "")
