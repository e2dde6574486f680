"""PX4 flight modes: defined in the base library (quadsitl.modes), which the ground-station
tools read too; the autopilot's modules import them from here or from there alike."""
from quadsitl.modes import FlightMode

__all__ = ["FlightMode"]
