"""One campaign run on a Dask worker: an isolated SITL vehicle flies one mission file.

``run_one(spec)`` never raises: whatever happens (the autopilot refusing to start, a process
dying, a timeout, an exception here) it returns a record whose ``status`` is ``completed`` or
``failed`` with the ``reason``. The vehicle is ``gcs_scripts.sitl.SitlVehicle`` (real
processes on loopback UDP) and the flight is ``gcs_scripts.fly_mission.fly`` — the operator
tool's own code — on its GCS link.

Instances: every run leases its instance's ports (``quadsitl.launcher.free_instance``: a
``fcntl.flock``'ed file a port) from choosing it until its processes are gone, and takes an
instance only if its ports are free too; so any number of workers on one machine (from any
number of campaigns, clusters or test runs) never race for one, and a worker that dies frees
its leases.
"""
from __future__ import annotations

import fcntl
import io
import math
import os
import tempfile
import time
import traceback
from dataclasses import replace

from pymavlink.dialects.v20 import common as mavlink2

from gcs_scripts import fly_mission
from gcs_scripts.flight_metrics import distance_to_polyline
from gcs_scripts.link import LinkError, command_long
from gcs_scripts.mission_file import parse_mission_text
from gcs_scripts.progress import StatusOutput
from gcs_scripts.sim_control import PLACE_COMMANDS, target_ned
from gcs_scripts.sitl import SitlConfig, SitlError, SitlVehicle
from quadsitl.geodesy import LocalTangentPlane
from quadsitl.launcher import VehicleSpec, free_instance, release_instance
from quadsitl.processes import process_died

HOME = (47.397742, 8.545594, 488.0)    # the simulator's default home (SitlVehicle's)
STARTUP_TIMEOUT_S = 60.0
INSTANCE_WAIT_S = 120.0
POSITION_RATE_HZ = 25.0               # GLOBAL_POSITION_INT: mode changes timed to 40 ms
KILL_SIMULATOR_AFTER_S = 3.0          # inject = "simulator_dies": simulated s after arming
REFUSED_QS_CTRL = 99                  # inject = "autopilot_refuses": outside QS_CTRL's [0, 2]
MISSION_MODE = "AUTO.MISSION"
REASON_CHARS = 400
PREARM_WAIT_S = 60.0


def lock_dir() -> str:
    d = os.path.join(tempfile.gettempdir(), "quadsitl-instances")
    os.makedirs(d, exist_ok=True)
    return d


class InstanceLock:
    """An instance in ``first``… ``first+count-1`` held exclusively until released."""

    def __init__(self, first: int, count: int, wait_s: float = INSTANCE_WAIT_S):
        self.first, self.count, self.wait_s = first, count, wait_s
        self.instance: int | None = None

    def acquire(self) -> int:
        i = free_instance(range(self.first, self.first + self.count), wait_s=self.wait_s,
                          retry_s=0.2)
        if i is None:
            raise SitlError(f"no free vehicle instance in {self.first}.."
                            f"{self.first + self.count - 1} after {self.wait_s:g} s")
        self.instance = i
        return i

    def release(self) -> None:
        if self.instance is not None:
            release_instance(self.instance)
            self.instance = None

    def __enter__(self) -> int:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


class CpuPin:
    """Pins the calling thread — and so the vehicle's two processes it starts, which inherit
    its affinity — to one CPU no other run holds (a lock file per CPU), and undoes it after
    (Linux's sched_setaffinity(0) is per thread: other runs' threads keep theirs). A vehicle on
    one core runs its lockstep without busy-waiting (the autopilot spins only with more than
    one CPU): on a 2-core machine two pinned vehicles run ≈ 2× faster each than two unpinned
    ones, which spin against each other. With every CPU taken, no pinning."""

    def __init__(self, enabled: bool = True):
        self.enabled = enabled
        self.cpu: int | None = None
        self._file = None
        self._saved = None

    def __enter__(self) -> int | None:
        if not self.enabled or not hasattr(os, "sched_setaffinity"):
            return None
        cpus = sorted(os.sched_getaffinity(0))
        if len(cpus) < 2:
            return None
        for cpu in cpus:
            f = open(os.path.join(lock_dir(), f"cpu{cpu}.lock"), "w")
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                f.close()
                continue
            self._saved, self._file, self.cpu = set(cpus), f, cpu
            os.sched_setaffinity(0, {cpu})
            return cpu
        return None

    def __exit__(self, *exc) -> None:
        if self._saved is not None:
            os.sched_setaffinity(0, self._saved)
            self._saved = None
        if self._file is not None:
            self._file.close()
            self._file = None


