"""Which CPU each of several lockstep vehicles runs on."""
from __future__ import annotations

import os


def fleet_cores(count: int) -> list[int | None]:
    """The core each of ``count`` vehicles runs on (None: free). A lockstep pair busy-polls
    for its partner when it has a core to spare; with more processes than cores that spinning
    takes the time the partners need (measured: 2 vehicles unpinned 5.9× aggregate, each pair
    on its own core 19.5×), so then each pair shares one core, where neither spins."""
    if not pin_pairs(count):
        return [None] * count
    cpus = sorted(os.sched_getaffinity(0))
    return [cpus[k % len(cpus)] for k in range(count)]


def pin_pairs(count: int) -> bool:
    """True when ``count`` lockstep vehicles flying at once should each have their pair of
    processes on a CPU of its own: their processes outnumber the cores. ``fleet_cores``
    assigns the CPUs itself; ``gcs_scripts.campaign_run.CpuPin`` takes a free one per run."""
    return count > 1 and 2 * count > len(os.sched_getaffinity(0))
