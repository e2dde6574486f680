"""gcs_scripts.campaign: campaign files, their expansion, the results table and real runs on
a Dask cluster (the local one, and an existing one reached with --scheduler)."""
from __future__ import annotations

import csv
import json
import math
import os
import time
import tomllib

import pytest

from gcs_scripts import campaign, campaign_config as cc, campaign_report as rep, \
    campaign_run as run
from gcs_scripts.mission_file import read_mission_file

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
HOP = os.path.join(REPO, "campaigns", "hop_4m.plan")
SQUARE = os.path.join(REPO, "mission_files", "quadrotor_model_square.plan")

GRID = f"""
[campaign]
name = "grid_test"
design = "grid"
seed = 5
repeats = 2
timeout_s = 60

[vehicle]
params = {{ MPC_XY_CRUISE = 3.0 }}
sim_params = {{ SIM_BAT_START = 90 }}

[factors]
mission = ["{HOP}", "{SQUARE}"]
controller = ["pid", "composite", "nmpc"]
wind_speed_mps = [0, 4]
wind_from_deg = [90]
noise_scale = [1, 2]
mass_error_pct = [0, 10]
inertia_error_pct = [0]
motor_fault = ["none", {{ motor = 3, efficiency = 0.8 }},
               {{ motor = 1, efficiency = 0.9, at_s = 4 }}]
[factors.params]
MPC_ACC_HOR = [2.0, 3.0]

[[runs]]
controller = "nmpc"
inject = "autopilot_refuses"
"""

MONTE_CARLO = f"""
[campaign]
design = "monte_carlo"
seed = 11
runs = 25

[factors]
mission = ["{HOP}"]
controller = ["pid", "nmpc"]
wind_speed_mps = {{ uniform = [0, 5] }}
mass_error_pct = {{ normal = [0, 10], clip = [-15, 15] }}
turbulence_mps = [0, 0.5]
[factors.sim_params]
SIM_GPS_NOISE = {{ uniform = [0.1, 0.5] }}
"""


def write(tmp_path, text: str, name: str = "c.toml") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


# ---- files ---------------------------------------------------------------------------------
def test_a_good_grid_file_loads_and_expands_to_every_combination_times_repeats(tmp_path):
    camp = cc.load_campaign(write(tmp_path, GRID))
    specs = cc.expand(camp)
    combos = 2 * 3 * 2 * 1 * 2 * 2 * 1 * 3 * 2
    assert len(specs) == 2 * combos + 1
    assert [s["id"] for s in specs[:3]] == ["r0000", "r0001", "r0002"]
    assert len({s["seed"] for s in specs}) == len(specs)          # a new noise seed every run
    # every combination appears once per repeat
    keys = [tuple(sorted(s["labels"].items())) for s in specs[:-1]]
    assert len(set(keys)) == combos and all(keys.count(k) == 2 for k in set(keys))
    last = specs[-1]
    assert last["inject"] == "autopilot_refuses" and last["controller"] == "nmpc"
    assert last["labels"]["params.MPC_ACC_HOR"] == "default"
    assert last["labels"]["wind_speed_mps"] == "0" and last["mission"] == HOP


def test_the_factors_become_the_runs_parameters(tmp_path):
    specs = cc.expand(cc.load_campaign(write(tmp_path, GRID)))
    s = next(x for x in specs if x["factors"]["wind_speed_mps"] == 4.0
             and x["factors"]["noise_scale"] == 2.0 and x["factors"]["mass_error_pct"] == 10.0
             and x["factors"]["motor_fault"] != "none" and x["factors"]["motor_fault"]["motor"] == 3
             and x["controller"] == "composite")
    sp = s["sim_params"]
    assert sp["SIM_WIND_E"] == pytest.approx(-4.0) and abs(sp["SIM_WIND_N"]) < 1e-9   # from east
    specs_ = cc.sim_param_specs()
    assert sp["SIM_GYR_NOISE"] == pytest.approx(2 * specs_["SIM_GYR_NOISE"].default)
    assert sp["SIM_GPS_NOISE"] == pytest.approx(2 * specs_["SIM_GPS_NOISE"].default)
    assert sp["SIM_MOT3_EFF"] == 0.8 and s["late_motor_fault"] is None
    assert sp["SIM_BAT_START"] == 90 and sp["SIM_TRUTH_RATE"] == cc.TRUTH_RATE_HZ
    assert s["qs_ctrl"] == 1 and s["params"]["MPC_XY_CRUISE"] == 3.0
    assert s["params"]["MPC_ACC_HOR"] in (2.0, 3.0)
    # the simulator flies a 10 % heavier airframe; the autopilot keeps the nominal model
    af = tomllib.loads(s["sim_airframe_text"])
    assert af["body"]["mass_kg"] == pytest.approx(1.65)
    assert af["body"]["inertia_xx_kgm2"] == pytest.approx(0.018)
    assert s["airframe"] == "quad_x_450"
    late = next(x for x in specs if x["labels"]["motor_fault"] == "M1=0.9@4s")
    assert late["late_motor_fault"] == {"motor": 1, "efficiency": 0.9, "at_s": 4.0}
    assert "SIM_MOT1_EFF" not in late["sim_params"]
    nominal = next(x for x in specs if x["factors"]["mass_error_pct"] == 0.0)
    assert nominal["sim_airframe_text"] is None
    assert read_mission_file(SQUARE).mission        # the texts travel with the spec
    with open(SQUARE) as f:
        square = f.read()
    assert any(x["mission_text"] == square for x in specs)