_LIVE: set = set()        # this process's vehicles now flying (stop_vehicles ends them)


def stop_vehicles() -> int:
    """Terminate the processes of every vehicle this process is flying (the campaign was
    interrupted); each run then fails and cleans up after itself. How many vehicles."""
    live = list(_LIVE)
    for v in live:
        for p in list(v.procs):
            if p.poll() is None:
                p.terminate()
    return len(live)


class CampaignVehicle(SitlVehicle):
    """A SitlVehicle whose simulator flies another airframe file than the autopilot's model
    (mass and inertia errors): only the simulator's ``--airframe`` differs."""

    def __init__(self, config: SitlConfig, sim_airframe: str | None = None):
        super().__init__(config)
        self.sim_airframe = sim_airframe

    def start(self, timeout_s: float = 60.0) -> "CampaignVehicle":
        _LIVE.add(self)
        return super().start(timeout_s)

    def stop(self) -> None:
        try:
            super().stop()
        finally:
            _LIVE.discard(self)

    def spec(self) -> VehicleSpec:
        return replace(super().spec(), sim_airframe=self.sim_airframe)


class RunObserver(fly_mission.FlightObserver):
    """Keeps the simulator's control link read, times mode changes on the vehicle's clock,
    applies a late motor fault and gives up when a process dies."""

    def __init__(self, vehicle: SitlVehicle, spec: dict):
        self.v, self.spec = vehicle, spec
        self.modes: list[tuple[int, str]] = []     # (time_boot_ms, mode) at each change
        self.armed_ms: int | None = None
        self.fault_applied_ms: int | None = None
        self._mode = None

    def on_message(self, m, telemetry) -> None:
        t_ms = telemetry.position.time_boot_ms if telemetry.position else None
        if t_ms is None and self.v.truth:
            t_ms = self.v.truth[-1][0]
        if m.get_type() == "HEARTBEAT" and t_ms is not None:
            if telemetry.mode != self._mode:
                self._mode = telemetry.mode
                self.modes.append((t_ms, telemetry.mode))
            if telemetry.armed and self.armed_ms is None:
                self.armed_ms = t_ms

    def poll(self) -> None:
        self.v.control.poll()
        if self.armed_ms is None or not self.v.truth:
            return
        since_arm_s = (self.v.truth[-1][0] - self.armed_ms) / 1000.0
        fault = self.spec.get("late_motor_fault")
        if fault and self.fault_applied_ms is None and since_arm_s >= fault["at_s"]:
            self.v.set_sim_param(f"SIM_MOT{fault['motor']}_EFF", fault["efficiency"])
            self.fault_applied_ms = self.v.truth[-1][0]
        if self.spec.get("inject") == "simulator_dies" and since_arm_s >= KILL_SIMULATOR_AFTER_S:
            sim = self.v.procs[1]
            if sim.poll() is None:
                sim.kill()
                sim.wait()

    def abort_reason(self) -> str | None:
        return process_died(self.v.procs, {})


# ---- metrics ---------------------------------------------------------------------------------
def plan_path_ned(plan) -> list[tuple[float, float, float]]:
    """The planned path in the truth frame (NED from the resting start = home): the ground
    start, then each item with a place; an axis an item leaves free keeps the previous one."""
    ltp = LocalTangentPlane(*HOME)
    path = [(0.0, 0.0, 0.0)]
    for item in plan.mission:
        if item.command not in PLACE_COMMANDS:
            continue
        n, e, d = target_ned(item, ltp, HOME[2])
        pn, pe, pd = path[-1]
        path.append((pn if n is None else n, pe if e is None else e, pd if d is None else d))
    return path


