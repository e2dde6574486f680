"""End to end: a 12-waypoint mission flown by the real processes (lockstep at max speed, EKF
on) with a DO_JUMP repeat, DO_CHANGE_SPEED, NAV_LOITER_TIME, NAV_LOITER_TURNS, DO_SET_HOME, a
pause (HOLD) and resume, and a landing that disarms. Judged on the simulator's ground truth
and the vehicle's own LOCAL_POSITION_NED: every waypoint passed within its acceptance radius,
MISSION_ITEM_REACHED for every item (the jumped ones again), pass-through waypoints flown at
speed, a waypoint with a hold time stopped at."""
from __future__ import annotations

import math

import pytest

from quadsitl.modes import FlightMode
from quadsitl import mission_item as mi
from quadsitl.geodesy import LocalTangentPlane
from simulator.node import DEFAULT_HOME
from tests.stack import MAV, Vehicle

pytestmark = [pytest.mark.integration, pytest.mark.slow]
NAN = float("nan")
GRA = MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
MIS = MAV.MAV_FRAME_MISSION
ALT_M = 10.0
CRUISE_MPS = 5.0          # MPC_XY_CRUISE default
SLOW_MPS = 3.0            # the mission's DO_CHANGE_SPEED
ACC_RAD_M = 2.0           # NAV_ACC_RAD default
ORBIT = (0.0, 40.0)       # NAV_LOITER_TURNS centre (north, east from home), radius 5 m, CW
ORBIT_R_M = 5.0

# (command, north, east, param1..4) — north/east in metres from home.
PLAN = [
    (mi.NAV_TAKEOFF, 0, 0, 0, 0, 0, NAN),                      # 0
    (mi.NAV_WAYPOINT, 25, 0, 0, 0, 0, NAN),                    # 1  pass (37° turn)
    (mi.NAV_WAYPOINT, 45, 15, 0, 0, 0, NAN),                   # 2  pass
    (mi.NAV_WAYPOINT, 70, 15, 0, 0, 0, NAN),                   # 3  pass
    (mi.NAV_WAYPOINT, 90, 0, 2, 0, 0, NAN),                    # 4  hold 2 s: stops
    (mi.DO_JUMP, None, None, 1, 1, 0, 0),                      # 5  back to 1, once
    (mi.DO_CHANGE_SPEED, None, None, 1, SLOW_MPS, -1, 0),      # 6
    (mi.NAV_WAYPOINT, 90, 30, 0, 0, 0, NAN),                   # 7
    (mi.NAV_WAYPOINT, 80, 50, 0, 0, 0, NAN),                   # 8  pass (27° turn)
    (mi.NAV_WAYPOINT, 60, 55, 0, 0, 0, NAN),                   # 9  (paused on the way)
    (mi.NAV_LOITER_TIME, 40, 50, 3, 0, 0, 0),                  # 10 loiter 3 s
    (mi.NAV_WAYPOINT, 20, 50, 0, 0, 0, NAN),                   # 11
    (mi.NAV_LOITER_TURNS, *ORBIT, 1, 0, ORBIT_R_M, 0),         # 12 one turn, clockwise
    (mi.NAV_WAYPOINT, 5, 20, 0, 0, 0, NAN),                    # 13
    (mi.NAV_WAYPOINT, 15, 5, 0, 0, 0, NAN),                    # 14
    (mi.NAV_WAYPOINT, 10, -10, 0, 3.0, 0, NAN),                # 15 acceptance radius 3 m
    (mi.NAV_WAYPOINT, 0, -5, 1, 0, 0, NAN),                    # 16 hold 1 s
    (mi.DO_SET_HOME, None, None, 1, 0, 0, 0),                  # 17 home here
    (mi.NAV_LAND, 0, -5, 0, 0, 0, NAN),                        # 18
]
PAUSE_AFTER = 8           # pause on the way to item 9, resume, item 9 must follow
EXPECTED_REACHED = [0, 1, 2, 3, 4, 5, 1, 2, 3, 4, 5, *range(6, 19)]