def test_monte_carlo_counts_and_is_reproducible_for_a_seed(tmp_path):
    path = write(tmp_path, MONTE_CARLO)
    a, b = cc.expand(cc.load_campaign(path)), cc.expand(cc.load_campaign(path))
    assert len(a) == 25
    assert [s["factors"] for s in a] == [s["factors"] for s in b]
    assert [s["seed"] for s in a] == [s["seed"] for s in b]
    winds = [s["factors"]["wind_speed_mps"] for s in a]
    assert all(0 <= w <= 5 for w in winds) and len(set(winds)) == 25
    assert all(-15 <= s["factors"]["mass_error_pct"] <= 15 for s in a)
    assert {s["controller"] for s in a} == {"pid", "nmpc"}
    assert all(0.1 <= s["sim_params"]["SIM_GPS_NOISE"] <= 0.5 for s in a)
    other = cc.expand(cc.load_campaign(write(tmp_path, MONTE_CARLO.replace("seed = 11",
                                                                           "seed = 12"))))
    assert [s["factors"] for s in other] != [s["factors"] for s in a]
    # run k does not depend on the run count
    fewer = cc.expand(cc.load_campaign(write(tmp_path, MONTE_CARLO.replace("runs = 25",
                                                                           "runs = 10"))))
    assert [s["factors"] for s in fewer] == [s["factors"] for s in a[:10]]


def test_the_example_campaigns_are_valid():
    for name, runs in (("example.toml", 48), ("monte_carlo.toml", 40)):
        assert len(cc.expand(cc.load_campaign(os.path.join(REPO, "campaigns", name)))) == runs


