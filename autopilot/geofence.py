"""Geofence geometry: defined in the base library (quadsitl.geofence), which the readiness
checks of the ground-station tools use too; the autopilot imports it from here or from there."""
from quadsitl.geofence import Geofence, zones_from_items

__all__ = ["Geofence", "zones_from_items"]
