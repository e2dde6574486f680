"""The ground-station link through the impairment proxy (tests/lossy_proxy.py): 30 % loss
each way with duplication, reordering, delay and jitter; and outages of the radio link.

The clients are the operator tools' own (gcs_scripts.mission_client, gcs_scripts.param_client)
with more retries than their defaults, as a ground station on a bad radio would use. What came
through is checked against a clean link to the same vehicle. The outage test flies: a short
outage is ridden out, a long one trips COM_DL_LOSS_T → NAV_DLL_ACT (Hold here; the full return
and landing on link loss is tests/autopilot/test_failsafes_in_flight.py's).
"""
from __future__ import annotations

import threading
import time

import pytest

from quadsitl.modes import FlightMode
from gcs_scripts import mission_client, param_client
from gcs_scripts.link import connect
from quadsitl.mission_item import MISSION_TYPE_FENCE, MissionItem
from quadsitl.ports import instance_ports
from tests.lossy_proxy import LossyProxy
from tests.reliability_links.pair import (LAT0, LON0, connect_autopilot, item_keys,
                                          start_pair, survey)
from tests.stack import MAV

pytestmark = [pytest.mark.integration, pytest.mark.slow]
BAD_RADIO = dict(drop=0.3, duplicate=0.1, reorder=0.1, delay_s=0.003, jitter_s=0.004)
RETRY = dict(timeout_s=0.15, retries=40)


def fence() -> list[MissionItem]:
    d = 2000
    return [MissionItem(k, MAV.MAV_FRAME_GLOBAL_INT, MAV.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                        param1=4, x=LAT0 + dn, y=LON0 + de, mission_type=MISSION_TYPE_FENCE)
            for k, (dn, de) in enumerate(((-d, -d), (-d, d), (d, d), (d, -d)))]


def impaired(instance: int, proxy: LossyProxy):
    return connect(f"udpout:127.0.0.1:{proxy.port}", timeout_s=30.0,
                   target_system=1 + instance, source_component=191)


def assert_really_impaired(proxy: LossyProxy) -> None:
    """The link was that bad: each direction with enough traffic to tell lost close to 30 %
    and had duplicates and swaps; a quiet one lost some."""
    for st in (proxy.stats.up, proxy.stats.down):
        if st.received >= 200:
            assert 0.2 < st.drop_rate < 0.4 and st.duplicated > 5 and st.reordered > 5, st
        else:
            assert st.dropped > 0, st


def test_60_item_mission_and_a_fence_cross_a_30_percent_loss_link_intact(spawn):
    i, proc, clean = connect_autopilot(spawn)
    with LossyProxy(("127.0.0.1", instance_ports(i).gcs), seed=31, **BAD_RADIO) as proxy:
        bad = impaired(i, proxy)
        try:
            plan = survey(60, seed=3)
            mission_client.upload(bad, plan, **RETRY)
            mission_client.upload(bad, fence(), MISSION_TYPE_FENCE, **RETRY)
            assert item_keys(mission_client.download(bad, **RETRY)) == item_keys(plan)
            assert item_keys(mission_client.download(clean)) == item_keys(plan)
            assert item_keys(mission_client.download(clean, MISSION_TYPE_FENCE)) == \
                item_keys(fence())
        finally:
            bad.close()
            clean.close()
        assert_really_impaired(proxy)
    assert proc.popen.poll() is None


def test_the_full_parameter_list_and_sets_cross_a_30_percent_loss_link_intact(spawn):
    i, proc, clean = connect_autopilot(spawn)
    with LossyProxy(("127.0.0.1", instance_ports(i).gcs), seed=32, **BAD_RADIO) as proxy:
        bad = impaired(i, proxy)
        try:
            through = param_client.list_all(bad, **RETRY)
            direct = param_client.list_all(clean)
            assert len(direct) > 100
            assert [(p.name, p.param_type, p.value, p.index) for p in through] == \
                [(p.name, p.param_type, p.value, p.index) for p in direct]
            # Answers to the list's re-requests still in flight (held, duplicated, delayed)
            # would pass for the echo of a set: param_client.set_value drains only what has
            # arrived. Let the link go quiet first.
            time.sleep(0.3)
            bad.drain()
            changes = {"MPC_XY_CRUISE": 6.5, "NAV_ACC_RAD": 1.25, "MIS_TAKEOFF_ALT": 7.0,
                       "COM_DL_LOSS_T": 12.0, "NAV_DLL_ACT": 2}
            for name, value in changes.items():
                param_client.set_value(bad, name, value, **RETRY)
            clean.drain()   # the vehicle answered the list on every link: those are old
            for name, value in changes.items():
                assert param_client.read(clean, name).value == value, name
        finally:
            bad.close()
            clean.close()
        assert_really_impaired(proxy)
    assert proc.popen.poll() is None


