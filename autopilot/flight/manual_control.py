"""Stick input (MANUAL_CONTROL) and the stick-driven modes POSCTL and ALTCTL, PX4-style.

Pure: the node passes the message's fields and the autopilot's clock (simulated seconds).

MANUAL_CONTROL as PX4 reads it: x = pitch stick (forward +), y = roll stick (right +), r = yaw
stick (clockwise +), each −1000..1000; z = throttle 0..1000 with 500 the centre (PX4 maps
z/1000·2 − 1, QGroundControl and MAVSDK send it so). INT16_MAX marks an unused axis (MAVLink);
an out-of-range value is treated the same: that axis reads centred, so the vehicle holds on it.

The modes follow PX4's FlightTaskManualPosition / FlightTaskManualAltitude (MPC_POS_MODE 0,
"simple"): dead zone MPC_HOLD_DZ then expo on every stick; horizontal velocity up to
MPC_VEL_MANUAL in the heading frame (POSCTL) or horizontal acceleration g·tan(tilt) with the
tilt up to MPC_MAN_TILT_MAX (ALTCTL); vertical velocity up to MPC_Z_VEL_MAX_UP/DN; yaw rate up
to MPC_MAN_Y_MAX, low-passed with MPC_MAN_Y_TAU and integrated into the yaw setpoint, so the
heading holds when the stick is centred. A centred stick brakes (velocity setpoint 0) and locks
the position (altitude) once the vehicle is slower than MPC_HOLD_MAX_XY (MPC_HOLD_MAX_Z).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.control.cascade import TrajectorySetpoint, VehicleState
from autopilot.control.position_control import PositionControlParams
from quadsitl.airframe import GRAVITY_MPS2
from quadsitl.paramspec import param
from quadsitl.rotation import euler_from_quat

NAN = float("nan")
INT16_MAX = 32767
_isfinite = math.isfinite
# The yaw setpoint may lead the heading by at most this much: if the vehicle cannot turn as
# fast as the stick asks, the setpoint must not wind up a turn it will keep doing after the
# stick is released.
MAX_YAW_LEAD_RAD = 0.5
MAX_TILT_DEG = 89.0          # tan(90°) is infinite; MPC_MAN_TILT_MAX goes to 90 in PX4
NO_MANUAL_CONTROL = "No manual control input"   # PX4's mode-requirement text
NO_LOCAL_POSITION = "No valid local position estimate"


@dataclass(frozen=True)
class ManualControlParams:
    loss_timeout_s: float = param("COM_RC_LOSS_T", 0.5, 0.0, 35.0, "s",
                                  "manual control lost after this long without input")
    vel_manual_mps: float = param("MPC_VEL_MANUAL", 10.0, 3.0, 20.0, "m/s",
                                  "horizontal speed at full stick in Position mode")
    man_tilt_max_deg: float = param("MPC_MAN_TILT_MAX", 35.0, 0.0, 90.0, "deg",
                                    "tilt at full stick in Altitude mode")
    man_yaw_max_degps: float = param("MPC_MAN_Y_MAX", 150.0, 0.0, 400.0, "deg/s",
                                     "yaw rate at full stick")
    man_yaw_tau_s: float = param("MPC_MAN_Y_TAU", 0.08, 0.0, 5.0, "s",
                                 "time constant of the yaw-rate stick filter (0 = off)")
    hold_dz: float = param("MPC_HOLD_DZ", 0.1, 0.0, 1.0, "",
                           "stick dead zone around centre where position/altitude hold")
    xy_expo: float = param("MPC_XY_MAN_EXPO", 0.6, 0.0, 1.0, "",
                           "horizontal stick expo: 0 linear, 1 cubic")
    z_expo: float = param("MPC_Z_MAN_EXPO", 0.6, 0.0, 1.0, "",
                          "throttle stick expo: 0 linear, 1 cubic")
    yaw_expo: float = param("MPC_YAW_EXPO", 0.6, 0.0, 1.0, "", "yaw stick expo: 0 linear, 1 cubic")
    hold_max_xy_mps: float = param("MPC_HOLD_MAX_XY", 0.8, 0.0, 3.0, "m/s",
                                   "position locks below this horizontal speed (0 = at once)")
    hold_max_z_mps: float = param("MPC_HOLD_MAX_Z", 0.6, 0.0, 3.0, "m/s",
                                  "altitude locks below this vertical speed (0 = at once)")


# ---- stick shaping (PX4 mathlib expo / deadzone) --------------------------------------------
def _clamp1(v: float) -> float:
    return -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)


def deadzone(v: float, dz: float) -> float:
    """0 inside ±dz, then linear so that ±1 still maps to ±1 (continuous at the edge)."""
    x = _clamp1(v)
    d = min(max(dz, 0.0), 0.99)
    if abs(x) <= d:
        return 0.0
    return (x - math.copysign(d, x)) / (1.0 - d)


def expo(v: float, e: float) -> float:
    """(1 − e)·x + e·x³: less sensitive near centre, full scale at full stick."""
    x = _clamp1(v)
    ec = min(max(e, 0.0), 1.0)
    return (1.0 - ec) * x + ec * x * x * x


def expo_deadzone(v: float, e: float, dz: float) -> float:
    return expo(deadzone(v, dz), e)


# ---- MANUAL_CONTROL --------------------------------------------------------------------------
@dataclass(frozen=True)
class Sticks:
    """Normalised sticks: pitch (forward +), roll (right +), yaw (clockwise +) in [−1, 1],
    throttle in [0, 1] with 0.5 = hold altitude."""
    pitch: float = 0.0
    roll: float = 0.0
    yaw: float = 0.0
    throttle: float = 0.5
    buttons: int = 0
    invalid_axes: tuple = ()       # names of the axes that were unused or out of range


CENTRED = Sticks()


def _valid(v: int, lo: int, hi: int) -> bool:
    return v != INT16_MAX and lo <= v <= hi


def sticks_from_manual_control(x: int, y: int, z: int, r: int, buttons: int = 0) -> Sticks:
    """MANUAL_CONTROL fields → Sticks; unused / out-of-range axes read centred."""
    bad = tuple(n for n, v, lo in (("x", x, -1000), ("y", y, -1000), ("z", z, 0),
                                   ("r", r, -1000)) if not _valid(v, lo, 1000))
    return Sticks(pitch=x / 1000.0 if "x" not in bad else 0.0,
                  roll=y / 1000.0 if "y" not in bad else 0.0,
                  yaw=r / 1000.0 if "r" not in bad else 0.0,
                  throttle=z / 1000.0 if "z" not in bad else 0.5,
                  buttons=int(buttons), invalid_axes=bad)


class ManualControlInput:
    """The latest sticks and whether manual control is present. Times are the autopilot's
    clock (simulated seconds) and, optionally, a link clock (the node's monotonic wall time):
    an age counts in the slower of the two, so COM_RC_LOSS_T neither trips spuriously when
    the simulation runs faster than the joystick's wall-clock rate nor while it is paused."""

    def __init__(self, params: ManualControlParams | None = None):
        self.params = params or ManualControlParams()
        self.latest: Sticks = CENTRED
        self._last: tuple | None = None          # (sim_s, link_s)

    def on_manual_control(self, now_s: float, x: int, y: int, z: int, r: int,
                          buttons: int = 0, link_s: float | None = None) -> Sticks:
        """Record one MANUAL_CONTROL. A message with no valid axis is no proof of a pilot."""
        s = sticks_from_manual_control(x, y, z, r, buttons)
        if len(s.invalid_axes) < 4:
            self.latest = s
            self._last = (now_s, link_s)
        return s

    def age_s(self, now_s: float, link_s: float | None = None) -> float:
        if self._last is None:
            return math.inf
        age = now_s - self._last[0]
        if link_s is not None and self._last[1] is not None:
            age = min(age, link_s - self._last[1])
        return age

    def present(self, now_s: float, link_s: float | None = None) -> bool:
        return 0.0 <= self.age_s(now_s, link_s) <= self.params.loss_timeout_s

    def lost(self, now_s: float, link_s: float | None = None) -> bool:
        """There was manual control, and none came for longer than COM_RC_LOSS_T."""
        return self._last is not None and not self.present(now_s, link_s)

    def sticks(self, now_s: float, link_s: float | None = None) -> Sticks:
        """What the stick modes should fly: the latest sticks, centred (hold) once lost."""
        return self.latest if self.present(now_s, link_s) else CENTRED


def manual_entry_refusal(manual: ManualControlInput, now_s: float, needs_position: bool,
                         position_ok: bool = True, link_s: float | None = None) -> str:
    """Why POSCTL (needs_position) / ALTCTL may not be entered now, in PX4's words; "" = ok."""
    if needs_position and not position_ok:
        return NO_LOCAL_POSITION
    if not manual.present(now_s, link_s):
        return NO_MANUAL_CONTROL
    return ""


# ---- the stick modes -------------------------------------------------------------------------
def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _unit_disc(a: float, b: float) -> tuple[float, float]:
    """Diagonal full stick must not be faster than straight full stick."""
    n = math.hypot(a, b)
    return (a / n, b / n) if n > 1.0 else (a, b)


class _StickTask:
    """Vertical and yaw handling shared by POSCTL and ALTCTL."""

    def __init__(self, params: ManualControlParams | None = None,
                 pos_params: PositionControlParams | None = None):
        self.params = params or ManualControlParams()
        self.pos_params = pos_params or PositionControlParams()   # MPC_Z_VEL_MAX_UP/DN
        self.z_lock_m = NAN
        self.yaw_sp_rad = NAN
        self.yaw_rate_sp_radps = 0.0

    def reset(self, state: VehicleState) -> None:
        """Mode entry: hold the present altitude and heading (PX4 activate())."""
        self.z_lock_m = float(state.pos_ned_m[2])
        self.yaw_sp_rad = euler_from_quat(state.q_wxyz)[2]
        self.yaw_rate_sp_radps = 0.0

    def _vertical(self, sticks: Sticks, state: VehicleState) -> tuple[float, float]:
        """(z setpoint, vz setpoint): climb rate from the throttle around 0.5, altitude lock."""
        p = self.params
        down = expo_deadzone(1.0 - 2.0 * sticks.throttle, p.z_expo, p.hold_dz)  # +: descend
        pp = self.pos_params
        vz_sp = down * (pp.z_vel_max_dn_mps if down > 0.0 else pp.z_vel_max_up_mps)
        z, vz = float(state.pos_ned_m[2]), float(state.vel_ned_mps[2])
        if vz_sp != 0.0:
            self.z_lock_m = NAN
        elif not _isfinite(self.z_lock_m) and _isfinite(z) and (
                p.hold_max_z_mps <= 0.0 or abs(vz) < p.hold_max_z_mps):
            self.z_lock_m = z                      # braked to a stop: lock here
        return self.z_lock_m, vz_sp

    def _yaw(self, sticks: Sticks, state: VehicleState, dt_s: float) -> tuple[float, float]:
        """(yaw setpoint, yaw-rate feed-forward)."""
        p = self.params
        target = expo_deadzone(sticks.yaw, p.yaw_expo, p.hold_dz) * math.radians(
            p.man_yaw_max_degps)
        yaw = euler_from_quat(state.q_wxyz)[2]
        dt_ok = _isfinite(dt_s) and dt_s > 0.0
        if dt_ok:
            tau = p.man_yaw_tau_s
            alpha = 1.0 if tau <= 0.0 else dt_s / (tau + dt_s)
            self.yaw_rate_sp_radps += alpha * (target - self.yaw_rate_sp_radps)
            if target == 0.0 and abs(self.yaw_rate_sp_radps) < 1e-3:
                self.yaw_rate_sp_radps = 0.0       # settle exactly: the heading then holds
        if not _isfinite(self.yaw_sp_rad):
            self.yaw_sp_rad = yaw
        elif dt_ok:
            ysp = self.yaw_sp_rad + self.yaw_rate_sp_radps * dt_s
            if _isfinite(yaw):
                lead = _wrap_pi(ysp - yaw)
                if abs(lead) > MAX_YAW_LEAD_RAD:
                    ysp = yaw + math.copysign(MAX_YAW_LEAD_RAD, lead)
            self.yaw_sp_rad = _wrap_pi(ysp)
        return self.yaw_sp_rad, self.yaw_rate_sp_radps

    def _heading(self, state: VehicleState) -> float:
        """The frame the horizontal sticks act in: the yaw setpoint (smooth), else the yaw."""
        y = self.yaw_sp_rad
        return y if _isfinite(y) else euler_from_quat(state.q_wxyz)[2]


class PositionControlTask(_StickTask):
    """POSCTL: sticks → velocity in the heading frame; centred → brake, then hold position."""

    def __init__(self, params: ManualControlParams | None = None,
                 pos_params: PositionControlParams | None = None):
        super().__init__(params, pos_params)
        self.xy_lock_m = (NAN, NAN)

    def reset(self, state: VehicleState) -> None:
        super().reset(state)
        self.xy_lock_m = (NAN, NAN)    # PX4 brakes first and locks where it stopped

    def update(self, sticks: Sticks, state: VehicleState, dt_s: float) -> TrajectorySetpoint:
        p = self.params
        yaw_sp, yaw_rate = self._yaw(sticks, state, dt_s)
        fwd, right = _unit_disc(expo_deadzone(sticks.pitch, p.xy_expo, p.hold_dz),
                                expo_deadzone(sticks.roll, p.xy_expo, p.hold_dz))
        h = self._heading(state)
        c, s = math.cos(h), math.sin(h)
        k = p.vel_manual_mps
        vn, ve = k * (c * fwd - s * right), k * (s * fwd + c * right)
        x, y = float(state.pos_ned_m[0]), float(state.pos_ned_m[1])
        speed = math.hypot(float(state.vel_ned_mps[0]), float(state.vel_ned_mps[1]))
        if fwd != 0.0 or right != 0.0:
            self.xy_lock_m = (NAN, NAN)
        elif not _isfinite(self.xy_lock_m[0]) and _isfinite(x) and _isfinite(y) and (
                p.hold_max_xy_mps <= 0.0 or speed < p.hold_max_xy_mps):
            self.xy_lock_m = (x, y)
        z_sp, vz = self._vertical(sticks, state)
        return TrajectorySetpoint(pos_ned_m=(*self.xy_lock_m, z_sp), vel_ned_mps=(vn, ve, vz),
                                  yaw_rad=yaw_sp, yaw_rate_radps=yaw_rate)


class AltitudeControlTask(_StickTask):
    """ALTCTL: roll/pitch sticks → tilt, flown as a horizontal acceleration setpoint
    g·tan(tilt) in NED (no horizontal position or velocity control); altitude as POSCTL."""

    def update(self, sticks: Sticks, state: VehicleState, dt_s: float) -> TrajectorySetpoint:
        p = self.params
        yaw_sp, yaw_rate = self._yaw(sticks, state, dt_s)
        # PX4 StickTiltXY takes the raw sticks: no dead zone or expo on tilt.
        fwd, right = _unit_disc(_clamp1(sticks.pitch), _clamp1(sticks.roll))
        deflection = math.hypot(fwd, right)
        an = an_e = 0.0
        if deflection > 0.0:
            tilt = deflection * math.radians(min(p.man_tilt_max_deg, MAX_TILT_DEG))
            acc = GRAVITY_MPS2 * math.tan(tilt) / deflection
            h = self._heading(state)
            c, s = math.cos(h), math.sin(h)
            an, an_e = acc * (c * fwd - s * right), acc * (s * fwd + c * right)
        z_sp, vz = self._vertical(sticks, state)
        return TrajectorySetpoint(pos_ned_m=(NAN, NAN, z_sp), vel_ned_mps=(NAN, NAN, vz),
                                  acc_ned_mps2=(an, an_e, NAN), yaw_rad=yaw_sp,
                                  yaw_rate_radps=yaw_rate)
