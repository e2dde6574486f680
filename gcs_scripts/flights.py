"""Scripted flights on a real SITL vehicle: OFFBOARD streaming, reference paths, flight records.

The experiments (``gcs_scripts.experiments``) fly their manoeuvres through this module:

* **Reference paths** (pure): functions of time since the start of a manoeuvre giving the
  position, velocity and acceleration to fly (``PathPoint``) — the quadrotor modelling paper's
  square, cross, lemniscate and circle, the NMPC chapter's circle and figure-eight x = 5 sin(0.5 t),
  y = 3.5 sin(t). Velocity and acceleration go out as feed-forward, as a trajectory generator would
  send.
* **The sender** (``ScriptedFlight``): SET_POSITION_TARGET_LOCAL_NED / SET_ATTITUDE_TARGET in
  OFFBOARD, computed from the *simulated* time (the simulator's ground truth on the control
  link carries it) and sent whenever simulated time has moved on by ``update_period_s`` or
  ``keepalive_wall_s`` of wall time has passed. Why both clocks: at ``--speed max`` simulated
  time runs ~5–20× faster than wall time, so a sender paced on wall time alone would hand
  the vehicle a time-varying path in coarse stair steps; the wall-clock keep-alive is the
  proof of life the vehicle's stream monitor (which counts the slower clock) wants while
  simulated time stands still (before the first lockstep step, during a command).
* **The record** (``FlightRecord``): the flight log (MCAP, arm → disarm) read back as a
  ``FlightData`` — ground-truth position and attitude, estimate, setpoints, controller in
  charge — and the named segments of the script (``Segment``: start/end in simulated s), so
  the analysis compares what the vehicle really did with the reference path at the same
  simulated times.

Nothing here edits the vehicle: it is a ground-station program over ``SitlVehicle``.
"""
from __future__ import annotations

import glob
import math
import os
import select
import shutil
import tempfile
import time
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from autopilot.control.position_control import hover_thrust_normalized
from quadsitl.modes import FlightMode
from gcs_scripts import param_client
from gcs_scripts.flight_data import FlightData, from_log
from gcs_scripts.sitl import SitlConfig, SitlError, SitlVehicle
from quadsitl.airframe import load_airframe
from quadsitl.rotation import quat_from_euler

NAN = float("nan")
# SET_POSITION_TARGET_LOCAL_NED type_mask: position, velocity, acceleration and yaw used,
# yaw rate ignored (a set bit ignores the field).
MASK_POS_VEL_ACC_YAW = 0b0000_1000_0000_0000
# SET_ATTITUDE_TARGET type_mask: the three body rates ignored, attitude and thrust used.
MASK_ATTITUDE_THRUST = 0b0000_0111
FORCE_DISARM_MAGIC = 21196        # MAV_CMD_COMPONENT_ARM_DISARM param2: disarm in the air
LINK_TYPES = {"HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "SYS_STATUS", "COMMAND_ACK",
              "STATUSTEXT", "HOME_POSITION", "EXTENDED_SYS_STATE", "NAMED_VALUE_FLOAT"}


# ---- reference paths (pure) ---------------------------------------------------------------
@dataclass(frozen=True)
class PathPoint:
    pos_ned_m: tuple
    vel_ned_mps: tuple = (0.0, 0.0, 0.0)
    acc_ned_mps2: tuple = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Path:
    """A reference trajectory: ``at(t_s)`` for 0 ≤ t_s ≤ duration_s (held at the end)."""
    name: str
    duration_s: float
    at: object                     # callable t_s → PathPoint

    def sample(self, t_s: np.ndarray) -> np.ndarray:
        """Positions (n, 3) at the times ``t_s`` since the start."""
        return np.array([self.at(float(t)).pos_ned_m for t in t_s]).reshape(len(t_s), 3)

    def dense(self, step_s: float = 0.05) -> np.ndarray:
        return self.sample(np.arange(0.0, self.duration_s + step_s, step_s))


def _clamp_t(t_s: float, duration_s: float) -> float:
    return min(max(t_s, 0.0), duration_s)


def circle_path(radius_m: float, omega_radps: float, laps: float, alt_m: float,
                centre_ne_m=(0.0, 0.0), name: str = "circle") -> Path:
    """Anticlockwise seen from above (north → east), starting due north of the centre."""
    duration = 2.0 * math.pi * laps / omega_radps
    cn, ce = centre_ne_m

    def at(t_s: float) -> PathPoint:
        t = _clamp_t(t_s, duration)
        moving = 0.0 < t_s < duration
        a = omega_radps * t
        c, s = math.cos(a), math.sin(a)
        w = omega_radps if moving else 0.0
        return PathPoint((cn + radius_m * c, ce + radius_m * s, -alt_m),
                         (-radius_m * w * s, radius_m * w * c, 0.0),
                         (-radius_m * w * w * c, -radius_m * w * w * s, 0.0))
    return Path(name, duration, at)


