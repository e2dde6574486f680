"""Failsafes: which condition is active, and what to do when one starts (PX4's names and actions).

Pure state machine. The node measures each condition (link silence on the link clock, battery
charge, fence breach, position validity, motor health, a termination command) and passes a
``FailsafeInputs`` every outer-loop tick; ``update`` returns the failsafes that *started*, each
with its action, and keeps the set that is active (for the pre-arm check "no failsafe active",
SYS_STATUS and HEARTBEAT's system_status). An action is taken once when its condition starts,
as PX4 does: the operator may take over afterwards by switching mode, and the same condition
acts again only after it has cleared. Actions are ordered by severity, and the node applies the
most severe of those that start together.

Battery levels (BAT_LOW_THR > BAT_CRIT_THR > BAT_EMERGEN_THR, state of charge as a fraction)
only rise in severity while armed, so a sagging voltage that recovers does not re-trigger.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

from quadsitl.paramspec import param


class Action(IntEnum):
    """In order of severity; the value orders them, not a MAVLink number."""
    NONE = 0
    WARN = 1
    HOLD = 2
    RTL = 3
    LAND = 4
    DISARM = 5
    TERMINATE = 6


ACTION_TEXT = {Action.WARN: "Warning", Action.HOLD: "Hold", Action.RTL: "Return",
               Action.LAND: "Land", Action.DISARM: "Disarm", Action.TERMINATE: "Terminate"}

# NAV_DLL_ACT: 0 Disabled, 1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm (PX4 numbering).
DLL_ACTIONS = {0: Action.NONE, 1: Action.HOLD, 2: Action.RTL, 3: Action.LAND,
               5: Action.TERMINATE, 6: Action.DISARM}
# GF_ACTION: 0 None, 1 Warning, 2 Hold, 3 Return, 4 Terminate, 5 Land.
GF_ACTIONS = {0: Action.NONE, 1: Action.WARN, 2: Action.HOLD, 3: Action.RTL,
              4: Action.TERMINATE, 5: Action.LAND}


@dataclass(frozen=True)
class FailsafeParams:
    dl_loss_s: float = param("COM_DL_LOSS_T", 10.0, 5.0, 300.0, "s",
                             "ground-station heartbeat silence that counts as a lost data link")
    dl_action: int = param("NAV_DLL_ACT", 0, 0, 6, "",
                           "data link loss: 0 off, 1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm",
                           is_int=True)
    bat_low_frac: float = param("BAT_LOW_THR", 0.15, 0.12, 0.5, "",
                                "state of charge (fraction) below which the battery is low")
    bat_crit_frac: float = param("BAT_CRIT_THR", 0.07, 0.05, 0.25, "",
                                 "state of charge below which the battery is critical")
    bat_emergency_frac: float = param("BAT_EMERGEN_THR", 0.05, 0.03, 0.1, "",
                                      "state of charge below which the battery is an emergency")
    bat_action: int = param("COM_LOW_BAT_ACT", 0, 0, 3, "",
                            "battery: 0 warn, 2 Land at critical, 3 Return at critical and Land "
                            "at emergency", is_int=True)
    gf_action: int = param("GF_ACTION", 2, 0, 5, "",
                           "geofence breach: 0 none, 1 warn, 2 Hold, 3 Return, 4 Terminate, 5 Land",
                           is_int=True)
    gf_max_hor_m: float = param("GF_MAX_HOR_DIST", 0.0, 0.0, 10000.0, "m",
                                "maximum horizontal distance from home, 0 = no limit")
    gf_max_ver_m: float = param("GF_MAX_VER_DIST", 0.0, 0.0, 10000.0, "m",
                                "maximum height above home, 0 = no limit")
    pos_loss_s: float = param("COM_POS_FS_DELAY", 1.0, 0.0, 100.0, "s",
                              "position (GPS) lost this long → land on dead reckoning")
    motor_detect: int = param("FD_ACT_EN", 1, 0, 1, "",
                              "1 = detect degraded and lost motors (and land)", is_int=True)
    motor_degraded_eff: float = param("QS_MOT_DEG_EFF", 0.6, 0.1, 0.95, "",
                                      "estimated motor efficiency below which it is degraded")
    motor_lost_eff: float = param("QS_MOT_LOST_EFF", 0.2, 0.0, 0.5, "",
                                  "estimated motor efficiency below which it is lost")
    motor_detect_s: float = param("QS_MOT_DET_T", 0.5, 0.05, 5.0, "s",
                                  "a motor's efficiency must stay low this long to be declared")


@dataclass(frozen=True)
class FailsafeInputs:
    armed: bool
    in_air: bool
    gcs_seen: bool = False                 # a ground station has sent a heartbeat
    gcs_silence_s: float = 0.0             # since its last heartbeat, on the link clock
    battery_frac: float = math.nan         # state of charge, NaN = unknown
    fence_breach: str = ""                 # why the vehicle is outside its fence, "" = inside
    position_ok: bool = True               # a valid horizontal position estimate (GPS aided)
    needs_position: bool = True            # the mode flying needs one
    motor_eff: tuple = ()                  # estimated efficiency per motor (NaN = not known)
    terminate: bool = False                # MAV_CMD_DO_FLIGHTTERMINATION received


@dataclass(frozen=True)
class Trigger:
    name: str          # stable key: "datalink", "battery", "fence", "position", "motor", ...
    action: Action
    reason: str        # ≤ 30 characters: goes after "Failsafe activated: "
    motor: int = 0     # 1-based motor number for a motor failure, else 0
    motor_lost: bool = False

    @property
    def texts(self) -> tuple[str, str]:
        """STATUSTEXT lines (critical), each ≤ 50 characters, as the offboard failsafe's."""
        first = "Failsafe activated: " + self.reason
        if self.action in (Action.NONE, Action.WARN):
            return (first,)
        return first, "Failsafe: " + ACTION_TEXT[self.action]


