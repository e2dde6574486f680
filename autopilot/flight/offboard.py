"""OFFBOARD mode building blocks: setpoint decoding and validation, stream monitor, loss action.

Pure: the node passes the decoded MAVLink fields as plain numbers, the present VehicleState and
the times: the autopilot's clock (simulated seconds) and optionally the node's link clock,
which scales the stream timers with the speed factor (see ``_elapsed``). Nothing here reads a
socket or a clock.

Decoding follows PX4's mavlink receiver where PX4 defines the behaviour and the MAVLink spec
where PX4 is silent:

* SET_POSITION_TARGET_LOCAL_NED → TrajectorySetpoint (NaN = not controlled). Frames:
  LOCAL_NED (1) as given; LOCAL_OFFSET_NED (7) position relative to the present position;
  BODY_NED (8) velocity/acceleration in the heading frame (rotated by the present yaw, z not
  rotated, as PX4 does for velocity), position as LOCAL_NED (the spec's meaning; PX4 drops it);
  BODY_OFFSET_NED (9) everything in the heading frame, position and yaw relative to the present
  ones. Acceleration is rotated by yaw only, not the full attitude as PX4 does: a setpoint that
  depends on the tilt it produces would feed back on itself. FORCE_SET is refused, as in PX4.
* SET_POSITION_TARGET_GLOBAL_INT → TrajectorySetpoint through a converter the node passes
  (lat_deg, lon_deg, alt_amsl_m) → NED, so this module has no geodesy of its own. Frames
  GLOBAL (0/5, AMSL) and GLOBAL_RELATIVE_ALT (3/6, above home); terrain frames are refused.
* SET_ATTITUDE_TARGET → AttitudeSetpoint for the cascade's attitude stage.

A setpoint is refused, with a reason short enough for one STATUSTEXT (≤ 50 characters), when a
field it uses is NaN/inf, it leaves the envelope (OffboardLimits), it masks everything, it sets
x without y (the position controller controls x and y in pairs), it leaves the horizontal or
the vertical axis uncontrolled, or its frame is unsupported. Refused setpoints are not proof of
life: like PX4, only accepted ones refresh the stream.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from autopilot.control.attitude_control import AttitudeControlParams
from autopilot.control.cascade import TrajectorySetpoint, VehicleState
from autopilot.control.position_control import PositionControlParams
from quadsitl.modes import FlightMode
from quadsitl.paramspec import param
from quadsitl.rotation import euler_from_quat

NAN = float("nan")
NAN3 = (NAN, NAN, NAN)
NAN4 = (NAN, NAN, NAN, NAN)
_isfinite = math.isfinite

# MAV_FRAME (common.xml). The _INT global frames are deprecated synonyms of the plain ones.
FRAME_GLOBAL = 0
FRAME_LOCAL_NED = 1
FRAME_GLOBAL_RELATIVE_ALT = 3
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
FRAME_LOCAL_OFFSET_NED = 7
FRAME_BODY_NED = 8
FRAME_BODY_OFFSET_NED = 9
FRAME_GLOBAL_TERRAIN_ALT = 10
FRAME_GLOBAL_TERRAIN_ALT_INT = 11

# POSITION_TARGET_TYPEMASK: a set bit means "ignore this field".
IGNORE_X, IGNORE_Y, IGNORE_Z = 1, 2, 4
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 8, 16, 32
IGNORE_AX, IGNORE_AY, IGNORE_AZ = 64, 128, 256
FORCE_SET = 512
IGNORE_YAW = 1024
IGNORE_YAW_RATE = 2048

# ATTITUDE_TARGET_TYPEMASK
IGNORE_ROLL_RATE, IGNORE_PITCH_RATE, IGNORE_BODY_YAW_RATE = 1, 2, 4
THRUST_BODY_SET = 32
IGNORE_THROTTLE = 64
IGNORE_ATTITUDE = 128

# Entry needs a stream at ≥ 2 Hz: no gap between accepted setpoints longer than this.
ENTRY_MAX_GAP_S = 0.5
RATE_WINDOW_S = 1.0         # rate_hz counts the accepted setpoints of this last window
_RATE_MAX_SAMPLES = 512     # bounds memory against a flood; the rate then reads ≥ 512 Hz
_LIMIT_TOL = 1.0 + 1e-6     # MAVLink floats are float32: a value sent at the limit may round up
_PREFIX = "Offboard sp rejected: "

# COM_OBL_RC_ACT (PX4 commander_params.c)
OBL_POSITION, OBL_ALTITUDE, OBL_STABILIZED, OBL_RETURN = 0, 1, 2, 3
OBL_LAND, OBL_HOLD, OBL_TERMINATE, OBL_DISARM = 4, 5, 6, 7

NO_OFFBOARD_SIGNAL = "No offboard signal"   # PX4's mode-requirement text, word for word
NO_LOCAL_POSITION = "No valid local position estimate"


@dataclass(frozen=True)
class OffboardParams:
    loss_timeout_s: float = param("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "s",
                                  "offboard setpoint stream lost after this long without one")
    loss_action: int = param("COM_OBL_RC_ACT", 0, 0, 7, "",
                             "offboard loss: 0 Position 1 Altitude 2 Stabilized 3 Return 4 Land "
                             "5 Hold 6 Terminate 7 Disarm", is_int=True)
    entry_stream_s: float = param("QS_OF_ENTRY_T", 0.0, 0.0, 5.0, "s",
                                  "OFFBOARD entry needs an unbroken >= 2 Hz setpoint stream "
                                  "this long (0: one fresh setpoint, as PX4 firmware)")
    max_dist_m: float = param("QS_OF_MAX_DIST", 10_000.0, 1.0, 1_000_000.0, "m",
                              "offboard position setpoints farther than this from the origin "
                              "are rejected")
    max_acc_mps2: float = param("QS_OF_MAX_ACC", 20.0, 1.0, 100.0, "m/s²",
                                "offboard acceleration setpoints above this norm are rejected")


@dataclass(frozen=True)
class OffboardLimits:
    """The envelope a setpoint must stay in. Plain numbers, built from the live parameters
    (``from_params``) so the speed limits are the position controller's own."""
    max_dist_m: float = 10_000.0
    max_xy_vel_mps: float = 12.0
    max_up_mps: float = 3.0
    max_down_mps: float = 1.5
    max_acc_mps2: float = 20.0
    max_rates_frd_radps: tuple = (math.radians(220.0), math.radians(220.0), math.radians(200.0))

    @classmethod
    def from_params(cls, offboard: OffboardParams, pos: PositionControlParams,
                    att: AttitudeControlParams) -> "OffboardLimits":
        return cls(offboard.max_dist_m, pos.xy_vel_max_mps, pos.z_vel_max_up_mps,
                   pos.z_vel_max_dn_mps, offboard.max_acc_mps2,
                   (math.radians(att.rollrate_max_degps), math.radians(att.pitchrate_max_degps),
                    math.radians(att.yawrate_max_degps)))