BAD = [
    ('[campaign]\ndesign = "grid"\n[factors]\nmission = ["M"]\n[extra]\n', "unknown key(s) extra"),
    ('[campaign]\ndesign = "grid"\ncolour = 1\n[factors]\nmission = ["M"]\n',
     "[campaign]: unknown key(s) colour"),
    ('[campaign]\n[factors]\nmission = ["M"]\n', "missing key design"),
    ('[campaign]\ndesign = "sweep"\n[factors]\nmission = ["M"]\n', "[campaign].design"),
    ('[campaign]\ndesign = "grid"\nruns = 3\n[factors]\nmission = ["M"]\n', "[campaign].runs"),
    ('[campaign]\ndesign = "monte_carlo"\n[factors]\nmission = ["M"]\n', "missing key runs"),
    ('[campaign]\ndesign = "monte_carlo"\nruns = 0\n[factors]\nmission = ["M"]\n',
     "[campaign].runs: 0 outside"),
    ('[campaign]\ndesign = "grid"\nspeed = -2\n[factors]\nmission = ["M"]\n',
     "[campaign].speed"),
    ('[campaign]\ndesign = "grid"\ninstances = 40\n[factors]\nmission = ["M"]\n',
     "[campaign].instances: 40 outside"),
    ('[campaign]\ndesign = "grid"\ntimeout_s = "long"\n[factors]\nmission = ["M"]\n',
     "[campaign].timeout_s: expected a finite number"),
    ('[campaign]\ndesign = "grid"\n[factors]\ncontroller = ["pid"]\n', "missing key mission"),
    ('[campaign]\ndesign = "grid"\n[factors]\nmission = ["nowhere.plan"]\n',
     "[factors].mission[0]: "),
    ('[campaign]\ndesign = "grid"\n[factors]\nmission = ["M"]\ncontroller = ["pid", "lqr"]\n',
     "[factors].controller[1]: expected one of pid, composite, nmpc"),
    ('[campaign]\ndesign = "grid"\n[factors]\nmission = ["M"]\nwind_speed_mps = []\n',
     "[factors].wind_speed_mps: expected a non-empty list"),
    ('[campaign]\ndesign = "grid"\n[factors]\nmission = ["M"]\nwind_speed = [1]\n',
     "[factors]: unknown key(s) wind_speed"),
    ('[campaign]\ndesign = "grid"\n[factors]\nmission = ["M"]\n'
     'wind_speed_mps = { uniform = [0, 3] }\n', "a grid takes a list of levels"),
    ('[campaign]\ndesign = "monte_carlo"\nruns = 2\n[factors]\nmission = ["M"]\n'
     'wind_speed_mps = { uniform = [3, 0] }\n', "[factors].wind_speed_mps.uniform: lo 3 > hi 0"),
    ('[campaign]\ndesign = "monte_carlo"\nruns = 2\n[factors]\nmission = ["M"]\n'
     'wind_speed_mps = { gauss = [3, 0] }\n', "[factors].wind_speed_mps: unknown key(s) gauss"),
    ('[campaign]\ndesign = "monte_carlo"\nruns = 2\n[factors]\nmission = ["M"]\n'
     'controller = { uniform = [0, 1] }\n', "only for numeric factors"),
    ('[campaign]\ndesign = "grid"\n[factors]\nmission = ["M"]\nwind_speed_mps = [-1]\n',
     "[factors].wind_speed_mps[0]: -1 outside"),
    ('[campaign]\ndesign = "grid"\n[factors]\nmission = ["M"]\nnoise_scale = [true]\n',
     "[factors].noise_scale[0]: expected a finite number"),
    ('[campaign]\ndesign = "grid"\n[factors]\nmission = ["M"]\nnoise_scale = [1, 150]\n',
     "[factors].noise_scale[1]: 150 outside"),
    ('[campaign]\ndesign = "grid"\n[factors]\nmission = ["M"]\n'
     'motor_fault = [{ motor = 5, efficiency = 0.5 }]\n', "[factors].motor_fault[0].motor: 5"),
    ('[campaign]\ndesign = "grid"\n[factors]\nmission = ["M"]\n'
     'motor_fault = [{ motor = 1, eff = 0.5 }]\n', "[factors].motor_fault[0]: unknown key(s) eff"),
    ('[campaign]\ndesign = "grid"\n[factors]\nmission = ["M"]\nmotor_fault = ["broken"]\n',
     "[factors].motor_fault[0]: expected \"none\""),
    ('[campaign]\ndesign = "grid"\n[vehicle]\nsim_params = { SIM_NOPE = 1 }\n'
     '[factors]\nmission = ["M"]\n', "[vehicle].sim_params.SIM_NOPE: unknown simulator parameter"),
    ('[campaign]\ndesign = "grid"\n[vehicle]\nsim_params = { SIM_MOT1_EFF = 2 }\n'
     '[factors]\nmission = ["M"]\n', "[vehicle].sim_params.SIM_MOT1_EFF: SIM_MOT1_EFF: 2"),
    ('[campaign]\ndesign = "grid"\n[vehicle]\nparams = { NO_SUCH_PARAM = 1 }\n'
     '[factors]\nmission = ["M"]\n', "[vehicle].params.NO_SUCH_PARAM: unknown autopilot parameter"),
    ('[campaign]\ndesign = "grid"\n[vehicle]\nparams = { MPC_XY_CRUISE = -5 }\n'
     '[factors]\nmission = ["M"]\n', "[vehicle].params.MPC_XY_CRUISE: MPC_XY_CRUISE: -5"),
    ('[campaign]\ndesign = "grid"\n[vehicle]\nparams = { QS_CTRL = 1 }\n'
     '[factors]\nmission = ["M"]\n', "QS_CTRL is set by the controller factor"),
    ('[campaign]\ndesign = "grid"\n[vehicle]\nairframe = "quad_x_999"\n'
     '[factors]\nmission = ["M"]\n', "[vehicle].airframe: unknown airframe"),
    ('[campaign]\ndesign = "grid"\n[factors]\nmission = ["M"]\n[factors.params]\n'
     'MPC_XY_CRUISE = [3, 1e6]\n', "[factors].params.MPC_XY_CRUISE[1]: MPC_XY_CRUISE"),
    ('[campaign]\ndesign = "grid"\n[factors]\nmission = ["M"]\n[factors.sim_params]\n'
     'SIM_WIND = [3]\n', "[factors].sim_params.SIM_WIND: unknown simulator parameter"),
    ('[campaign]\ndesign = "grid"\n[factors]\nmission = ["M"]\n[[runs]]\ninject = "segfault"\n',
     "[[runs]][0].inject: expected one of"),
    ('[campaign]\ndesign = "grid"\n[factors]\nmission = ["M"]\n[[runs]]\nwind = 3\n',
     "[[runs]][0]: unknown key(s) wind"),
    ('[campaign]\ndesign = "grid"\n[factors]\nmission = ["M"]\n[[runs]]\ncontroller = ["pid"]\n',
     "[[runs]][0].controller: expected one of"),
    ('[campaign\ndesign = "grid"\n', "not valid TOML"),
]


