"""Real-time pacer: the one place in the simulator that reads the wall clock for pacing."""
from __future__ import annotations

import time


class Pacer:
    """Keeps simulated time at ``speed`` × wall time; ``speed=None`` runs unpaced.

    If the simulation falls behind by more than ``max_lag_s`` of wall time (a slow autopilot,
    a stopped debugger) the anchor moves instead of racing to catch up, as real-time
    simulators do; simulated results do not depend on pacing in lockstep.
    """

    def __init__(self, speed: float | None, max_lag_s: float = 0.5):
        if speed is not None and not speed > 0:
            raise ValueError("speed must be positive")
        self.speed = speed
        self.max_lag_s = max_lag_s
        self._wall0: float | None = None
        self._sim0 = 0.0

    def reset(self) -> None:
        """Anchor afresh at the next tick (after a pause: nothing to catch up on)."""
        self._wall0 = None

    def wait_until(self, sim_time_s: float) -> None:
        if self.speed is None:
            return
        now = time.monotonic()
        if self._wall0 is None:
            self._wall0, self._sim0 = now, sim_time_s
            return
        target = self._wall0 + (sim_time_s - self._sim0) / self.speed
        if target > now:
            time.sleep(target - now)
        elif now - target > self.max_lag_s:
            self._wall0, self._sim0 = now, sim_time_s
