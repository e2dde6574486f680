"""What the operator tools show: the vehicle's state as telemetry tells it, and the output rule.

    telemetry = Telemetry()
    telemetry.update(msg)                      # every message from the vehicle
    out = StatusOutput()                       # a terminal: one line redrawn in place;
    out.status(telemetry.summary())            # a pipe or file: a plain line per change,
    out.event("armed")                         #   at most one a second; events always print

Mode names are PX4's (``AUTO.MISSION``, ``AUTO.LOITER`` ...) decoded from HEARTBEAT.custom_mode
(main_mode << 16 | sub_mode << 24); other autopilots get pymavlink's names for them.
"""
from __future__ import annotations

import math
import shutil
import sys
import time
from dataclasses import dataclass

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

MAV_AUTOPILOT_PX4 = mavlink2.MAV_AUTOPILOT_PX4
ARMED_FLAG = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
CUSTOM_MODE_FLAG = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
PREARM_BIT = mavlink2.MAV_SYS_STATUS_PREARM_CHECK

# PX4's main modes and the AUTO / POSCTL sub modes (px4_custom_mode.h), with QGroundControl's
# names for the ones an operator knows by another name.
PX4_MAIN_MODES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD",
                  7: "STABILIZED", 8: "RATTITUDE", 9: "SIMPLE", 10: "TERMINATION"}
PX4_AUTO_SUB_MODES = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND",
                      7: "RTGS", 8: "FOLLOW_TARGET", 9: "PRECLAND", 10: "VTOL_TAKEOFF"}
PX4_POSCTL_SUB_MODES = {1: "ORBIT", 2: "SLOW"}
QGC_NAMES = {"AUTO.LOITER": "Hold", "AUTO.RTL": "Return", "ALTCTL": "Altitude",
             "POSCTL": "Position"}

LANDED_STATES = {mavlink2.MAV_LANDED_STATE_UNDEFINED: "landed state unknown",
                 mavlink2.MAV_LANDED_STATE_ON_GROUND: "on ground",
                 mavlink2.MAV_LANDED_STATE_IN_AIR: "in air",
                 mavlink2.MAV_LANDED_STATE_TAKEOFF: "taking off",
                 mavlink2.MAV_LANDED_STATE_LANDING: "landing"}
GPS_FIX_NAMES = {0: "no GPS", 1: "no fix", 2: "2D fix", 3: "3D fix", 4: "DGPS", 5: "RTK float",
                 6: "RTK fixed", 7: "static", 8: "PPP"}
MISSION_STATES = {0: "", 1: "no mission", 2: "not started", 3: "active", 4: "paused",
                  5: "complete"}
MISSION_STATE_ACTIVE = 3
MISSION_STATE_COMPLETE = 5


def px4_mode_name(custom_mode: int) -> str:
    """``AUTO.MISSION``-style name of a PX4 custom_mode, or ``mode 0x...`` if unknown."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    name = PX4_MAIN_MODES.get(main)
    if name is None:
        return f"mode 0x{custom_mode:08x}"
    if main == 4:
        return f"AUTO.{PX4_AUTO_SUB_MODES.get(sub, f'sub {sub}')}" if sub else "AUTO"
    if main == 3 and sub in PX4_POSCTL_SUB_MODES:
        return f"POSCTL.{PX4_POSCTL_SUB_MODES[sub]}"
    return name


def mode_name(heartbeat) -> str:
    """The flight mode a HEARTBEAT reports, by PX4's name (pymavlink's for other autopilots)."""
    if heartbeat.autopilot == MAV_AUTOPILOT_PX4 and heartbeat.base_mode & CUSTOM_MODE_FLAG:
        return px4_mode_name(heartbeat.custom_mode)
    try:
        return mavutil.mode_string_v10(heartbeat)
    except Exception:  # noqa: BLE001 — an odd heartbeat must not stop a status display
        return f"mode {heartbeat.custom_mode}"


def mode_label(name: str) -> str:
    """``AUTO.LOITER (Hold)``: the PX4 name plus QGroundControl's where they differ."""
    return f"{name} ({QGC_NAMES[name]})" if name in QGC_NAMES else name


def horizontal_distance_m(lat1_deg: float, lon1_deg: float, lat2_deg: float,
                          lon2_deg: float) -> float:
    """Great-circle distance on a sphere of the WGS-84 mean radius (mm-exact over a mission's
    few km, which is all a progress display needs)."""
    p1, p2 = math.radians(lat1_deg), math.radians(lat2_deg)
    dp, dl = p2 - p1, math.radians(lon2_deg - lon1_deg)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * 6371008.8 * math.asin(min(1.0, math.sqrt(a)))


