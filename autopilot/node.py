"""The autopilot process: sensors in, estimator → modes → controller → motors out.

The node is the thin layer and the scheduler: it owns the ground-station sockets and the
schedule, and keeps time from the IMU samples' timestamps. Sensors and motors are behind one
hardware abstraction (``autopilot.hal``; by default its MAVLink-HIL backend, which holds every
HIL message's decoding and scaling): readings arrive as SI dataclasses, and every IMU sample is
answered by exactly one ``write_actuators`` stamped with its time (over HIL: one
HIL_ACTUATOR_CONTROLS with the lockstep flag), computed from that very sample.

Each stage of the cycle is timed with a pair of ``perf_counter`` stamps (PX4's perf counters,
instrumentation only): ``timing_rows`` is the timing-budget table the process prints at exit.
"""
from __future__ import annotations

import dataclasses
import gc
import math
import os
import select
import sys
import time
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.dialects.v20 import development as mavlink_dev

from autopilot import ftp_server, link_guard, standard_modes, telemetry
from autopilot.commands import PX4_VERSION, CommandHandler
from autopilot.flight_recording import FlightRecording
from autopilot.flightlog.recorder import LOG_QUEUE_ITEMS
from autopilot.manual_control import ManualControlParams
from autopilot.offboard import OffboardParams, elapsed_on_link_s
from autopilot.pilot_inputs import EXTERNAL_MODES, PilotInputs, climbing
from autopilot.mission import MissionProtocol, MissionStore, MissionStoreError
from autopilot.mission_executor import MissionExecutor
from autopilot.streams import (API_RATES_HZ, BUILDERS, GCS_RATES_HZ, MSG_IDS, SIM_RATES_HZ, Stream,
                               TelemetryParams)
from autopilot.calibration import GyroCalParams
from autopilot.commander import NO_POSITION_MODES, Commander, HealthReport, Outcome, Result
from autopilot.control.cascade import (AttitudeOverride, CascadedPid, TrajectorySetpoint,
                                       VehicleState)
from autopilot.control.composite import CompositeParams
from autopilot.control.dmc import DmcParams
from autopilot.control.hover_thrust_estimator import HoverThrustEstimatorParams
from autopilot.control.oscillation_guard import OscillationGuardParams
from autopilot.control.nmpc import NmpcParams
from autopilot.control.registry import (CONTROLLER_NAMES, ControllerRegistry,
                                        ControllerSelectParams)
from autopilot.estimator import BaroSample, Ekf, EkfParams, GpsSample
from autopilot.failsafe import Action, Failsafe, FailsafeInputs, FailsafeParams
from autopilot.geofence import Geofence, zones_from_items
from autopilot.hover_learning import HoverLearning
from autopilot.motor_monitor import MotorMonitor
from autopilot.land_detector import LandDetector
from autopilot.link_health import RxReport
from autopilot.modes import FlightMode
from autopilot.navigator import Navigator
from autopilot.param_file import ParamFile
from autopilot.param_protocol import ParamProtocol
from autopilot.vehicle_params import CommanderParams, LandDetectorParams, NavigationParams
from quadsitl.airframe import load_airframe
from quadsitl.earth import earth_field_ned_gauss
from quadsitl.geodesy import LocalTangentPlane
from autopilot.hal import KIND_BATTERY, KIND_GNSS, KIND_IMU, KIND_RESTART, KIND_TRUTH, Hal
from autopilot.hal.clock import KIND_CLOCK_JUMP
from autopilot.hal.link_watch import SensorLinkWatch
from autopilot.hal.mavlink_hil import MavlinkHil
from quadsitl.mavlink_udp import MavlinkUdp
from quadsitl import mission_item as mi
from quadsitl.paramspec import ParamError, ParamStore
from quadsitl.perf import PerfSamples, budget_row
from quadsitl.rotation import euler_from_quat
from quadsitl.signing import KeyStore, Signing, SigningKeyError, SigningParams

MAV_COMP_ID_AUTOPILOT1 = 1
IDLE_COMMAND = 0.1              # armed on the ground: props turn slowly, as PX4's idle PWM
PILOT_MESSAGES = frozenset({"SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT",
                            "SET_ATTITUDE_TARGET", "MANUAL_CONTROL"})
NAN3 = (float("nan"),) * 3
NAN4 = (float("nan"),) * 4
GCS_DATAGRAMS_PER_POLL = 64   # per link and main-loop pass
SIGNING_SAVE_S = 60.0         # wall seconds between saves of the signing timestamp
# Lockstep: with the log's queue behind, the loop lets the writer thread catch up before it
# takes the next sample (the simulator waits meanwhile, so logs stay whole at any speed and
# the vehicle sees nothing), at most this wall time per wait (links are served between).
LOG_CATCH_UP_S = 0.1
SERVICE_S = 0.001    # wall time between services of the ground-station side in lockstep
POSITION_VALID_STD_M = 2.0      # horizontal 1σ below which the local position is usable
CONTROL_ROWS = {   # the timing budget's controller row: what runs in the answer path
    "pid": "controller (pid: attitude+rate+mixer)",
    "composite": "controller (composite: whole cascade)",
    "nmpc": "controller (nmpc: solve/hold; PID on ground)"}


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
    storage_dir: str | None = None            # parameters and missions persist here
    log_dir: str | None = None                # flight logs (MCAP) are written here
    log_split: str = "flight"                 # one file per flight (arm → disarm) or per run
    log_queue: int = LOG_QUEUE_ITEMS          # the recorder's queue bound (items)


# Learned hover thrust this far (relative) from MPC_THR_HOVER: not the configured airframe,
# and the models built on its file (motor monitor, model-based controllers) stand down.
FRAME_MISMATCH = 0.2


