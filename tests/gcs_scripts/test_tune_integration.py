"""``python -m gcs_scripts.tune --quick`` end to end on real SITL flights: ZN from real probes,
a short differential-evolution search, the held-out flight, the .params file loaded onto a
vehicle with ``gcs_scripts.params load``, and a rerun that flies nothing."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time

import pytest

from gcs_scripts import param_client, params
from gcs_scripts.param_file import read_params_file
from gcs_scripts.sitl import SitlVehicle
from gcs_scripts.tuning.loops import bounds
from quadsitl.ports import instance_ports

pytestmark = [pytest.mark.integration, pytest.mark.slow]
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _tune(tmp_path) -> tuple[subprocess.CompletedProcess, float]:
    cmd = [sys.executable, "-m", "gcs_scripts.tune", "--method", "de", "--loops", "rollrate",
           "--quick", "--seed", "1", "--out", str(tmp_path / "t.params"),
           "--state", str(tmp_path / "state.json")]
    start = time.monotonic()
    # A cap for a hung run, not a speed claim (the wall time is only printed): on a heavily
    # loaded host (load average 13 on 2 cores) this test, two tunes and a vehicle, took 167 s.
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    return p, time.monotonic() - start


@pytest.mark.timeout(900)
def test_quick_tuning_run_writes_loadable_params_beats_zn_where_tuned_and_resumes(tmp_path):
    p, wall = _tune(tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    summary = json.loads((tmp_path / "t.json").read_text())
    L = summary["per_loop"]["rollrate"]
    zn = L["zn"]
    assert zn["found"], zn
    assert 100 < zn["ku"] < 1000 and 0.02 < zn["tu"] < 0.2
    tune_res, held = L["results"]["tune"], L["results"]["heldout"]
    assert tune_res["tuned"]["itae"] <= tune_res["ZN"]["itae"]       # on the tuning flight
    assert math.isfinite(held["ZN"]["itae"]) and math.isfinite(held["tuned"]["itae"])
    assert math.isfinite(L["heldout_improvement_pct"])
    print(f"\nquick tune: {wall:.0f} s wall, Ku {zn['ku']:.1f} Tu {zn['tu']:.4f} s; ITAE ZN "
          f"{tune_res['ZN']['itae']:.5f} → tuned {tune_res['tuned']['itae']:.5f} "
          f"({L['tune_improvement_pct']:+.1f} %); held-out {held['ZN']['itae']:.5f} → "
          f"{held['tuned']['itae']:.5f} ({L['heldout_improvement_pct']:+.1f} %)")
    assert "Held-out flight" in (tmp_path / "t.md").read_text()

    entries = read_params_file(tmp_path / "t.params")
    names = {e.name for e in entries}
    assert names == {"MC_ROLLRATE_P", "MC_ROLLRATE_I", "MC_ROLLRATE_D", "MC_ROLLRATE_K"}
    for e in entries:
        lo, hi = bounds(e.name)
        assert lo <= e.value <= hi
    with SitlVehicle() as v:                                  # the file loads onto a vehicle
        url = f"udpout:127.0.0.1:{instance_ports(v.instance).gcs}"
        assert params.main(["--connect", url, "load", str(tmp_path / "t.params")]) == 0
        v.link.drain()               # PARAM_VALUEs the vehicle broadcast during the load
        for e in entries:
            assert param_client.read(v.link, e.name).value == pytest.approx(e.value, rel=1e-6)

    flown = len(json.loads((tmp_path / "state.json").read_text())["evaluations"])
    again, wall2 = _tune(tmp_path)                            # the rerun flies nothing
    assert again.returncode == 0, again.stderr[-3000:]
    assert "0 flights flown" in again.stdout
    assert len(json.loads((tmp_path / "state.json").read_text())["evaluations"]) == flown
    assert json.loads((tmp_path / "t.json").read_text())["per_loop"]["rollrate"][
        "gain_sets"] == L["gain_sets"]
    print(f"rerun from the state file: {wall2:.1f} s wall, {flown} flights reused")


@pytest.mark.timeout(240)
def test_relay_flights_find_the_outer_loops_ultimate_gains_beyond_their_bounds():
    # In process (tests/autopilot/control/test_relay.py) the roll relay's Ku is where P makes
    # the loop unstable; here the same probe on the real SITL vehicle, through the EKF.
    from gcs_scripts import tune
    from gcs_scripts.tuning.loops import LOOPS
    from gcs_scripts.tuning.sitl_flights import relay_flight
    cond, _ = tune.conditions(1)
    roll = relay_flight(LOOPS["roll"], cond)
    assert roll["kind"] == "sustained"
    assert 15.0 < roll["ku"] < 45.0 and 0.2 < roll["period_s"] < 0.5
    assert roll["ku"] > bounds("MC_ROLL_P")[1]
    z = relay_flight(LOOPS["z"], cond)
    assert z["kind"] == "sustained" and 0.05 < z["period_s"] < 0.3
    assert z["ku"] > bounds("MPC_Z_VEL_P_ACC")[1]
    print(f"\nrelay: roll Ku {roll['ku']:.1f} Tu {roll['period_s']:.3f} s; "
          f"z Ku {z['ku']:.1f} Tu {z['period_s']:.3f} s")