def mission_intervals(modes: list[tuple[int, str]], end_ms: int | None) -> list[tuple[int, int]]:
    """[(from_ms, to_ms)] the vehicle spent in MISSION mode."""
    out = []
    for k, (t, mode) in enumerate(modes):
        if mode != MISSION_MODE:
            continue
        t_end = modes[k + 1][0] if k + 1 < len(modes) else (end_ms if end_ms is not None
                                                             else 2**62)
        out.append((t, t_end))
    return out


def cross_track(truth, path, intervals) -> dict:
    """Max and RMS 3-D distance of the true position from the planned polyline while in
    MISSION (gcs_scripts.flight_metrics' measure, on the simulator's ground truth)."""
    import numpy as np
    pts = [(n, e, d) for t, n, e, d in truth
           if any(a <= t <= b for a, b in intervals)]
    if not pts:
        return {"max_xtrack_m": None, "rms_xtrack_m": None, "xtrack_samples": 0}
    dist = distance_to_polyline(np.asarray(pts, dtype=float), np.asarray(path, dtype=float))
    return {"max_xtrack_m": float(dist.max()),
            "rms_xtrack_m": float(np.sqrt(np.mean(dist ** 2))),
            "xtrack_samples": len(pts)}


def failsafes(texts: list[str]) -> list[str]:
    """The failsafe STATUSTEXTs ("Failsafe activated: …", "Failsafe: <action>"), in order,
    each once."""
    out = []
    for t in texts:
        if t.lower().startswith("failsafe") and t not in out:
            out.append(t)
    return out


def _finite(v):
    return v if isinstance(v, (int, float)) and math.isfinite(v) else None


def _short(text: str) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= REASON_CHARS else text[:REASON_CHARS - 1] + "…"


def new_record(spec: dict) -> dict:
    return {"id": spec["id"], "run": spec["run"], "status": "failed", "reason": "",
            "labels": dict(spec["labels"]), "factors": spec["factors"], "seed": spec["seed"],
            "mission": spec["mission_name"], "controller": spec["controller"],
            "inject": spec.get("inject"), "instance": None, "cpu": None, "worker_pid": os.getpid(),
            "wall_s": None, "flight_wall_s": None, "sim_flight_s": None, "sim_end_s": None,
            "items": None, "items_reached": None, "max_xtrack_m": None, "rms_xtrack_m": None,
            "xtrack_samples": 0, "td_speed_mps": None, "td_max_mps": None, "td_count": None,
            "failsafes": [], "statustexts": [], "events": "", "detail": ""}


# ---- the run ---------------------------------------------------------------------------------
def run_one(spec: dict) -> dict:
    """Fly one run of a campaign; a record, never an exception."""
    started = time.monotonic()
    rec = new_record(spec)
    try:
        with InstanceLock(spec["first_instance"], spec["instances"]) as instance, \
                CpuPin(spec.get("pin_cpu", True)) as cpu, \
                tempfile.TemporaryDirectory(prefix=f"quadsitl-campaign-{spec['id']}-") as tmp:
            rec["instance"], rec["cpu"] = instance, cpu
            _fly(spec, rec, instance, tmp, started)
    except Exception as exc:   # noqa: BLE001 — one run's failure must not stop the campaign
        rec["status"] = "failed"
        rec["reason"] = _short(f"{type(exc).__name__}: {exc}")
        rec["detail"] = traceback.format_exc()[-4000:]
    rec["wall_s"] = time.monotonic() - started
    return rec


