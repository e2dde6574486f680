"""A FlightData from a live MAVLink link: what a ground station sees, for the same plots.

The vehicle is asked (SET_MESSAGE_INTERVAL) for position, attitude, their setpoints and the
motor outputs at ``rate_hz``; the mission is downloaded for the plan. There is no ground truth
over telemetry, so no estimator-error plot. Times are the vehicle's (time_boot_ms: simulated).
"""
from __future__ import annotations

import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from quadsitl import mission_item as mi
from quadsitl.geodesy import LocalTangentPlane
from quadsitl.modes import FlightMode
from quadsitl.rotation import euler_rpy

from .flight_data import FlightData, Series, TimelineEntry
from .link import Link, LinkError, command_long
from .mission_client import MissionTransferError, download

STREAMS = ("LOCAL_POSITION_NED", "ATTITUDE", "POSITION_TARGET_LOCAL_NED", "ATTITUDE_TARGET",
           "SERVO_OUTPUT_RAW")
WANTED = set(STREAMS) | {"HEARTBEAT", "HOME_POSITION", "MISSION_CURRENT",
                         "MISSION_ITEM_REACHED", "STATUSTEXT"}
POS_IGNORE = 0b111           # POSITION_TARGET type_mask: x, y, z ignored


class TelemetryRecorder:
    """Collects the messages of one capture into arrays (pure: feed it messages)."""

    def __init__(self, name: str):
        self.name = name
        self.pos: list = []
        self.att: list = []
        self.pos_sp: list = []
        self.att_sp: list = []
        self.motors: list = []
        self.modes: list[tuple[float, str]] = []
        self.timeline: list[TimelineEntry] = []
        self.home = None
        self.t_s = 0.0
        self._mode = None
        self._armed: bool | None = None
        self._current = None

    def add(self, m) -> None:
        t = m.get_type()
        if hasattr(m, "time_boot_ms"):
            self.t_s = m.time_boot_ms * 1e-3
        if t == "LOCAL_POSITION_NED":
            self.pos.append((self.t_s, m.x, m.y, m.z))
        elif t == "ATTITUDE":
            self.att.append((self.t_s, m.roll, m.pitch, m.yaw))
        elif t == "POSITION_TARGET_LOCAL_NED":
            if m.type_mask & POS_IGNORE:
                self.pos_sp.append((self.t_s, np.nan, np.nan, np.nan))
            else:
                self.pos_sp.append((self.t_s, m.x, m.y, m.z))
        elif t == "ATTITUDE_TARGET":
            self.att_sp.append((self.t_s, *euler_rpy(*m.q)))
        elif t == "SERVO_OUTPUT_RAW":
            pwm = (m.servo1_raw, m.servo2_raw, m.servo3_raw, m.servo4_raw)
            self.motors.append((m.time_usec * 1e-6, *((p - 1000) / 1000.0 for p in pwm)))
        elif t == "HEARTBEAT" and m.autopilot == mavlink2.MAV_AUTOPILOT_PX4:
            mode = FlightMode.from_custom_mode(m.custom_mode)
            name = mode.name if mode is not None else f"0x{m.custom_mode:08x}"
            if name != self._mode:
                self._mode = name
                self.modes.append((self.t_s, name))
                self.timeline.append(TimelineEntry(self.t_s, "mode", f"mode: {name}"))
            armed = bool(m.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
            if armed != self._armed:
                self._armed = armed
                self.timeline.append(TimelineEntry(self.t_s, "armed", f"armed: {armed}"))
        elif t == "HOME_POSITION":
            self.home = m
        elif t == "MISSION_CURRENT" and m.seq != self._current:
            self._current = m.seq
            self.timeline.append(TimelineEntry(self.t_s, "mission_current",
                                               f"current item {m.seq}"))
        elif t == "MISSION_ITEM_REACHED":
            self.timeline.append(TimelineEntry(self.t_s, "mission_item_reached",
                                               f"reached item {m.seq}"))
        elif t == "STATUSTEXT":
            self.timeline.append(TimelineEntry(self.t_s, "statustext", m.text))

    def flight_data(self, items=()) -> FlightData:
        def series(rows, k):
            return Series.of([r[0] for r in rows], [r[1:] for r in rows], k)
        fd = FlightData("telemetry", self.name)
        fd.pos_ned_m = series(self.pos, 3)
        fd.rpy_rad = series(self.att, 3)
        fd.pos_sp_ned_m = series(self.pos_sp, 3)
        fd.rpy_sp_rad = series(self.att_sp, 3)
        fd.motor_cmd = series(self.motors, 4)
        fd.modes = list(self.modes)
        fd.timeline = sorted(self.timeline, key=lambda e: e.t_s)
        fd.plan_ned_m = self.plan_ned(items)
        return fd

    def plan_ned(self, items) -> list[tuple[float, float, float]]:
        """Mission items' places in the vehicle's local frame (home's local position plus
        the offset from home: exact enough over a mission's few kilometres)."""
        h = self.home
        if h is None:
            return []
        ltp = LocalTangentPlane(h.latitude * 1e-7, h.longitude * 1e-7, h.altitude * 1e-3)
        out = []
        for it in items:
            if it.frame not in mi.GLOBAL_FRAMES or (it.x == 0 and it.y == 0):
                continue
            alt = it.z + (h.altitude * 1e-3 if it.frame in mi.RELATIVE_ALT_FRAMES else 0.0)
            n, e, d = ltp.ned_from_geodetic(it.lat_deg, it.lon_deg, alt)
            out.append((n + h.x, e + h.y, d + h.z))
        return out


def capture(link: Link, duration_s: float, rate_hz: float = 50.0) -> FlightData:
    """Listen for ``duration_s`` of wall time; the vehicle's streams raised to ``rate_hz``."""
    for name in STREAMS:
        msg_id = getattr(mavlink2, f"MAVLINK_MSG_ID_{name}")
        try:
            command_long(link, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                         [msg_id, 1e6 / rate_hz], timeout_s=0.5, retries=1)
        except LinkError:
            pass  # the default rate then: fewer points, same plots
    try:
        items = download(link)
    except (MissionTransferError, LinkError):
        items = []
    rec = TelemetryRecorder(link.url)
    deadline = time.monotonic() + duration_s
    while time.monotonic() < deadline:
        m = link.recv(WANTED, min(0.2, max(0.0, deadline - time.monotonic())))
        if m is not None:
            rec.add(m)
    return rec.flight_data(items)
