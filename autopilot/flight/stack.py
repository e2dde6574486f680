"""FlightStack: estimator → commander/navigator/failsafe → controller → mixer, pure.

One IMU sample is one cycle, in the order the node calls it (the answer leaves between the
second and third step, so the lockstep waits on as little as possible):

1. ``begin_imu(frame)``: the sample's time step and the EKF's prediction;
2. ``control(dt_s)``: attitude, rate and mixer, the motor commands that answer it;
   ``actuator_commands()`` gives them as they go out;
3. ``after_answer(dt_s)``: the outer loops (land detector, commander, navigator, failsafes,
   position), every QS_POS_LOOP_DIV-th sample;
4. ``fuse(frame, outer_ran)``: magnetometer and barometer fusion, the EKF's delayed step;
5. ``update_health()`` at 10 Hz: the pre-arm and SYS_STATUS health.

GNSS fixes, battery states and ground truth come in through ``on_gnss``, ``on_battery`` and
``truth``; commands through ``switch_mode``, ``takeoff``, ``set_home`` and the components.
Wall time (``wall_s``, set by the owner) only feeds link timers (offboard and data-link loss).
"""
from __future__ import annotations

import math

import numpy as np

from autopilot.flight.commander import (EXTERNAL_MODES, NO_POSITION_MODES, Commander, HealthReport,
                                 Outcome, Result)
from autopilot.control.cascade import (AttitudeOverride, CascadedPid, TrajectorySetpoint,
                                       VehicleState)
from autopilot.control.registry import ControllerRegistry
from autopilot.estimator import BaroSample, Ekf, GpsSample
from autopilot.flight.failsafe import Action, Failsafe, FailsafeInputs
from autopilot.flight.events import (SEVERITY_CRITICAL, SEVERITY_INFO, SEVERITY_WARNING,
                                     FlightEvents)
from autopilot.flight.param_table import build_param_store
from quadsitl.geofence import Geofence, zones_from_items
from autopilot.flight.hover_learning import HoverLearning
from autopilot.flight.land_detector import LandDetector
from autopilot.flight.mission_executor import MissionExecutor
from quadsitl.modes import FlightMode
from autopilot.flight.motor_monitor import MotorMonitor
from autopilot.flight.navigator import Navigator
from autopilot.flight.offboard import elapsed_on_link_s
from autopilot.flight.pilot_inputs import PilotInputs, climbing
from quadsitl import mission_item as mi
from quadsitl.earth import earth_field_ned_gauss
from quadsitl.geodesy import LocalTangentPlane
from quadsitl.rotation import euler_from_quat

IDLE_COMMAND = 0.1              # armed on the ground: props turn slowly, as PX4's idle PWM
POSITION_VALID_STD_M = 2.0      # horizontal 1σ below which the local position is usable
# Learned hover thrust this far (relative) from MPC_THR_HOVER: not the configured airframe,
# and the models built on its file (motor monitor, model-based controllers) stand down.
FRAME_MISMATCH = 0.2


