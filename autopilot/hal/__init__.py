"""The autopilot's hardware abstraction: sensor readings in, motor commands out.

Everything the flight stack knows of its hardware passes through one object, a :class:`Hal`
backend. The node (``autopilot.node``) is the scheduler: it asks the backend for what has
arrived, runs estimator, controllers and vehicle logic on it, and hands the motor commands
back. The control core — ``autopilot.control``, ``autopilot.estimator``, navigator, commander,
failsafes, mission executor — imports neither this package's backends nor any MAVLink code
(``tests/autopilot/test_hal_boundary.py`` proves it, at run time and statically).

What a backend delivers (``receive``), in arrival order, SI units, body frame FRD, NED:

- :class:`ImuFrame` — one IMU sample; the node's whole cycle runs on it and answers it with
  exactly one ``write_actuators`` call stamped with its ``time_us`` (the lockstep answer).
  Accelerometer specific force (m/s², ≈ (0, 0, −9.81) at rest) and *uncalibrated* gyro rates
  (rad/s; the node subtracts the ``CAL_GYRO0_*OFF`` calibration, which belongs to no driver).
  The magnetometer and barometer read with it come from ``mag()`` (the estimator's
  :class:`~autopilot.estimator.MagSample`, gauss) and ``baro()`` (:class:`BaroReading`) — as
  methods, so a backend may decode them lazily: the node asks only after its answer has gone.
- :class:`GnssFix` — a receiver solution: WGS-84 degrees, metres AMSL, NED m/s, 1σ accuracies
  in metres (``inf`` when unknown).
- :class:`BatteryReading` — volts, amps and remaining charge as a fraction (NaN unknown).
- :class:`GroundTruth` — optional (simulators only): the true state, for ``QS_EST_TRUTH=1``.
- :class:`SensorRestart` — the sensors' clock started again (a new simulator process): the
  node starts its flight stack afresh, as after a reboot; the readings after it are the new
  source's.

Times are µs on the autopilot clock (``time_us``, integer): the IMU's timestamps define it, and
it never runs backwards — a backend whose source restarts its clock shifts it to continue.

``beats`` counts messages from the hardware side that carry no reading but prove it is alive
(a paused simulator's HEARTBEAT): with no IMU sample coming, the node tells "paused" from
"lost" by it.

What a backend takes: ``write_actuators(time_us, motor_cmd, armed)`` — four motor commands in
[0, 1] in PX4's quad-X order (already zero when disarmed, non-finite values already replaced
by 0; the node does that), stamped with the IMU sample they answer.

And the two hooks of the node's loop: ``fileno()`` for ``select()`` (``None``: the node polls
``readable()`` every millisecond instead) and ``readable()`` — cheap, non-blocking "has a
reading arrived?", which the node busy-polls for up to ``spin_s`` after each cycle, since in
lockstep the next sample follows within a tick's compute.

Adding a driver backend (say a serial IMU, an SPI barometer and PWM or DShot output): write a
``Hal`` subclass in ``autopilot/hal/`` whose ``receive`` reads the drivers and returns the
dataclasses above (scale to SI there, stamp with a monotonic µs clock), whose
``write_actuators`` maps [0, 1] to the output protocol (PWM 1000–2000 µs, DShot 48–2047,
with its own arming/disarmed value), and pass an instance to ``AutopilotNode(cfg, hal=…)``.
Nothing in the control core changes. The MAVLink-HIL backend
(:mod:`autopilot.hal.mavlink_hil`) is the worked example; ``link`` is the one extra it has —
its simulator link is also a MAVLink link the node sends a HEARTBEAT on (``None`` elsewhere).
"""
from __future__ import annotations

import math
from typing import NamedTuple

from autopilot.estimator.samples import MagSample

KIND_IMU, KIND_GNSS, KIND_BATTERY, KIND_TRUTH, KIND_RESTART = 0, 1, 2, 3, 4
# The readings are immutable: ImuFrame has slots and no setters in use, the others are
# NamedTuples (a third of a frozen dataclass's construction cost, and they come every tick).


