"""Test helpers: the ground-station side of the mission protocol, to drive MissionProtocol.

Every message crosses a real MAVLink 2 wire: packed by the sender's encoder and parsed by the
receiver's, so source ids are in the headers and every field has the type the wire gives it.
"""
from __future__ import annotations

import dataclasses

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.mission import MissionProtocol
from quadsitl.mission_item import MISSION_TYPE_FENCE, MISSION_TYPE_MISSION, MISSION_TYPE_RALLY, \
    MissionItem

VEHICLE_SYSID, VEHICLE_COMPID = 1, 1
M = mavlink2
LAT0_E7, LON0_E7 = 473977419, 85455938  # PX4's Zürich SITL home


class Wire:
    """One direction of a link: encode as ``src``, decode as the other end does."""

    def __init__(self, src_system: int, src_component: int):
        self.encoder = mavlink2.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        self.decoder = mavlink2.MAVLink(None)

    def carry(self, msg):
        decoded = self.decoder.parse_buffer(msg.pack(self.encoder))
        assert decoded is not None and len(decoded) == 1, "one message per frame"
        return decoded[0]


class Gcs:
    """A ground station at ``sysid``/``compid`` on link ``sender``."""

    def __init__(self, proto: MissionProtocol, sysid: int = 255, compid: int = 190,
                 sender="gcs-link"):
        self.proto, self.sysid, self.compid, self.sender = proto, sysid, compid, sender
        self.up = Wire(sysid, compid)
        self.down = Wire(proto.system_id, proto.component_id)

    def send(self, msg, now_s: float = 0.0) -> list:
        return [self.down.carry(r) for r in self.proto.handle(self.up.carry(msg), now_s,
                                                              self.sender)]

    def receive(self, pairs) -> list:
        """Vehicle-originated (sender, message) pairs from tick() that are for this link."""
        return [self.down.carry(m) for s, m in pairs if s == self.sender]

    # ---- message builders, addressed to the vehicle ------------------------------------------
    T = (VEHICLE_SYSID, VEHICLE_COMPID)

    def count(self, n, mission_type=MISSION_TYPE_MISSION):
        return M.MAVLink_mission_count_message(*self.T, n, mission_type)

    def item(self, it: MissionItem):
        return M.MAVLink_mission_item_int_message(*self.T, **it.to_message_fields())

    def request_list(self, mission_type=MISSION_TYPE_MISSION):
        return M.MAVLink_mission_request_list_message(*self.T, mission_type)

    def request_int(self, seq, mission_type=MISSION_TYPE_MISSION):
        return M.MAVLink_mission_request_int_message(*self.T, seq, mission_type)

    def ack(self, result=M.MAV_MISSION_ACCEPTED, mission_type=MISSION_TYPE_MISSION):
        return M.MAVLink_mission_ack_message(*self.T, result, mission_type)

    # ---- whole lossless transactions ----------------------------------------------------------
    def upload(self, items, mission_type=MISSION_TYPE_MISSION, now_s=0.0):
        """Runs an upload as QGroundControl does; returns the vehicle's final MISSION_ACK."""
        replies = self.send(self.count(len(items), mission_type), now_s)
        for _ in range(len(items) + 1):
            (reply,) = [r for r in replies if r.get_type() != "STATUSTEXT"]
            if reply.get_type() == "MISSION_ACK":
                return reply
            assert reply.get_type() == "MISSION_REQUEST_INT"
            assert (reply.target_system, reply.target_component) == (self.sysid, self.compid)
            assert reply.mission_type == mission_type
            replies = self.send(self.item(items[reply.seq]), now_s)
        raise AssertionError("upload did not end")

    def download(self, mission_type=MISSION_TYPE_MISSION, now_s=0.0, send_ack=True):
        """Downloads a list; returns the MISSION_ITEM_INT messages in order."""
        (count,) = self.send(self.request_list(mission_type), now_s)
        assert count.get_type() == "MISSION_COUNT" and count.mission_type == mission_type
        assert (count.target_system, count.target_component) == (self.sysid, self.compid)
        got = []
        for seq in range(count.count):
            (item,) = self.send(self.request_int(seq, mission_type), now_s)
            assert item.get_type() == "MISSION_ITEM_INT" and item.seq == seq
            assert (item.target_system, item.target_component) == (self.sysid, self.compid)
            got.append(item)
        if send_ack:
            assert self.send(self.ack(mission_type=mission_type), now_s) == []
        return got


def downloaded_items(msgs) -> list[MissionItem]:
    """What a download delivered, with the per-download "current" flag cleared."""
    return [dataclasses.replace(MissionItem.from_message(m), current=0) for m in msgs]


