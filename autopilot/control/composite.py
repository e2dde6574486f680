"""The predictive-PID paper's composite: incremental PID and DMC on one shared output, switched.

Per channel (altitude, roll, pitch, yaw), both controllers compute an *increment* Δu of the same
output u (u(k) = u(k−1) + Δu(k)), so the switch between them never makes u jump:

- for the first t_pid (QS_CP_T_PID, 1.5 s) after a setpoint change (and after a reset): PID;
- then PID while |e| > threshold, DMC otherwise (the paper: threshold 0.27). The paper's pitch
  channel is in degrees (10° steps, 10° → 8°, a disturbance "of magnitude 1"), so the attitude
  threshold QS_CP_E_ATT is 0.27 **deg**; the altitude threshold QS_CP_E_ALT is 0.27 **m**;
- the predictive-PID paper's future work, both off by default: hysteresis QS_CP_HYST = h (PID → DMC
  when |e| ≤ (1−h)·thr, DMC → PID when |e| > (1+h)·thr) and a weighted blend QS_CP_BLEND = b
  (Δu = (1−λ)·Δu_PID + λ·Δu_DMC, λ going linearly from 0 at |e| = (1+b)·thr to 1 at (1−b)·thr).

The PID runs every call (the IMU rate); the DMC every QS_DMC_TS (its sample time, a whole number
of calls; the altitude DMC every QS_CP_Z_TS = 0.1 s, because with P = 10 the attitude channels'
0.02 s would look 0.2 s ahead — far too short for a 1.5 kg vehicle moving metres: that DMC is
unstable on the altitude channel, measured), its move held in between. Both keep their own
memory current while the other one is active: the PID its error history, the DMC its predicted
output, into which every move of u — whoever made it — is recorded at the time it was made.
``landed`` forces the PID branch with its integral term frozen; the DMC keeps predicting. Mixer
saturation (``sat_hi`` / ``sat_lo``) stops u in that direction; u is clamped to [u_min, u_max]
and slewed at most QS_CP_*_SLEW per second, and the clamp is the anti-windup (the state is the
output). A non-finite input holds u.

A "setpoint change" is a setpoint move of more than QS_CP_SPJ_ATT (deg) / QS_CP_SPJ_ALT (m) from
the setpoint latched at the last change, so a moving setpoint (a trajectory) keeps restarting the
PID window while it moves.

``CompositeAttitudeAltitude`` runs the four channels in place of the cascade's attitude and rate
stages: Euler angles (3-2-1) from the attitude and its setpoint, Euler rates from the gyro, yaw
unwrapped; the channels' outputs are "torques about the Euler axes" (N·m), mapped to body torque
by τ = I·W⁻¹·(u / J) (identity at hover, where the predictive-PID paper's decoupling holds), and the
altitude channel's output is the vertical thrust beyond m·g, turned into collective thrust by
dividing by cos φ·cos θ. When the vertical setpoint is a velocity only (NaN altitude: landing) the
collective thrust of the position loop is flown and the altitude channel re-initialised to it each
call, so it takes over bumplessly when an altitude setpoint returns (branch "pos").

``CompositeCascade`` is the whole controller with the interface of ``CascadedPid``: the position
loop of #3 (``PositionControl``: horizontal acceleration → attitude setpoint; its own thrust is
used only for velocity-only vertical setpoints), the composite channels, and the mixer.

Gains (defaults, tuned on the channel models for ≈ 5 % PID overshoot as the paper's PID): roll and
pitch kp 5 N·m/rad, ki 0.5, kd 0.5 on the gyro; the paper's own 1.2 / 0.5 / 0.1 on our pitch
channel overshoot 58 % (bench/controllers.py). The torque limit QS_CP_RP_UMAX (2.5 N·m) is kept
above what the mixer can deliver at hover (≈ 2.3 N·m).

Limits in the incremental form: a P or D increment a limit cuts off would be lost for good, and
u would no longer be kp·e + … (the velocity form's equivalence with the positional one): a 1 N·m
clamp made the composite lag 5 m/s mission legs by 5.4 m, and in SITL a −27° braking attitude
step, cut at 2.5 N·m, left a 6° pitch offset that only the slow I term (kp/ki = 10 s) removed. So
the cut part of the P and D increments is carried and applied as soon as the limits leave room;
only the I increment is dropped at a limit, which is the anti-windup. The DMC branch clears the
carry: it plans from the output as it is.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from quadsitl.airframe import GRAVITY_MPS2, Airframe, load_airframe
from quadsitl.paramspec import param

from ._fmath import quat4, yaw_from_quat
from .cascade import TrajectorySetpoint, VehicleState
from .channel_models import ChannelModel, wrap_pi
from .dmc import Dmc, DmcParams
from .incremental_pid import IncrementalPid, IncrementalPidParams
from .mixer import Mixer, MixerParams, MixerStatus
from .position_control import PositionControl, PositionControlParams, PositionControlStatus

_isfinite = math.isfinite
_G = GRAVITY_MPS2

BRANCH_PID, BRANCH_MPC, BRANCH_BLEND, BRANCH_POS = 0, 1, 2, 3
BRANCH_NAMES = ("pid", "mpc", "blend", "pos")
MODE_COMPOSITE, MODE_PID, MODE_MPC = 0, 1, 2


@dataclass(frozen=True)
class CompositeParams:
    mode: int = param("QS_CP_MODE", 0, 0, 2, "",
                      "0 composite (PID and DMC switched), 1 PID only, 2 DMC only", is_int=True)
    t_pid_s: float = param("QS_CP_T_PID", 1.5, 0.0, 30.0, "s",
                           "PID only for this long after a setpoint change")
    e_att_deg: float = param("QS_CP_E_ATT", 0.27, 0.0, 90.0, "deg",
                             "attitude channels: PID while |error| exceeds this, else DMC")
    e_alt_m: float = param("QS_CP_E_ALT", 0.27, 0.0, 100.0, "m",
                           "altitude channel: PID while |error| exceeds this, else DMC")
    hyst: float = param("QS_CP_HYST", 0.0, 0.0, 0.9, "",
                        "switching hysteresis, fraction of the threshold (0 = off)")
    blend: float = param("QS_CP_BLEND", 0.0, 0.0, 0.9, "",
                         "blend half-width, fraction of the threshold (0 = hard switch)")
    spj_att_deg: float = param("QS_CP_SPJ_ATT", 1.0, 0.0, 90.0, "deg",
                               "attitude setpoint move that counts as a setpoint change")
    spj_alt_m: float = param("QS_CP_SPJ_ALT", 0.1, 0.0, 100.0, "m",
                             "altitude setpoint move that counts as a setpoint change")
    # roll and pitch (same gains: a symmetric airframe)
    rp_kp: float = param("QS_CP_RP_KP", 5.0, 0.0, 100.0, "N·m/rad", "roll/pitch PID P")
    rp_ki: float = param("QS_CP_RP_KI", 0.5, 0.0, 100.0, "N·m/(rad·s)", "roll/pitch PID I")
    rp_kd: float = param("QS_CP_RP_KD", 0.5, 0.0, 10.0, "N·m·s/rad",
                         "roll/pitch PID D (on the measured angle rate)")
    rp_r: float = param("QS_CP_RP_R", 3e-3, 0.0, 1e3, "rad²/(N·m)²",
                        "roll/pitch DMC move weight r (q = QS_DMC_Q)")
    rp_umax: float = param("QS_CP_RP_UMAX", 2.5, 0.0, 10.0, "N·m", "roll/pitch torque limit")
    rp_slew: float = param("QS_CP_RP_SLEW", 0.0, 0.0, 1000.0, "N·m/s",
                           "roll/pitch torque slew limit (0 = none)")
    y_kp: float = param("QS_CP_Y_KP", 1.0, 0.0, 100.0, "N·m/rad", "yaw PID P")
    y_ki: float = param("QS_CP_Y_KI", 0.1, 0.0, 100.0, "N·m/(rad·s)", "yaw PID I")
    y_kd: float = param("QS_CP_Y_KD", 0.2, 0.0, 10.0, "N·m·s/rad",
                        "yaw PID D (on the measured yaw rate)")
    y_r: float = param("QS_CP_Y_R", 0.03, 0.0, 1e3, "rad²/(N·m)²", "yaw DMC move weight r")
    y_umax: float = param("QS_CP_Y_UMAX", 0.3, 0.0, 10.0, "N·m", "yaw torque limit")
    y_slew: float = param("QS_CP_Y_SLEW", 0.0, 0.0, 1000.0, "N·m/s",
                          "yaw torque slew limit (0 = none)")
    z_kp: float = param("QS_CP_Z_KP", 15.0, 0.0, 1000.0, "N/m", "altitude PID P")
    z_ki: float = param("QS_CP_Z_KI", 1.0, 0.0, 1000.0, "N/(m·s)", "altitude PID I")
    z_kd: float = param("QS_CP_Z_KD", 8.0, 0.0, 1000.0, "N·s/m",
                        "altitude PID D (on the measured climb rate)")
    z_r: float = param("QS_CP_Z_R", 1e-3, 0.0, 1e3, "m²/N²", "altitude DMC move weight r")
    z_ts_s: float = param("QS_CP_Z_TS", 0.1, 0.004, 1.0, "s",
                          "altitude DMC sample time (P·Ts must span the slower channel)")
    z_slew: float = param("QS_CP_Z_SLEW", 0.0, 0.0, 10000.0, "N/s",
                          "collective thrust slew limit (0 = none)")


@dataclass(slots=True)
class CompositeStatus:
    valid: bool
    u: float                 # shared output after this call
    du: float                # applied increment
    branch: int              # BRANCH_PID / BRANCH_MPC / BRANCH_BLEND / BRANCH_POS
    mpc_weight: float        # λ: share of the DMC increment (0 PID, 1 DMC)
    error: float             # w − y (channel units)
    t_since_sp_s: float      # time since the last setpoint change
    du_pid: float
    du_mpc: float            # DMC move of this call (0 between DMC steps)
    dmc_ran: bool
    qp_used: bool

    @property
    def branch_name(self) -> str:
        return BRANCH_NAMES[self.branch]


class SwitchRule:
    """The predictive-PID paper's branch choice, with optional hysteresis and blend (pure, time
    passed in)."""

    def __init__(self, t_pid_s: float, threshold: float, hyst: float = 0.0, blend: float = 0.0,
                 mode: int = MODE_COMPOSITE):
        self.t_pid_s, self.threshold = float(t_pid_s), float(threshold)
        self.hyst, self.blend, self.mode = float(hyst), float(blend), int(mode)
        self.reset()

    def reset(self) -> None:
        self.t_since_s = 0.0
        self.branch = BRANCH_PID

    def setpoint_changed(self) -> None:
        self.t_since_s = 0.0

    def update(self, abs_error: float, dt_s: float) -> tuple[int, float]:
        """(branch, λ) for this sample; λ = weight of the MPC increment."""
        if _isfinite(dt_s) and dt_s > 0.0:
            self.t_since_s += dt_s
        if self.mode == MODE_PID:
            self.branch = BRANCH_PID
            return BRANCH_PID, 0.0
        if self.mode == MODE_MPC:
            self.branch = BRANCH_MPC
            return BRANCH_MPC, 1.0
        thr = self.threshold
        if self.t_since_s <= self.t_pid_s + 1e-9:     # the window includes its last sample
            self.branch = BRANCH_PID
            return BRANCH_PID, 0.0
        if self.blend > 0.0:
            b = self.blend * thr
            lam = (thr + b - abs_error) / (2.0 * b) if b > 0.0 else float(abs_error <= thr)
            lam = 0.0 if lam < 0.0 else (1.0 if lam > 1.0 else lam)
            self.branch = BRANCH_MPC if lam >= 1.0 else (BRANCH_PID if lam <= 0.0
                                                          else BRANCH_BLEND)
            return self.branch, lam
        if self.branch == BRANCH_MPC:
            if abs_error > thr * (1.0 + self.hyst):
                self.branch = BRANCH_PID
        elif abs_error <= thr * (1.0 - self.hyst):
            self.branch = BRANCH_MPC
        return self.branch, (1.0 if self.branch == BRANCH_MPC else 0.0)


class CompositePidMpc:
    """One channel: IncrementalPid and Dmc increments on one output u, chosen by SwitchRule."""

    def __init__(self, model: ChannelModel, pid: IncrementalPidParams, dmc: DmcParams,
                 rule: SwitchRule, *, u_min: float, u_max: float, slew: float = 0.0,
                 sp_jump: float = 0.0):
        self.model = model
        self.pid = IncrementalPid(pid)
        self.rule = rule
        self.u_min, self.u_max = float(u_min), float(u_max)
        self.slew = float(slew)
        self.sp_jump = float(sp_jump)
        du_max = slew * dmc.ts_s if slew > 0.0 else math.inf
        self.dmc = Dmc(model, dmc, u_min=u_min, u_max=u_max, du_max=du_max)
        self.ts_s = dmc.ts_s
        self.reset()

    def reset(self, u: float = 0.0) -> None:
        """Cold start at output ``u`` (PID window restarts, DMC re-initialises)."""
        self.pid.reset()
        self.dmc.reset()
        self.rule.reset()
        self._u = min(self.u_max, max(self.u_min, float(u))) if _isfinite(u) else 0.0
        self._w_latched = math.nan
        self._t_dmc = math.inf          # → the DMC plans at the first call
        self._carry = 0.0               # P/D increment a limit cut, applied when room returns
        self._status = CompositeStatus(True, self._u, 0.0, BRANCH_PID, 0.0, 0.0, 0.0, 0.0,
                                       0.0, False, False)

    def _limit(self, u_from: float, du: float, dt_s: float, sat_hi: bool, sat_lo: bool,
               u_start: float | None = None) -> float:
        """``u_from + du`` under the mixer's saturation flags, the clamp and the slew limit
        (the slew counted from ``u_start``, this sample's starting output)."""
        if (sat_hi and du > 0.0) or (sat_lo and du < 0.0):
            return u_from
        u = u_from + du
        if self.slew > 0.0:
            base = u_from if u_start is None else u_start
            lim = self.slew * dt_s
            u = base - lim if u < base - lim else (base + lim if u > base + lim else u)
        return self.u_min if u < self.u_min else (self.u_max if u > self.u_max else u)

    def bumpless_init(self, u: float) -> None:
        """Take over at output ``u`` (from another controller): no jump, PID window restarts."""
        self.reset(u)
        self.pid.bumpless_init(self._u)

    def track(self, u: float) -> None:
        """Another law flies this channel: follow its output ``u`` (branch "pos")."""
        self.bumpless_init(u)
        self._status = CompositeStatus(True, self._u, 0.0, BRANCH_POS, 0.0, 0.0, 0.0, 0.0, 0.0,
                                       False, False)

    @property
    def output(self) -> float:
        return self._u

    def status(self) -> CompositeStatus:
        return self._status

    def update(self, w: float, y: float, ydot: float | None, dt_s: float, landed: bool = False,
               sat_hi: bool = False, sat_lo: bool = False) -> float:
        if not (_isfinite(w) and _isfinite(y) and _isfinite(dt_s) and dt_s > 0.0
                and (ydot is None or _isfinite(ydot))):
            st = self._status
            self._status = CompositeStatus(False, self._u, 0.0, st.branch, st.mpc_weight,
                                           st.error, st.t_since_sp_s, 0.0, 0.0, False, False)
            return self._u
        if not (abs(w - self._w_latched) <= self.sp_jump):    # NaN latch → change
            self._w_latched = w
            self.rule.setpoint_changed()
        e = w - y
        du_p, du_i, du_d, _ = self.pid.increment(w, y, dt_s, ydot, landed)
        du_pid = du_p + du_i + du_d
        self._t_dmc += dt_s
        dmc_ran = self._t_dmc >= self.ts_s - 0.5 * dt_s
        du_mpc = 0.0
        if dmc_ran:
            du_mpc = self.dmc.plan(w, y, ydot, self._u)
            self._t_dmc = 0.0
        branch, lam = self.rule.update(abs(e), dt_s)
        if landed:
            branch, lam = BRANCH_PID, 0.0
        u0 = self._u
        if lam == 0.0:
            # PID: the P and D increments (and what a limit cut from them before) first,
            # then the I increment, which a limit drops (the anti-windup).
            u = self._limit(u0, du_p + du_d + self._carry, dt_s, sat_hi, sat_lo)
            span = self.u_max - self.u_min
            carry = du_p + du_d + self._carry - (u - u0)
            self._carry = -span if carry < -span else (span if carry > span else carry)
            u = self._limit(u, du_i, dt_s, sat_hi, sat_lo, u0)
        else:
            self._carry = 0.0      # the DMC plans from the output as it is
            du = du_mpc if lam == 1.0 else (1.0 - lam) * du_pid + lam * du_mpc
            u = self._limit(u0, du, dt_s, sat_hi, sat_lo)
        self._u = u
        applied = u - u0
        self.dmc.record_move(applied, self._t_dmc)
        self._status = CompositeStatus(True, u, applied, branch, lam, e, self.rule.t_since_s,
                                       du_pid, du_mpc, dmc_ran,
                                       dmc_ran and self.dmc.status().qp_used)
        return u


def make_channel(model: ChannelModel, kp: float, ki: float, kd: float, r: float,
                 dmc: DmcParams, cp: CompositeParams, threshold: float, sp_jump: float,
                 u_min: float, u_max: float, slew: float = 0.0,
                 ts_s: float | None = None) -> CompositePidMpc:
    """One composite channel: PID gains, DMC weight r (and sample time), switching from ``cp``."""
    pid = IncrementalPidParams(kp=kp, ki=ki, kd=kd, out_min=u_min, out_max=u_max, rate_max=0.0,
                               d_on_meas=1)
    rule = SwitchRule(cp.t_pid_s, threshold, cp.hyst, cp.blend, cp.mode)
    d = replace(dmc, r=r) if ts_s is None else replace(dmc, r=r, ts_s=ts_s)
    return CompositePidMpc(model, pid, d, rule, u_min=u_min, u_max=u_max, slew=slew,
                           sp_jump=sp_jump)


@dataclass(slots=True)
class CompositeAttitudeAltitudeStatus:
    torque_sp_frd_nm: tuple
    thrust_sp_n: float
    euler_rad: tuple             # roll, pitch, yaw (yaw wrapped)
    euler_sp_rad: tuple
    roll: CompositeStatus
    pitch: CompositeStatus
    yaw: CompositeStatus
    altitude: CompositeStatus

    @property
    def branches(self) -> tuple:
        """(altitude, roll, pitch, yaw) branch codes."""
        return (self.altitude.branch, self.roll.branch, self.pitch.branch, self.yaw.branch)


class CompositeAttitudeAltitude:
    """The composite on altitude, roll, pitch and yaw, in place of attitude + rate control."""

    def __init__(self, airframe: Airframe, params: CompositeParams | None = None,
                 dmc: DmcParams | None = None, thrust_min_n: float | None = None,
                 thrust_max_n: float | None = None):
        self.airframe = airframe
        self._m = airframe.body.mass_kg
        self._inertia = airframe.inertia_diag_kgm2
        total = len(airframe.rotors) * airframe.max_rotor_thrust_n
        self.thrust_min_n = 0.12 * total if thrust_min_n is None else float(thrust_min_n)
        self.thrust_max_n = total if thrust_max_n is None else float(thrust_max_n)
        self._dmc_params = dmc if dmc is not None else DmcParams()
        self.params = params if params is not None else CompositeParams()

    @property
    def params(self) -> CompositeParams:
        return self._p

    @params.setter
    def params(self, p: CompositeParams) -> None:
        """Rebuilds the channels (their outputs are carried over, bumplessly)."""
        old = getattr(self, "_channels", None)
        self._p = p
        af, d = self.airframe, self._dmc_params
        att_thr, att_jump = math.radians(p.e_att_deg), math.radians(p.spj_att_deg)
        mg = self._m * _G
        ch = make_channel
        self.roll = ch(ChannelModel.for_airframe(af, "roll"), p.rp_kp, p.rp_ki, p.rp_kd,
                       p.rp_r, d, p, att_thr, att_jump, -p.rp_umax, p.rp_umax, p.rp_slew)
        self.pitch = ch(ChannelModel.for_airframe(af, "pitch"), p.rp_kp, p.rp_ki, p.rp_kd,
                        p.rp_r, d, p, att_thr, att_jump, -p.rp_umax, p.rp_umax, p.rp_slew)
        self.yaw = ch(ChannelModel.for_airframe(af, "yaw"), p.y_kp, p.y_ki, p.y_kd,
                      p.y_r, d, p, att_thr, att_jump, -p.y_umax, p.y_umax, p.y_slew)
        self.altitude = ch(ChannelModel.for_airframe(af, "altitude"), p.z_kp, p.z_ki,
                           p.z_kd, p.z_r, d, p, p.e_alt_m, p.spj_alt_m,
                           self.thrust_min_n - mg, self.thrust_max_n - mg, p.z_slew, p.z_ts_s)
        self._channels = (self.roll, self.pitch, self.yaw, self.altitude)
        if old is not None:
            for new, prev in zip(self._channels, old):
                new.bumpless_init(prev.output)
        self.reset_state()

    @property
    def dmc_params(self) -> DmcParams:
        return self._dmc_params

    @dmc_params.setter
    def dmc_params(self, d: DmcParams) -> None:
        self._dmc_params = d
        self.params = self._p

    def reset_state(self) -> None:
        self._yaw_prev = math.nan
        self._yaw_c = 0.0
        self._status = None

    def reset(self) -> None:
        for c in self._channels:
            c.reset()
        self.reset_state()

    def bumpless_init(self, torque_sp_frd_nm, thrust_sp_n: float, q_wxyz=(1.0, 0.0, 0.0, 0.0)):
        """Continue from another controller's torque (N·m, FRD) and collective thrust (N)."""
        w, x, y, z = quat4(q_wxyz)
        roll, pitch = _roll_pitch(w, x, y, z)
        tx, ty, tz = (float(v) for v in torque_sp_frd_nm)
        ux, uy, uz = self._body_to_euler_torque(roll, pitch, (tx, ty, tz))
        self.roll.bumpless_init(ux)
        self.pitch.bumpless_init(uy)
        self.yaw.bumpless_init(uz)
        self.altitude.bumpless_init(float(thrust_sp_n) * _tilt(roll, pitch) - self._m * _G)
        self.reset_state()

    def status(self) -> CompositeAttitudeAltitudeStatus | None:
        return self._status

    def _body_to_euler_torque(self, roll, pitch, torque):
        """Inverse of the τ = I·W⁻¹·(u/J) map (for a handover)."""
        ix, iy, iz = self._inertia
        p_, q_, r_ = torque[0] / ix, torque[1] / iy, torque[2] / iz
        sr, cr = math.sin(roll), math.cos(roll)
        cp, tp = math.cos(pitch), math.tan(pitch)
        phid = p_ + (q_ * sr + r_ * cr) * tp
        thd = q_ * cr - r_ * sr
        psid = (q_ * sr + r_ * cr) / cp
        return phid * ix, thd * iy, psid * iz

    def update(self, q_wxyz, rates_frd_radps, q_sp_wxyz, alt_sp_m: float, alt_m: float,
               climb_mps: float, dt_s: float, landed: bool = False,
               thrust_fallback_n: float = math.nan, sat_pos=(False,) * 3, sat_neg=(False,) * 3,
               thrust_sat_hi: bool = False, thrust_sat_lo: bool = False
               ) -> CompositeAttitudeAltitudeStatus:
        """Torque (N·m, FRD) and collective thrust (N) for attitude setpoint ``q_sp_wxyz`` and
        altitude setpoint ``alt_sp_m`` (m up; NaN: fly ``thrust_fallback_n``)."""
        w, x, y, z = quat4(q_wxyz)
        roll, pitch = _roll_pitch(w, x, y, z)
        yaw = yaw_from_quat((w, x, y, z))
        sw, sx, sy, sz = quat4(q_sp_wxyz)
        roll_sp, pitch_sp = _roll_pitch(sw, sx, sy, sz)
        yaw_sp = yaw_from_quat((sw, sx, sy, sz))
        p_, q_, r_ = (float(v) for v in rates_frd_radps)
        ok_att = all(_isfinite(v) for v in (roll, pitch, yaw, p_, q_, r_))
        sr, cr = math.sin(roll), math.cos(roll)
        cp = math.cos(pitch)
        cp_safe = cp if abs(cp) > 1e-3 else math.copysign(1e-3, cp)
        tp = math.sin(pitch) / cp_safe
        phid = p_ + (q_ * sr + r_ * cr) * tp
        thd = q_ * cr - r_ * sr
        psid = (q_ * sr + r_ * cr) / cp_safe
        # continuous yaw
        if ok_att:
            if _isfinite(self._yaw_prev):
                self._yaw_c += wrap_pi(yaw - self._yaw_prev)
            else:
                self._yaw_c = yaw
            self._yaw_prev = yaw
        yaw_c = self._yaw_c if ok_att else math.nan
        yaw_sp_c = yaw_c + wrap_pi(yaw_sp - yaw) if _isfinite(yaw_sp) else math.nan
        ur = self.roll.update(roll_sp, roll if ok_att else math.nan, phid, dt_s, landed,
                              sat_pos[0], sat_neg[0])
        up = self.pitch.update(pitch_sp, pitch if ok_att else math.nan, thd, dt_s, landed,
                               sat_pos[1], sat_neg[1])
        uy = self.yaw.update(yaw_sp_c, yaw_c, psid, dt_s, landed, sat_pos[2], sat_neg[2])
        # torques about the Euler axes → body torque: τ = I·W⁻¹·(u/J)
        ix, iy, iz = self._inertia
        a_r, a_p, a_y = ur / ix, up / iy, uy / iz
        sp_ = math.sin(pitch)
        tx = ix * (a_r - sp_ * a_y)
        ty = iy * (cr * a_p + sr * cp * a_y)
        tz = iz * (-sr * a_p + cr * cp * a_y)
        if not (_isfinite(tx) and _isfinite(ty) and _isfinite(tz)):
            prev = self._status
            tx, ty, tz = prev.torque_sp_frd_nm if prev is not None else (0.0, 0.0, 0.0)
        tilt = _tilt(roll, pitch) if ok_att else 1.0
        mg = self._m * _G
        alt = self.altitude
        if _isfinite(alt_sp_m):
            ua = alt.update(alt_sp_m, alt_m, climb_mps, dt_s, landed,
                            thrust_sat_hi, thrust_sat_lo)
            thrust = (mg + ua) / tilt
        elif _isfinite(thrust_fallback_n):
            thrust = thrust_fallback_n
            alt.track(thrust * tilt - mg)
        else:
            thrust = (mg + alt.output) / tilt
        lo, hi = self.thrust_min_n, self.thrust_max_n
        thrust = lo if thrust < lo else (hi if thrust > hi else thrust)
        if not _isfinite(thrust):
            prev = self._status
            thrust = prev.thrust_sp_n if prev is not None else mg
        st = self._status = CompositeAttitudeAltitudeStatus(
            (tx, ty, tz), thrust, (roll, pitch, yaw), (roll_sp, pitch_sp, yaw_sp),
            self.roll.status(), self.pitch.status(), self.yaw.status(), alt.status())
        return st


def _roll_pitch(w, x, y, z):
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    s = 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)
    return roll, math.asin(s)


