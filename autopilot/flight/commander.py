"""Arming, flight mode and the commands that change them, with PX4's refusals and reasons.

Pure state machine: the node feeds it the estimator and land-detector verdicts in simulated
time and relays its results as COMMAND_ACK + STATUSTEXT.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from quadsitl.modes import FlightMode
from autopilot.flight.vehicle_params import CommanderParams


class Result(IntEnum):
    """Same numbers as MAV_RESULT."""
    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5


@dataclass(frozen=True)
class Outcome:
    result: Result
    reason: str = ""
    follow_up: tuple = ()   # messages to send after the COMMAND_ACK (requested messages)


@dataclass(frozen=True)
class HealthReport:
    """What the pre-arm checks and SYS_STATUS need to know, from the node each tick."""
    gyro_ok: bool
    accel_ok: bool
    mag_ok: bool
    baro_ok: bool
    gps_ok: bool            # 3D fix with enough satellites
    estimator_ok: bool      # converged attitude, velocity and position
    position_ok: bool = True  # a usable local position (PX4's local_position valid)
    gps_quality: str = ""     # why a 3D fix is not good enough (accuracy, satellites), or ""
    battery: str = ""         # why the battery does not allow a flight, or ""
    failsafe: str = ""        # a failsafe that holds (fence breach, link, termination), or ""
    mission_ok: bool = True   # a mission is stored (needed to arm in MISSION)

    def prearm_failure(self) -> str:
        """The first failing pre-arm check in PX4's words, or "" (all pass)."""
        for ok, why in ((self.gyro_ok, "gyro"), (self.accel_ok, "accelerometer"),
                        (self.mag_ok, "compass"), (self.baro_ok, "barometer")):
            if not ok:
                return f"Preflight Fail: {why} not healthy"
        if not self.gps_ok:
            return "Preflight Fail: no 3D GPS fix"
        if self.gps_quality:
            return f"Preflight Fail: {self.gps_quality}"
        if not self.estimator_ok:
            return "Preflight Fail: estimator not converged"
        if self.battery:
            return f"Preflight Fail: {self.battery}"
        return self.failsafe


POSITION_MODES = {FlightMode.TAKEOFF, FlightMode.LOITER, FlightMode.LAND, FlightMode.RTL,
                  FlightMode.MISSION}
# Flown from outside setpoints; the node checks their streams before the commander is asked.
EXTERNAL_MODES = {FlightMode.OFFBOARD, FlightMode.POSCTL, FlightMode.ALTCTL}
FLYABLE_MODES = POSITION_MODES | EXTERNAL_MODES
# Modes that need no horizontal position (offboard: the node checks what its setpoints need).
NO_POSITION_MODES = {FlightMode.LAND, FlightMode.ALTCTL, FlightMode.OFFBOARD}


class Commander:
    def __init__(self, params: CommanderParams | None = None):
        self.params = params or CommanderParams()
        self.armed = False
        self.mode = FlightMode.LOITER
        self.events: list[str] = []   # STATUSTEXT lines for the node to send
        self._landed_s = 0.0
        self._armed_on_ground_s = 0.0
        self._took_off = False
        self.health = HealthReport(False, False, False, False, False, False)

    def _event(self, text: str) -> None:
        self.events.append(text)

    # ---- commands ------------------------------------------------------------------------
    def arm(self, landed: bool, force: bool = False) -> Outcome:
        if self.armed:
            return Outcome(Result.ACCEPTED)
        if not force:
            failure = self.health.prearm_failure()
            if failure:
                self._event(failure)
                return Outcome(Result.DENIED, failure)
            if self.mode not in FLYABLE_MODES:
                why = f"Arming denied: {self.mode.name} not supported"
                self._event(why)
                return Outcome(Result.DENIED, why)
            if self.mode == FlightMode.MISSION and not self.health.mission_ok:
                why = "Arming denied: no valid mission"
                self._event(why)
                return Outcome(Result.DENIED, why)
            if not landed:
                return Outcome(Result.DENIED, "Arming denied: not landed")
        self.armed = True
        self._took_off = False
        self._armed_on_ground_s = 0.0
        self._landed_s = 0.0
        self._event("Armed by external command")
        return Outcome(Result.ACCEPTED)

    def disarm(self, landed: bool, force: bool = False,
               reason: str = "external command") -> Outcome:
        if not self.armed:
            return Outcome(Result.ACCEPTED)
        if not landed and not force:
            why = "Disarming denied: not landed"
            self._event(why)
            return Outcome(Result.DENIED, why)
        self.armed = False
        if self.mode in (FlightMode.LAND, FlightMode.TAKEOFF, FlightMode.RTL):
            self.mode = FlightMode.LOITER
        self._event(f"Disarmed by {reason}")
        return Outcome(Result.ACCEPTED)

    def set_mode(self, mode: FlightMode | None) -> Outcome:
        if mode is None:
            return Outcome(Result.DENIED, "unknown mode")
        if mode == self.mode:
            return Outcome(Result.ACCEPTED)
        if mode not in FLYABLE_MODES:
            why = f"Switching to {mode.name} is not supported yet"
            self._event(why)
            return Outcome(Result.DENIED, why)
        if mode in (FlightMode.TAKEOFF, FlightMode.RTL, FlightMode.LAND) and not self.armed:
            return Outcome(Result.TEMPORARILY_REJECTED, f"{mode.name} denied: disarmed")
        if not self.health.position_ok and mode not in NO_POSITION_MODES:
            # Landing needs no horizontal position; PX4 lands on a degraded estimate too.
            why = f"{mode.name} denied: no valid position estimate"
            self._event(why)
            return Outcome(Result.TEMPORARILY_REJECTED, why)
        self.mode = mode
        return Outcome(Result.ACCEPTED)

    def takeoff(self) -> Outcome:
        if not self.armed:
            why = "Takeoff denied: disarmed"
            self._event(why)
            return Outcome(Result.TEMPORARILY_REJECTED, why)
        return self.set_mode(FlightMode.TAKEOFF)

    def land(self) -> Outcome:
        if not self.armed:
            return Outcome(Result.TEMPORARILY_REJECTED, "Land denied: disarmed")
        return self.set_mode(FlightMode.LAND)

    # ---- time ----------------------------------------------------------------------------
    def update(self, landed: bool, takeoff_reached: bool, dt_s: float) -> None:
        """Automatic transitions: takeoff done → hold; landed → auto-disarm."""
        if not self.armed:
            return
        if not landed:
            self._took_off = True
        if self.mode == FlightMode.TAKEOFF and takeoff_reached:
            self.mode = FlightMode.LOITER
            self._event("Takeoff complete")
        p = self.params
        if landed and self._took_off:
            self._landed_s += dt_s
            if p.disarm_land_s >= 0 and self._landed_s >= p.disarm_land_s:
                self.disarm(True, reason="auto disarm on land")
                return
        else:
            self._landed_s = 0.0
        if landed and not self._took_off and self.mode != FlightMode.TAKEOFF:
            self._armed_on_ground_s += dt_s
            if p.disarm_preflight_s >= 0 and self._armed_on_ground_s >= p.disarm_preflight_s:
                self.disarm(True, reason="auto disarm: no takeoff")
        else:
            self._armed_on_ground_s = 0.0

    def take_events(self) -> list[str]:
        out, self.events = self.events, []
        return out
