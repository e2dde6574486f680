"""Numbers from a FlightData: step responses, tracking error, estimator error — pure numpy.

Steps: per axis of the position setpoint, a *move* is a change between two holds (the setpoint
constant for at least ``min_hold_s``) of at least ``min_step_m``; an instantaneous jump is the
textbook step, a ramp between holds (a mission leg) is measured the same way from the moment
the setpoint starts moving. The metrics are the NMPC chapter's (quadsitl.step_metrics), computed on
the ground truth where the log has it (what the vehicle really did), else on the estimate.

Tracking: cross-track distance from the planned path — the polyline through the mission
items' places in order — while the vehicle flies MISSION: 3-D and horizontal, RMS and max.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from quadsitl.step_metrics import step_metrics

from .flight_data import FlightData

AXES = ("north", "east", "down")
MISSION_MODE = "MISSION"


@dataclass(frozen=True)
class StepResult:
    axis: str
    t0_s: float
    from_m: float
    to_m: float
    rise_time_s: float
    overshoot_pct: float
    settling_time_s: float
    steady_state_error_m: float
    itae: float


def _holds(sp: np.ndarray, t_s: np.ndarray, min_hold_s: float, eps: float):
    """[(first, last)] index ranges where ``sp`` stays within ``eps`` for ≥ ``min_hold_s``."""
    out = []
    n = len(sp)
    i = 0
    while i < n:
        if not math.isfinite(sp[i]):
            i += 1
            continue
        j = i
        while j + 1 < n and math.isfinite(sp[j + 1]) and abs(sp[j + 1] - sp[i]) <= eps:
            j += 1
        if t_s[j] - t_s[i] >= min_hold_s:
            out.append((i, j))
        i = j + 1
    return out


def find_steps(fd: FlightData, min_step_m: float = 0.5, min_hold_s: float = 0.5,
               eps_m: float = 1e-3, max_transition_s: float = 0.25) -> list[StepResult]:
    """Setpoint steps: a hold, a jump of ≥ ``min_step_m`` within ``max_transition_s``, and a
    hold again. A setpoint that travels between its holds (a mission's trajectory, a takeoff
    ramp) is no step: its "response" would be the whole manoeuvre."""
    sp = fd.pos_sp_ned_m
    if len(sp) < 3:
        return []
    response = fd.truth_pos_ned_m if fd.has_truth else fd.pos_ned_m
    y_all = response.at(sp.t_s)
    out = []
    for k, axis in enumerate(AXES):
        holds = _holds(sp.v[:, k], sp.t_s, min_hold_s, eps_m)
        for (_, b1), (a2, b2) in zip(holds, holds[1:]):
            start, target = sp.v[b1, k], sp.v[a2, k]
            if abs(target - start) < min_step_m or sp.t_s[a2] - sp.t_s[b1] > max_transition_s:
                continue
            i0 = b1 + 1                       # the first sample the setpoint has moved
            t = sp.t_s[i0:b2 + 1]
            y = y_all[i0:b2 + 1, k]
            ok = np.isfinite(y)
            if ok.sum() < 3:
                continue
            t, y = t[ok], y[ok]
            y0 = float(y_all[b1, k]) if math.isfinite(y_all[b1, k]) else float(y[0])
            m = step_metrics(t, y, float(target), t0=float(t[0]), y0=y0)
            out.append(StepResult(axis, float(t[0]), float(start), float(target),
                                  m.rise_time_s, m.overshoot_pct, m.settling_time_s,
                                  m.steady_state_error, m.itae))
    out.sort(key=lambda s: s.t0_s)
    return out


def distance_to_polyline(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Shortest distance from each of ``points`` (n, d) to the polyline ``path`` (m, d)."""
    if len(path) == 1:
        return np.linalg.norm(points - path[0], axis=1)
    best = np.full(len(points), np.inf)
    for a, b in zip(path[:-1], path[1:]):
        ab = b - a
        denom = float(ab @ ab)
        if denom == 0.0:
            d = np.linalg.norm(points - a, axis=1)
        else:
            s = np.clip((points - a) @ ab / denom, 0.0, 1.0)
            d = np.linalg.norm(points - (a + s[:, None] * ab), axis=1)
        best = np.minimum(best, d)
    return best


