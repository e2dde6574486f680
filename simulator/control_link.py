"""The simulator's command channel: MAVLink parameters for faults/environment, status values.

Binds UDP 127.0.0.1:14600+i. It speaks the MAVLink parameter protocol (PARAM_REQUEST_LIST,
PARAM_REQUEST_READ, PARAM_SET → PARAM_VALUE; a rejected set answers the unchanged value and a
STATUSTEXT saying why) over the SIM_* parameters of ``simulator.params``, all sent as REAL32,
and publishes to whoever last sent to it NAMED_VALUE_FLOAT status values (1 Hz) and the
ground truth as LOCAL_POSITION_NED (SIM_TRUTH_RATE), relative to the resting start position.
"""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink2

from quadsitl.paramspec import ParamError
from quadsitl.mavlink_udp import MavlinkUdp
from simulator.params import SimParamStore


class ControlLink:
    def __init__(self, link: MavlinkUdp, store: SimParamStore):
        self.link = link
        self.store = store
        self.rejected_sets = 0

    def _param_value(self, name: str) -> None:
        idx = self.store.index(name)
        self.link.send(mavlink2.MAVLink_param_value_message(
            name.encode(), float(self.store.get(name)), mavlink2.MAV_PARAM_TYPE_REAL32,
            len(self.store.names), idx))

    def _statustext(self, text: str, severity: int = mavlink2.MAV_SEVERITY_WARNING) -> None:
        self.link.send(mavlink2.MAVLink_statustext_message(severity, text[:50].encode()))

    def poll(self) -> None:
        for m in self.link.receive():
            t = m.get_type()
            if t == "PARAM_REQUEST_LIST":
                for name in self.store.names:
                    self._param_value(name)
            elif t == "PARAM_REQUEST_READ":
                name = m.param_id.rstrip("\x00") if isinstance(m.param_id, str) else ""
                if 0 <= m.param_index < len(self.store.names):
                    self._param_value(self.store.names[m.param_index])
                elif name in self.store.names:
                    self._param_value(name)
                else:
                    self._statustext(f"unknown parameter {name}")
            elif t == "PARAM_SET":
                name = m.param_id.rstrip("\x00")
                try:
                    value = m.param_value
                    if not math.isfinite(value):
                        raise ParamError(f"{name}: value must be finite")
                    self.store.set(name, value)
                except ParamError as exc:
                    self.rejected_sets += 1
                    self._statustext(str(exc))
                    if name not in self.store.names:
                        continue
                self._param_value(name)
            else:
                self.link.counters.ignored_messages += 1

    def publish_truth(self, time_boot_ms: int, pos_ned_m, vel_ned_mps) -> None:
        """Ground truth of the centre of mass, relative to where it rested at start."""
        p, v = pos_ned_m, vel_ned_mps
        self.link.send(mavlink2.MAVLink_local_position_ned_message(
            time_boot_ms, float(p[0]), float(p[1]), float(p[2]), float(v[0]), float(v[1]),
            float(v[2])))

    def publish(self, time_boot_ms: int, values: dict[str, float]) -> None:
        for name, value in values.items():
            self.link.send(mavlink2.MAVLink_named_value_float_message(
                time_boot_ms, name.encode(), float(value)))
