"""The simulator process: physics, sensors and the PX4-style HIL link, in lockstep.

Per tick of simulated time (250 Hz): send HIL_SENSOR (and HIL_GPS, HIL_STATE_QUATERNION,
BATTERY_STATUS when due) for the present state; wait for the HIL_ACTUATOR_CONTROLS answering it
(lockstep) or take the latest one (free-running autopilot); advance the physics one tick.
Until the first actuator message arrives nothing advances, so a flight does not depend on how
long the autopilot took to start; the last HIL_SENSOR is repeated meanwhile.

An autopilot that stops answering is reported on stderr after ``autopilot_timeout_s`` of wall
time (and every half minute after), never waited for silently; the simulator then keeps
waiting for it, or a new one, as Gazebo and jMAVSim do in lockstep (the default: a restarted or
debugged autopilot carries on), or exits (``exit_on_autopilot_loss``: scripts and CI, where
nobody will come back). SIM_PAUSE_T holds the simulation at a simulated time (see ``_hold``).
"""
from __future__ import annotations

import gc
import math
import os
import select
import sys
import time
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from quadsitl.airframe import load_airframe
from quadsitl.earth import earth_field_ned_gauss
from quadsitl.geodesy import LocalTangentPlane
from quadsitl.rotation import dcm_from_quat
from simulator.battery import Battery
from simulator.control_link import ControlLink
from simulator.dynamics import (IU_CMD, IU_EFF, IU_FORCE, IU_TORQUE, IU_WIND, IX_POS, IX_QUAT,
                                IX_RATE, IX_ROTOR, IX_VEL, N_INPUT, N_STATE, Stepper,
                                derivative_function, resting_state)
from simulator.environment import Environment
from quadsitl.mavlink_fast import HIL_GPS, HIL_SENSOR, HIL_STATE_QUATERNION
from quadsitl.mavlink_udp import MavlinkUdp, parse_endpoint
from quadsitl.perf import PerfSamples
from quadsitl.ports import instance_ports
from simulator.pacer import Pacer
from simulator.params import SimParamStore
from simulator.rig import HoldingStand
from simulator.sensors.baro import Barometer
from simulator.sensors.gps import GpsReceiver
from simulator.sensors.imu import Imu
from simulator.sensors.mag import Magnetometer
from simulator.truth_record import TruthRecorder

# HIL_SENSOR.fields_updated groups (PX4's simulator interface): accel 0-2, gyro 3-5, mag 6-8,
# baro abs pressure 9, pressure altitude 11, temperature 12.
FIELDS_IMU = 0x3F
FIELDS_MAG = 0x1C0
FIELDS_BARO = (1 << 9) | (1 << 11) | (1 << 12)
DEFAULT_HOME = (47.397742, 8.545594, 488.0)  # PX4 SITL's default home (Zurich)
MODE_FLAG_ARMED = 128
# MAVLink has no component id for a simulator; one of the user range marks ours.
SIM_COMPONENT_ID = 51
SILENCE_REPEAT_S = 30.0   # wall time between reports of an autopilot still silent
EXIT_AUTOPILOT_LOST = 3   # the process's exit status when it gave up on a silent autopilot
U64_MASK = (1 << 64) - 1  # HIL time_usec is a u64: an origin near its end wraps, as a counter


