"""Setpoints from outside the vehicle: offboard streams (OFFBOARD) and sticks (POSCTL, ALTCTL).

The node hands over the decoded MAVLink fields; this turns them into the trajectory setpoint
of the mode flying, decides whether a mode may be entered now (PX4's two-line refusal), and
watches the streams for loss. Timers run on the autopilot clock and, above real time, on the
link's wall clock too (offboard.py explains why). Attitude targets (SET_ATTITUDE_TARGET) are
handed to the node, which gives them to the cascade's attitude stage in place of the position
loop (``attitude_target``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.control.cascade import TrajectorySetpoint, VehicleState
from autopilot.flight.manual_control import (AltitudeControlTask, ManualControlInput,
                                      ManualControlParams, PositionControlTask,
                                      manual_entry_refusal)
from quadsitl.modes import FlightMode
from autopilot.flight.offboard import (
    OffboardLimits, OffboardMonitor, OffboardParams, TextThrottle, decode_attitude_target,
    decode_global_int, decode_local_ned, offboard_entry_refusal, offboard_loss_action,
)

_LABELS = {FlightMode.OFFBOARD: "Offboard", FlightMode.POSCTL: "Position",
           FlightMode.ALTCTL: "Altitude"}


@dataclass(frozen=True)
class Failsafe:
    texts: tuple[str, ...]
    mode: FlightMode | None
    disarm: bool


class PilotInputs:
    def __init__(self, offboard: OffboardParams, manual: ManualControlParams, pos_params,
                 att_params):
        self.offboard = OffboardMonitor(offboard)
        self.manual = ManualControlInput(manual)
        self.posctl = PositionControlTask(manual, pos_params)
        self.altctl = AltitudeControlTask(manual, pos_params)
        self._text_throttle = TextThrottle(1.0)
        self.refused = 0   # setpoints refused (the link's bad-value count)
        self.set_params(offboard, manual, pos_params, att_params)

    def set_params(self, offboard: OffboardParams, manual: ManualControlParams, pos_params,
                   att_params) -> None:
        self._offboard_params = offboard
        self.offboard.params = offboard
        self.manual.params = manual
        for task in (self.posctl, self.altctl):
            task.params, task.pos_params = manual, pos_params
        self.limits = OffboardLimits.from_params(offboard, pos_params, att_params)

    # ---- messages in ----------------------------------------------------------------------
    def on_message(self, m, state: VehicleState, ned_from_geodetic, home_alt_m: float,
                   now_s: float, wall_s: float) -> str | None:
        """Take a SET_POSITION_TARGET_* / SET_ATTITUDE_TARGET / MANUAL_CONTROL; the reason
        (for a rate-limited STATUSTEXT) when a setpoint is rejected."""
        t = m.get_type()
        if t == "MANUAL_CONTROL":
            self.manual.on_manual_control(now_s, m.x, m.y, m.z, m.r, m.buttons, link_s=wall_s)
            return None
        if t == "SET_POSITION_TARGET_LOCAL_NED":
            sp = decode_local_ned(state, m.coordinate_frame, m.type_mask, (m.x, m.y, m.z),
                                  (m.vx, m.vy, m.vz), (m.afx, m.afy, m.afz), m.yaw, m.yaw_rate,
                                  self.limits)
        elif t == "SET_POSITION_TARGET_GLOBAL_INT":
            sp = decode_global_int(m.coordinate_frame, m.type_mask, m.lat_int, m.lon_int, m.alt,
                                   (m.vx, m.vy, m.vz), (m.afx, m.afy, m.afz), m.yaw,
                                   m.yaw_rate, ned_from_geodetic, home_alt_m, self.limits)
        else:  # SET_ATTITUDE_TARGET
            sp = decode_attitude_target(m.type_mask, tuple(m.q), m.body_roll_rate,
                                        m.body_pitch_rate, m.body_yaw_rate, m.thrust,
                                        self.limits)
        if self.offboard.on_setpoint(sp, now_s, wall_s):
            return None
        self.refused += 1
        return sp.reason if self._text_throttle.allow(sp.reason, now_s) else None

    # ---- modes ---------------------------------------------------------------------------
    def entry_refusal(self, mode: FlightMode, now_s: float, wall_s: float,
                      position_ok: bool) -> tuple[str, str] | None:
        """None if ``mode`` may be entered now, else PX4's two STATUSTEXT lines."""
        if mode == FlightMode.OFFBOARD:
            why = offboard_entry_refusal(self.offboard, now_s, position_ok, wall_s)
        else:
            why = manual_entry_refusal(self.manual, now_s, mode == FlightMode.POSCTL,
                                       position_ok, wall_s)
        if not why:
            return None
        return f"Switching to {_LABELS[mode]} is currently not available", why

    def enter(self, mode: FlightMode, state: VehicleState) -> None:
        if mode == FlightMode.POSCTL:
            self.posctl.reset(state)
        elif mode == FlightMode.ALTCTL:
            self.altctl.reset(state)

    def setpoint(self, mode: FlightMode, state: VehicleState, dt_s: float, now_s: float,
                 wall_s: float, hold: TrajectorySetpoint) -> TrajectorySetpoint:
        """This mode's setpoint; ``hold`` while an offboard stream has no trajectory yet."""
        if mode == FlightMode.OFFBOARD:
            latest = self.offboard.latest
            traj = getattr(latest, "trajectory", None) if latest is not None else None
            return traj if traj is not None else hold
        task = self.posctl if mode == FlightMode.POSCTL else self.altctl
        return task.update(self.manual.sticks(now_s, wall_s), state, dt_s)

    def attitude_target(self):
        """The offboard stream's latest AttitudeSetpoint, or None if it sends trajectories."""
        latest = self.offboard.latest
        return getattr(latest, "attitude", None) if latest is not None else None

    def failsafe(self, mode: FlightMode, now_s: float, wall_s: float, position_ok: bool,
                 home_ok: bool) -> Failsafe | None:
        """The action when the stream flying ``mode`` is lost, or None while it is alive."""
        if mode == FlightMode.OFFBOARD and self.offboard.lost(now_s, wall_s):
            a = offboard_loss_action(self._offboard_params,
                                     self.manual.present(now_s, wall_s), position_ok, home_ok)
            return Failsafe(tuple(a.texts), a.mode, a.terminate or a.disarm)
        if mode in (FlightMode.POSCTL, FlightMode.ALTCTL) and self.manual.lost(now_s, wall_s):
            # PX4's NAV_RCL_ACT default: return (land where RTL cannot fly).
            target = FlightMode.RTL if position_ok and home_ok else FlightMode.LAND
            return Failsafe(("Failsafe activated: manual control lost",
                             f"Failsafe: switching to {target.name}"), target, False)
        return None


def climbing(sp: TrajectorySetpoint, state: VehicleState) -> bool:
    """The setpoint asks to go up (a stick or offboard takeoff: no idle on the ground)."""
    vz, z = sp.vel_ned_mps[2], sp.pos_ned_m[2]
    return (math.isfinite(vz) and vz < -0.1) or (math.isfinite(z) and z < state.pos_ned_m[2] - 0.2)