@pytest.mark.parametrize("text,error", BAD, ids=[e for _, e in BAD])
def test_a_bad_campaign_file_is_an_error_naming_the_key(tmp_path, text, error):
    path = write(tmp_path, text.replace('"M"', f'"{HOP}"'))
    with pytest.raises(cc.CampaignError) as exc:
        cc.load_campaign(path)
    assert error in str(exc.value)
    assert str(exc.value).startswith(path)


def test_the_command_line_says_what_is_wrong_and_runs_nothing(tmp_path, capsys):
    path = write(tmp_path, BAD[1][0].replace('"M"', f'"{HOP}"'))
    assert campaign.main([path, "--out", str(tmp_path / "out")]) == campaign.EXIT_BAD_INPUT
    assert "unknown key(s) colour" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
    assert campaign.main([write(tmp_path, MONTE_CARLO), "--dry-run"]) == 0
    assert "25 runs" in capsys.readouterr().out


# ---- the pieces of a run -------------------------------------------------------------------
def test_the_planned_path_and_cross_track_error_of_the_hop():
    path = run.plan_path_ned(read_mission_file(HOP))
    assert path[0] == (0.0, 0.0, 0.0)
    assert path[1] == (0.0, 0.0, -2.0)                                 # takeoff: straight up
    assert path[2][0] == pytest.approx(4.0, abs=0.02) and path[2][2] == -2.0
    assert path[3][0] == pytest.approx(4.0, abs=0.02) and path[3][2] == 0.0
    truth = [(0, 0.0, 0.0, 0.0), (1000, 0.0, 0.3, -1.0), (2000, 2.0, 0.0, -2.4),
             (3000, 4.0, 0.0, -1.0), (9000, 9.0, 9.0, 9.0)]
    intervals = run.mission_intervals([(500, "AUTO.LOITER"), (900, "AUTO.MISSION"),
                                       (3500, "AUTO.LOITER")], 4000)
    assert intervals == [(900, 3500)]
    x = run.cross_track(truth, path, intervals)
    assert x["xtrack_samples"] == 3
    assert x["max_xtrack_m"] == pytest.approx(0.4, abs=1e-6)
    assert x["rms_xtrack_m"] == pytest.approx(math.sqrt((0.09 + 0.16 + 0) / 3), abs=1e-3)
    assert run.cross_track(truth, path, [])["max_xtrack_m"] is None


def test_failsafes_are_picked_from_the_statustexts():
    texts = ["Armed", "Failsafe activated: battery low", "Failsafe: Return",
             "Failsafe activated: battery low", "Landing"]
    assert run.failsafes(texts) == ["Failsafe activated: battery low", "Failsafe: Return"]


def test_two_runs_on_one_machine_never_hold_the_same_instance():
    a = run.InstanceLock(150, 3, wait_s=0.0)
    b = run.InstanceLock(150, 3, wait_s=0.0)
    c = run.InstanceLock(150, 1, wait_s=0.0)
    with a as i, b as j:
        assert i != j
        with pytest.raises(run.SitlError, match="no free vehicle instance in 150..150"):
            c.acquire()
    with c as k:                                 # released: free again
        assert k == 150


def test_a_run_whose_code_raises_is_a_failed_record_not_an_exception(tmp_path):
    spec = cc.expand(cc.load_campaign(write(tmp_path, MONTE_CARLO)))[0]
    spec["inject"] = "worker_raises"
    rec = run.run_one(spec)
    assert rec["status"] == "failed" and "inject = worker_raises" in rec["reason"]
    assert "RuntimeError" in rec["detail"] and rec["wall_s"] >= 0


