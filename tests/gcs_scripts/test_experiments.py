"""gcs_scripts.experiments: the reduced (--quick) version of every paper's experiment flies real
SITL vehicles, and writes a report whose metrics are finite and physically plausible."""
from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import time

import pytest

pytestmark = [pytest.mark.integration, pytest.mark.slow]

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def run(*args, timeout_s=900):
    return subprocess.run([sys.executable, "-m", "gcs_scripts.experiments", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout_s)


NAMES = ("composite_pid", "quadrotor_model", "nmpc_vs_pid")
OLD_NAMES = ("seed000", "seed001", "seed002")          # still accepted by --only
TITLES = ("Research on Predictive-PID Composite Control for Quadrotor Drones",
          "Mechanical Modeling, Control and Simulation of a Quadrotor UAV",
          "Quadrotor Controllers")


def test_an_unknown_experiment_is_a_clear_error():
    r = run("--only", "seed999", timeout_s=60)
    assert r.returncode == 2
    assert "unknown experiment 'seed999'" in r.stderr
    assert all(name in r.stderr for name in NAMES), r.stderr


def test_the_old_names_are_aliases_of_the_new():
    from gcs_scripts.experiments.__main__ import ALIASES, EXPERIMENTS, build_parser
    assert list(EXPERIMENTS) == list(NAMES)
    assert ALIASES == dict(zip(OLD_NAMES, NAMES))
    help_text = " ".join(build_parser().format_help().split())
    for old, new in ALIASES.items():
        assert f"{old} ({new})" in help_text
    # on the command line an old name is known (only the other one is reported unknown) ...
    r = run("--only", "seed001", "--only", "seed999", timeout_s=60)
    assert r.returncode == 2
    assert "unknown experiment 'seed999';" in r.stderr and "'seed001'" not in r.stderr
    # ... and an old run's records (--reanalyse) are read under the new flight names
    from gcs_scripts.experiments.__main__ import _renamed_flights
    assert _renamed_flights({"seed000_pitch_pid": 1, "seed001": 2, "seed002_pid_noise": 3,
                             "nmpc_vs_pid_pid_quiet": 4}) == {
        "composite_pid_pitch_pid": 1, "quadrotor_model": 2, "nmpc_vs_pid_pid_noise": 3,
        "nmpc_vs_pid_pid_quiet": 4}


@pytest.mark.timeout(1200)
def test_quick_experiments_write_the_report_figures_and_finite_metrics(tmp_path):
    out = tmp_path / "exp"
    t0 = time.monotonic()
    r = run("--quick", "--jobs", "2", "--out", str(out), timeout_s=1100)
    wall_s = time.monotonic() - t0
    assert r.returncode == 0, r.stderr[-3000:]
    report = (out / "report.md").read_text()
    for title in TITLES:
        assert f"## {title} — " in report
    figures = re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", report)
    assert len(figures) >= 8
    for f in figures:
        assert (out / f).stat().st_size > 10_000, f        # a drawn figure, not an empty file
    metrics = json.loads((out / "metrics.json").read_text())
    assert not metrics["_run"]["failed"]
    # Every flight's log is whole: flights share CPUs here, and the log writer must not lose
    # seconds of them (it did while pinned flights starved it).
    for name, gap_s in metrics["_run"]["log_gap_s"].items():
        assert gap_s is not None and gap_s < 0.01, (name, gap_s)
    for paper in NAMES:
        values = metrics[paper]
        assert values, paper
        # settling times may be "not settled" (None) in a short record; everything else finite
        for name, v in values.items():
            if not name.endswith(("_level_s", "_recovery_s")):
                assert v is not None and math.isfinite(v), (paper, name, v)
    s0, s1, s2 = (metrics[n] for n in NAMES)
    # Each controller flies the vehicle's pitch to the 10° step and the 8° setpoint after it.
    for ctrl in ("cascade", "pid", "mpc", "composite"):
        assert s0[f"pitch_sitl_{ctrl}_final_deg"] == pytest.approx(10.0, abs=1.0), ctrl
        assert s0[f"pitch_sitl_{ctrl}_change_final_deg"] == pytest.approx(8.0, abs=1.0), ctrl
        assert s0[f"pitch_sitl_{ctrl}_rise_s"] < 1.0, ctrl
    # The paper's robustness column: the composite rejects the torque step better than PID alone,
    # whose slow I term leaves an offset (measured from the level held before the torque: the
    # truth's own offset from 10° is the EKF's attitude error, different in every flight).
    assert s0["pitch_sitl_composite_dist_left_deg"] < s0["pitch_sitl_pid_dist_left_deg"]
    # The predictive-PID paper in process: the composite does not overshoot more than PID alone.
    assert s0["C_composite_overshoot_pct"] <= s0["C_pid_overshoot_pct"] + 1.0
    # The quadrotor modelling paper: released from the stand at 0.2 rad, it climbs 1 m and levels
    # within seconds.
    assert s1["hover_time_to_1m_s"] < 5.0
    assert s1["hover_final_alt_m"] == pytest.approx(1.0, abs=0.5)
    for p in ("square", "cross", "lemniscate", "circle"):
        assert s1[f"{p}_cross_track_rms_m"] < 1.5, p
    # The NMPC chapter: the circle r = 5 m is tracked within a metre by both controllers.
    assert s2["pid_circle_rms_3d_m"] < 1.0
    assert s2["nmpc12_circle_rms_3d_m"] < 2.0
    # The kicked PID levels within its recorded recovery; within 6 s (measured ≈ 3 s) where
    # the kick was flown as scripted (≤ 1 s to reach its attitude, plus the script's latency):
    # the script streams on the wall clock, and a loaded host holding it back lengthens the
    # kick and so the way back.
    assert s2["pid_noise_kick_all_level_s"] is not None
    if s2["pid_noise_kick_all_held_s"] <= 1.5:
        assert s2["pid_noise_kick_all_level_s"] < 6, s2["pid_noise_kick_all_level_s"]
    print(f"quick experiments: {wall_s:.0f} s wall, "
          f"{metrics['_run']['sim_s']:.0f} s simulated in {metrics['_run']['flights']} flights")


def test_flight_logs_are_read_in_worker_processes_as_they_would_be_here(tmp_path):
    """``load_all`` with 2 jobs forks readers: every record gets what from_log gives in this
    process, and a file that is no flight log fails the load with its reason."""
    from quadsitl.flightlog.reader import LogReadError
    from gcs_scripts.experiments.runner import load_all
    from gcs_scripts.flight_data import from_log
    from gcs_scripts.flights import FlightRecord
    from tests.gcs_scripts.test_analyze import LogWriter

    paths = []
    for k in range(3):
        paths.append(str(tmp_path / f"f{k}.mcap"))
        w = LogWriter(paths[-1])
        for i in range(200):
            t = 0.004 * i
            w.tick(t, (k + t, 0.0, -1.0), (k + t, 0.1, -1.0), (k + 1.0, 0.0, -1.0))
        w.close()
    records = [FlightRecord(f"f{k}", None, [], 0.0, 0, log_path=p) for k, p in enumerate(paths)]
    load_all(records, jobs=2)
    for r, p in zip(records, paths):
        here = from_log(p)
        assert r.fd.duration_s == here.duration_s == pytest.approx(0.796)
        assert (r.fd.pos_ned_m.v == here.pos_ned_m.v).all()
        assert r.fd.pos_ned_m.v[0][0] == float(r.name[1:])       # each its own file
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file")
    with pytest.raises(LogReadError, match="not an MCAP file"):
        load_all([FlightRecord("a", None, [], 0.0, 0, log_path=paths[0]),
                  FlightRecord("b", None, [], 0.0, 0, log_path=str(bad))], jobs=2)
