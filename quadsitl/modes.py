"""PX4 flight modes as MAVLink carries them: custom_mode = main << 16 | sub << 24."""
from __future__ import annotations

from enum import Enum


class FlightMode(Enum):
    """(main mode, sub mode) in PX4's numbering; sub mode 0 where PX4 has none."""
    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    AUTO_READY = (4, 1)
    TAKEOFF = (4, 2)
    LOITER = (4, 3)      # "Hold" in QGroundControl
    MISSION = (4, 4)
    RTL = (4, 5)
    LAND = (4, 6)
    ACRO = (5, 0)
    OFFBOARD = (6, 0)
    STABILIZED = (7, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return (main << 16) | (sub << 24)

    @classmethod
    def from_main_sub(cls, main: int, sub: int) -> "FlightMode | None":
        for mode in cls:
            if mode.value == (main, sub):
                return mode
        if main == 4 and sub == 0:
            return None
        for mode in cls:  # a main mode without sub modes ignores the sub mode field
            if mode.value == (main, 0) and main != 4:
                return mode
        return None

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> "FlightMode | None":
        return cls.from_main_sub((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)
