"""Shared pieces for the flight-log tests: real autopilot objects and MAVLink bytes to record
(imported by the test modules; conftest.py makes fixtures of them)."""
from __future__ import annotations

import json

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.control.cascade import CascadedPid, TrajectorySetpoint, VehicleState
from autopilot.estimator import Ekf, EkfParams
from quadsitl.modes import FlightMode

HOME = (47.397742, 8.545594, 488.0)


class FakeClock:
    """A wall clock the test moves by hand."""

    def __init__(self, t: float = 1000.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


class Flight:
    """Ticks of a little flight, fed to a recorder the way the node will feed it."""

    def __init__(self):
        self.ekf = Ekf(EkfParams())
        self.cascade = CascadedPid()
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.state = VehicleState((0.0, 0.0, -1.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0),
                                  (0.0, 0.0, 0.0))
        self.setpoint = TrajectorySetpoint(pos_ned_m=(0.0, 0.0, -5.0))

    def truth_bytes(self, t_us: int, north_m: float = 0.0) -> bytes:
        lat = HOME[0] + north_m / 111_194.9
        return mavlink2.MAVLink_hil_state_quaternion_message(
            t_us, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(round(lat * 1e7)),
            int(round(HOME[1] * 1e7)), int(round((HOME[2] + 1.0) * 1000)), 50, 0, -10,
            0, 0, 0, 0, 0).pack(self.mav)

    def sensor_bytes(self, t_us: int) -> bytes:
        return mavlink2.MAVLink_hil_sensor_message(
            t_us, 0.0, 0.0, -9.81, 0.0, 0.0, 0.0, 0.2, 0.0, 0.4, 1013.0, 0.0, 0.0, 20.0,
            0x1FFF, 0).pack(self.mav)

    def actuator_bytes(self, t_us: int) -> bytes:
        return mavlink2.MAVLink_hil_actuator_controls_message(
            t_us, [0.5] * 16, 129, 1).pack(self.mav)

    def fly(self, rec, first_tick: int, n_ticks: int, armed: bool = True,
            mode=FlightMode.MISSION, clock: FakeClock | None = None, wall_step_s: float = 0.0,
            pump: bool = True) -> int:
        """``n_ticks`` 250 Hz ticks; the last tick's time (µs)."""
        t_us = 0
        for i in range(first_tick, first_tick + n_ticks):
            t_us = 4000 * (i + 1)
            rec.datagram("sim", "in", t_us, self.truth_bytes(t_us) + self.sensor_bytes(t_us))
            st = self.cascade.update(self.state, self.setpoint, 0.004, landed=False,
                                     armed=armed)
            rec.tick(t_us, self.ekf.output(), self.setpoint, st, st.motor_cmd, mode, armed,
                     False, cycle_s=0.0003)
            rec.datagram("sim", "out", t_us, self.actuator_bytes(t_us))
            if clock is not None:
                clock.t += wall_step_s
            if pump:
                rec.pump()
        return t_us


def strict_json(data: bytes):
    """json.loads that refuses NaN/Infinity (which Foxglove's parser would refuse too)."""
    def bad(name):
        raise ValueError(f"non-JSON constant {name}")
    return json.loads(data, parse_constant=bad)