@dataclass(frozen=True)
class AttitudeSetpoint:
    """SET_ATTITUDE_TARGET decoded. NaN = not given: the quaternion (all four), a body rate,
    or the thrust (PX4 then keeps the previous thrust)."""
    q_sp_wxyz: tuple = NAN4
    rates_sp_frd_radps: tuple = NAN3
    thrust_frac: float = NAN      # collective thrust, 0..1 of the maximum


@dataclass(frozen=True)
class OffboardSetpoint:
    """A decoded offboard message: exactly one of ``trajectory`` / ``attitude``, or a refusal."""
    trajectory: TrajectorySetpoint | None = None
    attitude: AttitudeSetpoint | None = None
    reason: str = ""              # non-empty: refused; send as STATUSTEXT (rate-limited)

    @property
    def ok(self) -> bool:
        return not self.reason

    @property
    def needs_position(self) -> bool:
        """A position component is controlled: needs a valid local position (PX4)."""
        t = self.trajectory
        return t is not None and any(_isfinite(v) for v in t.pos_ned_m)


def _reject(why: str) -> OffboardSetpoint:
    return OffboardSetpoint(reason=_PREFIX + why)


def _masked(values, mask: int, bits) -> tuple:
    return tuple(NAN if mask & b else float(v) for v, b in zip(values, bits))


