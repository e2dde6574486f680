"""Pure computations on recorded flights: tracking error, lag, recovery from a disturbance.

Inputs are numpy arrays (times in simulated s, positions in local NED m, angles in rad) cut out
of a ``FlightData`` by ``window``; nothing here reads a file or a socket.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gcs_scripts.flight_metrics import distance_to_polyline
from quadsitl.step_metrics import settling_time, step_metrics

AXES = ("N", "E", "D")


def window(series, t0_s: float, t1_s: float):
    """(t, v) of a flight_data.Series between t0_s and t1_s (inclusive)."""
    sel = (series.t_s >= t0_s) & (series.t_s <= t1_s)
    return series.t_s[sel], series.v[sel]


def wrap_pi(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class Tracking:
    """Errors of one position record (the EKF's or the ground truth) against a reference."""
    rms_ned_m: tuple              # per axis, position − reference
    max_ned_m: tuple
    rms_3d_m: float
    max_3d_m: float
    overshoot_pct: tuple          # N, E: beyond the reference's extremes, % of its amplitude
    rms_pct_of_amplitude: tuple   # N, E: RMS error in % of the reference's amplitude
    cross_track_rms_m: float      # distance to the planned curve, whatever the timing
    cross_track_max_m: float


def tracking(pos_ned_m, ref_ned_m, plan_ned_m=None) -> Tracking:
    """``pos_ned_m`` and ``ref_ned_m`` (n, 3) at the same instants; ``plan_ned_m`` the planned
    curve densely sampled (default: the reference itself) for the cross-track distance."""
    truth_ned_m = pos_ned_m
    err = truth_ned_m - ref_ned_m
    rms = np.sqrt(np.mean(err ** 2, axis=0))
    mx = np.abs(err).max(axis=0)
    e3 = np.linalg.norm(err, axis=1)
    over, pct = [], []
    for k in range(2):
        r, y = ref_ned_m[:, k], truth_ned_m[:, k]
        amp = 0.5 * (r.max() - r.min())
        if amp < 1e-6:
            over.append(math.nan)
            pct.append(math.nan)
            continue
        beyond = max(0.0, y.max() - r.max(), r.min() - y.min())
        over.append(100.0 * beyond / amp)
        pct.append(100.0 * rms[k] / amp)
    plan = ref_ned_m if plan_ned_m is None else plan_ned_m
    ct = distance_to_polyline(truth_ned_m, plan)
    return Tracking(tuple(rms), tuple(mx), float(np.sqrt(np.mean(e3 ** 2))), float(e3.max()),
                    tuple(over), tuple(pct), float(np.sqrt(np.mean(ct ** 2))), float(ct.max()))


def rms_ned(a_ned_m, b_ned_m) -> tuple:
    """Per-axis RMS of a − b (NaN rows ignored): e.g. the EKF's error against the truth."""
    return tuple(float(v) for v in np.sqrt(np.nanmean((a_ned_m - b_ned_m) ** 2, axis=0)))


REF_GRID_S = 0.002   # the reference sampled this densely once, interpolated for every lag


def lag_s(t_s, y, ref_fn, max_lag_s: float = 3.0, step_s: float = 0.01) -> float:
    """The delay d ≥ −0.5 s that best explains y(t) ≈ ref(t − d) (least squares over a grid;
    ``ref_fn(t_s) → (n, k)``): how far the response trails the reference in time.

    The reference is evaluated once on a 2 ms grid covering every shifted time and linearly
    interpolated per lag: evaluating it at the 351 shifts of every sample took most of the
    experiments' analysis (a path's position moves ≈ a·h²/8 ≈ 1 µm off its chord at 2 ms)."""
    t_s = np.asarray(t_s, dtype=float)
    y = np.asarray(y, dtype=float).reshape(len(t_s), -1)
    lags = np.arange(-0.5, max_lag_s + step_s, step_s)
    grid = np.arange(t_s.min() - lags[-1] - REF_GRID_S, t_s.max() - lags[0] + 2 * REF_GRID_S,
                     REF_GRID_S)
    ref = np.asarray(ref_fn(grid), dtype=float).reshape(len(grid), -1)
    cost = []
    for d in lags:
        shifted = t_s - d
        r = np.column_stack([np.interp(shifted, grid, ref[:, k]) for k in range(ref.shape[1])])
        cost.append(np.mean((y - r) ** 2))
    return float(lags[int(np.argmin(cost))])


@dataclass(frozen=True)
class KickRecovery:
    peak_angle_deg: tuple         # roll, pitch, yaw: largest |error| after the release
    level_time_s: float           # every angle back within ±tol_deg of its setpoint for good
    pos_peak_m: float             # largest distance from the hold point after the release
    pos_recovery_s: float         # back within pos_tol_m of the hold point for good
    alt_dev_m: float              # largest |altitude error| after the release


def kick_recovery(t_s, rpy_rad, pos_ned_m, rpy_sp_rad, hold_ned_m, t0_s: float,
                  tol_deg: float = 2.0, pos_tol_m: float = 0.2) -> KickRecovery:
    """Recovery from the release at ``t0_s`` of an attitude disturbance: ``rpy_rad`` the true
    attitude, ``pos_ned_m`` the position the controller holds (the EKF's: the truth is off
    it by the estimator's error, which no controller can see)."""
    err_deg = np.degrees(np.abs(wrap_pi(rpy_rad - np.asarray(rpy_sp_rad))))
    worst = err_deg.max(axis=1)
    level = settling_time(t_s, worst, 0.0, t0=t0_s, y0=0.0, band=1.0, ref_size=tol_deg)
    d = np.linalg.norm(pos_ned_m - np.asarray(hold_ned_m), axis=1)
    back = settling_time(t_s, d, 0.0, t0=t0_s, y0=0.0, band=1.0, ref_size=pos_tol_m)
    return KickRecovery(tuple(err_deg.max(axis=0)), level, float(d.max()), back,
                        float(np.abs(pos_ned_m[:, 2] - hold_ned_m[2]).max()))


def step_3axis(t_s, pos_ned_m, start_ned_m, target_ned_m, t0_s: float):
    """step_metrics per axis (N, E, up) for a simultaneous position step."""
    out = {}
    for k, name in enumerate(("N", "E", "up")):
        s = -1.0 if k == 2 else 1.0
        out[name] = step_metrics(t_s, s * pos_ned_m[:, k], s * target_ned_m[k], t0=t0_s,
                                 y0=s * start_ned_m[k])
    return out


def finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)
