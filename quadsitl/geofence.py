"""Geofence geometry: the uploaded fence (polygons and circles, inclusion and exclusion) and
PX4's simple limits (GF_MAX_HOR_DIST, GF_MAX_VER_DIST), in the local NED frame.

Pure. The node converts each fence item's latitude/longitude to NED (its geodesy) and builds a
``Geofence``; ``breach`` says why a position is outside, or "" inside. As in PX4, where
inclusion zones exist the vehicle must be inside at least one of them, and it must be outside
every exclusion zone. A polygon is the run of consecutive vertex items of one kind, param1
giving its vertex count (the MAVLink fence protocol).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

POLYGON_INCLUSION, POLYGON_EXCLUSION = 5001, 5002
CIRCLE_INCLUSION, CIRCLE_EXCLUSION = 5003, 5004


@dataclass(frozen=True)
class Zone:
    inclusion: bool
    vertices_ne_m: tuple = ()          # polygon, (north, east) pairs
    centre_ne_m: tuple = (0.0, 0.0)    # circle
    radius_m: float = 0.0              # circle (0 = polygon)

    def contains(self, n_m: float, e_m: float) -> bool:
        if self.radius_m > 0.0:
            return math.hypot(n_m - self.centre_ne_m[0], e_m - self.centre_ne_m[1]) <= self.radius_m
        inside = False   # even-odd ray casting towards +east
        v = self.vertices_ne_m
        for (n1, e1), (n2, e2) in zip(v, v[1:] + v[:1]):
            if (n1 > n_m) != (n2 > n_m):
                e_cross = e1 + (n_m - n1) * (e2 - e1) / (n2 - n1)
                if e_m < e_cross:
                    inside = not inside
        return inside


def zones_from_items(items, to_ne: Callable[[object], tuple[float, float]]) -> list[Zone]:
    """Zones of a fence list; ``to_ne(item)`` is the item's (north, east) in metres."""
    zones, i, items = [], 0, list(items)
    while i < len(items):
        it = items[i]
        if it.command in (CIRCLE_INCLUSION, CIRCLE_EXCLUSION):
            zones.append(Zone(it.command == CIRCLE_INCLUSION, centre_ne_m=to_ne(it),
                              radius_m=float(it.param1)))
            i += 1
        elif it.command in (POLYGON_INCLUSION, POLYGON_EXCLUSION):
            count = max(3, int(it.param1))
            run = items[i:i + count]
            zones.append(Zone(it.command == POLYGON_INCLUSION,
                              vertices_ne_m=tuple(to_ne(v) for v in run)))
            i += len(run)
        else:
            i += 1   # the return point: not a zone
    return zones


class Geofence:
    def __init__(self, zones: list[Zone] | None = None):
        self.zones = list(zones or [])

    def breach(self, pos_ned_m, home_ned_m, max_hor_m: float = 0.0,
               max_ver_m: float = 0.0) -> str:
        """Why ``pos_ned_m`` is outside the fence ("" = inside); limits of 0 are off."""
        n, e, d = (float(v) for v in pos_ned_m)
        if home_ned_m is not None:
            hn, he, hd = home_ned_m
            if max_hor_m > 0.0 and math.hypot(n - hn, e - he) > max_hor_m:
                return "max distance from home"
            if max_ver_m > 0.0 and hd - d > max_ver_m:
                return "max height above home"
        inclusions = [z for z in self.zones if z.inclusion]
        if inclusions and not any(z.contains(n, e) for z in inclusions):
            return "outside the fence"
        if any(z.contains(n, e) for z in self.zones if not z.inclusion):
            return "in an exclusion zone"
        return ""