def _tilt(roll: float, pitch: float) -> float:
    """cos φ·cos θ, floored at 0.5 (60° tilt) so the thrust compensation stays bounded."""
    c = math.cos(roll) * math.cos(pitch)
    return c if c > 0.5 else 0.5


@dataclass(slots=True)
class CompositeCascadeStatus:
    motor_cmd: tuple
    armed: bool
    landed: bool
    position: PositionControlStatus
    composite: CompositeAttitudeAltitudeStatus
    torque_sp_frd_nm: tuple
    thrust_sp_n: float               # collective thrust flown (N)
    mixer: MixerStatus

    @property
    def branches(self) -> tuple:
        """(altitude, roll, pitch, yaw) active branch codes (BRANCH_*)."""
        return self.composite.branches

    @property
    def solved(self) -> bool:     # the DMC's plan is a matrix product, not a solve
        return False

    @property
    def solve_time_s(self) -> float:
        return math.nan


class CompositeCascade:
    """Position loop (#3) → the predictive-PID paper's composite on altitude/roll/pitch/yaw → mixer.

    Same ``update(state, setpoint, dt_s, landed, armed)`` as ``CascadedPid``. Pass an existing
    ``position_control`` to share the position loop (and its integrators) with another
    controller across an in-flight switch."""

    def __init__(self, airframe: Airframe | None = None, params: CompositeParams | None = None,
                 dmc: DmcParams | None = None, position: PositionControlParams | None = None,
                 mixer: MixerParams | None = None,
                 position_control: PositionControl | None = None):
        af = airframe if airframe is not None else load_airframe()
        self.airframe = af
        self.position = position_control if position_control is not None \
            else PositionControl(af, position)
        self.mixer = Mixer(af, mixer)
        pp = self.position.params
        total = self.position.max_thrust_n
        self.composite = CompositeAttitudeAltitude(af, params, dmc, pp.thr_min * total,
                                                   pp.thr_max * total)
        self._was_armed = False
        self._status = None

    @property
    def params(self) -> CompositeParams:
        return self.composite.params

    @params.setter
    def params(self, p: CompositeParams) -> None:
        self.composite.params = p

    @property
    def dmc_params(self) -> DmcParams:
        return self.composite.dmc_params

    @dmc_params.setter
    def dmc_params(self, d: DmcParams) -> None:
        self.composite.dmc_params = d

    def reset(self) -> None:
        self.position.reset()
        self.composite.reset()
        self.mixer.reset()
        self._status = None

    def status(self) -> CompositeCascadeStatus | None:
        return self._status

    def bumpless_init(self, torque_sp_frd_nm, thrust_sp_n: float, q_wxyz) -> None:
        """Take over from another controller whose last outputs these were."""
        self.composite.bumpless_init(torque_sp_frd_nm, thrust_sp_n, q_wxyz)
        self._was_armed = True

    @staticmethod
    def flies(override) -> bool:
        """An offboard attitude target is flown by the composite's own attitude channels (the
        paper's pitch step is exactly that); a body-rate target needs a rate loop, which the
        composite does not have, so the cascade's flies it."""
        return _isfinite(override.q_sp_wxyz[0])

    def update(self, state: VehicleState, setpoint: TrajectorySetpoint, dt_s: float,
               landed: bool = False, armed: bool = True,
               override=None) -> CompositeCascadeStatus:
        """``override`` (an AttitudeOverride whose quaternion is set): its attitude and thrust
        replace the position loop's output, the altitude channel tracks the given thrust."""
        hold = landed or not armed
        if armed and not self._was_armed:
            self.composite.reset()
        self._was_armed = armed
        q = quat4(state.q_wxyz)
        if override is None or self.position.status() is None:
            pst = self.position.update(state.pos_ned_m, state.vel_ned_mps, setpoint.pos_ned_m,
                                       setpoint.vel_ned_mps, setpoint.acc_ned_mps2,
                                       setpoint.yaw_rad, yaw_from_quat(q), dt_s, hold,
                                       state.acc_ned_mps2)
        else:
            pst = self.position.status()
        if override is None:
            q_sp, alt_sp, thrust_n = pst.q_sp_wxyz, -float(setpoint.pos_ned_m[2]), \
                pst.thrust_sp_n
        else:
            q_sp, alt_sp, thrust_n = override.q_sp_wxyz, math.nan, override.thrust_n
        mprev = self.mixer.status()
        cst = self.composite.update(q, state.rates_frd_radps, q_sp, alt_sp,
                                    -float(state.pos_ned_m[2]), -float(state.vel_ned_mps[2]),
                                    dt_s, hold, thrust_n, mprev.sat_pos, mprev.sat_neg,
                                    mprev.thrust_sat_hi, mprev.thrust_sat_lo)
        mst = self.mixer.update(cst.thrust_sp_n, cst.torque_sp_frd_nm, armed)
        st = self._status = CompositeCascadeStatus(mst.motor_cmd, armed, landed, pst, cst,
                                                   cst.torque_sp_frd_nm, cst.thrust_sp_n, mst)
        return st
