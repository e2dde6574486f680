"""gcs_scripts.tune end to end on a fake vehicle (no SITL): ZN from the probes, the search,
the held-out flights, the .params file, the report and resuming from the state file."""
from __future__ import annotations

import json
import math
import os

import pytest

from gcs_scripts import tune
from gcs_scripts.param_file import read_params_file
from gcs_scripts.tuning.loops import LOOPS, bounds
from gcs_scripts.tuning.sitl_flights import FlightError

KU, TU = 400.0, 0.056


class FakeVehicle:
    """Probes: stable below Ku, growing above. Steps: ITAE a bowl with its minimum at
    effective (250, 300, 1.5), a little higher on the held-out seed."""

    def __init__(self):
        self.flights = []

    def probe(self, loop, gain, cond):
        self.flights.append(("probe", gain))
        grow = gain > KU
        return {"gain": gain, "params": loop.probe_params(gain),
                "kind": "growing" if grow else "decaying", "period_s": TU if grow else 2 * TU,
                "growth_rate_per_s": 5.0 if grow else -5.0,
                "ratio_per_period": 1.3 if grow else 0.7, "amplitude": 0.1, "half_cycles": 20}

    def relay(self, loop, cond):
        self.flights.append(("relay", loop.name))
        return {"method": "relay", "relay_amplitude": loop.relay.amplitude, "kind": self.relay_kind,
                "period_s": 0.13, "amplitude": 0.033, "half_cycles": 60,
                "ku": 4 * loop.relay.amplitude / (math.pi * 0.033), "t0": 20.0, "samples": 1000}

    relay_kind = "sustained"

    def step(self, loop, params, cond, cost="itae"):
        self.flights.append(("step", dict(params), cond["seed"]))
        kp, ki, kd = loop.effective(params).as_tuple()
        itae = 0.05 + ((kp - 250) / 250) ** 2 + ((ki - 300) / 3000) ** 2 + ((kd - 1.5) / 3) ** 2
        if cond["seed"] != 1:
            itae *= 1.1
        return {"cost": itae, "itae": itae, "lsq": itae / 10, "peak_deviation": itae / 2,
                "recovery_s": 1.0, "t0": 20.0, "samples": 626}


@pytest.fixture
def fake(monkeypatch):
    v = FakeVehicle()
    monkeypatch.setattr(tune, "probe_flight", v.probe)
    monkeypatch.setattr(tune, "step_flight", v.step)
    monkeypatch.setattr(tune, "rate_step_flight", v.step)
    monkeypatch.setattr(tune, "relay_flight", v.relay)
    return v


def _args(tmp_path, *extra):
    return ["--loops", "rollrate", "--out", str(tmp_path / "t.params"),
            "--state", str(tmp_path / "s.json"), "--seed", "1", *extra]


def test_de_quick_run_writes_params_and_report_and_a_rerun_flies_nothing(tmp_path, fake, capsys):
    assert tune.main(["--method", "de", "--quick", *_args(tmp_path)]) == 0
    first = len(fake.flights)
    probes = [f for f in fake.flights if f[0] == "probe"]
    assert [p[1] for p in probes] == [200.0, 400.0, 800.0]   # coarse: ×2 from 10 × 20
    searches = [f for f in fake.flights if f[0] == "step" and f[2] == 1]
    assert len(searches) == 5                         # the budget; ZN repeated: reused
    summary = json.loads((tmp_path / "t.json").read_text())
    L = summary["per_loop"]["rollrate"]
    assert L["zn"]["found"] and L["zn"]["ku"] == pytest.approx(math.sqrt(400 * 800))
    assert L["zn"]["tu"] == TU
    t, h = L["results"]["tune"], L["results"]["heldout"]
    assert t["tuned"]["itae"] <= t["ZN"]["itae"]
    assert math.isfinite(L["heldout_improvement_pct"])
    assert h["tuned"]["itae"] < h["ZN"]["itae"]
    entries = {e.name: e.value for e in read_params_file(tmp_path / "t.params")}
    assert set(entries) == {"MC_ROLLRATE_P", "MC_ROLLRATE_I", "MC_ROLLRATE_D", "MC_ROLLRATE_K"}
    for name, value in entries.items():
        lo, hi = bounds(name)
        assert lo <= value <= hi
    out = capsys.readouterr().out
    assert "Held-out flight" in out and "improvement tuned vs ZN" in out
    assert (tmp_path / "t.md").read_text().startswith("# Gain tuning: de on rollrate")

    assert tune.main(["--method", "de", "--quick", *_args(tmp_path)]) == 0
    assert len(fake.flights) == first                 # everything came from the state file
    again = json.loads((tmp_path / "t.json").read_text())
    assert again["flown"] == 0 and again["reused"] > 0
    assert again["per_loop"]["rollrate"]["gain_sets"] == L["gain_sets"]


def test_parallel_search_flights_each_hold_a_cpu_when_vehicles_outnumber_the_cores(
        tmp_path, fake, monkeypatch):
    """--workers W flies W vehicles at once; with more processes than cores each flight's
    pair runs pinned to a CPU no other flight holds (the campaign's CpuPin)."""
    cpus_seen = []
    real_step = fake.step

    def step(*args, **kwargs):
        cpus_seen.append(frozenset(os.sched_getaffinity(0)))
        return real_step(*args, **kwargs)

    monkeypatch.setattr(tune, "step_flight", step)
    monkeypatch.setattr(tune, "rate_step_flight", step)
    monkeypatch.setattr(tune, "pin_pairs", lambda count: count > 1)
    # The CPU lock files in a directory of this test's own: on a shared machine another
    # campaign, tune or experiment run holding the machine's CPU locks would leave none free.
    from gcs_scripts import campaign_run
    monkeypatch.setattr(campaign_run, "lock_dir", lambda: str(tmp_path))
    all_cpus = frozenset(os.sched_getaffinity(0))
    assert tune.main(["--method", "de", "--quick", "--workers", "2", *_args(tmp_path)]) == 0
    # The search's flights (ZN's gains among them) pinned, one CPU each; the held-out flights
    # after it, flown one at a time, and this process afterwards: every CPU again.
    pinned = cpus_seen.index(all_cpus)          # the first flight on every CPU
    if len(all_cpus) > 1:
        assert pinned >= 4 and all(len(c) == 1 for c in cpus_seen[:pinned]), cpus_seen
    assert all(c == all_cpus for c in cpus_seen[pinned:]), cpus_seen
    assert frozenset(os.sched_getaffinity(0)) == all_cpus


