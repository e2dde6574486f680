"""``quadsitl fly MISSION_FILE``: a headless scripted mission on a freshly started stack.

1. Check everything that can be checked alone first — the mission file (a bad field names its
   item; a place more than 10 km from the simulated home is a mistake too), the options, the
   airframe, the instance's UDP ports — and start nothing if any is wrong.
2. Start the autopilot and the simulator as ``quadsitl run`` does (``quadsitl_app.launch``), with a
   fresh parameter/mission store unless ``--storage-dir`` says otherwise.
3. Connect as a ground station on ``udpout:127.0.0.1:18570+I`` and fly the file with
   :mod:`gcs_scripts.fly_mission` (the same code as the operator tool), while listening to the
   simulator's control link (UDP 127.0.0.1:14600+I) for ground truth and touchdown speeds.
4. Stop both processes (SIGINT, their clean stop) and, with ``--report DIR``, write
   ``DIR/summary.json`` and the processes' logs ``DIR/autopilot.log``, ``DIR/simulator.log``.

summary.json (SI units; "truth" = the simulator's ground truth, "estimate" = what the vehicle
reported in GLOBAL_POSITION_INT):

- ``mission_file``, ``items``, ``completed``, ``exit_code``, ``result`` (the reason);
- the run's settings (speed, instance, airframe, home, wind, seed, params);
- ``wall_duration_s`` (the whole command), ``flight_wall_duration_s`` and
  ``flight_sim_duration_s`` (arming to the end), ``sim_time_end_s``;
- ``reached``: one entry per MISSION_ITEM_REACHED in order — seq, command, simulated time and,
  for items with a place, the vehicle's distance from it at that moment (horizontal, vertical,
  3-D; truth and estimate); ``max_distance_at_reached_m`` the largest of those;
- ``touchdown``: count, last and maximum touchdown speed (the simulator's TD_CNT, TD_SPD,
  TD_MAX);
- ``final_position`` (estimate, and truth as lat/lon/alt), ``statustexts``, ``processes``
  (exit codes).

No plots here (issue #6).
"""
from __future__ import annotations

from quadsitl.json_safe import json_safe

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time

from pymavlink.dialects.v20 import common as mavlink2

from gcs_scripts import fly_mission
from gcs_scripts.link import Link, LinkError, command_long, connect
from gcs_scripts.mission_file import MissionFileError, read_mission_file
from gcs_scripts.mission_plan import AMSL_FRAMES, RELATIVE_ALT_FRAMES, command_name
from gcs_scripts.progress import Position, StatusOutput, horizontal_distance_m
from gcs_scripts.sim_control import PLACE_COMMANDS, SimControl, target_ned
from quadsitl import mission_item as mi
from quadsitl.airframe import AirframeError, load_airframe
from quadsitl.cliargs import parse_param, parse_triple
from quadsitl.geodesy import LocalTangentPlane
from quadsitl.launcher import stop_vehicle
from quadsitl.ports import MAX_INSTANCE, instance_ports, port_free
from quadsitl.processes import process_died
from quadsitl_app.launch import start_vehicle, vehicle_log_dir

PROG = "quadsitl fly"
DEFAULT_HOME = (47.397742, 8.545594, 488.0)   # the simulator's default (PX4 SITL's Zurich)
STARTUP_TIMEOUT_S = 60.0       # first HEARTBEAT after starting the processes (wall)
POSITION_RATE_HZ = 25.0        # GLOBAL_POSITION_INT on our link: the estimate at each reach
TRUTH_RATE_HZ = 50.0           # the simulator's ground truth on its control link
MAX_RANGE_M = 10_000.0         # a place farther from home than this is a planning mistake


class FlyError(Exception):
    def __init__(self, message: str, code: int = fly_mission.EXIT_FAILED):
        super().__init__(message)
        self.code = code


# ---- recording the flight ----------------------------------------------------------------------
class Recorder(fly_mission.FlightObserver):
    """Keeps the control link read during the flight and gives up if a process dies."""

    def __init__(self, control: SimControl, procs: list[subprocess.Popen], logs: dict):
        self.control, self.procs, self.logs = control, procs, logs
        self.reached: list[tuple[int, Position | None]] = []

    def poll(self) -> None:
        self.control.poll()

    def on_reached(self, seq, telemetry) -> None:
        self.reached.append((seq, telemetry.position))

    def abort_reason(self) -> str | None:
        return process_died(self.procs, self.logs)


