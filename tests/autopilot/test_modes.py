"""PX4 custom mode encoding, hand-worked."""
from __future__ import annotations

from quadsitl.modes import FlightMode


def test_custom_mode_numbers_are_px4s():
    assert FlightMode.LOITER.custom_mode == (4 << 16) | (3 << 24) == 50593792
    assert FlightMode.TAKEOFF.custom_mode == 0x02040000
    assert FlightMode.LAND.custom_mode == 0x06040000
    assert FlightMode.MISSION.custom_mode == 0x04040000
    assert FlightMode.POSCTL.custom_mode == 3 << 16
    assert FlightMode.OFFBOARD.custom_mode == 6 << 16


def test_modes_round_trip_through_custom_mode_and_main_sub():
    for mode in FlightMode:
        assert FlightMode.from_custom_mode(mode.custom_mode) == mode
        assert FlightMode.from_main_sub(*mode.value) == mode


def test_unknown_modes_decode_to_none():
    assert FlightMode.from_main_sub(9, 0) is None
    assert FlightMode.from_main_sub(4, 0) is None
    assert FlightMode.from_main_sub(4, 99) is None
