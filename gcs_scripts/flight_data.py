"""A flight as arrays, from a flight log (MCAP) or from live telemetry — what the analysis and
the plots work on, whichever the source.

Times are simulated seconds; positions local NED (m), angles rad. A series that the source
does not carry is empty (shape (0, k)): telemetry has no ground truth, for instance.
"""
from __future__ import annotations

import base64
import json
import math
from dataclasses import dataclass, field

import numpy as np

from quadsitl import mission_item as mi
from quadsitl.flightlog import topics
from quadsitl.flightlog.frames import decode_frame
from quadsitl.flightlog.reader import LogContents, LogReadError, read_log
from quadsitl.geodesy import LocalTangentPlane


@dataclass
class Series:
    """Samples at times ``t_s`` (n,) of a quantity ``v`` (n, k)."""
    t_s: np.ndarray
    v: np.ndarray

    @classmethod
    def empty(cls, k: int) -> "Series":
        return cls(np.zeros(0), np.zeros((0, k)))

    @classmethod
    def of(cls, t, v, k: int) -> "Series":
        if not len(t):
            return cls.empty(k)
        t = np.asarray(t, dtype=float)
        v = np.asarray(v, dtype=float).reshape(len(t), k)
        order = np.argsort(t, kind="stable")
        return cls(t[order], v[order])

    def __len__(self) -> int:
        return len(self.t_s)

    def at(self, t_s: np.ndarray) -> np.ndarray:
        """Linearly interpolated onto ``t_s`` (NaN outside the record)."""
        out = np.full((len(t_s), self.v.shape[1]), np.nan)
        if len(self) >= 2:
            for k in range(self.v.shape[1]):
                out[:, k] = np.interp(t_s, self.t_s, self.v[:, k], left=np.nan, right=np.nan)
        return out


@dataclass
class TimelineEntry:
    t_s: float
    kind: str
    text: str


@dataclass
class FlightData:
    source: str                                   # "log" or "telemetry"
    name: str
    pos_ned_m: Series = field(default_factory=lambda: Series.empty(3))      # estimate
    rpy_rad: Series = field(default_factory=lambda: Series.empty(3))
    pos_std_ned_m: Series = field(default_factory=lambda: Series.empty(3))
    truth_pos_ned_m: Series = field(default_factory=lambda: Series.empty(3))
    truth_rpy_rad: Series = field(default_factory=lambda: Series.empty(3))
    pos_sp_ned_m: Series = field(default_factory=lambda: Series.empty(3))
    rpy_sp_rad: Series = field(default_factory=lambda: Series.empty(3))
    motor_cmd: Series = field(default_factory=lambda: Series.empty(4))
    modes: list[tuple[float, str]] = field(default_factory=list)   # (t_s, mode) at changes
    controllers: list[tuple[float, str]] = field(default_factory=list)  # who flew, at changes
    plan_ned_m: list[tuple[float, float, float]] = field(default_factory=list)
    timeline: list[TimelineEntry] = field(default_factory=list)
    topic_counts: dict[str, int] = field(default_factory=dict)
    truncated: bool = False

    @property
    def has_truth(self) -> bool:
        return len(self.truth_pos_ned_m) > 0

    def mode_at(self, t_s: np.ndarray) -> np.ndarray:
        """The flight mode at each time (object array of names; "" before the first)."""
        out = np.full(len(t_s), "", dtype=object)
        for t, mode in self.modes:
            out[t_s >= t] = mode
        return out

    @property
    def duration_end_s(self) -> float:
        """The last sample's time (0 for an empty flight)."""
        ts = [s.t_s[-1] for s in (self.pos_ned_m, self.truth_pos_ned_m, self.pos_sp_ned_m)
              if len(s)]
        return float(max(ts)) if ts else 0.0

    @property
    def duration_s(self) -> float:
        ts = [s.t_s for s in (self.pos_ned_m, self.truth_pos_ned_m, self.pos_sp_ned_m) if len(s)]
        if not ts:
            return 0.0
        return float(max(t[-1] for t in ts) - min(t[0] for t in ts))


