"""gcs_scripts.readiness against the real SITL: the full check passes on a well-configured
vehicle, and a vehicle broken on purpose fails exactly the matching checks, each naming the
cause. Plus the profile, JUnit and comparison formats."""
from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import threading
import xml.etree.ElementTree as ET

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs_scripts.readiness.profile import ProfileError, parse_profile
from gcs_scripts.readiness.result import FAIL, PASS, CheckResult, compare, to_json, to_junit
from quadsitl.ports import instance_ports
from tests.stack import MAV, Vehicle

READY_PARAMS = ("--param", "NAV_DLL_ACT=2", "--param", "GF_ACTION=3",
                "--param", "GF_MAX_HOR_DIST=200", "--param", "COM_LOW_BAT_ACT=3")


# At speed 1 the vehicle's rates are wall-clock rates only while the host keeps real time; a
# loaded or slow host lags behind it (measured on a loaded host: HEARTBEAT 0.68 Hz,
# LOCAL_POSITION_NED 0.7 Hz, under the default minimums 0.8 and 0.8). The profile for these
# tests takes minimums for a vehicle down to 0.4× real time (the defaults × 0.4); the
# heartbeat's maximum, 1.5 Hz, stays: a vehicle heartbeating too fast still fails.
LAGGING_HOST = """
[heartbeat]
min_hz = 0.32
[telemetry]
ATTITUDE = 2.0
GLOBAL_POSITION_INT = 0.8
SYS_STATUS = 0.2
LOCAL_POSITION_NED = 0.32
"""


def readiness(*args: str, timeout_s: float = 240.0) -> tuple[int, str]:
    p = subprocess.run([sys.executable, "-m", "gcs_scripts.readiness", *args],
                       capture_output=True, text=True, timeout=timeout_s)
    return p.returncode, p.stdout + p.stderr


def by_name(path) -> dict:
    with open(path, encoding="utf-8") as f:
        return {c["name"]: c for c in json.load(f)["checks"]}


# ---- formats ----------------------------------------------------------------------------------
def test_profile_defaults_overrides_and_unknown_keys_are_errors():
    p = parse_profile('listen_s = 2\n[telemetry]\nattitude = 20\n[heartbeat]\nmax_hz = 2\n'
                      '[failsafes]\nrequired = ["datalink"]\n')
    assert p.listen_s == 2.0 and p.telemetry_hz == {"ATTITUDE": 20.0}
    assert p.heartbeat_max_hz == 2.0 and p.heartbeat_min_hz == 0.8 and p.failsafes == ("datalink",)
    with pytest.raises(ProfileError, match="unknown key heartbeat.rate"):
        parse_profile("[heartbeat]\nrate = 1\n")
    with pytest.raises(ProfileError, match=r"unknown section \[radio\]"):
        parse_profile("[radio]\nx = 1\n")
    with pytest.raises(ProfileError, match="unknown 'rc'"):
        parse_profile('[failsafes]\nrequired = ["rc"]\n')
    with pytest.raises(ProfileError, match="listen_s must be float"):
        parse_profile('listen_s = "long"\n')


def test_junit_xml_has_a_testcase_per_check_and_failures_as_pytest_writes_them():
    results = [CheckResult("heartbeat", PASS, "1.00 Hz"),
               CheckResult("failsafes", FAIL, "set to none: datalink", {"NAV_DLL_ACT": 0}),
               CheckResult("estimator", "skip", "not streamed")]
    root = ET.fromstring(to_junit(results))
    suite = root.find("testsuite")
    assert (suite.get("tests"), suite.get("failures"), suite.get("skipped")) == ("3", "1", "1")
    failed = [tc for tc in suite.iter("testcase") if tc.find("failure") is not None]
    assert [tc.get("name") for tc in failed] == ["failsafes"]
    assert failed[0].find("failure").get("message") == "set to none: datalink"
    data = json.loads(to_json(results, {"url": "x"}))
    assert data["summary"] == {"pass": 1, "warn": 0, "fail": 1, "skip": 1, "ready": False}


def test_compare_puts_two_runs_side_by_side_and_flags_differences():
    a = {"checks": [{"name": "heartbeat", "status": "pass", "message": "1 Hz"},
                    {"name": "timesync", "status": "pass", "message": "1 ms"}]}
    b = {"checks": [{"name": "heartbeat", "status": "pass", "message": "1 Hz"},
                    {"name": "timesync", "status": "fail", "message": "80 ms"}]}
    table = compare(a, b, "SITL", "hardware")
    assert "| heartbeat | pass: 1 Hz | pass: 1 Hz | yes |" in table
    assert "| timesync | pass: 1 ms | fail: 80 ms | **no** |" in table