def _check_fields(mask: int, pos, vel, acc, yaw: float, yaw_rate: float,
                  pos_names=("x", "y", "z")) -> str:
    """The refusal for the fields a type_mask uses (NaN/inf, pairing, force), or ""."""
    if mask & FORCE_SET and (mask & 0x1C0) != 0x1C0:
        return "force not supported"
    names = (pos_names, ("vx", "vy", "vz"), ("afx", "afy", "afz"))
    bits = ((IGNORE_X, IGNORE_Y, IGNORE_Z), (IGNORE_VX, IGNORE_VY, IGNORE_VZ),
            (IGNORE_AX, IGNORE_AY, IGNORE_AZ))
    for values, ns, bs in zip((pos, vel, acc), names, bits):
        for v, n, b in zip(values, ns, bs):
            if not mask & b and not _isfinite(v):
                return f"{n} not finite"
    if not mask & IGNORE_YAW and not _isfinite(yaw):
        return "yaw not finite"
    if not mask & IGNORE_YAW_RATE and not _isfinite(yaw_rate):
        return "yaw_rate not finite"
    for bs, n in zip(bits, ("", "v", "a")):
        if bool(mask & bs[0]) != bool(mask & bs[1]):
            return f"{n}x/{n}y not paired"
    return ""


def _check_control(sp: TrajectorySetpoint) -> str:
    """Both axes must be controlled by something, as the position controller requires."""
    p, v, a = sp.pos_ned_m, sp.vel_ned_mps, sp.acc_ned_mps2
    xy = _isfinite(p[0]) or _isfinite(v[0]) or _isfinite(a[0])
    z = _isfinite(p[2]) or _isfinite(v[2]) or _isfinite(a[2])
    if not xy and not z:
        return "all fields ignored"
    if not xy:
        return "no horizontal setpoint"
    if not z:
        return "no vertical setpoint"
    return ""


def _check_envelope(sp: TrajectorySetpoint, lim: OffboardLimits) -> str:
    p, v, a = sp.pos_ned_m, sp.vel_ned_mps, sp.acc_ned_mps2
    dist = math.sqrt(sum(c * c for c in p if _isfinite(c)))
    if dist > lim.max_dist_m * _LIMIT_TOL:
        return f"{dist:.0f} m from origin"
    if _isfinite(v[0]):
        h = math.hypot(v[0], v[1])
        if h > lim.max_xy_vel_mps * _LIMIT_TOL:
            return f"speed {h:.1f} > {lim.max_xy_vel_mps:.1f} m/s"
    if _isfinite(v[2]):
        if -v[2] > lim.max_up_mps * _LIMIT_TOL:
            return f"climb {-v[2]:.1f} > {lim.max_up_mps:.1f} m/s"
        if v[2] > lim.max_down_mps * _LIMIT_TOL:
            return f"descent {v[2]:.1f} > {lim.max_down_mps:.1f} m/s"
    an = math.sqrt(sum(c * c for c in a if _isfinite(c)))
    if an > lim.max_acc_mps2 * _LIMIT_TOL:
        return f"accel {an:.1f} > {lim.max_acc_mps2:.1f} m/s^2"
    yr = sp.yaw_rate_radps
    if _isfinite(yr) and abs(yr) > lim.max_rates_frd_radps[2] * _LIMIT_TOL:
        return (f"yaw rate {math.degrees(abs(yr)):.0f} > "
                f"{math.degrees(lim.max_rates_frd_radps[2]):.0f} deg/s")
    return ""


