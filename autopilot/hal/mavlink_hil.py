"""The MAVLink-HIL backend: PX4's simulator interface over UDP (``interfaces.md``).

In: HIL_SENSOR (IMU, mag, baro; ``fields_updated`` says which groups are fresh: accel bits
0–2, gyro 3–5, mag 6–8, abs pressure 9, pressure altitude 11, temperature 12; pressure in hPa,
field in gauss), HIL_GPS (1e-7 deg, mm AMSL, cm/s, accuracies in cm, 65535 unknown),
HIL_STATE_QUATERNION (ground truth: 1e-7 deg, mm, cm/s) and BATTERY_STATUS (per-cell mV,
65535 absent; current in cA, −1 unknown; remaining %, −1 unknown). Out: one
HIL_ACTUATOR_CONTROLS per HIL_SENSOR, controls[0..3] the motor commands, ``mode`` 1 (+128
armed), ``flags`` bit 0 lockstep.

The scalings live here and nowhere else; the node sees ``autopilot.hal``'s SI dataclasses.

A new simulator process starts its clock at 0 again. HIL_SENSOR time going back by more than
RESTART_BACKSTEP_US (reordering on a network moves it by a tick or two; a resent sample keeps
it) is taken for one: a SensorRestart goes first, and from then on the simulator's times are
shifted so that the autopilot clock continues (its timers never see time run backwards);
actuator answers carry the simulator's own time again. A simulator's HEARTBEAT (it sends one
while paused) counts in ``beats``.
HIL_SENSOR is decoded in two steps: the IMU part at once (the lockstep answer needs it), the
magnetometer and barometer on first ``mag()`` / ``baro()``, which the node calls after its
answer has gone.
"""
from __future__ import annotations

import math

from autopilot.estimator.samples import MagSample
from autopilot.hal import (BaroReading, BatteryReading, GnssFix, GroundTruth, Hal, ImuFrame,
                           SensorRestart)
from quadsitl.mavlink_fast import HIL_ACTUATOR_CONTROLS
from quadsitl.mavlink_udp import MavlinkUdp, parse_endpoint

FIELDS_ACCEL = 0x007
FIELDS_GYRO = 0x038
FIELDS_MAG = 0x1C0
FIELD_ABS_PRESSURE = 1 << 9
FIELD_PRESSURE_ALT = 1 << 11
FIELD_TEMPERATURE = 1 << 12
MODE_CUSTOM = 1            # HIL_ACTUATOR_CONTROLS.mode: MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
MODE_ARMED = 128           # … + MAV_MODE_FLAG_SAFETY_ARMED
FLAG_LOCKSTEP = 1
UNKNOWN_U16 = 65535
RESTART_BACKSTEP_US = 1_000_000
TICK_US = 4000             # the gap put between the old clock's end and the new one's start
_UNUSED_CONTROLS = [0.0] * 12      # HIL_ACTUATOR_CONTROLS channels 5..16
_TIMED = frozenset({"HIL_SENSOR", "HIL_GPS", "HIL_STATE_QUATERNION"})


class HilSensorFrame(ImuFrame):
    """An ImuFrame from a HIL_SENSOR message: IMU fields now, mag and baro on demand."""
    __slots__ = ("_msg",)

    def __init__(self, m, offset_us: int = 0):
        f = m.fields_updated
        self.time_us = m.time_usec + offset_us
        self.accel_frd_mps2 = (m.xacc, m.yacc, m.zacc)
        self.gyro_frd_radps = (m.xgyro, m.ygyro, m.zgyro)
        self.accel_ok = f & FIELDS_ACCEL == FIELDS_ACCEL
        self.gyro_ok = f & FIELDS_GYRO == FIELDS_GYRO
        self._mag = self._baro = None
        self._msg = m

    def mag(self) -> MagSample | None:
        if self._mag is None:
            m = self._msg
            if m.fields_updated & FIELDS_MAG != FIELDS_MAG:
                return None
            self._mag = MagSample(self.time_us * 1e-6, (m.xmag, m.ymag, m.zmag))
        return self._mag

    def baro(self) -> BaroReading | None:
        if self._baro is None:
            m = self._msg
            f = m.fields_updated
            if not f & FIELD_PRESSURE_ALT:
                return None
            self._baro = BaroReading(
                self.time_us * 1e-6, m.pressure_alt,
                m.abs_pressure * 100.0 if f & FIELD_ABS_PRESSURE else math.nan,
                m.temperature if f & FIELD_TEMPERATURE else math.nan)
        return self._baro