# ---- from a flight log ------------------------------------------------------------------------
def _rows(log: LogContents, topic: str) -> list[dict]:
    return [json.loads(m.data) for m in log.messages if m.topic == topic]


def _vec(row: dict, key: str, k: int) -> list[float]:
    v = row.get(key)
    if v is None:
        return [math.nan] * k
    return [math.nan if x is None else float(x) for x in v]


def _attitude_sp(row: dict) -> list[float]:
    """The attitude setpoint of a /control/cascade row: the cascade's own field, or (a status
    logged generically) the composite's Euler setpoint."""
    if "rpy_sp_rad" in row:
        return _vec(row, "rpy_sp_rad", 3)
    comp = (row.get("cascade") or {}).get("composite") or {}
    return _vec(comp, "euler_sp_rad", 3)


def _changes(rows: list[dict], key: str) -> list[tuple[float, str]]:
    """(t_s, value) wherever ``key`` takes a new value."""
    out, last = [], None
    for r in rows:
        if r.get(key) != last:
            last = r.get(key)
            out.append((float(r["t_s"]), str(last)))
    return out


def from_log(path: str) -> FlightData:
    """Read an MCAP flight log (a truncated one too); raises reader.LogReadError for a file
    that is not one."""
    log = read_log(path)
    try:
        return _from_contents(path, log)
    except (ValueError, KeyError, TypeError, IndexError) as exc:
        raise LogReadError(f"{path}: an MCAP file, but not a quadsitl flight log "
                           f"({type(exc).__name__}: {exc})") from None


def _from_contents(path: str, log: LogContents) -> FlightData:
    fd = FlightData("log", path, truncated=log.truncated)
    counts: dict[str, int] = {}
    for m in log.messages:
        counts[m.topic] = counts.get(m.topic, 0) + 1
    fd.topic_counts = counts

    est = _rows(log, topics.ESTIMATOR_STATE)
    t = [r["t_s"] for r in est]
    fd.pos_ned_m = Series.of(t, [_vec(r, "pos_ned_m", 3) for r in est], 3)
    fd.rpy_rad = Series.of(t, [_vec(r, "rpy_rad", 3) for r in est], 3)
    fd.pos_std_ned_m = Series.of(t, [_vec(r, "pos_std_ned_m", 3) for r in est], 3)

    tr = [r for r in _rows(log, topics.TRUTH_STATE)]
    t = [r["t_s"] for r in tr]
    fd.truth_pos_ned_m = Series.of(t, [_vec(r, "pos_ned_m", 3) for r in tr], 3)
    fd.truth_rpy_rad = Series.of(t, [_vec(r, "rpy_rad", 3) for r in tr], 3)
    if len(fd.truth_pos_ned_m) and np.all(np.isnan(fd.truth_pos_ned_m.v)):
        fd.truth_pos_ned_m = Series.empty(3)   # origin never known: no usable truth position

    cas = _rows(log, topics.CONTROL_CASCADE)
    t = [r["t_s"] for r in cas]
    fd.pos_sp_ned_m = Series.of(t, [_vec(r.get("trajectory") or {}, "pos_ned_m", 3)
                                    for r in cas], 3)
    fd.rpy_sp_rad = Series.of(t, [_attitude_sp(r) for r in cas], 3)
    fd.motor_cmd = Series.of(t, [_vec(r, "motor_cmd", 4) for r in cas], 4)
    fd.modes = _changes(cas, "mode")
    fd.controllers = _changes(cas, "controller")

    origin = None
    for r in _rows(log, topics.EVENTS):
        if r.get("kind") == "origin":
            origin = (r.get("lat_deg"), r.get("lon_deg"), r.get("alt_m"))
        fd.timeline.append(TimelineEntry(float(r.get("t_s") or 0.0), str(r.get("kind")),
                                         str(r.get("text"))))
    fd.timeline.extend(_mavlink_timeline(log))
    fd.timeline.sort(key=lambda e: e.t_s)

    plans = _rows(log, topics.MISSION_PLAN)
    if plans:
        fd.plan_ned_m = [tuple(it["pos_ned_m"]) for it in plans[-1]["items"]
                         if it.get("pos_ned_m") is not None]
    elif origin is not None and None not in origin:
        fd.plan_ned_m = _plan_from_mission_items(log, origin)
    return fd