def _finish(sp: TrajectorySetpoint, lim: OffboardLimits) -> OffboardSetpoint:
    why = _check_control(sp) or _check_envelope(sp, lim)
    return _reject(why) if why else OffboardSetpoint(trajectory=sp)


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _rot_yaw(v, c: float, s: float) -> tuple:
    """Heading frame (forward, right, down) → NED; NaN stays NaN (x, y come in pairs)."""
    return (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])


def decode_local_ned(state: VehicleState, coordinate_frame: int, type_mask: int, pos, vel, acc,
                     yaw: float, yaw_rate: float,
                     limits: OffboardLimits | None = None) -> OffboardSetpoint:
    """SET_POSITION_TARGET_LOCAL_NED: ``pos``/``vel``/``acc`` are (x, y, z), (vx, vy, vz),
    (afx, afy, afz) as sent; ``state`` is the present estimate (for body and offset frames)."""
    lim = limits or OffboardLimits()
    frame = int(coordinate_frame)
    if frame not in (FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED,
                     FRAME_BODY_OFFSET_NED):
        return _reject(f"frame {frame} unsupported")
    mask = int(type_mask)
    why = _check_fields(mask, pos, vel, acc, yaw, yaw_rate)
    if why:
        return _reject(why)
    p = _masked(pos, mask, (IGNORE_X, IGNORE_Y, IGNORE_Z))
    v = _masked(vel, mask, (IGNORE_VX, IGNORE_VY, IGNORE_VZ))
    a = _masked(acc, mask, (IGNORE_AX, IGNORE_AY, IGNORE_AZ))
    y = NAN if mask & IGNORE_YAW else float(yaw)
    yr = NAN if mask & IGNORE_YAW_RATE else float(yaw_rate)
    body = frame in (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED)
    offset = frame in (FRAME_LOCAL_OFFSET_NED, FRAME_BODY_OFFSET_NED)
    here = tuple(float(c) for c in state.pos_ned_m)
    heading = euler_from_quat(state.q_wxyz)[2]
    if body and not _isfinite(heading):
        return _reject("no heading estimate")
    c, s = (math.cos(heading), math.sin(heading)) if body else (1.0, 0.0)
    if body:
        v, a = _rot_yaw(v, c, s), _rot_yaw(a, c, s)
    if offset:
        if any(_isfinite(pc) and not _isfinite(hc) for pc, hc in zip(p, here)):
            return _reject("no position estimate")
        p = _rot_yaw(p, c, s) if body else p
        p = tuple(pc + hc for pc, hc in zip(p, here))
    if frame == FRAME_BODY_OFFSET_NED and _isfinite(y):
        y = _wrap_pi(heading + y)     # a yaw in a body-fixed frame is relative to the heading
    return _finish(TrajectorySetpoint(p, v, a, y, yr), lim)