@dataclass
class SimConfig:
    instance: int = 0
    airframe: str = "quad_x_450"
    home: tuple[float, float, float] = DEFAULT_HOME
    seed: int = 0
    speed: float | None = 1.0           # None = unpaced
    link: str | None = None             # default udpout:127.0.0.1:4560+i
    control_port: int | None = None     # default 14600+i
    sensor_rate_hz: float = 250.0
    physics_rate_hz: float = 1000.0
    compiled_physics: bool = True       # the RK4 step compiled to C (quadsitl.compiled_kernel)
    hil_state_rate_hz: float = 50.0    # PX4 asks for more with SET_MESSAGE_INTERVAL if it needs it
    battery_rate_hz: float = 5.0
    duration_s: float | None = None     # stop after this much simulated time
    resend_s: float = 0.2               # wall time before the last HIL_SENSOR is sent again
    spin_s: float = 0.0005              # busy-poll for the answer this long before sleeping
    params: dict[str, float] = field(default_factory=dict)
    initial_yaw_rad: float = 0.0
    truth_log: str | None = None        # every tick's full state (simulator.truth_record)
    autopilot_timeout_s: float = 5.0    # wall time without an answer before saying so
    exit_on_autopilot_loss: bool = False  # then exit instead of waiting
    quiet: bool = False                 # no notices on stdout (warnings still go to stderr)
    time_origin_us: int = 0             # added to every HIL time_usec sent (a u64, wraps)


@dataclass
class SimStats:
    ticks: int = 0
    resends: int = 0
    nonfinite_controls: int = 0
    touchdowns: int = 0
    last_touchdown_speed_mps: float = 0.0     # |v| at first foot contact
    last_touchdown_vz_mps: float = 0.0        # descent rate at first foot contact
    max_touchdown_speed_mps: float = 0.0