def build_items(home_ltp: LocalTangentPlane) -> list[mi.MissionItem]:
    items = []
    for seq, (cmd, n, e, p1, p2, p3, p4) in enumerate(PLAN):
        if n is None:
            items.append(mi.MissionItem(seq, MIS, cmd, param1=p1, param2=p2, param3=p3,
                                        param4=p4))
            continue
        lat, lon, _ = home_ltp.geodetic_from_ned(n, e, 0.0)
        z = 0.0 if cmd == mi.NAV_LAND else ALT_M
        items.append(mi.MissionItem(seq, GRA, cmd, param1=p1, param2=p2, param3=p3, param4=p4,
                                    x=round(lat * 1e7), y=round(lon * 1e7), z=z))
    return items


def upload(v: Vehicle, items, timeout_s: float = 30.0) -> int:
    """The GCS side of the mission upload; the MISSION_ACK result."""
    i = len(v.log)
    v.gcs.mav.mission_count_send(v.sysid, 1, len(items), MAV.MAV_MISSION_TYPE_MISSION)

    def step():
        nonlocal i
        while i < len(v.log):
            m = v.log[i]
            i += 1
            if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                v.gcs.mav.mission_item_int_send(v.sysid, 1, **items[m.seq].to_message_fields())
            elif m.get_type() == "MISSION_ACK":
                return m
        return None

    return v.wait(step, timeout_s, "MISSION_ACK").type


def set_mode(v: Vehicle, mode: FlightMode) -> int:
    main, sub = mode.value
    return v.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)


def truth_speed(truth, t0_s: float, t1_s: float) -> list[float]:
    """Horizontal ground speeds from the truth track between t0 and t1 (finite differences)."""
    out = []
    for a, b in zip(truth, truth[1:]):
        if t0_s <= a[0] <= t1_s and b[0] > a[0]:
            out.append(math.hypot(b[1] - a[1], b[2] - a[2]) / (b[0] - a[0]))
    return out


