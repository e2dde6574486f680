"""The autopilot process: HIL sensors in, estimator → modes → controller → motors out.

The node is the thin layer: it owns the sockets and the schedule, converts MAVLink to the pure
components' dataclasses (SI units, NED/FRD) and back, and keeps time from HIL_SENSOR.time_usec.
Every HIL_SENSOR is answered by exactly one HIL_ACTUATOR_CONTROLS stamped with its time
(lockstep flag set), computed from that very sample.
"""
from __future__ import annotations

import gc
import math
import os
import select
import time
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from autopilot import telemetry
from autopilot.commander import Commander, HealthReport, Outcome, Result
from autopilot.control.cascade import CascadedPid, TrajectorySetpoint, VehicleState
from autopilot.estimator import BaroSample, Ekf, EkfParams, GpsSample, ImuSample, MagSample
from autopilot.land_detector import LandDetector
from autopilot.modes import FlightMode
from autopilot.navigator import Navigator
from autopilot.param_protocol import ParamProtocol
from autopilot.vehicle_params import CommanderParams, LandDetectorParams, NavigationParams
from quadsitl.airframe import GRAVITY_MPS2, load_airframe
from quadsitl.earth import earth_field_ned_gauss
from quadsitl.geodesy import LocalTangentPlane
from quadsitl.mavlink_udp import MavlinkUdp, parse_endpoint
from quadsitl.paramspec import ParamStore
from quadsitl.rotation import euler_from_quat

MAV_COMP_ID_AUTOPILOT1 = 1
ACTUATOR_MODE_ARMED = 1 + 128   # HIL_ACTUATOR_CONTROLS.mode: custom mode enabled (+ armed)
IDLE_COMMAND = 0.1              # armed on the ground: props turn slowly, as PX4's idle PWM
POSITION_VALID_STD_M = 2.0      # horizontal 1σ below which the local position is usable


@dataclass
class ApConfig:
    instance: int = 0
    airframe: str = "quad_x_450"
    sim: str | None = None                    # default udpin:127.0.0.1:4560+i
    gcs_bind: str = "127.0.0.1"
    gcs_remote: tuple[str, int] = ("127.0.0.1", 14550)
    api_remote: tuple[str, int] | None = None  # default 127.0.0.1:14540+i
    params: dict[str, float] | None = None
    spin_s: float = 0.0005                    # busy-poll for the next sensor message this long


# Stream rates in Hz of simulated time, per link (PX4's "normal" GCS and "onboard" API sets).
GCS_STREAMS = {"HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "ATTITUDE": 20.0,
               "GLOBAL_POSITION_INT": 5.0, "LOCAL_POSITION_NED": 5.0, "HOME_POSITION": 0.5}
API_STREAMS = {"HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 5.0, "ATTITUDE": 50.0,
               "GLOBAL_POSITION_INT": 50.0, "LOCAL_POSITION_NED": 30.0, "HOME_POSITION": 0.5}
BUILDERS = {"HEARTBEAT": telemetry.heartbeat, "SYS_STATUS": telemetry.sys_status,
            "EXTENDED_SYS_STATE": telemetry.extended_sys_state, "ATTITUDE": telemetry.attitude,
            "GLOBAL_POSITION_INT": telemetry.global_position_int,
            "LOCAL_POSITION_NED": telemetry.local_position_ned,
            "HOME_POSITION": telemetry.home_position}


class Stream:
    """Periodic messages of one link, scheduled in simulated time."""

    def __init__(self, link: MavlinkUdp, rates_hz: dict[str, float]):
        self.link = link
        self.interval_us = {name: int(round(1e6 / hz)) for name, hz in rates_hz.items()}
        self.due_us = dict.fromkeys(rates_hz, 0)

    def emit(self, snapshot: telemetry.Snapshot) -> None:
        now = snapshot.time_us
        for name, due in self.due_us.items():
            if now >= due:
                interval = self.interval_us[name]
                self.due_us[name] = due + interval if due + interval > now else now + interval
                msg = BUILDERS[name](snapshot)
                if msg is not None:
                    self.link.queue(msg)