def decode_global_int(coordinate_frame: int, type_mask: int, lat_int: int, lon_int: int,
                      alt_m: float, vel, acc, yaw: float, yaw_rate: float, to_ned,
                      home_alt_amsl_m: float = NAN,
                      limits: OffboardLimits | None = None) -> OffboardSetpoint:
    """SET_POSITION_TARGET_GLOBAL_INT. ``to_ned(lat_deg, lon_deg, alt_amsl_m)`` → (n, e, d) in
    the local frame, or None while the node has no global origin; ``home_alt_amsl_m`` makes
    the relative-altitude frames usable (NaN: no home)."""
    lim = limits or OffboardLimits()
    frame = int(coordinate_frame)
    if frame in (FRAME_GLOBAL_TERRAIN_ALT, FRAME_GLOBAL_TERRAIN_ALT_INT):
        return _reject("terrain altitude unsupported")
    if frame not in (FRAME_GLOBAL, FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT,
                     FRAME_GLOBAL_RELATIVE_ALT_INT):
        return _reject(f"frame {frame} unsupported")
    mask = int(type_mask)
    lat_deg, lon_deg = lat_int * 1e-7, lon_int * 1e-7
    why = _check_fields(mask, (lat_deg, lon_deg, alt_m), vel, acc, yaw, yaw_rate,
                        ("lat", "lon", "alt"))
    if why:
        return _reject(why)
    pos_bits = mask & (IGNORE_X | IGNORE_Y | IGNORE_Z)
    n = e = d = NAN
    if pos_bits not in (0, IGNORE_X | IGNORE_Y | IGNORE_Z):
        # PX4 uses a global position only when all three are given: lat/lon alone has no
        # height in this frame, an altitude alone no place to convert it at.
        return _reject("lat, lon, alt not given together")
    if pos_bits == 0:
        if not (-90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0):
            return _reject("lat/lon out of range")
        relative = frame in (FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT)
        if relative and not _isfinite(home_alt_amsl_m):
            return _reject("no home altitude")
        ned = None if to_ned is None else to_ned(
            lat_deg, lon_deg, home_alt_amsl_m + alt_m if relative else float(alt_m))
        if ned is None:
            return _reject("no global origin")
        n, e, d = (float(c) for c in ned)
    v = _masked(vel, mask, (IGNORE_VX, IGNORE_VY, IGNORE_VZ))
    a = _masked(acc, mask, (IGNORE_AX, IGNORE_AY, IGNORE_AZ))
    y = NAN if mask & IGNORE_YAW else float(yaw)
    yr = NAN if mask & IGNORE_YAW_RATE else float(yaw_rate)
    return _finish(TrajectorySetpoint((n, e, d), v, a, y, yr), lim)


def decode_attitude_target(type_mask: int, q_wxyz, body_roll_rate: float,
                           body_pitch_rate: float, body_yaw_rate: float, thrust: float,
                           limits: OffboardLimits | None = None) -> OffboardSetpoint:
    """SET_ATTITUDE_TARGET: attitude quaternion (w, x, y, z; body FRD → NED), body rates
    (rad/s) and collective thrust 0..1, each unless masked."""
    lim = limits or OffboardLimits()
    mask = int(type_mask)
    if mask & THRUST_BODY_SET:
        return _reject("thrust_body unsupported")
    rate_bits = (IGNORE_ROLL_RATE, IGNORE_PITCH_RATE, IGNORE_BODY_YAW_RATE)
    use_att, use_thr = not mask & IGNORE_ATTITUDE, not mask & IGNORE_THROTTLE
    use_rates = tuple(not mask & b for b in rate_bits)
    if not (use_att or use_thr or any(use_rates)):
        return _reject("all fields ignored")
    q_sp = NAN4
    if use_att:
        q = tuple(float(c) for c in q_wxyz)
        n = math.sqrt(sum(c * c for c in q))
        if not _isfinite(n):
            return _reject("quaternion not finite")
        if abs(n - 1.0) > 0.1:     # far from unit: garbage, not rounding; refuse, don't guess
            return _reject("quaternion not unit")
        q_sp = tuple(c / n for c in q)
    rates = []
    for used, r, rmax, name in zip(use_rates, (body_roll_rate, body_pitch_rate, body_yaw_rate),
                                   lim.max_rates_frd_radps, ("roll", "pitch", "yaw")):
        if not used:
            rates.append(NAN)
            continue
        if not _isfinite(r):
            return _reject(f"{name} rate not finite")
        if abs(r) > rmax * _LIMIT_TOL:
            return _reject(f"{name} rate {math.degrees(abs(r)):.0f} > "
                           f"{math.degrees(rmax):.0f} deg/s")
        rates.append(float(r))
    thr = NAN
    if use_thr:
        if not _isfinite(thrust):
            return _reject("thrust not finite")
        if not 0.0 <= thrust <= 1.0:
            return _reject(f"thrust {thrust:.2f} outside 0..1")
        thr = float(thrust)
    return OffboardSetpoint(attitude=AttitudeSetpoint(q_sp, tuple(rates), thr))