def tracking_error(fd: FlightData) -> dict | None:
    """RMS and max cross-track distance from the planned path while in MISSION mode."""
    if not fd.plan_ned_m:
        return None
    pos = fd.truth_pos_ned_m if fd.has_truth else fd.pos_ned_m
    if not len(pos):
        return None
    in_mission = fd.mode_at(pos.t_s) == MISSION_MODE
    p = pos.v[in_mission & np.all(np.isfinite(pos.v), axis=1)]
    if not len(p):
        return None
    path = np.asarray(fd.plan_ned_m, dtype=float)
    d3 = distance_to_polyline(p, path)
    dh = distance_to_polyline(p[:, :2], path[:, :2])
    return {"samples": int(len(p)), "plan_points": int(len(path)),
            "source": "truth" if fd.has_truth else "estimate",
            "rms_cross_track_m": float(np.sqrt(np.mean(d3 ** 2))),
            "max_cross_track_m": float(d3.max()),
            "rms_horizontal_m": float(np.sqrt(np.mean(dh ** 2))),
            "max_horizontal_m": float(dh.max())}


def wrap_pi(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def estimator_error(fd: FlightData) -> dict | None:
    """Estimate minus ground truth (position m, attitude deg) at the estimator's times."""
    if not fd.has_truth or not len(fd.pos_ned_m):
        return None
    t = fd.pos_ned_m.t_s
    dp = fd.pos_ned_m.v - fd.truth_pos_ned_m.at(t)
    da = np.degrees(wrap_pi(fd.rpy_rad.v - fd.truth_rpy_rad.at(t)))
    ok = np.all(np.isfinite(dp), axis=1) & np.all(np.isfinite(da), axis=1)
    if not ok.any():
        return None
    dp, da = dp[ok], da[ok]
    return {"samples": int(ok.sum()),
            "pos_rms_ned_m": np.sqrt(np.mean(dp ** 2, axis=0)).tolist(),
            "pos_max_ned_m": np.abs(dp).max(axis=0).tolist(),
            "att_rms_rpy_deg": np.sqrt(np.mean(da ** 2, axis=0)).tolist(),
            "att_max_rpy_deg": np.abs(da).max(axis=0).tolist()}


def _time_per_value(changes: list[tuple[float, str]], end_s: float) -> dict[str, float]:
    """Seconds spent with each value of a (t_s, value)-at-changes list, up to ``end_s``."""
    out: dict[str, float] = {}
    for (t0, v), t1 in zip(changes, [t for t, _ in changes[1:]] + [end_s]):
        out[v] = out.get(v, 0.0) + max(0.0, t1 - t0)
    return out


def summary(fd: FlightData) -> dict:
    steps = find_steps(fd)
    return {"source": fd.source, "name": fd.name, "truncated": fd.truncated,
            "duration_s": fd.duration_s,
            "response_source": "truth" if fd.has_truth else "estimate",
            "topics": dict(sorted(fd.topic_counts.items())),
            "steps": [asdict(s) for s in steps],
            "tracking": tracking_error(fd),
            "estimator_error": estimator_error(fd),
            "modes": [{"t_s": t, "mode": m} for t, m in fd.modes],
            "controllers": list(dict.fromkeys(c for _, c in fd.controllers)),
            "controller_time_s": _time_per_value(fd.controllers, fd.duration_end_s),
            "timeline": [{"t_s": e.t_s, "kind": e.kind, "text": e.text} for e in fd.timeline]}


def json_safe(obj):
    """NaN/inf → None, recursively (JSON has neither; settling time is NaN when unsettled)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj
