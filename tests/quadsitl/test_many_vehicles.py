"""``quadsitl run --count 3``: three vehicles with their own system ids and ports, all seen by
one ground station bound to UDP 14550 (as QGroundControl is), which flies all three at once —
takeoff, hold, land — over that one socket, addressing each at the port it sends from."""
from __future__ import annotations

import math
import signal
import socket
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import common as MAV

from quadsitl.ports import claim_instance, instance_ports, port_free, release_instance
from tests.conftest import FIRST_INSTANCE, INSTANCES, REPO
from tests.launcher import QUADSITL

COUNT = 3
GCS_PORT = 14550
TAKEOFF_ALT_M = 2.5      # MIS_TAKEOFF_ALT's default
HOLD_S = 3.0             # simulated


def consecutive_free_instances(n: int) -> int:
    """The first of ``n`` consecutive free instances, all leased to this test (conftest gives
    them back at its end) so that no test running beside it starts a vehicle on one."""
    for first in range(FIRST_INSTANCE, FIRST_INSTANCE + INSTANCES - n + 1):
        held = []
        for i in range(first, first + n):
            if claim_instance([i]) is None:
                break
            held.append(i)
        if len(held) == n:
            return first
        for i in held:
            release_instance(i)
    raise RuntimeError(f"no {n} consecutive free vehicle instances")