class RadioGcs:
    """The operator's ground station on the impaired link: heartbeats at 1 Hz from a thread
    and reads everything, counting the vehicle's heartbeats."""

    def __init__(self, url: str, sysid: int):
        self.link = connect(url, timeout_s=30.0, target_system=sysid, source_component=191)
        self.heartbeats = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            m = self.link.recv("HEARTBEAT", 0.05)
            self.heartbeats += m is not None

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.link.close()


LOSS_T_S = 10.0   # COM_DL_LOSS_T: the 3 s outage (and the second or two until a heartbeat
                 # gets through after it) stays several seconds short of it


def test_hover_rides_out_a_3_s_outage_and_a_long_one_trips_the_link_loss_failsafe(spawn):
    # The outages and the loss timer run on wall time (link timers; the timer counts in the
    # slower of the wall and the simulated clock); at a bounded speed they are a bounded
    # stretch of flight. At max speed a fast host (40×) hovered seven simulated minutes
    # through them, long enough for the height estimate to drift a metre.
    pair = start_pair(spawn, ap_args=("--param", "NAV_DLL_ACT=1",
                                      "--param", f"COM_DL_LOSS_T={LOSS_T_S:g}"), speed="4")
    v = pair.vehicle
    # The test watches on a clean link that is no ground station (no GCS heartbeat of its own:
    # a companion computer's); the operator's station is behind the proxy.
    v.heartbeats = False
    with LossyProxy(("127.0.0.1", instance_ports(pair.instance).gcs), seed=33, drop=0.1,
                    delay_s=0.01, jitter_s=0.01) as proxy:
        radio = RadioGcs(f"udpout:127.0.0.1:{proxy.port}", v.sysid)
        try:
            keep_observer_known(v)
            v.take_off(6.0, settle_s=2.0)
            mark, texts_mark = len(v.log), len(v.texts)
            t_outage_s = v.sim_time_s()
            proxy.outage(3.0)
            v.wait(lambda: not proxy.in_outage(), 30, "the end of the outage")
            # Ridden out once the vehicle has heard the radio again (a heartbeat of the radio's,
            # the only thing it sends, forwarded to the vehicle's port) and the radio the
            # vehicle; a read on the clean link then brings in all the vehicle said before.
            up, beats = proxy.stats.up.forwarded, radio.heartbeats
            v.wait(lambda: proxy.stats.up.forwarded > up and radio.heartbeats > beats, 30,
                   "the radio link back, both ways")
            assert read_param(v, "COM_DL_LOSS_T") == LOSS_T_S
            assert not any(t.startswith("Failsafe") for t in v.texts[texts_mark:])
            assert modes(v, mark) == {FlightMode.LOITER}
            # Kept hovering: every truth sample from the outage on (by time, not the last 50: a
            # busy core beside once left 50 samples reaching back to the take-off).
            alts = [-d for t, _, _, d in v.truth if t >= t_outage_s]
            assert alts and min(alts) > 5.0 and max(alts) < 7.0, alts[:5]
            # A long outage trips it, and only after COM_DL_LOSS_T of silence: the heartbeats
            # after the short one did restart the timer (half of it is a bound no stall of
            # ours can break: a slower host trips later, not sooner).
            cut = time.monotonic()
            proxy.outage(600.0)
            v.wait(lambda: "Failsafe activated: no ground station link" in v.texts[texts_mark:],
                   LOSS_T_S + 60, "the link-loss failsafe")
            assert time.monotonic() - cut > LOSS_T_S / 2
            assert "Failsafe: Hold" in v.texts[texts_mark:]
            assert -v.truth[-1][3] > 5.0 and v.armed          # holding in the air
        finally:
            radio.close()
            v.close()


def read_param(v, name: str) -> float:
    mark = len(v.log)
    v.gcs.mav.param_request_read_send(v.sysid, 1, name.encode(), -1)
    return v.wait_message("PARAM_VALUE", lambda m: m.param_id == name, since=mark).param_value


def keep_observer_known(v) -> None:
    """The vehicle forgets a station silent for 10 s: ours speaks without being a GCS."""
    def hello():
        v.gcs.mav.heartbeat_send(MAV.MAV_TYPE_ONBOARD_CONTROLLER, MAV.MAV_AUTOPILOT_INVALID,
                                 0, 0, 0)
    original = v.pump

    def pump():
        if time.monotonic() - getattr(v, "_observer_at", 0.0) > 1.0:
            v._observer_at = time.monotonic()
            hello()
        original()
    v.pump = pump


def modes(v, since: int) -> set:
    return {FlightMode.from_custom_mode(m.custom_mode) for m in v.log[since:]
            if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == v.sysid}