# ---- against the vehicle ------------------------------------------------------------------------
@pytest.mark.integration
@pytest.mark.slow
def test_full_check_with_flight_and_reboot_passes_against_this_sitl(spawn, tmp_path):
    # Real time (speed 1): the profile's rates are wall-clock rates, as on hardware. Every
    # check runs; the flight is shorter than the default profile's (a 5 s hold at 3 m): a 2 s
    # hold at 2 m is as much a takeoff, a hold and a landing.
    profile = tmp_path / "profile.toml"
    profile.write_text(LAGGING_HOST + "[flight]\nalt_m = 2.0\nhold_s = 2.0\n")
    v = Vehicle.start(spawn, speed="1", ap_args=READY_PARAMS + ("--storage-dir",
                                                                 str(tmp_path / "store")))
    try:
        v.wait_message("HOME_POSITION", timeout_s=60)
        url = f"udpout:127.0.0.1:{instance_ports(v.instance).gcs}"
        code, out = readiness("--connect", url, "--profile", str(profile), "--flight", "--reboot",
                              "--json", str(tmp_path / "r.json"),
                              "--junit", str(tmp_path / "r.xml"))
    finally:
        v.close()
    assert code == 0, out
    checks = by_name(tmp_path / "r.json")
    assert all(c["status"] == PASS for c in checks.values()), out
    for name in ("heartbeat", "param_round_trip", "param_persistence", "mission_round_trip",
                 "command_acks", "timesync", "failsafes", "takeoff_hold_land"):
        assert name in checks
    assert checks["takeoff_hold_land"]["message"].startswith("took off to 2 m")   # the profile
    suite = ET.parse(tmp_path / "r.xml").getroot().find("testsuite")
    assert suite.get("failures") == "0" and int(suite.get("tests")) == len(checks)
    # The same report compared with itself: every check agrees.
    code, table = readiness("--compare", str(tmp_path / "r.json"), str(tmp_path / "r.json"))
    assert code == 0 and "**no**" not in table


class MissionCountCutter:
    """A loopback proxy in front of the vehicle's GCS port that cuts one item off every
    MISSION_COUNT the vehicle sends: to the ground station, the vehicle drops an item."""

    def __init__(self, target_port: int):
        self.target = ("127.0.0.1", target_port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.up.bind(("127.0.0.1", 0))
        self.client = None
        self.cut = 0
        self._stop = False
        self.threads = [threading.Thread(target=self._uplink, daemon=True),
                        threading.Thread(target=self._downlink, daemon=True)]
        for t in self.threads:
            t.start()

    def _uplink(self):
        self.sock.settimeout(0.2)
        while not self._stop:
            try:
                data, self.client = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            self.up.sendto(data, self.target)

    def _downlink(self):
        self.up.settimeout(0.2)
        parser = mavlink2.MAVLink(None)
        parser.robust_parsing = True
        while not self._stop:
            try:
                data, _ = self.up.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            out = b""
            for m in parser.parse_buffer(data) or []:
                raw = bytes(m.get_msgbuf())
                if m.get_type() == "MISSION_COUNT" and m.count > 0 and m.mission_type == 0:
                    enc = mavlink2.MAVLink(None, srcSystem=m.get_srcSystem(),
                                           srcComponent=m.get_srcComponent())
                    enc.seq = m.get_seq()
                    m.count -= 1
                    raw = bytes(m.pack(enc))
                    self.cut += 1
                out += raw
            if self.client is not None and out:
                self.sock.sendto(out, self.client)

    def close(self):
        self._stop = True
        for t in self.threads:
            t.join(2)
        self.sock.close()
        self.up.close()


@pytest.mark.integration
@pytest.mark.slow
def test_a_vehicle_broken_on_purpose_fails_the_matching_checks_naming_the_cause(spawn,
                                                                               tmp_path):
    # No --storage-dir: parameters do not persist. NAV_DLL_ACT 0: the link-loss failsafe is none.
    v = Vehicle.start(spawn, speed="1", ap_args=("--param", "GF_ACTION=3",
                                                 "--param", "GF_MAX_HOR_DIST=200",
                                                 "--param", "COM_LOW_BAT_ACT=3"))
    proxy = MissionCountCutter(instance_ports(v.instance).gcs)
    try:
        v.wait_message("HOME_POSITION", timeout_s=60)
        # Heartbeats at 4 Hz instead of 1 Hz on the GCS link.
        assert v.command(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 250_000) == MAV.MAV_RESULT_ACCEPTED
        profile = tmp_path / "profile.toml"
        profile.write_text(LAGGING_HOST)
        code, out = readiness("--connect", f"udpout:127.0.0.1:{proxy.port}", "--reboot",
                              "--profile", str(profile), "--json", str(tmp_path / "r.json"))
    finally:
        proxy.close()
        v.close()
    assert code == 1, out
    checks = by_name(tmp_path / "r.json")
    failed = {n for n, c in checks.items() if c["status"] == FAIL}
    assert failed == {"heartbeat", "mission_round_trip", "failsafes", "param_persistence"}, out
    hz = float(re.search(r"HEARTBEAT at ([\d.]+) Hz", checks["heartbeat"]["message"]).group(1))
    # 4 Hz of simulated time; in wall time as much slower as the host lags (down to 0.4×, as
    # the profile allows): above the 1.5 Hz maximum either way, never above 4 Hz (+ jitter).
    assert 1.6 <= hz < 5.0, checks["heartbeat"]["message"]
    assert "uploaded 5 items, downloaded 4 (missing [4])" in checks["mission_round_trip"]["message"]
    assert "NAV_DLL_ACT = 0: none" in checks["failsafes"]["message"]
    assert "did not persist across a reboot" in checks["param_persistence"]["message"]
    assert proxy.cut >= 1
    # The rest of the vehicle is fine, and says so.
    assert checks["param_round_trip"]["status"] == PASS
    assert checks["command_acks"]["status"] == PASS
