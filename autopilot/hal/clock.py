"""The autopilot clock from a sensor source's timestamps, whatever their origin.

A HIL simulator may stamp its samples from 0, from its own boot, from the Unix epoch
(≈ 1.8e15 µs) or anything else a u64 holds; a restarted one starts again somewhere else. Inside
the autopilot time is µs since boot: ``boot_relative`` sources are anchored so that the first
sample seen is 0 (MAVLink's uint32 ``time_boot_ms`` then lasts 49 days, not 0 s). Otherwise the
source's own time is kept (offset 0), as the HIL backend's unit tests pin it.

Either way the clock never runs backwards by more than a network reordering: a step back of
more than ``restart_backstep_us`` is a new source (``KIND_RESTART``: the node restarts its
flight stack), a step forward of more than ``forward_jump_us`` a source clock that jumped
(``KIND_CLOCK_JUMP``: said, the flight goes on). Both re-anchor the source one ``gap_us``
after the last sample, so the estimator and every timer see time continue.
"""
from __future__ import annotations

from typing import NamedTuple

from autopilot.hal import SensorRestart

RESTART_BACKSTEP_US = 1_000_000   # reordering moves a sample by a tick or two, never a second
FORWARD_JUMP_US = 10_000_000      # no lockstep tick is 10 s: the source's clock jumped
TICK_US = 4000                    # the gap put between the old clock's end and the new one's
KIND_CLOCK_JUMP = 5               # (autopilot.hal's KIND_* go to 4)


class ClockJump(NamedTuple):
    """The source's clock jumped forward by ``jump_us``; re-anchored to continue at
    ``time_us``."""
    time_us: int
    jump_us: int
    kind = KIND_CLOCK_JUMP


class SourceClock:
    """Source µs → autopilot µs (``convert``); pure, no I/O."""

    def __init__(self, boot_relative: bool = True, restart_backstep_us: int = RESTART_BACKSTEP_US,
                 forward_jump_us: int = FORWARD_JUMP_US, gap_us: int = TICK_US):
        self.boot_relative = boot_relative
        self.restart_backstep_us = restart_backstep_us
        self.forward_jump_us = forward_jump_us
        self.gap_us = gap_us
        self.offset_us: int | None = None   # autopilot − source; None before the first sample
        self.time_us = 0                    # the latest reference sample's, autopilot clock
        self.restarts = self.jumps = 0

    def convert(self, source_us: int, reference: bool = True):
        """(autopilot time of ``source_us``, None or the SensorRestart / ClockJump it caused).
        ``reference``: the sample moves the clock on (IMU samples do; GNSS and truth, stamped
        with the same clock, are only checked against it)."""
        if self.offset_us is None:
            self.offset_us = -source_us if self.boot_relative else 0
            self.time_us = source_us + self.offset_us
            return self.time_us, None
        t_us = source_us + self.offset_us
        step_us = t_us - self.time_us
        event = None
        if step_us < -self.restart_backstep_us or step_us > self.forward_jump_us:
            self.time_us += self.gap_us   # a second message of the same tick is not one again
            self.offset_us = self.time_us - source_us
            t_us = self.time_us
            if step_us < 0:
                self.restarts += 1
                event = SensorRestart(t_us, -step_us)
            else:
                self.jumps += 1
                event = ClockJump(t_us, step_us)
        elif reference and step_us > 0:
            self.time_us = t_us
        return t_us, event

    def source_us(self, time_us: int) -> int:
        """The source time of autopilot time ``time_us`` (under the present anchor)."""
        return time_us - (self.offset_us or 0)