def test_an_interrupted_run_continues_where_it_stopped(tmp_path, fake, monkeypatch):
    real_step = fake.step
    calls = []

    def dying_step(*a, **k):
        calls.append(1)
        if len(calls) == 4:
            raise KeyboardInterrupt
        return real_step(*a, **k)
    monkeypatch.setattr(tune, "rate_step_flight", dying_step)
    assert tune.main(["--method", "de", "--quick", *_args(tmp_path)]) == 130
    kept = len(json.loads((tmp_path / "s.json").read_text())["evaluations"])
    assert kept == 3 + 3                                   # 3 probes, 3 search flights
    monkeypatch.setattr(tune, "rate_step_flight", real_step)
    n = len(fake.flights)
    assert tune.main(["--method", "de", "--quick", *_args(tmp_path)]) == 0
    assert not any(f[0] == "probe" for f in fake.flights[n:])   # the probes are not re-flown


def test_zn_method_writes_the_zn_gains(tmp_path, fake):
    assert tune.main(["--method", "zn", "--quick", *_args(tmp_path)]) == 0
    summary = json.loads((tmp_path / "t.json").read_text())
    zn = summary["per_loop"]["rollrate"]["zn"]
    entries = {e.name: e.value for e in read_params_file(tmp_path / "t.params")}
    assert entries == pytest.approx(zn["params"], rel=1e-6)
    assert "tuned" not in summary["per_loop"]["rollrate"]["gain_sets"]


def test_an_outer_loop_takes_ku_from_one_relay_flight_and_clamps_zn_to_the_bounds(tmp_path,
                                                                                  fake):
    assert tune.main(["--method", "zn", "--quick", *_args(tmp_path)[:1], "z",
                      *_args(tmp_path)[2:]]) == 0
    assert [f for f in fake.flights if f[0] in ("probe", "relay")] == [("relay", "z")]
    zn = json.loads((tmp_path / "t.json").read_text())["per_loop"]["z"]["zn"]
    assert zn["found"] and zn["method"] == "relay"
    assert zn["ku"] == pytest.approx(4 * 2.0 / (math.pi * 0.033)) and zn["tu"] == 0.13
    assert zn["gains"][0] == pytest.approx(0.6 * zn["ku"])   # the NMPC chapter's PID row
    assert zn["params"]["MPC_Z_VEL_P_ACC"] == bounds("MPC_Z_VEL_P_ACC")[1]  # clamped, and said
    assert any("MPC_Z_VEL_P_ACC" in n and "clamped" in n for n in zn["notes"])
    assert "relay feedback" in (tmp_path / "t.md").read_text()


def test_a_loop_without_a_limit_cycle_is_searched_around_its_defaults(tmp_path, fake):
    fake.relay_kind = "none"
    assert tune.main(["--method", "ga", "--quick", "--budget", "5",
                      *_args(tmp_path)[:1], "z", *_args(tmp_path)[2:]]) == 0
    L = json.loads((tmp_path / "t.json").read_text())["per_loop"]["z"]
    assert not L["zn"]["found"] and "no limit cycle" in L["zn"]["reason"]
    assert L["baseline_name"] == "default" and "tuned" in L["gain_sets"]
    assert "rand1bin" in L["search"]["optimiser"]


def test_a_rate_loop_that_never_oscillates_says_ku_is_beyond_its_bounds(tmp_path, fake,
                                                                         monkeypatch):
    def stable(loop, gain, cond):
        r = fake.probe(loop, 1.0, cond)
        return {**r, "gain": gain, "kind": "decaying"}
    monkeypatch.setattr(tune, "probe_flight", stable)
    assert tune.main(["--method", "zn", "--quick", *_args(tmp_path)]) == 0
    zn = json.loads((tmp_path / "t.json").read_text())["per_loop"]["rollrate"]["zn"]
    assert not zn["found"] and "Ku is beyond it" in zn["reason"]


def test_a_vehicle_that_does_not_start_aborts_without_recording(tmp_path, fake, monkeypatch,
                                                                capsys):
    tries = []

    def broken(loop, gain, cond):
        tries.append(gain)
        raise FlightError("autopilot exited with 1", setup=True)
    monkeypatch.setattr(tune, "probe_flight", broken)
    assert tune.main(["--method", "de", "--quick", *_args(tmp_path)]) == 1
    assert "did not start" in capsys.readouterr().err
    assert len(tries) == tune.SETUP_ATTEMPTS          # retried on fresh vehicles first
    assert json.loads((tmp_path / "s.json").read_text())["evaluations"] == [] \
        if (tmp_path / "s.json").exists() else True


def test_bad_options_exit_2(tmp_path, fake, capsys):
    assert tune.main(["--method", "de", "--loops", "nope", "--out",
                      str(tmp_path / "x.params")]) == 2
    assert tune.main(["--method", "de", *_args(tmp_path, "--box", "1.5,2")]) == 2
    assert "box" in capsys.readouterr().err
    assert LOOPS["rollrate"].name == "rollrate"