class AutopilotNode:
    def __init__(self, cfg: ApConfig):
        self.cfg = cfg
        self.af = load_airframe(cfg.airframe)
        self.sysid = 1 + cfg.instance
        self.cascade = CascadedPid(self.af)
        c = self.cascade
        self.store = ParamStore({
            "nav": NavigationParams, "commander": CommanderParams,
            "land": LandDetectorParams, "ekf": EkfParams,
            "pos": type(c.position.params), "att": type(c.attitude.params),
            "rate": type(c.rate.params), "mixer": type(c.mixer.params),
            "cascade": type(c.params),
        })
        # Controllers may derive defaults from the airframe (hover thrust): start from theirs.
        self.store.pos = c.position.params
        self.store.att, self.store.rate = c.attitude.params, c.rate.params
        self.store.mixer, self.store.cascade = c.mixer.params, c.params
        for name, value in (cfg.params or {}).items():
            self.store.set(name, value)
        self.params = ParamProtocol(self.store, self._param_changed)
        self.ekf = Ekf(self.store.ekf)
        self.commander = Commander(self.store.commander)
        self.land_detector = LandDetector(self.store.land)
        self.navigator = Navigator(self.store.nav)
        self._apply_params()

        kind, host, port = parse_endpoint(cfg.sim or f"udpin:127.0.0.1:{4560 + cfg.instance}")
        self.sim = MavlinkUdp(kind, host, port, self.sysid, MAV_COMP_ID_AUTOPILOT1)
        self.gcs = MavlinkUdp("udpin", cfg.gcs_bind, 18570 + cfg.instance, self.sysid,
                              MAV_COMP_ID_AUTOPILOT1, default_peer=cfg.gcs_remote)
        self.api = MavlinkUdp("udpin", cfg.gcs_bind, 14580 + cfg.instance, self.sysid,
                              MAV_COMP_ID_AUTOPILOT1,
                              default_peer=cfg.api_remote or ("127.0.0.1", 14540 + cfg.instance))
        self.streams = [Stream(self.gcs, GCS_STREAMS), Stream(self.api, API_STREAMS),
                        Stream(self.sim, {"HEARTBEAT": 1.0})]
        self.stop_requested = False
        self._spin_s = cfg.spin_s if len(os.sched_getaffinity(0)) > 1 else 0.0

        self.time_us = 0
        self._last_sensor_us: int | None = None
        self.ltp: LocalTangentPlane | None = None
        self._baro_ref_m: float | None = None
        self._baro_ref_samples: list[float] = []
        self._gps_ok = False
        self._last_gps_us = -10**12
        self._last_mag_us = -10**12
        self._last_accel_us = -10**12
        self._last_gyro_us = -10**12
        self._truth = None
        self._battery = (0.0, 0.0, -1)
        self.home: tuple | None = None
        self._thrust_n = 0.0
        self._setpoint = TrajectorySetpoint()
        self.state = VehicleState((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0),
                                  (0.0, 0.0, 0.0))
        self.motor_cmd = (0.0, 0.0, 0.0, 0.0)
        self.ticks = 0
        self.cycle_s: list[float] = []
        self._converged_until_us = -1
        self._next_health_us = 0

    # ---- parameters -----------------------------------------------------------------------
    def _apply_params(self) -> None:
        s = self.store
        self.ekf.set_params(s.ekf)
        self.commander.params = s.commander
        self.land_detector.params = s.land
        self.navigator.params = s.nav
        self.cascade.position.params = s.pos
        self.cascade.attitude.params = s.att
        self.cascade.rate.params = s.rate
        self.cascade.mixer.params = s.mixer
        self.cascade.params = s.cascade

    def _param_changed(self, name: str) -> None:
        self._apply_params()

    # ---- sensors --------------------------------------------------------------------------
    def _on_gps(self, m) -> None:
        if m.fix_type < 3:
            self._gps_ok = False
            return
        lat, lon, alt = m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3
        if self.ltp is None:
            # The local frame's origin is the first 3D fix, as PX4's EKF origin.
            self.ltp = LocalTangentPlane(lat, lon, alt)
            self.ekf.set_earth_field(earth_field_ned_gauss(lat, lon, alt))
        n, e, d = self.ltp.ned_from_geodetic(lat, lon, alt)
        self._gps_ok = m.satellites_visible >= 6
        self._last_gps_us = self.time_us
        self.ekf.fuse_gps(GpsSample(self.time_us * 1e-6, (n, e, d),
                                    (m.vn * 0.01, m.ve * 0.01, m.vd * 0.01),
                                    m.eph * 0.01, m.epv * 0.01, m.fix_type,
                                    m.satellites_visible))

    def _on_sensor(self, m) -> None:
        # Compute time per cycle, as PX4's perf counters: instrumentation, not control input.
        started = time.perf_counter()
        self._on_sensor_timed(m)
        self.cycle_s.append(time.perf_counter() - started)
        if len(self.cycle_s) > 200_000:
            del self.cycle_s[:100_000]

    def cycle_percentiles_us(self) -> tuple[float, float]:
        if not self.cycle_s:
            return float("nan"), float("nan")
        a = np.asarray(self.cycle_s) * 1e6
        return float(np.percentile(a, 50)), float(np.percentile(a, 99))

    def _on_sensor_timed(self, m) -> None:
        t_us = m.time_usec
        dt_s = 0.004 if self._last_sensor_us is None else (t_us - self._last_sensor_us) * 1e-6
        if dt_s <= 0.0:
            # A repeated sensor message (the simulator resends while it waits): answer it again.
            self._send_actuators(t_us)
            return
        self._last_sensor_us = t_us
        self.time_us = t_us
        t_s = t_us * 1e-6
        f = m.fields_updated
        if f & 0x07 == 0x07:
            self._last_accel_us = t_us
        if f & 0x38 == 0x38:
            self._last_gyro_us = t_us
        self.ekf.update_imu(ImuSample(t_s, (m.xacc, m.yacc, m.zacc),
                                      (m.xgyro, m.ygyro, m.zgyro)), dt_s)
        if f & 0x1C0 == 0x1C0:
            self._last_mag_us = t_us
            self.ekf.fuse_mag(MagSample(t_s, (m.xmag, m.ymag, m.zmag)))
        if f & (1 << 11):
            if self._baro_ref_m is None:
                self._baro_ref_samples.append(m.pressure_alt)
                if len(self._baro_ref_samples) >= 50:
                    self._baro_ref_m = float(np.mean(self._baro_ref_samples))
            else:
                self.ekf.fuse_baro(BaroSample(t_s, m.pressure_alt - self._baro_ref_m))
        self._control(dt_s, f)
        self._send_actuators(t_us)
        self._emit_telemetry()
        self.ticks += 1

    def _estimate(self, out) -> VehicleState:
        if self.store.commander.use_ground_truth and self._truth is not None and self.ltp:
            tr = self._truth
            n, e, d = self.ltp.ned_from_geodetic(tr.lat * 1e-7, tr.lon * 1e-7, tr.alt * 1e-3)
            return VehicleState((n, e, d), (tr.vx * 0.01, tr.vy * 0.01, tr.vz * 0.01),
                                tuple(tr.attitude_quaternion),
                                (tr.rollspeed, tr.pitchspeed, tr.yawspeed))
        return VehicleState(tuple(out.pos_ned_m.tolist()), tuple(out.vel_ned_mps.tolist()),
                            tuple(out.q_wxyz.tolist()), tuple(out.rates_frd_radps.tolist()))

    def _update_health(self, out) -> None:
        """Sensor and estimator health for the pre-arm checks and SYS_STATUS, at 10 Hz."""
        ekf_status = self.ekf.status()
        # Convergence as a pre-arm check, with hold-off: a variance hovering at its threshold
        # must not make "ready to arm" flicker.
        if ekf_status.converged and self.ltp is not None:
            self._converged_until_us = self.time_us + 2_000_000
        converged = self.time_us < self._converged_until_us
        truth_ok = bool(self.store.commander.use_ground_truth and self._truth is not None
                        and self.ltp)
        pos_std = out.pos_std_ned_m
        position_ok = truth_ok or (out.flags.aligned and out.flags.gps_aided
                                   and float(max(pos_std[0], pos_std[1])) < POSITION_VALID_STD_M)
        self.commander.health = HealthReport(
            gyro_ok=self.time_us - self._last_gyro_us < 100_000,
            accel_ok=self.time_us - self._last_accel_us < 100_000,
            mag_ok=self.time_us - self._last_mag_us < 500_000,
            baro_ok=self._baro_ref_m is not None,
            gps_ok=self._gps_ok and self.time_us - self._last_gps_us < 1_000_000,
            estimator_ok=converged or truth_ok, position_ok=position_ok)

    def _control(self, dt_s: float, fields: int) -> None:
        out = self.ekf.output()
        self.state = state = self._estimate(out)
        if self.time_us >= self._next_health_us:
            self._next_health_us = self.time_us + 100_000
            self._update_health(out)
        hover_n = self.af.body.mass_kg * GRAVITY_MPS2
        armed = self.commander.armed
        landed = self.land_detector.update(armed, self._thrust_n, hover_n, state.vel_ned_mps,
                                           state.rates_frd_radps, dt_s)
        mode_before = self.commander.mode
        self.commander.update(landed, self.navigator.takeoff_reached(state), dt_s)
        if self.commander.mode != mode_before:
            self.navigator.enter(self.commander.mode, state)
        for text in self.commander.take_events():
            self.statustext(text)
        armed = self.commander.armed
        sp = self.navigator.update(self.commander.mode, dt_s)
        self._setpoint = sp
        st = self.cascade.update(state, sp, dt_s, landed=landed, armed=armed)
        if armed and landed and self.commander.mode != FlightMode.TAKEOFF:
            # On the ground with nothing asking to climb: idle, as PX4 does, not hover thrust.
            self.motor_cmd = (IDLE_COMMAND,) * 4
            self._thrust_n = 4 * self.af.max_rotor_thrust_n * IDLE_COMMAND ** 2
        else:
            self.motor_cmd = st.motor_cmd
            self._thrust_n = st.position.thrust_sp_n if armed else 0.0

    def _send_actuators(self, t_us: int) -> None:
        armed = self.commander.armed
        cmds = [c if math.isfinite(c) else 0.0 for c in self.motor_cmd] if armed else [0.0] * 4
        self.sim.queue(mavlink2.MAVLink_hil_actuator_controls_message(
            t_us, cmds + [0.0] * 12, ACTUATOR_MODE_ARMED if armed else 1, 1))
        self.sim.flush()

    # ---- telemetry -------------------------------------------------------------------------
    def snapshot(self) -> telemetry.Snapshot:
        st = self.state
        roll, pitch, yaw = euler_from_quat(st.q_wxyz)
        if self.ltp is not None:
            lat, lon, alt = self.ltp.geodetic_from_ned(*st.pos_ned_m)
        else:
            lat = lon = alt = 0.0
        present = (telemetry.SENSOR_GYRO | telemetry.SENSOR_ACCEL | telemetry.SENSOR_MAG
                   | telemetry.SENSOR_BARO | telemetry.SENSOR_GPS)
        h = self.commander.health
        healthy = ((telemetry.SENSOR_GYRO if h.gyro_ok else 0)
                   | (telemetry.SENSOR_ACCEL if h.accel_ok else 0)
                   | (telemetry.SENSOR_MAG if h.mag_ok else 0)
                   | (telemetry.SENSOR_BARO if h.baro_ok else 0)
                   | (telemetry.SENSOR_GPS if h.gps_ok else 0)
                   | (telemetry.SENSOR_AHRS if h.estimator_ok else 0))
        prearm_ok = h.prearm_failure() == ""
        status = (mavlink2.MAV_STATE_ACTIVE if self.commander.armed else mavlink2.MAV_STATE_STANDBY)
        v, a, pct = self._battery
        return telemetry.Snapshot(
            self.time_us, self.commander.armed, self.commander.mode, self.land_detector.landed,
            st.pos_ned_m, st.vel_ned_mps, roll, pitch, yaw, st.rates_frd_radps, st.q_wxyz,
            lat, lon, alt, self.home, present, healthy, prearm_ok, v, a, pct, status)

    def _emit_telemetry(self) -> None:
        snap = None
        for stream in self.streams:
            if any(self.time_us >= due for due in stream.due_us.values()):
                snap = snap or self.snapshot()
                stream.emit(snap)
        self.gcs.flush()
        self.api.flush()
        self.sim.flush()

    def statustext(self, text: str, severity: int = mavlink2.MAV_SEVERITY_INFO) -> None:
        for link in (self.gcs, self.api):
            link.queue(telemetry.statustext(text, severity))

    # ---- commands --------------------------------------------------------------------------
    def _set_home(self) -> None:
        if self.ltp is None:
            return
        n, e, d = self.state.pos_ned_m
        lat, lon, alt = self.ltp.geodetic_from_ned(n, e, d)
        self.home = (lat, lon, alt, n, e, d)
        for link in (self.gcs, self.api):
            link.queue(telemetry.home_position(self.snapshot()))

    def _command(self, link: MavlinkUdp, m) -> None:
        cmd = m.command
        p = [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7]
        landed = self.land_detector.landed
        if cmd == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            force = p[1] == 21196.0
            if p[0] == 1.0:
                out = self.commander.arm(landed, force)
                if out.result == Result.ACCEPTED:
                    self._set_home()
            elif p[0] == 0.0:
                out = self.commander.disarm(landed, force)
            else:
                out = Outcome(Result.DENIED, "param1 must be 0 or 1")
        elif cmd == mavlink2.MAV_CMD_NAV_TAKEOFF:
            out = self._takeoff(p[6])
        elif cmd == mavlink2.MAV_CMD_NAV_LAND:
            out = self.commander.land()
            if out.result == Result.ACCEPTED:
                self.navigator.enter(FlightMode.LAND, self.state)
        elif cmd == mavlink2.MAV_CMD_DO_SET_MODE:
            mode = FlightMode.from_main_sub(int(p[1]), int(p[2]))
            before = self.commander.mode
            out = self.commander.set_mode(mode)
            if out.result == Result.ACCEPTED and mode != before:
                if mode == FlightMode.TAKEOFF:
                    out = self._takeoff(float("nan"))
                else:
                    self.navigator.enter(mode, self.state)
        else:
            out = Outcome(Result.UNSUPPORTED)
        for text in self.commander.take_events():
            self.statustext(text)
        if out.result != Result.ACCEPTED and out.reason:
            self.statustext(out.reason, mavlink2.MAV_SEVERITY_WARNING)
        link.queue(telemetry.command_ack(cmd, int(out.result), m.get_srcSystem(),
                                         m.get_srcComponent()))

    def _takeoff(self, alt_amsl_m: float) -> Outcome:
        if self.home is None:
            return Outcome(Result.TEMPORARILY_REJECTED, "Takeoff denied: no home position")
        if math.isfinite(alt_amsl_m):
            target_z = self.home[5] - (alt_amsl_m - self.home[2])
        else:
            target_z = self.home[5] - self.store.nav.takeoff_alt_m
        out = self.commander.takeoff()
        if out.result == Result.ACCEPTED:
            self.navigator.enter(FlightMode.TAKEOFF, self.state, takeoff_target_z_m=target_z)
        return out

    def _handle_gcs(self, link: MavlinkUdp) -> None:
        for m in link.receive():
            t = m.get_type()
            if t in ("COMMAND_LONG", "COMMAND_INT"):
                if m.target_system in (0, self.sysid) and m.target_component in (0, 1):
                    if t == "COMMAND_INT":
                        m.param5, m.param6, m.param7 = m.x, m.y, m.z
                    self._command(link, m)
            elif t.startswith("PARAM_"):
                if getattr(m, "target_system", self.sysid) in (0, self.sysid):
                    replies, warnings = self.params.handle(m)
                    for r in replies:
                        link.queue(r)
                    for w in warnings:
                        link.queue(telemetry.statustext(w, mavlink2.MAV_SEVERITY_WARNING))
            else:
                link.counters.ignored_messages += 1
        link.flush()

    def _handle_sim(self, msgs) -> None:
        for m in msgs:
            t = m.get_type()
            if t == "HIL_SENSOR":
                self._on_sensor(m)
            elif t == "HIL_GPS":
                self._on_gps(m)
            elif t == "HIL_STATE_QUATERNION":
                self._truth = m
            elif t == "BATTERY_STATUS":
                cells = [v for v in m.voltages if v != 65535]
                self._battery = (sum(cells) * 1e-3, m.current_battery * 0.01, m.battery_remaining)
            else:
                self.sim.counters.ignored_messages += 1

    # ---- main loop -------------------------------------------------------------------------
    def _spin_for_sim(self) -> bool:
        """Poll briefly for the simulator: in lockstep its answer comes within a tick's
        compute, and waking a sleeping process on another core costs more than that."""
        deadline = time.perf_counter() + self._spin_s
        while time.perf_counter() < deadline:
            msgs = self.sim.receive(max_datagrams=1)
            if msgs:
                self._handle_sim(msgs)
                return True
        return False

    def run(self) -> None:
        # Everything built so far lives for the whole run: keep the cyclic collector from
        # re-scanning it at every full collection (those scans were the p99 cycle times).
        gc.collect()
        gc.freeze()
        socks = [self.sim.sock, self.gcs.sock, self.api.sock]
        last_hello = 0.0
        try:
            while not self.stop_requested:
                timeout = 0.05
                if self._spin_s > 0.0 and self._spin_for_sim():
                    timeout = 0.0  # the next sensor message is due soon: poll, don't sleep
                ready, _, _ = select.select(socks, [], [], timeout)
                if self.sim.sock in ready:
                    self._handle_sim(self.sim.receive())
                if self.gcs.sock in ready:
                    self._handle_gcs(self.gcs)
                if self.api.sock in ready:
                    self._handle_gcs(self.api)
                if not ready and timeout > 0.0 and time.monotonic() - last_hello > 1.0:
                    # No simulated time is passing (simulator absent or waiting): keep the
                    # links alive on wall time — a link timer, and the udpout first word.
                    last_hello = time.monotonic()
                    for link in (self.sim, self.gcs, self.api):
                        link.send(telemetry.heartbeat(self.snapshot()))
        finally:
            for link in (self.sim, self.gcs, self.api):
                link.close()
