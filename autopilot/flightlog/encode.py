"""Messages of the flight-log topics (quadsitl.flightlog.topics) from the autopilot's own
objects — pure.

These run in the recorder's writer thread, not in the control loop, so they take the objects as
the node has them (EstimatorOutput, TrajectorySetpoint, CascadeStatus, … — created afresh every
tick, never mutated afterwards) and convert them here.

Cost matters even here (the writer thread shares the interpreter with the control loop): the
per-tick topics are written by one %-format of a fixed template (``NumTemplate``), %.7g per
float, about 3× cheaper than the json module, whose shortest-repr floats are 17 digits long.
Anything the fast path does not know falls back to the json module (``generic_json``).
"""
from __future__ import annotations

import base64
import json
import math
import struct
from enum import Enum

import numpy as np

from quadsitl.flightlog import topics
from quadsitl.flightlog.frames import Frame
from quadsitl.rotation import euler_rpy

_B64 = base64.b64encode
_BOOL = ("false", "true")


# ---- generic (slow, complete) ---------------------------------------------------------------
def _default(o):
    """JSON for what the json module does not know: dataclasses (their fields), numpy, enums."""
    fields = getattr(type(o), "__dataclass_fields__", None)
    if fields is not None:
        return {k: getattr(o, k) for k in fields}
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Enum):
        return o.name
    raise TypeError(f"cannot log a {type(o).__name__}")


_encode = json.JSONEncoder(separators=(",", ":"), check_circular=False,
                           default=_default).encode


def _null_non_finite(s: str) -> str:
    # JSON has neither NaN nor infinities; our templates' keys never contain these words.
    # Nearly every message is all finite: four scans instead of seven copies.
    if "nan" not in s and "inf" not in s and "NaN" not in s and "Infinity" not in s:
        return s
    return (s.replace("-Infinity", "null").replace("Infinity", "null").replace("NaN", "null")
            .replace("-inf", "null").replace("inf", "null").replace("-nan", "null")
            .replace("nan", "null"))


def generic_json(payload) -> bytes:
    """JSON bytes of anything (dataclasses included); NaN/inf → null. Numbers only: the
    replacement works on the encoded text."""
    return _null_non_finite(_encode(payload)).encode()


def text_json(payload: dict) -> bytes:
    """JSON bytes for payloads with free text (events): values cleaned before encoding."""
    return _encode({k: _finite_or_none(v) for k, v in payload.items()}).encode()


def _finite_or_none(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, (tuple, list)):
        return [_finite_or_none(x) for x in v]
    return v


# ---- templates (fast) -----------------------------------------------------------------------
class NumTemplate:
    """A JSON object of fixed shape rendered by one %-format of a flat tuple of values.

    ``spec``: (key, kind) pairs; kind 0 (one number), n ≥ 1 (an array of n numbers), "bool"
    (the value "true"/"false"), "str" (a value made by ``_q``), a %-format for one number
    (e.g. "%.6f"), or a nested spec (a sub-object). Values come flat, in spec order.
    """

    def __init__(self, spec):
        self.fmt = self._build(spec)
        self.size = self.fmt.count("%")

    def _build(self, spec) -> str:
        parts = []
        for key, kind in spec:
            if "inf" in key or "nan" in key:
                raise ValueError(f"template key {key!r} would be mangled by the NaN cleanup")
            if isinstance(kind, list):
                parts.append(f'"{key}":{self._build(kind)}')
            elif kind == "bool" or kind == "str":
                parts.append(f'"{key}":%s')
            elif isinstance(kind, str):
                parts.append(f'"{key}":{kind}')
            elif kind == 0:
                parts.append(f'"{key}":%.7g')
            else:
                parts.append(f'"{key}":[' + ",".join(["%.7g"] * kind) + "]")
        return "{" + ",".join(parts) + "}"

    def render(self, values: tuple) -> bytes:
        return _null_non_finite(self.fmt % values).encode()


_quoted: dict[str, str] = {}


def _q(s: str) -> str:
    """A string as a JSON string literal, memoised (mode and controller names repeat)."""
    r = _quoted.get(s)
    if r is None:
        # Escaped so that the NaN cleanup of the rendered template cannot touch the text.
        r = json.dumps(s).replace("nan", "\\u006ean").replace("inf", "\\u0069nf")
        if len(_quoted) < 1000:
            _quoted[s] = r
    return r


def _f(x) -> float:
    return math.nan if x is None else x