def test_twelve_waypoint_mission_with_jump_loiters_speed_change_pause_and_landing(
        vehicle_factory):
    v = vehicle_factory()
    for msg_id, interval_us in ((MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20_000),
                                (MAV.MAVLINK_MSG_ID_HEARTBEAT, 100_000),
                                (MAV.MAVLINK_MSG_ID_HOME_POSITION, 200_000)):
        assert v.command(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us) \
            == MAV.MAV_RESULT_ACCEPTED
    v.wait_prearm_ok()
    home = v.wait_message("HOME_POSITION", timeout_s=30)
    home_ltp = LocalTangentPlane(home.latitude * 1e-7, home.longitude * 1e-7,
                                 home.altitude * 1e-3)
    home_xyz = (home.x, home.y, home.z)
    truth_ltp = LocalTangentPlane(*DEFAULT_HOME)
    items = build_items(home_ltp)
    assert sum(it.command == mi.NAV_WAYPOINT for it in items) == 12
    assert upload(v, items) == MAV.MAV_MISSION_ACCEPTED

    assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_ACCEPTED
    start = len(v.log)
    assert v.command(MAV.MAV_CMD_MISSION_START, 0, len(items) - 1) == MAV.MAV_RESULT_ACCEPTED

    # Pause on the way to item 9, hold 4 s, resume: the same item goes on.
    v.wait_message("MISSION_ITEM_REACHED", lambda m: m.seq == PAUSE_AFTER, since=start,
                   timeout_s=600)
    v.fly_for(1.5)
    assert set_mode(v, FlightMode.LOITER) == MAV.MAV_RESULT_ACCEPTED
    paused = v.fly_for(4.0)
    cur = v.wait_message("MISSION_CURRENT")
    assert cur.seq == PAUSE_AFTER + 1 and cur.mission_state == MAV.MISSION_STATE_PAUSED
    assert truth_speed(paused, paused[-1][0] - 1.0, paused[-1][0])[-1] < 0.3  # held still
    # Paused at speed, it brakes into a stop ahead (PX4's braking distance), not back to
    # where the pause came: along its course it gives back less than half a metre.
    (t0, n0, e0, _), (t1, n1, e1, _) = paused[0], paused[1]
    speed0 = math.hypot(n1 - n0, e1 - e0) / (t1 - t0)
    assert speed0 > 2.0
    un, ue = (n1 - n0) / (speed0 * (t1 - t0)), (e1 - e0) / (speed0 * (t1 - t0))
    along = [(n - n0) * un + (e - e0) * ue for _, n, e, _ in paused]
    assert max(along) - along[-1] < 0.5 and along[-1] > 0.5 * speed0 ** 2 / (2 * 3.0)
    assert set_mode(v, FlightMode.MISSION) == MAV.MAV_RESULT_ACCEPTED
    cur = v.wait_message("MISSION_CURRENT", lambda m: m.mission_state
                         == MAV.MISSION_STATE_ACTIVE)
    assert cur.seq == PAUSE_AFTER + 1

    v.wait(lambda: not v.armed, 900, "landing and disarm")
    log = v.log[start:]

    # ---- MISSION_ITEM_REACHED, every item, the jumped ones twice -------------------------
    # (log index, message): pymavlink messages compare by content, so keep the places.
    reached = [(k, m) for k, m in enumerate(log) if m.get_type() == "MISSION_ITEM_REACHED"]
    assert [m.seq for _, m in reached] == EXPECTED_REACHED
    assert "Mission finished" in v.texts

    # ---- modes: MISSION, paused in HOLD, MISSION again, disarmed on the ground ----------
    modes = []
    for m in log:
        if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and (
                not modes or modes[-1] != m.custom_mode):
            modes.append(m.custom_mode)
    assert modes[-3:] == [FlightMode.MISSION.custom_mode, FlightMode.LOITER.custom_mode,
                          FlightMode.MISSION.custom_mode], modes
    landed = v.wait_message("EXTENDED_SYS_STATE")
    assert landed.landed_state == MAV.MAV_LANDED_STATE_ON_GROUND
    assert abs(v.truth_alt_m()) < 0.1

    # ---- each waypoint within its acceptance radius, by estimate and by truth -----------
    # The estimate: the last LOCAL_POSITION_NED before each MISSION_ITEM_REACHED (50 Hz);
    # the truth: the simulator's position at that time.
    lpos_t = [(k, m) for k, m in enumerate(log) if m.get_type() == "LOCAL_POSITION_NED"]
    truth = v.truth
    speeds_at_pass = {}
    for k, r in reached:
        item = items[r.seq]
        if item.command != mi.NAV_WAYPOINT:
            continue
        est = [m for j, m in lpos_t if j < k][-1]
        lat, lon = item.x * 1e-7, item.y * 1e-7
        n, e, _ = home_ltp.ned_from_geodetic(lat, lon, home_ltp.home_alt_m)
        wp_est = (home_xyz[0] + n, home_xyz[1] + e, home_xyz[2] - ALT_M)
        radius = item.param2 if item.param2 > 0 else ACC_RAD_M
        d_est = math.hypot(est.x - wp_est[0], est.y - wp_est[1])
        assert d_est <= radius + 0.15, (r.seq, d_est)   # + 50 Hz sampling at 5 m/s
        assert abs(est.z - wp_est[2]) <= 0.8, (r.seq, est.z)   # NAV_MC_ALT_RAD
        tn, te, _ = truth_ltp.ned_from_geodetic(lat, lon, DEFAULT_HOME[2])
        t_s = est.time_boot_ms * 1e-3
        tr = min(truth, key=lambda s: abs(s[0] - t_s))
        assert abs(tr[0] - t_s) < 0.05
        d_truth = math.hypot(tr[1] - tn, tr[2] - te)
        # The truth is within the radius give or take the estimator's error at that moment
        # (GPS error, metre-ish): the estimate placed in the truth frame against the truth.
        e_lat, e_lon, _ = home_ltp.geodetic_from_ned(est.x - home_xyz[0], est.y - home_xyz[1],
                                                     0.0)
        en, ee, _ = truth_ltp.ned_from_geodetic(e_lat, e_lon, DEFAULT_HOME[2])
        est_error = math.hypot(en - tr[1], ee - tr[2])
        assert est_error < 1.5, (r.seq, est_error)
        assert d_truth <= radius + est_error + 0.2, (r.seq, d_truth, est_error)
        speeds_at_pass.setdefault(r.seq, []).append(
            (math.hypot(est.vx, est.vy), min(truth_speed(truth, t_s - 0.5, t_s + 0.5)), t_s))

    # ---- pass-through is not stop-and-go; a hold time stops -------------------------------
    assert all(len(speeds_at_pass[seq]) == 2 for seq in (1, 2, 3, 4))   # both laps
    for seq in (1, 2, 3):        # first lap, 37° turns at cruise
        est_v, truth_min_v, _ = speeds_at_pass[seq][0]
        assert est_v > 0.5 * CRUISE_MPS and truth_min_v > 0.5 * CRUISE_MPS, (seq, est_v,
                                                                             truth_min_v)
    for seq in (2, 3):           # the same turns on the second lap
        est_v, truth_min_v, _ = speeds_at_pass[seq][1]
        assert est_v > 0.5 * CRUISE_MPS and truth_min_v > 0.5 * CRUISE_MPS, (seq, est_v)
    # Lap 2 comes to item 1 from item 4 heading south and turns 143°: the corner speed
    # √(a·r·tan(α/2)) = √(3·2·tan(18.4°)) = 1.4 m/s bounds it (cornering limited by MPC_ACC_HOR).
    assert speeds_at_pass[1][1][0] < 2.0, speeds_at_pass[1][1]
    est_v, truth_min_v, _ = speeds_at_pass[8][0]   # at the slower speed, 27° turn
    assert est_v > 0.5 * SLOW_MPS and truth_min_v > 0.5 * SLOW_MPS, (est_v, truth_min_v)
    for _, _, t_s in speeds_at_pass[4]:            # hold 2 s: stood still before moving on
        assert min(truth_speed(truth, t_s - 2.0, t_s)) < 0.2

    # ---- DO_CHANGE_SPEED: cruise before, the new speed after -------------------------------
    t_of = {}
    for k, r in reached:
        t_of.setdefault(r.seq, []).append([m for j, m in lpos_t if j < k][-1].time_boot_ms
                                          * 1e-3)
    fast = [s for s in truth_speed(truth, t_of[1][0], t_of[4][0])]
    slow = [s for s in truth_speed(truth, t_of[6][0], t_of[10][0])]
    assert max(fast) == pytest.approx(CRUISE_MPS, abs=0.6)
    assert max(slow) == pytest.approx(SLOW_MPS, abs=0.5)

    # ---- NAV_LOITER_TIME: 3 s at the place before moving on -------------------------------
    ln, le, _ = truth_ltp.ned_from_geodetic(items[10].x * 1e-7, items[10].y * 1e-7, 0.0)
    near = [s[0] for s in truth if t_of[9][0] <= s[0] <= t_of[10][0]
            and math.hypot(s[1] - ln, s[2] - le) < ACC_RAD_M + 1.0]
    assert near and t_of[10][0] - near[0] >= 3.0

    # ---- NAV_LOITER_TURNS: one clockwise turn at 5 m ---------------------------------------
    cn, ce, _ = truth_ltp.ned_from_geodetic(items[12].x * 1e-7, items[12].y * 1e-7, 0.0)
    ring = [s for s in truth if t_of[11][0] <= s[0] <= t_of[12][0]
            and abs(math.hypot(s[1] - cn, s[2] - ce) - ORBIT_R_M) < 1.0]
    swept = 0.0
    for a, b in zip(ring, ring[1:]):
        ba = math.atan2(a[2] - ce, a[1] - cn)
        bb = math.atan2(b[2] - ce, b[1] - cn)
        swept += (bb - ba + math.pi) % (2 * math.pi) - math.pi
    assert math.degrees(swept) == pytest.approx(360.0, abs=30.0)   # positive: clockwise

    # ---- DO_SET_HOME (current): home moved to where item 16 held ---------------------------
    homes = [m for m in log if m.get_type() == "HOME_POSITION"]
    last = homes[-1]
    moved = home_ltp.ned_from_geodetic(last.latitude * 1e-7, last.longitude * 1e-7,
                                       home_ltp.home_alt_m)
    wn, we, _ = home_ltp.ned_from_geodetic(items[16].x * 1e-7, items[16].y * 1e-7, 0.0)
    assert math.hypot(moved[0] - wn, moved[1] - we) < 1.0
    # The landing: at item 18's place.
    fn, fe, _ = truth_ltp.ned_from_geodetic(items[18].x * 1e-7, items[18].y * 1e-7, 0.0)
    assert math.hypot(truth[-1][1] - fn, truth[-1][2] - fe) < 1.5