def gnss_from_hil_gps(m, offset_us: int = 0) -> GnssFix:
    return GnssFix(m.time_usec + offset_us, m.fix_type, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3,
                   (m.vn * 0.01, m.ve * 0.01, m.vd * 0.01),
                   m.eph * 0.01 if m.eph != UNKNOWN_U16 else math.inf,
                   m.epv * 0.01 if m.epv != UNKNOWN_U16 else math.inf,
                   m.vel * 0.01 if m.vel != UNKNOWN_U16 else math.nan,
                   m.cog * 0.01 if m.cog != UNKNOWN_U16 else math.nan,
                   m.satellites_visible)


def battery_from_status(m, time_us: int) -> BatteryReading:
    cells = [v for v in m.voltages if v != UNKNOWN_U16]
    return BatteryReading(time_us, sum(cells) * 1e-3,
                          m.current_battery * 0.01 if m.current_battery != -1 else math.nan,
                          m.battery_remaining * 0.01 if m.battery_remaining >= 0 else math.nan)


def truth_from_hil_state(m, offset_us: int = 0) -> GroundTruth:
    return GroundTruth(m.time_usec + offset_us, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3,
                       (m.vx * 0.01, m.vy * 0.01, m.vz * 0.01), tuple(m.attitude_quaternion),
                       (m.rollspeed, m.pitchspeed, m.yawspeed))


class MavlinkHil(Hal):
    """PX4's HIL interface on one MAVLink UDP link (``link``, a ``MavlinkUdp``)."""

    def __init__(self, link: MavlinkUdp, lockstep: bool = True):
        self.link = link
        self.lockstep = lockstep
        self._flags = FLAG_LOCKSTEP if lockstep else 0
        self._time_us = 0     # the latest HIL_SENSOR's: BATTERY_STATUS carries no time
        self._offset_us = 0   # autopilot clock − simulator clock (non-zero after a restart)
        self._seen_sensor = False
        self.beats = 0

    @classmethod
    def open(cls, endpoint: str, system_id: int, component_id: int) -> "MavlinkHil":
        """``udpin:HOST:PORT`` (bind, the simulator speaks first) or ``udpout:HOST:PORT``."""
        kind, host, port = parse_endpoint(endpoint)
        return cls(MavlinkUdp(kind, host, port, system_id, component_id))

    # ---- the node's loop hooks ---------------------------------------------------------
    def fileno(self) -> int:
        return self.link.sock.fileno()

    def readable(self) -> bool:
        return self.link.readable()

    # ---- in ----------------------------------------------------------------------------
    def receive(self, max_reads: int = 1_000_000) -> list:
        return self.decode(self.link.receive(max_reads))

    def decode(self, msgs) -> list:
        """The readings in MAVLink messages received on the link (oldest first); messages
        of no use to the flight stack are counted as ignored."""
        out = []
        for m in msgs:
            t = m.get_type()
            if t in _TIMED:
                # (A new simulator's first datagram has its GPS and truth before HIL_SENSOR.)
                if self._seen_sensor and \
                        m.time_usec + self._offset_us < self._time_us - RESTART_BACKSTEP_US:
                    out.append(self._restart(m.time_usec))
                if t == "HIL_SENSOR":
                    self._seen_sensor = True
                    self._time_us = m.time_usec + self._offset_us
                    out.append(HilSensorFrame(m, self._offset_us))
                elif t == "HIL_GPS":
                    out.append(gnss_from_hil_gps(m, self._offset_us))
                else:
                    out.append(truth_from_hil_state(m, self._offset_us))
            elif t == "BATTERY_STATUS":
                out.append(battery_from_status(m, self._time_us))
            elif t == "HEARTBEAT":
                self.beats += 1
            else:
                self.link.counters.ignored_messages += 1
        return out

    def _restart(self, sim_time_us: int) -> SensorRestart:
        backstep = self._time_us - (sim_time_us + self._offset_us)
        self._offset_us = self._time_us + TICK_US - sim_time_us
        self._time_us += TICK_US   # a second message of the same datagram is not one again
        return SensorRestart(self._time_us, backstep)

    # ---- out ---------------------------------------------------------------------------
    def write_actuators(self, time_us: int, motor_cmd, armed: bool) -> None:
        link = self.link
        link.queue_fast(HIL_ACTUATOR_CONTROLS, time_us - self._offset_us,
                        [*motor_cmd, *_UNUSED_CONTROLS],
                        MODE_CUSTOM + MODE_ARMED if armed else MODE_CUSTOM, self._flags)
        link.flush()

    def describe(self) -> str:
        return f"simulator link {self.link.sock.getsockname()}"

    def close(self) -> None:
        self.link.close()
