"""Performance indices of one response (the NMPC chapter's two cost functions) and improvements.

- ``itae``: ∫ (t − t0)·|r − y| dt over [t0, t0 + window] (quadsitl.step_metrics.itae, the NMPC
  chapter's definition); the regulated value r is what the signal held before the step.
- ``lsq`` (least squares): ∫ (r − y)² dt over the same window, trapezoidal.

``improvement_pct(before, after)`` is the NMPC chapter's "Improvement" column:
(before − after)/before in %, positive when ``after`` is smaller (better).
"""
from __future__ import annotations

import math

import numpy as np

from quadsitl.step_metrics import itae as _itae

COSTS = ("itae", "lsq")


def window(t, y, t0: float, window_s: float):
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    sel = (t >= t0) & (t <= t0 + window_s + 1e-9)
    if sel.sum() < 2:
        raise ValueError(f"fewer than two samples in [{t0}, {t0 + window_s}]")
    if t[sel][-1] < t0 + 0.9 * window_s:
        raise ValueError(f"the record ends at {t[sel][-1]:.3f} s, before {t0 + window_s:.3f} s")
    return t[sel], y[sel]


def lsq(t, y, setpoint: float) -> float:
    t = np.asarray(t, dtype=float)
    f = (np.asarray(y, dtype=float) - setpoint) ** 2
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t)))


def response_cost(t, y, setpoint: float, t0: float, window_s: float, kind: str = "itae") -> float:
    tw, yw = window(t, y, t0, window_s)
    if kind == "itae":
        return _itae(tw, yw, setpoint, t0)
    if kind == "lsq":
        return lsq(tw, yw, setpoint)
    raise ValueError(f"unknown cost {kind!r} (one of {', '.join(COSTS)})")


def improvement_pct(before: float, after: float) -> float:
    if not (math.isfinite(before) and math.isfinite(after)) or before == 0:
        return math.nan
    return 100.0 * (before - after) / before