# ---- the stream ------------------------------------------------------------------------------
def _elapsed(then: tuple, now_s: float, link_s: float | None) -> float:
    """Time from a sample (sim_s, link_s) to now, counted in the slower of the two clocks.

    This is how the link timers scale with the speed factor (interfaces.md: no spurious
    failsafe at any speed). The client paces its stream on wall time. Faster than real time,
    the wall (link) clock is the slower one and decides, so a 20 Hz stream never looks
    interrupted however fast the simulation runs — the vehicle may then fly the last
    setpoint for COM_OF_LOSS_T × speed of simulated time. Slower than real time, or paused,
    simulated time decides: nothing trips while the simulation is frozen."""
    dt = now_s - then[0]
    if link_s is not None and then[1] is not None:
        dt = min(dt, link_s - then[1])
    return dt


# The ground-station link-loss timer (COM_DL_LOSS_T) counts the same way.
elapsed_on_link_s = _elapsed


class OffboardMonitor:
    """The accepted-setpoint stream. Times are the autopilot's clock (seconds of simulated
    time, e.g. time_us · 1e-6) and, optionally, a link clock (the node's monotonic wall
    time) that scales the timers with the speed factor (``_elapsed``).

    ``ready_for_entry``: the latest accepted setpoint is at most 0.5 s old (the stream runs
    at ≥ 2 Hz) and no older than COM_OF_LOSS_T, and the unbroken run of setpoints (no gap
    over 0.5 s) it ends spans at least QS_OF_ENTRY_T. PX4's docs ask for "> 2 Hz for more
    than a second", but PX4's code (offboardCheck.cpp) only wants a setpoint within
    COM_OF_LOSS_T, and MAVSDK's Offboard.start() relies on that: it switches mode right after
    its first setpoint. So QS_OF_ENTRY_T defaults to 0 (one fresh setpoint suffices).
    ``lost``: no accepted setpoint for longer than COM_OF_LOSS_T (or none ever). A simulated
    clock that runs backwards (autopilot restart) resets the monitor.
    """

    def __init__(self, params: OffboardParams | None = None):
        self.params = params or OffboardParams()
        self.reset()

    def reset(self) -> None:
        self.latest: OffboardSetpoint | None = None
        self._last: tuple | None = None          # (sim_s, link_s) of the latest accepted
        self._run_start: tuple | None = None
        self._times: deque = deque(maxlen=_RATE_MAX_SAMPLES)

    def on_setpoint(self, sp: OffboardSetpoint, now_s: float,
                    link_s: float | None = None) -> bool:
        """Record a decoded message; True if it was accepted (and so counts as proof of life)."""
        if not sp.ok:
            return False
        if self._last is not None and now_s < self._last[0]:
            self.reset()
        if self._last is None or _elapsed(self._last, now_s, link_s) > ENTRY_MAX_GAP_S:
            self._run_start = (now_s, link_s)
        self._last = (now_s, link_s)
        self._times.append(self._last)
        self.latest = sp
        return True

    def age_s(self, now_s: float, link_s: float | None = None) -> float:
        return math.inf if self._last is None else _elapsed(self._last, now_s, link_s)

    def rate_hz(self, now_s: float, link_s: float | None = None) -> float:
        """Accepted setpoints per second over the last RATE_WINDOW_S."""
        t = self._times
        while t and _elapsed(t[0], now_s, link_s) >= RATE_WINDOW_S:
            t.popleft()
        return len(t) / RATE_WINDOW_S

    def ready_for_entry(self, now_s: float, link_s: float | None = None) -> bool:
        if self._last is None:
            return False
        p = self.params
        fresh = self.age_s(now_s, link_s) <= min(ENTRY_MAX_GAP_S, p.loss_timeout_s)
        span = _elapsed(self._run_start, self._last[0], self._last[1])
        return fresh and span >= p.entry_stream_s - 1e-9

    def lost(self, now_s: float, link_s: float | None = None) -> bool:
        return self.age_s(now_s, link_s) > self.params.loss_timeout_s


