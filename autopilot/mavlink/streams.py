"""Periodic telemetry per link, scheduled in simulated time, changeable by SET_MESSAGE_INTERVAL.

Default sets follow PX4's MAVLink modes: "normal" on the GCS link, "onboard" on the API link.

Rates are in simulated time, as PX4's are on its lockstep clock, so per wall second a link
carries its rates times the speed factor. On the API link that was the largest cost of the
lockstep at full speed (≈ 333 messages per simulated second, sent whether anyone listens or
not: measured 40 µs of a 250 µs tick, 16.5× real time). So a stream may be capped in wall time
(``wall_cap``, QS_TLM_API_WCAP for the API link): a default-rate message goes out at most
``wall_cap`` × its rate per wall second — never binding at --speed 1, a quarter of its
simulated-time rate at 16× with the default cap 4. HEARTBEAT (1 Hz, it carries mode and
arming) and a rate asked for with SET_MESSAGE_INTERVAL are never capped: whoever asked wants
that many samples per simulated second (the tuning flights take ATTITUDE at every IMU sample).
The GCS link is not capped (its default set is 57 messages per simulated second). The wall
clock is read only for this, as a link timer; a message the cap held goes out at the first tick
the cap lets it (``any_due`` gates the ticks on which every due message would be held).
"""
from __future__ import annotations

import math
import time

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.mavlink import telemetry


BUILDERS = {
    "HEARTBEAT": telemetry.heartbeat, "SYS_STATUS": telemetry.sys_status,
    "EXTENDED_SYS_STATE": telemetry.extended_sys_state, "ATTITUDE": telemetry.attitude,
    "ATTITUDE_QUATERNION": telemetry.attitude_quaternion,
    "GLOBAL_POSITION_INT": telemetry.global_position_int,
    "LOCAL_POSITION_NED": telemetry.local_position_ned, "HOME_POSITION": telemetry.home_position,
    "GPS_RAW_INT": telemetry.gps_raw_int, "VFR_HUD": telemetry.vfr_hud,
    "ALTITUDE": telemetry.altitude, "BATTERY_STATUS": telemetry.battery_status,
    "ESTIMATOR_STATUS": telemetry.estimator_status,
    "POSITION_TARGET_LOCAL_NED": telemetry.position_target_local_ned,
    "ATTITUDE_TARGET": telemetry.attitude_target, "SERVO_OUTPUT_RAW": telemetry.servo_output_raw,
    "HIGHRES_IMU": telemetry.highres_imu,
}
MSG_IDS = {name: getattr(mavlink2, f"MAVLINK_MSG_ID_{name}") for name in BUILDERS}
NAMES_BY_ID = {v: k for k, v in MSG_IDS.items()}

GCS_RATES_HZ = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "ATTITUDE": 15.0,
    "ATTITUDE_QUATERNION": 10.0, "GLOBAL_POSITION_INT": 5.0, "LOCAL_POSITION_NED": 1.0,
    "HOME_POSITION": 0.5, "GPS_RAW_INT": 1.0, "VFR_HUD": 4.0, "ALTITUDE": 1.0,
    "BATTERY_STATUS": 0.5, "ESTIMATOR_STATUS": 0.5, "POSITION_TARGET_LOCAL_NED": 1.0,
    "ATTITUDE_TARGET": 2.0, "SERVO_OUTPUT_RAW": 1.0,
}
API_RATES_HZ = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 5.0, "EXTENDED_SYS_STATE": 5.0, "ATTITUDE": 50.0,
    "ATTITUDE_QUATERNION": 50.0, "GLOBAL_POSITION_INT": 50.0, "LOCAL_POSITION_NED": 30.0,
    "HOME_POSITION": 0.5, "GPS_RAW_INT": 5.0, "VFR_HUD": 10.0, "ALTITUDE": 10.0,
    "BATTERY_STATUS": 0.5, "ESTIMATOR_STATUS": 1.0, "POSITION_TARGET_LOCAL_NED": 10.0,
    "ATTITUDE_TARGET": 10.0, "SERVO_OUTPUT_RAW": 10.0, "HIGHRES_IMU": 50.0,
}
SIM_RATES_HZ = {"HEARTBEAT": 1.0}
MAX_RATE_HZ = 250.0  # one per sensor tick