def _distances(dn, de, dd) -> dict:
    out = {}
    if dn is not None:
        out["horizontal_m"] = math.hypot(dn, de)
    if dd is not None:
        out["vertical_m"] = abs(dd)
    out["distance_m"] = math.sqrt(sum(v * v for v in (dn, de, dd) if v is not None))
    return out


def reached_entries(plan, recorder: Recorder, control: SimControl, ltp, home_alt_m) -> list:
    entries = []
    for seq, pos in recorder.reached:
        item = plan.mission[seq] if 0 <= seq < len(plan.mission) else None
        entry = {"seq": seq, "command": command_name(item.command) if item else None}
        if pos is not None:
            entry["sim_time_s"] = pos.time_boot_ms / 1000.0
        if item is not None and item.command in PLACE_COMMANDS:
            n, e, d = target_ned(item, ltp, home_alt_m)
            if pos is not None:
                truth = control.truth_at(pos.time_boot_ms)
                if truth is not None and (n is not None or d is not None):
                    entry["truth"] = _distances(
                        None if n is None else truth[0] - n, None if e is None else truth[1] - e,
                        None if d is None else truth[2] - d)
                entry["estimate"] = estimate_distances(item, pos)
        entries.append(entry)
    return entries


def estimate_distances(item: mi.MissionItem, pos: Position) -> dict:
    if item.command == mi.NAV_LAND:
        dz = pos.rel_alt_m
    elif item.frame in RELATIVE_ALT_FRAMES:
        dz = pos.rel_alt_m - item.z
    elif item.frame in AMSL_FRAMES:
        dz = pos.alt_amsl_m - item.z
    else:
        dz = None
    if item.command == mi.NAV_TAKEOFF or (item.x == 0 and item.y == 0):
        return _distances(None, None, dz)
    dh = horizontal_distance_m(pos.lat_deg, pos.lon_deg, item.x / 1e7, item.y / 1e7)
    return _distances(dh, 0.0, dz)


def _max_distance(entries, key: str) -> float | None:
    values = [e[key]["distance_m"] for e in entries if key in e]
    return max(values) if values else None


# ---- checks before starting anything ---------------------------------------------------------
def check_before_start(args):
    """The mission plan, or FlyError(code 2) for anything wrong that needs no process."""
    try:
        plan = read_mission_file(args.mission_file)
    except MissionFileError as exc:
        raise FlyError(str(exc), fly_mission.EXIT_BAD_INPUT) from None
    if not plan.mission:
        raise FlyError(f"{args.mission_file}: no mission items to fly",
                       fly_mission.EXIT_BAD_INPUT)
    for text in args.param:
        try:
            parse_param(text)
        except argparse.ArgumentTypeError as exc:
            raise FlyError(f"--param: {exc}", fly_mission.EXIT_BAD_INPUT) from None
    home = parse_triple(args.home) if args.home else DEFAULT_HOME
    for k, item in enumerate(plan.mission):
        if item.command in PLACE_COMMANDS and item.frame in mi.GLOBAL_FRAMES \
                and not (item.x == 0 and item.y == 0):
            d = horizontal_distance_m(home[0], home[1], item.x / 1e7, item.y / 1e7)
            if d > MAX_RANGE_M:
                raise FlyError(f"{args.mission_file}: mission item {k} is {d / 1000:.1f} km from "
                               f"the simulated home {home[0]:g},{home[1]:g} (more than "
                               f"{MAX_RANGE_M / 1000:g} km): planned for another place? "
                               "(--home moves the simulated vehicle)",
                               fly_mission.EXIT_BAD_INPUT)
    if not args.timeout > 0:
        raise FlyError("--timeout must be > 0", fly_mission.EXIT_BAD_INPUT)
    if not 0 <= args.instance <= MAX_INSTANCE:
        raise FlyError(f"--instance must be 0..{MAX_INSTANCE}", fly_mission.EXIT_BAD_INPUT)
    try:
        load_airframe(args.airframe)
    except (AirframeError, OSError) as exc:
        raise FlyError(f"airframe: {exc}", fly_mission.EXIT_BAD_INPUT) from None
    i = args.instance
    ports = instance_ports(i)
    busy = [f"{port} ({what})" for port, what in (
        (ports.sim, "simulator link"), (ports.gcs, "GCS link"), (ports.api, "API link"),
        (ports.control, "simulator control link")) if not port_free(port)]
    if busy:
        raise FlyError(f"instance {i}: UDP port {', '.join(busy)} on 127.0.0.1 is in use "
                       "(another vehicle running?); choose another --instance",
                       fly_mission.EXIT_BAD_INPUT)
    return plan