def offboard_entry_refusal(monitor: OffboardMonitor, now_s: float, position_ok: bool = True,
                           link_s: float | None = None) -> str:
    """Why OFFBOARD may not be entered now ("" = it may), in PX4's words. A position
    setpoint also needs a valid local position estimate."""
    if not monitor.ready_for_entry(now_s, link_s):
        return NO_OFFBOARD_SIGNAL
    if monitor.latest is not None and monitor.latest.needs_position and not position_ok:
        return NO_LOCAL_POSITION
    return ""


# ---- loss action -----------------------------------------------------------------------------
@dataclass(frozen=True)
class LossAction:
    """What to do when the stream is lost. ``mode`` None with ``terminate`` / ``disarm``:
    stop the motors (PX4 Terminate / Disarm), the mode does not matter any more."""
    mode: FlightMode | None
    terminate: bool = False
    disarm: bool = False

    @property
    def texts(self) -> tuple[str, str]:
        """STATUSTEXT lines to send (critical), each ≤ 50 characters."""
        if self.terminate:
            what = "Terminate"
        elif self.disarm:
            what = "Disarm"
        else:
            what = "switching to " + _MODE_LABELS.get(self.mode, self.mode.name)
        return "Failsafe activated: " + NO_OFFBOARD_SIGNAL, "Failsafe: " + what


_MODE_LABELS = {FlightMode.POSCTL: "Position", FlightMode.ALTCTL: "Altitude",
                FlightMode.LOITER: "Hold", FlightMode.RTL: "Return", FlightMode.LAND: "Land"}


def offboard_loss_action(params: OffboardParams, manual_control_present: bool,
                         position_ok: bool = True, home_ok: bool = True) -> LossAction:
    """COM_OBL_RC_ACT with PX4's fall-through when the chosen mode cannot run: Position →
    Altitude → Stabilized → Hold → Return → Land (failsafe framework). We fly no STABILIZED:
    where PX4 would, ALTCTL (the nearest stick mode we have) stands in. Stick modes need
    manual control; Position and Hold a local position; Return also a home."""
    act = params.loss_action
    if act == OBL_TERMINATE:
        return LossAction(None, terminate=True)
    if act == OBL_DISARM:
        return LossAction(None, disarm=True)
    chain = (OBL_POSITION, OBL_ALTITUDE, OBL_STABILIZED, OBL_HOLD, OBL_RETURN, OBL_LAND)
    can_run = {OBL_POSITION: manual_control_present and position_ok,
               OBL_ALTITUDE: manual_control_present,
               OBL_STABILIZED: manual_control_present,
               OBL_HOLD: position_ok,
               OBL_RETURN: position_ok and home_ok,
               OBL_LAND: True}
    mode_of = {OBL_POSITION: FlightMode.POSCTL, OBL_ALTITUDE: FlightMode.ALTCTL,
               OBL_STABILIZED: FlightMode.ALTCTL, OBL_HOLD: FlightMode.LOITER,
               OBL_RETURN: FlightMode.RTL, OBL_LAND: FlightMode.LAND}
    for step in chain[chain.index(act):]:
        if can_run[step]:
            return LossAction(mode_of[step])
    return LossAction(FlightMode.LAND)  # unreachable: LAND always runs


# ---- STATUSTEXT rate limit -------------------------------------------------------------------
class TextThrottle:
    """Lets each distinct text through at most once per ``interval_s`` of the autopilot's
    clock, so a client streaming a bad setpoint at 50 Hz does not flood the link (PX4
    rate-limits its refusal messages to one per second)."""

    def __init__(self, interval_s: float = 1.0, max_texts: int = 32):
        self.interval_s = interval_s
        self._max = max_texts
        self._sent: dict[str, float] = {}

    def allow(self, text: str, now_s: float) -> bool:
        last = self._sent.get(text)
        if last is not None and 0.0 <= now_s - last < self.interval_s:
            return False
        if len(self._sent) >= self._max and text not in self._sent:
            oldest = min(self._sent, key=self._sent.get)
            del self._sent[oldest]
        self._sent[text] = now_s
        return True
