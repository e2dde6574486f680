"""The reference paths of the source papers, as horizontal waypoints in metres (north, east)
relative to home. The papers write them in an (x, y) plane; we take x as north and y as east.

*Mechanical Modeling, Control and Simulation of a Quadrotor UAV* (``quadrotor_model_*``) flies
a square, a cross, a lemniscate and a circle (sizes not given in the paper; we pick 10 m so the
vehicle clearly leaves GPS noise and PX4's acceptance radius behind) and hovers at 1 m.
*Quadrotor Controllers*, the NMPC vs cascaded PID chapter (``nmpc_vs_pid_*``), flies a circle
of radius 5 m and the figure-eight x = 5 sin(0.5 t), y = 3.5 sin(t) over one period
0 ≤ t < 4π.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

Point = tuple[float, float]   # (north_m, east_m)


@dataclass(frozen=True)
class PaperPath:
    name: str
    description: str
    altitude_m: float              # above home, for every waypoint
    waypoints: tuple[Point, ...]   # flown in order after the takeoff at home
    hold_s: float = 0.0            # > 0: a NAV_LOITER_TIME at the last waypoint instead


def square(leg_m: float = 10.0) -> tuple[Point, ...]:
    """Corners anticlockwise seen from above (north, then east, ...), back to home."""
    return ((leg_m, 0.0), (leg_m, leg_m), (0.0, leg_m), (0.0, 0.0))


def cross(arm_m: float = 10.0) -> tuple[Point, ...]:
    """A '+' centred on home: out along each axis and back to the centre."""
    out = []
    for n, e in ((1, 0), (0, 1), (-1, 0), (0, -1)):
        out += [(n * arm_m, e * arm_m), (0.0, 0.0)]
    return tuple(out)


def lemniscate(a_m: float = 10.0, samples: int = 16) -> tuple[Point, ...]:
    """Lemniscate of Bernoulli (x² + y²)² = a² (x² − y²), parametrised
    x = a cos t / (1 + sin² t), y = a sin t cos t / (1 + sin² t), closed back to t = 0."""
    pts = []
    for k in range(samples + 1):
        t = 2.0 * math.pi * k / samples
        s = 1.0 + math.sin(t) ** 2
        pts.append((a_m * math.cos(t) / s, a_m * math.sin(t) * math.cos(t) / s))
    return tuple(pts)


def circle(radius_m: float, samples: int = 16) -> tuple[Point, ...]:
    """Centred on home, starting due north, anticlockwise seen from above, closed."""
    return tuple((radius_m * math.cos(2.0 * math.pi * k / samples),
                  radius_m * math.sin(2.0 * math.pi * k / samples)) for k in range(samples + 1))


def figure_eight_times(samples: int = 24) -> tuple[float, ...]:
    """The sample times t_k = 4π k / samples, one period, closed by t = 4π."""
    return tuple(4.0 * math.pi * k / samples for k in range(samples + 1))


def figure_eight(samples: int = 24) -> tuple[Point, ...]:
    """The NMPC chapter's infinity sign x = 5 sin(0.5 t), y = 3.5 sin(t)."""
    return tuple((5.0 * math.sin(0.5 * t), 3.5 * math.sin(t)) for t in figure_eight_times(samples))


PATH_ALTITUDE_M = 5.0

PAPER_PATHS = (
    # The generic test mission the issues name ("quadsitl fly mission_files/square.plan").
    PaperPath("square", "square: 10 m legs at 5 m (the quadrotor modelling paper's square)",
              PATH_ALTITUDE_M, square()),
    PaperPath("quadrotor_model_square", "quadrotor modelling paper square: 10 m legs at 5 m",
              PATH_ALTITUDE_M, square()),
    PaperPath("quadrotor_model_cross", "quadrotor modelling paper cross: 10 m arms at 5 m",
              PATH_ALTITUDE_M, cross()),
    PaperPath("quadrotor_model_lemniscate", "quadrotor modelling paper lemniscate of Bernoulli "
              "a = 10 m, 16 samples, 5 m", PATH_ALTITUDE_M, lemniscate()),
    PaperPath("quadrotor_model_circle_r10", "quadrotor modelling paper circle r = 10 m, "
              "16 samples, 5 m", PATH_ALTITUDE_M, circle(10.0)),
    PaperPath("quadrotor_model_hover_1m", "quadrotor modelling paper hover: takeoff to 1 m, "
              "hold 10 s, land", 1.0, ((0.0, 0.0),), hold_s=10.0),
    PaperPath("nmpc_vs_pid_circle_r5", "NMPC chapter circle r = 5 m, 16 samples, 5 m",
              PATH_ALTITUDE_M, circle(5.0)),
    PaperPath("nmpc_vs_pid_figure_eight", "NMPC chapter figure-eight x = 5 sin(0.5t), "
              "y = 3.5 sin(t), 24 samples over 0 ≤ t < 4π, 5 m", PATH_ALTITUDE_M, figure_eight()),
)