def _connect(instance: int, procs, logs, timeout_s: float) -> Link:
    url = f"udpout:127.0.0.1:{instance_ports(instance).gcs}"
    end = time.monotonic() + timeout_s
    while True:
        why = process_died(procs, logs)
        if why:
            raise FlyError(f"start-up failed: {why}")
        try:
            return connect(url, timeout_s=1.0, target_system=1 + instance)
        except LinkError as exc:
            if time.monotonic() >= end:
                raise FlyError(f"start-up failed: {exc}") from None


def _interrupt(signum, frame):
    raise KeyboardInterrupt


# ---- the command ----------------------------------------------------------------------------
def fly(args) -> int:
    started = time.monotonic()
    try:
        plan = check_before_start(args)
        home = parse_triple(args.home) if args.home else DEFAULT_HOME
        if args.report:
            os.makedirs(args.report, exist_ok=True)
            if args.log_dir is None:
                args.log_dir = os.path.join(args.report, "logs")
    except FlyError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return exc.code
    except OSError as exc:
        print(f"{PROG}: error: cannot create report directory {args.report}: {exc.strerror}",
              file=sys.stderr)
        return fly_mission.EXIT_BAD_INPUT

    temp_storage = None
    if args.storage_dir is None:
        temp_storage = args.storage_dir = tempfile.mkdtemp(prefix="quadsitl-fly-")
    logs: dict[str, str] = {}
    files = {}
    if args.report:
        for name in ("autopilot", "simulator"):
            logs[name] = os.path.join(args.report, f"{name}.log")
            files[name] = open(logs[name], "w", encoding="utf-8")
        extra = ((), (f"--param=SIM_TRUTH_RATE={TRUTH_RATE_HZ:g}",))
    else:
        extra = (("--quiet",), ("--quiet", f"--param=SIM_TRUTH_RATE={TRUTH_RATE_HZ:g}"))
    previous = signal.signal(signal.SIGTERM, _interrupt)
    procs: list[subprocess.Popen] = []
    link = control = recorder = None
    result = None
    code, reason = fly_mission.EXIT_FAILED, ""
    proc_codes: list[int] = []
    running: list[bool] = []
    try:
        try:
            procs = start_vehicle(args, args.instance, ap_out=files.get("autopilot"),
                                  sim_out=files.get("simulator"), ap_extra=extra[0],
                                  sim_extra=extra[1])
            print(f"{PROG}: started autopilot and simulator, instance {args.instance}, speed "
                  f"{args.speed}", flush=True)
            control = SimControl(args.instance)
            control.hello()
            link = _connect(args.instance, procs, logs,
                            min(STARTUP_TIMEOUT_S, args.timeout))
            try:   # the estimate at each reach to within 1/25 s (PX4 streams it at 5 Hz)
                command_long(link, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                             [mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                              1e6 / POSITION_RATE_HZ])
            except LinkError:
                pass
            recorder = Recorder(control, procs, logs)
            remaining = args.timeout - (time.monotonic() - started)
            if remaining <= 0:
                raise FlyError(f"timed out after {args.timeout:g} s during start-up",
                               fly_mission.EXIT_TIMEOUT)
            result = fly_mission.fly(link, plan, StatusOutput(), timeout_s=remaining,
                                     rtl_at_end=args.rtl_at_end, observer=recorder)
            code, reason = result.code, result.reason
            if result.end_boot_ms is not None:
                control.wait_values_after(result.end_boot_ms, 3.0)
        except FlyError as exc:
            code, reason = exc.code, str(exc)
        except KeyboardInterrupt:
            code, reason = fly_mission.EXIT_INTERRUPTED, "interrupted"
        finally:
            if link is not None:
                link.close()
            running = [p.poll() is None for p in procs]
            proc_codes = stop_vehicle(procs, sig=signal.SIGTERM)
            if control is not None:
                control.poll()
                control.close()
            for f in files.values():
                f.close()
            if temp_storage is not None:
                shutil.rmtree(temp_storage, ignore_errors=True)
    finally:
        signal.signal(signal.SIGTERM, previous)
    wall_s = time.monotonic() - started
    # A process that died on its own is the reason already; one we stopped should say 0.
    unclean = [f"the {n} exited with {c} when stopped"
               for n, c, r in zip(("autopilot", "simulator"), proc_codes, running) if r and c != 0]
    if unclean:
        print(f"{PROG}: warning: {'; '.join(unclean)}" + (
            f" (logs in {args.report})" if args.report else ""), file=sys.stderr)

    if args.report:
        summary = build_summary(args, plan, home, result, recorder, control, code, reason,
                                wall_s, proc_codes)
        summary["analysis"] = analyse_flight_log(args)
        path = os.path.join(args.report, "summary.json")
        try:
            with open(path, "w", encoding="utf-8") as f:
                json.dump(summary, f, indent=2, allow_nan=False)
                f.write("\n")
        except OSError as exc:
            print(f"{PROG}: error: cannot write {path}: {exc.strerror}", file=sys.stderr)
            return code or fly_mission.EXIT_FAILED
    if code == fly_mission.EXIT_OK:
        print(f"{PROG}: {args.mission_file}: mission completed in {wall_s:.1f} s wall"
              + (f"; summary in {os.path.join(args.report, 'summary.json')}" if args.report
                 else ""), flush=True)
    else:
        print(f"{PROG}: error: {reason}", file=sys.stderr)
    return code


