"""Step-response metrics with the NMPC chapter's definitions, on sampled responses (pure numpy).

The NMPC chapter (performance characteristics of a PID/NMPC step response):

- rise time: the time taken to reach around 90–95 % of the desired setpoint — here the time from
  the step until the response first covers ``rise_frac`` (default 0.90) of the step;
- overshoot: the maximum deviation beyond the setpoint, in % of the step size (0 if none);
- settling time: the time taken to reach and stay within an acceptable range of the setpoint
  *indefinitely* — here ±``band`` (default 2 %) of the step size about the setpoint, from the step
  to the first sample after which every sample is inside; NaN if the record ends outside the
  band or has been inside for less than ``min_hold_s`` (the NMPC chapter reports "NAN" for a
  response that never settles);
- steady-state error: the deviation that remains after the response reaches its steady state,
  setpoint minus final value, the final value being the mean over the last ``tail_s`` seconds;
- ITAE: ∫ (t − t₀)·|w − y| dt from the step to the end of the record (trapezoidal rule), the
  index the NMPC chapter's genetic-algorithm tuning minimises.

``t`` and ``y`` are equal-length sequences (``t`` increasing); ``t0`` is the time of the step,
``y0`` the value before it (default: ``y`` at ``t0``), ``setpoint`` the value after it. Samples
before ``t0`` are ignored. For disturbance tests, ``recovery`` gives the peak deviation and the
time to return within the band (the band then relative to ``ref_size``, the original step).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StepMetrics:
    rise_time_s: float
    overshoot_pct: float
    settling_time_s: float       # NaN: not settled within the record
    steady_state_error: float    # setpoint − final value (signed, in y's units)
    itae: float                  # y-units·s²


def _window(t, y, t0: float):
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.shape != y.shape or t.ndim != 1 or len(t) < 2:
        raise ValueError("t and y must be 1-D sequences of equal length ≥ 2")
    i0 = int(np.searchsorted(t, t0, side="left"))
    if i0 >= len(t) - 1:
        raise ValueError(f"step time {t0} is not inside the record")
    return t[i0:], y[i0:]


def _initial(yw: np.ndarray, y0: float | None) -> float:
    return float(yw[0]) if y0 is None else float(y0)


def rise_time(t, y, setpoint: float, t0: float = 0.0, y0: float | None = None,
              rise_frac: float = 0.9) -> float:
    """Time from ``t0`` until ``y`` first covers ``rise_frac`` of the step; NaN if never."""
    tw, yw = _window(t, y, t0)
    base = _initial(yw, y0)
    step = setpoint - base
    if step == 0.0:
        return 0.0
    frac = (yw - base) / step
    hit = np.nonzero(frac >= rise_frac)[0]
    return float(tw[hit[0]] - t0) if len(hit) else math.nan


def overshoot_pct(t, y, setpoint: float, t0: float = 0.0, y0: float | None = None) -> float:
    """Largest excursion beyond the setpoint (in the step's direction), % of the step."""
    _, yw = _window(t, y, t0)
    base = _initial(yw, y0)
    step = setpoint - base
    if step == 0.0:
        return 0.0
    beyond = (yw - setpoint) / step
    return float(max(0.0, beyond.max()) * 100.0)


def settling_time(t, y, setpoint: float, t0: float = 0.0, y0: float | None = None,
                  band: float = 0.02, ref_size: float | None = None,
                  min_hold_s: float = 0.0) -> float:
    """Time from ``t0`` to the first sample after which |w − y| ≤ band·|step| for good; NaN if
    the record ends outside the band, or inside it for less than ``min_hold_s``."""
    tw, yw = _window(t, y, t0)
    base = _initial(yw, y0)
    size = abs(ref_size if ref_size is not None else setpoint - base)
    tol = band * size
    outside = np.nonzero(np.abs(yw - setpoint) > tol)[0]
    if len(outside) == 0:
        return 0.0
    last = outside[-1]
    if last == len(yw) - 1 or tw[-1] - tw[last + 1] < min_hold_s:
        return math.nan
    return float(tw[last + 1] - t0)


def steady_state_error(t, y, setpoint: float, tail_s: float = 1.0) -> float:
    """Setpoint minus the mean of ``y`` over the last ``tail_s`` seconds."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    sel = t >= t[-1] - tail_s
    return float(setpoint - y[sel].mean())


def itae(t, y, setpoint: float, t0: float = 0.0) -> float:
    """∫_{t0}^{end} (t − t0)·|setpoint − y| dt, trapezoidal."""
    tw, yw = _window(t, y, t0)
    f = (tw - t0) * np.abs(setpoint - yw)
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(tw)))


def step_metrics(t, y, setpoint: float, t0: float = 0.0, y0: float | None = None,
                 band: float = 0.02, rise_frac: float = 0.9,
                 tail_s: float = 1.0) -> StepMetrics:
    """All five metrics of one step (the record should end at the next setpoint change)."""
    return StepMetrics(rise_time(t, y, setpoint, t0, y0, rise_frac),
                       overshoot_pct(t, y, setpoint, t0, y0),
                       settling_time(t, y, setpoint, t0, y0, band),
                       steady_state_error(t, y, setpoint, tail_s),
                       itae(t, y, setpoint, t0))


@dataclass(frozen=True)
class Recovery:
    peak_deviation: float        # largest |w − y| after the disturbance
    recovery_time_s: float       # back within band·ref_size for good (NaN: never)


def recovery(t, y, setpoint: float, t0: float, ref_size: float,
             band: float = 0.02) -> Recovery:
    """Reaction to a disturbance at ``t0`` while regulating at ``setpoint``."""
    tw, yw = _window(t, y, t0)
    return Recovery(float(np.abs(setpoint - yw).max()),
                    settling_time(t, y, setpoint, t0, y0=setpoint, band=band,
                                  ref_size=ref_size))
