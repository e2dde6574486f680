"""Loop definitions: gains ↔ parameters, probe settings, search box, costs and report."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_scripts.tuning.cost import improvement_pct, lsq, response_cost
from gcs_scripts.tuning.loops import LOOPS, parse_loops, search_box
from gcs_scripts.tuning.report import comparison_rows
from gcs_scripts.tuning.zn import PidGains


def test_rate_loop_gains_use_the_overall_gain_only_when_needed():
    rr = LOOPS["rollrate"]
    params, notes = rr.to_params(PidGains(30.0, 20.0, 0.5))
    assert params == {"MC_ROLLRATE_P": 30.0, "MC_ROLLRATE_I": 20.0, "MC_ROLLRATE_D": 0.5,
                      "MC_ROLLRATE_K": 1.0} and notes == []
    params, notes = rr.to_params(PidGains(300.0, 600.0, 1.0))     # P max 200, I max 500
    assert params["MC_ROLLRATE_K"] == pytest.approx(1.5)          # 300/200 > 600/500 > 1
    assert params["MC_ROLLRATE_P"] == pytest.approx(200.0)
    assert params["MC_ROLLRATE_I"] == pytest.approx(400.0)
    assert rr.effective(params).as_tuple() == pytest.approx((300.0, 600.0, 1.0))
    params, notes = rr.to_params(PidGains(180.0, 6428.6, 1.26))   # I beyond 5 × 500
    assert params["MC_ROLLRATE_K"] == 5.0 and params["MC_ROLLRATE_I"] == 500.0
    assert len(notes) == 1 and "MC_ROLLRATE_I" in notes[0] and "clamped" in notes[0]


def test_probe_is_p_only():
    assert LOOPS["pitchrate"].probe_params(400.0) == {
        "MC_PITCHRATE_I": 0.0, "MC_PITCHRATE_D": 0.0, "MC_PITCHRATE_P": 200.0,
        "MC_PITCHRATE_K": 2.0}
    z = LOOPS["z"].probe_params(8.0)
    assert z == {"MPC_Z_VEL_I_ACC": 0.2, "MPC_Z_VEL_D_ACC": 0.0, "MPC_Z_VEL_P_ACC": 8.0}


def test_search_box_is_zn_times_03_to_2_clipped_to_the_parameters():
    rr = LOOPS["rollrate"]
    box = search_box(rr, PidGains(10.0, 4.0, 0.5))
    assert box == [("kp", pytest.approx(3.0), pytest.approx(20.0)),
                   ("ki", pytest.approx(1.2), pytest.approx(8.0)),
                   ("kd", pytest.approx(0.15), pytest.approx(1.0))]
    box = dict((k, (lo, hi)) for k, lo, hi in search_box(rr, PidGains(600.0, 2000.0, 0.0)))
    assert box["kp"] == pytest.approx((180.0, 1000.0))     # 5 × 200 is the most P can be
    assert box["ki"] == pytest.approx((600.0, 2500.0))     # 5 × 500
    assert "kd" not in box                                 # no D in this rule: fixed at 0
    z = dict((k, (lo, hi)) for k, lo, hi in search_box(LOOPS["z"], PidGains(4.0, 2.0, 0.1)))
    assert z["kp"] == pytest.approx((2.0, 8.0))            # MPC_Z_VEL_P_ACC ≥ 2
    with pytest.raises(ValueError):
        search_box(rr, PidGains(1.0), (1.0, 2.0))


def test_parse_loops():
    names = [loop.name for loop in parse_loops("rollrate, pitchrate,z")]
    assert names == ["rollrate", "pitchrate", "z"]
    with pytest.raises(ValueError, match="unknown"):
        parse_loops("rollrate,yawspin")
    with pytest.raises(ValueError, match="twice"):
        parse_loops("z,z")


def test_costs_by_hand():
    t = np.linspace(-1.0, 2.0, 301)
    y = np.where(t >= 0, 1.0, 0.0)                 # error 1 from the step at t = 0
    # ITAE = ∫0^2 t·1 dt = 2 (exact for the trapezoidal rule); least squares = ∫0^2 1 dt = 2
    assert response_cost(t, y, 0.0, 0.0, 2.0, "itae") == pytest.approx(2.0)
    assert response_cost(t, y, 0.0, 0.0, 2.0, "lsq") == pytest.approx(2.0)
    assert response_cost(t, 0.5 * y, 0.0, 0.0, 1.0, "itae") == pytest.approx(0.25)
    assert lsq([0, 1, 2], [0.5, 0.5, 0.5], 0.0) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="ends"):
        response_cost(t, y, 0.0, 0.0, 5.0)
    assert improvement_pct(2.0, 1.0) == 50.0 and improvement_pct(1.0, 1.5) == -50.0
    assert math.isnan(improvement_pct(0.0, 1.0))


def test_comparison_rows():
    rows = comparison_rows({"itae": 0.2, "peak_deviation": 0.1}, {"itae": 0.15,
                                                                  "peak_deviation": 0.12})
    assert rows[0] == ("ITAE", "0.2", "0.15", "+25.0 %")
    assert rows[2] == ("peak deviation", "0.1", "0.12", "-20.0 %")


def test_rate_doublet_score_by_hand():
    from gcs_scripts.tuning.sitl_flights import score_rate_doublet
    dt = 0.004
    t = np.round(np.arange(0.5, 2.4, dt), 6)
    sp = np.where(t >= 1.8, 0.0, np.where(t >= 1.4, -1.0, np.where(t >= 1.0, 1.0, 0.0)))
    lagged = np.interp(t - 0.1, t, sp, left=0.0)       # the vehicle follows 0.1 s late
    r = score_rate_doublet((t, lagged), (t, sp), 1.0, 0.3, "itae")
    # |e| = 1, 2, 1 for 0.1 s after the three steps: ITAE = (1 + 2 + 1)·0.1²/2 = 0.02,
    # least squares = (1 + 4 + 1)·0.1 = 0.6
    assert r["steps_at"] == pytest.approx([1.0, 1.4, 1.8])
    assert r["itae"] == pytest.approx(0.02, rel=0.05)
    assert r["lsq"] == pytest.approx(0.6, rel=0.05)
    assert r["cost"] == r["itae"] and r["overshoot_pct"] == 0.0
    assert r["rise_time_s"] == pytest.approx(0.1, abs=dt)
