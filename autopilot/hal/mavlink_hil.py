"""The MAVLink-HIL backend: PX4's simulator interface over UDP (``interfaces.md``).

In: HIL_SENSOR (IMU, mag, baro; ``fields_updated`` says which groups are fresh: accel bits
0–2, gyro 3–5, mag 6–8, abs pressure 9, pressure altitude 11, temperature 12; pressure in hPa,
field in gauss), HIL_GPS (1e-7 deg, mm AMSL, cm/s, accuracies in cm, 65535 unknown),
HIL_STATE_QUATERNION (ground truth: 1e-7 deg, mm, cm/s) and BATTERY_STATUS (per-cell mV,
65535 absent; current in cA, −1 unknown; remaining %, −1 unknown). Out: one
HIL_ACTUATOR_CONTROLS per HIL_SENSOR, controls[0..3] the motor commands, ``mode`` 1 (+128
armed), ``flags`` bit 0 lockstep.

The scalings live here and nowhere else; the node sees ``autopilot.hal``'s SI dataclasses.

Times: the simulator's ``time_usec`` may have any origin (0, its boot, the Unix epoch); the
backend puts every reading on the autopilot clock through a ``SourceClock``
(autopilot.hal.clock): boot-relative when the node opens it (the first sample is 0), the
source's own time otherwise. A step back of more than a second is a new simulator (a
SensorRestart goes first), a step forward of more than 10 s a jumped clock (a ClockJump); both
re-anchor so that the autopilot clock continues. Actuator answers carry the very ``time_usec``
of the HIL_SENSOR they answer (the simulator's lockstep matches on it). A simulator's
HEARTBEAT (it sends one while paused) counts in ``beats``.
HIL_SENSOR is decoded in two steps: the IMU part at once (the lockstep answer needs it), the
magnetometer and barometer on first ``mag()`` / ``baro()``, which the node calls after its
answer has gone.
"""
from __future__ import annotations

import math
from collections import deque

from autopilot.estimator.samples import MagSample
from autopilot.hal import BaroReading, BatteryReading, GnssFix, GroundTruth, Hal, ImuFrame
from autopilot.hal.clock import SourceClock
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
ANSWERS_KEPT = 64          # HIL_SENSOR times awaiting their answer (one per frame, in order)
LAT_MAX_E7, LON_MAX_E7 = 900_000_000, 1_800_000_000   # ±90°, ±180° in 1e-7 degrees
_UNUSED_CONTROLS = [0.0] * 12      # HIL_ACTUATOR_CONTROLS channels 5..16
_TIMED = frozenset({"HIL_SENSOR", "HIL_GPS", "HIL_STATE_QUATERNION"})


class HilSensorFrame(ImuFrame):
    """An ImuFrame from a HIL_SENSOR message: IMU fields now, mag and baro on demand."""
    __slots__ = ("_msg",)

    def __init__(self, m, time_us: int):
        f = m.fields_updated
        self.time_us = time_us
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


def gnss_from_hil_gps(m, time_us: int) -> GnssFix:
    return GnssFix(time_us, m.fix_type, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3,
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


def truth_from_hil_state(m, time_us: int) -> GroundTruth:
    return GroundTruth(time_us, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3,
                       (m.vx * 0.01, m.vy * 0.01, m.vz * 0.01), tuple(m.attitude_quaternion),
                       (m.rollspeed, m.pitchspeed, m.yawspeed))


class MavlinkHil(Hal):
    """PX4's HIL interface on one MAVLink UDP link (``link``, a ``MavlinkUdp``)."""

    def __init__(self, link: MavlinkUdp, lockstep: bool = True, boot_relative: bool = False):
        """``boot_relative``: the autopilot clock starts at 0 on the first sample, whatever the
        simulator's origin (the node opens it so); else it is the simulator's own time."""
        self.link = link
        self.lockstep = lockstep
        self._flags = FLAG_LOCKSTEP if lockstep else 0
        self.clock = SourceClock(boot_relative)
        # (autopilot time, simulator time) of each HIL_SENSOR not yet answered: the answer
        # echoes the simulator's time exactly, whatever re-anchoring happened in between.
        self._answers: deque = deque(maxlen=ANSWERS_KEPT)
        self.beats = 0

    @classmethod
    def open(cls, endpoint: str, system_id: int, component_id: int,
             boot_relative: bool = False) -> "MavlinkHil":
        """``udpin:HOST:PORT`` (bind, the simulator speaks first) or ``udpout:HOST:PORT``."""
        kind, host, port = parse_endpoint(endpoint)
        return cls(MavlinkUdp(kind, host, port, system_id, component_id),
                   boot_relative=boot_relative)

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
        convert = self.clock.convert
        for m in msgs:
            t = m.get_type()
            if t in _TIMED:
                # (A new simulator's first datagram has its GPS and truth before HIL_SENSOR:
                # any of them may anchor the clock or find it restarted.)
                sensor = t == "HIL_SENSOR"
                time_us, event = convert(m.time_usec, sensor)
                if event is not None:
                    out.append(event)
                if sensor:
                    self._answers.append((time_us, m.time_usec))
                    out.append(HilSensorFrame(m, time_us))
                elif not (-LAT_MAX_E7 <= m.lat <= LAT_MAX_E7
                          and -LON_MAX_E7 <= m.lon <= LON_MAX_E7):
                    # an int32 holds ±214°: no place on Earth, refused as a receiver's
                    # driver would (the local frame could not be built on it)
                    self.link.counters.bad_values += 1
                elif t == "HIL_GPS":
                    out.append(gnss_from_hil_gps(m, time_us))
                else:
                    out.append(truth_from_hil_state(m, time_us))
            elif t == "BATTERY_STATUS":
                # BATTERY_STATUS carries no time: the latest sample's
                out.append(battery_from_status(m, self.clock.time_us))
            elif t == "HEARTBEAT":
                self.beats += 1
            else:
                self.link.counters.ignored_messages += 1
        return out

    # ---- out ---------------------------------------------------------------------------
    def write_actuators(self, time_us: int, motor_cmd, armed: bool) -> None:
        sim_us = None
        answers = self._answers
        while answers:   # the node answers each frame once, in order: normally the first
            t_us, source_us = answers.popleft()
            if t_us == time_us:
                sim_us = source_us
                break
        if sim_us is None:
            sim_us = self.clock.source_us(time_us)
        link = self.link
        link.queue_fast(HIL_ACTUATOR_CONTROLS, sim_us, [*motor_cmd, *_UNUSED_CONTROLS],
                        MODE_CUSTOM + MODE_ARMED if armed else MODE_CUSTOM, self._flags)
        link.flush()

    def describe(self) -> str:
        return f"simulator link {self.link.sock.getsockname()}"

    def close(self) -> None:
        self.link.close()