class Failsafe:
    def __init__(self, params: FailsafeParams | None = None):
        self.params = params or FailsafeParams()
        self.reset()

    def reset(self) -> None:
        self.active: dict[str, Trigger] = {}
        self.battery_level = 0          # 0 ok, 1 low, 2 critical, 3 emergency
        self.terminated = False
        self.motor_failed: Trigger | None = None
        self._low_since: dict[str, float] = {}   # condition → seconds it has held

    # ---- the conditions ---------------------------------------------------------------------
    def _battery(self, inp: FailsafeInputs) -> Trigger | None:
        p, frac = self.params, inp.battery_frac
        if not math.isfinite(frac):
            return None
        level = 3 if frac <= p.bat_emergency_frac else 2 if frac <= p.bat_crit_frac else \
            1 if frac <= p.bat_low_frac else 0
        if inp.armed:
            level = max(level, self.battery_level)   # never back while flying
        self.battery_level = level
        if level == 0:
            return None
        act = Action.WARN
        if p.bat_action == 2 and level >= 2:
            act = Action.LAND
        elif p.bat_action == 3:
            act = Action.LAND if level == 3 else Action.RTL if level == 2 else Action.WARN
        name = ("", "low", "critical", "emergency")[level]
        return Trigger(f"battery_{name}", act, f"battery {name}")

    def _held(self, key: str, condition: bool, hold_s: float, dt_s: float) -> bool:
        if not condition:
            self._low_since.pop(key, None)
            return False
        t = self._low_since[key] = self._low_since.get(key, 0.0) + dt_s
        return t >= hold_s - 1e-9

    def _conditions(self, inp: FailsafeInputs, dt_s: float) -> list[Trigger]:
        p = self.params
        out = []
        if inp.terminate or self.terminated:
            self.terminated = True
            out.append(Trigger("termination", Action.TERMINATE, "flight termination"))
        act = DLL_ACTIONS.get(p.dl_action, Action.NONE)
        if inp.armed and inp.gcs_seen and inp.gcs_silence_s > p.dl_loss_s and act != Action.NONE:
            out.append(Trigger("datalink", act, "no ground station link"))
        bat = self._battery(inp)
        if bat is not None:
            out.append(bat)
        act = GF_ACTIONS.get(p.gf_action, Action.NONE)
        if inp.fence_breach and act != Action.NONE:
            out.append(Trigger("fence", act, inp.fence_breach[:30]))
        if self._held("position", inp.armed and inp.in_air and inp.needs_position
                      and not inp.position_ok, p.pos_loss_s, dt_s):
            out.append(Trigger("position", Action.LAND, "no position (GPS lost)"))
        if p.motor_detect and inp.armed and inp.in_air:
            self._motors(inp, dt_s)
        if self.motor_failed is not None:
            out.append(self.motor_failed)
        return out

    def _motors(self, inp: FailsafeInputs, dt_s: float) -> None:
        """Declare the first motor whose efficiency stays low; a lost one supersedes a
        degraded one (the node then gives up yaw), nothing clears it but a reset."""
        p = self.params
        for i, eff in enumerate(inp.motor_eff):
            lost = self._held(f"motor{i}_lost", eff < p.motor_lost_eff, p.motor_detect_s, dt_s)
            low = self._held(f"motor{i}_low", eff < p.motor_degraded_eff, p.motor_detect_s, dt_s)
            prev = self.motor_failed
            if lost and (prev is None or not prev.motor_lost):
                self.motor_failed = Trigger("motor_lost", Action.LAND, f"motor {i + 1} lost",
                                            motor=i + 1, motor_lost=True)
            elif low and prev is None:
                self.motor_failed = Trigger("motor_degraded", Action.LAND,
                                            f"motor {i + 1} degraded", motor=i + 1)

    # ---- the tick ---------------------------------------------------------------------------
    def update(self, inp: FailsafeInputs, dt_s: float) -> list[Trigger]:
        """The failsafes that started now, most severe first."""
        now = {t.name: t for t in self._conditions(inp, dt_s)}
        started = [t for name, t in now.items() if name not in self.active]
        self.active = now
        return sorted(started, key=lambda t: -t.action)

    @property
    def any_active(self) -> bool:
        """A failsafe that acts (more than a warning) holds now."""
        return any(t.action >= Action.HOLD for t in self.active.values())

    @property
    def emergency(self) -> bool:
        """The vehicle is in trouble beyond a failsafe: MAV_STATE_EMERGENCY."""
        return self.battery_level >= 3 or self.motor_failed is not None

    def prearm_failure(self) -> str:
        """PX4-style reason why arming must wait for a failsafe to clear, or ""."""
        for t in self.active.values():
            if t.action >= Action.HOLD:
                return f"Arming denied: {t.reason}"
        return ""