class ImuFrame:
    """One IMU sample and the slower sensors read with it (see the module docstring).

    ``accel_ok`` / ``gyro_ok`` say whether the sample carries fresh accelerometer and gyro data
    (the pre-arm sensor checks watch them)."""
    __slots__ = ("time_us", "accel_frd_mps2", "gyro_frd_radps", "accel_ok", "gyro_ok",
                 "_mag", "_baro")
    kind = KIND_IMU

    def __init__(self, time_us: int, accel_frd_mps2: tuple, gyro_frd_radps: tuple,
                 mag: MagSample | None = None, baro: "BaroReading | None" = None,
                 accel_ok: bool = True, gyro_ok: bool = True):
        self.time_us = time_us
        self.accel_frd_mps2 = accel_frd_mps2
        self.gyro_frd_radps = gyro_frd_radps
        self.accel_ok, self.gyro_ok = accel_ok, gyro_ok
        self._mag, self._baro = mag, baro

    def mag(self) -> MagSample | None:
        """The magnetometer sample taken with this IMU sample, or None."""
        return self._mag

    def baro(self) -> "BaroReading | None":
        """The barometer reading taken with this IMU sample, or None."""
        return self._baro

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(time_us={self.time_us}, accel={self.accel_frd_mps2}, "
                f"gyro={self.gyro_frd_radps})")


class BaroReading(NamedTuple):
    """A barometer reading: the pressure altitude (ISA, m above mean sea level) is what the
    estimator fuses, relative to the node's ground reference; pressure and temperature go to
    telemetry (NaN when the sensor does not give them)."""
    time_s: float
    pressure_alt_m: float
    pressure_pa: float = math.nan
    temperature_c: float = math.nan


class GnssFix(NamedTuple):
    """A GNSS receiver solution, stamped with the time it was delivered."""
    time_us: int
    fix_type: int                 # 0–1 none, 2 2D, 3 3D, …, as GPS_FIX_TYPE
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    vel_ned_mps: tuple
    h_acc_m: float                # 1σ horizontal position accuracy (inf: unknown)
    v_acc_m: float                # 1σ vertical position accuracy (inf: unknown)
    ground_speed_mps: float
    course_deg: float             # course over ground, 0–360 (NaN: unknown)
    satellites: int               # 255: unknown
    kind = KIND_GNSS


class BatteryReading(NamedTuple):
    """The power module: pack voltage, current drawn (NaN unknown), charge left 0–1 (NaN
    unknown); ``time_us`` is the autopilot clock when it arrived."""
    time_us: int
    voltage_v: float
    current_a: float
    remaining_frac: float
    kind = KIND_BATTERY


class GroundTruth(NamedTuple):
    """The simulator's true state (no real hardware has it)."""
    time_us: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    vel_ned_mps: tuple
    q_wxyz: tuple
    rates_frd_radps: tuple
    kind = KIND_TRUTH


class SensorRestart(NamedTuple):
    """The source's clock went back (by ``backstep_us``): a new simulator, not the old one."""
    time_us: int              # the autopilot clock the new source's first sample gets
    backstep_us: int
    kind = KIND_RESTART


class Hal:
    """A hardware backend: see the module docstring for the contract.

    Subclasses implement ``receive`` and ``write_actuators``; the others have defaults."""

    #: A MAVLink link to the vehicle side that also carries the node's heartbeat (the HIL
    #: simulator link), or None.
    link = None
    #: Proof-of-life messages without readings received so far (see the module docstring).
    beats = 0
    #: True when the sensors wait for each answer (a lockstep simulator): wall time the node
    #: takes between ticks is then invisible to the vehicle. Hardware: False.
    lockstep = False

    def fileno(self) -> int | None:
        """A file descriptor that becomes readable when a reading arrives, or None."""
        return None

    def readable(self) -> bool:
        """True if ``receive`` would return something now; must be cheap and not block."""
        return True

    def receive(self, max_reads: int = 1_000_000) -> list:
        """The readings that arrived since the last call (at most ``max_reads`` transport
        reads), oldest first, as ImuFrame / GnssFix / BatteryReading / GroundTruth."""
        raise NotImplementedError

    def write_actuators(self, time_us: int, motor_cmd, armed: bool) -> None:
        """Four motor commands in [0, 1] answering the IMU sample stamped ``time_us``."""
        raise NotImplementedError

    def describe(self) -> str:
        """One line for the start-up banner."""
        return type(self).__name__

    def close(self) -> None:
        pass
