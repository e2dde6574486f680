"""PX4-structured quaternion attitude control (PX4 ``AttitudeControl``).

Reduced attitude first: the shortest rotation that aligns the current body z axis with the
desired one (roll/pitch, i.e. the thrust direction) is always fully demanded; of the remaining
rotation about the desired body z axis (yaw) only the fraction MC_YAW_WEIGHT is demanded, so yaw
never costs thrust-direction authority. The error quaternion qe = q⁻¹ ⊗ q_d gives the rate
setpoint ``ω_sp = K ⊙ 2·sign(qe_w)·qe_xyz`` (K = MC_ROLL_P, MC_PITCH_P, MC_YAW_P / MC_YAW_WEIGHT,
the division compensating the weighting as PX4 does), plus the yaw-rate feed-forward about the
NED z axis expressed in body axes, each axis limited to MC_*RATE_MAX.

A pure static law: no integrator, no time. A non-finite or zero attitude is rejected (the last
valid rate setpoint is held and ``valid=False``); a non-finite attitude setpoint is replaced by
the last valid one (or by the current attitude, i.e. zero error, if there was none).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from quadsitl.paramspec import param

from ._fmath import ZERO3, quat4, quat_inv_mul, quat_mul_z, quat_normalized
from .relay import Relay

_isfinite = math.isfinite


@dataclass(frozen=True)
class AttitudeControlParams:
    roll_p: float = param("MC_ROLL_P", 6.5, 0.0, 12.0, "1/s",
                          "roll attitude gain: rad/s of rate setpoint per rad of error")
    pitch_p: float = param("MC_PITCH_P", 6.5, 0.0, 12.0, "1/s",
                           "pitch attitude gain: rad/s of rate setpoint per rad of error")
    yaw_p: float = param("MC_YAW_P", 2.8, 0.0, 5.0, "1/s",
                         "yaw attitude gain: rad/s of rate setpoint per rad of error")
    yaw_weight: float = param("MC_YAW_WEIGHT", 0.4, 0.0, 1.0, "",
                              "fraction of the yaw error demanded at once (roll/pitch first)")
    rollrate_max_degps: float = param("MC_ROLLRATE_MAX", 220.0, 0.0, 1800.0, "deg/s",
                                      "maximum roll rate setpoint")
    pitchrate_max_degps: float = param("MC_PITCHRATE_MAX", 220.0, 0.0, 1800.0, "deg/s",
                                       "maximum pitch rate setpoint")
    yawrate_max_degps: float = param("MC_YAWRATE_MAX", 200.0, 0.0, 1800.0, "deg/s",
                                     "maximum yaw rate setpoint")
    roll_relay_radps: float = param("QS_RLY_ROLL_AMP", 0.0, 0.0, 5.0, "rad/s",
                                    "relay probe (relay.py) in place of MC_ROLL_P, 0 = off")
    pitch_relay_radps: float = param("QS_RLY_PITCH_AMP", 0.0, 0.0, 5.0, "rad/s",
                                     "relay probe (relay.py) in place of MC_PITCH_P, 0 = off")
    relay_hyst_rad: float = param("QS_RLY_ATT_HYST", 0.002, 0.0, 0.2, "rad",
                                  "relay probe hysteresis on the roll/pitch error")


@dataclass(slots=True)
class AttitudeControlStatus:
    valid: bool                  # attitude and setpoint accepted as given
    rates_sp_frd_radps: tuple    # body rate setpoint
    att_err_frd_rad: tuple       # 2·qe_xyz of the yaw-weighted error (≈ rotation vector), body
    q_sp_wxyz: tuple             # the (full) attitude setpoint in use


class AttitudeControl:
    def __init__(self, params: AttitudeControlParams | None = None):
        self.params = params if params is not None else AttitudeControlParams()
        # True after a rotor failure: only the thrust direction is controlled (the reduced
        # attitude), whatever the heading does; not a parameter, the vehicle decides it.
        self.yaw_free = False
        self.reset()

    @property
    def params(self) -> AttitudeControlParams:
        return self._p

    @params.setter
    def params(self, p: AttitudeControlParams) -> None:
        self._p = p
        self._yaw_w = min(1.0, max(0.0, p.yaw_weight))
        yaw_gain = p.yaw_p / self._yaw_w if self._yaw_w > 1e-4 else p.yaw_p
        self._gain = (p.roll_p, p.pitch_p, yaw_gain)
        self._rate_lim = (math.radians(p.rollrate_max_degps), math.radians(p.pitchrate_max_degps),
                          math.radians(p.yawrate_max_degps))

    def reset(self) -> None:
        self._q_sp_hold = None
        self._relay = (Relay(), Relay())
        self._status = AttitudeControlStatus(True, ZERO3, ZERO3, (1.0, 0.0, 0.0, 0.0))

    def status(self) -> AttitudeControlStatus:
        return self._status

    def adopt(self, st: AttitudeControlStatus) -> None:
        """Take the result of an ``update`` computed elsewhere (inner_loop_kernel) as this
        object's own: a valid status with the normalised setpoint it used."""
        self._q_sp_hold = st.q_sp_wxyz
        self._status = st

    def update(self, q_wxyz, q_sp_wxyz, yawspeed_sp_radps: float = 0.0) -> AttitudeControlStatus:
        """Rate setpoint (FRD, rad/s) that turns attitude ``q_wxyz`` towards ``q_sp_wxyz``;
        ``yawspeed_sp_radps`` is a feed-forward about the NED z axis (NaN = none)."""
        q = quat_normalized(quat4(q_wxyz))
        if q is None:
            st = self._status
            st = self._status = AttitudeControlStatus(False, st.rates_sp_frd_radps, ZERO3,
                                                      st.q_sp_wxyz)
            return st
        valid = True
        qd = quat_normalized(quat4(q_sp_wxyz))
        if qd is None:
            valid = False
            qd = self._q_sp_hold if self._q_sp_hold is not None else q
        else:
            self._q_sp_hold = qd
        w, x, y, z = q
        dw, dx, dy, dz = qd
        # body z axes in NED (third columns of the rotation matrices)
        ezx, ezy, ezz = 2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)
        edx, edy, edz = (2.0 * (dx * dz + dw * dy), 2.0 * (dy * dz - dw * dx),
                         1.0 - 2.0 * (dx * dx + dy * dy))
        # shortest rotation e_z → e_z_d (PX4 Quaternion(src, dst)); both are unit vectors
        cx, cy, cz = ezy * edz - ezz * edy, ezz * edx - ezx * edz, ezx * edy - ezy * edx
        dot = ezx * edx + ezy * edy + ezz * edz
        if math.sqrt(cx * cx + cy * cy + cz * cz) < 1e-5 and dot < 0.0:
            rw, rx, ry, rz = dw, dx, dy, dz  # antiparallel: use the full setpoint
            use_full = True
        else:
            rw = dot + 1.0
            n = math.sqrt(rw * rw + cx * cx + cy * cy + cz * cz)
            rw, rx, ry, rz = rw / n, cx / n, cy / n, cz / n
            use_full = abs(rx) > 1.0 - 1e-5 or abs(ry) > 1.0 - 1e-5
            if use_full:
                rw, rx, ry, rz = dw, dx, dy, dz
        if not use_full:
            # qd_red = q_shortest ⊗ q (world-frame rotation applied to the current attitude)
            rw, rx, ry, rz = (rw * w - rx * x - ry * y - rz * z,
                              rw * x + rx * w + ry * z - rz * y,
                              rw * y - rx * z + ry * w + rz * x,
                              rw * z + rx * y - ry * x + rz * w)
        # q_mix = qd_red⁻¹ ⊗ qd : the remaining rotation about the desired body z (pure yaw)
        mw = rw * dw + rx * dx + ry * dy + rz * dz
        mz = rw * dz - rx * dy + ry * dx - rz * dw
        if mw < 0.0:
            mw, mz = -mw, -mz
        mw = 1.0 if mw > 1.0 else mw
        mz = 1.0 if mz > 1.0 else (-1.0 if mz < -1.0 else mz)
        yw = 0.0 if self.yaw_free else self._yaw_w
        cw, sz = math.cos(yw * math.acos(mw)), math.sin(yw * math.asin(mz))
        # qe = q⁻¹ ⊗ qd with qd = qd_red ⊗ (cw, 0, 0, sz), canonical
        ew, ex, ey, ez = quat_inv_mul(q, quat_mul_z((rw, rx, ry, rz), cw, sz))
        s = 2.0 if ew >= 0.0 else -2.0
        ex, ey, ez = s * ex, s * ey, s * ez
        g = self._gain
        rsx, rsy, rsz = g[0] * ex, g[1] * ey, g[2] * ez
        p = self._p
        if p.roll_relay_radps > 0.0 and _isfinite(ex):
            rsx = self._relay[0].output(ex, p.roll_relay_radps, p.relay_hyst_rad)
        if p.pitch_relay_radps > 0.0 and _isfinite(ey):
            rsy = self._relay[1].output(ey, p.pitch_relay_radps, p.relay_hyst_rad)
        if _isfinite(yawspeed_sp_radps) and not self.yaw_free:
            # NED z expressed in body axes (third row of the rotation matrix)
            rsx += 2.0 * (x * z - w * y) * yawspeed_sp_radps
            rsy += 2.0 * (y * z + w * x) * yawspeed_sp_radps
            rsz += (1.0 - 2.0 * (x * x + y * y)) * yawspeed_sp_radps
        lx, ly, lz = self._rate_lim
        rsx = -lx if rsx < -lx else (lx if rsx > lx else rsx)
        rsy = -ly if rsy < -ly else (ly if rsy > ly else rsy)
        rsz = -lz if rsz < -lz else (lz if rsz > lz else rsz)
        if not (_isfinite(rsx) and _isfinite(rsy) and _isfinite(rsz)):
            st = self._status
            st = self._status = AttitudeControlStatus(False, st.rates_sp_frd_radps, ZERO3, qd)
            return st
        st = self._status = AttitudeControlStatus(valid, (rsx, rsy, rsz), (ex, ey, ez), qd)
        return st
