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
import os
import select
import sys
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.dialects.v20 import development as mavlink_dev

from autopilot.flight.commander import Outcome, Result
from autopilot.control.registry import CONTROLLER_NAMES
from autopilot.flight.events import FlightEvents
from autopilot.flight.stack import FlightStack
from autopilot.flight_recording import FlightRecording
from autopilot.flightlog.recorder import LOG_QUEUE_ITEMS
from autopilot.hal import KIND_BATTERY, KIND_GNSS, KIND_IMU, KIND_RESTART, KIND_TRUTH, Hal
from autopilot.hal.clock import KIND_CLOCK_JUMP
from autopilot.hal.link_watch import SensorLinkWatch
from autopilot.hal.mavlink_hil import MavlinkHil
from autopilot.mavlink import standard_modes, telemetry
from autopilot.mavlink.commands import PX4_VERSION, CommandHandler
from autopilot.mavlink.gcs_messages import GcsMessages
from autopilot.mavlink.link_health import RxReport
from autopilot.mavlink.param_protocol import ParamProtocol
from autopilot.mavlink.snapshot import SnapshotBuilder
from autopilot.mavlink.streams import (
    API_RATES_HZ,
    BUILDERS,
    GCS_RATES_HZ,
    MSG_IDS,
    SIM_RATES_HZ,
    Stream,
)
from autopilot.mission import MissionProtocol, MissionStore, MissionStoreError
from autopilot.param_file import ParamFile
from quadsitl import mission_item as mi
from quadsitl.airframe import load_airframe
from quadsitl.mavlink_udp import MavlinkUdp
from quadsitl.modes import FlightMode
from quadsitl.paramspec import ParamError
from quadsitl.perf import PerfSamples, budget_row
from quadsitl.ports import api_peer_port, instance_ports
from quadsitl.signing import KeyStore, Signing, SigningKeyError

MAV_COMP_ID_AUTOPILOT1 = 1
SIGNING_SAVE_S = 60.0         # wall seconds between saves of the signing timestamp
# Lockstep: with the log's queue behind, the loop lets the writer thread catch up before it
# takes the next sample (the simulator waits meanwhile, so logs stay whole at any speed and
# the vehicle sees nothing), at most this wall time per wait (links are served between).
LOG_CATCH_UP_S = 0.1
SERVICE_S = 0.001    # wall time between services of the ground-station side in lockstep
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