SAME_MESSAGE_S = 0.05   # one message on two links: its copies' log times differ by less
# The quoted names: a cheap test before any JSON or MAVLink decoding (base64 has no '_').
_TIMELINE_MESSAGES = (b'"MISSION_CURRENT"', b'"MISSION_ITEM_REACHED"', b'"COMMAND_LONG"',
                      b'"COMMAND_ACK"')


def _mavlink_timeline(log: LogContents) -> list[TimelineEntry]:
    """Mission progress and commands from the recorded MAVLink frames (decoded lazily: only
    frames of these types; a message sent on two links counts once, though the links' queues
    may put up to a few ticks between the two copies)."""
    out: list[TimelineEntry] = []
    seen: dict = {}
    last_current = None
    for m in log.messages:
        if not m.topic.startswith(topics.MAVLINK_PREFIX):
            continue
        if not any(tag in m.data for tag in _TIMELINE_MESSAGES):
            continue
        row = json.loads(m.data)
        msg = decode_frame(base64.b64decode(row["raw_b64"]))
        if msg is None:
            continue
        t_s = m.log_time_ns * 1e-9
        kind = msg.get_type()
        if kind == "MISSION_CURRENT":
            if msg.seq == last_current:
                continue
            last_current = msg.seq
            text = f"current item {msg.seq}"
        elif kind == "MISSION_ITEM_REACHED":
            text = f"reached item {msg.seq}"
        elif kind == "COMMAND_LONG" and m.topic.endswith("/in"):
            text = f"command {_enum_name('MAV_CMD', msg.command)} {_params(msg)}"
        elif kind == "COMMAND_ACK" and m.topic.endswith("/out"):
            text = (f"ack {_enum_name('MAV_CMD', msg.command)}: "
                    f"{_enum_name('MAV_RESULT', msg.result)}")
        else:
            continue
        key = (kind, text)
        if t_s - seen.get(key, -1e9) < SAME_MESSAGE_S:
            continue
        seen[key] = t_s
        out.append(TimelineEntry(t_s, kind.lower(), text))
    return out


def _enum_name(enum: str, value: int) -> str:
    from pymavlink.dialects.v20 import common as mavlink2
    e = mavlink2.enums.get(enum, {}).get(value)
    return e.name if e is not None else str(value)


def _params(msg) -> str:
    p = [msg.param1, msg.param2, msg.param3, msg.param4]
    while p and p[-1] == 0:
        p.pop()
    return "(" + ", ".join(f"{v:g}" for v in p) + ")"


def _plan_from_mission_items(log: LogContents, origin) -> list[tuple[float, float, float]]:
    """The last uploaded mission (MISSION_ITEM_INT into the vehicle) in NED — the fallback
    when the log has no /mission/plan. Relative altitudes are taken relative to the origin."""
    ltp = LocalTangentPlane(*origin)
    items: dict[int, object] = {}
    for m in log.messages:
        if m.topic.startswith(topics.MAVLINK_PREFIX) and m.topic.endswith("/in") \
                and b'"MISSION_ITEM_INT"' in m.data:
            msg = decode_frame(base64.b64decode(json.loads(m.data)["raw_b64"]))
            if msg is not None and getattr(msg, "mission_type", 0) == 0:
                items[msg.seq] = mi.MissionItem.from_message(msg)
    out = []
    for seq in sorted(items):
        it = items[seq]
        if it.frame not in mi.GLOBAL_FRAMES or (it.x == 0 and it.y == 0):
            continue
        alt = it.z + (origin[2] if it.frame in mi.RELATIVE_ALT_FRAMES else 0.0)
        out.append(tuple(ltp.ned_from_geodetic(it.lat_deg, it.lon_deg, alt)))
    return out
