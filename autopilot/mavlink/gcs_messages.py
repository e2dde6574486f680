"""Every message a ground station sends the vehicle, to whoever handles it: commands,
parameters, missions, log downloads, offboard and stick setpoints, heartbeats, signing set-up,
TIMESYNC, FTP and PING. A message that breaks its handler is counted and answered with a
STATUSTEXT, never taken down to the loop."""
from __future__ import annotations

import math
import sys
import time
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.mavlink import ftp_server, link_guard, telemetry
from quadsitl.mavlink_udp import MavlinkUdp
from quadsitl.signing import SigningKeyError

if TYPE_CHECKING:
    from autopilot.node import AutopilotNode

MAV_COMP_ID_AUTOPILOT1 = 1
GCS_DATAGRAMS_PER_POLL = 64   # per link and main-loop pass
PILOT_MESSAGES = frozenset({"SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT",
                            "SET_ATTITUDE_TARGET", "MANUAL_CONTROL"})


class GcsMessages:
    def __init__(self, node: "AutopilotNode"):
        self.node = node

    def handle(self, link: MavlinkUdp) -> None:
        # A bounded batch: a flood waits in the socket buffer while sensor ticks go on.
        for m in link.receive(GCS_DATAGRAMS_PER_POLL):
            try:
                self.dispatch(link, m)
            except Exception as exc:  # noqa: BLE001 — one bad message must not down the vehicle
                link.counters.bad_datagrams += 1
                print(f"autopilot: error handling {m.get_type()}: {exc!r}", file=sys.stderr,
                      flush=True)
                link.queue(telemetry.statustext(f"Internal error on {m.get_type()}",
                                                mavlink2.MAV_SEVERITY_ERROR))
        link.flush()

    def dispatch(self, link: MavlinkUdp, m) -> None:
        """One ground-station message: refused and counted (autopilot.link_guard) or handled."""
        self.node.stack.wall_s = time.monotonic()   # link timers (offboard streams, say)
        refused = link_guard.refusal(m, self.node.sysid)
        if refused is not None:
            counter, handled = refused
            setattr(link.counters, counter, getattr(link.counters, counter) + 1)
            if not handled:
                return
            if m.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
                if m.target_component in (0, MAV_COMP_ID_AUTOPILOT1):
                    self.node.commands.refuse(link, m, "Command rejected: infinite parameter")
                return
        self._handle(link, m)

    def _setup_signing(self, link: MavlinkUdp, m) -> None:
        """SETUP_SIGNING as PX4 v1.18: trusted on first use, on any link; once a key is set
        only a correctly signed one may change or clear it; never while armed."""
        s = self.node.signing
        if s.active and not s.verified(m._msgbuf, m.get_srcSystem(), m.get_srcComponent()):
            link.counters.unsigned += 1
            self.node.statustext("Signing setup refused: not signed with the current key",
                            mavlink2.MAV_SEVERITY_WARNING)
            return
        if self.node.stack.commander.armed:
            self.node.statustext("Signing setup refused: vehicle armed",
                                 mavlink2.MAV_SEVERITY_WARNING)
            return
        try:
            s.set_key(bytes(m.secret_key), m.initial_timestamp)
        except (OSError, SigningKeyError) as exc:
            self.node.statustext(f"Signing key not stored: {getattr(exc, 'strerror', None) or exc}",
                            mavlink2.MAV_SEVERITY_ERROR)
            return
        self.node.statustext("Signing key set" if s.active else "Signing disabled",
                        mavlink2.MAV_SEVERITY_NOTICE)

    def _handle(self, link: MavlinkUdp, m) -> None:
        t = m.get_type()
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            if m.target_system in (0, self.node.sysid) and m.target_component in (0, 1):
                self.node.commands.handle(link, m)
        elif t.startswith("PARAM_"):
            if getattr(m, "target_system", self.node.sysid) in (0, self.node.sysid):
                replies, warnings = self.node.params.handle(m)
                for r in replies:
                    link.queue(r)
                for w in warnings:
                    link.queue(telemetry.statustext(w, mavlink2.MAV_SEVERITY_WARNING))
        elif self.node.logs.handle(link, m):
            pass
        elif self.node.mission_protocol.handles(t):
            self._handle_mission(link, m)
        elif t in PILOT_MESSAGES:
            target = (m.target, 0) if t == "MANUAL_CONTROL" else (m.target_system,
                                                                  m.target_component)
            if target[0] in (0, self.node.sysid) and target[1] in (0, MAV_COMP_ID_AUTOPILOT1):
                s = self.node.stack
                home_alt = s.home[2] if s.home is not None else math.nan
                refused = s.pilot.refused
                why = s.pilot.on_message(
                    m, s.state, s.ltp.ned_from_geodetic if s.ltp else None, home_alt,
                    s.time_us * 1e-6, time.monotonic())
                link.counters.bad_values += s.pilot.refused - refused
                if why:
                    self.node.statustext(why, mavlink2.MAV_SEVERITY_WARNING)
        elif t == "HEARTBEAT":
            if m.type == mavlink2.MAV_TYPE_GCS:
                # Proof of life for the data-link failsafe, on both clocks (offboard.py).
                self.node.stack.gcs_heartbeat = (self.node.time_us * 1e-6, time.monotonic())
        elif t == "SETUP_SIGNING":
            self._setup_signing(link, m)
        elif t == "TIMESYNC" and m.tc1 == 0:
            link.queue(mavlink2.MAVLink_timesync_message(self.node.time_us * 1000, m.ts1))
        elif t == "FILE_TRANSFER_PROTOCOL":
            if m.target_system in (0, self.node.sysid) and m.target_component in (
                    0, MAV_COMP_ID_AUTOPILOT1):
                out = ftp_server.reply(bytes(m.payload))
                if out is not None:
                    link.queue(mavlink2.MAVLink_file_transfer_protocol_message(
                        0, m.get_srcSystem(), m.get_srcComponent(), list(out)))
        elif t == "PING" and m.target_system == 0:
            link.queue(mavlink2.MAVLink_ping_message(m.time_usec, m.seq, m.get_srcSystem(),
                                                     m.get_srcComponent()))
        else:
            link.counters.ignored_messages += 1

    def _handle_mission(self, link: MavlinkUdp, m) -> None:
        # Mission transfer timers are link timers: wall time, whatever the speed factor.
        for reply in self.node.mission_protocol.handle(m, time.monotonic(), link):
            link.queue(reply)
