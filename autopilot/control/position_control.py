"""PX4-structured multicopter position control (PX4 ``PositionControl`` + ``ControlMath``).

Chain, all in NED, SI units:

1. position P: ``vel_sp = vel_sp_ff + MPC_XY_P/MPC_Z_P · (pos_sp − pos)``; horizontally limited to
   MPC_XY_VEL_MAX with priority to the position-error part (PX4 ``constrainXY``), vertically to
   [−MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN];
2. velocity PID: ``acc_sp = acc_sp_ff + P·e + I∫e − D·v̇`` (D on the measured velocity derivative,
   low-passed at MPC_VELD_LP, or on an acceleration estimate when one is given), horizontal norm
   limited to MPC_ACC_HOR_MAX;
3. acceleration → thrust (PX4 ``_accelerationControl``): body z from the horizontal acceleration
   and gravity (MPC_ACC_DECOUPLE), tilt limited to MPC_TILTMAX_AIR, collective thrust from the
   vertical acceleration scaled by MPC_THR_HOVER, at least MPC_THR_MIN; then PX4's vertical
   priority: the vertical thrust may use MPC_THR_MAX less a horizontal margin MPC_THR_XY_MARG,
   the horizontal thrust gets what is left;
4. thrust vector → attitude (PX4 ``bodyzToAttitude``): body z opposite the thrust, body x in the
   vertical plane of the yaw setpoint. For ψ = yaw setpoint and a = acc_sp this gives the
   quadrotor modelling paper's (eq. 4) θ_d = atan(−a_f / (g − a_z)),
   φ_d = atan(cos θ_d · a_r / (g − a_z)) with a_f, a_r the acceleration along and across the
   heading, generalised to any tilt.

Thrust is handled normalised as in PX4 (1 = all rotors at full thrust) and reported in newtons:
``thrust_n = thrust_norm · n · T_max`` from the airframe, so MPC_THR_HOVER is the normalised form
of the hover thrust m·g (``PositionControlParams.for_airframe`` computes it).

Setpoints follow PX4 ``trajectory_setpoint``: NaN in a component means "not controlled" (x and y
in pairs). Inputs that leave an axis without a valid controlled path (e.g. a position setpoint
with a NaN position estimate) are rejected: the controller flags ``valid=False, failsafe=True``
and flies PX4's failsafe setpoint instead (zero velocity where velocity is known, else level
with a slight descent), so a non-finite value never reaches the attitude and thrust outputs.

Differences from PX4, on purpose: MPC_ACC_HOR_MAX (a trajectory-generator limit in PX4) also
limits the controller's horizontal acceleration output here; the horizontal integrator freezes
under saturation instead of PX4's tracking anti-windup; the tilt limit does not redirect tiny
tilts along x (see ``_acc_to_thrust``).

Anti-windup: both integrators are clamped (QS_XY_VEL_I_LIM by norm, QS_Z_VEL_I_LIM) and an axis
stops integrating while its output is saturated in the direction of its error (z: thrust at
MPC_THR_MIN / MPC_THR_MAX or the vertical-priority limit; xy: MPC_ACC_HOR_MAX, tilt or thrust
limit active). ``landed=True`` resets and holds them at zero.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from quadsitl.airframe import GRAVITY_MPS2, Airframe
from quadsitl.paramspec import param

from ._fmath import NAN, NAN3, ZERO3, finite3, quat_from_axes, vec3
from .relay import Relay

_G = GRAVITY_MPS2
_isfinite = math.isfinite
_FLT_EPS = 1.1920929e-07


@dataclass(frozen=True)
class PositionControlParams:
    xy_p: float = param("MPC_XY_P", 1.0, 0.0, 2.0, "1/s",
                        "horizontal position gain: velocity setpoint per metre of error")
    z_p: float = param("MPC_Z_P", 1.0, 0.0, 1.5, "1/s",
                       "vertical position gain: velocity setpoint per metre of error")
    xy_vel_p_acc: float = param("MPC_XY_VEL_P_ACC", 2.5, 1.2, 5.0, "1/s",
                                "horizontal velocity P: m/s² per m/s of error")
    xy_vel_i_acc: float = param("MPC_XY_VEL_I_ACC", 0.8, 0.0, 60.0, "1/s²",
                                "horizontal velocity I: m/s² per m of integrated error")
    xy_vel_d_acc: float = param("MPC_XY_VEL_D_ACC", 0.2, 0.0, 2.0, "s",
                                "horizontal velocity D: m/s² per m/s² of measured acceleration")
    z_vel_p_acc: float = param("MPC_Z_VEL_P_ACC", 4.0, 2.0, 15.0, "1/s",
                               "vertical velocity P: m/s² per m/s of error")
    z_vel_i_acc: float = param("MPC_Z_VEL_I_ACC", 2.0, 0.2, 3.0, "1/s²",
                               "vertical velocity I: m/s² per m of integrated error")
    z_vel_d_acc: float = param("MPC_Z_VEL_D_ACC", 0.0, 0.0, 2.0, "s",
                               "vertical velocity D: m/s² per m/s² of measured acceleration")
    xy_vel_max_mps: float = param("MPC_XY_VEL_MAX", 12.0, 0.0, 20.0, "m/s",
                                  "maximum horizontal velocity setpoint")
    z_vel_max_up_mps: float = param("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, "m/s",
                                    "maximum ascent velocity setpoint")
    z_vel_max_dn_mps: float = param("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, "m/s",
                                    "maximum descent velocity setpoint")
    acc_hor_max_mps2: float = param("MPC_ACC_HOR_MAX", 5.0, 2.0, 15.0, "m/s²",
                                    "maximum horizontal acceleration setpoint (norm)")
    tiltmax_air_deg: float = param("MPC_TILTMAX_AIR", 45.0, 20.0, 89.0, "deg",
                                   "maximum tilt of the thrust vector from vertical")
    thr_hover: float = param("MPC_THR_HOVER", 0.5, 0.1, 0.8, "norm",
                             "hover thrust, normalised (m·g over the airframe's total thrust)")
    thr_min: float = param("MPC_THR_MIN", 0.12, 0.05, 1.0, "norm",
                           "minimum collective thrust in flight, normalised")
    thr_max: float = param("MPC_THR_MAX", 1.0, 0.0, 1.0, "norm",
                           "maximum collective thrust, normalised")
    thr_xy_marg: float = param("MPC_THR_XY_MARG", 0.3, 0.0, 0.5, "norm",
                               "horizontal thrust margin kept under vertical priority")
    veld_lp_hz: float = param("MPC_VELD_LP", 5.0, 0.0, 10.0, "Hz",
                              "low-pass cutoff of the numerical velocity derivative (0 = off)")
    acc_decouple: int = param("MPC_ACC_DECOUPLE", 1, 0, 1, "",
                              "1: tilt from horizontal acceleration only; 0: include vertical",
                              is_int=True)
    xy_vel_i_lim_mps2: float = param("QS_XY_VEL_I_LIM", 3.0, 0.0, 10.0, "m/s²",
                                     "limit of the horizontal velocity integrator (norm)")
    z_vel_i_lim_mps2: float = param("QS_Z_VEL_I_LIM", 9.8, 0.0, 9.81, "m/s²",
                                    "limit of the vertical velocity integrator")
    z_relay_mps2: float = param("QS_RLY_Z_AMP", 0.0, 0.0, 10.0, "m/s²",
                                "relay probe (relay.py) in place of the vertical velocity P, "
                                "0 = off")
    z_relay_hyst_mps: float = param("QS_RLY_Z_HYST", 0.02, 0.0, 1.0, "m/s",
                                    "relay probe hysteresis on the vertical velocity error")

    @classmethod
    def for_airframe(cls, airframe: Airframe, **changes) -> "PositionControlParams":
        """Defaults with MPC_THR_HOVER = m·g / (n·T_max) of the airframe, plus field changes."""
        return replace(cls(thr_hover=hover_thrust_normalized(airframe)), **changes)


def hover_thrust_normalized(airframe: Airframe) -> float:
    """m·g over the total thrust of all rotors at full speed (0.5 for thrust-to-weight 2)."""
    total = len(airframe.rotors) * airframe.max_rotor_thrust_n
    return min(0.8, max(0.1, airframe.body.mass_kg * _G / total))


@dataclass(slots=True)
class PositionControlStatus:
    """One update's outputs and intermediates. Tuples of floats; NaN only in ``vel_sp_ned_mps``
    for an axis that is not velocity controlled (PX4 semantics); everything else is finite."""
    valid: bool                   # inputs accepted as given (False: rejected, failsafe flown)
    failsafe: bool
    dt_ok: bool                   # dt_s finite and > 0 (else no integration / differentiation)
    vel_sp_ned_mps: tuple
    acc_sp_ned_mps2: tuple        # demanded acceleration after PID, feed-forward, MPC_ACC_HOR_MAX
    thrust_sp_ned_n: tuple        # thrust vector after tilt/thrust limits, N
    thrust_sp_n: float            # collective thrust magnitude, N
    q_sp_wxyz: tuple              # attitude setpoint (body FRD → NED)
    yaw_sp_rad: float
    vel_int_ned_mps2: tuple       # velocity integrators
    sat_xy: bool                  # horizontal output limited (acc, tilt or thrust)
    sat_z: bool                   # vertical thrust at a limit


def bodyz_to_attitude(body_z_ned, yaw_sp_rad: float) -> tuple:
    """Attitude whose body z axis is ``body_z_ned`` and whose heading is ``yaw_sp_rad``
    (PX4 ControlMath::bodyzToAttitude). Returns a unit quaternion [w, x, y, z]."""
    zx, zy, zz = body_z_ned
    n2 = zx * zx + zy * zy + zz * zz
    if not n2 >= _FLT_EPS:
        zx, zy, zz = 0.0, 0.0, 1.0
    else:
        inv = 1.0 / math.sqrt(n2)
        zx, zy, zz = zx * inv, zy * inv, zz * inv
    # y_C = (−sin ψ, cos ψ, 0); body_x = y_C × body_z
    ycx, ycy = -math.sin(yaw_sp_rad), math.cos(yaw_sp_rad)
    xx, xy, xz = ycy * zz, -ycx * zz, ycx * zy - ycy * zx
    if zz < 0.0:  # keep the nose to the front while upside down
        xx, xy, xz = -xx, -xy, -xz
    if abs(zz) < 1e-6:  # thrust in the horizontal plane: yaw cannot be honoured
        xx, xy, xz = 0.0, 0.0, 1.0
    inv = 1.0 / math.sqrt(xx * xx + xy * xy + xz * xz)
    xx, xy, xz = xx * inv, xy * inv, xz * inv
    # body_y = body_z × body_x
    yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx
    return quat_from_axes((xx, xy, xz), (yx, yy, yz), (zx, zy, zz))


def thrust_to_attitude(thrust_sp_ned, yaw_sp_rad: float) -> tuple[tuple, float]:
    """(q_sp, |thrust|) of a thrust vector in NED (any unit): body z opposite the thrust."""
    tx, ty, tz = thrust_sp_ned
    return (bodyz_to_attitude((-tx, -ty, -tz), yaw_sp_rad),
            math.sqrt(tx * tx + ty * ty + tz * tz))


def constrain_xy(v0, v1, max_norm: float) -> tuple[float, float]:
    """v0 + v1 limited to ``max_norm``, keeping as much of v0 as possible (PX4 constrainXY)."""
    sx, sy = v0[0] + v1[0], v0[1] + v1[1]
    if math.hypot(sx, sy) <= max_norm:
        return sx, sy
    n0 = math.hypot(v0[0], v0[1])
    if n0 >= max_norm:
        return v0[0] / n0 * max_norm, v0[1] / n0 * max_norm
    if math.hypot(v1[0] - v0[0], v1[1] - v0[1]) < 0.001:
        return v0[0] / n0 * max_norm, v0[1] / n0 * max_norm
    n1 = math.hypot(v1[0], v1[1])
    if n0 < 0.001:
        return v1[0] / n1 * max_norm, v1[1] / n1 * max_norm
    ux, uy = v1[0] / n1, v1[1] / n1
    m = ux * v0[0] + uy * v0[1]
    c = v0[0] * v0[0] + v0[1] * v0[1] - max_norm * max_norm
    s = -m + math.sqrt(m * m - c)
    return v0[0] + ux * s, v0[1] + uy * s


class PositionControl:
    """Position P → velocity PID → acceleration → thrust vector → attitude + thrust (N)."""

    def __init__(self, airframe: Airframe, params: PositionControlParams | None = None):
        self._max_thrust_n = len(airframe.rotors) * airframe.max_rotor_thrust_n
        self.params = params if params is not None else PositionControlParams.for_airframe(airframe)
        self.reset()

    @property
    def params(self) -> PositionControlParams:
        return self._p

    @params.setter
    def params(self, p: PositionControlParams) -> None:
        """Swap parameters in flight (integrators and filters are kept)."""
        self._p = p
        tilt = math.radians(p.tiltmax_air_deg)
        self._cos_tilt_max, self._sin_tilt_max = math.cos(tilt), math.sin(tilt)
        self._hover = p.thr_hover

    @property
    def hover_thrust(self) -> float:
        """The hover thrust in use (normalised): MPC_THR_HOVER, or what was learned in flight."""
        return self._hover

    def set_hover_thrust(self, hover: float) -> None:
        """Fly on a new hover thrust (the hover thrust estimator's) without a thrust step: the
        vertical integrator takes up the difference, as PX4's updateHoverThrust does. Thrust
        t = h·(a/g − 1) stays the same for the last acceleration setpoint a when
        a' = g + (h/h')·(a − g)."""
        if not (_isfinite(hover) and 0.0 < hover < 1.0) or hover == self._hover:
            return
        az = self._status.acc_sp_ned_mps2[2]
        if _isfinite(az):
            self._int_z += (_G + (self._hover / hover) * (az - _G)) - az
        self._hover = hover

    @property
    def max_thrust_n(self) -> float:
        """Collective thrust of all rotors at full speed: the newtons of normalised thrust 1."""
        return self._max_thrust_n

    def reset(self) -> None:
        self._int_x = self._int_y = self._int_z = 0.0
        self._relay_z = Relay()
        self._vel_prev = None
        self._veld = ZERO3
        self._yaw_hold = NAN
        level = bodyz_to_attitude((0.0, 0.0, 1.0), 0.0)
        self._status = PositionControlStatus(
            True, False, True, NAN3, ZERO3, (0.0, 0.0, -self._hover * self._max_thrust_n),
            self._hover * self._max_thrust_n, level, 0.0, ZERO3, False, False)

    def status(self) -> PositionControlStatus:
        return self._status

    # -- acceleration → thrust, shared with model-based controllers ------------------------------
    def _acc_to_thrust(self, ax: float, ay: float, az: float):
        """Normalised NED thrust vector for an acceleration setpoint, with PX4's tilt limit and
        vertical priority. Returns (tx, ty, tz, at_min, at_max, xy_limited)."""
        p = self._p
        hover = self._hover
        zsf = -_G if p.acc_decouple else az - _G
        bx, by, bz = -ax, -ay, -zsf
        n2 = bx * bx + by * by + bz * bz
        if not n2 >= _FLT_EPS:
            bx, by, bz = 0.0, 0.0, 1.0
        else:
            inv = 1.0 / math.sqrt(n2)
            bx, by, bz = bx * inv, by * inv, bz * inv
        # limitTilt(body_z, (0, 0, 1), MPC_TILTMAX_AIR). Unlike PX4 the vector is rebuilt only
        # when the limit is active: PX4's "rejection ≈ 0 → x axis" corner case would otherwise
        # redirect tiny tilts (|a_xy| < 3 mm/s²) along x.
        tilt_limited = bz < self._cos_tilt_max
        if tilt_limited:
            rn2 = bx * bx + by * by
            if rn2 < _FLT_EPS:
                rx, ry = 1.0, 0.0
            else:
                inv = 1.0 / math.sqrt(rn2)
                rx, ry = bx * inv, by * inv
            sa = self._sin_tilt_max
            bx, by, bz = sa * rx, sa * ry, self._cos_tilt_max
        thrust_ned_z = az * (hover / _G) - hover
        collective = thrust_ned_z / bz
        if collective > -p.thr_min:
            collective = -p.thr_min
        tx, ty, tz = bx * collective, by * collective, bz * collective
        at_min = tz >= -p.thr_min
        at_max = tz <= -p.thr_max
        # vertical priority with a horizontal margin
        txy = math.hypot(tx, ty)
        tmax2 = p.thr_max * p.thr_max
        alloc_h = txy if txy < p.thr_xy_marg else p.thr_xy_marg
        tz_lim = -math.sqrt(max(tmax2 - alloc_h * alloc_h, 0.0))
        if tz < tz_lim:
            tz = tz_lim
            at_max = True
        txy_max2 = tmax2 - tz * tz
        txy_max = math.sqrt(txy_max2) if txy_max2 > 0.0 else 0.0
        xy_limited = tilt_limited
        if txy > txy_max:
            scale = txy_max / txy
            tx, ty = tx * scale, ty * scale
            xy_limited = True
        return tx, ty, tz, at_min, at_max, xy_limited

    def acceleration_to_attitude(self, acc_sp_ned_mps2, yaw_sp_rad: float):
        """(q_sp_wxyz, thrust_sp_n, thrust_sp_ned_n) for an acceleration setpoint: the stage a
        model-based outer loop (DMC, NMPC) uses in place of the velocity PID. NaN → level hover."""
        ax, ay, az = vec3(acc_sp_ned_mps2)
        if not (_isfinite(ax) and _isfinite(ay) and _isfinite(az)):
            ax = ay = az = 0.0
        if not _isfinite(yaw_sp_rad):
            yaw_sp_rad = 0.0
        tx, ty, tz, _, _, _ = self._acc_to_thrust(ax, ay, az)
        k = self._max_thrust_n
        q_sp, t = thrust_to_attitude((tx, ty, tz), yaw_sp_rad)
        return q_sp, t * k, (tx * k, ty * k, tz * k)

    # -- the loop --------------------------------------------------------------------------------
    def update(self, pos_ned_m, vel_ned_mps, pos_sp_ned_m, vel_sp_ned_mps, acc_sp_ned_mps2,
               yaw_sp_rad: float, yaw_rad: float, dt_s: float, landed: bool = False,
               acc_ned_mps2=None) -> PositionControlStatus:
        """One step. Setpoint vectors may hold NaN (not controlled); ``acc_ned_mps2`` is an
        optional acceleration estimate for the D term (else the velocity is differentiated)."""
        p = self._p
        px, py, pz = vec3(pos_ned_m)
        vx, vy, vz = vel = vec3(vel_ned_mps)
        psx, psy, psz = vec3(pos_sp_ned_m)
        vsx, vsy, vsz = vec3(vel_sp_ned_mps)
        asx, asy, asz = vec3(acc_sp_ned_mps2)
        isf = _isfinite
        dt_ok = isf(dt_s) and dt_s > 0.0

        # -- input validity (PX4 PositionControl::_inputValid) --
        valid = ((isf(psx) or isf(vsx) or isf(asx)) and (isf(psy) or isf(vsy) or isf(asy))
                 and (isf(psz) or isf(vsz) or isf(asz))
                 and isf(psx) == isf(psy) and isf(vsx) == isf(vsy) and isf(asx) == isf(asy))
        if valid:
            for ps, vs, pe, ve in ((psx, vsx, px, vx), (psy, vsy, py, vy), (psz, vsz, pz, vz)):
                if (isf(ps) and not (isf(pe) and isf(ve))) or (isf(vs) and not isf(ve)):
                    valid = False
                    break
        if not valid:
            # PX4 failsafe(): stop where the velocity is known, else level with a slight descent.
            psx = psy = psz = NAN
            if isf(vx) and isf(vy):
                vsx = vsy = 0.0
                asx = asy = NAN
            else:
                vsx = vsy = NAN
                asx = asy = 0.0
            if isf(vz):
                vsz, asz = 0.0, NAN
            else:
                vsz, asz = NAN, 0.3

        # -- yaw setpoint: hold the current yaw when none is given --
        if isf(yaw_sp_rad):
            yaw_sp = yaw_sp_rad
        elif isf(yaw_rad):
            yaw_sp = yaw_rad
        elif isf(self._yaw_hold):
            yaw_sp = self._yaw_hold
        else:
            yaw_sp = 0.0
        self._yaw_hold = yaw_sp

        # -- velocity derivative for the D term --
        if acc_ned_mps2 is not None:
            vdx, vdy, vdz = vec3(acc_ned_mps2)
            if not (isf(vdx) and isf(vdy) and isf(vdz)):
                vdx, vdy, vdz = self._veld
        else:
            vdx, vdy, vdz = self._veld
            if finite3(vel):
                prev = self._vel_prev
                if prev is not None and dt_ok:
                    a = p.veld_lp_hz
                    alpha = 1.0 if a <= 0.0 else dt_s / (dt_s + 1.0 / (2.0 * math.pi * a))
                    inv_dt = 1.0 / dt_s
                    vdx += alpha * ((vx - prev[0]) * inv_dt - vdx)
                    vdy += alpha * ((vy - prev[1]) * inv_dt - vdy)
                    vdz += alpha * ((vz - prev[2]) * inv_dt - vdz)
                    if isf(vdx) and isf(vdy) and isf(vdz):
                        self._veld = (vdx, vdy, vdz)
                    else:
                        vdx, vdy, vdz = self._veld = ZERO3
                self._vel_prev = vel
            else:
                self._vel_prev = None

        # -- position P → velocity setpoint (PX4 _positionControl) --
        vpx = (psx - px) * p.xy_p
        vpy = (psy - py) * p.xy_p
        vpz = (psz - pz) * p.z_p
        if isf(vpx) and isf(vpy):
            if isf(vsx):
                vsx, vsy = vsx + vpx, vsy + vpy
            else:
                vsx, vsy = vpx, vpy
        else:
            vpx = vpy = 0.0
        if isf(vpz):
            vsz = vsz + vpz if isf(vsz) else vpz
        if isf(vsx) and isf(vsy):
            vsx, vsy = constrain_xy((vpx, vpy), (vsx - vpx, vsy - vpy), p.xy_vel_max_mps)
        if isf(vsz):
            vsz = -p.z_vel_max_up_mps if vsz < -p.z_vel_max_up_mps else (
                p.z_vel_max_dn_mps if vsz > p.z_vel_max_dn_mps else vsz)

        # -- velocity PID → acceleration setpoint (PX4 _velocityControl) --
        zlim = p.z_vel_i_lim_mps2
        iz = self._int_z = (-zlim if self._int_z < -zlim
                            else (zlim if self._int_z > zlim else self._int_z))
        ix, iy = self._int_x, self._int_y
        ex, ey, ez = vsx - vx, vsy - vy, vsz - vz
        kp, kd = p.xy_vel_p_acc, p.xy_vel_d_acc
        avx = kp * ex + ix - kd * vdx
        avy = kp * ey + iy - kd * vdy
        pz_term = p.z_vel_p_acc * ez if p.z_relay_mps2 <= 0.0 or not isf(ez) else \
            self._relay_z.output(ez, p.z_relay_mps2, p.z_relay_hyst_mps)
        avz = pz_term + iz - p.z_vel_d_acc * vdz
        if isf(avx) and isf(avy):
            if isf(asx):
                asx, asy = asx + avx, asy + avy
            else:
                asx, asy = avx, avy
        if isf(avz):
            asz = asz + avz if isf(asz) else avz
        if not (isf(asx) and isf(asy) and isf(asz)):
            # Cannot happen after the validity check except by overflow: hover level.
            valid = False
            asx = asy = asz = 0.0
        # MPC_ACC_HOR_MAX
        req_x, req_y = asx, asy
        an = math.hypot(asx, asy)
        acc_limited = an > p.acc_hor_max_mps2
        if acc_limited:
            s = p.acc_hor_max_mps2 / an
            asx, asy = asx * s, asy * s

        tx, ty, tz, at_min, at_max, xy_limited = self._acc_to_thrust(asx, asy, asz)

        # -- anti-windup and integration --
        sat_z = at_min or at_max
        sat_xy = acc_limited or xy_limited
        if landed:
            self._int_x = self._int_y = self._int_z = 0.0
        elif dt_ok:
            if not isf(ex) or (sat_xy and ex * req_x > 0.0):
                ex = 0.0
            if not isf(ey) or (sat_xy and ey * req_y > 0.0):
                ey = 0.0
            if not isf(ez) or (at_min and ez >= 0.0) or (at_max and ez <= 0.0):
                ez = 0.0
            ki = p.xy_vel_i_acc * dt_s
            ix += ki * ex
            iy += ki * ey
            iz += p.z_vel_i_acc * dt_s * ez
            lim = p.xy_vel_i_lim_mps2
            n = math.hypot(ix, iy)
            if n > lim:
                ix, iy = ix * lim / n, iy * lim / n
            iz = -zlim if iz < -zlim else (zlim if iz > zlim else iz)
            self._int_x, self._int_y, self._int_z = ix, iy, iz

        # -- thrust vector → attitude --
        k = self._max_thrust_n
        q_sp = bodyz_to_attitude((-tx, -ty, -tz), yaw_sp)
        thrust_n = math.sqrt(tx * tx + ty * ty + tz * tz) * k
        st = self._status = PositionControlStatus(
            valid, not valid, dt_ok, (vsx, vsy, vsz), (asx, asy, asz), (tx * k, ty * k, tz * k),
            thrust_n, q_sp, yaw_sp, (self._int_x, self._int_y, self._int_z), sat_xy, sat_z)
        return st