def figure_eight_path(periods: float, alt_m: float, ax_m: float = 5.0, ay_m: float = 3.5,
                      omega_radps: float = 1.0, name: str = "figure-eight") -> Path:
    """The NMPC chapter's infinity sign: north = 5 sin(0.5 t), east = 3.5 sin(t); one period
    is 4π s."""
    duration = 4.0 * math.pi * periods / omega_radps

    def at(t_s: float) -> PathPoint:
        t = _clamp_t(t_s, duration)
        k = 1.0 if 0.0 < t_s < duration else 0.0
        w = omega_radps
        return PathPoint(
            (ax_m * math.sin(0.5 * w * t), ay_m * math.sin(w * t), -alt_m),
            (k * 0.5 * w * ax_m * math.cos(0.5 * w * t), k * w * ay_m * math.cos(w * t), 0.0),
            (-k * 0.25 * w * w * ax_m * math.sin(0.5 * w * t),
             -k * w * w * ay_m * math.sin(w * t), 0.0))
    return Path(name, duration, at)


def lemniscate_path(a_m: float, period_s: float, alt_m: float, name: str = "lemniscate") -> Path:
    """Lemniscate of Bernoulli x = a cos u / (1 + sin² u), y = a sin u cos u / (1 + sin² u),
    u = 2π t / period (velocity and acceleration by central differences: smooth, and the
    closed form is long)."""
    def pos(t: float):
        u = 2.0 * math.pi * _clamp_t(t, period_s) / period_s
        s = 1.0 + math.sin(u) ** 2
        return np.array((a_m * math.cos(u) / s, a_m * math.sin(u) * math.cos(u) / s, -alt_m))

    def at(t_s: float) -> PathPoint:
        if not 0.0 < t_s < period_s:
            return PathPoint(tuple(pos(t_s)))
        h = 1e-3
        p0, pm, pp = pos(t_s), pos(t_s - h), pos(t_s + h)
        return PathPoint(tuple(p0), tuple((pp - pm) / (2 * h)), tuple((pp - 2 * p0 + pm) / h ** 2))
    return Path(name, period_s, at)


def polyline_path(points_ne_m, speed_mps: float, alt_m: float, name: str = "polyline") -> Path:
    """Straight legs through ``points_ne_m`` at constant speed: the velocity feed-forward
    jumps at each corner, the "suddenly changed reference" of the quadrotor modelling paper."""
    pts = np.array([(n, e, -alt_m) for n, e in points_ne_m], dtype=float)
    legs = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    cum = np.concatenate(([0.0], np.cumsum(legs)))
    duration = float(cum[-1] / speed_mps)

    def at(t_s: float) -> PathPoint:
        s = _clamp_t(t_s, duration) * speed_mps
        k = min(int(np.searchsorted(cum, s, side="right")) - 1, len(legs) - 1)
        k = max(k, 0)
        while k < len(legs) - 1 and legs[k] == 0.0:
            k += 1
        frac = 0.0 if legs[k] == 0.0 else (s - cum[k]) / legs[k]
        p = pts[k] + frac * (pts[k + 1] - pts[k])
        moving = 0.0 < t_s < duration and legs[k] > 0.0
        v = (pts[k + 1] - pts[k]) / legs[k] * speed_mps if moving else np.zeros(3)
        return PathPoint(tuple(p), tuple(v))
    return Path(name, duration, at)


# ---- setpoints ----------------------------------------------------------------------------
@dataclass(frozen=True)
class PositionTarget:
    point: PathPoint
    yaw_rad: float = 0.0


@dataclass(frozen=True)
class AttitudeTarget:
    rpy_rad: tuple
    thrust_frac: float             # collective thrust, 0..1 of the maximum


@dataclass
class Segment:
    """A named part of the script, in simulated seconds of the autopilot's clock."""
    name: str
    t0_s: float
    t1_s: float = NAN
    info: dict = field(default_factory=dict)


