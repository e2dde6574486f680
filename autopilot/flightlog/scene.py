"""The live view's 3D scene (topics.VEHICLE_PATH, topics.MISSION_SCENE) — pure.

The flown path is kept as points at least ``spacing_m`` apart, so its size follows the
distance flown, not the time or the simulation speed; past ``max_points`` every other point is
dropped and the spacing doubled, so a long flight stays whole at a coarser resolution and a
message stays under ~100 kB. Messages are foxglove.SceneUpdate JSON in frame "ned" (the 3D
panel shows them upright through /tf's map → ned).
"""
from __future__ import annotations

import math

from quadsitl.flightlog import topics

FLOWN_RGBA = (0.2, 0.6, 1.0, 1.0)      # blue: where the vehicle went (its estimate)
PLANNED_RGBA = (1.0, 0.6, 0.1, 1.0)    # orange: the mission
_EMPTY = '"metadata":[],"arrows":[],"cubes":[],"cylinders":[],"triangles":[],"texts":[],' \
         '"models":[]'
_IDENTITY_POSE = '{"position":{"x":0,"y":0,"z":0},"orientation":{"x":0,"y":0,"z":0,"w":1}}'


class FlownPath:
    def __init__(self, spacing_m: float = 0.25, max_points: int = 2000):
        if not spacing_m > 0.0 or max_points < 4:
            raise ValueError("spacing_m must be > 0 and max_points >= 4")
        self.spacing_m = spacing_m
        self.max_points = max_points
        self.points: list[tuple[float, float, float]] = []
        self.last: tuple[float, float, float] | None = None   # the newest position, kept or not
        self.changed = False

    def add(self, pos_ned_m) -> None:
        """One position (from every viz tick); non-finite ones are ignored."""
        p = (float(pos_ned_m[0]), float(pos_ned_m[1]), float(pos_ned_m[2]))
        if not all(math.isfinite(x) for x in p):
            return
        if p != self.last:
            self.last = p
            self.changed = True
        pts = self.points
        if pts and math.dist(pts[-1], p) < self.spacing_m:
            return
        pts.append(p)
        if len(pts) > self.max_points:
            # Keep the first and every other one after it; the newest comes back via ``last``.
            self.points = pts[::2]
            self.spacing_m *= 2.0

    def clear(self) -> None:
        self.points.clear()
        self.last = None
        self.changed = True

    def line(self) -> list[tuple[float, float, float]]:
        """The points to draw: the kept ones and, at the end, where the vehicle is now."""
        pts = self.points
        if self.last is not None and (not pts or pts[-1] != self.last):
            return [*pts, self.last]
        return list(pts)


def _point(p) -> str:
    return '{"x":%.3f,"y":%.3f,"z":%.3f}' % (p[0], p[1], p[2])


def _color(rgba) -> str:
    return '{"r":%g,"g":%g,"b":%g,"a":%g}' % tuple(rgba)


def _entity(t_ns: int, entity_id: str, lines: str, spheres: str) -> str:
    return ('{"timestamp":{"sec":%d,"nsec":%d},"frame_id":"%s","id":"%s",'
            '"lifetime":{"sec":0,"nsec":0},"frame_locked":false,%s,"lines":[%s],"spheres":[%s]}'
            % (t_ns // 1_000_000_000, t_ns % 1_000_000_000, topics.FRAME_NED, entity_id,
               _EMPTY, lines, spheres))


def _line_strip(points, rgba, thickness_px: float) -> str:
    # Thickness in screen pixels: readable at any zoom, from a 5 m hover to a 500 m mission.
    return ('{"type":0,"pose":%s,"thickness":%g,"scale_invariant":true,"points":[%s],'
            '"color":%s,"colors":[],"indices":[]}'
            % (_IDENTITY_POSE, thickness_px, ",".join(map(_point, points)), _color(rgba)))


def _sphere(p, diameter_m: float, rgba) -> str:
    return ('{"pose":{"position":%s,"orientation":{"x":0,"y":0,"z":0,"w":1}},'
            '"size":{"x":%g,"y":%g,"z":%g},"color":%s}'
            % (_point(p), diameter_m, diameter_m, diameter_m, _color(rgba)))


def _update(entity: str) -> bytes:
    return ('{"deletions":[],"entities":[%s]}' % entity).encode()


def flown_path_update(t_ns: int, points) -> bytes:
    """/vehicle/path: the flown path as one line strip (an empty one clears it)."""
    line = _line_strip(points, FLOWN_RGBA, 3.0) if len(points) >= 2 else ""
    return _update(_entity(t_ns, "flown_path", line, ""))


def planned_path_update(t_ns: int, points_ned_m) -> bytes:
    """/mission/scene: a line through the plan's places (items without one skipped) and a
    sphere at each."""
    pts = [p for p in (points_ned_m or ()) if p is not None
           and all(math.isfinite(x) for x in p)]
    line = _line_strip(pts, PLANNED_RGBA, 2.0) if len(pts) >= 2 else ""
    spheres = ",".join(_sphere(p, 0.5, PLANNED_RGBA) for p in pts)
    return _update(_entity(t_ns, "planned_path", line, spheres))
