"""Fence geometry in NED: polygons and circles, inclusion and exclusion, PX4's limits."""
from __future__ import annotations

from quadsitl.geofence import (CIRCLE_EXCLUSION, CIRCLE_INCLUSION, POLYGON_EXCLUSION,
                               POLYGON_INCLUSION, Geofence, Zone, zones_from_items)
from quadsitl.mission_item import MISSION_TYPE_FENCE, MissionItem

HOME = (0.0, 0.0, 0.0)


def item(cmd, n, e, p1):
    # x/y carry metres here: the converter below reads them straight.
    return MissionItem(0, 0, cmd, x=n, y=e, param1=p1, mission_type=MISSION_TYPE_FENCE)


def to_ne(it):
    return float(it.x), float(it.y)


def test_polygon_contains_by_ray_casting_including_a_concave_one():
    square = Zone(True, vertices_ne_m=((-10, -10), (-10, 10), (10, 10), (10, -10)))
    assert square.contains(0, 0) and square.contains(9.9, -9.9)
    assert not square.contains(10.1, 0) and not square.contains(0, -11)
    # An L: the notch at (5, 5) is outside.
    ell = Zone(True, vertices_ne_m=((0, 0), (0, 10), (4, 10), (4, 4), (10, 4), (10, 0)))
    assert ell.contains(2, 8) and ell.contains(8, 2) and not ell.contains(7, 7)


def test_items_become_zones_polygons_by_vertex_count_circles_by_radius():
    items = [item(POLYGON_INCLUSION, n, e, 4) for n, e in ((-20, -20), (-20, 20), (20, 20),
                                                             (20, -20))]
    items += [item(CIRCLE_EXCLUSION, 5, 0, 3.0), item(5000, 0, 0, 0),
              item(POLYGON_EXCLUSION, -15, -15, 3), item(POLYGON_EXCLUSION, -15, -10, 3),
              item(POLYGON_EXCLUSION, -10, -15, 3)]
    zones = zones_from_items(items, to_ne)
    assert [(z.inclusion, len(z.vertices_ne_m), z.radius_m) for z in zones] == [
        (True, 4, 0.0), (False, 0, 3.0), (False, 3, 0.0)]
    fence = Geofence(zones)
    assert fence.breach((0, 0, -5), HOME) == ""
    assert fence.breach((25, 0, -5), HOME) == "outside the fence"
    assert fence.breach((6, 1, -5), HOME) == "in an exclusion zone"
    assert fence.breach((-14, -14, -5), HOME) == "in an exclusion zone"


def test_any_inclusion_zone_suffices_and_no_zones_means_no_fence():
    fence = Geofence([Zone(True, centre_ne_m=(0, 0), radius_m=10),
                      Zone(True, centre_ne_m=(100, 0), radius_m=10)])
    assert fence.breach((105, 0, 0), HOME) == ""
    assert fence.breach((50, 0, 0), HOME) == "outside the fence"
    assert Geofence().breach((1e4, 1e4, -1e3), HOME) == ""
    assert CIRCLE_INCLUSION == 5003


def test_max_distance_and_height_from_home_with_zero_meaning_off():
    fence = Geofence()
    home = (10.0, 0.0, -2.0)
    assert fence.breach((10.0, 30.0, -2.0), home, max_hor_m=25.0) == "max distance from home"
    assert fence.breach((10.0, 20.0, -2.0), home, max_hor_m=25.0) == ""
    assert fence.breach((10.0, 0.0, -33.0), home, max_ver_m=30.0) == "max height above home"
    assert fence.breach((10.0, 0.0, -31.0), home, max_ver_m=30.0) == ""
    assert fence.breach((1e5, 0.0, -1e4), home) == ""