class Stream:
    def __init__(self, link, rates_hz: dict[str, float], wall_cap: float = 0.0,
                 clock=time.monotonic):
        self.link = link
        self.default_interval_us = {n: int(round(1e6 / hz)) for n, hz in rates_hz.items()}
        self.interval_us = dict(self.default_interval_us)
        self.due_us = dict.fromkeys(self.interval_us, 0)
        self._clock = clock
        self.requested: set[str] = set()      # rates set by SET_MESSAGE_INTERVAL: not capped
        self._sent_wall: dict[str, float] = {}
        self.wall_cap = wall_cap      # (also opens the gates below)

    @property
    def wall_cap(self) -> float:
        return self._wall_cap

    @wall_cap.setter
    def wall_cap(self, cap: float) -> None:
        self._wall_cap = cap
        self._reopen()

    def _reopen(self) -> None:
        # The gates ``any_due`` checks, open until ``due`` has run: the earliest due time of
        # any message, of one the cap never holds, and the wall time the cap first lets one
        # through. Above real time most ticks that reach a due time find every due message
        # held by the cap; the gates answer those with two comparisons instead of a walk
        # through the whole set.
        self._next_us = self._next_free_us = 0
        self._wall_open = -math.inf

    def any_due(self, now_us: int) -> bool:
        if now_us < self._next_us:
            return False
        return now_us >= self._next_free_us or self._clock() >= self._wall_open

    def emit(self, snapshot: telemetry.Snapshot) -> None:
        if self.any_due(snapshot.time_us):
            self.send(self.due(snapshot.time_us), snapshot)

    def due(self, now_us: int) -> list[str]:
        """The messages to send now; their schedules move on (a message the wall cap holds
        back is not due again before its next interval). The caller builds the snapshot only
        if the list is not empty: most ticks that reach a due time at high speed factors are
        all held back."""
        cap = self._wall_cap
        wall = self._clock() if cap > 0.0 else 0.0
        names = []
        never = 1 << 62
        next_us = next_free_us = never
        wall_open = math.inf
        for name, due in self.due_us.items():
            capped = cap > 0.0 and name not in self.requested and name != "HEARTBEAT"
            if now_us >= due:
                interval = self.interval_us[name]
                due = self.due_us[name] = due + interval if due + interval > now_us \
                    else now_us + interval
                if capped:
                    allowed = self._sent_wall.get(name, -math.inf) + interval * 1e-6 / cap
                    if wall >= allowed:
                        self._sent_wall[name] = wall
                        names.append(name)
                        allowed = wall + interval * 1e-6 / cap
                    wall_open = min(wall_open, allowed)
                else:
                    names.append(name)
            elif capped:
                wall_open = min(wall_open, self._sent_wall.get(name, -math.inf)
                                + self.interval_us[name] * 1e-6 / cap)
            next_us = min(next_us, due)
            if not capped:
                next_free_us = min(next_free_us, due)
        self._next_us, self._next_free_us = next_us, next_free_us
        self._wall_open = wall_open
        return names

    def send(self, names: list[str], snapshot: telemetry.Snapshot) -> None:
        for name in names:
            msg = BUILDERS[name](snapshot)
            if msg is not None:
                self.link.queue(msg)

    def set_interval(self, msg_id: int, interval_us: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL on this link: −1 stops, 0 restores the default."""
        name = NAMES_BY_ID.get(int(msg_id))
        if name is None:
            return mavlink2.MAV_RESULT_UNSUPPORTED
        self.requested.discard(name)
        self._reopen()
        if interval_us == -1:
            self.interval_us.pop(name, None)
            self.due_us.pop(name, None)
            self._next_us = 0
        elif interval_us == 0:
            if name in self.default_interval_us:
                self.interval_us[name] = self.default_interval_us[name]
                self.due_us.setdefault(name, 0)
                self._next_us = 0
            else:
                self.interval_us.pop(name, None)
                self.due_us.pop(name, None)
        elif interval_us > 0:
            self.interval_us[name] = max(int(interval_us), int(1e6 / MAX_RATE_HZ))
            self.due_us[name] = 0
            self._next_us = 0
            self.requested.add(name)
        else:
            return mavlink2.MAV_RESULT_DENIED
        return mavlink2.MAV_RESULT_ACCEPTED

    def get_interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL's value: µs, −1 when not streamed, 0 unknown message."""
        name = NAMES_BY_ID.get(int(msg_id))
        if name is None:
            return 0
        return self.interval_us.get(name, -1)