# ---- /mavlink/<link>/<dir> --------------------------------------------------------------------
def mavlink_frame(f: Frame) -> bytes:
    # Every value is an int or an ASCII identifier: formatting beats the json module 3×.
    return (f'{{"msgid":{f.msgid},"name":"{f.name}","sysid":{f.sysid},"compid":{f.compid},'
            f'"seq":{f.seq},"raw_b64":"{_B64(f.raw).decode()}"}}').encode()


# ---- /estimator/state -----------------------------------------------------------------------
ESTIMATOR_TEMPLATE = NumTemplate([
    ("t_s", "%.6f"), ("pos_ned_m", 3), ("vel_ned_mps", 3), ("q_wxyz", 4), ("rpy_rad", 3),
    ("rates_frd_radps", 3), ("gyro_bias_frd_radps", 3), ("accel_bias_frd_mps2", 3),
    ("baro_bias_m", 0), ("cov_diag", 16), ("att_std_ned_rad", 3), ("vel_std_ned_mps", 3),
    ("pos_std_ned_m", 3), ("aligned", "bool"), ("gps_aided", "bool"), ("converged", "bool")])


def estimator_state(t_s: float, out) -> bytes:
    """/estimator/state from an estimator.EstimatorOutput."""
    d = np.asarray(out.covariance_diag, dtype=float)
    std = np.sqrt(np.maximum(d[:9], 0.0)).tolist()   # attitude, velocity, position 1σ
    q = out.q_wxyz.tolist()
    flags = out.flags
    return ESTIMATOR_TEMPLATE.render((
        t_s, *out.pos_ned_m.tolist(), *out.vel_ned_mps.tolist(), *q, *euler_rpy(*q),
        *out.rates_frd_radps.tolist(), *out.gyro_bias_frd_radps.tolist(),
        *out.accel_bias_frd_mps2.tolist(), float(out.baro_bias_m), *d.tolist(), *std,
        _BOOL[bool(flags.aligned)], _BOOL[bool(flags.gps_aided)], _BOOL[bool(flags.converged)]))


def estimator_pose(out) -> tuple[list, list]:
    """(pos_ned_m, q_wxyz) as floats, for the 3D panel's topics."""
    return out.pos_ned_m.tolist(), out.q_wxyz.tolist()


# ---- /control/cascade -----------------------------------------------------------------------
CASCADE_TEMPLATE = NumTemplate([
    ("t_s", "%.6f"), ("mode", "str"), ("armed", "bool"), ("landed", "bool"),
    ("controller", "str"), ("branch", "str"), ("solve_s", "%.6g"), ("cycle_s", "%.6g"),
    ("pos_ran", "bool"),
    ("trajectory", [("pos_ned_m", 3), ("vel_ned_mps", 3), ("acc_ned_mps2", 3),
                    ("yaw_rad", 0), ("yaw_rate_radps", 0)]),
    ("rpy_sp_rad", 3),
    ("position", [("vel_sp_ned_mps", 3), ("acc_sp_ned_mps2", 3), ("thrust_sp_ned_n", 3),
                  ("thrust_sp_n", 0), ("q_sp_wxyz", 4), ("yaw_sp_rad", 0),
                  ("vel_int_ned_mps2", 3), ("sat_xy", "bool"), ("sat_z", "bool"),
                  ("valid", "bool"), ("failsafe", "bool")]),
    ("attitude", [("rates_sp_frd_radps", 3), ("att_err_frd_rad", 3)]),
    ("rate", [("ang_acc_sp_frd_radps2", 3), ("rate_err_frd_radps", 3),
              ("rate_int_frd_radps2", 3)]),
    ("torque_sp_frd_nm", 3),
    ("mixer", [("rotor_thrust_n", 4), ("thrust_n", 0), ("torque_frd_nm", 3)]),
    ("motor_cmd", 4)])


def cascade(t_s: float, tick) -> bytes:
    """/control/cascade from a recorder tick (TrajectorySetpoint + CascadeStatus + the rest);
    a status of another shape (a new controller) is logged generically instead."""
    try:
        return _cascade_fast(t_s, tick)
    except (AttributeError, TypeError, ValueError):
        return generic_json(_cascade_generic(t_s, tick))


