"""The MAVLink command protocol on the vehicle side (COMMAND_LONG and COMMAND_INT).

Every command gets one COMMAND_ACK addressed to its sender. A retransmission (confirmation
> 0) of a command this sender just had executed is answered with the same result and not
executed again, as the protocol asks. Results follow the spec: TEMPORARILY_REJECTED for "not
now", DENIED for "not in this state/with these parameters", UNSUPPORTED for unknown commands.
"""
from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.mavlink import standard_modes, telemetry
from autopilot.flight.calibration import GyroCalibration
from autopilot.flight.commander import Outcome, Result
from quadsitl.modes import FlightMode
from autopilot.mavlink.streams import MSG_IDS
from quadsitl.mavlink_fast import PROTOCOL_VERSION, EncodedMessage

if TYPE_CHECKING:
    from autopilot.node import AutopilotNode

MAV_CMD_DO_SET_STANDARD_MODE = 262        # development dialect
MAVLINK_MSG_ID_AVAILABLE_MODES = 435
MAVLINK_MSG_ID_CURRENT_MODE = 436
MAV_CMD_REQUEST_PROTOCOL_VERSION = 519
MAV_RESULT_CANCELLED = 6                  # newer than pymavlink 2.4.50's common.xml
DUPLICATE_WINDOW_S = 3.0  # wall time: a link timer, like the sender's retry timer
FORCE_MAGIC = 21196.0     # ARM_DISARM param2 that forces (PX4, ArduPilot)
PX4_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255  # reported as PX4 v1.15.0 release