@dataclass
class FlightRecord:
    name: str
    fd: FlightData | None                          # None until ``load`` (see run_flight)
    segments: list
    wall_s: float
    controller: int
    notes: list = field(default_factory=list)
    sent: list = field(default_factory=list)      # (simulated s, target) as sent
    log_path: str = ""

    def load(self) -> "FlightRecord":
        """Read the flight log (a few CPU seconds: the caller chooses when)."""
        if self.fd is None:
            self.fd = from_log(self.log_path)
        return self

    def max_setpoint_gap_s(self, t0_s: float, t1_s: float) -> float:
        """Longest stretch of simulated time in [t0_s, t1_s] without a new setpoint. At
        --speed max the simulation does not wait for this script: if the host takes the CPU
        from it, the vehicle flies a stale point of a moving reference meanwhile (nominal:
        ``update_period_s``, 0.02 s)."""
        t = np.array([t for t, _ in self.sent if t0_s <= t <= t1_s])
        if len(t) < 2:
            return math.nan
        return float(np.diff(np.concatenate(([t0_s], t, [t1_s]))).max())

    def sent_attitude(self, t0_s: float = -math.inf, t1_s: float = math.inf):
        """(t_s, rpy_rad (n, 3)) of the attitude targets sent in [t0_s, t1_s]; the vehicle's
        log records the position loop's attitude setpoint, not the OFFBOARD one."""
        rows = [(t, a.rpy_rad) for t, a in self.sent
                if isinstance(a, AttitudeTarget) and t0_s <= t <= t1_s]
        return (np.array([t for t, _ in rows]),
                np.array([r for _, r in rows], dtype=float).reshape(len(rows), 3))

    def segment(self, name: str) -> Segment:
        for s in self.segments:
            if s.name == name:
                return s
        raise KeyError(f"flight {self.name}: no segment {name!r}")