def _cascade_fast(t_s: float, tick) -> bytes:
    sp, st = tick.setpoint, tick.cascade
    p, a, r, m = st.position, st.attitude, st.rate, st.mixer
    q_sp = p.q_sp_wxyz
    return CASCADE_TEMPLATE.render((
        t_s, _q(_mode_name(tick.mode)), _BOOL[bool(tick.armed)], _BOOL[bool(tick.landed)],
        _q(tick.controller), _q(tick.branch), _f(tick.solve_s), _f(tick.cycle_s),
        _BOOL[bool(st.pos_ran)],
        *sp.pos_ned_m, *sp.vel_ned_mps, *sp.acc_ned_mps2, sp.yaw_rad, sp.yaw_rate_radps,
        *euler_rpy(*q_sp),
        *p.vel_sp_ned_mps, *p.acc_sp_ned_mps2, *p.thrust_sp_ned_n, p.thrust_sp_n, *q_sp,
        p.yaw_sp_rad, *p.vel_int_ned_mps2, _BOOL[bool(p.sat_xy)], _BOOL[bool(p.sat_z)],
        _BOOL[bool(p.valid)], _BOOL[bool(p.failsafe)],
        *a.rates_sp_frd_radps, *a.att_err_frd_rad,
        *r.ang_acc_sp_frd_radps2, *r.rate_err_frd_radps, *r.rate_int_frd_radps2,
        *st.torque_sp_frd_nm, *m.rotor_thrust_n, m.thrust_n, *m.torque_frd_nm,
        *tick.motor_cmd))


def _cascade_generic(t_s: float, tick) -> dict:
    return {"t_s": t_s, "mode": _mode_name(tick.mode), "armed": bool(tick.armed),
            "landed": bool(tick.landed), "controller": tick.controller, "branch": tick.branch,
            "solve_s": tick.solve_s, "cycle_s": tick.cycle_s, "trajectory": tick.setpoint,
            "cascade": tick.cascade, "motor_cmd": tick.motor_cmd}


def _mode_name(mode) -> str:
    return mode.name if isinstance(mode, Enum) else str(mode)


# ---- /truth/state ---------------------------------------------------------------------------
# HIL_STATE_QUATERNION (id 115) payload, MAVLink wire order: time_usec, attitude_quaternion[4],
# rollspeed, pitchspeed, yawspeed, lat, lon, alt, vx, vy, vz, ind/true airspeed, x/y/zacc.
HIL_STATE_QUATERNION_ID = 115
_HSQ = struct.Struct("<Q4f3f3i3h2H3h")
TRUTH_TEMPLATE = NumTemplate([
    ("t_s", "%.6f"), ("pos_ned_m", 3), ("vel_ned_mps", 3), ("q_wxyz", 4), ("rpy_rad", 3),
    ("rates_frd_radps", 3), ("lat_deg", "%.10g"), ("lon_deg", "%.10g"), ("alt_m", "%.7g")])
_NAN3 = (math.nan, math.nan, math.nan)


def truth_from_frame(raw: bytes, ltp) -> tuple[bytes, tuple | None, tuple]:
    """(/truth/state message, pos_ned_m or None, q_wxyz) from a raw HIL_STATE_QUATERNION frame
    (header-parsed, no CRC check: it came over loopback from our simulator); ``ltp`` a
    geodesy.LocalTangentPlane, or None while the EKF origin is unknown."""
    if raw[0] == 0xFD:
        payload = raw[10:10 + raw[1]]
    else:
        payload = raw[6:6 + raw[1]]
    payload = payload.ljust(_HSQ.size, b"\0")  # MAVLink 2 drops trailing zero bytes
    (t_us, qw, qx, qy, qz, p, q, r, lat, lon, alt, vx, vy, vz,
     *_rest) = _HSQ.unpack_from(payload)
    lat_deg, lon_deg, alt_m = lat * 1e-7, lon * 1e-7, alt * 1e-3
    pos = tuple(ltp.ned_from_geodetic(lat_deg, lon_deg, alt_m)) if ltp is not None else None
    quat = (qw, qx, qy, qz)
    msg = TRUTH_TEMPLATE.render((t_us * 1e-6, *(pos or _NAN3), vx * 0.01, vy * 0.01, vz * 0.01,
                                 *quat, *euler_rpy(*quat), p, q, r, lat_deg, lon_deg, alt_m))
    return msg, pos, quat