def _fly(spec: dict, rec: dict, instance: int, tmp: str, started: float) -> None:
    plan = parse_mission_text(spec["mission_text"], spec["mission_name"])
    rec["items"] = len(plan.mission)
    airframe = spec["airframe"]
    if spec.get("airframe_text"):
        airframe = os.path.join(tmp, "airframe.toml")
        with open(airframe, "w", encoding="utf-8") as f:
            f.write(spec["airframe_text"])
    sim_airframe = None
    if spec.get("sim_airframe_text"):
        sim_airframe = os.path.join(tmp, "simulated_airframe.toml")
        with open(sim_airframe, "w", encoding="utf-8") as f:
            f.write(spec["sim_airframe_text"])
    if spec.get("inject") == "worker_raises":
        raise RuntimeError("injected failure: the run's code raised (inject = worker_raises)")
    if spec.get("inject") == "worker_dies":
        os._exit(3)                                   # the Dask worker process, at once
    params = dict(spec["params"])
    if spec.get("inject") == "autopilot_refuses":
        params["QS_CTRL"] = REFUSED_QS_CTRL          # after the controller's: it wins
    cfg = SitlConfig(speed=spec["speed"], airframe=airframe, controller=spec["qs_ctrl"],
                     params=params, sim_params=dict(spec["sim_params"]), seed=spec["seed"],
                     instance=instance)
    vehicle = CampaignVehicle(cfg, sim_airframe)
    timeout_s = spec["timeout_s"]
    try:
        vehicle.start(timeout_s=min(STARTUP_TIMEOUT_S, timeout_s))
        try:
            command_long(vehicle.link, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                         [mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 1e6 / POSITION_RATE_HZ])
        except LinkError:
            pass
        _wait_prearm(vehicle, min(PREARM_WAIT_S, timeout_s - (time.monotonic() - started)))
        observer = RunObserver(vehicle, spec)
        events = io.StringIO()
        remaining = timeout_s - (time.monotonic() - started)
        if remaining <= 0:
            raise SitlError(f"timed out after {timeout_s:g} s during start-up")
        result = fly_mission.fly(vehicle.link, plan, StatusOutput(events, tty=False),
                                 timeout_s=remaining, observer=observer)
        if result.end_boot_ms is not None and vehicle.procs[1].poll() is None:
            vehicle.control.wait_values_after(result.end_boot_ms, 3.0)
        vehicle.control.poll()
        _fill(rec, spec, plan, result, observer, vehicle, events.getvalue())
    finally:
        vehicle.stop()


def _wait_prearm(vehicle: SitlVehicle, timeout_s: float) -> None:
    """Wait for the pre-arm checks to pass. fly_mission's own wait takes a vehicle without
    SYS_STATUS after 3 wall seconds for one that never reports it and asks to arm at once;
    a loaded machine can start a vehicle slower than that. Not passing in time is no error
    here: fly_mission then asks to arm and reports the vehicle's reason."""
    bit = mavlink2.MAV_SYS_STATUS_PREARM_CHECK
    try:
        vehicle.wait(lambda: (s := vehicle.last.get("SYS_STATUS")) is not None
                     and s.onboard_control_sensors_health & bit, max(0.0, timeout_s),
                     "pre-arm checks")
    except SitlError:
        vehicle._check_alive()


def _fill(rec, spec, plan, result, observer: RunObserver, vehicle, events: str) -> None:
    rec["status"] = "completed" if result.completed else "failed"
    rec["reason"] = _short(result.reason)
    rec["events"] = events[-6000:]
    rec["items_reached"] = len({r.seq for r in result.reached})
    if result.armed_wall_s is not None and result.end_wall_s is not None:
        rec["flight_wall_s"] = result.end_wall_s - result.armed_wall_s
    if result.end_boot_ms is not None:
        rec["sim_end_s"] = result.end_boot_ms / 1000.0
        if result.armed_boot_ms is not None:
            rec["sim_flight_s"] = (result.end_boot_ms - result.armed_boot_ms) / 1000.0
    end_ms = result.end_boot_ms if result.end_boot_ms is not None else (
        vehicle.truth[-1][0] if vehicle.truth else None)
    rec.update(cross_track(vehicle.truth, plan_path_ned(plan),
                           mission_intervals(observer.modes, end_ms)))
    v = vehicle.control.values
    if "TD_MAX" in v:
        rec["td_count"] = int(v.get("TD_CNT", 0))
        if rec["td_count"] > 0:          # else no touchdown yet: the speeds say nothing
            rec["td_speed_mps"] = _finite(v.get("TD_SPD"))
            rec["td_max_mps"] = _finite(v.get("TD_MAX"))
    rec["statustexts"] = list(result.statustexts)
    rec["failsafes"] = failsafes(result.statustexts)
    if observer.fault_applied_ms is not None:
        rec["motor_fault_at_s"] = observer.fault_applied_ms / 1000.0