def analyse_flight_log(args) -> dict | None:
    """The newest flight log's analysis (metrics, timeline, PNG plots into the report
    directory), or None when there is no log to analyse."""
    from autopilot.flightlog.log_store import LogStore
    from gcs_scripts.analyze import write_report
    from quadsitl.flightlog.reader import LogReadError

    latest = LogStore(vehicle_log_dir(args, args.instance) or "").latest()
    if latest is None:
        return None
    try:
        return write_report(latest.path, args.report)
    except (LogReadError, OSError, ValueError) as exc:
        print(f"{PROG}: warning: flight log {latest.path} not analysed: {exc}", file=sys.stderr)
        return None


def _finite(v):
    return v if v is None or math.isfinite(v) else None


def build_summary(args, plan, home, result, recorder, control, code, reason, wall_s,
                  proc_codes) -> dict:
    ltp = LocalTangentPlane(*home)
    entries = reached_entries(plan, recorder, control, ltp, home[2]) if recorder else []
    s = {
        "mission_file": os.path.abspath(args.mission_file),
        "items": len(plan.mission),
        "completed": code == fly_mission.EXIT_OK,
        "exit_code": code,
        "result": reason,
        "settings": {"speed": args.speed, "instance": args.instance, "airframe": args.airframe,
                     "home": list(home),
                     "wind_ned_mps": list(parse_triple(args.wind)) if args.wind else None,
                     "seed": args.seed, "params": list(args.param),
                     "rtl_at_end": bool(args.rtl_at_end)},
        "wall_duration_s": wall_s,
        "flight_wall_duration_s": None,
        "flight_sim_duration_s": None,
        "sim_time_end_s": None,
        "reached": entries,
        "max_distance_at_reached_m": {"truth": _max_distance(entries, "truth"),
                                      "estimate": _max_distance(entries, "estimate")},
        "touchdown": None,
        "final_position": None,
        "statustexts": result.statustexts if result else [],
        "processes": dict(zip(("autopilot", "simulator"), proc_codes)),
    }
    if result is not None:
        if result.armed_wall_s is not None and result.end_wall_s is not None:
            s["flight_wall_duration_s"] = result.end_wall_s - result.armed_wall_s
        if result.end_boot_ms is not None:
            s["sim_time_end_s"] = result.end_boot_ms / 1000.0
            if result.armed_boot_ms is not None:
                s["flight_sim_duration_s"] = (result.end_boot_ms - result.armed_boot_ms) / 1000.0
        final = {}
        if result.final_position is not None:
            final["estimate"] = result.final_position.as_dict()
        if control is not None and control.truth:
            _, n, e, d = control.truth[-1]
            lat, lon, alt = ltp.geodetic_from_ned(n, e, d)
            final["truth"] = {"lat_deg": lat, "lon_deg": lon, "alt_amsl_m": alt,
                              "ned_from_start_m": [n, e, d]}
        s["final_position"] = final or None
    if control is not None and "TD_MAX" in control.values:
        v = control.values
        s["touchdown"] = {"count": int(v.get("TD_CNT", 0)),
                          "last_speed_mps": _finite(v.get("TD_SPD")),
                          "last_vertical_speed_mps": _finite(v.get("TD_VZ")),
                          "max_speed_mps": _finite(v.get("TD_MAX"))}
    return json_safe(s)