class AutopilotNode(FlightEvents):
    """The flight stack (autopilot.flight) on its hardware (autopilot.hal) and behind its
    ground-station links: it is the stack's FlightEvents, sending what it says on."""

    def __init__(self, cfg: ApConfig, hal: Hal | None = None):
        """``hal``: the sensor/actuator backend (autopilot.hal); default the MAVLink-HIL one
        on ``cfg.sim``."""
        self.cfg = cfg
        self.af = load_airframe(cfg.airframe)
        self.sysid = 1 + cfg.instance
        self.mission_store = MissionStore(directory=cfg.storage_dir)
        if cfg.storage_dir is not None:
            try:
                self.mission_store.load()
            except MissionStoreError as exc:
                print(f"autopilot: stored missions not loaded: {exc}", file=sys.stderr,
                      flush=True)
        self.storage = ParamFile(cfg.storage_dir) if cfg.storage_dir else None

        def configure(store):    # what is stored, then the command line's --param
            if self.storage is not None:
                self.storage.load_into(store)
            for name, value in (cfg.params or {}).items():
                store.set(name, value)
        # The NMPC's watchdog times its solves on the performance counter: real time, as a
        # flight controller's deadline is.
        self.stack = FlightStack(self.af, self.mission_store, self, configure,
                                 solver_clock=time.perf_counter)
        self.store = self.stack.store
        self.params = ParamProtocol(self.store, self._param_changed)

        # Boot-relative: the simulator's time may start anywhere (the Unix epoch, say);
        # time_boot_ms in everything the vehicle says starts at 0 on its first sample.
        ports = instance_ports(cfg.instance)
        self.hal = hal if hal is not None else MavlinkHil.open(
            cfg.sim or f"udpin:127.0.0.1:{ports.sim}", self.sysid, MAV_COMP_ID_AUTOPILOT1,
            boot_relative=True)
        self.sim = self.hal.link     # the HIL link also carries a heartbeat; None elsewhere
        self.gcs = MavlinkUdp("udpin", cfg.gcs_bind, ports.gcs, self.sysid,
                              MAV_COMP_ID_AUTOPILOT1, default_peer=cfg.gcs_remote,
                              multi_peer=True, dialect=mavlink_dev)
        self.api = MavlinkUdp("udpin", cfg.gcs_bind, ports.api, self.sysid,
                              MAV_COMP_ID_AUTOPILOT1,
                              default_peer=cfg.api_remote or ("127.0.0.1",
                                                              api_peer_port(cfg.instance)),
                              multi_peer=True, dialect=mavlink_dev)
        self.signing = self._open_signing(cfg.storage_dir)
        self._signing_saved_at = time.monotonic()
        self.rx_report = RxReport()
        self.streams = [Stream(self.gcs, GCS_RATES_HZ),
                        Stream(self.api, API_RATES_HZ, self.store.tlm.api_wall_cap)]
        if self.sim is not None:
            self.streams.append(Stream(self.sim, SIM_RATES_HZ))
        self.commands = CommandHandler(self)
        self.gcs_messages = GcsMessages(self)
        self.logs = FlightRecording(self, cfg.log_dir, cfg.log_split, queue_max=cfg.log_queue)
        self.reboot_requested = False
        self._snapshots = SnapshotBuilder()
        self.stop_requested = False
        self._spin_s = cfg.spin_s if len(os.sched_getaffinity(0)) > 1 else 0.0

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
        self._next_health_us = 0
        self._next_mission_current_us = 0
        self._next_controller_report_us = 0
        self._reported_mode = None
        self._last_sensor_wall = -1e9
        self.sensor_watch = SensorLinkWatch()
        self.mission_protocol = MissionProtocol(self.mission_store, self.sysid,
                                                MAV_COMP_ID_AUTOPILOT1,
                                                on_list_changed=self.stack.mission_list_changed,
                                                on_current_changed=self.stack.go_to_mission_item)

    @property
    def time_us(self) -> int:
        return self.stack.time_us

    # ---- parameters -----------------------------------------------------------------------
    def _apply_params(self) -> None:
        s = self.store
        self.signing.mode = s.signing.mode
        self.streams[1].wall_cap = s.tlm.api_wall_cap
        self.stack.apply_params()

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
        for name, value in self.stack.defaults.items():
            self.store.set(name, value)
        self._param_changed("")
        return Outcome(Result.ACCEPTED)

    # ---- sensors --------------------------------------------------------------------------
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
        """The cycle (autopilot.flight.stack); returns the perf_counter time it ended."""
        s = self.stack
        s.wall_s = self._last_sensor_wall    # link timers' clock
        dt_s = s.begin_imu(frame)
        if dt_s is None:
            return self._send_actuators(frame.time_us)
        perf = time.perf_counter
        t1 = perf()
        self.predict_perf.add(t1 - started)
        control_perf = self._control_perf[s.controllers.selected]
        s.control(dt_s)
        if s.cascade_status.solved:   # timed on the solver's own clock
            self.nmpc_perf.add(s.cascade_status.solve_time_s)
        t2 = perf()
        control_perf.add(t2 - t1)
        t3 = self._send_actuators(frame.time_us)
        self.output_perf.add(t3 - t2)
        # The answer is on its way and the simulator computes its next tick meanwhile: the
        # outer loops, the filter's delayed-horizon step, health and telemetry run now, off
        # the lockstep's critical path (PX4 runs them apart from the rate loop, too).
        outer_ran = s.after_answer(dt_s)
        t4 = perf()
        if outer_ran:
            self.outer_perf.add(t4 - t3)
        if self.commands.calibrating:
            self.commands.on_gyro_sample(frame.time_us * 1e-6, frame.gyro_frd_radps)
        s.fuse(frame, outer_ran)
        t5 = perf()
        self.fusion_perf.add(t5 - t4)
        if s.time_us >= self._next_health_us:
            self._next_health_us = s.time_us + 100_000
            s.update_health()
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

    # ---- what the flight stack says (autopilot.flight.events.FlightEvents) -----------------
    def log_event(self, time_us: int, kind: str, name: str, **fields) -> None:
        self.logs.recorder.event(time_us, kind, name, **fields)

    def origin_set(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> None:
        self.logs.recorder.set_origin(lat_deg, lon_deg, alt_amsl_m)

    def home_changed(self) -> None:
        for link in (self.gcs, self.api):
            link.queue(telemetry.home_position(self.snapshot()))
        self.mission_plan_changed()

    def mission_plan_changed(self) -> None:
        """The plan and each item's NED place (where known) for the log's path-vs-plan."""
        s = self.stack
        self.logs.recorder.mission_plan(s.time_us, s.mission_items, s.mission_plan_places())

    def mission_item_reached(self, seq: int) -> None:
        for link in (self.gcs, self.api):
            link.queue(mavlink2.MAVLink_mission_item_reached_message(seq))

    def mission_current_changed(self) -> None:
        self._send_mission_current()

    def _send_mission_current(self) -> None:
        """MISSION_CURRENT from the mission protocol, told the executor's state (so its own
        answers to MISSION_SET_CURRENT say the same)."""
        ex = self.stack.navigator.mission
        flying_it = self.stack.commander.mode == FlightMode.MISSION
        if ex is not None and ex.finished:
            state = mavlink2.MISSION_STATE_COMPLETE
        elif flying_it:
            state = mavlink2.MISSION_STATE_ACTIVE
        elif ex is not None and ex.index > 0:
            state = mavlink2.MISSION_STATE_PAUSED
        else:
            state = mavlink2.MISSION_STATE_NOT_STARTED
        mode = 1 if flying_it else (2 if state == mavlink2.MISSION_STATE_PAUSED else 0)
        if flying_it and ex is not None and ex.index < len(self.stack.mission_items):
            self.mission_store.set_current(ex.index)
        msg = self.mission_protocol.mission_current_message(state, mode)
        for link in (self.gcs, self.api):
            link.queue(msg)

    def _send_actuators(self, t_us: int) -> float:
        """The answer to the IMU sample of ``t_us``; returns the perf_counter time it left."""
        cmds, armed = self.stack.actuator_commands()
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
        tick_s = ((self.stack.last_sensor_us - self.stack.first_sensor_us) * 1e-6 / (n - 1)
                  if n > 1 else 0.004)
        outer_s = tick_s * self.stack.cascade.params.pos_loop_div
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
        return self._snapshots.build(self.stack, self.rx_report)

    def _emit_telemetry(self) -> None:
        mode = self.stack.commander.mode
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
        report = self.stack.controllers.report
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

    def _report_hover_thrust(self) -> None:
        """Once a simulated second: the estimate to both stations, and to the log in flight."""
        hte = self.stack.hover.status()
        for name, value in telemetry.hover_thrust_values(hte):
            msg = telemetry.named_value_float(self.time_us // 1000, name, value)
            for link in (self.gcs, self.api):
                link.queue(msg)
        if self.stack.commander.armed:
            self.logs.recorder.event(self.time_us, "hover_thrust", "estimate",
                                     hover_thrust=hte.hover_thrust, variance=hte.variance,
                                     valid=hte.valid)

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
            self.stack.mission_list_changed()
        else:
            # Nothing stored (no --storage-dir, a PX4 without SD card): what was set since
            # start is lost; the defaults and the command line's --param come back.
            for name, value in {**self.stack.defaults, **(self.cfg.params or {})}.items():
                self.store.set(name, value)
        self._apply_params()
        self.stack.restart()
        self.statustext("Rebooted: flight stack restarted", mavlink2.MAV_SEVERITY_NOTICE)

    # ---- missions --------------------------------------------------------------------------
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
        ex = self.stack.navigator.mission
        if reset and ex is not None:
            ex.reset_jumps()
        self.stack.go_to_mission_item(seq)
        return Outcome(Result.ACCEPTED,
                       follow_up=(self.mission_protocol.mission_current_message(),))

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
                self.stack.on_gnss(r)
            elif kind == KIND_TRUTH:
                self.stack.truth = r
            elif kind == KIND_BATTERY:
                self.stack.on_battery(r)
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
            self.stack.commander.health = dataclasses.replace(
                self.stack.commander.health, gyro_ok=False, accel_ok=False, mag_ok=False,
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
        self.stack.restart()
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
                    self.gcs_messages.handle(self.gcs)
                if self.api.sock in ready:
                    self.gcs_messages.handle(self.api)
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