class CommandHandler:
    def __init__(self, node: "AutopilotNode"):
        self.node = node
        self._recent: dict[tuple, tuple[float, tuple, int]] = {}
        # The running calibration: (state, link, requester sysid, compid, next progress report)
        self._cal: list | None = None
        self._final_link = None
        self._table = {
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            mavlink2.MAV_CMD_NAV_TAKEOFF: self._nav_takeoff,
            mavlink2.MAV_CMD_NAV_LAND: self._nav_land,
            mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda m, p, link: self._mode(FlightMode.RTL),
            mavlink2.MAV_CMD_DO_SET_MODE: self._do_set_mode,
            MAV_CMD_DO_SET_STANDARD_MODE: self._do_set_standard_mode,
            mavlink2.MAV_CMD_MISSION_START: self._mission_start,
            mavlink2.MAV_CMD_DO_SET_MISSION_CURRENT: self._do_set_mission_current,
            mavlink2.MAV_CMD_DO_REPOSITION: self._do_reposition,
            mavlink2.MAV_CMD_DO_CHANGE_SPEED: self._do_change_speed,
            mavlink2.MAV_CMD_DO_SET_HOME: self._do_set_home,
            mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_message_interval,
            mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_message_interval,
            mavlink2.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._request_capabilities,
            MAV_CMD_REQUEST_PROTOCOL_VERSION: lambda m, p, link: self._protocol_version(),
            mavlink2.MAV_CMD_PREFLIGHT_STORAGE: self._preflight_storage,
            mavlink2.MAV_CMD_PREFLIGHT_CALIBRATION: self._preflight_calibration,
            mavlink2.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: self._reboot,
            mavlink2.MAV_CMD_DO_FLIGHTTERMINATION: self._flight_termination,
        }

    # ---- entry ---------------------------------------------------------------------------
    def handle(self, link, m) -> None:
        n = self.node
        if m.get_type() == "COMMAND_INT":
            # COMMAND_INT carries x/y as degrees × 1e7 in global frames.
            p = [m.param1, m.param2, m.param3, m.param4, m.x * 1e-7, m.y * 1e-7, m.z]
            frame = m.frame
            confirmation = 0
        else:
            p = [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7]
            frame = mavlink2.MAV_FRAME_GLOBAL
            confirmation = m.confirmation
        key = (m.get_srcSystem(), m.get_srcComponent(), m.command)
        now = time.monotonic()
        cached = self._recent.get(key)
        if confirmation > 0 and cached and now - cached[0] < DUPLICATE_WINDOW_S \
                and cached[1] == tuple(p):
            self._ack(link, m, cached[2], self._progress_of(m.command))
            return
        fn = self._table.get(m.command)
        if fn is None:
            out = Outcome(Result.UNSUPPORTED)
        else:
            try:
                out = fn(m, p, link) if m.command != mavlink2.MAV_CMD_DO_REPOSITION \
                    else fn(m, p, link, frame)
            except (ValueError, OverflowError) as exc:
                out = Outcome(Result.DENIED, f"Command {m.command} rejected: {exc}")
        self._recent[key] = (now, tuple(p), int(out.result))
        for text in n.stack.commander.take_events():
            n.statustext(text)
        if out.result != Result.ACCEPTED and out.reason:
            n.statustext(out.reason, mavlink2.MAV_SEVERITY_WARNING)
        self._ack(link, m, int(out.result))
        for msg in out.follow_up:
            link.queue(msg)

    def refuse(self, link, m, reason: str) -> None:
        """DENIED without looking further (a value no command can use, ``link_guard``)."""
        self.node.statustext(reason, mavlink2.MAV_SEVERITY_WARNING)
        self._ack(link, m, int(Result.DENIED))

    def _ack(self, link, m, result: int, progress: int = 0) -> None:
        link.queue(telemetry.command_ack(m.command, result, m.get_srcSystem(),
                                         m.get_srcComponent(), progress))

    def _progress_of(self, command: int) -> int:
        if command == mavlink2.MAV_CMD_PREFLIGHT_CALIBRATION and self._cal is not None:
            return self._cal[4] - 10
        return 0

    # ---- flight --------------------------------------------------------------------------
    def _arm_disarm(self, m, p, link) -> Outcome:
        n = self.node.stack
        landed = n.land_detector.landed
        force = p[1] == FORCE_MAGIC
        if p[0] == 1.0:
            if self._cal is not None:
                return Outcome(Result.TEMPORARILY_REJECTED, "Arming denied: calibrating")
            n.update_health()   # decide on now, not on the last 10 Hz health update
            out = n.commander.arm(landed, force)
            if out.result == Result.ACCEPTED:
                n.set_home_here()
            return out
        if p[0] == 0.0:
            return n.commander.disarm(landed, force)
        return Outcome(Result.DENIED, "Arming: param1 must be 0 or 1")

    def _flight_termination(self, m, p, link) -> Outcome:
        # The spec: param1 > 0.5 terminates; anything else is no request at all.
        if not p[0] > 0.5:
            return Outcome(Result.ACCEPTED)
        return self.node.stack.terminate_flight()

    def _nav_takeoff(self, m, p, link) -> Outcome:
        return self.node.stack.takeoff(p[6])

    def _nav_land(self, m, p, link) -> Outcome:
        return self._mode(FlightMode.LAND)

    def _mode(self, mode: FlightMode) -> Outcome:
        return self.node.stack.switch_mode(mode)

    def _do_set_mode(self, m, p, link) -> Outcome:
        if not int(p[0]) & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return Outcome(Result.DENIED, "Only PX4 custom modes are supported")
        mode = FlightMode.from_main_sub(int(p[1]), int(p[2]))
        if mode is None:
            return Outcome(Result.DENIED, f"Unknown mode {int(p[1])}/{int(p[2])}")
        if mode == FlightMode.TAKEOFF:
            return self.node.stack.takeoff(float("nan"))
        return self._mode(mode)

    def _do_set_standard_mode(self, m, p, link) -> Outcome:
        mode = standard_modes.BY_STANDARD.get(int(p[0]))
        if mode is None:
            return Outcome(Result.UNSUPPORTED, f"Standard mode {int(p[0])} not available")
        if mode == FlightMode.TAKEOFF:
            return self.node.stack.takeoff(float("nan"))
        return self._mode(mode)

    def _mission_start(self, m, p, link) -> Outcome:
        return self.node.stack.switch_mode(FlightMode.MISSION, first_item=int(p[0]))

    def _do_set_mission_current(self, m, p, link) -> Outcome:
        # param1: the item (−1: keep it), param2 = 1: reset the mission (its jump counters).
        return self.node.set_mission_current(int(p[0]), reset=p[1] == 1.0)

    def _do_reposition(self, m, p, link, frame) -> Outcome:
        n = self.node.stack
        if not n.commander.armed or n.land_detector.landed:
            return Outcome(Result.TEMPORARILY_REJECTED, "Reposition denied: not flying")
        if n.ltp is None or n.home is None:
            return Outcome(Result.TEMPORARILY_REJECTED, "Reposition denied: no position")
        lat, lon, alt = p[4], p[5], p[6]
        here = n.state.pos_ned_m
        if math.isfinite(lat) and math.isfinite(lon) and not (lat == 0 and lon == 0):
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                return Outcome(Result.DENIED, "Reposition: latitude/longitude out of range")
            north, east, _ = n.ltp.ned_from_geodetic(lat, lon, n.home[2])
        else:
            north, east = here[0], here[1]
        if math.isfinite(alt):
            if frame in (mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                         mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
                alt += n.home[2]
            down = n.ltp.ned_from_geodetic(n.ltp.home_lat_deg, n.ltp.home_lon_deg, alt)[2]
        else:
            down = here[2]
        out = n.switch_mode(FlightMode.LOITER)
        if out.result == Result.ACCEPTED:
            n.navigator.reposition((north, east, down), n.state, p[0])
        return out

    def _do_change_speed(self, m, p, link) -> Outcome:
        speed = p[1]
        if not math.isfinite(speed) or speed == 0 or speed < -2:
            return Outcome(Result.DENIED, "Change speed: bad speed")
        n = self.node.stack
        value = n.store.nav.cruise_speed_mps if speed < 0 else speed
        if n.navigator.mission is not None:
            n.navigator.mission.cruise_mps = value
        return Outcome(Result.ACCEPTED)

    def _do_set_home(self, m, p, link) -> Outcome:
        n = self.node.stack
        if p[0] == 1.0:
            return Outcome(Result.ACCEPTED) if n.set_home_here() else \
                Outcome(Result.TEMPORARILY_REJECTED, "Set home: no position yet")
        lat, lon, alt = p[4], p[5], p[6]
        if not all(math.isfinite(v) for v in (lat, lon, alt)) or not (
                -90 <= lat <= 90 and -180 <= lon <= 180):
            return Outcome(Result.DENIED, "Set home: bad position")
        if n.ltp is None:
            return Outcome(Result.TEMPORARILY_REJECTED, "Set home: no position yet")
        n.set_home(lat, lon, alt)
        return Outcome(Result.ACCEPTED)

    # ---- messages ------------------------------------------------------------------------
    def _stream_of(self, link):
        return next(s for s in self.node.streams if s.link is link)

    def _set_message_interval(self, m, p, link) -> Outcome:
        result = self._stream_of(link).set_interval(p[0], p[1])
        return Outcome(Result(result), "" if result == 0 else f"Message {int(p[0])} not streamed")

    def _get_message_interval(self, m, p, link) -> Outcome:
        msg_id = int(p[0])
        if not 0 <= msg_id <= 0xFFFF:   # MESSAGE_INTERVAL.message_id is a uint16
            raise ValueError(f"message id {msg_id} out of range")
        interval = self._stream_of(link).get_interval_us(msg_id)
        return Outcome(Result.ACCEPTED, follow_up=(
            mavlink2.MAVLink_message_interval_message(msg_id, interval),))

    def _request_message(self, m, p, link) -> Outcome:
        msg_id = int(p[0])
        if msg_id == MAVLINK_MSG_ID_AVAILABLE_MODES:
            msgs = standard_modes.available_modes_messages(int(p[1]))
            if not msgs:
                return Outcome(Result.DENIED, f"No mode with index {int(p[1])}")
            return Outcome(Result.ACCEPTED, follow_up=tuple(msgs))
        if msg_id == MAVLINK_MSG_ID_CURRENT_MODE:
            return Outcome(Result.ACCEPTED, follow_up=(
                standard_modes.current_mode_message(self.node.stack.commander.mode),))
        if msg_id == PROTOCOL_VERSION.msg_id:
            return self._protocol_version()
        msg = self.node.one_off_message(msg_id)
        if msg is None:
            if msg_id in MSG_IDS.values():
                return Outcome(Result.TEMPORARILY_REJECTED, f"Message {msg_id} not available yet")
            return Outcome(Result.UNSUPPORTED, f"Message {msg_id} not supported")
        return Outcome(Result.ACCEPTED, follow_up=(msg,))

    @staticmethod
    def _protocol_version() -> Outcome:
        """MAVLink 2 only (version 200; 100 = v1 is the minimum PX4 states too). The hashes
        of the definition and library git versions are unknown here: zeros, as the spec
        allows for "not known"."""
        return Outcome(Result.ACCEPTED, follow_up=(
            EncodedMessage(PROTOCOL_VERSION, 200, 100, 200, [0] * 8, [0] * 8),))

    def _request_capabilities(self, m, p, link) -> Outcome:
        return Outcome(Result.ACCEPTED, follow_up=(self.node.autopilot_version(),))

    # ---- calibration: the long-running command -------------------------------------------
    @property
    def calibrating(self) -> bool:
        return self._cal is not None

    def _preflight_calibration(self, m, p, link) -> Outcome:
        """Gyro (param1 = 1) runs for seconds: COMMAND_ACK IN_PROGRESS now and as it goes
        (progress %), then the final result, with PX4's "[cal]" texts for QGroundControl.
        All parameters 0 cancels a running one (PX4)."""
        n = self.node.stack
        if all(v == 0 for v in p):
            if self._cal is None:
                return Outcome(Result.ACCEPTED)
            # The cancelling command's ACK first, then the cancelled one's final ACK.
            final = self._finish_calibration(MAV_RESULT_CANCELLED, "[cal] calibration cancelled")
            return Outcome(Result.ACCEPTED, follow_up=(final,))
        if int(p[0]) != 1 or any(p[1:6]):
            return Outcome(Result.DENIED, "Calibration: only the gyro (param1 = 1) is "
                                          "calibrated in simulation")
        if n.commander.armed:
            return Outcome(Result.TEMPORARILY_REJECTED, "Calibration denied: armed")
        if self._cal is not None:
            return Outcome(Result.TEMPORARILY_REJECTED, "Calibration already running")
        self._cal = [GyroCalibration(n.time_us * 1e-6), link, m.get_srcSystem(),
                     m.get_srcComponent(), 10]
        n.statustext("[cal] calibration started: 2 gyro")
        return Outcome(Result.IN_PROGRESS)

    def on_gyro_sample(self, time_s: float, raw_gyro_frd_radps) -> None:
        """Feed the running calibration one uncorrected gyro sample."""
        cal, link, sysid, compid, next_pct = self._cal
        step = cal.add(time_s, raw_gyro_frd_radps)
        if not step.done:
            if step.progress_pct >= next_pct:
                self._cal[4] = next_pct + 10
                link.queue(telemetry.command_ack(mavlink2.MAV_CMD_PREFLIGHT_CALIBRATION,
                                                 mavlink2.MAV_RESULT_IN_PROGRESS, sysid,
                                                 compid, step.progress_pct))
                self.node.statustext(f"[cal] progress <{step.progress_pct}>")
            return
        if step.failure:
            self._send_final(self._finish_calibration(
                mavlink2.MAV_RESULT_FAILED, f"[cal] calibration failed: {step.failure}"))
            return
        for name, v in zip(("CAL_GYRO0_XOFF", "CAL_GYRO0_YOFF", "CAL_GYRO0_ZOFF"),
                           step.offsets_radps):
            self.node.store.set(name, v)
        self.node.params_changed_internally(("CAL_GYRO0_XOFF", "CAL_GYRO0_YOFF",
                                             "CAL_GYRO0_ZOFF"))
        self._send_final(self._finish_calibration(mavlink2.MAV_RESULT_ACCEPTED,
                                                  "[cal] calibration done: gyro"))

    def _send_final(self, ack) -> None:
        link = self._final_link
        link.queue(ack)
        link.flush()

    def _finish_calibration(self, result: int, text: str):
        """End the calibration; returns its final COMMAND_ACK, for the requester's link."""
        _, self._final_link, sysid, compid, _ = self._cal
        self._cal = None
        self.node.statustext(text, mavlink2.MAV_SEVERITY_INFO if result == 0
                             else mavlink2.MAV_SEVERITY_CRITICAL)
        # A retransmission of the finished request must not answer IN_PROGRESS any more.
        self._recent = {k: v for k, v in self._recent.items()
                        if k[2] != mavlink2.MAV_CMD_PREFLIGHT_CALIBRATION}
        return telemetry.command_ack(mavlink2.MAV_CMD_PREFLIGHT_CALIBRATION, result, sysid,
                                     compid, 100 if result == 0 else 0)

    # ---- storage -------------------------------------------------------------------------
    def _preflight_storage(self, m, p, link) -> Outcome:
        n = self.node
        if n.stack.commander.armed:
            return Outcome(Result.TEMPORARILY_REJECTED, "Storage denied: armed")
        action = int(p[0])
        if action == 0:
            return n.load_params()
        if action == 1:
            return n.save_params()
        if action == 2:
            return n.reset_params()
        return Outcome(Result.DENIED, "Storage: param1 must be 0, 1 or 2")

    def _reboot(self, m, p, link) -> Outcome:
        n = self.node
        if int(p[0]) == 0:
            return Outcome(Result.ACCEPTED)  # "do nothing for the autopilot"
        if n.stack.commander.armed:
            return Outcome(Result.TEMPORARILY_REJECTED, "Reboot denied: armed")
        if int(p[0]) in (1, 3):
            n.reboot_requested = True
            return Outcome(Result.ACCEPTED)
        return Outcome(Result.UNSUPPORTED, "Shutdown is not supported in simulation")