# ---- the results ---------------------------------------------------------------------------
def fake_record(k: int, ctrl: str, wind: float, ok: bool = True, **extra) -> dict:
    return {"id": f"r{k:04d}", "run": k, "status": "completed" if ok else "failed",
            "reason": "mission completed" if ok else "arming refused: x|y",
            "labels": {"controller": ctrl, "wind_speed_mps": f"{wind:g}", "mission": "hop"},
            "seed": k, "instance": 140, "wall_s": 5.0, "flight_wall_s": 2.0,
            "sim_flight_s": 14.0 + k if ok else None, "items": 3, "items_reached": 3 if ok else 0,
            "max_xtrack_m": 0.1 * (k + 1) if ok else None, "rms_xtrack_m": 0.05 * (k + 1) if ok
            else None, "td_speed_mps": 0.7 if ok else None, "td_max_mps": 0.7 if ok else None,
            "td_count": 1 if ok else None, "failsafes": [], "inject": None, **extra}


def test_the_table_and_the_summaries_per_factor():
    records = [fake_record(0, "pid", 0), fake_record(1, "pid", 4), fake_record(2, "nmpc", 0),
               fake_record(3, "nmpc", 4, ok=False),
               fake_record(4, "nmpc", 4, failsafes=["Failsafe activated: x"]),
               fake_record(5, "pid", 0, ok=False, inject="autopilot_refuses")]
    header, rows = rep.table_rows(list(reversed(records)))
    assert header[:5] == ["id", "status", "controller", "mission", "wind_speed_mps"]
    assert [r[0] for r in rows] == [f"r{k:04d}" for k in range(6)]
    assert rows[4][header.index("failsafes")] == "Failsafe activated: x"
    s = rep.summarise(records)
    assert (s["runs"], s["completed"], s["failed"], s["with_failsafe"], s["injected"]) == \
        (6, 4, 2, 1, 1)
    assert set(s["factors"]) == {"controller", "wind_speed_mps"}     # mission never varies
    by_ctrl = {lv["level"]: lv for lv in s["factors"]["controller"]}
    assert (by_ctrl["pid"]["runs"], by_ctrl["pid"]["completed"]) == (2, 2)   # injected: out
    assert (by_ctrl["nmpc"]["runs"], by_ctrl["nmpc"]["completed"]) == (3, 2)
    assert by_ctrl["nmpc"]["max_xtrack_m"]["max"] == pytest.approx(0.5)
    assert by_ctrl["nmpc"]["max_xtrack_m"]["mean"] == pytest.approx(0.4)
    assert by_ctrl["nmpc"]["with_failsafe"] == 1
    assert [lv["level"] for lv in s["factors"]["wind_speed_mps"]] == ["0", "4"]   # numeric order
    assert s["overall"]["td_speed_mps"]["n"] == 4


def test_many_numeric_levels_are_grouped_in_quartiles():
    records = [fake_record(k, "pid", k * 0.5) for k in range(20)]
    groups = rep.factor_groups(records, "wind_speed_mps")
    assert len(groups) == 4 and sum(len(m) for _, m in groups) == 20


def test_results_files_are_written(tmp_path):
    records = [fake_record(0, "pid", 0), fake_record(1, "nmpc", 4, ok=False)]
    paths = rep.write_results(str(tmp_path), "t", records, {"design": "grid"})
    with open(paths["csv"]) as f:
        rows = list(csv.DictReader(f))
    assert [r["status"] for r in rows] == ["completed", "failed"]
    assert rows[1]["reason"] == "arming refused: x|y"
    with open(paths["markdown"]) as f:
        md = f.read()
    assert "## By controller" in md and "arming refused: x\\|y" in md
    with open(paths["summary"]) as f:
        assert json.load(f)["failed"] == 1
    assert sorted(os.path.basename(p) for p in paths["plots"]) == \
        ["by_controller.png", "by_wind_speed_mps.png"]
    assert all(os.path.getsize(p) > 5000 for p in paths["plots"])


# ---- real campaigns -----------------------------------------------------------------------
def results(out_dir) -> list[dict]:
    with open(os.path.join(out_dir, "results.json")) as f:
        return json.load(f)


