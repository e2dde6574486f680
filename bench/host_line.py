"""One line describing this host's speed, printed first by ``make test`` so that a failure can
be read against the machine it ran on (hosts of one kind differ several-fold between sessions).

It holds the CPU, the load, a pure-Python loop's time (10 million empty iterations: 0.5 s on a
fast host of this project's kind, 2.6 s on a slow one) and the lockstep floor: the real simulator
at ``--speed max`` answered by the cheapest possible autopilot, in simulated seconds per wall
second, measured for 2 wall seconds. The line never fails the run: what cannot be measured is
said so.

Usage: python bench/host_line.py [--seconds S]
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

LOOP_STEPS = 10_000_000


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def python_loop_s() -> float:
    """The loop at module level, as ``python -c "for i in range(10_000_000): pass"`` runs it
    (the figures quoted for hosts are of that; inside a function it runs ≈ 2× faster)."""
    code = compile(f"for i in range({LOOP_STEPS}): pass", "<host loop>", "exec")
    t0 = time.perf_counter()
    exec(code, {})
    return time.perf_counter() - t0


def floor_text(seconds: float) -> str:
    try:
        from bench.sim_speed import lockstep_round_trips_per_s
        trips, rtf = lockstep_round_trips_per_s(seconds, core=None)
    except Exception as e:  # noqa: BLE001 - the line reports, it never stops the suite
        return f"lockstep floor not measured ({type(e).__name__}: {e})"
    return f"lockstep floor {rtf:.1f}× real time ({trips:,.0f} round trips/s)"


def host_line(seconds: float = 2.0) -> str:
    load = " / ".join(f"{x:.2f}" for x in os.getloadavg())
    return (f"host: {cpu_model()}, {os.cpu_count()} cores, load {load}; "
            f"pure-Python loop of 10M steps {python_loop_s():.2f} s; {floor_text(seconds)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="wall seconds of the floor")
    print(host_line(ap.parse_args().seconds), flush=True)


if __name__ == "__main__":
    main()