class AutopilotNode:
    def __init__(self, cfg: ApConfig, hal: Hal | None = None):
        """``hal``: the sensor/actuator backend (autopilot.hal); default the MAVLink-HIL one
        on ``cfg.sim``."""
        self.cfg = cfg
        self.af = load_airframe(cfg.airframe)
        self.sysid = 1 + cfg.instance
        self.cascade = CascadedPid(self.af, compiled=True)
        self.controllers = ControllerRegistry(self.cascade)
        c = self.cascade
        self.store = ParamStore({
            "nav": NavigationParams, "commander": CommanderParams,
            "land": LandDetectorParams, "ekf": EkfParams,
            "pos": type(c.position.params), "att": type(c.attitude.params),
            "rate": type(c.rate.params), "mixer": type(c.mixer.params),
            "cascade": type(c.params), "cal": GyroCalParams,
            "ctrl": ControllerSelectParams, "composite": CompositeParams, "dmc": DmcParams,
            "nmpc": NmpcParams, "offboard": OffboardParams, "manual": ManualControlParams,
            "failsafe": FailsafeParams, "signing": SigningParams, "tlm": TelemetryParams,
            "hte": HoverThrustEstimatorParams, "osc": OscillationGuardParams,
        })
        # Controllers may derive defaults from the airframe (hover thrust): start from theirs.
        self.store.pos = c.position.params
        self.store.att, self.store.rate = c.attitude.params, c.rate.params
        self.store.mixer, self.store.cascade = c.mixer.params, c.params
        self._defaults = self.store.values()
        self.storage = ParamFile(cfg.storage_dir) if cfg.storage_dir else None
        if self.storage is not None:
            self.storage.load_into(self.store)
        for name, value in (cfg.params or {}).items():
            self.store.set(name, value)
        self.params = ParamProtocol(self.store, self._param_changed)
        self.ekf = Ekf(self.store.ekf, compiled=True)
        self.commander = Commander(self.store.commander)
        self.land_detector = LandDetector(self.store.land)
        self.navigator = Navigator(self.store.nav)
        self.failsafe = Failsafe(self.store.failsafe)
        self.motor_monitor = MotorMonitor(self.af)
        self.hover = HoverLearning(self.store.hte, self.store.pos.thr_hover)
        self._learned_weight_n: float | None = None
        self._cascade_flew = False
        self._gains_reported = False
        self.geofence = Geofence()
        self.terminated = False          # DO_FLIGHTTERMINATION or a Terminate failsafe
        self._terminate_requested = False
        self._gcs_heartbeat: tuple | None = None   # (sim_s, link_s) of the latest GCS heartbeat
        self._stream_failsafe_mode = None   # the mode an offboard/stick-loss failsafe chose
        self._failsafe_dt_s, self._failsafe_due = 0.0, False
        self.pilot = PilotInputs(self.store.offboard, self.store.manual, self.store.pos,
                                 self.store.att)
        self._apply_params()

        # Boot-relative: the simulator's time may start anywhere (the Unix epoch, say);
        # time_boot_ms in everything the vehicle says starts at 0 on its first sample.
        self.hal = hal if hal is not None else MavlinkHil.open(
            cfg.sim or f"udpin:127.0.0.1:{4560 + cfg.instance}", self.sysid, MAV_COMP_ID_AUTOPILOT1,
            boot_relative=True)
        self.sim = self.hal.link     # the HIL link also carries a heartbeat; None elsewhere
        self.gcs = MavlinkUdp("udpin", cfg.gcs_bind, 18570 + cfg.instance, self.sysid,
                              MAV_COMP_ID_AUTOPILOT1, default_peer=cfg.gcs_remote,
                              multi_peer=True, dialect=mavlink_dev)
        self.api = MavlinkUdp("udpin", cfg.gcs_bind, 14580 + cfg.instance, self.sysid,
                              MAV_COMP_ID_AUTOPILOT1,
                              default_peer=cfg.api_remote or ("127.0.0.1", 14540 + cfg.instance),
                              multi_peer=True, dialect=mavlink_dev)
        self.signing = self._open_signing(cfg.storage_dir)
        self._signing_saved_at = time.monotonic()
        self.rx_report = RxReport()
        self.streams = [Stream(self.gcs, GCS_RATES_HZ),
                        Stream(self.api, API_RATES_HZ, self.store.tlm.api_wall_cap)]
        if self.sim is not None:
            self.streams.append(Stream(self.sim, SIM_RATES_HZ))
        self.commands = CommandHandler(self)
        self.logs = FlightRecording(self, cfg.log_dir, cfg.log_split, queue_max=cfg.log_queue)
        self.reboot_requested = False
        self.mission_items: list[mi.MissionItem] = []
        self._last_imu = None       # the latest ImuFrame
        self._last_gnss = None      # GnssFix
        self._gps_raw_of, self._gps_raw_t = None, None   # its GPS_RAW_INT form
        self._last_baro = None      # BaroReading
        self._last_mag = None       # MagSample (the compass runs slower than the IMU)
        self.stop_requested = False
        self._spin_s = cfg.spin_s if len(os.sched_getaffinity(0)) > 1 else 0.0

        self.time_us = 0
        self._last_sensor_us: int | None = None
        self._first_sensor_us: int | None = None
        self.ltp: LocalTangentPlane | None = None
        self._baro_ref_m: float | None = None
        self._baro_ref_samples: list[float] = []
        self._gps_ok = False
        self._last_gps_us = -10**12
        self._last_mag_us = -10**12
        self._last_accel_us = -10**12
        self._last_gyro_us = -10**12
        self._truth = None          # GroundTruth (simulators only)
        self._battery = (0.0, 0.0, -1)
        self.home: tuple | None = None
        self._thrust_n = 0.0
        self._reset_outer_loop()
        self.state = VehicleState((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0),
                                  (0.0, 0.0, 0.0))
        self.motor_cmd = (0.0, 0.0, 0.0, 0.0)
        self._cmd_in_force = (0.0, 0.0, 0.0, 0.0)   # the commands last sent to the motors
        self._ekf_deferred = False
        self.ticks = 0
        self.cycle_perf = PerfSamples()    # whole sensor cycle
        self.answer_perf = PerfSamples()   # sensor in → actuators out: the lockstep's share
        # The cycle's stages, for the timing budget (timing_rows):
        self.input_perf = PerfSamples()     # the read + decode that brought the IMU sample
        self.predict_perf = PerfSamples()   # EKF output predictor
        self._control_perf = {name: PerfSamples() for name in CONTROLLER_NAMES}
        self.output_perf = PerfSamples()    # write_actuators
        self.outer_perf = PerfSamples()     # land detector, commander, navigator, position
        self.fusion_perf = PerfSamples()    # EKF delayed-horizon step and fusion
        self.health_perf = PerfSamples()    # health and pre-arm state, 10 Hz
        self.telemetry_perf = PerfSamples()  # streams, reports, flight-log tick
        self.nmpc_perf = PerfSamples()      # NMPC solves (the solver's own clock)
        self._all_perf = (self.cycle_perf, self.answer_perf, self.input_perf, self.predict_perf,
                          *self._control_perf.values(), self.output_perf, self.outer_perf,
                          self.fusion_perf, self.health_perf, self.telemetry_perf,
                          self.nmpc_perf)
        self._cycle_started = 0.0
        self._rx_started = 0.0
        self._converged_until_us = -1
        self._next_health_us = 0
        self._cascade_status = None
        self._next_mission_current_us = 0
        self._next_controller_report_us = 0
        self._reported_mode = None
        self._last_sensor_wall = -1e9
        self.sensor_watch = SensorLinkWatch()
        self._gyro_frd_radps = (0.0, 0.0, 0.0)   # calibrated: offsets subtracted
        self._ekf_report: dict = {}
        self.mission_store = MissionStore(directory=cfg.storage_dir)
        if cfg.storage_dir is not None:
            try:
                self.mission_store.load()
            except MissionStoreError as exc:
                print(f"autopilot: stored missions not loaded: {exc}", file=sys.stderr,
                      flush=True)
        self.mission_protocol = MissionProtocol(self.mission_store, self.sysid,
                                                MAV_COMP_ID_AUTOPILOT1,
                                                on_list_changed=self._mission_list_changed,
                                                on_current_changed=self._mission_current_changed)
        self.mission_items = list(self.mission_store.items(mi.MISSION_TYPE_MISSION))

    # ---- parameters -----------------------------------------------------------------------
    def _apply_params(self) -> None:
        s = self.store
        self.ekf.set_params(s.ekf)
        self.commander.params = s.commander
        self.land_detector.params = s.land
        self.navigator.params = s.nav
        if hasattr(self, "failsafe"):
            self.failsafe.params = s.failsafe
        if hasattr(self, "signing"):
            self.signing.mode = s.signing.mode
        if hasattr(self, "streams"):
            self.streams[1].wall_cap = s.tlm.api_wall_cap
        self.cascade.position.params = s.pos
        if hasattr(self, "hover"):
            self.hover.set_params(s.hte, s.pos.thr_hover)
            self.cascade.position.set_hover_thrust(self.hover.hover_thrust())
        self.cascade.attitude.params = s.att
        self.cascade.rate.params = s.rate
        self.cascade.guard.params = s.osc
        self.cascade.mixer.params = s.mixer
        self.cascade.params = s.cascade
        self.controllers.set_params(s.composite, s.dmc, s.nmpc)
        self.pilot.set_params(s.offboard, s.manual, s.pos, s.att)
        text = self.controllers.select(s.ctrl.ctrl, getattr(self, "state", None))
        if text and hasattr(self, "logs"):   # after start-up: say so
            self.statustext(text)

    def _param_changed(self, name: str) -> None:
        self._apply_params()
        if self.storage is not None:
            self.storage.save(self.store)  # PX4 saves every change at once

    def params_changed_internally(self, names) -> None:
        """The vehicle set these itself (a calibration): apply, store, and tell every ground
        station, as PX4 broadcasts PARAM_VALUE on a change."""
        self._param_changed("")
        for name in names:
            for link in (self.gcs, self.api):
                link.queue(self.params.value_message(name))

    def save_params(self) -> Outcome:
        if self.storage is None:
            return Outcome(Result.FAILED, "No parameter storage (start with --storage-dir)")
        self.storage.save(self.store)
        return Outcome(Result.ACCEPTED)

    def load_params(self) -> Outcome:
        if self.storage is None:
            return Outcome(Result.FAILED, "No parameter storage (start with --storage-dir)")
        try:
            self.storage.load_into(self.store)
        except ParamError as exc:
            return Outcome(Result.FAILED, str(exc))
        self._apply_params()
        return Outcome(Result.ACCEPTED)

    def reset_params(self) -> Outcome:
        for name, value in self._defaults.items():
            self.store.set(name, value)
        self._param_changed("")
        return Outcome(Result.ACCEPTED)

    # ---- sensors --------------------------------------------------------------------------
    def _on_gnss(self, fix) -> None:
        self._last_gnss = fix
        if fix.fix_type < 3:
            self._gps_ok = False
            return
        lat, lon, alt = fix.lat_deg, fix.lon_deg, fix.alt_amsl_m
        if self.ltp is None:
            # The local frame's origin is the first 3D fix, as PX4's EKF origin.
            self.ltp = LocalTangentPlane(lat, lon, alt)
            self.logs.recorder.set_origin(lat, lon, alt)
            self._fence_changed()   # fence vertices have a local place now
            self.ekf.set_earth_field(earth_field_ned_gauss(lat, lon, alt))
        n, e, d = self.ltp.ned_from_geodetic(lat, lon, alt)
        self._gps_ok = True   # a 3D fix; its quality is a pre-arm check of its own
        self._last_gps_us = self.time_us
        self.ekf.fuse_gps(GpsSample(self.time_us * 1e-6, (n, e, d), fix.vel_ned_mps,
                                    fix.h_acc_m, fix.v_acc_m, fix.fix_type, fix.satellites))

    def _on_battery(self, b) -> None:
        # (volts, amps, percent) as SYS_STATUS has them: −0.01 A / −1 % for unknown
        a, frac = b.current_a, b.remaining_frac
        self._battery = (b.voltage_v, a if a == a else -0.01,
                         int(round(frac * 100.0)) if frac == frac else -1)

    def _on_imu(self, frame) -> None:
        # Compute time per cycle, per stage and until the answer left, as PX4's perf
        # counters: instrumentation, not control input.
        # One perf_counter stamp between stages; ``add`` is list.append (trimmed at 10 Hz).
        self._cycle_started = started = time.perf_counter()
        if self._rx_started:
            self.input_perf.add(started - self._rx_started)
            self._rx_started = 0.0
        self.cycle_perf.add(self._on_imu_timed(frame, started) - started)

    def _on_imu_timed(self, frame, started: float) -> float:
        """The cycle; returns the perf_counter time it ended."""
        t_us = frame.time_us
        dt_s = 0.004 if self._last_sensor_us is None else (t_us - self._last_sensor_us) * 1e-6
        if dt_s <= 0.0:
            # A repeated sensor message (the simulator resends while it waits): answer it again.
            return self._send_actuators(t_us)
        if self._first_sensor_us is None:
            self._first_sensor_us = t_us
        self._last_sensor_us = t_us
        self.time_us = t_us
        t_s = t_us * 1e-6
        self._last_imu = frame
        if frame.accel_ok:
            self._last_accel_us = t_us
        if frame.gyro_ok:
            self._last_gyro_us = t_us
        cal = self.store.cal
        g = frame.gyro_frd_radps
        gyro = (g[0] - cal.x_off_radps, g[1] - cal.y_off_radps, g[2] - cal.z_off_radps)
        self._gyro_frd_radps = gyro
        self.ekf.propagate_imu_values(t_s, frame.accel_frd_mps2, gyro, dt_s)
        perf = time.perf_counter
        t1 = perf()
        self.predict_perf.add(t1 - started)
        control_perf = self._control_perf[self.controllers.selected]
        self._control(dt_s)
        t2 = perf()
        control_perf.add(t2 - t1)
        t3 = self._send_actuators(t_us)
        self.output_perf.add(t3 - t2)
        # The answer is on its way and the simulator computes its next tick meanwhile: the
        # outer loops, the filter's delayed-horizon step, health and telemetry run now, off
        # the lockstep's critical path (PX4 runs them apart from the rate loop, too).
        if self._cascade_flew:
            self.cascade.watch_oscillation(dt_s)
        outer_ran = self._position_control(dt_s)
        t4 = perf()
        if outer_ran:
            self.outer_perf.add(t4 - t3)
        if self.commands.calibrating:
            self.commands.on_gyro_sample(t_s, g)
        mag = frame.mag()
        if mag is not None:
            self._last_mag_us = t_us
            self._last_mag = mag
            self.ekf.fuse_mag(mag)
        baro = frame.baro()
        if baro is not None:
            self._last_baro = baro
            if self._baro_ref_m is None:
                self._baro_ref_samples.append(baro.pressure_alt_m)
                if len(self._baro_ref_samples) >= 50:
                    self._baro_ref_m = float(np.mean(self._baro_ref_samples))
            else:
                self.ekf.fuse_baro(BaroSample(t_s, baro.pressure_alt_m - self._baro_ref_m))
        # A filter step due on a tick the outer loop ran in waits for the next tick (once):
        # the work after the answer is spread over the ticks (the simulator's step runs
        # meanwhile; a tick with little to do only waits for it).
        defer = outer_ran and not self._ekf_deferred and self.ekf.delayed_step_due()
        if not defer:
            self.ekf.run_delayed()
        self._ekf_deferred = defer
        t5 = perf()
        self.fusion_perf.add(t5 - t4)
        if self.time_us >= self._next_health_us:
            self._next_health_us = self.time_us + 100_000
            self._update_health(self.ekf.output())
            for p in self._all_perf:
                p.trim()
            t6 = perf()
            self.health_perf.add(t6 - t5)
            t5 = t6
        self._emit_telemetry()
        self.logs.tick()
        self.ticks += 1
        t6 = perf()
        self.telemetry_perf.add(t6 - t5)
        return t6

    def _estimate(self) -> VehicleState:
        if self.store.commander.use_ground_truth and self._truth is not None and self.ltp:
            tr = self._truth
            n, e, d = self.ltp.ned_from_geodetic(tr.lat_deg, tr.lon_deg, tr.alt_amsl_m)
            return VehicleState((n, e, d), tr.vel_ned_mps, tr.q_wxyz, tr.rates_frd_radps)
        return VehicleState(*self.ekf.control_state())

    def _update_health(self, out) -> None:
        """Sensor and estimator health for the pre-arm checks and SYS_STATUS, at 10 Hz."""
        ekf_status = self.ekf.status()
        self._ekf_report = _estimator_report(ekf_status, out)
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
        fs, ekf_p, g = self.store.failsafe, self.store.ekf, self._last_gnss
        gps_quality = ""   # the EKF's own GPS quality gates, as PX4's pre-arm GPS check
        if g is not None and g.satellites < ekf_p.req_nsats:
            gps_quality = f"GPS satellites {g.satellites} < {ekf_p.req_nsats}"
        elif g is not None and not g.h_acc_m <= ekf_p.req_eph_m:
            gps_quality = f"GPS horizontal accuracy {g.h_acc_m:.1f} m too low"
        pct = self._battery[2]
        battery = "battery low" if 0 <= pct <= fs.bat_low_frac * 100.0 else ""
        failsafe = self.failsafe.prearm_failure()
        if self.terminated:
            failsafe = "Arming denied: flight terminated (restart)"
        self.commander.health = HealthReport(
            gyro_ok=self.time_us - self._last_gyro_us < 100_000,
            accel_ok=self.time_us - self._last_accel_us < 100_000,
            mag_ok=self.time_us - self._last_mag_us < 500_000,
            baro_ok=self._baro_ref_m is not None,
            gps_ok=self._gps_ok and self.time_us - self._last_gps_us < 1_000_000,
            estimator_ok=converged or truth_ok, position_ok=position_ok,
            gps_quality=gps_quality, battery=battery, failsafe=failsafe,
            mission_ok=bool(self.mission_items))
        if self.home is None and converged and self.commander.health.gps_ok:
            self.set_home_here()  # as PX4: home as soon as the position is good, again on arming

    def refresh_health(self) -> None:
        self._update_health(self.ekf.output())

    def _control(self, dt_s: float) -> None:
        """Attitude, rate and mixer: the motor commands that answer this sensor sample."""
        self.state = state = self._estimate()
        armed = self.commander.armed
        landed = self._landed
        ctrl = self.controllers
        override = self.cascade.override
        self._cascade_flew = ctrl.pid_flies or (override is not None
                                                and not ctrl.flies(override))
        if self._cascade_flew:
            # Offboard attitude targets the selected controller cannot fly go to the
            # cascade's attitude stage.
            st = self.cascade.update_attitude(state, dt_s, landed=landed, armed=armed)
            ctrl.note_pid(st)
        else:
            st = ctrl.update(state, self._setpoint, dt_s, landed, armed, override)
            if getattr(st, "nmpc_ran", False):   # the solver's own clock (perf_counter)
                self.nmpc_perf.add(st.solve_time_s)
        self._cascade_status = st
        if self.terminated:
            self.motor_cmd = (0.0,) * 4    # flight termination: motors off, whatever else
            self._thrust_n = 0.0
        elif armed and landed and not self._climbing:
            # On the ground with nothing asking to climb: idle, as PX4 does, not hover thrust.
            self.motor_cmd = (IDLE_COMMAND,) * 4
            self._thrust_n = 4 * self.af.max_rotor_thrust_n * IDLE_COMMAND ** 2
        else:
            self.motor_cmd = st.motor_cmd
            self._thrust_n = ctrl.report.thrust_sp_n if armed else 0.0

    def _position_control(self, dt_s: float) -> bool:
        """Land detector, commander, navigator and the position loop, every QS_POS_LOOP_DIV-th
        sample, after the answer went out: their output steers the attitude loop from the
        next sample on (PX4 likewise runs these in tasks of their own, at 50–100 Hz, and its
        rate loop takes the latest attitude setpoint)."""
        self._outer_dt_s += dt_s
        self._outer_calls += 1
        if self._outer_calls < self.cascade.params.pos_loop_div and self._outer_ran:
            return False
        self._outer_calls, self._outer_ran = 0, True
        state, outer_dt_s = self.state, self._outer_dt_s
        self._outer_dt_s = 0.0
        self._outer_loop(state, outer_dt_s)
        for text in self.controllers.take_events():
            self.statustext(text, mavlink2.MAV_SEVERITY_WARNING)
        if self.controllers.pid_flies and self.cascade.override is None:
            # (the other controllers run their position loop inline; an offboard attitude
            # target replaces it)
            self.cascade.update_position(state, self._setpoint, outer_dt_s,
                                         landed=self._landed, armed=self.commander.armed)
        return True

    def _reset_outer_loop(self) -> None:
        self._setpoint = TrajectorySetpoint()
        self._landed = True      # the land detector's own start
        self._climbing = False
        self._outer_dt_s = 0.0
        self._outer_calls = 0
        self._outer_ran = False       # not yet since the reset: run at the next sample

    def _outer_loop(self, state: VehicleState, dt_s: float) -> None:
        armed = self.commander.armed
        position = self.cascade.position
        thrust_frac = self._thrust_n / position.max_thrust_n
        imu = self._last_imu
        if imu is not None:
            self.hover.update(dt_s, armed, not self._landed, thrust_frac, state.q_wxyz,
                              imu.accel_frd_mps2, state.vel_ned_mps)
        # The frame's own hover thrust, never the airframe file's mass: the position loop's
        # feed-forward, the land detector and the motor monitor all fly on it.
        position.set_hover_thrust(self.hover.hover_thrust())
        hover = position.hover_thrust
        self._judge_frame(armed, position.max_thrust_n)
        vz_sp = self._setpoint.vel_ned_mps[2]
        descending = math.isfinite(vz_sp) and vz_sp >= 1.1 * self.store.land.z_vel_max_mps
        self._landed = landed = self.land_detector.update(
            armed, thrust_frac, hover, state.vel_ned_mps, state.rates_frd_radps, dt_s,
            descending=descending, thr_min_frac=self.store.pos.thr_min)
        mode_before = self.commander.mode
        self.commander.update(landed, self.navigator.takeoff_reached(state), dt_s)
        self._mission_progress()
        if self.commander.mode != mode_before:
            self.navigator.enter(self.commander.mode, state)
        for text in self.commander.take_events():
            self.statustext(text)
        # Failsafes at half the outer rate (62.5 Hz): their timers are 0.5 s and longer, and
        # the lockstep's speed is this loop's cost.
        self._failsafe_dt_s += dt_s
        self._failsafe_due = not self._failsafe_due
        if self._failsafe_due:
            self._failsafe_tick(state, landed, self._failsafe_dt_s)
            self._failsafe_dt_s = 0.0
        mode = self.commander.mode
        if mode in EXTERNAL_MODES:
            mode = self._external_failsafe(mode)
        if mode in EXTERNAL_MODES:
            nav = self.navigator
            hold = TrajectorySetpoint(pos_ned_m=nav.hold_ned_m, yaw_rad=nav.hold_yaw_rad)
            self._setpoint = sp = self.pilot.setpoint(mode, state, dt_s, self.time_us * 1e-6,
                                                      time.monotonic(), hold)
            self._climbing = climbing(sp, state)
            self._attitude_override(self.pilot.attitude_target() if mode == FlightMode.OFFBOARD
                                    else None)
            return
        self._attitude_override(None)
        self._setpoint = self.navigator.update(mode, dt_s, state.pos_ned_m, landed,
                                               euler_from_quat(state.q_wxyz)[2])
        self._climbing = mode == FlightMode.TAKEOFF or (
            mode == FlightMode.MISSION and self.navigator.mission is not None
            and self.navigator.mission.taking_off)

    def _report_hover_thrust(self) -> None:
        """Once a simulated second: the estimate to both stations, and to the log in flight."""
        hte = self.hover.status()
        for name, value in telemetry.hover_thrust_values(hte):
            msg = telemetry.named_value_float(self.time_us // 1000, name, value)
            for link in (self.gcs, self.api):
                link.queue(msg)
        if self.commander.armed:
            self.logs.recorder.event(self.time_us, "hover_thrust", "estimate",
                                     hover_thrust=hte.hover_thrust, variance=hte.variance,
                                     valid=hte.valid)

    def _judge_frame(self, armed: bool, max_thrust_n: float) -> None:
        """The motor monitor judges the collective on the weight learned in this flight (the
        last valid hover thrust estimate; none yet: nothing judged). Its torques rest on the
        configured airframe's inertia and geometry: on a frame whose hover thrust is more than
        FRAME_MISMATCH from MPC_THR_HOVER it stands down, saying why, rather than call a
        healthy motor failed."""
        est, mm = self.hover.estimator, self.motor_monitor
        if not armed:
            self._learned_weight_n = None
            self._gains_reported = False
        elif est.valid:
            h = est.hover_thrust
            self._learned_weight_n = h * max_thrust_n
            if not (mm.stood_down and self.controllers.stood_down):
                configured = self.store.pos.thr_hover
                if abs(h / configured - 1.0) > FRAME_MISMATCH:
                    self._stand_down_models(h, configured)
        mm.set_weight_n(self._learned_weight_n)
        if armed and not self._gains_reported:
            scales = self.cascade.guard.scales
            if min(scales) < 0.5:
                self._gains_reported = True
                self.statustext("Rate gains cut to {:.2f}/{:.2f}/{:.2f}: oscillation"
                                .format(*scales), mavlink2.MAV_SEVERITY_WARNING)

    def _stand_down_models(self, hover: float, configured: float) -> None:
        """The motor monitor and the model-based controllers, once each (≤ 50 characters: one
        STATUSTEXT each)."""
        mm = self.motor_monitor
        if not mm.stood_down:
            mm.stand_down()
            self.statustext(f"Motor monitor off: frame differs, hover {hover:.2f}",
                            mavlink2.MAV_SEVERITY_WARNING)
        text = self.controllers.stand_down(f"hover {hover:.2f} not {configured:.2f}")
        if text:
            self.statustext(text, mavlink2.MAV_SEVERITY_WARNING)

    def _attitude_override(self, target) -> None:
        """SET_ATTITUDE_TARGET in OFFBOARD: the attitude stage flies it (thrust as a fraction
        of the maximum; NaN keeps the previous thrust, as PX4); None: the position loop again,
        restarted from where the vehicle is."""
        c = self.cascade
        if target is None:
            if c.override is not None:
                c.override = None
                c.position.reset()
            return
        max_n = c.position.max_thrust_n
        thrust_n = target.thrust_frac * max_n if math.isfinite(target.thrust_frac) else (
            c.override.thrust_n if c.override is not None else c.position.status().thrust_sp_n)
        c.override = AttitudeOverride(target.q_sp_wxyz, target.rates_sp_frd_radps, thrust_n)
        self._climbing = target.thrust_frac > 0.0 if math.isfinite(target.thrust_frac) \
            else self._climbing

    def _external_failsafe(self, mode: FlightMode) -> FlightMode:
        """Offboard or stick stream lost: PX4's failsafe action; the mode flying after it."""
        fs = self.pilot.failsafe(mode, self.time_us * 1e-6, time.monotonic(),
                                 self.commander.health.position_ok, self.home is not None)
        if fs is None:
            return mode
        for text in fs.texts:
            self.statustext(text, mavlink2.MAV_SEVERITY_CRITICAL)
        if fs.disarm:
            self.commander.disarm(True, force=True, reason="failsafe")
        elif fs.mode is not None:
            if self.switch_mode(fs.mode).result != Result.ACCEPTED:
                self.switch_mode(FlightMode.LAND)
        for text in self.commander.take_events():
            self.statustext(text)
        self._stream_failsafe_mode = self.commander.mode if self.commander.armed else None
        return self.commander.mode

    # ---- failsafes ---------------------------------------------------------------------------
    def _failsafe_tick(self, state: VehicleState, landed: bool, dt_s: float) -> None:
        """Measure every failsafe condition, act on those that start (the most severe)."""
        imu = self._last_imu
        if imu is not None:
            self.motor_monitor.update(self._cmd_in_force, imu.accel_frd_mps2,
                                      self._gyro_frd_radps, not landed, dt_s)
        p = self.store.failsafe
        hb = self._gcs_heartbeat
        now_s = self.time_us * 1e-6
        silence = elapsed_on_link_s(hb, now_s, time.monotonic()) if hb is not None else 0.0
        home = self.home[3:6] if self.home is not None else None
        breach = self.geofence.breach(state.pos_ned_m, home, p.gf_max_hor_m, p.gf_max_ver_m) \
            if self.ltp is not None else ""
        pct = self._battery[2]
        cmdr = self.commander
        inputs = FailsafeInputs(
            armed=cmdr.armed, in_air=not landed, gcs_seen=hb is not None, gcs_silence_s=silence,
            battery_frac=pct / 100.0 if pct >= 0 else math.nan, fence_breach=breach,
            position_ok=cmdr.health.position_ok,
            needs_position=cmdr.mode not in NO_POSITION_MODES,
            motor_eff=self.motor_monitor.efficiency, terminate=self._terminate_requested)
        started = self.failsafe.update(inputs, dt_s)
        acted = False
        for trig in started:
            self.logs.recorder.event(self.time_us, "failsafe", trig.name, action=trig.action.name,
                                     reason=trig.reason)
            if not cmdr.armed and trig.action != Action.TERMINATE:
                continue   # on the ground it only blocks arming (pre-arm check)
            for text in trig.texts:
                self.statustext(text, mavlink2.MAV_SEVERITY_CRITICAL)
            if trig.motor_lost:
                # Three rotors cannot balance yaw: give it up, fly the thrust direction with
                # the cascade (whatever controller was selected).
                self.cascade.set_failed_rotor(trig.motor - 1)
                self.controllers.select(0, state)
            if not acted and trig.action >= Action.HOLD:
                acted = True
                self._failsafe_action(trig.action, brake=trig.name != "fence")
        if self.terminated and cmdr.armed and landed:
            cmdr.disarm(True, force=True, reason="flight termination")
        for text in cmdr.take_events():
            self.statustext(text)

    def _failsafe_action(self, action: Action, brake: bool = True) -> None:
        """``brake`` False: a Hold stays where the failsafe struck instead of braking into a
        stop ahead (a fence breach: braking on would carry the vehicle further out)."""
        cmdr = self.commander
        if action == Action.TERMINATE:
            self.terminated = True
            return
        if action == Action.DISARM:
            cmdr.disarm(True, force=True, reason="failsafe")
            return
        mode = {Action.HOLD: FlightMode.LOITER, Action.RTL: FlightMode.RTL,
                Action.LAND: FlightMode.LAND}[action]
        if cmdr.mode == mode:
            # Already in it (Hold flying a reposition, say): start it afresh from here.
            self.navigator.enter(mode, self.state)
        elif self.switch_mode(mode).result != Result.ACCEPTED:
            self.switch_mode(FlightMode.LAND)   # PX4's fall-back: land where we are
        if not brake and cmdr.mode == FlightMode.LOITER:
            self.navigator.hold_at(self.state)

    def terminate_flight(self) -> Outcome:
        """MAV_CMD_DO_FLIGHTTERMINATION: motors off now, until the vehicle is restarted."""
        self._terminate_requested = True
        self.terminated = True
        return Outcome(Result.ACCEPTED)

    def _fence_changed(self) -> None:
        """The fence's zones and the rally points in the local frame (once it exists)."""
        items = self.mission_store.items(mi.MISSION_TYPE_FENCE)
        if self.ltp is None:
            self.geofence = Geofence()
            self.navigator.rally_ne_m = []
            return
        ltp = self.ltp

        def to_ne(it):
            n, e, _ = ltp.ned_from_geodetic(it.x * 1e-7, it.y * 1e-7, ltp.home_alt_m)
            return n, e
        self.geofence = Geofence(zones_from_items(items, to_ne))
        self.navigator.rally_ne_m = [to_ne(it) for it in
                                     self.mission_store.items(mi.MISSION_TYPE_RALLY)]

    def _mission_progress(self) -> None:
        """MISSION_ITEM_REACHED / MISSION_CURRENT and the mission's own mode changes."""
        ex = self.navigator.mission
        if ex is None or self.commander.mode != FlightMode.MISSION:
            return
        for seq in ex.take_reached():
            for link in (self.gcs, self.api):
                link.queue(mavlink2.MAVLink_mission_item_reached_message(seq))
            if ex.index < len(self.mission_items):
                self.mission_store.set_current(ex.index)  # pause/resume continues from here
            self._send_mission_current()
        if ex.home_request is not None and self.ltp is not None:   # DO_SET_HOME
            self.set_home(*self.ltp.geodetic_from_ned(*ex.home_request))
            ex.home_request = None
        if ex.wants_rtl:
            ex.wants_rtl = False
            self.mission_store.set_current(0)
            self.commander.mode = FlightMode.RTL
            self.statustext("Mission finished: returning to launch")
            self._send_mission_current()
        elif ex.finished and self.commander.armed:
            self.mission_store.set_current(0)  # flying it again starts from the top
            if self.land_detector.landed:
                self.commander.disarm(True, reason="mission complete, landed")
            else:
                self.commander.mode = FlightMode.LOITER
            self.statustext("Mission finished")
            self._send_mission_current()

    def _send_mission_current(self) -> None:
        """MISSION_CURRENT from the mission protocol, told the executor's state (so its own
        answers to MISSION_SET_CURRENT say the same)."""
        ex = self.navigator.mission
        flying_it = self.commander.mode == FlightMode.MISSION
        if ex is not None and ex.finished:
            state = mavlink2.MISSION_STATE_COMPLETE
        elif flying_it:
            state = mavlink2.MISSION_STATE_ACTIVE
        elif ex is not None and ex.index > 0:
            state = mavlink2.MISSION_STATE_PAUSED
        else:
            state = mavlink2.MISSION_STATE_NOT_STARTED
        mode = 1 if flying_it else (2 if state == mavlink2.MISSION_STATE_PAUSED else 0)
        if flying_it and ex is not None and ex.index < len(self.mission_items):
            self.mission_store.set_current(ex.index)
        msg = self.mission_protocol.mission_current_message(state, mode)
        for link in (self.gcs, self.api):
            link.queue(msg)

    def _send_actuators(self, t_us: int) -> float:
        """The answer to the IMU sample of ``t_us``; returns the perf_counter time it left."""
        armed = self.commander.armed
        cmds = [c if math.isfinite(c) else 0.0 for c in self.motor_cmd] if armed else [0.0] * 4
        self._cmd_in_force = cmds
        self.hal.write_actuators(t_us, cmds, armed)
        sent = time.perf_counter()
        self.answer_perf.add(sent - self._cycle_started)
        return sent

    # ---- timing budget ---------------------------------------------------------------------
    def timing_rows(self) -> list[dict]:
        """Compute time of each loop against its period (quadsitl.perf.budget_row), in the
        order the cycle runs them; the controller row per QS_CTRL flown. The node is one
        thread: whatever a stage's own period, the whole cycle must fit the sensor period."""
        n = self.ticks
        tick_s = ((self._last_sensor_us - self._first_sensor_us) * 1e-6 / (n - 1)
                  if n > 1 else 0.004)
        outer_s = tick_s * self.cascade.params.pos_loop_div
        rows = [budget_row("sensor input (read + decode)", tick_s, self.input_perf),
                budget_row("EKF predict (output predictor)", tick_s, self.predict_perf)]
        for name, perf in self._control_perf.items():
            if len(perf):
                rows.append(budget_row(CONTROL_ROWS[name], tick_s, perf))
        rows += [budget_row("actuator output (encode + send)", tick_s, self.output_perf),
                 budget_row("answer: sensor in -> actuators out", tick_s, self.answer_perf),
                 budget_row("outer loop (pos/nav/commander/failsafe)", outer_s, self.outer_perf),
                 budget_row("EKF delayed step + fusion", tick_s, self.fusion_perf),
                 budget_row("health + pre-arm (10 Hz)", 0.1, self.health_perf),
                 budget_row("telemetry + flight log", tick_s, self.telemetry_perf)]
        if len(self.nmpc_perf):
            rows.append(budget_row("NMPC solve", self.store.nmpc.ts_s, self.nmpc_perf))
        rows.append(budget_row("whole cycle", tick_s, self.cycle_perf))
        return rows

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
        if self.terminated:
            status = mavlink2.MAV_STATE_FLIGHT_TERMINATION
        elif self.commander.armed and self.failsafe.emergency:
            status = mavlink2.MAV_STATE_EMERGENCY
        elif self.commander.armed and (self.failsafe.any_active or (
                self._stream_failsafe_mode is not None
                and self._stream_failsafe_mode == self.commander.mode)):
            status = mavlink2.MAV_STATE_CRITICAL   # PX4: a failsafe holds (until a new mode)
        v, a, pct = self._battery
        imu = self._last_imu
        imu_t = None
        if imu is not None:
            mag, baro = self._last_mag, self._last_baro
            imu_t = (imu.accel_frd_mps2, self._gyro_frd_radps,
                     tuple(mag.field_frd_gauss.tolist()) if mag is not None else (0.0,) * 3,
                     baro.pressure_pa * 0.01 if baro is not None else 0.0,
                     baro.pressure_alt_m if baro is not None else 0.0,
                     baro.temperature_c if baro is not None else 0.0)
        sp = self._setpoint
        cs = self._cascade_status
        extra = {}
        report = self.controllers.report
        if cs is not None and report is not None:
            # The cascade's stages where the flying controller has them (NMPC has neither).
            pos, att = getattr(cs, "position", None), getattr(cs, "attitude", None)
            extra = dict(q_sp_wxyz=pos.q_sp_wxyz if pos is not None else NAN4,
                         rates_sp_frd_radps=att.rates_sp_frd_radps if att is not None else NAN3,
                         thrust_sp_frac=report.thrust_sp_n / self.cascade.position.max_thrust_n)
        return telemetry.Snapshot(
            self.time_us, self.commander.armed, self.commander.mode, self.land_detector.landed,
            st.pos_ned_m, st.vel_ned_mps, roll, pitch, yaw, st.rates_frd_radps, st.q_wxyz,
            lat, lon, alt, self.home, present, healthy, prearm_ok, v, a, pct, status,
            gps=self._gps_raw(), pos_sp_ned_m=sp.pos_ned_m, vel_sp_ned_mps=sp.vel_ned_mps,
            acc_sp_ned_mps2=sp.acc_ned_mps2, yaw_sp_rad=sp.yaw_rad, motor_cmd=self.motor_cmd,
            imu=imu_t, errors_comm=self.rx_report.errors_comm,
            drop_rate_comm=self.rx_report.drop_rate_comm, **self._ekf_report, **extra)

    def _gps_raw(self) -> tuple | None:
        """The latest fix in GPS_RAW_INT's units (once per fix, not per snapshot)."""
        g = self._last_gnss
        if g is None:
            return None
        if self._gps_raw_of is not g:
            self._gps_raw_of = g
            self._gps_raw_t = (
                g.fix_type, int(round(g.lat_deg * 1e7)), int(round(g.lon_deg * 1e7)),
                int(round(g.alt_amsl_m * 1e3)), _u16_or_unknown(g.h_acc_m * 100.0),
                _u16_or_unknown(g.v_acc_m * 100.0), _u16_or_unknown(g.ground_speed_mps * 100.0),
                _u16_or_unknown(g.course_deg * 100.0), g.satellites)
        return self._gps_raw_t

    def _emit_telemetry(self) -> None:
        mode = self.commander.mode
        if self.time_us >= self._next_mission_current_us or mode != self._reported_mode:
            self._next_mission_current_us = self.time_us + 1_000_000
            self.logs.report_errors()   # once a (simulated) second
            self._report_link_health()
            self._save_signing_timestamp()
            self._reported_mode = mode
            self._send_mission_current()
            for link in (self.gcs, self.api):
                link.queue(standard_modes.current_mode_message(mode))
            self._report_hover_thrust()
        report = self.controllers.report
        if report is not None and self.time_us >= self._next_controller_report_us:
            self._next_controller_report_us = (self.time_us
                                               + telemetry.CONTROLLER_REPORT_INTERVAL_US)
            for name, value in telemetry.controller_values(report):
                msg = telemetry.named_value_float(self.time_us // 1000, name, value)
                for link in (self.gcs, self.api):
                    link.queue(msg)
        snap = None
        for stream in self.streams:
            if stream.any_due(self.time_us):
                names = stream.due(self.time_us)
                if names:
                    snap = snap or self.snapshot()
                    stream.send(names, snap)
        self.gcs.flush_coalesced()
        self.api.flush_coalesced()
        if self.sim is not None:
            self.sim.flush()

    def _save_signing_timestamp(self) -> None:
        """The signing timestamp must never go backwards, a crash included (the spec: save it
        at shutdown and periodically): once a wall minute, the timestamps' own clock."""
        now = time.monotonic()
        if now < self._signing_saved_at + SIGNING_SAVE_S:
            return
        self._signing_saved_at = now
        try:
            self.signing.save()
        except OSError as exc:
            self.statustext(f"Signing timestamp not saved: {exc}"[:50],
                            mavlink2.MAV_SEVERITY_WARNING)

    def _report_link_health(self) -> None:
        links = [link for link in (self.gcs, self.api, self.sim) if link is not None]
        values, event = self.rx_report.update(links, self.time_us * 1e-6)
        for name, value in values:
            msg = telemetry.named_value_int(self.time_us // 1000, name, value)
            for link in (self.gcs, self.api):
                link.queue(msg)
        if event is not None:
            self.logs.recorder.event(self.time_us, "link_rejections",
                                     f"{sum(event.values())} incoming frames refused", **event)

    def statustext(self, text: str, severity: int = mavlink2.MAV_SEVERITY_INFO) -> None:
        for link in (self.gcs, self.api):
            link.queue(telemetry.statustext(text, severity))
        self.logs.recorder.event(self.time_us, "statustext", text, severity=severity)

    def one_off_message(self, msg_id: int):
        """A message asked for by MAV_CMD_REQUEST_MESSAGE, or None."""
        if msg_id == mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self.autopilot_version()
        for name, mid in MSG_IDS.items():
            if mid == msg_id:
                return BUILDERS[name](self.snapshot())
        return None

    def autopilot_version(self) -> mavlink2.MAVLink_autopilot_version_message:
        caps = (mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
        return mavlink2.MAVLink_autopilot_version_message(
            caps, PX4_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
            0x5153000000000000 | self.sysid, [0] * 18)

    # ---- home, modes -----------------------------------------------------------------------
    def set_home(self, lat: float, lon: float, alt: float) -> None:
        n, e, d = self.ltp.ned_from_geodetic(lat, lon, alt)
        self.home = (lat, lon, alt, n, e, d)
        self.navigator.home_ned_m = (n, e, d)
        for link in (self.gcs, self.api):
            link.queue(telemetry.home_position(self.snapshot()))
        self._log_mission_plan()   # relative-altitude items have their place now

    def set_home_here(self) -> bool:
        if self.ltp is None:
            return False
        self.set_home(*self.ltp.geodetic_from_ned(*self.state.pos_ned_m))
        return True

    def takeoff(self, alt_amsl_m: float) -> Outcome:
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

    def switch_mode(self, mode: FlightMode, first_item: int | None = None) -> Outcome:
        if mode in EXTERNAL_MODES and mode != self.commander.mode:
            refusal = self.pilot.entry_refusal(mode, self.time_us * 1e-6, time.monotonic(),
                                               self.commander.health.position_ok)
            if refusal is not None:   # PX4: "Switching to … is currently not available", why
                self.statustext(refusal[0], mavlink2.MAV_SEVERITY_WARNING)
                return Outcome(Result.TEMPORARILY_REJECTED, refusal[1])
        if mode == FlightMode.MISSION:
            if not self.mission_items:
                return Outcome(Result.DENIED, "Mission denied: no mission uploaded")
            if self.ltp is None or self.home is None:
                return Outcome(Result.TEMPORARILY_REJECTED, "Mission denied: no home position")
        if mode == FlightMode.RTL and self.home is None:
            return Outcome(Result.TEMPORARILY_REJECTED, "RTL denied: no home position")
        before = self.commander.mode
        out = self.commander.set_mode(mode)
        if out.result == Result.ACCEPTED:
            self._stream_failsafe_mode = None   # a new mode ends a stream failsafe's hold
        if out.result == Result.ACCEPTED and (mode != before or first_item is not None):
            if mode == FlightMode.MISSION:
                ex = self.navigator.mission
                resume = self.mission_store.current_seq
                # Back from a pause: the same executor continues its item (hold time left,
                # turns flown, jump counts); anything else starts a fresh one.
                if ex is None or ex.finished or first_item is not None \
                        or ex.items != self.mission_items:
                    ex = MissionExecutor(self.mission_items, self.store.nav, self._item_ned)
                self.navigator.enter(mode, self.state, mission=ex,
                                     mission_index=first_item if first_item is not None
                                     else resume, landed=self.land_detector.landed)
                self._send_mission_current()
            else:
                self.navigator.enter(mode, self.state)
                self.pilot.enter(mode, self.state)
        return out

    def _item_ned(self, item: mi.MissionItem) -> tuple[float, float, float]:
        alt = item.z + (self.home[2] if item.frame in mi.RELATIVE_ALT_FRAMES else 0.0)
        return self.ltp.ned_from_geodetic(item.x * 1e-7, item.y * 1e-7, alt)

    def _soft_reboot(self) -> None:
        """PREFLIGHT_REBOOT_SHUTDOWN in simulation: start the flight stack afresh (parameters
        and missions from storage, estimator realigned), keeping the links and the clock."""
        self.reboot_requested = False
        if self.storage is not None:
            try:
                self.storage.load_into(self.store)
            except ParamError as exc:
                print(f"autopilot: parameters not reloaded: {exc}", file=sys.stderr, flush=True)
            try:
                self.mission_store.load()
            except MissionStoreError as exc:   # the bad list keeps what it had
                print(f"autopilot: stored missions not reloaded: {exc}", file=sys.stderr,
                      flush=True)
            self._mission_list_changed()
        else:
            # Nothing stored (no --storage-dir, a PX4 without SD card): what was set since
            # start is lost; the defaults and the command line's --param come back.
            for name, value in {**self._defaults, **(self.cfg.params or {})}.items():
                self.store.set(name, value)
        self._apply_params()
        self._restart_flight_stack()
        self.statustext("Rebooted: flight stack restarted", mavlink2.MAV_SEVERITY_NOTICE)

    def _restart_flight_stack(self) -> None:
        """Estimator realigned, disarmed, no home: what a reboot and a new simulator share."""
        self.ekf.reset()
        self.commander = Commander(self.store.commander)
        self.land_detector.reset()
        self.navigator = Navigator(self.store.nav)
        self.failsafe.reset()
        self.motor_monitor.reset()
        self.terminated = self._terminate_requested = False
        self.cascade.set_failed_rotor(None)
        self.cascade.reset()
        self.controllers.reset()
        self._reset_outer_loop()
        self.home = None
        self._converged_until_us = -1

    # ---- missions --------------------------------------------------------------------------
    def _handle_mission(self, link: MavlinkUdp, m) -> None:
        # Mission transfer timers are link timers: wall time, whatever the speed factor.
        for reply in self.mission_protocol.handle(m, time.monotonic(), link):
            link.queue(reply)

    def _mission_list_changed(self, *args) -> None:
        items = list(self.mission_store.items(mi.MISSION_TYPE_MISSION))
        if items != self.mission_items:
            self.mission_items = items
            if self.navigator.mission is not None and self.commander.mode != FlightMode.MISSION:
                self.navigator.mission = None  # a new plan starts from its current item
            self._log_mission_plan()
        self._fence_changed()

    def set_mission_current(self, seq: int, reset: bool = False) -> Outcome:
        """MAV_CMD_DO_SET_MISSION_CURRENT: the same as MISSION_SET_CURRENT, acknowledged
        (FAILED out of range, "including if there is no mission item"), with MISSION_CURRENT
        after the ACK. ``seq`` −1 keeps the current item; ``reset`` also starts the DO_JUMP
        counters again. Never changes the mode (the spec)."""
        store = self.mission_store
        if seq == -1:
            seq = store.current_seq
        if not store.set_current(seq):
            return Outcome(Result.FAILED, f"Mission: set current {seq} not in list of "
                                          f"{store.count(mi.MISSION_TYPE_MISSION)}")
        ex = self.navigator.mission
        if reset and ex is not None:
            ex.reset_jumps()
        self._mission_current_changed(seq)
        return Outcome(Result.ACCEPTED,
                       follow_up=(self.mission_protocol.mission_current_message(),))

    def _mission_current_changed(self, seq: int) -> None:
        """MISSION_SET_CURRENT while flying the mission: go on with that item (as PX4; it is
        how an operator moves on from NAV_LOITER_UNLIM)."""
        ex = self.navigator.mission
        if ex is not None and self.commander.mode == FlightMode.MISSION:
            ex.set_current(seq)

    def _log_mission_plan(self) -> None:
        """The plan and each item's NED place (where known) for the log's path-vs-plan."""
        places = [self._item_ned(it) if self.ltp is not None and self.home is not None
                  and it.frame in mi.GLOBAL_FRAMES and (it.x or it.y) else None
                  for it in self.mission_items]
        self.logs.recorder.mission_plan(self.time_us, self.mission_items, places)

    # ---- links -----------------------------------------------------------------------------
    def _open_signing(self, storage_dir: str | None) -> Signing:
        """The signing state both ground-station links share (quadsitl.signing)."""
        store = KeyStore(storage_dir) if storage_dir else None
        try:
            signing = Signing(store, self.store.signing.mode)
        except (OSError, SigningKeyError) as exc:
            # Not overwritten: the operator may restore it. Until then no key is in force.
            print(f"autopilot: signing key not loaded: {exc}", file=sys.stderr, flush=True)
            signing = Signing(None, self.store.signing.mode)
            signing.store = store
        for link_id, link in enumerate((self.gcs, self.api)):
            signing.attach(link.mav, link_id)
            link.signing = signing
        return signing

    def _handle_gcs(self, link: MavlinkUdp) -> None:
        # A bounded batch: a flood waits in the socket buffer while sensor ticks go on.
        for m in link.receive(GCS_DATAGRAMS_PER_POLL):
            try:
                self._dispatch_gcs(link, m)
            except Exception as exc:  # noqa: BLE001 — one bad message must not down the vehicle
                link.counters.bad_datagrams += 1
                print(f"autopilot: error handling {m.get_type()}: {exc!r}", file=sys.stderr,
                      flush=True)
                link.queue(telemetry.statustext(f"Internal error on {m.get_type()}",
                                                mavlink2.MAV_SEVERITY_ERROR))
        link.flush()

    def _dispatch_gcs(self, link: MavlinkUdp, m) -> None:
        """One ground-station message: refused and counted (autopilot.link_guard) or handled."""
        refused = link_guard.refusal(m, self.sysid)
        if refused is not None:
            counter, handled = refused
            setattr(link.counters, counter, getattr(link.counters, counter) + 1)
            if not handled:
                return
            if m.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
                if m.target_component in (0, MAV_COMP_ID_AUTOPILOT1):
                    self.commands.refuse(link, m, "Command rejected: infinite parameter")
                return
        self._handle_gcs_message(link, m)

    def _setup_signing(self, link: MavlinkUdp, m) -> None:
        """SETUP_SIGNING as PX4 v1.18: trusted on first use, on any link; once a key is set
        only a correctly signed one may change or clear it; never while armed."""
        s = self.signing
        if s.active and not s.verified(m._msgbuf, m.get_srcSystem(), m.get_srcComponent()):
            link.counters.unsigned += 1
            self.statustext("Signing setup refused: not signed with the current key",
                            mavlink2.MAV_SEVERITY_WARNING)
            return
        if self.commander.armed:
            self.statustext("Signing setup refused: vehicle armed", mavlink2.MAV_SEVERITY_WARNING)
            return
        try:
            s.set_key(bytes(m.secret_key), m.initial_timestamp)
        except (OSError, SigningKeyError) as exc:
            self.statustext(f"Signing key not stored: {getattr(exc, 'strerror', None) or exc}",
                            mavlink2.MAV_SEVERITY_ERROR)
            return
        self.statustext("Signing key set" if s.active else "Signing disabled",
                        mavlink2.MAV_SEVERITY_NOTICE)

    def _handle_gcs_message(self, link: MavlinkUdp, m) -> None:
        t = m.get_type()
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            if m.target_system in (0, self.sysid) and m.target_component in (0, 1):
                self.commands.handle(link, m)
        elif t.startswith("PARAM_"):
            if getattr(m, "target_system", self.sysid) in (0, self.sysid):
                replies, warnings = self.params.handle(m)
                for r in replies:
                    link.queue(r)
                for w in warnings:
                    link.queue(telemetry.statustext(w, mavlink2.MAV_SEVERITY_WARNING))
        elif self.logs.handle(link, m):
            pass
        elif self.mission_protocol.handles(t):
            self._handle_mission(link, m)
        elif t in PILOT_MESSAGES:
            target = (m.target, 0) if t == "MANUAL_CONTROL" else (m.target_system,
                                                                  m.target_component)
            if target[0] in (0, self.sysid) and target[1] in (0, MAV_COMP_ID_AUTOPILOT1):
                home_alt = self.home[2] if self.home is not None else math.nan
                refused = self.pilot.refused
                why = self.pilot.on_message(
                    m, self.state, self.ltp.ned_from_geodetic if self.ltp else None, home_alt,
                    self.time_us * 1e-6, time.monotonic())
                link.counters.bad_values += self.pilot.refused - refused
                if why:
                    self.statustext(why, mavlink2.MAV_SEVERITY_WARNING)
        elif t == "HEARTBEAT":
            if m.type == mavlink2.MAV_TYPE_GCS:
                # Proof of life for the data-link failsafe, on both clocks (offboard.py).
                self._gcs_heartbeat = (self.time_us * 1e-6, time.monotonic())
        elif t == "SETUP_SIGNING":
            self._setup_signing(link, m)
        elif t == "TIMESYNC" and m.tc1 == 0:
            link.queue(mavlink2.MAVLink_timesync_message(self.time_us * 1000, m.ts1))
        elif t == "FILE_TRANSFER_PROTOCOL":
            if m.target_system in (0, self.sysid) and m.target_component in (
                    0, MAV_COMP_ID_AUTOPILOT1):
                out = ftp_server.reply(bytes(m.payload))
                if out is not None:
                    link.queue(mavlink2.MAVLink_file_transfer_protocol_message(
                        0, m.get_srcSystem(), m.get_srcComponent(), list(out)))
        elif t == "PING" and m.target_system == 0:
            link.queue(mavlink2.MAVLink_ping_message(m.time_usec, m.seq, m.get_srcSystem(),
                                                     m.get_srcComponent()))
        else:
            link.counters.ignored_messages += 1

    def _handle_sensors(self, readings) -> None:
        """The hardware's readings (autopilot.hal), oldest first."""
        for r in readings:
            kind = r.kind
            if kind == KIND_IMU:
                self._last_sensor_wall = time.monotonic()  # link timer
                if self.sensor_watch.lost:
                    self._sensors_back()
                self._on_imu(r)
            elif kind == KIND_GNSS:
                self._on_gnss(r)
            elif kind == KIND_TRUTH:
                self._truth = r
            elif kind == KIND_BATTERY:
                self._on_battery(r)
            elif kind == KIND_RESTART:
                self._sensors_restarted(r)
            elif kind == KIND_CLOCK_JUMP:
                self._sensor_clock_jumped(r)

    # ---- the sensor source's life (link timers: wall time) ---------------------------------
    def _watch_sensors(self, now: float) -> None:
        """No sensor sample for a wall second or more: lost (said once), or a paused source."""
        silent_s = self.sensor_watch.check(now, self._last_sensor_wall if self.ticks else None,
                                           self.hal.beats)
        if silent_s is not None:
            print(f"autopilot: no sensor data for {silent_s:.1f} s ({self.hal.describe()}, "
                  f"clock stopped at t={self.time_us * 1e-6:.3f} s): sensors lost; serving "
                  "ground stations, waiting for the simulator", file=sys.stderr, flush=True)
            self.statustext("Sensors lost: no data from the simulator",
                            mavlink2.MAV_SEVERITY_CRITICAL)
            # A dead IMU as on real hardware: unhealthy in SYS_STATUS, arming refused.
            self.commander.health = dataclasses.replace(
                self.commander.health, gyro_ok=False, accel_ok=False, mag_ok=False,
                baro_ok=False, gps_ok=False, estimator_ok=False)
        # The clock stands still (sensors lost, or the simulator paused): the streams run on
        # simulated time and send nothing meanwhile, but a station that first speaks now must
        # still see the vehicle's health (can it arm?), not only its heartbeat.
        for link in (self.gcs, self.api):
            link.queue(telemetry.sys_status(self.snapshot()))

    def _sensors_back(self) -> None:
        silent_s = self.sensor_watch.back(time.monotonic())
        print(f"autopilot: sensor data again after {silent_s:.1f} s", file=sys.stderr,
              flush=True)
        self.statustext(f"Sensors back after {silent_s:.0f} s", mavlink2.MAV_SEVERITY_NOTICE)

    def _sensors_restarted(self, r) -> None:
        """A new simulator: whatever flew before is gone, start afresh on its samples."""
        print(f"autopilot: sensor clock went back {r.backstep_us * 1e-6:.3f} s: a new "
              "simulator; flight stack restarted, parameters kept", file=sys.stderr, flush=True)
        self._restart_flight_stack()
        self.statustext("New simulator: flight stack restarted", mavlink2.MAV_SEVERITY_NOTICE)

    def _sensor_clock_jumped(self, r) -> None:
        """The source's clock leapt forward (re-anchored by the HAL: ours continues); the
        flight goes on, but whoever watches should know its timestamps broke."""
        print(f"autopilot: sensor clock jumped {r.jump_us * 1e-6:.3f} s forward: re-anchored, "
              f"autopilot clock continues at t={r.time_us * 1e-6:.3f} s", file=sys.stderr,
              flush=True)
        self.statustext(f"Sensor clock jumped {r.jump_us * 1e-6:.0f} s: re-anchored",
                        mavlink2.MAV_SEVERITY_WARNING)

    def _receive_sensors(self, max_reads: int = 1_000_000) -> bool:
        """Read the hardware and run on what came; True if anything did."""
        self._rx_started = time.perf_counter()
        readings = self.hal.receive(max_reads)
        self._handle_sensors(readings)
        self._rx_started = 0.0
        return bool(readings)

    def _handle_sim(self, msgs) -> None:
        """MAVLink messages already received on the HIL link (tests step the node so)."""
        self._handle_sensors(self.hal.decode(msgs))

    # ---- main loop -------------------------------------------------------------------------
    def _spin_for_sim(self) -> bool:
        """Poll briefly for the next sensor reading: in lockstep the simulator's answer comes
        within a tick's compute, and waking a sleeping process on another core costs more
        than that."""
        deadline = time.perf_counter() + self._spin_s
        hal = self.hal
        while time.perf_counter() < deadline:
            if hal.readable() and self._receive_sensors(1):
                return True
        return False

    def run(self) -> None:
        # Everything built so far lives for the whole run: keep the cyclic collector from
        # re-scanning it at every full collection (those scans were the p99 cycle times).
        gc.collect()
        gc.freeze()
        hal = self.hal
        hal_fd = hal.fileno()    # None: a backend without one is polled every millisecond
        socks = [self.gcs.sock, self.api.sock] + ([hal_fd] if hal_fd is not None else [])
        links = [link for link in (self.sim, self.gcs, self.api) if link is not None]
        lockstep = hal.lockstep
        last_hello = last_service = 0.0
        try:
            while not self.stop_requested:
                if lockstep and self.logs.recorder.behind:
                    self.logs.recorder.catch_up(timeout_s=LOG_CATCH_UP_S)
                if self._spin_s > 0.0 and self._spin_for_sim():
                    # Lockstep at speed: the next sensor message is due soon, so poll, don't
                    # sleep; and serve the ground-station side (sockets, transfer timers,
                    # log replies) once per SERVICE_S of wall time, not at every tick (at
                    # 15× that was one system call and a dozen checks per 270 µs tick).
                    now = time.perf_counter()
                    if now - last_service < SERVICE_S:
                        continue
                    last_service = now
                    timeout = 0.0
                else:
                    timeout = 0.05 if hal_fd is not None else 0.001
                    if self.gcs.has_pending or self.api.has_pending or self.logs.busy:
                        timeout = min(timeout, MavlinkUdp.COALESCE_S)  # telemetry or a log waits
                ready, _, _ = select.select(socks, [], [], timeout)
                if hal_fd in ready if hal_fd is not None else hal.readable():
                    self._receive_sensors()
                if self.gcs.sock in ready:
                    self._handle_gcs(self.gcs)
                if self.api.sock in ready:
                    self._handle_gcs(self.api)
                if self.reboot_requested:
                    self._soft_reboot()
                for link, msg in self.mission_protocol.tick(time.monotonic()):
                    link.queue(msg)
                    link.flush()
                self.logs.poll()
                self.gcs.flush_coalesced()
                self.api.flush_coalesced()
                now = time.monotonic()
                if now - last_hello > 1.0 and now - self._last_sensor_wall > 1.0:
                    # No simulated time is passing (simulator absent or waiting): keep the
                    # links alive on wall time — a link timer, and the udpout first word.
                    last_hello = now
                    self._watch_sensors(now)
                    for link in links:
                        link.send(telemetry.heartbeat(self.snapshot()))
        finally:
            try:
                self.signing.save()
            except OSError as exc:
                print(f"autopilot: signing timestamp not saved: {exc}", file=sys.stderr,
                      flush=True)
            self.logs.close()
            self.gcs.close()
            self.api.close()
            hal.close()


def _u16_or_unknown(v: float) -> int:
    """A MAVLink uint16 field, 65535 (UINT16_MAX: unknown) for non-finite values."""
    return min(65535, max(0, int(round(v)))) if math.isfinite(v) else 65535


def _estimator_report(status, out) -> dict:
    """ESTIMATOR_STATUS contents (flags, test ratios, accuracies) from the EKF's status."""
    flags = 0
    if status.attitude_converged:
        flags |= mavlink2.ESTIMATOR_ATTITUDE
    if status.velocity_converged:
        flags |= mavlink2.ESTIMATOR_VELOCITY_HORIZ | mavlink2.ESTIMATOR_VELOCITY_VERT
    if status.position_converged:
        flags |= (mavlink2.ESTIMATOR_POS_HORIZ_REL | mavlink2.ESTIMATOR_POS_HORIZ_ABS
                  | mavlink2.ESTIMATOR_POS_VERT_ABS | mavlink2.ESTIMATOR_PRED_POS_HORIZ_REL
                  | mavlink2.ESTIMATOR_PRED_POS_HORIZ_ABS)
    if not status.gps_aided:
        flags |= mavlink2.ESTIMATOR_CONST_POS_MODE  # holding a fake position, as PX4 says
    r = status.test_ratios

    def ratio(v: float) -> float:
        return 0.0 if math.isnan(v) else float(v)

    std = out.pos_std_ned_m
    return {"ekf_flags": flags,
            "ekf_ratios": (ratio(max(r.gps_vel_h, r.gps_vel_v)), ratio(r.gps_pos_h),
                           ratio(r.gps_pos_v), ratio(r.heading), 0.0),
            "pos_std_h_m": float(max(std[0], std[1])), "pos_std_v_m": float(std[2])}
