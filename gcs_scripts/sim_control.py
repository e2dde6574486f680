"""The simulator's control link, ground-station side (``SimControl``): ground truth, status
values (touchdown figures …) and SIM_* parameters; and where a mission item sends the vehicle
in that truth frame (``target_ned``). ``quadsitl fly``, the SITL launcher and the campaigns
judge flights by it."""
from __future__ import annotations

import time
from bisect import bisect_left

from pymavlink.dialects.v20 import common as mavlink2

from gcs_scripts.mission_plan import AMSL_FRAMES, RELATIVE_ALT_FRAMES
from quadsitl import mission_item as mi
from quadsitl.geodesy import LocalTangentPlane
from quadsitl.mavlink_udp import MavlinkUdp
from quadsitl.ports import instance_ports

TRUTH_MATCH_S = 0.1            # truth sample at most this far from the time asked for
PLACE_COMMANDS = (mi.NAV_WAYPOINT, mi.NAV_TAKEOFF, mi.NAV_LAND, mi.NAV_LOITER_TIME,
                  mi.NAV_LOITER_UNLIM, mi.NAV_LOITER_TURNS)


class SimControl:
    """Ground truth (LOCAL_POSITION_NED, relative to the resting start) and NAMED_VALUE_FLOAT
    status from the simulator's control link. It sends to whoever spoke last: we say hello."""

    def __init__(self, instance: int):
        self.link = MavlinkUdp("udpout", "127.0.0.1", instance_ports(instance).control, 254, 190)
        self.truth: list[tuple[int, float, float, float]] = []   # (time_boot_ms, n, e, d)
        self.values: dict[str, float] = {}
        self.values_ms = -1
        self._hello_at = 0.0

    def hello(self) -> None:
        self.link.send(mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0, 0))

    def set_param(self, name: str, value: float) -> None:
        self.link.send(mavlink2.MAVLink_param_set_message(
            1, 1, name.encode(), value, mavlink2.MAV_PARAM_TYPE_REAL32))

    def poll(self) -> None:
        now = time.monotonic()
        if now - self._hello_at >= 1.0:
            self._hello_at = now
            self.hello()
        for m in self.link.receive():
            t = m.get_type()
            if t == "LOCAL_POSITION_NED":
                if not self.truth or m.time_boot_ms > self.truth[-1][0]:
                    self.truth.append((m.time_boot_ms, m.x, m.y, m.z))
            elif t == "NAMED_VALUE_FLOAT":
                name = m.name.rstrip("\x00") if isinstance(m.name, str) else ""
                self.values[name] = m.value
                self.values_ms = max(self.values_ms, m.time_boot_ms)

    def wait_values_after(self, time_boot_ms: int, timeout_s: float) -> bool:
        """Wait for a status report from at least ``time_boot_ms`` (one per simulated s)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.poll()
            if self.values_ms >= time_boot_ms and "TD_MAX" in self.values:
                return True
            time.sleep(0.02)
        return False

    def truth_at(self, time_boot_ms: int) -> tuple[float, float, float] | None:
        """Truth NED interpolated at ``time_boot_ms``, or None if no sample is near."""
        tr = self.truth
        if not tr:
            return None
        k = bisect_left(tr, (time_boot_ms,))
        if 0 < k < len(tr):
            (t0, *a), (t1, *b) = tr[k - 1], tr[k]
            if t1 - t0 <= 2000 * TRUTH_MATCH_S:
                w = (time_boot_ms - t0) / (t1 - t0)
                return tuple(x + w * (y - x) for x, y in zip(a, b))
        near = min((tr[j] for j in (k - 1, k) if 0 <= j < len(tr)),
                   key=lambda s: abs(s[0] - time_boot_ms))
        return tuple(near[1:]) if abs(near[0] - time_boot_ms) <= 1000 * TRUTH_MATCH_S else None

    def close(self) -> None:
        self.link.close()


def target_ned(item: mi.MissionItem, ltp: LocalTangentPlane, home_alt_m: float
               ) -> tuple[float | None, float | None, float | None]:
    """Where ``item`` sends the vehicle in the truth frame (NED from the resting start, which
    is the simulator's home); None for an axis it does not fix."""
    if item.command not in PLACE_COMMANDS:
        return None, None, None
    if item.command == mi.NAV_LAND:
        d = 0.0
    elif item.frame in RELATIVE_ALT_FRAMES:
        d = -item.z
    elif item.frame in AMSL_FRAMES:
        d = -(item.z - home_alt_m)
    else:
        d = None
    if item.command == mi.NAV_TAKEOFF or (item.x == 0 and item.y == 0):
        return None, None, d
    n, e, _ = ltp.ned_from_geodetic(item.x / 1e7, item.y / 1e7, home_alt_m)
    return n, e, d