# ---- /mission/plan --------------------------------------------------------------------------
def mission_plan(items, points_ned_m) -> bytes:
    """/mission/plan from quadsitl.mission_item.MissionItem objects and their NED places."""
    out = []
    for i, it in enumerate(items):
        p = points_ned_m[i] if points_ned_m is not None and i < len(points_ned_m) else None
        out.append({"seq": it.seq, "command": it.command, "frame": it.frame, "x": it.x,
                    "y": it.y, "z": it.z, "param1": it.param1, "param2": it.param2,
                    "param3": it.param3, "param4": it.param4,
                    "pos_ned_m": list(p) if p is not None else None})
    return text_json({"items": out})


# ---- Foxglove 3D panel ------------------------------------------------------------------------
_TF_FMT = ('{"parent_frame_id":"%s","child_frame_id":"%s","timestamp":{"sec":%d,"nsec":%d},'
           '"translation":{"x":%.7g,"y":%.7g,"z":%.7g},'
           '"rotation":{"x":%.7g,"y":%.7g,"z":%.7g,"w":%.7g}}')
_POSE_FMT = ('{"frame_id":"%s","timestamp":{"sec":%d,"nsec":%d},'
             '"pose":{"position":{"x":%.7g,"y":%.7g,"z":%.7g},'
             '"orientation":{"x":%.7g,"y":%.7g,"z":%.7g,"w":%.7g}}}')
# map (ENU, z up: what the 3D panel draws upright) → ned: the rotation taking NED axes onto
# ENU (x_enu = e, y_enu = n, z_enu = −d), 180° about (1, 1, 0)/√2: q = (0, √½, √½, 0).
_NED_IN_ENU_WXYZ = (0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0)


_TF_MAP_FMT = _TF_FMT.replace("%.7g", "%.17g")  # the fixed rotation exactly


def _transform(t_ns: int, parent: str, child: str, pos, q_wxyz, fmt: str = _TF_FMT) -> str:
    return fmt % (parent, child, t_ns // 1_000_000_000, t_ns % 1_000_000_000,
                  pos[0], pos[1], pos[2], q_wxyz[1], q_wxyz[2], q_wxyz[3], q_wxyz[0])


def transforms(t_ns: int, child: str, pos_ned_m, q_wxyz, with_map: bool) -> bytes:
    """/tf (foxglove.FrameTransforms): [map → ned,] ned → ``child``."""
    tfs = [_transform(t_ns, topics.FRAME_NED, child, pos_ned_m, q_wxyz)]
    if with_map:
        tfs.insert(0, _transform(t_ns, topics.FRAME_MAP, topics.FRAME_NED, (0.0, 0.0, 0.0),
                                 _NED_IN_ENU_WXYZ, _TF_MAP_FMT))
    return _null_non_finite('{"transforms":[' + ",".join(tfs) + "]}").encode()


def pose_in_frame(t_ns: int, pos_ned_m, q_wxyz) -> bytes:
    """foxglove.PoseInFrame in frame "ned"."""
    return _null_non_finite(_POSE_FMT % (
        topics.FRAME_NED, t_ns // 1_000_000_000, t_ns % 1_000_000_000,
        pos_ned_m[0], pos_ned_m[1], pos_ned_m[2],
        q_wxyz[1], q_wxyz[2], q_wxyz[3], q_wxyz[0])).encode()


def setpoint_pose(t_ns: int, setpoint) -> bytes | None:
    """foxglove.PoseInFrame of a TrajectorySetpoint's position and heading (yaw about NED's
    down axis), or None while a position axis is free (NaN: there is no point to draw)."""
    pos = getattr(setpoint, "pos_ned_m", None)
    if pos is None or len(pos) != 3 or not all(math.isfinite(x) for x in pos):
        return None
    try:
        yaw = float(getattr(setpoint, "yaw_rad", math.nan))
    except (TypeError, ValueError):
        yaw = math.nan
    half = 0.5 * yaw if math.isfinite(yaw) else 0.0   # a free heading: drawn facing north
    return pose_in_frame(t_ns, pos, (math.cos(half), 0.0, 0.0, math.sin(half)))


def path_poses(t_ns: int, points_ned_m) -> bytes:
    """foxglove.PosesInFrame: the points (None ones skipped) with identity orientation."""
    ident = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    return text_json({"timestamp": {"sec": t_ns // 1_000_000_000,
                                    "nsec": t_ns % 1_000_000_000},
                      "frame_id": topics.FRAME_NED,
                      "poses": [{"position": {"x": p[0], "y": p[1], "z": p[2]},
                                 "orientation": ident}
                                for p in points_ned_m if p is not None]})
