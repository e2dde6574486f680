"""Gyro calibration (MAV_CMD_PREFLIGHT_CALIBRATION param1 = 1): the one long-running command.

The vehicle must stand still while the gyro is averaged for ``CAL_DURATION_S`` of its own
(simulated) time; the mean becomes the offset CAL_GYRO0_[XYZ]OFF, subtracted from every gyro
sample before the estimator and the rate loop see it (PX4's sensor calibration, same names).
Motion — a rate above ``CAL_MAX_RATE_RADPS`` or a scatter above ``CAL_MAX_STD_RADPS`` — fails
it, as PX4's "motion detected" does. Pure: samples and their times are passed in.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from quadsitl.paramspec import param

CAL_DURATION_S = 2.0
CAL_MAX_RATE_RADPS = 0.2      # any axis: the vehicle is being moved
CAL_MAX_STD_RADPS = 0.05      # per axis over the run: vibration or motion


@dataclass(frozen=True)
class GyroCalParams:
    x_off_radps: float = param("CAL_GYRO0_XOFF", 0.0, -0.5, 0.5, "rad/s",
                               "gyro X offset, subtracted from every sample")
    y_off_radps: float = param("CAL_GYRO0_YOFF", 0.0, -0.5, 0.5, "rad/s",
                               "gyro Y offset, subtracted from every sample")
    z_off_radps: float = param("CAL_GYRO0_ZOFF", 0.0, -0.5, 0.5, "rad/s",
                               "gyro Z offset, subtracted from every sample")


@dataclass(frozen=True)
class CalibrationStep:
    progress_pct: int          # 0..100
    done: bool
    failure: str = ""          # set when done and failed
    offsets_radps: tuple = ()  # set when done and succeeded


class GyroCalibration:
    """Collects raw gyro samples (offset not applied) until CAL_DURATION_S has passed."""

    def __init__(self, start_time_s: float):
        self._t0 = start_time_s
        self._n = 0
        self._sum = [0.0, 0.0, 0.0]
        self._sum_sq = [0.0, 0.0, 0.0]
        self.finished = False

    def add(self, time_s: float, gyro_frd_radps) -> CalibrationStep:
        if self.finished:
            raise RuntimeError("calibration already finished")
        g = [float(v) for v in gyro_frd_radps]
        if not all(math.isfinite(v) for v in g):
            return self._finish(failure="gyro sample not finite")
        if max(abs(v) for v in g) > CAL_MAX_RATE_RADPS:
            return self._finish(failure="motion detected, keep the vehicle still")
        self._n += 1
        for i in range(3):
            self._sum[i] += g[i]
            self._sum_sq[i] += g[i] * g[i]
        elapsed = time_s - self._t0
        if elapsed < CAL_DURATION_S:
            return CalibrationStep(int(100 * max(0.0, elapsed) / CAL_DURATION_S), False)
        mean = tuple(s / self._n for s in self._sum)
        std = [math.sqrt(max(0.0, sq / self._n - m * m)) for sq, m in zip(self._sum_sq, mean)]
        if max(std) > CAL_MAX_STD_RADPS:
            return self._finish(failure="motion detected, keep the vehicle still")
        return self._finish(offsets=mean)

    def _finish(self, failure: str = "", offsets: tuple = ()) -> CalibrationStep:
        self.finished = True
        return CalibrationStep(100, True, failure, offsets)