def test_loiter_unlim_waits_for_set_current_then_yaw_and_the_rtl_item_land_and_disarm(
        vehicle_factory):
    """NAV_LOITER_UNLIM holds until the operator's MISSION_SET_CURRENT; CONDITION_YAW turns
    the vehicle to 90°; the NAV_RETURN_TO_LAUNCH item hands over to RTL, which lands home and
    disarms: modes MISSION → RTL, then disarmed on the ground."""
    v = vehicle_factory()
    for name, value in (("RTL_RETURN_ALT", 12.0), ("RTL_DESCEND_ALT", 5.0)):
        assert v.set_param(name, value) == value
    assert v.command(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_HEARTBEAT,
                     100_000) == MAV.MAV_RESULT_ACCEPTED
    v.wait_prearm_ok()
    home = v.wait_message("HOME_POSITION", timeout_s=30)
    ltp = LocalTangentPlane(home.latitude * 1e-7, home.longitude * 1e-7, home.altitude * 1e-3)

    def place(seq, cmd, n, e, **params):
        lat, lon, _ = ltp.geodetic_from_ned(n, e, 0.0)
        return mi.MissionItem(seq, GRA, cmd, x=round(lat * 1e7), y=round(lon * 1e7), z=ALT_M,
                              **params)

    items = [place(0, mi.NAV_TAKEOFF, 0, 0, param4=NAN),
             place(1, mi.NAV_LOITER_UNLIM, 15, 0, param4=NAN),
             mi.MissionItem(2, MIS, mi.CONDITION_YAW, param1=90.0, param2=45.0),
             place(3, mi.NAV_WAYPOINT, 15, 15, param4=NAN),
             mi.MissionItem(4, MIS, mi.NAV_RETURN_TO_LAUNCH)]
    assert upload(v, items) == MAV.MAV_MISSION_ACCEPTED
    assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_ACCEPTED
    start = len(v.log)
    assert v.command(MAV.MAV_CMD_MISSION_START, 0, 0) == MAV.MAV_RESULT_ACCEPTED
    v.wait_message("MISSION_ITEM_REACHED", lambda m: m.seq == 0, since=start, timeout_s=120)
    v.wait(lambda: v.truth and math.hypot(v.truth[-1][1] - 15.0, v.truth[-1][2]) < 1.5,
           120, "at the loiter")
    held = v.fly_for(8.0)
    assert max(math.hypot(s[1] - 15.0, s[2]) for s in held) < 1.5
    assert v.wait_message("MISSION_CURRENT").seq == 1       # still loitering
    assert not [m for m in v.log[start:] if m.get_type() == "MISSION_ITEM_REACHED"
                and m.seq == 1]
    mark = len(v.log)
    v.gcs.mav.mission_set_current_send(v.sysid, 1, 2)       # the operator moves on
    yaw_done = v.wait_message("MISSION_ITEM_REACHED", lambda m: m.seq == 2, since=mark,
                              timeout_s=60)
    k = v.log.index(yaw_done)   # the first such message: the item is reached once
    v.wait(lambda: len([m for m in v.log[k:] if m.get_type() == "ATTITUDE"]) > 3, 30,
           "attitude")
    # Reached once the heading is within MIS_YAW_ERR (12°) of 90°; settled on it soon after.
    att = [m for m in v.log[k:] if m.get_type() == "ATTITUDE"]
    assert abs(math.degrees(att[0].yaw) - 90.0) < 13.0, att[0].yaw
    v.fly_for(2.0)
    assert abs(math.degrees(v.last["ATTITUDE"].yaw) - 90.0) < 3.0
    v.wait(lambda: not v.armed, 300, "return, landing and disarm")
    log = v.log[start:]
    assert [m.seq for m in log if m.get_type() == "MISSION_ITEM_REACHED"] == [0, 2, 3, 4]
    modes = []
    for m in log:
        if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and (
                not modes or modes[-1] != m.custom_mode):
            modes.append(m.custom_mode)
    # MISSION, then RTL from the item (the commander may show HOLD once disarmed on the ground).
    # (A heartbeat sent just before the start may still show HOLD.)
    first = modes.index(FlightMode.MISSION.custom_mode)
    assert modes[first:first + 2] == [FlightMode.MISSION.custom_mode,
                                      FlightMode.RTL.custom_mode], modes
    assert not v.armed
    assert "Mission finished: returning to launch" in v.texts
    assert abs(v.truth_alt_m()) < 0.1 and math.hypot(v.truth[-1][1], v.truth[-1][2]) < 1.5