# Six flights: every level of every listed factor among them (seed 4; checked below), which
# is what the campaign machinery needs shown; each more flight of the hop only costs time.
LOCAL = f"""
[campaign]
name = "local_6"
design = "monte_carlo"
seed = 4
runs = 6
timeout_s = 120

[factors]
mission = ["{HOP}"]
controller = ["pid", "composite", "nmpc"]
wind_speed_mps = {{ uniform = [0, 4] }}
wind_from_deg = {{ uniform = [0, 360] }}
noise_scale = [1, 2]
mass_error_pct = {{ uniform = [-10, 15] }}
inertia_error_pct = [0, 10]
motor_fault = ["none", "none", {{ motor = 2, efficiency = 0.9, at_s = 4 }}]

[[runs]]
inject = "autopilot_refuses"

[[runs]]
inject = "worker_raises"

[[runs]]
inject = "worker_dies"
"""


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_campaign_on_the_local_cluster_flies_every_level_and_reports_the_injected_failures(
        tmp_path, capsys):
    out = tmp_path / "out"
    started = time.monotonic()
    code = campaign.main([write(tmp_path, LOCAL), "--out", str(out), "--workers", "2"])
    wall = time.monotonic() - started
    recs = results(out)
    assert code == campaign.EXIT_FAILED_RUNS
    assert len(recs) == 9
    designed = [r for r in recs if not r["inject"]]
    bad = [(r["id"], r["reason"]) for r in designed if r["status"] != "completed"]
    assert not bad
    levels = {k: {r["labels"][k] for r in designed}
              for k in ("controller", "noise_scale", "inertia_error_pct", "motor_fault")}
    assert levels == {"controller": {"pid", "composite", "nmpc"}, "noise_scale": {"1", "2"},
                      "inertia_error_pct": {"0", "10"}, "motor_fault": {"none", "M2=0.9@4s"}}
    for r in designed:
        assert r["items_reached"] == r["items"] == 3
        assert 0 <= r["max_xtrack_m"] < 3 and 0 <= r["rms_xtrack_m"] <= r["max_xtrack_m"]
        assert r["xtrack_samples"] > 50
        assert 0 < r["td_speed_mps"] < 3 and r["td_count"] >= 1
        assert 5 < r["sim_flight_s"] < 60                           # simulated: the hop
        assert 0 < r["flight_wall_s"] < r["wall_s"]                 # the flight is in the run
    refused = next(r for r in recs if r["inject"] == "autopilot_refuses")
    assert refused["status"] == "failed"
    assert "autopilot exited with 2" in refused["reason"] and "QS_CTRL: 99" in refused["reason"]
    raised = next(r for r in recs if r["inject"] == "worker_raises")
    assert raised["status"] == "failed" and "RuntimeError" in raised["reason"]
    died = next(r for r in recs if r["inject"] == "worker_dies")
    assert died["status"] == "failed" and "KilledWorker" in died["reason"]
    assert len({r["worker_pid"] for r in designed}) >= 2          # both workers flew
    # ... at the same time. A run leases the first free vehicle instance and holds it until
    # its processes are gone, so a second instance is used only while another run holds the
    # first: two instances in use is two runs at once, whatever the host's speed. (Runs kept
    # one after the other, e.g. by a shared lock, all fly on the first instance.)
    assert len({r["instance"] for r in designed}) >= 2, [r["instance"] for r in recs]
    with open(out / "results.csv") as f:
        assert len(list(csv.DictReader(f))) == 9
    md = (out / "report.md").read_text()
    assert "completed: 6, failed: 3" in md and "QS_CTRL: 99" in md
    for name in ("controller", "noise_scale", "motor_fault", "mass_error_pct"):
        assert (out / f"by_{name}.png").stat().st_size > 5000
    with capsys.disabled():
        print(f"\n[campaign] 9 runs (6 flights + 3 injected failures) in {wall:.1f} s wall, "
              f"on instances {sorted({r['instance'] for r in designed})}")


TINY = f"""
[campaign]
name = "tiny"
design = "grid"
timeout_s = 90

[factors]
mission = ["{HOP}"]
controller = ["pid"]

[[runs]]
inject = "simulator_dies"
"""


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.timeout(200)
def test_the_same_file_runs_on_an_existing_cluster_given_by_its_scheduler_address(tmp_path):
    from distributed import LocalCluster
    out = tmp_path / "out"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        code = campaign.main([write(tmp_path, TINY), "--out", str(out), "--scheduler", address,
                              "--no-progress"])
    recs = results(out)
    assert code == campaign.EXIT_FAILED_RUNS
    assert [r["status"] for r in recs] == ["completed", "failed"]
    assert recs[0]["items_reached"] == 3 and recs[0]["td_speed_mps"] > 0
    assert "the simulator exited" in recs[1]["reason"]
    assert address in (out / "report.md").read_text()
