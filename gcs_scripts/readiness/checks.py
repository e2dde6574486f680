"""The readiness checks that command no motion, against any MAVLink vehicle (PX4, ArduPilot,
this SITL). Each takes the ``Session`` and returns a CheckResult whose message names the
cause when it is not a pass. What the vehicle had before a check (a parameter, its stored
mission) is put back afterwards."""
from __future__ import annotations

import math
import statistics
import struct
import time
from collections import Counter
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink2

from gcs_scripts import mission_client, param_client
from gcs_scripts.link import ANY, Link, LinkError, command_long
from gcs_scripts.readiness.profile import Profile
from gcs_scripts.readiness.result import FAIL, PASS, SKIP, WARN, CheckResult
from quadsitl.geofence import Geofence, zones_from_items   # pure geometry, no vehicle code
from quadsitl.mission_item import MISSION_TYPE_FENCE, MissionItem

M = mavlink2
MAV_CMD_UNSUPPORTED_PROBE = 31337      # no dialect defines it: every autopilot must NACK it
PX4, ARDUPILOT = M.MAV_AUTOPILOT_PX4, M.MAV_AUTOPILOT_ARDUPILOTMEGA
SENSORS = {"gyro": M.MAV_SYS_STATUS_SENSOR_3D_GYRO,
           "accelerometer": M.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
           "magnetometer": M.MAV_SYS_STATUS_SENSOR_3D_MAG,
           "barometer": M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
           "GPS": M.MAV_SYS_STATUS_SENSOR_GPS}
# Failsafe parameters per autopilot: kind → (name, {value: "none" or "warning only"}).
FAILSAFE_PARAMS = {
    PX4: {"datalink": ("NAV_DLL_ACT", {0: "none"}),
          "battery": ("COM_LOW_BAT_ACT", {0: "warning only"}),
          "geofence": ("GF_ACTION", {0: "none", 1: "warning only"})},
    ARDUPILOT: {"datalink": ("FS_GCS_ENABLE", {0: "none"}),
                "battery": ("BATT_FS_LOW_ACT", {0: "none"}),
                "geofence": ("FENCE_ACTION", {0: "report only"})},
}


@dataclass
class Heard:
    wall_s: float
    msg: object