class ScriptedFlight:
    """Flies scripted OFFBOARD manoeuvres on a started ``SitlVehicle``.

    ``t_s`` is the simulated time (s) of the latest ground-truth sample; segments are
    recorded in the same clock as the flight log's ``t_s`` (both are the simulator's time)."""

    def __init__(self, vehicle: SitlVehicle, update_period_s: float = 0.02,
                 keepalive_wall_s: float = 0.05):
        self.v = vehicle
        self.update_period_s = update_period_s
        self.keepalive_wall_s = keepalive_wall_s
        self.segments: list[Segment] = []
        self.sent: list[tuple] = []     # (simulated s, target) of every setpoint sent
        self.hover_frac = hover_thrust_normalized(load_airframe(vehicle.cfg.airframe))
        self._target = None
        self.offboard = False            # entered: from then on, leaving it fails the flight
        self._sent_sim_s = -math.inf
        self._sent_wall_s = -math.inf

    # -- reading --------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        return self.v.sim_time_s()

    def pump(self, wait_s: float = 0.0) -> None:
        """Everything waiting on both links; waits up to ``wait_s`` for something to arrive."""
        v = self.v
        if wait_s > 0.0:
            select.select([v.link.conn.port, v.control.link.sock], [], [], wait_s)
        v.control.poll()
        while (m := v.link.recv(LINK_TYPES, 0.0)) is not None:
            v.last[m.get_type()] = m

    def attitude_rpy_rad(self) -> tuple:
        a = self.v.last.get("ATTITUDE")
        return (a.roll, a.pitch, a.yaw) if a is not None else (NAN, NAN, NAN)

    def position_ned_m(self) -> tuple:
        p = self.v.last.get("LOCAL_POSITION_NED")
        return (p.x, p.y, p.z) if p is not None else (NAN, NAN, NAN)

    def custom_mode(self) -> int:
        hb = self.v.last.get("HEARTBEAT")
        return hb.custom_mode if hb is not None else -1

    # -- sending --------------------------------------------------------------------------
    def _send(self, target) -> None:
        v = self.v
        self.sent.append((self.t_s, target))
        if isinstance(target, PositionTarget):
            p = target.point
            v.link.mav.set_position_target_local_ned_send(
                0, v.sysid, 1, mavlink2.MAV_FRAME_LOCAL_NED, MASK_POS_VEL_ACC_YAW,
                *p.pos_ned_m, *p.vel_ned_mps, *p.acc_ned_mps2, target.yaw_rad, 0.0)
        else:
            q = [float(c) for c in quat_from_euler(*target.rpy_rad)]
            v.link.mav.set_attitude_target_send(0, v.sysid, 1, MASK_ATTITUDE_THRUST, q,
                                                0.0, 0.0, 0.0, target.thrust_frac)

    def set_param(self, name: str, value: float) -> None:
        """An autopilot parameter over the GCS link, confirmed (the stream pauses for the
        round trip: milliseconds, well inside the offboard loss timeout)."""
        param_client.set_value(self.v.link, name, value)

    def level_thrust(self, rpy_rad) -> float:
        """Hover thrust fraction tilted by roll and pitch: holds the height open loop."""
        r, p, _ = rpy_rad
        return min(1.0, self.hover_frac / max(0.5, math.cos(r) * math.cos(p)))

    def fly(self, target_fn, duration_s: float, until=None, timeout_wall_s: float | None = None):
        """Stream ``target_fn(t_rel_s)`` (a PositionTarget or AttitudeTarget, t_rel_s the
        simulated time since this call) for ``duration_s`` of simulated time, or until
        ``until()`` is true. Returns the simulated time flown."""
        self.v.wait(lambda: self.v.truth, 30.0, "ground truth")
        start = self.t_s
        timeout = timeout_wall_s if timeout_wall_s is not None else 60.0 + 5.0 * duration_s
        end_wall = time.monotonic() + timeout
        self._sent_sim_s = -math.inf
        while True:
            self.v._check_alive()
            self.pump(0.002)
            now, wall = self.t_s, time.monotonic()
            t_rel = now - start
            if (now - self._sent_sim_s >= self.update_period_s
                    or wall - self._sent_wall_s >= self.keepalive_wall_s):
                self._target = target_fn(t_rel)
                self._send(self._target)
                self._sent_sim_s, self._sent_wall_s = now, wall
            if self.offboard and self.custom_mode() != FlightMode.OFFBOARD.custom_mode:
                texts = "; ".join(t for _, t in self.v.link.statustexts[-3:])
                raise SitlError(f"vehicle {self.v.instance} left OFFBOARD at "
                                f"t = {now:.1f} s ({texts})")
            if t_rel >= duration_s or (until is not None and until()):
                return t_rel
            if wall > end_wall:
                raise SitlError(f"vehicle {self.v.instance}: {duration_s} s of scripted flight "
                                f"took more than {timeout:.0f} s of wall time")

    def hold(self, pos_ned_m, duration_s: float, yaw_rad: float = 0.0, until=None) -> float:
        pt = PositionTarget(PathPoint(tuple(pos_ned_m)), yaw_rad)
        return self.fly(lambda t: pt, duration_s, until)

    def go_to(self, pos_ned_m, yaw_rad: float = 0.0, tol_m: float = 0.3,
              max_s: float = 30.0, settle_s: float = 1.0) -> None:
        """Position setpoint at ``pos_ned_m``; returns once within ``tol_m`` and slow."""
        def arrived():
            p = self.position_ned_m()
            lp = self.v.last.get("LOCAL_POSITION_NED")
            return (math.dist(p, pos_ned_m) < tol_m and lp is not None
                    and math.hypot(lp.vx, lp.vy) < 0.3)
        self.hold(pos_ned_m, max_s, yaw_rad, until=arrived)
        self.hold(pos_ned_m, settle_s, yaw_rad)

    def enter_offboard(self, pos_ned_m=None, yaw_rad: float = 0.0) -> None:
        """Stream a hold setpoint first (PX4 wants a live stream), then switch to OFFBOARD."""
        here = pos_ned_m if pos_ned_m is not None else self.position_ned_m()
        self.hold(here, 0.3, yaw_rad)
        main, sub = FlightMode.OFFBOARD.value
        if self.v.command(mavlink2.MAV_CMD_DO_SET_MODE,
                          mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub) != 0:
            raise SitlError("OFFBOARD refused")
        # HEARTBEAT comes once per simulated second: wait for one that says OFFBOARD.
        self.hold(here, 3.0, yaw_rad,
                  until=lambda: self.custom_mode() == FlightMode.OFFBOARD.custom_mode)
        if self.custom_mode() != FlightMode.OFFBOARD.custom_mode:
            raise SitlError("the vehicle did not report OFFBOARD")
        self.offboard = True

    def begin(self, name: str, **info) -> Segment:
        seg = Segment(name, self.t_s, info=info)
        self.segments.append(seg)
        return seg

    def end(self, seg: Segment) -> None:
        seg.t1_s = self.t_s

    def fly_path(self, path: Path, name: str | None = None, yaw_rad: float = 0.0,
                 settle_s: float = 1.0) -> Segment:
        """Go to the path's start, then fly it in time; the segment spans the path only."""
        self.go_to(path.at(0.0).pos_ned_m, yaw_rad)
        seg = self.begin(name or path.name, duration_s=path.duration_s)
        self.fly(lambda t: PositionTarget(path.at(t), yaw_rad), path.duration_s)
        self.end(seg)
        end = path.at(path.duration_s).pos_ned_m
        self.hold(end, settle_s, yaw_rad)
        return seg

    def attitude_kick(self, rpy_rad, hold_pos_ned_m, yaw_after_rad: float = 0.0,
                      tol_rad: float = math.radians(1.0), max_kick_s: float = 1.0,
                      recover_s: float = 6.0, name: str = "kick") -> Segment:
        """Fly the attitude ``rpy_rad`` until reached within ``tol_rad`` (or ``max_kick_s``),
        then release to position hold at ``hold_pos_ned_m``: the recovery from that attitude
        is what the controller in charge flies. The segment starts at the release
        (``info['kick_t0_s']`` when the kick began). The vehicle's QS_CTRL flies the kick if
        it flies attitude targets (the composite), else the cascade's attitude stage does
        (under the NMPC) and the NMPC takes over at the release."""
        att = AttitudeTarget(tuple(rpy_rad), self.level_thrust(rpy_rad))
        t_kick = self.t_s

        def reached():
            r = self.attitude_rpy_rad()
            return all(abs(math.remainder(a - b, 2 * math.pi)) < tol_rad
                       for a, b in zip(r, rpy_rad))
        self.fly(lambda t: att, max_kick_s, until=reached)
        seg = self.begin(name, kick_t0_s=t_kick, rpy_rad=tuple(rpy_rad),
                         hold_pos_ned_m=tuple(hold_pos_ned_m), yaw_sp_rad=yaw_after_rad)
        self.hold(hold_pos_ned_m, recover_s, yaw_after_rad)
        self.end(seg)
        return seg

    def finish(self) -> None:
        """Disarm in the air: the flight log closes at disarm, and nothing more is needed."""
        self.offboard = False
        self.v.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, FORCE_DISARM_MAGIC)
        try:
            self.v.wait(lambda: (hb := self.v.last.get("HEARTBEAT")) is not None
                        and not hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED,
                        10.0, "disarm")
        except SitlError:
            pass


