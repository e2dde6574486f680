"""Ziegler–Nichols formulas (the NMPC chapter's table) and the ultimate-gain bracketing, by hand."""
from __future__ import annotations

import math

import pytest

from gcs_scripts.tuning.oscillation import DECAYING, GROWING, NONE, SUSTAINED, Oscillation
from gcs_scripts.tuning.zn import PidGains, UltimateGainSearch, zn_gains


def test_zn_table_for_ku_2_tu_half_a_second():
    # PID: Kp = 0.6·2 = 1.2, Ti = 0.25 → Ki = 1.2/0.25 = 4.8, Td = 0.0625 → Kd = 0.075
    assert zn_gains(2.0, 0.5, "pid").as_tuple() == pytest.approx((1.2, 4.8, 0.075))
    assert zn_gains(2.0, 0.5, "p").as_tuple() == pytest.approx((1.0, 0.0, 0.0))
    # PI: Kp = 0.9, Ti = 0.5/1.2 → Ki = 0.9·1.2/0.5 = 2.16 (= 0.54·Ku/Tu)
    assert zn_gains(2.0, 0.5, "pi").as_tuple() == pytest.approx((0.9, 2.16, 0.0))
    # PD: Kp = 1.6, Td = 0.0625 → Kd = 0.1 (= 0.1·Ku·Tu)
    assert zn_gains(2.0, 0.5, "pd").as_tuple() == pytest.approx((1.6, 0.0, 0.1))


def test_zn_refuses_bad_input():
    with pytest.raises(ValueError):
        zn_gains(0.0, 0.5)
    with pytest.raises(ValueError):
        zn_gains(2.0, math.nan)
    with pytest.raises(ValueError, match="rule"):
        zn_gains(2.0, 0.5, "pidd")


def _osc(kind: str, period: float = 0.05) -> Oscillation:
    ratio = {DECAYING: 0.6, GROWING: 1.5, SUSTAINED: 1.0, NONE: math.nan}[kind]
    return Oscillation(kind, period if kind != NONE else math.nan,
                       math.log(ratio) / period if kind != NONE else math.nan, ratio, 0.1, 10)


def _plant(ku: float):
    """A loop that rings below Ku, is sustained within 1 % of it and grows above."""
    def classify(gain):
        if abs(gain / ku - 1) < 0.01:
            return _osc(SUSTAINED, 0.05)
        return _osc(GROWING if gain > ku else (NONE if gain < ku / 8 else DECAYING),
                    0.05 if gain > ku else 0.1)
    return classify


def _run(search: UltimateGainSearch, plant) -> list[float]:
    flown = []
    while (g := search.next_gain()) is not None:
        flown.append(g)
        search.record(g, plant(g))
    return flown


def test_bracketing_doubles_then_bisects_geometrically():
    s = UltimateGainSearch(start=20, max_gain=1000, factor=2, rel_tol=0.1)
    flown = _run(s, _plant(300))
    assert flown[:5] == [20, 40, 80, 160, 320]          # ×2 until the first unstable probe
    assert flown[5] == pytest.approx(math.sqrt(160 * 320))   # 226.3, stable
    assert flown[6] == pytest.approx(math.sqrt(226.274 * 320), rel=1e-4)   # 269.1, stable
    r = s.result()
    assert r.found and r.bracket[0] < 300 < r.bracket[1]
    assert r.bracket[1] / r.bracket[0] <= 1.1
    assert r.ku == pytest.approx(math.sqrt(r.bracket[0] * r.bracket[1]))
    assert r.tu == 0.05                                   # the unstable probe's period
    assert r.probes == len(flown) <= 12


def test_a_sustained_probe_ends_the_search_at_that_gain():
    s = UltimateGainSearch(start=75, max_gain=1000, factor=2, rel_tol=0.01)
    flown = _run(s, _plant(300))
    assert flown == [75, 150, 300]
    assert s.result().ku == 300 and s.result().tu == 0.05


def test_a_stable_loop_up_to_the_parameter_maximum_is_reported_not_guessed():
    s = UltimateGainSearch(start=20, max_gain=100, factor=2)
    flown = _run(s, _plant(300))
    assert flown == [20, 40, 80, 100]                     # the maximum is tried last
    r = s.result()
    assert not r.found and math.isnan(r.ku) and "maximum is 100" in r.reason


def test_unstable_from_the_start_goes_down():
    s = UltimateGainSearch(start=800, max_gain=1000, factor=2, rel_tol=0.3)
    flown = _run(s, _plant(300))
    assert flown[:3] == [800, 400, 200]
    assert s.result().found and 200 <= s.result().ku <= 400


def test_max_probes_bounds_the_flights():
    s = UltimateGainSearch(start=20, max_gain=1000, factor=2, rel_tol=1e-6, max_probes=7)
    assert len(_run(s, _plant(300))) == 7
    assert s.result().found


def test_pid_gains_tuple():
    assert PidGains(1.0).as_tuple() == (1.0, 0.0, 0.0)