@dataclass
class Session:
    link: Link
    profile: Profile
    url: str
    heard: list = field(default_factory=list)   # everything from the vehicle while listening
    autopilot: int = 0

    def latest(self, type_: str):
        for h in reversed(self.heard):
            if h.msg.get_type() == type_:
                return h.msg
        return None

    def listen(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            m = self.link.recv(ANY, min(left, 0.2))
            if m is not None:
                self.heard.append(Heard(time.monotonic(), m))


def _timed(fn):
    def run(s: Session) -> CheckResult:
        t0 = time.monotonic()
        try:
            r = fn(s)
        except (LinkError, param_client.ParamError, mission_client.MissionTransferError) as exc:
            r = CheckResult(fn.__name__.removeprefix("check_"), FAIL, str(exc))
        r.duration_s = time.monotonic() - t0
        return r
    run.__name__ = fn.__name__
    return run


def _rate_hz(s: Session, type_: str) -> float:
    times = [h.wall_s for h in s.heard if h.msg.get_type() == type_]
    if len(times) < 2:
        return 0.0 if not times else 1.0 / max(s.profile.listen_s, 1e-3)
    return (len(times) - 1) / (times[-1] - times[0])


# ---- from listening -------------------------------------------------------------------------
@_timed
def check_heartbeat(s: Session) -> CheckResult:
    hbs = [h.msg for h in s.heard if h.msg.get_type() == "HEARTBEAT"]
    if not hbs:
        return CheckResult("heartbeat", FAIL, "no HEARTBEAT while listening")
    hb = hbs[-1]
    hz = _rate_hz(s, "HEARTBEAT")
    ev = {"rate_hz": hz, "type": hb.type, "autopilot": hb.autopilot,
          "sysid": hb.get_srcSystem(), "compid": hb.get_srcComponent(),
          "mavlink_version": hb.mavlink_version}
    p = s.profile
    if not p.heartbeat_min_hz <= hz <= p.heartbeat_max_hz:
        return CheckResult("heartbeat", FAIL, f"HEARTBEAT at {hz:.2f} Hz, expected "
                           f"{p.heartbeat_min_hz:g}–{p.heartbeat_max_hz:g} Hz", ev)
    kinds = {hb.type for hb in hbs}
    if len(kinds) > 1:
        return CheckResult("heartbeat", FAIL, f"the vehicle's MAV_TYPE changes: {sorted(kinds)}",
                           ev)
    name = M.enums["MAV_AUTOPILOT"][hb.autopilot].name if hb.autopilot in M.enums[
        "MAV_AUTOPILOT"] else str(hb.autopilot)
    return CheckResult("heartbeat", PASS, f"{hz:.2f} Hz, system {hb.get_srcSystem()} component "
                       f"{hb.get_srcComponent()}, {name}, type {hb.type}", ev)


@_timed
def check_mavlink2_signing(s: Session) -> CheckResult:
    msgs = [h.msg for h in s.heard]
    if not msgs:
        return CheckResult("mavlink2_signing", FAIL, "nothing heard")
    v1 = sum(1 for m in msgs if m.get_msgbuf()[:1] != b"\xfd")
    signed = sum(1 for m in msgs if m.get_signed())
    ev = {"frames": len(msgs), "mavlink1_frames": v1, "signed_frames": signed}
    if v1:
        return CheckResult("mavlink2_signing", FAIL, f"{v1} of {len(msgs)} frames are MAVLink 1",
                           ev)
    if s.profile.signing_required and signed < len(msgs):
        return CheckResult("mavlink2_signing", FAIL,
                           f"signing required but {len(msgs) - signed} frames unsigned", ev)
    state = "signed" if signed == len(msgs) else "unsigned"
    return CheckResult("mavlink2_signing", PASS if state == "signed" or not signed else WARN,
                       f"MAVLink 2, {state}", ev)


@_timed
def check_telemetry_rates(s: Session) -> CheckResult:
    got = {name: _rate_hz(s, name) for name in s.profile.telemetry_hz}
    low = [f"{n} {got[n]:.1f} Hz < {want:g} Hz" for n, want in s.profile.telemetry_hz.items()
           if got[n] < want]
    ev = {"measured_hz": got, "required_hz": dict(s.profile.telemetry_hz)}
    if low:
        return CheckResult("telemetry_rates", FAIL, "too slow: " + "; ".join(low), ev)
    return CheckResult("telemetry_rates", PASS, ", ".join(f"{n} {v:.1f} Hz"
                                                          for n, v in got.items()), ev)


@_timed
def check_sys_status(s: Session) -> CheckResult:
    st = s.latest("SYS_STATUS")
    if st is None:
        return CheckResult("sys_status", FAIL, "no SYS_STATUS while listening")
    present, enabled, health = (st.onboard_control_sensors_present,
                                st.onboard_control_sensors_enabled,
                                st.onboard_control_sensors_health)
    bad = [name for name, bit in SENSORS.items()
           if present & bit and enabled & bit and not health & bit]
    missing = [name for name, bit in SENSORS.items() if not present & bit]
    prearm_bit = M.MAV_SYS_STATUS_PREARM_CHECK
    prearm = None if not present & prearm_bit else bool(health & prearm_bit)
    texts = [t for _, t in s.link.statustexts if "Preflight" in t or "denied" in t.lower()]
    ev = {"unhealthy": bad, "not_present": missing, "prearm_ok": prearm,
          "battery_remaining_pct": st.battery_remaining, "reasons": texts[-5:]}
    if bad:
        return CheckResult("sys_status", FAIL, "unhealthy: " + ", ".join(bad), ev)
    if prearm is False:
        why = f" ({texts[-1]})" if texts else ""
        return CheckResult("sys_status", FAIL, f"pre-arm checks failing{why}", ev)
    note = f"; not reported: {', '.join(missing)}" if missing else ""
    return CheckResult("sys_status", WARN if missing else PASS,
                       f"sensors healthy, pre-arm {'ok' if prearm else 'not reported'}{note}", ev)


@_timed
def check_estimator(s: Session) -> CheckResult:
    es = s.latest("ESTIMATOR_STATUS")
    if es is None:
        return CheckResult("estimator", WARN, "no ESTIMATOR_STATUS heard (not streamed?)")
    need = {"attitude": M.ESTIMATOR_ATTITUDE, "horizontal velocity": M.ESTIMATOR_VELOCITY_HORIZ,
            "absolute horizontal position": M.ESTIMATOR_POS_HORIZ_ABS}
    missing = [n for n, bit in need.items() if not es.flags & bit]
    ratios = {"velocity": es.vel_ratio, "horizontal position": es.pos_horiz_ratio,
              "vertical position": es.pos_vert_ratio, "magnetometer": es.mag_ratio}
    high = [f"{n} {v:.2f}" for n, v in ratios.items() if v >= 1.0]
    ev = {"flags": es.flags, "ratios": ratios}
    if es.flags & M.ESTIMATOR_CONST_POS_MODE:
        missing.append("position (constant-position mode)")
    if missing:
        return CheckResult("estimator", FAIL, "estimate lacks " + ", ".join(missing), ev)
    if high:
        return CheckResult("estimator", FAIL, "innovation test ratios ≥ 1: " + ", ".join(high), ev)
    return CheckResult("estimator", PASS, "attitude, velocity and position valid; test ratios "
                       + ", ".join(f"{v:.2f}" for v in ratios.values()), ev)


@_timed
def check_home(s: Session) -> CheckResult:
    home = s.latest("HOME_POSITION")
    if home is None:
        s.link.mav.command_long_send(s.link.target_system, s.link.target_component,
                                     M.MAV_CMD_REQUEST_MESSAGE, 0,
                                     M.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
        home = s.link.recv("HOME_POSITION", 3.0)
    if home is None:
        return CheckResult("home", FAIL, "no HOME_POSITION (not set, or not sent)")
    pos = s.latest("GLOBAL_POSITION_INT")
    ev = {"lat_deg": home.latitude * 1e-7, "lon_deg": home.longitude * 1e-7,
          "alt_m": home.altitude * 1e-3}
    if pos is None:
        return CheckResult("home", WARN, "home set; no GLOBAL_POSITION_INT to compare", ev)
    d = _distance_m(home.latitude * 1e-7, home.longitude * 1e-7, pos.lat * 1e-7, pos.lon * 1e-7)
    ev["distance_from_vehicle_m"] = d
    if d > s.profile.home_max_distance_m:
        return CheckResult("home", FAIL, f"home is {d:.0f} m from the vehicle "
                           f"(> {s.profile.home_max_distance_m:g} m)", ev)
    if abs(home.latitude) < 10 and abs(home.longitude) < 10:
        return CheckResult("home", FAIL, "home at 0°, 0°: not a real position", ev)
    fence = mission_client.download(s.link, MISSION_TYPE_FENCE)
    ev["fence_items"] = len(fence)
    if fence:
        lat0, lon0 = home.latitude, home.longitude

        def to_ne(it):
            return ((it.x - lat0) * 0.0111195,
                    (it.y - lon0) * 0.0111195 * math.cos(math.radians(lat0 * 1e-7)))
        why = Geofence(zones_from_items(fence, to_ne)).breach((0.0, 0.0, 0.0), None)
        if why:
            return CheckResult("home", FAIL, f"home is outside its own geofence ({why})", ev)
    return CheckResult("home", PASS, f"home {d:.1f} m from the vehicle"
                       + (f", inside the {len(fence)}-item fence" if fence else ""), ev)


def _distance_m(lat1, lon1, lat2, lon2) -> float:
    k = 111_195.0
    return math.hypot((lat2 - lat1) * k, (lon2 - lon1) * k * math.cos(math.radians(lat1)))


# ---- asking ---------------------------------------------------------------------------------
@_timed
def check_capabilities(s: Session) -> CheckResult:
    link = s.link
    ack = command_long(link, M.MAV_CMD_REQUEST_MESSAGE, (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,))
    av = link.recv("AUTOPILOT_VERSION", 3.0) if ack.accepted else None
    if av is None:
        command_long(link, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, (1,))
        av = link.recv("AUTOPILOT_VERSION", 3.0)
    if av is None:
        return CheckResult("capabilities", FAIL, "no AUTOPILOT_VERSION on request")
    have = {e.name.removeprefix("MAV_PROTOCOL_CAPABILITY_")
            for bit, e in M.enums["MAV_PROTOCOL_CAPABILITY"].items()
            if bit and av.capabilities & bit and not e.name.endswith("_ENUM_END")}
    missing = [c for c in s.profile.capabilities if c not in have]
    fw = av.flight_sw_version
    ev = {"capabilities": sorted(have), "missing": missing,
          "flight_sw_version": f"{fw >> 24 & 255}.{fw >> 16 & 255}.{fw >> 8 & 255}"}
    if missing:
        return CheckResult("capabilities", FAIL, "missing: " + ", ".join(missing), ev)
    return CheckResult("capabilities", PASS, f"firmware {ev['flight_sw_version']}, has "
                       + ", ".join(s.profile.capabilities), ev)


def _pick_param(s: Session, params) -> param_client.ParamValue | None:
    want = s.profile.round_trip_param
    for p in params:
        if p.name == want:
            return p
    if want:
        return None
    return next((p for p in params if p.param_type == M.MAV_PARAM_TYPE_REAL32), None)


def _other_value(v: float) -> float:
    """A nearby value that survives float32 and stays within any sane bounds of ``v``."""
    new = v * 1.1 if v != 0 else 0.1
    return struct.unpack("<f", struct.pack("<f", new))[0]


@_timed
def check_param_round_trip(s: Session) -> CheckResult:
    link = s.link
    t0 = time.monotonic()
    params = param_client.list_all(link)
    list_s = time.monotonic() - t0
    p = _pick_param(s, params)
    ev = {"count": len(params), "list_s": list_s}
    if p is None:
        return CheckResult("param_round_trip", FAIL, f"{len(params)} parameters but no "
                           f"{s.profile.round_trip_param or 'float parameter'} to set", ev)
    new = _other_value(p.value)
    try:
        got = param_client.set_value(link, p.name, new, p.param_type)
        back = param_client.read(link, p.name)
    finally:
        param_client.set_value(link, p.name, p.value, p.param_type)
    ev.update(name=p.name, old=p.value, set=new, read_back=back.value)
    if not param_client.same_value(back.value, new, p.param_type) or \
            not param_client.same_value(got.value, new, p.param_type):
        return CheckResult("param_round_trip", FAIL, f"{p.name}: set {new:g}, read back "
                           f"{back.value:g}", ev)
    restored = param_client.read(link, p.name)
    if not param_client.same_value(restored.value, p.value, p.param_type):
        return CheckResult("param_round_trip", FAIL, f"{p.name}: not restored to {p.value:g}",
                           ev)
    return CheckResult("param_round_trip", PASS, f"{len(params)} parameters in {list_s:.2f} s; "
                       f"{p.name} set, read back and restored", ev)


@_timed
def check_param_persistence(s: Session) -> CheckResult:
    """Set a parameter, reboot (PREFLIGHT_REBOOT_SHUTDOWN), read it back, restore it."""
    link = s.link
    p = _pick_param(s, param_client.list_all(link))
    if p is None:
        return CheckResult("param_persistence", FAIL, "no parameter to test with")
    new = _other_value(p.value)
    param_client.set_value(link, p.name, new, p.param_type)
    try:
        _reboot(s)
        after = param_client.read(link, p.name, timeout_s=2.0, retries=5)
    finally:
        param_client.set_value(link, p.name, p.value, p.param_type)
    ev = {"name": p.name, "set": new, "after_reboot": after.value}
    if not param_client.same_value(after.value, new, p.param_type):
        return CheckResult("param_persistence", FAIL, f"{p.name} did not persist across a "
                           f"reboot: set {new:g}, {after.value:g} after", ev)
    return CheckResult("param_persistence", PASS, f"{p.name} kept across a reboot", ev)


def _reboot(s: Session, timeout_s: float = 60.0) -> None:
    ack = command_long(s.link, M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, (1,))
    if not ack.accepted:
        raise LinkError(f"reboot refused: {ack.result_name}")
    time.sleep(1.0)
    if s.link.recv("HEARTBEAT", timeout_s) is None:
        raise LinkError("no HEARTBEAT after the reboot")
    s.link.recv("SYS_STATUS", 5.0)


def _test_mission(s: Session) -> list[MissionItem]:
    """Five waypoints 20–60 m from home at 10–14 m: uploaded and read back, never flown."""
    home = s.latest("HOME_POSITION") or s.latest("GLOBAL_POSITION_INT")
    lat, lon = (home.latitude, home.longitude) if hasattr(home, "latitude") else \
        (home.lat, home.lon)
    frame = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    return [MissionItem(i, frame, M.MAV_CMD_NAV_WAYPOINT, param1=float(i % 2), param2=2.0,
                        x=lat + 180 * (i + 2), y=lon + 90 * (i - 2), z=10.0 + i)
            for i in range(5)]


def _key(it: MissionItem) -> tuple:
    def f32(v):
        return struct.unpack("<f", struct.pack("<f", v))[0]

    return (it.seq, it.frame, it.command, it.autocontinue, f32(it.param1), f32(it.param2),
            f32(it.param3), f32(it.param4), int(it.x), int(it.y), f32(it.z))


@_timed
def check_mission_round_trip(s: Session) -> CheckResult:
    link = s.link
    if s.latest("HOME_POSITION") is None and s.latest("GLOBAL_POSITION_INT") is None:
        return CheckResult("mission_round_trip", SKIP, "no position known to place a mission")
    before = mission_client.download(link)
    plan = _test_mission(s)
    try:
        mission_client.upload(link, plan)
        got = mission_client.download(link)
        mission_client.clear(link)
        cleared = mission_client.download(link)
    finally:
        if before:
            mission_client.upload(link, before)
    ev = {"uploaded": len(plan), "downloaded": len(got), "after_clear": len(cleared),
          "restored": len(before)}
    if len(got) != len(plan):
        missing = sorted({it.seq for it in plan} - {it.seq for it in got})
        return CheckResult("mission_round_trip", FAIL, f"uploaded {len(plan)} items, downloaded "
                           f"{len(got)} (missing {missing})", ev)
    diff = [a.seq for a, b in zip(plan, got) if _key(a) != _key(b)]
    if diff:
        return CheckResult("mission_round_trip", FAIL, f"items {diff} differ after the round trip",
                           ev)
    if cleared:
        return CheckResult("mission_round_trip", FAIL, f"{len(cleared)} items left after clear",
                           ev)
    return CheckResult("mission_round_trip", PASS, f"{len(plan)} items uploaded and downloaded "
                       "identical, then cleared; the vehicle's own mission put back", ev)


@_timed
def check_command_acks(s: Session) -> CheckResult:
    link = s.link
    probe = command_long(link, MAV_CMD_UNSUPPORTED_PROBE, (), timeout_s=1.0, retries=1)
    ev = {"unknown_command_result": probe.result_name}
    if probe.result != M.MAV_RESULT_UNSUPPORTED:
        return CheckResult("command_acks", FAIL, f"an unknown command was answered "
                           f"{probe.result_name}, not UNSUPPORTED", ev)
    # A retransmission (confirmation 1) of a command already executed must only be re-ACKed.
    link.drain()
    for confirmation in (0, 1):
        link.mav.command_long_send(link.target_system, link.target_component,
                                   M.MAV_CMD_REQUEST_MESSAGE, confirmation,
                                   M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    seen = Counter()
    end = time.monotonic() + 1.5
    while time.monotonic() < end:
        m = link.recv({"COMMAND_ACK", "AUTOPILOT_VERSION"}, 0.1)
        if m is not None and (m.get_type() == "AUTOPILOT_VERSION"
                              or m.command == M.MAV_CMD_REQUEST_MESSAGE):
            seen[m.get_type()] += 1
    ev.update(acks=seen["COMMAND_ACK"], executions=seen["AUTOPILOT_VERSION"])
    if seen["COMMAND_ACK"] != 2:
        return CheckResult("command_acks", FAIL, f"{seen['COMMAND_ACK']} COMMAND_ACKs for a "
                           "command and its retransmission (expected 2)", ev)
    if seen["AUTOPILOT_VERSION"] != 1:
        return CheckResult("command_acks", FAIL, f"a retransmitted command ran "
                           f"{seen['AUTOPILOT_VERSION']} times (expected once)", ev)
    return CheckResult("command_acks", PASS, "unknown command NACKed UNSUPPORTED; a "
                       "retransmission re-ACKed, not re-executed", ev)


@_timed
def check_timesync(s: Session) -> CheckResult:
    link = s.link
    rtts = []
    for _ in range(5):
        ts1 = time.monotonic_ns()
        link.mav.timesync_send(0, ts1)
        m = link.recv("TIMESYNC", 1.0, lambda m, ts1=ts1: m.ts1 == ts1 and m.tc1 != 0)
        if m is not None:
            rtts.append((time.monotonic_ns() - ts1) * 1e-6)
    ev = {"rtt_ms": rtts}
    if not rtts:
        return CheckResult("timesync", FAIL, "no TIMESYNC answers")
    med = statistics.median(rtts)
    ev["median_ms"] = med
    if med > s.profile.max_rtt_ms:
        return CheckResult("timesync", FAIL, f"round trip {med:.1f} ms > "
                           f"{s.profile.max_rtt_ms:g} ms", ev)
    return CheckResult("timesync", PASS, f"round trip median {med:.2f} ms ({len(rtts)}/5 "
                       "answered)", ev)


@_timed
def check_failsafes(s: Session) -> CheckResult:
    table = FAILSAFE_PARAMS.get(s.autopilot)
    if table is None:
        return CheckResult("failsafes", SKIP, f"failsafe parameters of autopilot {s.autopilot} "
                           "unknown")
    problems, weak, ev = [], [], {}
    for kind in s.profile.failsafes:
        name, bad = table[kind]
        value = int(round(param_client.read(s.link, name).value))
        ev[name] = value
        if value in bad:
            (weak if bad[value] in ("warning only", "report only") else problems).append(
                f"{kind} ({name} = {value}: {bad[value]})")
    if s.autopilot == PX4 and "geofence" in s.profile.failsafes:
        fence = len(mission_client.download(s.link, MISSION_TYPE_FENCE))
        dist = param_client.read(s.link, "GF_MAX_HOR_DIST").value
        ev.update(fence_items=fence, GF_MAX_HOR_DIST=dist)
        if fence == 0 and dist <= 0:
            weak.append("geofence (no fence uploaded and GF_MAX_HOR_DIST = 0)")
    if problems:
        return CheckResult("failsafes", FAIL, "set to none: " + "; ".join(problems), ev)
    if weak:
        return CheckResult("failsafes", WARN, "; ".join(weak), ev)
    return CheckResult("failsafes", PASS, ", ".join(f"{k}={v}" for k, v in ev.items()), ev)