# ---- one scripted flight, start to record ------------------------------------------------
def run_flight(name: str, script, config: SitlConfig, takeoff_alt_m: float | None = 5.0,
               keep_log_dir: str | None = None) -> FlightRecord:
    """Start a vehicle, take off to ``takeoff_alt_m`` (None: arm where it is, e.g. on the
    simulator's holding stand), enter OFFBOARD there, run ``script(flight)``, disarm, stop,
    and read the flight log back — or, with
    ``keep_log_dir``, keep the log there unread (``FlightRecord.load`` reads it): reading
    it holds the GIL for long stretches, which would stall another flight's setpoint stream
    in the same process."""
    t_wall = time.monotonic()
    log_dir = tempfile.mkdtemp(prefix="quadsitl-exp-")
    config.log_dir = log_dir
    notes: list[str] = []
    try:
        with SitlVehicle(config) as v:
            # Ground truth often enough to pace a time-varying setpoint (see the module doc).
            v.set_sim_param("SIM_TRUTH_RATE", 100.0)
            if takeoff_alt_m is None:
                v.arm()
                v.wait(lambda: v.last.get("LOCAL_POSITION_NED"), 30.0, "a local position")
            else:
                v.take_off(takeoff_alt_m, settle_s=1.0)
            f = ScriptedFlight(v)
            f.enter_offboard()
            script(f)
            f.finish()
            segments, sent = f.segments, f.sent
            texts = [t for _, t in v.link.statustexts]
            notes += [t for t in texts if "ontroller" in t or "NMPC" in t or "ailsafe" in t]
        logs = sorted(glob.glob(os.path.join(log_dir, "**", "*.mcap"), recursive=True),
                      key=os.path.getsize)
        if not logs:
            raise SitlError(f"flight {name}: no flight log was written")
        if keep_log_dir:
            os.makedirs(keep_log_dir, exist_ok=True)
            log_path = os.path.join(keep_log_dir, f"{name}.mcap")
            shutil.copy(logs[-1], log_path)
            fd = None
        else:
            log_path, fd = "", from_log(logs[-1])
    finally:
        shutil.rmtree(log_dir, ignore_errors=True)
    return FlightRecord(name, fd, segments, time.monotonic() - t_wall, config.controller, notes,
                        sent, log_path)