class FlightStack:
    def __init__(self, af, mission_store, events: FlightEvents | None = None,
                 configure=None, solver_clock=None):
        """``af``: the airframe (quadsitl.airframe); ``mission_store``: the mission, fence and
        rally lists it flies (autopilot.mission.MissionStore); ``configure(store)``: sets
        stored and start-up parameter values before the components are built from them;
        ``solver_clock``: the wall clock the NMPC's watchdog times its solves with (none:
        only failed solves hand over)."""
        self.af = af
        self.events = events if events is not None else FlightEvents()
        self.cascade = CascadedPid(af, compiled=True)
        self.controllers = ControllerRegistry(self.cascade, solver_clock)
        self.store = build_param_store(self.cascade)
        self.defaults = self.store.values()
        if configure is not None:
            configure(self.store)
        self.ekf = Ekf(self.store.ekf, compiled=True)
        self.commander = Commander(self.store.commander)
        self.land_detector = LandDetector(self.store.land)
        self.navigator = Navigator(self.store.nav)
        self.failsafe = Failsafe(self.store.failsafe)
        self.motor_monitor = MotorMonitor(af)
        self.hover = HoverLearning(self.store.hte, self.store.pos.thr_hover)
        self._learned_weight_n: float | None = None
        self._cascade_flew = False
        self._gains_reported = False
        self.geofence = Geofence()
        self.terminated = False          # DO_FLIGHTTERMINATION or a Terminate failsafe
        self._terminate_requested = False
        self.gcs_heartbeat: tuple | None = None   # (sim_s, wall_s) of the latest GCS heartbeat
        self.stream_failsafe_mode = None   # the mode an offboard/stick-loss failsafe chose
        self._failsafe_dt_s, self._failsafe_due = 0.0, False
        self.pilot = PilotInputs(self.store.offboard, self.store.manual, self.store.pos,
                                 self.store.att)
        self.state: VehicleState | None = None
        self.apply_params(announce=False)
        self.wall_s = 0.0                # the owner's wall clock: link timers only
        self.mission_store = mission_store
        self.mission_items: list[mi.MissionItem] = list(
            mission_store.items(mi.MISSION_TYPE_MISSION))
        self.last_imu = None        # the latest ImuFrame
        self.last_gnss = None       # GnssFix
        self.last_baro = None       # BaroReading
        self.last_mag = None        # MagSample (the compass runs slower than the IMU)
        self.time_us = 0
        self.last_sensor_us: int | None = None
        self.first_sensor_us: int | None = None
        self.ltp: LocalTangentPlane | None = None
        self._baro_ref_m: float | None = None
        self._baro_ref_samples: list[float] = []
        self._gps_ok = False
        self._last_gps_us = -10**12
        self._last_mag_us = -10**12
        self._last_accel_us = -10**12
        self._last_gyro_us = -10**12
        self.truth = None           # GroundTruth (simulators only)
        self.battery = (0.0, 0.0, -1)   # volts, amps, percent
        self.home: tuple | None = None
        self._thrust_n = 0.0
        self._reset_outer_loop()
        self.state = VehicleState((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0),
                                  (0.0, 0.0, 0.0))
        self.motor_cmd = (0.0, 0.0, 0.0, 0.0)
        self.cmd_in_force = (0.0, 0.0, 0.0, 0.0)   # the commands last sent to the motors
        self._ekf_deferred = False
        self._converged_until_us = -1
        self.cascade_status = None
        self.gyro_frd_radps = (0.0, 0.0, 0.0)   # calibrated: offsets subtracted
        self.ekf_health = None      # (EKF status, output) at the last health update

    def statustext(self, text: str, severity: int = SEVERITY_INFO) -> None:
        self.events.statustext(text, severity)

    # ---- the cycle -------------------------------------------------------------------------
    def begin_imu(self, frame) -> float | None:
        """Take an IMU sample: its time step, and the EKF's prediction on it. None for a
        sample seen already (the simulator resends while it waits): answer it again."""
        t_us = frame.time_us
        dt_s = 0.004 if self.last_sensor_us is None else (t_us - self.last_sensor_us) * 1e-6
        if dt_s <= 0.0:
            return None
        if self.first_sensor_us is None:
            self.first_sensor_us = t_us
        self.last_sensor_us = t_us
        self.time_us = t_us
        self.last_imu = frame
        if frame.accel_ok:
            self._last_accel_us = t_us
        if frame.gyro_ok:
            self._last_gyro_us = t_us
        cal = self.store.cal
        g = frame.gyro_frd_radps
        gyro = (g[0] - cal.x_off_radps, g[1] - cal.y_off_radps, g[2] - cal.z_off_radps)
        self.gyro_frd_radps = gyro
        self.ekf.propagate_imu_values(t_us * 1e-6, frame.accel_frd_mps2, gyro, dt_s)
        return dt_s

    def actuator_commands(self) -> tuple[list[float], bool]:
        """The motor commands going out now (non-finite ones as 0; all 0 disarmed), and
        whether armed."""
        armed = self.commander.armed
        cmds = [c if math.isfinite(c) else 0.0 for c in self.motor_cmd] if armed else [0.0] * 4
        self.cmd_in_force = cmds
        return cmds, armed

    def after_answer(self, dt_s: float) -> bool:
        """What steers the next samples, once the answer is out: the rate loop's oscillation
        watch, and the outer loops when due. True if they ran."""
        if self._cascade_flew:
            self.cascade.watch_oscillation(dt_s)
        return self._position_control(dt_s)

    def fuse(self, frame, outer_ran: bool) -> None:
        """The sample's compass and barometer into the EKF, and its delayed-horizon step."""
        t_us = frame.time_us
        mag = frame.mag()
        if mag is not None:
            self._last_mag_us = t_us
            self.last_mag = mag
            self.ekf.fuse_mag(mag)
        baro = frame.baro()
        if baro is not None:
            self.last_baro = baro
            if self._baro_ref_m is None:
                self._baro_ref_samples.append(baro.pressure_alt_m)
                if len(self._baro_ref_samples) >= 50:
                    self._baro_ref_m = float(np.mean(self._baro_ref_samples))
            else:
                self.ekf.fuse_baro(BaroSample(t_us * 1e-6, baro.pressure_alt_m - self._baro_ref_m))
        # A filter step due on a tick the outer loop ran in waits for the next tick (once):
        # the work after the answer is spread over the ticks (the simulator's step runs
        # meanwhile; a tick with little to do only waits for it).
        defer = outer_ran and not self._ekf_deferred and self.ekf.delayed_step_due()
        if not defer:
            self.ekf.run_delayed()
        self._ekf_deferred = defer

    # ---- parameters, sensors, estimate, health ----------------------------------------------
    def apply_params(self, announce: bool = True) -> None:
        s = self.store
        self.ekf.set_params(s.ekf)
        self.commander.params = s.commander
        self.land_detector.params = s.land
        self.navigator.params = s.nav
        self.failsafe.params = s.failsafe
        self.cascade.position.params = s.pos
        self.hover.set_params(s.hte, s.pos.thr_hover)
        self.cascade.position.set_hover_thrust(self.hover.hover_thrust())
        self.cascade.attitude.params = s.att
        self.cascade.rate.params = s.rate
        self.cascade.guard.params = s.osc
        self.cascade.mixer.params = s.mixer
        self.cascade.params = s.cascade
        self.controllers.set_params(s.composite, s.dmc, s.nmpc)
        self.pilot.set_params(s.offboard, s.manual, s.pos, s.att)
        text = self.controllers.select(s.ctrl.ctrl, self.state)
        if text and announce:   # after start-up: say so
            self.statustext(text)

    def on_gnss(self, fix) -> None:
        self.last_gnss = fix
        if fix.fix_type < 3:
            self._gps_ok = False
            return
        lat, lon, alt = fix.lat_deg, fix.lon_deg, fix.alt_amsl_m
        if self.ltp is None:
            # The local frame's origin is the first 3D fix, as PX4's EKF origin.
            self.ltp = LocalTangentPlane(lat, lon, alt)
            self.events.origin_set(lat, lon, alt)
            self._fence_changed()   # fence vertices have a local place now
            self.ekf.set_earth_field(earth_field_ned_gauss(lat, lon, alt))
        n, e, d = self.ltp.ned_from_geodetic(lat, lon, alt)
        self._gps_ok = True   # a 3D fix; its quality is a pre-arm check of its own
        self._last_gps_us = self.time_us
        self.ekf.fuse_gps(GpsSample(self.time_us * 1e-6, (n, e, d), fix.vel_ned_mps,
                                    fix.h_acc_m, fix.v_acc_m, fix.fix_type, fix.satellites))

    def on_battery(self, b) -> None:
        # (volts, amps, percent) as SYS_STATUS has them: −0.01 A / −1 % for unknown
        a, frac = b.current_a, b.remaining_frac
        self.battery = (b.voltage_v, a if a == a else -0.01,
                        int(round(frac * 100.0)) if frac == frac else -1)

    def _estimate(self) -> VehicleState:
        if self.store.commander.use_ground_truth and self.truth is not None and self.ltp:
            tr = self.truth
            n, e, d = self.ltp.ned_from_geodetic(tr.lat_deg, tr.lon_deg, tr.alt_amsl_m)
            return VehicleState((n, e, d), tr.vel_ned_mps, tr.q_wxyz, tr.rates_frd_radps)
        return VehicleState(*self.ekf.control_state())

    def update_health(self) -> None:
        """Sensor and estimator health for the pre-arm checks and SYS_STATUS, at 10 Hz."""
        out = self.ekf.output()
        ekf_status = self.ekf.status()
        self.ekf_health = (ekf_status, out)   # ESTIMATOR_STATUS is made of these
        # Convergence as a pre-arm check, with hold-off: a variance hovering at its threshold
        # must not make "ready to arm" flicker.
        if ekf_status.converged and self.ltp is not None:
            self._converged_until_us = self.time_us + 2_000_000
        converged = self.time_us < self._converged_until_us
        truth_ok = bool(self.store.commander.use_ground_truth and self.truth is not None
                        and self.ltp)
        pos_std = out.pos_std_ned_m
        position_ok = truth_ok or (out.flags.aligned and out.flags.gps_aided
                                   and float(max(pos_std[0], pos_std[1])) < POSITION_VALID_STD_M)
        fs, ekf_p, g = self.store.failsafe, self.store.ekf, self.last_gnss
        gps_quality = ""   # the EKF's own GPS quality gates, as PX4's pre-arm GPS check
        if g is not None and g.satellites < ekf_p.req_nsats:
            gps_quality = f"GPS satellites {g.satellites} < {ekf_p.req_nsats}"
        elif g is not None and not g.h_acc_m <= ekf_p.req_eph_m:
            gps_quality = f"GPS horizontal accuracy {g.h_acc_m:.1f} m too low"
        pct = self.battery[2]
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

    def control(self, dt_s: float) -> None:
        """Attitude, rate and mixer: the motor commands that answer this sensor sample."""
        self.state = state = self._estimate()
        armed = self.commander.armed
        landed = self.landed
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
            st = ctrl.update(state, self.setpoint, dt_s, landed, armed, override)
        self.cascade_status = st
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
            self.statustext(text, SEVERITY_WARNING)
        if self.controllers.pid_flies and self.cascade.override is None:
            # (the other controllers run their position loop inline; an offboard attitude
            # target replaces it)
            self.cascade.update_position(state, self.setpoint, outer_dt_s,
                                         landed=self.landed, armed=self.commander.armed)
        return True

    def _reset_outer_loop(self) -> None:
        self.setpoint = TrajectorySetpoint()
        self.landed = True      # the land detector's own start
        self._climbing = False
        self._outer_dt_s = 0.0
        self._outer_calls = 0
        self._outer_ran = False       # not yet since the reset: run at the next sample

    def _outer_loop(self, state: VehicleState, dt_s: float) -> None:
        armed = self.commander.armed
        position = self.cascade.position
        thrust_frac = self._thrust_n / position.max_thrust_n
        imu = self.last_imu
        if imu is not None:
            self.hover.update(dt_s, armed, not self.landed, thrust_frac, state.q_wxyz,
                              imu.accel_frd_mps2, state.vel_ned_mps)
        # The frame's own hover thrust, never the airframe file's mass: the position loop's
        # feed-forward, the land detector and the motor monitor all fly on it.
        position.set_hover_thrust(self.hover.hover_thrust())
        hover = position.hover_thrust
        self._judge_frame(armed, position.max_thrust_n)
        vz_sp = self.setpoint.vel_ned_mps[2]
        descending = math.isfinite(vz_sp) and vz_sp >= 1.1 * self.store.land.z_vel_max_mps
        self.landed = landed = self.land_detector.update(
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
            self.setpoint = sp = self.pilot.setpoint(mode, state, dt_s, self.time_us * 1e-6,
                                                      self.wall_s, hold)
            self._climbing = climbing(sp, state)
            self._attitude_override(self.pilot.attitude_target() if mode == FlightMode.OFFBOARD
                                    else None)
            return
        self._attitude_override(None)
        self.setpoint = self.navigator.update(mode, dt_s, state.pos_ned_m, landed,
                                               euler_from_quat(state.q_wxyz)[2])
        self._climbing = mode == FlightMode.TAKEOFF or (
            mode == FlightMode.MISSION and self.navigator.mission is not None
            and self.navigator.mission.taking_off)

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
                                .format(*scales), SEVERITY_WARNING)

    def _stand_down_models(self, hover: float, configured: float) -> None:
        """The motor monitor and the model-based controllers, once each (≤ 50 characters: one
        STATUSTEXT each)."""
        mm = self.motor_monitor
        if not mm.stood_down:
            mm.stand_down()
            self.statustext(f"Motor monitor off: frame differs, hover {hover:.2f}",
                            SEVERITY_WARNING)
        text = self.controllers.stand_down(f"hover {hover:.2f} not {configured:.2f}")
        if text:
            self.statustext(text, SEVERITY_WARNING)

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
        fs = self.pilot.failsafe(mode, self.time_us * 1e-6, self.wall_s,
                                 self.commander.health.position_ok, self.home is not None)
        if fs is None:
            return mode
        for text in fs.texts:
            self.statustext(text, SEVERITY_CRITICAL)
        if fs.disarm:
            self.commander.disarm(True, force=True, reason="failsafe")
        elif fs.mode is not None:
            if self.switch_mode(fs.mode).result != Result.ACCEPTED:
                self.switch_mode(FlightMode.LAND)
        for text in self.commander.take_events():
            self.statustext(text)
        self.stream_failsafe_mode = self.commander.mode if self.commander.armed else None
        return self.commander.mode

    def _failsafe_tick(self, state: VehicleState, landed: bool, dt_s: float) -> None:
        """Measure every failsafe condition, act on those that start (the most severe)."""
        imu = self.last_imu
        if imu is not None:
            self.motor_monitor.update(self.cmd_in_force, imu.accel_frd_mps2,
                                      self.gyro_frd_radps, not landed, dt_s)
        p = self.store.failsafe
        hb = self.gcs_heartbeat
        now_s = self.time_us * 1e-6
        silence = elapsed_on_link_s(hb, now_s, self.wall_s) if hb is not None else 0.0
        home = self.home[3:6] if self.home is not None else None
        breach = self.geofence.breach(state.pos_ned_m, home, p.gf_max_hor_m, p.gf_max_ver_m) \
            if self.ltp is not None else ""
        pct = self.battery[2]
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
            self.events.log_event(self.time_us, "failsafe", trig.name, action=trig.action.name,
                                     reason=trig.reason)
            if not cmdr.armed and trig.action != Action.TERMINATE:
                continue   # on the ground it only blocks arming (pre-arm check)
            for text in trig.texts:
                self.statustext(text, SEVERITY_CRITICAL)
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
            self.events.mission_item_reached(seq)
            if ex.index < len(self.mission_items):
                self.mission_store.set_current(ex.index)  # pause/resume continues from here
            self.events.mission_current_changed()
        if ex.home_request is not None and self.ltp is not None:   # DO_SET_HOME
            self.set_home(*self.ltp.geodetic_from_ned(*ex.home_request))
            ex.home_request = None
        if ex.wants_rtl:
            ex.wants_rtl = False
            self.mission_store.set_current(0)
            self.commander.mode = FlightMode.RTL
            self.statustext("Mission finished: returning to launch")
            self.events.mission_current_changed()
        elif ex.finished and self.commander.armed:
            self.mission_store.set_current(0)  # flying it again starts from the top
            if self.land_detector.landed:
                self.commander.disarm(True, reason="mission complete, landed")
            else:
                self.commander.mode = FlightMode.LOITER
            self.statustext("Mission finished")
            self.events.mission_current_changed()

    def set_home(self, lat: float, lon: float, alt: float) -> None:
        n, e, d = self.ltp.ned_from_geodetic(lat, lon, alt)
        self.home = (lat, lon, alt, n, e, d)
        self.navigator.home_ned_m = (n, e, d)
        self.events.home_changed()   # relative-altitude items have their place now, too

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
            refusal = self.pilot.entry_refusal(mode, self.time_us * 1e-6, self.wall_s,
                                               self.commander.health.position_ok)
            if refusal is not None:   # PX4: "Switching to … is currently not available", why
                self.statustext(refusal[0], SEVERITY_WARNING)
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
            self.stream_failsafe_mode = None   # a new mode ends a stream failsafe's hold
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
                self.events.mission_current_changed()
            else:
                self.navigator.enter(mode, self.state)
                self.pilot.enter(mode, self.state)
        return out

    def _item_ned(self, item: mi.MissionItem) -> tuple[float, float, float]:
        alt = item.z + (self.home[2] if item.frame in mi.RELATIVE_ALT_FRAMES else 0.0)
        return self.ltp.ned_from_geodetic(item.x * 1e-7, item.y * 1e-7, alt)

    def restart(self) -> None:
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

    def mission_list_changed(self, *args) -> None:
        items = list(self.mission_store.items(mi.MISSION_TYPE_MISSION))
        if items != self.mission_items:
            self.mission_items = items
            if self.navigator.mission is not None and self.commander.mode != FlightMode.MISSION:
                self.navigator.mission = None  # a new plan starts from its current item
            self.events.mission_plan_changed()
        self._fence_changed()

    def go_to_mission_item(self, seq: int) -> None:
        """MISSION_SET_CURRENT while flying the mission: go on with that item (as PX4; it is
        how an operator moves on from NAV_LOITER_UNLIM)."""
        ex = self.navigator.mission
        if ex is not None and self.commander.mode == FlightMode.MISSION:
            ex.set_current(seq)

    def mission_plan_places(self) -> list:
        """Each mission item's NED place where known (None elsewhere): the log's
        path-vs-plan."""
        return [self._item_ned(it) if self.ltp is not None and self.home is not None
                and it.frame in mi.GLOBAL_FRAMES and (it.x or it.y) else None
                for it in self.mission_items]
