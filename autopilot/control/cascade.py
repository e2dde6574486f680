"""The PX4-structured cascade: position → attitude → rate → mixer, once per IMU sample.

Interfaces between the stages are physical, so model-based controllers plug in at the same
places: acceleration setpoint NED (m/s²) → attitude quaternion + collective thrust (N) → body
rate setpoint (rad/s) → angular-acceleration setpoint (rad/s²) → torque = I·α (N·m) → rotor
thrusts (N) → motor commands [0, 1].

The position loop may run every QS_POS_LOOP_DIV-th call (its dt is then the sum of the calls'
dt); attitude, rate and mixer run at every call. The mixer's saturation flags of one call feed
the rate integrators' anti-windup of the next, as in PX4 (control_allocator_status).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from quadsitl.airframe import Airframe, load_airframe
from quadsitl.paramspec import param

from ._fmath import NAN, NAN3, quat4, yaw_from_quat
from .attitude_control import AttitudeControl, AttitudeControlParams, AttitudeControlStatus
from .inner_loop_kernel import InnerLoopKernel
from .mixer import Mixer, MixerParams, MixerStatus
from .oscillation_guard import (OscillationGuard, OscillationGuardParams,
                                max_angular_acceleration_radps2)
from .position_control import PositionControl, PositionControlParams, PositionControlStatus
from .rate_control import RateControl, RateControlParams, RateControlStatus

_isfinite = math.isfinite


@dataclass(slots=True)
class VehicleState:
    """Estimator output the cascade consumes (NED / FRD, SI)."""
    pos_ned_m: tuple
    vel_ned_mps: tuple
    q_wxyz: tuple
    rates_frd_radps: tuple
    acc_ned_mps2: tuple | None = None   # optional acceleration estimate for the velocity D term


@dataclass(slots=True)
class TrajectorySetpoint:
    """PX4 trajectory_setpoint semantics: NaN = that component is not controlled."""
    pos_ned_m: tuple = NAN3
    vel_ned_mps: tuple = NAN3
    acc_ned_mps2: tuple = NAN3
    yaw_rad: float = NAN
    yaw_rate_radps: float = NAN


@dataclass(frozen=True)
class CascadeParams:
    # 2 = 125 Hz at our 250 Hz IMU: PX4's position controller runs at the local-position rate
    # of EKF2 (~100 Hz), its attitude and rate loops at the IMU rate. (3, EKF2's 83 Hz here,
    # left the z relay probe of gcs_scripts.tune classifying its limit cycle as growing in 1
    # of 9 flights.)
    pos_loop_div: int = param("QS_POS_LOOP_DIV", 2, 1, 25, "",
                              "run the position loop every n-th IMU sample", is_int=True)


@dataclass(slots=True)
class CascadeStatus:
    motor_cmd: tuple                     # [0, 1] per rotor (PX4 quad-X order)
    armed: bool
    landed: bool
    pos_ran: bool                        # the position loop ran in this call
    position: PositionControlStatus
    attitude: AttitudeControlStatus
    rate: RateControlStatus
    torque_sp_frd_nm: tuple
    mixer: MixerStatus

    # The fields every flight controller's status has (autopilot.control.CONTROLLER_FIELDS):
    @property
    def thrust_sp_n(self) -> float:
        return self.mixer.thrust_sp_n

    @property
    def solved(self) -> bool:     # no optimiser here
        return False

    @property
    def solve_time_s(self) -> float:
        return math.nan


@dataclass(frozen=True, slots=True)
class AttitudeOverride:
    """An attitude-level setpoint from outside (offboard SET_ATTITUDE_TARGET): it replaces the
    position loop's output. ``q_sp_wxyz`` NaN → body rates ``rates_sp_frd_radps`` are flown
    directly (PX4's rate setpoint); a NaN rate there is held at zero."""
    q_sp_wxyz: tuple
    rates_sp_frd_radps: tuple
    thrust_n: float


@dataclass
class CascadeGains:
    """All parameter sets of the cascade, for construction in one piece."""
    position: PositionControlParams | None = None
    attitude: AttitudeControlParams = field(default_factory=AttitudeControlParams)
    rate: RateControlParams = field(default_factory=RateControlParams)
    mixer: MixerParams = field(default_factory=MixerParams)
    cascade: CascadeParams = field(default_factory=CascadeParams)
    oscillation: OscillationGuardParams = field(default_factory=OscillationGuardParams)


class CascadedPid:
    """``compiled``: run attitude, rate and mixer through the compiled kernel where it applies
    (inner_loop_kernel; the same results to rounding, ≈ ⅓ of the time); the flight stack does,
    where a C compiler is found."""

    def __init__(self, airframe: Airframe | None = None, gains: CascadeGains | None = None,
                 compiled: bool = False):
        af = airframe if airframe is not None else load_airframe()
        g = gains if gains is not None else CascadeGains()
        self.airframe = af
        self.position = PositionControl(af, g.position)
        self.attitude = AttitudeControl(g.attitude)
        self.rate = RateControl(g.rate)
        # THR_MDL_FAC from the configured airframe file unless given (the integrator's word)
        self.mixer = Mixer(af, g.mixer if gains is not None else MixerParams.for_airframe(af))
        self.params = g.cascade
        self._inertia = af.inertia_diag_kgm2
        kernel = InnerLoopKernel(len(af.rotors), self._inertia) if compiled else None
        self._kernel = kernel if kernel is not None and kernel.available else None
        self.guard = OscillationGuard(max_angular_acceleration_radps2(af), g.oscillation)
        self.reset()

    @property
    def compiled(self) -> bool:
        return self._kernel is not None

    def reset(self) -> None:
        self.position.reset()
        self.attitude.reset()
        self.rate.reset()
        self.guard.reset()
        self.guard.frozen = self.mixer.failed_rotor is not None
        self.rate.set_gain_scale(self.guard.scales)
        self.mixer.reset()
        self._calls_since_pos: int | None = None   # None: not run since reset, run next
        self._pos_dt = 0.0
        self._yawspeed_sp = 0.0
        self._status = None
        self.override: AttitudeOverride | None = None

    def status(self) -> CascadeStatus | None:
        return self._status

    def set_failed_rotor(self, index: int | None) -> None:
        """Fly on the other rotors without yaw control (0-based ``index``), or on all again."""
        self.mixer.set_failed_rotor(index)
        self.attitude.yaw_free = index is not None
        # A lost rotor shakes the frame through the loop: not the gains' oscillation.
        self.guard.frozen = index is not None

    def position_due(self) -> bool:
        """True if the position loop is due (every QS_POS_LOOP_DIV-th IMU sample, and at once
        after a reset): the caller can refresh the outer-loop setpoint at the same rate."""
        n = self._calls_since_pos
        return n is None or n >= self.params.pos_loop_div

    def update(self, state: VehicleState, setpoint: TrajectorySetpoint, dt_s: float,
               landed: bool = False, armed: bool = True) -> CascadeStatus:
        """One IMU sample: motor commands and every intermediate setpoint, the position loop
        first when it is due (its dt the sum of the samples' since it last ran).

        ``landed`` or ``armed=False`` reset and hold every integrator at zero (PX4); disarmed,
        the mixer outputs zeros. ``dt_s`` not finite or ≤ 0: nothing integrates or
        differentiates in this call."""
        if _isfinite(dt_s) and dt_s > 0.0:
            self._pos_dt += dt_s
        pos_ran = self.position_due()
        if pos_ran:
            self.update_position(state, setpoint, self._pos_dt if self._pos_dt > 0.0 else dt_s,
                                 landed, armed)
        st = self.update_attitude(state, dt_s, landed, armed, pos_ran)
        self.watch_oscillation(dt_s)
        return st

    def update_position(self, state: VehicleState, setpoint: TrajectorySetpoint, dt_s: float,
                        landed: bool = False, armed: bool = True) -> PositionControlStatus:
        """The position loop alone: thrust vector and attitude setpoint for the attitude
        loop's next samples. A caller that runs it apart from ``update_attitude`` (after the
        motor commands of a sample went out, as PX4 runs its position and rate controllers in
        separate tasks) passes the dt since its own last call."""
        self._calls_since_pos = 0
        self._pos_dt = 0.0
        y = setpoint.yaw_rate_radps
        self._yawspeed_sp = y if _isfinite(y) else 0.0
        return self.position.update(state.pos_ned_m, state.vel_ned_mps, setpoint.pos_ned_m,
                                    setpoint.vel_ned_mps, setpoint.acc_ned_mps2,
                                    setpoint.yaw_rad, yaw_from_quat(quat4(state.q_wxyz)), dt_s,
                                    landed or not armed, state.acc_ned_mps2)

    def update_attitude(self, state: VehicleState, dt_s: float, landed: bool = False,
                        armed: bool = True, pos_ran: bool = False) -> CascadeStatus:
        """Attitude, rate and mixer for one IMU sample, towards the position loop's latest
        output."""
        # PX4 resets the integrators while disarmed, as while landed; the mixer outputs zeros.
        hold = landed or not armed
        if self._calls_since_pos is not None:
            self._calls_since_pos += 1
        pst = self.position.status()
        ov = self.override
        thrust_n = pst.thrust_sp_n
        kernel = self._kernel
        if kernel is not None and armed and (ov is None or _isfinite(ov.q_sp_wxyz[0])):
            if ov is None:
                q_sp, yaw_ff = pst.q_sp_wxyz, self._yawspeed_sp
            else:
                q_sp, yaw_ff, thrust_n = ov.q_sp_wxyz, ov.rates_sp_frd_radps[2], ov.thrust_n
            r = kernel.update(self.attitude, self.rate, self.mixer, quat4(state.q_wxyz),
                              quat4(q_sp), yaw_ff, state.rates_frd_radps, dt_s, hold,
                              float(thrust_n))
            if r is not None:
                ast, rst, torque, mst = r
                st = self._status = CascadeStatus(mst.motor_cmd, armed, landed, pos_ran, pst,
                                                  ast, rst, torque, mst)
                return st
            thrust_n = pst.thrust_sp_n
        if ov is None:
            ast = self.attitude.update(quat4(state.q_wxyz), pst.q_sp_wxyz, self._yawspeed_sp)
        else:
            thrust_n = ov.thrust_n
            if _isfinite(ov.q_sp_wxyz[0]):
                yaw_ff = ov.rates_sp_frd_radps[2]
                ast = self.attitude.update(quat4(state.q_wxyz), ov.q_sp_wxyz,
                                           yaw_ff if _isfinite(yaw_ff) else 0.0)
            else:
                rates = tuple(r if _isfinite(r) else 0.0 for r in ov.rates_sp_frd_radps)
                ast = AttitudeControlStatus(True, rates, (0.0, 0.0, 0.0), quat4(state.q_wxyz))
        mst_prev = self.mixer.status()
        rst = self.rate.update(state.rates_frd_radps, ast.rates_sp_frd_radps, dt_s, hold,
                               mst_prev.sat_pos, mst_prev.sat_neg)
        ix, iy, iz = self._inertia
        a = rst.ang_acc_sp_frd_radps2
        torque = (ix * a[0], iy * a[1], iz * a[2])
        mst = self.mixer.update(thrust_n, torque, armed)
        st = self._status = CascadeStatus(mst.motor_cmd, armed, landed, pos_ran, pst, ast, rst,
                                          torque, mst)
        return st

    def watch_oscillation(self, dt_s: float) -> None:
        """The oscillation guard sees the last sample's rate output (every sample: a loop
        ringing at the sample rate aliases to nothing at half of it); its gain scales apply
        from the next sample. Off the answer's path: the node calls it once the motor
        commands are out; ``update`` calls it itself."""
        st = self._status
        if st is not None and self.guard.update(st.rate.ang_acc_sp_frd_radps2, dt_s,
                                                st.armed and not st.landed):
            self.rate.set_gain_scale(self.guard.scales)