# ---- plans ---------------------------------------------------------------------------------------
def waypoint(seq, north_e7=0, alt_m=10.0, hold_s=0.0, mission_type=MISSION_TYPE_MISSION,
             frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=M.MAV_CMD_NAV_WAYPOINT, **kw):
    return MissionItem(seq, frame, command, param1=hold_s, x=LAT0_E7 + north_e7, y=LON0_E7,
                       z=alt_m, mission_type=mission_type, **kw)


def survey_mission(n: int) -> list[MissionItem]:
    return [waypoint(i, north_e7=100 * i, alt_m=10.0 + (i % 7)) for i in range(n)]


def rich_mission(nan_yaw: bool = False) -> list[MissionItem]:
    """Every supported mission command once, with values exact in float32 (the wire's type);
    with ``nan_yaw`` the waypoint keeps its heading (param4 NaN, as QGroundControl writes)."""
    G, Mi = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_MISSION
    return [
        MissionItem(0, G, M.MAV_CMD_NAV_TAKEOFF, x=LAT0_E7, y=LON0_E7, z=15.0, param4=90.0),
        MissionItem(1, Mi, M.MAV_CMD_DO_CHANGE_SPEED, param1=1.0, param2=5.0, param3=-1.0),
        MissionItem(2, G, M.MAV_CMD_NAV_WAYPOINT, param1=2.0, param2=1.5, x=LAT0_E7 + 500,
                    y=LON0_E7 + 500, z=20.0, param4=float("nan") if nan_yaw else 0.0),
        MissionItem(3, Mi, M.MAV_CMD_CONDITION_YAW, param1=180.0, param2=30.0, param3=1.0),
        MissionItem(4, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_LOITER_TIME, param1=5.0,
                    x=LAT0_E7 + 900, y=LON0_E7, z=500.0),
        MissionItem(5, G, M.MAV_CMD_NAV_LOITER_TURNS, param1=2.0, param3=10.0, x=LAT0_E7,
                    y=LON0_E7 + 900, z=20.0),
        MissionItem(6, Mi, M.MAV_CMD_CONDITION_DELAY, param1=3.0),
        MissionItem(7, Mi, M.MAV_CMD_NAV_DELAY, param1=4.0),
        MissionItem(8, Mi, M.MAV_CMD_DO_JUMP, param1=2.0, param2=1.0),
        MissionItem(9, Mi, M.MAV_CMD_DO_SET_HOME, param1=1.0),
        MissionItem(10, G, M.MAV_CMD_NAV_LOITER_UNLIM, x=LAT0_E7, y=LON0_E7, z=20.0),
        MissionItem(11, Mi, M.MAV_CMD_NAV_RETURN_TO_LAUNCH),
        MissionItem(12, G, M.MAV_CMD_NAV_LAND, x=LAT0_E7, y=LON0_E7, z=0.0),
    ]


def fence_plan() -> list[MissionItem]:
    """An inclusion square, an exclusion triangle, an exclusion circle and a return point."""
    G, F = M.MAV_FRAME_GLOBAL_INT, MISSION_TYPE_FENCE
    inc = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    exc = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
    d = 20000
    square = [(LAT0_E7 - d, LON0_E7 - d), (LAT0_E7 - d, LON0_E7 + d), (LAT0_E7 + d, LON0_E7 + d),
              (LAT0_E7 + d, LON0_E7 - d)]
    tri = [(LAT0_E7, LON0_E7 + 100), (LAT0_E7 + 100, LON0_E7 + 200), (LAT0_E7, LON0_E7 + 300)]
    items = [MissionItem(0, G, inc, param1=4.0, x=x, y=y, mission_type=F) for x, y in square]
    items += [MissionItem(0, G, exc, param1=3.0, x=x, y=y, mission_type=F) for x, y in tri]
    items.append(MissionItem(0, G, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, param1=15.0,
                             x=LAT0_E7 - 5000, y=LON0_E7, mission_type=F))
    items.append(MissionItem(0, G, M.MAV_CMD_NAV_FENCE_RETURN_POINT, x=LAT0_E7, y=LON0_E7,
                             z=30.0, mission_type=F))
    return [it.with_seq(i) for i, it in enumerate(items)]


def rally_plan(n: int = 3) -> list[MissionItem]:
    return [MissionItem(i, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_RALLY_POINT,
                        x=LAT0_E7 + 1000 * i, y=LON0_E7 - 1000 * i, z=25.0,
                        mission_type=MISSION_TYPE_RALLY) for i in range(n)]


PLANS = {MISSION_TYPE_MISSION: rich_mission, MISSION_TYPE_FENCE: fence_plan,
         MISSION_TYPE_RALLY: rally_plan}
