"""Block averaging of a fast sensor stream before fusion.

Fusing the mean of N samples stamped at their mean time carries the same information as
fusing the N samples (white noise, variance / N) for a fraction of the cost, and the mean time
keeps the average unbiased while the vehicle moves at a steady rate.
"""
from __future__ import annotations

import numpy as np


class WindowAverager:
    """Accumulates samples and emits (mean_time_s, mean_value, count) once per window."""

    def __init__(self, window_s: float, size: int):
        self._window_s = window_s
        self._sum = np.zeros(size)
        self._time_sum = 0.0
        self._count = 0
        self._t_first = 0.0
        self._t_last = 0.0

    def reset(self) -> None:
        self._sum[:] = 0.0
        self._time_sum = 0.0
        self._count = 0

    def add(self, time_s: float, value) -> list[tuple[float, np.ndarray, int]]:
        """Add one sample; returns the averages completed by it (zero, one, or two when a gap
        in the stream closes an unfinished window first)."""
        done = []
        if self._count and time_s - self._t_last > self._window_s:
            done.append(self._emit())
        if self._count == 0:
            self._t_first = time_s
        self._sum += value
        self._time_sum += time_s
        self._count += 1
        # A window of n samples at period T spans (n − 1)·T between stamps but stands for n·T
        # of data, so count the newest sample's own period in.
        period = time_s - self._t_last if self._count > 1 else 0.0
        self._t_last = time_s
        if time_s - self._t_first + period >= self._window_s - 1e-9:
            done.append(self._emit())
        return done

    def _emit(self) -> tuple[float, np.ndarray, int]:
        n = self._count
        out = (self._time_sum / n, self._sum / n, n)
        self.reset()
        return out
