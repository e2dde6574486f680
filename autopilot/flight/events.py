"""What the flight stack tells the world, and the severities it says it with."""
from __future__ import annotations

# RFC 5424 severities, the numbers MAV_SEVERITY uses too
SEVERITY_EMERGENCY, SEVERITY_ALERT, SEVERITY_CRITICAL, SEVERITY_ERROR = 0, 1, 2, 3
SEVERITY_WARNING, SEVERITY_NOTICE, SEVERITY_INFO, SEVERITY_DEBUG = 4, 5, 6, 7


class FlightEvents:
    """The stack calls these as things happen, in order; this base ignores them all (a stack
    flown with no one listening). The autopilot node turns them into MAVLink and log
    records."""

    def statustext(self, text: str, severity: int = SEVERITY_INFO) -> None:
        """A message for the operator (STATUSTEXT, and the flight log)."""

    def log_event(self, time_us: int, kind: str, name: str, **fields) -> None:
        """A record for the flight log only."""

    def origin_set(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> None:
        """The local frame's origin: the first 3D fix."""

    def home_changed(self) -> None:
        """A new home position."""

    def mission_plan_changed(self) -> None:
        """Another mission plan (or its items' places changed)."""

    def mission_item_reached(self, seq: int) -> None:
        """The mission executor reached item ``seq``."""

    def mission_current_changed(self) -> None:
        """The mission's current item or state changed: tell the stations."""
