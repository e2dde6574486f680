"""MAVLink standard modes (development dialect): AVAILABLE_MODES, CURRENT_MODE and
MAV_CMD_DO_SET_STANDARD_MODE, so modern ground stations list our modes by name.

Only modes the autopilot really flies are listed. "Hold" is POSITION_HOLD in the standard
set (a ground station's "hold position" needs no sticks; our stick-flown Position mode is
listed as non-standard); RTL is SAFE_RECOVERY; Altitude is ALTITUDE_HOLD.
"""
from __future__ import annotations

from pymavlink.dialects.v20 import development as dev

from quadsitl.modes import FlightMode

# (mode, standard mode, name shown to the operator, properties)
AVAILABLE = (
    (FlightMode.LOITER, dev.MAV_STANDARD_MODE_POSITION_HOLD, "Hold", 0),
    (FlightMode.TAKEOFF, dev.MAV_STANDARD_MODE_TAKEOFF, "Takeoff", 0),
    (FlightMode.LAND, dev.MAV_STANDARD_MODE_LAND, "Land", 0),
    (FlightMode.RTL, dev.MAV_STANDARD_MODE_SAFE_RECOVERY, "Return", 0),
    (FlightMode.MISSION, dev.MAV_STANDARD_MODE_MISSION, "Mission", 0),
    (FlightMode.POSCTL, dev.MAV_STANDARD_MODE_NON_STANDARD, "Position", 0),
    (FlightMode.ALTCTL, dev.MAV_STANDARD_MODE_ALTITUDE_HOLD, "Altitude", 0),
    (FlightMode.OFFBOARD, dev.MAV_STANDARD_MODE_NON_STANDARD, "Offboard", 0),
)
BY_STANDARD = {std: mode for mode, std, _, _ in AVAILABLE
               if std != dev.MAV_STANDARD_MODE_NON_STANDARD}
STANDARD_OF = {mode: std for mode, std, _, _ in AVAILABLE}


def available_modes_messages(index: int = 0) -> list:
    """All modes (index 0) or the one with 1-based ``index``; [] if out of range."""
    n = len(AVAILABLE)
    chosen = range(1, n + 1) if index == 0 else ([index] if 1 <= index <= n else [])
    out = []
    for i in chosen:
        mode, std, name, props = AVAILABLE[i - 1]
        out.append(dev.MAVLink_available_modes_message(n, i, std, mode.custom_mode, props,
                                                       name.encode()))
    return out


def current_mode_message(mode: FlightMode) -> "dev.MAVLink_current_mode_message":
    return dev.MAVLink_current_mode_message(
        STANDARD_OF.get(mode, dev.MAV_STANDARD_MODE_NON_STANDARD), mode.custom_mode,
        mode.custom_mode)