def fmt_m(value: float) -> str:
    """One decimal, and never "-0.0"."""
    return f"{value:.1f}".replace("-0.0", "0.0") if abs(value) < 0.05 else f"{value:.1f}"


@dataclass
class Position:
    """GLOBAL_POSITION_INT in SI units."""
    time_boot_ms: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    rel_alt_m: float

    @classmethod
    def from_message(cls, m) -> "Position":
        return cls(m.time_boot_ms, m.lat / 1e7, m.lon / 1e7, m.alt / 1000.0,
                   m.relative_alt / 1000.0)

    def as_dict(self) -> dict:
        return {"lat_deg": self.lat_deg, "lon_deg": self.lon_deg,
                "alt_amsl_m": self.alt_amsl_m, "rel_alt_m": self.rel_alt_m}


class Telemetry:
    """The latest of what the vehicle reports, from the messages given to :meth:`update`."""

    TYPES = {"HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE", "GLOBAL_POSITION_INT",
             "GPS_RAW_INT", "BATTERY_STATUS", "MISSION_CURRENT", "MISSION_ITEM_REACHED",
             "STATUSTEXT", "HOME_POSITION", "COMMAND_ACK"}

    def __init__(self) -> None:
        self.heartbeat = None
        self.mode: str | None = None
        self.armed = False
        self.landed_state: int | None = None
        self.position: Position | None = None
        self.home = None
        self.sys_status = None
        self.battery_v: float | None = None
        self.battery_pct: int | None = None
        self.gps_fix: int | None = None
        self.gps_sats: int | None = None
        self.mission_seq: int | None = None
        self.mission_total: int | None = None
        self.mission_state: int = 0
        self.last_reached: int | None = None
        self.last_text: str | None = None
        self.seen: set[str] = set()

    def update(self, m) -> None:
        t = m.get_type()
        self.seen.add(t)
        if t == "HEARTBEAT":
            self.heartbeat = m
            self.mode = mode_name(m)
            self.armed = bool(m.base_mode & ARMED_FLAG)
        elif t == "EXTENDED_SYS_STATE":
            self.landed_state = m.landed_state
        elif t == "GLOBAL_POSITION_INT":
            self.position = Position.from_message(m)
        elif t == "HOME_POSITION":
            self.home = (m.latitude / 1e7, m.longitude / 1e7, m.altitude / 1000.0)
        elif t == "SYS_STATUS":
            self.sys_status = m
            if m.voltage_battery not in (0, 65535):
                self.battery_v = m.voltage_battery / 1000.0
            if m.battery_remaining >= 0:
                self.battery_pct = m.battery_remaining
        elif t == "BATTERY_STATUS":
            if m.battery_remaining >= 0:
                self.battery_pct = m.battery_remaining
        elif t == "GPS_RAW_INT":
            self.gps_fix, self.gps_sats = m.fix_type, m.satellites_visible
        elif t == "MISSION_CURRENT":
            self.mission_seq = m.seq
            total = getattr(m, "total", 0)
            # 0xFFFF / 0: an older vehicle that does not fill in the extension fields.
            self.mission_total = total if 0 < total < 0xFFFF else self.mission_total
            self.mission_state = getattr(m, "mission_state", 0)
        elif t == "MISSION_ITEM_REACHED":
            self.last_reached = m.seq
        elif t == "STATUSTEXT":
            self.last_text = m.text

    # ---- derived ------------------------------------------------------------------------
    @property
    def prearm_reported(self) -> bool:
        s = self.sys_status
        return s is not None and bool(s.onboard_control_sensors_present & PREARM_BIT)

    @property
    def prearm_ok(self) -> bool:
        s = self.sys_status
        return s is not None and bool(s.onboard_control_sensors_health & PREARM_BIT)

    @property
    def on_ground(self) -> bool | None:
        """True/False from EXTENDED_SYS_STATE; None if the vehicle does not say."""
        if self.landed_state in (None, mavlink2.MAV_LANDED_STATE_UNDEFINED):
            return None
        return self.landed_state == mavlink2.MAV_LANDED_STATE_ON_GROUND

    def armed_text(self) -> str:
        return "armed" if self.armed else "disarmed"

    def landed_text(self) -> str:
        if self.landed_state is None:
            return "landed state unknown"
        return LANDED_STATES.get(self.landed_state, f"landed state {self.landed_state}")

    def position_text(self) -> str:
        p = self.position
        if p is None:
            return "position unknown"
        return (f"{p.lat_deg:.7f}, {p.lon_deg:.7f}, alt {fmt_m(p.rel_alt_m)} m rel "
                f"({fmt_m(p.alt_amsl_m)} m AMSL)")

    def battery_text(self) -> str:
        parts = []
        if self.battery_v is not None:
            parts.append(f"{self.battery_v:.2f} V")
        if self.battery_pct is not None:
            parts.append(f"{self.battery_pct} %")
        return "battery " + (" ".join(parts) if parts else "unknown")

    def gps_text(self) -> str:
        if self.gps_fix is None:
            return "GPS unknown"
        name = GPS_FIX_NAMES.get(self.gps_fix, f"fix type {self.gps_fix}")
        return f"GPS {name}, {self.gps_sats} sats" if self.gps_sats not in (None, 255) \
            else f"GPS {name}"

    def mission_text(self) -> str:
        if self.mission_seq is None:
            return "mission unknown"
        state = MISSION_STATES.get(self.mission_state, "")
        if self.mission_state == 1:
            return "no mission"
        if self.mission_total is not None:
            if self.mission_total == 0:
                return "no mission"
            text = f"mission item {min(self.mission_seq, self.mission_total - 1) + 1} of " \
                   f"{self.mission_total}"
        else:
            text = f"mission item {self.mission_seq + 1}"
        return f"{text} ({state})" if state else text