class Station:
    """One ground station on 127.0.0.1:14550 (pymavlink's codec on a plain UDP socket, so it
    knows which address each message came from), keeping what each vehicle said and
    answering each at the address it sends from, as QGroundControl does."""

    def __init__(self, sysids: set[int]):
        deadline = time.monotonic() + 30.0
        while not port_free(GCS_PORT):    # another test's station: wait, never share the port
            if time.monotonic() > deadline:
                pytest.fail(f"UDP {GCS_PORT} stayed busy for 30 s")
            time.sleep(0.5)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", GCS_PORT))
        self.sock.setblocking(False)
        self.mav = MAV.MAVLink(None, srcSystem=255, srcComponent=190)
        self.parsers: dict[tuple, MAV.MAVLink] = {}
        self.sysids = sysids
        self.addr: dict[int, set] = {s: set() for s in sysids}   # where each one sent from
        self.last: dict[int, dict] = {s: {} for s in sysids}
        self.acks: dict[int, list] = {s: [] for s in sysids}
        self._hb_at = 0.0

    def send(self, sysid: int, msg) -> None:
        (addr,) = self.addr[sysid]
        self.sock.sendto(msg.pack(self.mav), addr)
        self.mav.seq = (self.mav.seq + 1) % 256

    def pump(self) -> None:
        if time.monotonic() - self._hb_at > 0.5:
            self._hb_at = time.monotonic()
            for s in self.sysids:
                if self.addr[s]:
                    self.send(s, MAV.MAVLink_heartbeat_message(
                        MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        try:
            data, addr = self.sock.recvfrom(65535)
        except BlockingIOError:
            time.sleep(0.002)
            return
        parser = self.parsers.get(addr)
        if parser is None:
            parser = self.parsers[addr] = MAV.MAVLink(None)
            parser.robust_parsing = True
        for m in parser.parse_buffer(data) or []:
            s = m.get_srcSystem()
            if s not in self.sysids or m.get_srcComponent() != 1:
                continue    # other tests' vehicles also talk to 14550 before a station does
            self.addr[s].add(addr)
            self.last[s][m.get_type()] = m
            if m.get_type() == "COMMAND_ACK":
                self.acks[s].append(m)

    def wait(self, predicate, timeout_s: float, what: str):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.pump()
            if predicate():
                return
        pytest.fail(f"timed out waiting for {what}")

    def command(self, sysid: int, command: int, *params: float) -> None:
        mark = len(self.acks[sysid])
        p = list(params) + [0.0] * (7 - len(params))
        self.send(sysid, MAV.MAVLink_command_long_message(sysid, 1, command, 0, *p))
        self.wait(lambda: any(a.command == command for a in self.acks[sysid][mark:]), 10.0,
                  f"COMMAND_ACK {command} from system {sysid}")
        ack = next(a for a in self.acks[sysid][mark:] if a.command == command)
        assert ack.result == MAV.MAV_RESULT_ACCEPTED, (sysid, command, ack)

    def armed(self, sysid: int) -> bool:
        hb = self.last[sysid].get("HEARTBEAT")
        return bool(hb and hb.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)

    def rel_alt_m(self, sysid: int) -> float:
        g = self.last[sysid].get("GLOBAL_POSITION_INT")
        return g.relative_alt * 1e-3 if g else math.nan

    def boot_s(self, sysid: int) -> float:
        g = self.last[sysid].get("GLOBAL_POSITION_INT")
        return g.time_boot_ms * 1e-3 if g else math.nan

    def close(self) -> None:
        self.sock.close()


@pytest.mark.integration
@pytest.mark.slow
def test_three_vehicles_fly_together_seen_by_one_station_on_14550(tmp_path):
    first = consecutive_free_instances(COUNT)
    sysids = {1 + first + k for k in range(COUNT)}
    station = Station(sysids)   # bound before the vehicles start: it hears their first words
    proc = subprocess.Popen([sys.executable, *QUADSITL, "run", "--count", str(COUNT),
                             "--instance", str(first), "--speed", "max",
                             "--storage-dir", str(tmp_path)],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        station.wait(lambda: all(station.addr[s] and "HEARTBEAT" in station.last[s]
                                 for s in sysids), 90.0, "a heartbeat from every vehicle")
        # Each vehicle from its own GCS port (the contract's 18570+i), one port per system id.
        assert {s: station.addr[s] for s in sysids} == {
            1 + first + k: {("127.0.0.1", instance_ports(first + k).gcs)} for k in range(COUNT)}
        for s in sysids:
            hb = station.last[s]["HEARTBEAT"]
            assert hb.type == MAV.MAV_TYPE_QUADROTOR and hb.autopilot == MAV.MAV_AUTOPILOT_PX4

        bit = MAV.MAV_SYS_STATUS_PREARM_CHECK
        station.wait(lambda: all((st := station.last[s].get("SYS_STATUS")) is not None
                                 and st.onboard_control_sensors_health & bit for s in sysids),
                     90.0, "pre-arm checks on every vehicle")
        for s in sysids:     # all three in the air at once
            station.command(s, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            station.command(s, MAV.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7)
        station.wait(lambda: all(station.rel_alt_m(s) > TAKEOFF_ALT_M - 0.3 for s in sysids),
                     90.0, "every vehicle at its takeoff altitude")
        start = {s: station.boot_s(s) for s in sysids}
        lowest = {s: math.inf for s in sysids}

        def held() -> bool:
            for s in sysids:
                lowest[s] = min(lowest[s], station.rel_alt_m(s))
            return all(station.boot_s(s) >= start[s] + HOLD_S for s in sysids)

        station.wait(held, 60.0, f"{HOLD_S} s of hold on every vehicle")
        assert all(station.armed(s) for s in sysids)
        assert all(low > TAKEOFF_ALT_M - 0.5 for low in lowest.values()), lowest

        for s in sysids:
            station.command(s, MAV.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan,
                            math.nan)
        station.wait(lambda: not any(station.armed(s) for s in sysids), 120.0,
                     "every vehicle landed and disarmed")
        assert all(abs(station.rel_alt_m(s)) < 0.3 for s in sysids)
        assert proc.poll() is None, "quadsitl run exited during the flight"
    finally:
        station.close()
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)    # quadsitl run stops its vehicles
        try:
            out, _ = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
    assert proc.returncode == 0, out[-3000:]
    for k in range(COUNT):
        assert f"vehicle {first + k}: system id {1 + first + k}" in out
