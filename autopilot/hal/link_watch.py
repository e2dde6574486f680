"""Is the sensor source still there? A link-loss timer on the wall clock.

In lockstep the autopilot's clock is the sensors' timestamps: when the simulator dies, simulated
time stops with it and no simulated-time timer can ever fire. So this one counts wall time, as
the GCS link timers do. A paused simulator sends no samples but proves it is alive with a
heartbeat (the backend's ``beats``): that is a pause, not a loss. Pure: the node passes the
monotonic times in.
"""
from __future__ import annotations

SENSOR_LOSS_S = 2.0   # wall time without a sample or a heartbeat that counts as a loss


class SensorLinkWatch:
    def __init__(self, timeout_s: float = SENSOR_LOSS_S):
        self.timeout_s = timeout_s
        self.lost = False
        self.lost_at_s = 0.0        # wall time the last sign of life came, when lost
        self._beats = 0
        self._beat_at_s = float("-inf")

    def check(self, now_s: float, last_sample_s: float | None, beats: int) -> float | None:
        """The silence in seconds when the source has just been lost, else None.
        ``last_sample_s``: wall time of the latest sample, None before the first one (a
        source that never came is not lost)."""
        if beats != self._beats:
            self._beats, self._beat_at_s = beats, now_s
        if last_sample_s is None or self.lost:
            return None
        last = max(last_sample_s, self._beat_at_s)
        if now_s - last < self.timeout_s:
            return None
        self.lost, self.lost_at_s = True, last
        return now_s - last

    def back(self, now_s: float) -> float:
        """A sample came again: how long the source was silent."""
        self.lost = False
        return now_s - self.lost_at_s
