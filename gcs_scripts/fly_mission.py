"""Fly a mission file from start to finish, as an operator would with a ground station:

    python -m gcs_scripts.fly_mission --connect udpout:127.0.0.1:18570 \\
        mission_files/quadrotor_model_square.plan [--timeout 600] [--rtl-at-end]

1. wait for the vehicle's HEARTBEAT;
2. upload the mission (and the geofence and rally points if the file has any);
3. wait for the pre-arm checks (SYS_STATUS health bit MAV_SYS_STATUS_PREARM_CHECK; a vehicle
   that does not report that bit is simply asked to arm);
4. arm (MAV_CMD_COMPONENT_ARM_DISARM) and start the mission (MAV_CMD_MISSION_START, or
   MAV_CMD_DO_SET_MODE to PX4's AUTO.MISSION if the vehicle does not know that command);
5. follow MISSION_CURRENT, MISSION_ITEM_REACHED, HEARTBEAT and GLOBAL_POSITION_INT, showing
   "item i of N, distance to go, mode": one line redrawn in place on a terminal, plain lines
   (one per change, at most one a second) otherwise;
6. finish when the mission has completed and the vehicle has landed and disarmed. With
   ``--rtl-at-end`` a vehicle still in the air when the mission ends is sent home (RTL) first.

The mission counts as completed when the vehicle says so (MISSION_CURRENT.mission_state
COMPLETE, or MISSION_ITEM_REACHED for the last item), or when it switches to RTL because the
current item is NAV_RETURN_TO_LAUNCH. Only signals after our start count.

Exit status: 0 the mission completed (and the vehicle landed and disarmed); 1 the vehicle
refused (upload: the MAV_MISSION_RESULT; arming: MAV_RESULT and the vehicle's STATUSTEXT
reason), did not answer, or stopped before the end (disarmed early, process gone); 2 bad
command line or mission file (checked before connecting); 3 timeout; 130 interrupted. On a
timeout the vehicle is left as it is: it carries on with its mission by itself.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink2

from gcs_scripts import mission_client
from gcs_scripts.link import Link, LinkError, command_long, connect
from gcs_scripts.mission_file import MissionFileError, MissionPlan, read_mission_file
from gcs_scripts.mission_plan import (AMSL_FRAMES, MISSION_TYPE_NAMES, RELATIVE_ALT_FRAMES,
                                      command_name, is_positional)
from gcs_scripts.progress import (MISSION_STATE_ACTIVE, MISSION_STATE_COMPLETE, Position,
                                  StatusOutput, Telemetry, fmt_m, horizontal_distance_m, mode_label)
from gcs_scripts.tool import EXIT_BAD_INPUT, EXIT_FAILED, add_link_arguments
from quadsitl import mission_item as mi

PROG = "python -m gcs_scripts.fly_mission"
EXIT_OK = 0
EXIT_TIMEOUT = 3
EXIT_INTERRUPTED = 130
DEFAULT_TIMEOUT_S = 1800.0       # wall seconds for the whole flight: a battery's worth
DEFAULT_PREARM_TIMEOUT_S = 120.0  # then we ask to arm anyway, to hear the vehicle's reason
DISARM_GRACE_S = 2.0             # a disarm may overtake the last MISSION_CURRENT on the link
LANDED_ARMED_DISARM_S = 10.0     # landed after the mission but still armed: disarm it then
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
PX4_AUTO, PX4_AUTO_MISSION, PX4_AUTO_RTL = 4, 4, 5


class FlightFailed(Exception):
    """The flight could not be done; ``code`` is the exit status to report."""

    def __init__(self, message: str, code: int = EXIT_FAILED):
        super().__init__(message)
        self.code = code


class FlightObserver:
    """Hooks for a caller that records more than the tool prints (``quadsitl fly``)."""

    def on_message(self, m, telemetry: Telemetry) -> None:
        """Every telemetry message, after ``telemetry`` took it in."""

    def on_reached(self, seq: int, telemetry: Telemetry) -> None:
        """MISSION_ITEM_REACHED for ``seq``; ``telemetry.position`` is the latest position."""

    def poll(self) -> None:
        """Called at least every 0.1 s of wall time during the flight."""

    def abort_reason(self) -> str | None:
        """A reason to give up now (e.g. a simulator process exited), or None."""
        return None


@dataclass
class Reached:
    seq: int
    command: int
    wall_s: float                   # time.monotonic() when the message came
    position: Position | None       # the latest GLOBAL_POSITION_INT before it


@dataclass
class FlightResult:
    completed: bool
    code: int
    reason: str
    items: int
    reached: list[Reached] = field(default_factory=list)
    armed_boot_ms: int | None = None     # vehicle time at arming and at the end
    end_boot_ms: int | None = None
    armed_wall_s: float | None = None
    end_wall_s: float | None = None
    final_position: Position | None = None
    statustexts: list[str] = field(default_factory=list)


def short_command(command: int) -> str:
    return command_name(command).removeprefix("MAV_CMD_")


def distance_to_go_m(item: mi.MissionItem, pos: Position | None) -> float | None:
    """Straight-line distance from ``pos`` to where ``item`` takes the vehicle, if it has a
    place: a takeoff climbs where it is (height only), a landing ends on the ground."""
    if pos is None or item.command not in (mi.NAV_WAYPOINT, mi.NAV_TAKEOFF, mi.NAV_LAND,
                                           mi.NAV_LOITER_TIME, mi.NAV_LOITER_UNLIM,
                                           mi.NAV_LOITER_TURNS) or not is_positional(item.command):
        return None
    if item.command == mi.NAV_LAND:
        dz = max(0.0, pos.rel_alt_m)
    elif item.frame in RELATIVE_ALT_FRAMES:
        dz = item.z - pos.rel_alt_m
    elif item.frame in AMSL_FRAMES:
        dz = item.z - pos.alt_amsl_m
    else:
        return None
    if item.command == mi.NAV_TAKEOFF or (item.x == 0 and item.y == 0):
        return abs(dz)
    dh = horizontal_distance_m(pos.lat_deg, pos.lon_deg, item.x / 1e7, item.y / 1e7)
    return math.hypot(dh, dz)


class MissionFlight:
    """One flight of ``plan`` on ``link``; :meth:`run` returns a FlightResult or raises
    FlightFailed (with the partial result in ``self.result``)."""

    def __init__(self, link: Link, plan: MissionPlan, out: StatusOutput,
                 timeout_s: float = DEFAULT_TIMEOUT_S, rtl_at_end: bool = False,
                 prearm_timeout_s: float = DEFAULT_PREARM_TIMEOUT_S,
                 observer: FlightObserver | None = None):
        self.link, self.plan, self.out = link, plan, out
        self.items = list(plan.mission)
        self.n = len(self.items)
        self.rtl_at_end = rtl_at_end
        self.prearm_timeout_s = prearm_timeout_s
        self.observer = observer or FlightObserver()
        self.t = Telemetry()
        self.started_wall = time.monotonic()
        self.deadline = self.started_wall + timeout_s
        self.timeout_s = timeout_s
        self.result = FlightResult(False, EXIT_FAILED, "", self.n)
        self._text_mark = 0
        self._prearm_late = False      # we asked to arm without the pre-arm checks passing
        self._done = False             # the mission has completed

    # ---- receiving ----------------------------------------------------------------------
    def _receive(self, timeout_s: float, handle=None) -> None:
        """Take in the telemetry that arrives within ``timeout_s``, each message in turn
        (``handle(m)`` too, so what we print keeps the vehicle's order)."""
        end = time.monotonic() + max(0.0, timeout_s)
        while True:
            m = self.link.recv(Telemetry.TYPES, max(0.0, end - time.monotonic()))
            if m is None:
                break
            self.t.update(m)
            self.observer.on_message(m, self.t)
            if m.get_type() == "STATUSTEXT":
                self.out.event(f"vehicle: {m.text}")
            if handle is not None:
                handle(m)
            if time.monotonic() >= end:
                break
        self.observer.poll()
        self.out.tick()
        why = self.observer.abort_reason()
        if why:
            raise FlightFailed(why)

    def _texts_since(self, mark: int) -> list[str]:
        seen, out = set(), []
        for _, text in self.link.statustexts[mark:]:
            if text not in seen:
                seen.add(text)
                out.append(text)
        return out

    def _remaining(self) -> float:
        return self.deadline - time.monotonic()

    def _command(self, what: str, command: int, params) -> tuple[bool, str]:
        """(accepted, why not): the MAV_RESULT name and any STATUSTEXT the vehicle gave."""
        mark = len(self.link.statustexts)
        try:
            ack = command_long(self.link, command, params)
        except LinkError as exc:
            raise FlightFailed(f"{what}: {exc}") from None
        if ack.accepted:
            return True, ""
        # PX4 sends its reason as STATUSTEXT, around the same time as the ACK.
        self._receive(0.5)
        texts = self._texts_since(mark)
        why = ack.result_name + (f": {'; '.join(texts)}" if texts else "")
        return False, why

    # ---- display ------------------------------------------------------------------------
    def _current_seq(self) -> int | None:
        if self.t.mission_seq is not None:
            return self.t.mission_seq
        return None if self.t.last_reached is None else self.t.last_reached + 1

    def _status_line(self, phase: str = "") -> str:
        t = self.t
        parts = []
        seq = self._current_seq()
        if phase:
            parts.append(phase)
        elif self._done:
            text = "mission complete"
            if t.home is not None and t.position is not None:
                d = horizontal_distance_m(t.position.lat_deg, t.position.lon_deg, *t.home[:2])
                text += f", home {fmt_m(d)} m away"
            parts.append(text)
        elif seq is not None and self.n:
            seq = min(seq, self.n - 1)
            item = self.items[seq]
            text = f"item {seq + 1} of {self.n} {short_command(item.command)}"
            d = distance_to_go_m(item, t.position)
            if d is not None:
                text += f", {fmt_m(d)} m to go"
            parts.append(text)
        parts.append(mode_label(t.mode) if t.mode else "mode unknown")
        parts.append(t.armed_text())
        parts.append(t.landed_text())
        if t.position is not None:
            parts.append(f"alt {fmt_m(t.position.rel_alt_m)} m")
        return ", ".join(parts)

    # ---- the flight ---------------------------------------------------------------------
    def run(self) -> FlightResult:
        if self.n == 0:
            raise FlightFailed("the mission file has no mission items", EXIT_BAD_INPUT)
        self._upload()
        self._wait_prearm()
        self._arm()
        self._start()
        self._follow()
        return self.result

    def _upload(self) -> None:
        try:
            sent = mission_client.upload_plan(self.link, self.plan)
        except mission_client.MissionTransferError as exc:
            raise FlightFailed(f"upload refused: {exc}" if exc.result is not None
                               else f"upload failed: {exc}") from None
        self.out.event(f"uploaded to system {self.link.target_system}: " + ", ".join(
            f"{len(self.plan.items(t))} {MISSION_TYPE_NAMES[t]} items" for t in sent))

    def _wait_prearm(self) -> None:
        budget_end = time.monotonic() + min(self.prearm_timeout_s, max(0.0, self._remaining()))
        self._text_mark = len(self.link.statustexts)
        # SYS_STATUS comes at 1 Hz: give it a moment before deciding the vehicle has none.
        first_status_by = time.monotonic() + 3.0
        while time.monotonic() < budget_end:
            if self.t.sys_status is not None and (not self.t.prearm_reported or self.t.prearm_ok):
                return
            if self.t.sys_status is None and time.monotonic() > first_status_by:
                return
            self._receive(0.1)
            if self.t.heartbeat is not None:
                self.out.status(self._status_line(
                    f"waiting for pre-arm checks ({self.t.gps_text()})"))
        if self.t.sys_status is not None and self.t.prearm_ok:
            return
        self.out.event(f"pre-arm checks not passed after "
                       f"{time.monotonic() - self.started_wall:.0f} s; asking to arm anyway "
                       "to hear why")
        self._prearm_late = True

    def _arm(self) -> None:
        mark = self._text_mark
        ok, why = self._command("arming", mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, [1])
        if not ok:
            texts = [t for t in self._texts_since(mark) if t not in why]
            extra = f" (earlier: {'; '.join(texts[-3:])})" if texts else ""
            late = " — pre-arm checks had not passed" if self._prearm_late else ""
            raise FlightFailed(f"arming refused: {why}{extra}{late}")
        self.result.armed_wall_s = time.monotonic()
        self.result.armed_boot_ms = self.t.position.time_boot_ms if self.t.position else None
        self.out.event("armed")

    def _start(self) -> None:
        ok, why = self._command("mission start", mavlink2.MAV_CMD_MISSION_START, [0, self.n - 1])
        if not ok and why.startswith("MAV_RESULT_UNSUPPORTED"):
            ok, why = self._command("mission start", mavlink2.MAV_CMD_DO_SET_MODE,
                                    [MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_AUTO,
                                     PX4_AUTO_MISSION])
        if not ok:
            # We armed it on the ground: leave it as we found it.
            try:
                command_long(self.link, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, [0])
            except LinkError:
                pass
            raise FlightFailed(f"mission start refused: {why}")
        self.out.event(f"mission started: {self.n} items")

    def _on_follow_message(self, m) -> None:
        t, f = self.t, self._f
        kind = m.get_type()
        f["fresh"].add(kind)
        if kind == "HEARTBEAT":
            if t.armed:
                f["seen_armed"] = True
            if t.mode != f["last_mode"]:
                self.out.event(f"mode {mode_label(t.mode)}")
                f["last_mode"] = t.mode
            if t.armed and t.mode == "AUTO.MISSION":
                f["active"] = True
            seq = self._current_seq()
            if f["active"] and not f["done"] and t.mode is not None and "RTL" in t.mode \
                    and seq is not None and seq < self.n \
                    and self.items[seq].command == mi.NAV_RETURN_TO_LAUNCH:
                self._mission_done(f"item {seq + 1} of {self.n} returns to launch", seq)
        elif kind == "MISSION_CURRENT":
            if t.mission_state == MISSION_STATE_ACTIVE:
                f["active"] = True
            elif t.mission_state == MISSION_STATE_COMPLETE and f["active"] and not f["done"]:
                self._mission_done("the vehicle reports it complete", self.n - 1)
        elif kind == "MISSION_ITEM_REACHED":
            seq = m.seq
            cmd = self.items[seq].command if 0 <= seq < self.n else 0
            self.result.reached.append(Reached(seq, cmd, time.monotonic(), t.position))
            self.observer.on_reached(seq, t)
            if seq not in f["reached_shown"] or cmd == mi.DO_JUMP:
                f["reached_shown"].add(seq)
                self.out.event(f"reached item {seq + 1} of {self.n} "
                               f"{short_command(cmd) if cmd else ''}".rstrip())
            if seq == self.n - 1 and not f["done"]:
                f["active"] = True
                self._mission_done("last item reached", seq)

    def _mission_done(self, how: str, last_seq: int) -> None:
        f = self._f
        f["done"], f["done_at"], f["fresh"] = True, time.monotonic(), set()
        self._done = True
        f["ended_landing"] = self.items[last_seq].command == mi.NAV_LAND
        self.out.event(f"mission complete ({how})")

    def _follow(self) -> None:
        t = self.t
        self._f = f = {
            "active": False,        # the vehicle has shown our mission running
            "done": False,          # ... and has completed it
            "done_at": 0.0,
            "ended_landing": False,  # the last item was a landing
            "fresh": set(),         # message types received since the mission completed
            "seen_armed": False,    # a HEARTBEAT after our arming said armed
            "last_mode": t.mode,
            "reached_shown": set(),
        }
        disarmed_at = None
        after_mission_acted = False
        landed_armed_since = None
        while True:
            if self._remaining() <= 0:
                self.result.final_position = t.position
                raise FlightFailed(f"timed out after {self.timeout_s:g} s: {self._status_line()}"
                                   + (" (mission completed, not yet landed and disarmed)"
                                      if f["done"] else ""), EXIT_TIMEOUT)
            self._receive(0.1, self._on_follow_message)
            self.out.status(self._status_line())
            done = f["done"]
            if f["seen_armed"] and not t.armed:
                if done:
                    if t.on_ground is False and "EXTENDED_SYS_STATE" in f["fresh"]:
                        raise FlightFailed("the vehicle disarmed in the air after the mission")
                    self._finish("mission completed; landed and disarmed")
                    return
                disarmed_at = disarmed_at or time.monotonic()
                if time.monotonic() - disarmed_at > DISARM_GRACE_S:
                    seq = self._current_seq()
                    where = f"at item {min(seq, self.n - 1) + 1} of {self.n}" \
                        if seq is not None else "before any item"
                    texts = self._texts_since(self._text_mark)
                    raise FlightFailed(f"the vehicle disarmed {where} before the mission "
                                       "completed" + (f"; it said: {'; '.join(texts[-3:])}"
                                                      if texts else ""))
                continue
            disarmed_at = None
            if not done:
                continue
            # After the mission: judge "still flying" only on telemetry sent after its end
            # (the disarm after a final landing may be a heartbeat away).
            fresh = {"HEARTBEAT", "EXTENDED_SYS_STATE"} <= f["fresh"] or (
                "HEARTBEAT" in f["fresh"] and time.monotonic() - f["done_at"] > 3.0)
            coming_down = t.mode is not None and ("RTL" in t.mode or "LAND" in t.mode)
            if fresh and t.armed and t.on_ground is not True and not f["ended_landing"] \
                    and not coming_down and not after_mission_acted:
                after_mission_acted = True
                if self.rtl_at_end:
                    self._return_to_launch()
                else:
                    self.out.event("the mission ended with the vehicle in the air; waiting for "
                                   "it to land and disarm (--rtl-at-end sends it home)")
            if fresh and t.armed and t.on_ground is True:
                landed_armed_since = landed_armed_since or time.monotonic()
                if time.monotonic() - landed_armed_since > LANDED_ARMED_DISARM_S:
                    landed_armed_since = time.monotonic()
                    self.out.event("landed but still armed: disarming")
                    self._command("disarm", mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, [0])
            else:
                landed_armed_since = None

    def _return_to_launch(self) -> None:
        ok, why = self._command("return to launch", mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH, [])
        if not ok:
            ok, why2 = self._command("return to launch", mavlink2.MAV_CMD_DO_SET_MODE,
                                     [MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_AUTO, PX4_AUTO_RTL])
            why = f"{why}; DO_SET_MODE AUTO.RTL: {why2}"
        if not ok:
            raise FlightFailed(f"return to launch refused: {why}")
        self.out.event("returning to launch")

    def _finish(self, reason: str) -> None:
        r = self.result
        r.completed, r.code, r.reason = True, EXIT_OK, reason
        r.end_wall_s = time.monotonic()
        r.final_position = self.t.position
        r.end_boot_ms = self.t.position.time_boot_ms if self.t.position else None
        r.statustexts = [text for _, text in self.link.statustexts]


def fly(link: Link, plan: MissionPlan, out: StatusOutput, **kwargs) -> FlightResult:
    """Fly ``plan``; never raises for the vehicle's refusals: the result says what happened."""
    flight = MissionFlight(link, plan, out, **kwargs)
    try:
        return flight.run()
    except FlightFailed as exc:
        r = flight.result
        r.completed, r.code, r.reason = False, exc.code, str(exc)
        r.end_wall_s = time.monotonic()
        r.final_position = r.final_position or flight.t.position
        r.end_boot_ms = flight.t.position.time_boot_ms if flight.t.position else None
        r.statustexts = [text for _, text in link.statustexts]
        return r
    finally:
        out.close()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG, formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Upload a mission file (.plan or .waypoints), arm, fly it to completion "
                    "and wait until the vehicle has landed and disarmed.",
        epilog="exit status: 0 mission completed; 1 refused/failed (reason printed); 2 bad "
               "command line or file; 3 timeout; 130 interrupted")
    add_link_arguments(p)
    p.add_argument("file", metavar="FILE", help="mission file to fly")
    p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, metavar="S",
                   help=f"give up after S wall seconds (default {DEFAULT_TIMEOUT_S:g})")
    p.add_argument("--prearm-timeout", type=float, default=DEFAULT_PREARM_TIMEOUT_S,
                   metavar="S",
                   help="wait at most S for the pre-arm checks, then ask to arm anyway to hear "
                        f"why not (default {DEFAULT_PREARM_TIMEOUT_S:g})")
    p.add_argument("--rtl-at-end", action="store_true",
                   help="if the vehicle is still in the air when the mission ends, send it "
                        "home (RTL) and wait until it has landed and disarmed")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.timeout > 0 or not args.prearm_timeout >= 0:
        parser.error("--timeout must be > 0 and --prearm-timeout ≥ 0")
    try:
        plan = read_mission_file(args.file)        # a bad file fails before any link
        if not plan.mission:
            raise MissionFileError(f"{args.file}: no mission items to fly")
    except MissionFileError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    out = StatusOutput()
    try:
        with connect(args.connect, args.heartbeat_timeout) as link:
            result = fly(link, plan, out, timeout_s=args.timeout, rtl_at_end=args.rtl_at_end,
                         prearm_timeout_s=args.prearm_timeout)
    except LinkError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        out.close()
        print(f"{PROG}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    if result.completed:
        print(f"{args.file}: {result.reason}", flush=True)
        return EXIT_OK
    print(f"{PROG}: error: {result.reason}", file=sys.stderr)
    return result.code


if __name__ == "__main__":
    sys.exit(main())