class SimulatorNode:
    def __init__(self, cfg: SimConfig):
        if not 0 <= cfg.time_origin_us <= U64_MASK:
            raise ValueError("the time origin must be a u64 (0 … 2^64 − 1 µs)")
        self.cfg = cfg
        self.af = load_airframe(cfg.airframe)
        self.store = SimParamStore()
        for name, value in cfg.params.items():
            self.store.set(name, value)
        seeds = np.random.SeedSequence(cfg.seed).spawn(5)
        rng = [np.random.default_rng(s) for s in seeds]
        self.ltp = LocalTangentPlane(*cfg.home)
        self.dt_us = int(round(1e6 / cfg.sensor_rate_hz))
        self.dt_s = self.dt_us * 1e-6
        substeps = max(1, int(round(cfg.physics_rate_hz / cfg.sensor_rate_hz)))
        self.stepper = Stepper(self.af, self.dt_s, substeps, compiled=cfg.compiled_physics)
        self.stepper.x[:] = resting_state(self.af, cfg.initial_yaw_rad)
        self.stepper.u[IU_EFF] = 1.0
        self.stand = HoldingStand(self.af, self.store)
        if self.stand.holding(0.0):
            self.stand.place(self.stepper.x)
            self.stepper.u[IU_FORCE], self.stepper.u[IU_TORQUE] = \
                self.stand.load(self.stepper.x)
        _, sf, _, _ = derivative_function(self.af)(self.stepper.x, self.stepper.u)
        self.stepper.specific_force_frd[:] = np.asarray(sf).ravel()
        self.imu = Imu(self.store, rng[0])
        self.mag = Magnetometer(self.store, rng[1], earth_field_ned_gauss(*cfg.home))
        self.baro = Barometer(self.store, rng[2])
        self.gps = GpsReceiver(self.store, rng[3], self.ltp)
        self.env = Environment(self.store, rng[4])
        self.battery = Battery(self.af, self.store)
        self.stats = SimStats()

        self.t_us = 0
        self.lockstep = True
        self.got_first_actuator = False
        self.armed = False
        self.motor_cmd = [0.0, 0.0, 0.0, 0.0]
        self._in_contact = True
        self._airborne_since_us = 0
        self._next_state_us = 0
        self._next_battery_us = 0
        self._next_status_us = 0
        self._next_truth_us = 0
        self._next_mag_us = 0
        self._next_baro_us = 0
        self._last_baro_us: int | None = None
        self._last_mag = [0.0, 0.0, 0.0]
        self._last_baro = (0.0, 0.0, 0.0)          # (pressure Pa, pressure altitude m, °C)
        self._start_pos = self.stepper.x[IX_POS].copy()
        self._hil_state_interval_us = (int(round(1e6 / cfg.hil_state_rate_hz))
                                       if cfg.hil_state_rate_hz > 0 else -1)
        self._last_sensor: tuple = ()

        sysid = 1 + cfg.instance
        ports = instance_ports(cfg.instance)
        kind, host, port = parse_endpoint(cfg.link or f"udpout:127.0.0.1:{ports.sim}")
        self.hil = MavlinkUdp(kind, host, port, sysid, SIM_COMPONENT_ID)
        cport = cfg.control_port if cfg.control_port is not None else ports.control
        self.control = ControlLink(MavlinkUdp("udpin", "127.0.0.1", cport, sysid,
                                              SIM_COMPONENT_ID), self.store)
        self.pacer = Pacer(cfg.speed)
        self.stop_requested = False
        self._poll_every = max(1, int(0.02 / self.dt_s))
        self.step_perf = PerfSamples()   # controls in → sensors out: the lockstep's share
        self._spin_s = cfg.spin_s if len(os.sched_getaffinity(0)) > 1 else 0.0
        if not cfg.autopilot_timeout_s > 0:
            raise ValueError("the autopilot timeout must be positive")
        self.exit_status = 0
        self._silence_reported = False
        self.truth = TruthRecorder(cfg.truth_log, N_STATE) if cfg.truth_log else None
        # The HIL link's clock: simulated time from this origin (PX4's HIL sources stamp from
        # their boot or the Unix epoch). Physics, control link and logs keep simulated time.
        self._origin_us = cfg.time_origin_us

    def hil_time_us(self, t_us: int) -> int:
        """The HIL time_usec of simulated time ``t_us``."""
        return (t_us + self._origin_us) & U64_MASK

    def sim_time_us(self, hil_us: int) -> int:
        """The simulated time of a HIL time_usec (an actuator answer's echo)."""
        return (hil_us - self._origin_us) & U64_MASK

    # ---- sensors out -------------------------------------------------------------------
    def _send_sensors(self) -> None:
        x = self.stepper.x
        accel, gyro = self.imu.sample(self.stepper.specific_force_frd, x[IX_RATE], self.dt_s)
        # Compass and barometer at their own rates, as real ones (and PX4's Gazebo models):
        # between their samples HIL_SENSOR repeats the last values with their bits clear.
        fields = FIELDS_IMU
        t_us = self.t_us
        if t_us >= self._next_mag_us:
            self._next_mag_us = _next_due(self._next_mag_us,
                                          int(round(1e6 / self.store.mag.rate_hz)), t_us)
            mag = self.mag.sample(dcm_from_quat(x[IX_QUAT].tolist()))   # floats: no numpy scalars
            if mag is not None:
                self._last_mag = mag
                fields |= FIELDS_MAG
        if t_us >= self._next_baro_us:
            self._next_baro_us = _next_due(self._next_baro_us,
                                           int(round(1e6 / self.store.baro.rate_hz)), t_us)
            since_s = (self.dt_s if self._last_baro_us is None
                       else (t_us - self._last_baro_us) * 1e-6)
            self._last_baro_us = t_us
            alt_amsl = self.cfg.home[2] - float(x[2])
            self._last_baro = self.baro.sample(alt_amsl, since_s)
            fields |= FIELDS_BARO
        mag = self._last_mag
        pressure_pa, pressure_alt_m, temp_c = self._last_baro
        sensor = (self.hil_time_us(t_us), accel[0], accel[1], accel[2],
                  gyro[0], gyro[1], gyro[2], mag[0], mag[1], mag[2], pressure_pa * 0.01, 0.0,
                  pressure_alt_m, temp_c, fields, 0)
        self._last_sensor = sensor

        # One datagram per tick, HIL_SENSOR last: an autopilot that runs its loop on HIL_SENSOR
        # has the tick's GPS, ground truth and battery already in hand.
        fix = self.gps.update(self.t_us, x[IX_POS], x[IX_VEL])
        if fix is not None:
            self.hil.queue_fast(HIL_GPS, *self._gps_values(fix))
        if self._hil_state_interval_us > 0 and self.t_us >= self._next_state_us:
            self._next_state_us = _next_due(self._next_state_us, self._hil_state_interval_us,
                                            self.t_us)
            self.hil.queue_fast(HIL_STATE_QUATERNION, *self._state_values())
        if self.t_us >= self._next_battery_us:
            self._next_battery_us = _next_due(self._next_battery_us,
                                              int(1e6 / self.cfg.battery_rate_hz), self.t_us)
            self.hil.queue(self._battery_message())
        self.hil.queue_fast(HIL_SENSOR, *sensor)
        self.hil.flush()

    # HIL_GPS and HIL_STATE_QUATERNION go out by the struct-level codec (quadsitl.mavlink_fast,
    # byte-identical to pymavlink's): their field values in pymavlink's constructor order.
    def _gps_values(self, fix) -> tuple:
        vn, ve, vd = fix.vel_ned_mps
        ground = math.hypot(vn, ve)
        cog = (int(round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100)) % 36000
               if ground > 0.1 else 65535)
        return (
            self.hil_time_us(self.t_us), fix.fix_type, int(round(fix.lat_deg * 1e7)),
            int(round(fix.lon_deg * 1e7)),
            int(round(fix.alt_amsl_m * 1000)), _u16(fix.h_acc_m * 100), _u16(fix.v_acc_m * 100),
            _u16(ground * 100), _i16(vn * 100), _i16(ve * 100), _i16(vd * 100), cog,
            fix.satellites, 0, 0)

    def _state_values(self) -> tuple:
        x = self.stepper.x.tolist()     # floats: numpy scalars cost more than the arithmetic
        lat, lon, alt = self.ltp.geodetic_from_ned(x[0], x[1], x[2])
        wn, we, wd = self.stepper.u[IU_WIND].tolist()
        an, ae, ad = x[3] - wn, x[4] - we, x[5] - wd
        airspeed = math.sqrt(an * an + ae * ae + ad * ad)
        k = 1000.0 / 9.80665
        fx, fy, fz = self.stepper.specific_force_frd.tolist()
        return (
            self.hil_time_us(self.t_us), x[6:10], x[10], x[11], x[12],
            int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
            _i16(x[3] * 100), _i16(x[4] * 100), _i16(x[5] * 100),
            _u16(airspeed * 100), _u16(airspeed * 100),
            _i16(fx * k), _i16(fy * k), _i16(fz * k))

    def _battery_message(self) -> mavlink2.MAVLink_battery_status_message:
        b = self.battery
        cells = self.af.battery.cells
        cell_mv = _u16(b.voltage_v / cells * 1000)
        voltages = [cell_mv] * cells + [65535] * (10 - cells)
        return mavlink2.MAVLink_battery_status_message(
            0, mavlink2.MAV_BATTERY_FUNCTION_ALL, mavlink2.MAV_BATTERY_TYPE_LIPO, 32767, voltages,
            _i16(b.current_a * 100), int(b.consumed_mah), int(b.consumed_j / 100),
            int(round(b.soc * 100)), 0, mavlink2.MAV_BATTERY_CHARGE_STATE_OK, [0, 0, 0, 0], 0, 0)

    # ---- link in -----------------------------------------------------------------------
    def _handle(self, msgs) -> bool:
        """Apply received messages; True if the controls answering the present tick arrived."""
        answered = False
        for m in msgs:
            t = m.get_type()
            if t == "HIL_ACTUATOR_CONTROLS":
                lockstep = bool(m.flags & 1)
                if lockstep and self.sim_time_us(m.time_usec) < self.t_us:
                    continue  # a stale answer to a repeated sensor message (our own time)
                self.lockstep = lockstep
                self.got_first_actuator = True
                self.armed = bool(m.mode & MODE_FLAG_ARMED)
                cmds = m.controls[0:4]
                clean = []
                for c in cmds:
                    if not math.isfinite(c):
                        self.stats.nonfinite_controls += 1
                        c = 0.0
                    clean.append(min(1.0, max(0.0, c)))
                self.motor_cmd = clean if self.armed else [0.0, 0.0, 0.0, 0.0]
                answered = True
            elif t == "COMMAND_LONG" and m.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
                self._set_message_interval(m)
            else:
                self.hil.counters.ignored_messages += 1
        return answered

    def _set_message_interval(self, m) -> None:
        result = mavlink2.MAV_RESULT_ACCEPTED
        if int(m.param1) == mavlink2.MAVLINK_MSG_ID_HIL_STATE_QUATERNION:
            interval = m.param2
            if interval == -1:
                self._hil_state_interval_us = -1
            elif interval == 0:
                self._hil_state_interval_us = int(round(1e6 / self.cfg.hil_state_rate_hz))
            elif interval > 0:
                self._hil_state_interval_us = max(self.dt_us, int(interval))
            else:
                result = mavlink2.MAV_RESULT_DENIED
        else:
            result = mavlink2.MAV_RESULT_UNSUPPORTED
        self.hil.send(mavlink2.MAVLink_command_ack_message(
            m.command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()))

    def _wait_for_controls(self) -> None:
        """Block (lockstep) until the answer to the present tick arrives; serve the control link.

        One select and one recv per tick on the hot path: at thousands of ticks per second the
        system calls, not the Python, set the pace.
        """
        if not self.lockstep and self.got_first_actuator:
            self._handle(self.hil.receive())
            return
        if self._spin_s > 0.0 and self._spin_for_controls():
            return
        waiting_since = last_send = time.monotonic()  # link timers, not simulated time
        next_report_s = self.cfg.autopilot_timeout_s
        hil_sock, ctl_sock = self.hil.sock, self.control.link.sock
        fds = [hil_sock, ctl_sock]
        while not self.stop_requested:
            ready, _, _ = select.select(fds, [], [], 0.05)
            if hil_sock in ready and self._handle(self.hil.receive(max_datagrams=1)):
                if self._silence_reported:
                    self._answered_again(time.monotonic() - waiting_since)
                if self.lockstep or not self.got_first_actuator:
                    return
            if not self.lockstep and self.got_first_actuator:
                return
            if ctl_sock in ready:
                self.control.poll()
            now = time.monotonic()
            if not ready and now - last_send > self.cfg.resend_s:
                last_send = now
                self.stats.resends += 1
                self.hil.queue_fast(HIL_SENSOR, *self._last_sensor)
                self.hil.flush()
            if now - waiting_since >= next_report_s:
                next_report_s += SILENCE_REPEAT_S
                self._autopilot_silent(now - waiting_since)

    def _autopilot_silent(self, silent_s: float) -> None:
        """No answer for ``silent_s`` of wall time: say so; exit if so configured and the
        autopilot had answered before (one still starting up is waited for)."""
        self._silence_reported = True
        host, port = self.hil.peer or ("?", 0)
        who = (f"autopilot silent for {silent_s:.0f} s at t={self.t_us * 1e-6:.3f} s"
               if self.got_first_actuator else
               f"no autopilot has answered for {silent_s:.0f} s")
        what = f"(no HIL_ACTUATOR_CONTROLS; HIL_SENSOR goes to {host}:{port})"
        if self.cfg.exit_on_autopilot_loss and self.got_first_actuator:
            print(f"simulator: {who} {what} — exiting", file=sys.stderr, flush=True)
            self.exit_status = EXIT_AUTOPILOT_LOST
            self.stop_requested = True
        else:
            print(f"simulator: {who} {what} — waiting", file=sys.stderr, flush=True)

    def _answered_again(self, silent_s: float) -> None:
        self._silence_reported = False
        print(f"simulator: autopilot answering again after {silent_s:.1f} s silent, "
              f"at t={self.t_us * 1e-6:.3f} s", file=sys.stderr, flush=True)

    # ---- pause ---------------------------------------------------------------------------
    def _pause_due(self) -> bool:
        at_s = self.store.run.pause_at_s
        return at_s > 0.0 and self.t_us >= round(at_s * 1e6)

    def _hold(self) -> None:
        """SIM_PAUSE_T reached, this tick's answer in: hold until the parameter moves on.

        The control link is served meanwhile; the autopilot gets no sensor data, and its clock
        stops with ours, so whatever a ground station makes it do now (arm, start a mission)
        acts from the next tick on — the same tick at every speed factor. A HEARTBEAT on the
        HIL link once a wall second tells it its simulator is alive, only paused; answers it
        sends meanwhile answer nothing (the tick's answer is in) and are dropped."""
        if not self.cfg.quiet:
            print(f"simulator: paused at t={self.t_us * 1e-6:.3f} s (SIM_PAUSE_T); set it to 0 "
                  "or later to go on", flush=True)
        beat = mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_GENERIC, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink2.MAV_STATE_STANDBY, 3)
        hil_sock, ctl_sock = self.hil.sock, self.control.link.sock
        next_beat = 0.0
        while not self.stop_requested and self._pause_due():
            now = time.monotonic()   # link timer
            if now >= next_beat:
                next_beat = now + 1.0
                self.hil.send(beat)
                # the status (PAUSED 1) once a wall second too: a station that first speaks
                # after the pause began must still hear it
                self.control.publish(self.t_us // 1000, self.status_values())
            ready, _, _ = select.select([hil_sock, ctl_sock], [], [], 0.05)
            if ctl_sock in ready:
                self.control.poll()
            if hil_sock in ready:
                self._handle([m for m in self.hil.receive()
                              if m.get_type() != "HIL_ACTUATOR_CONTROLS"])
        self.pacer.reset()   # a pause is not lag to catch up on
        if not self.cfg.quiet and not self.stop_requested:
            print(f"simulator: resumed at t={self.t_us * 1e-6:.3f} s", flush=True)

    def _spin_for_controls(self) -> bool:
        """Poll briefly before sleeping: waking a process on another core costs far more than
        the answer usually takes (measured in bench/sim_speed.py). Only with a core to spare."""
        deadline = time.perf_counter() + self._spin_s
        hil = self.hil
        while time.perf_counter() < deadline:
            if not hil.readable():
                continue
            msgs = hil.receive(max_datagrams=1)
            if msgs and self._handle(msgs) and (self.lockstep or not self.got_first_actuator):
                return True
        return False

    # ---- physics -----------------------------------------------------------------------
    def _advance(self) -> None:
        s = self.stepper
        t_s = self.t_us * 1e-6
        wind = self.env.wind_ned_mps(self.dt_s)
        force, torque = self.env.disturbance(t_s)
        if self.stand.holding(t_s):
            f_stand, t_stand = self.stand.load(s.x)
            force = [a + b for a, b in zip(force, f_stand)]
            torque = [a + b for a, b in zip(torque, t_stand)]
        p = self.store.propulsion
        # The whole input in one write: IU_CMD … IU_EFF follow each other in this order.
        s.u[:] = (*self.motor_cmd, *wind, *force, *torque,
                  p.motor1_eff, p.motor2_eff, p.motor3_eff, p.motor4_eff)
        v_before = s.x[IX_VEL].copy()
        s.step()
        self.t_us += self.dt_us
        self.stats.ticks += 1
        if self.truth is not None:
            self.truth.write(self.t_us, s.x.tolist(), self.motor_cmd)
        contact = s.penetration_m > 0.0
        if contact and not self._in_contact:
            # Feet bounce on touchdown; count a new touchdown only after ≥ 0.2 s in the air.
            if self.t_us - self._airborne_since_us >= 200_000:
                self.stats.touchdowns += 1
                self.stats.last_touchdown_speed_mps = float(np.linalg.norm(v_before))
                self.stats.last_touchdown_vz_mps = float(v_before[2])
                self.stats.max_touchdown_speed_mps = max(self.stats.max_touchdown_speed_mps,
                                                         self.stats.last_touchdown_speed_mps)
        elif not contact and self._in_contact:
            self._airborne_since_us = self.t_us
        self._in_contact = contact

    def _while_autopilot_computes(self) -> None:
        """Bookkeeping of the tick just sent that the sensor message does not need: done
        while the autopilot computes its answer, off the lockstep's critical path."""
        p = self.store.propulsion
        self.battery.update(self.stepper.x[IX_ROTOR].tolist(),
                            (p.motor1_eff, p.motor2_eff, p.motor3_eff, p.motor4_eff), self.dt_s)
        if self.stats.ticks % self._poll_every == 0:
            self.control.poll()
        truth_hz = self.store.report.truth_rate_hz
        if truth_hz > 0 and self.t_us >= self._next_truth_us:
            self._next_truth_us = _next_due(self._next_truth_us, int(1e6 / truth_hz), self.t_us)
            x = self.stepper.x
            self.control.publish_truth(self.t_us // 1000, x[IX_POS] - self._start_pos, x[IX_VEL])
        if self.t_us >= self._next_status_us:
            self._next_status_us = self.t_us + 1_000_000
            self.control.publish(self.t_us // 1000, self.status_values())

    def status_values(self) -> dict[str, float]:
        x = self.stepper.x
        return {
            "TIME_S": self.t_us * 1e-6,
            "GND": 1.0 if self._in_contact else 0.0,
            "TD_CNT": float(self.stats.touchdowns),
            "TD_SPD": self.stats.last_touchdown_speed_mps,
            "TD_VZ": self.stats.last_touchdown_vz_mps,
            "TD_MAX": self.stats.max_touchdown_speed_mps,
            "ALT_M": -float(x[2]),
            "BAT_PCT": self.battery.soc * 100.0,
            "BAD_DGRAM": float(self.hil.counters.bad_datagrams
                               + self.control.link.counters.bad_datagrams),
            "PAUSED": 1.0 if self._pause_due() else 0.0,
        }

    def run(self) -> SimStats:
        # Everything built so far lives for the whole run: keep the cyclic collector from
        # re-scanning it at every full collection (those scans were the p99 cycle times).
        gc.collect()
        gc.freeze()
        end_us = None if self.cfg.duration_s is None else int(self.cfg.duration_s * 1e6)
        stepped_at = None
        try:
            while not self.stop_requested:
                if end_us is not None and self.t_us >= end_us:
                    break
                self._send_sensors()
                if stepped_at is not None:  # perf counter: instrumentation, not simulation
                    self.step_perf.append(time.perf_counter() - stepped_at)
                self._while_autopilot_computes()
                self._wait_for_controls()
                if self._pause_due() and not self.stop_requested:
                    self._hold()
                if self.stop_requested:
                    break
                self.pacer.wait_until((self.t_us + self.dt_us) * 1e-6)
                stepped_at = time.perf_counter()
                self._advance()
        finally:
            self.hil.close()
            self.control.link.close()
            if self.truth is not None:
                self.truth.close()
        return self.stats


assert (IU_CMD.stop, IU_WIND.stop, IU_FORCE.stop, IU_TORQUE.stop, IU_EFF.stop) == \
    (IU_WIND.start, IU_FORCE.start, IU_TORQUE.start, IU_EFF.start, N_INPUT)   # _advance


def _next_due(due_us: int, interval_us: int, now_us: int) -> int:
    """Next send time on the message's own schedule, so a rate off the tick grid averages out."""
    due_us += interval_us
    return due_us if due_us > now_us else now_us + interval_us


def _i16(v: float) -> int:
    return int(max(-32767, min(32767, round(float(v)))))


def _u16(v: float) -> int:
    return int(max(0, min(65534, round(float(v)))))