class StatusOutput:
    """The terminal/plain rule. On a terminal, :meth:`status` redraws one line in place (cut to
    the terminal's width so it never wraps). Otherwise it prints a plain line when the status
    changed, at most one per ``min_interval_s`` (a change in between is printed when the
    interval is over, so the last state is never lost). :meth:`event` lines always print."""

    def __init__(self, stream=None, tty: bool | None = None, min_interval_s: float = 1.0,
                 clock=time.monotonic):
        self.stream = stream if stream is not None else sys.stdout
        if tty is None:
            isatty = getattr(self.stream, "isatty", None)
            tty = bool(isatty and isatty())
        self.tty = tty
        self.min_interval_s = min_interval_s
        self.clock = clock
        self._shown: str | None = None     # the status line as last printed
        self._pending: str | None = None   # a newer status waiting for the interval to pass
        self._shown_at = -math.inf
        self._line_open = False            # tty: a status line is on screen without newline

    def _width(self) -> int:
        return max(20, shutil.get_terminal_size((100, 24)).columns - 1)

    def _draw(self, text: str) -> None:
        self.stream.write("\r" + text[:self._width()] + "\x1b[K")
        self.stream.flush()
        self._line_open = True

    def status(self, text: str) -> None:
        now = self.clock()
        if self.tty:
            # Redraw at most 10 times a second: enough to look live, cheap over ssh.
            if text != self._shown and now - self._shown_at >= 0.1:
                self._draw(text)
                self._shown, self._shown_at = text, now
            else:
                self._pending = text if text != self._shown else None
            return
        if text == self._shown:
            self._pending = None
        elif now - self._shown_at >= self.min_interval_s:
            self._print_plain(text, now)
        else:
            self._pending = text
        self.tick()

    def _print_plain(self, text: str, now: float) -> None:
        self.stream.write(text + "\n")
        self.stream.flush()
        self._shown, self._shown_at, self._pending = text, now, None

    def tick(self) -> None:
        """Print a held-back status once its interval has passed; call it now and then."""
        if self._pending is None:
            return
        now = self.clock()
        if self.tty:
            if now - self._shown_at >= 0.1:
                self._draw(self._pending)
                self._shown, self._shown_at, self._pending = self._pending, now, None
        elif now - self._shown_at >= self.min_interval_s:
            self._print_plain(self._pending, now)

    def event(self, text: str) -> None:
        # A held-back status predates this event; the caller's next status() supersedes it.
        self._pending = None
        if self.tty:
            # The status line gives way; the caller's next status() draws it again at once.
            self.stream.write("\r\x1b[K" + text + "\n")
            self.stream.flush()
            self._shown, self._shown_at, self._line_open = None, -math.inf, False
        else:
            self.stream.write(text + "\n")
            self.stream.flush()

    def close(self) -> None:
        """Show the last status and end the line."""
        if self.tty:
            if self._pending is not None:
                self._draw(self._pending)
                self._shown, self._pending = self._pending, None
            if self._line_open:
                self.stream.write("\n")
                self._line_open = False
            self.stream.flush()
        elif self._pending is not None:
            self._print_plain(self._pending, self.clock())
