"""Running the experiments' SITL flights: one isolated vehicle per flight, a few at a time."""
from __future__ import annotations

import multiprocessing
import shutil
import sys
import tempfile
import threading
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass, field

from gcs_scripts.campaign_run import CpuPin
from gcs_scripts.flight_data import from_log
from gcs_scripts.flights import FlightRecord, run_flight
from gcs_scripts.link import LinkError
from gcs_scripts.param_client import ParamError
from gcs_scripts.sitl import SitlConfig, SitlError, free_instance
from quadsitl.ports import release_instance
from quadsitl.cores import pin_pairs

# Instances for the experiments, away from those tests and other tools pick (0…, 30, 40…):
# instance i's API port 14580+i is instance i−20's simulator control port 14600+(i−20), so
# 60 collides with a vehicle at 40 (quadsitl/ports.py), 100 with nothing in use here.
FIRST_INSTANCE = 100
# The NMPC's wall-clock budget hands over to the PID when a solve is slow; in lockstep a slow
# solve costs wall time only, and a loaded host (tests running beside us) must not change the
# controller being measured.
NMPC_BUDGET_MS = 1000.0
# On a host other programs load (load average 10+ on 2 cores), the script can be off the CPU
# for over a second: a 1 s offboard-loss timeout then trips HOLD mid-experiment. 5 s keeps the
# failsafe (a dead script still ends in HOLD) without tripping on scheduling.
EXPERIMENT_PARAMS = {"QS_NMPC_BUDGET": NMPC_BUDGET_MS,
                     "QS_NMPC_RETRY": 0.5,      # back to the NMPC 0.5 s after a fallback
                     "COM_OF_LOSS_T": 5.0}


@dataclass
class FlightSpec:
    name: str
    script: object                   # callable(ScriptedFlight)
    controller: int = 0
    params: dict = field(default_factory=dict)
    sim_params: dict = field(default_factory=dict)
    takeoff_alt_m: float | None = 5.0   # None: armed where it starts (the holding stand)
    seed: int = 1

    def config(self, instance: int) -> SitlConfig:
        params = {**EXPERIMENT_PARAMS, **self.params}
        return SitlConfig(controller=self.controller, params=params,
                          sim_params=dict(self.sim_params), seed=self.seed, instance=instance)


_lock = threading.Lock()
_taken: set[int] = set()
_pin = False    # more flights' processes than cores: each flight's pair on a CPU of its own
_stopping = threading.Event()    # Ctrl-C: no retries, no new flights


ATTEMPTS = 2    # a second try: another program on this host may take our ports first


def _fly_once(spec: FlightSpec, log, log_dir: str) -> FlightRecord:
    with _lock:
        inst = free_instance(FIRST_INSTANCE, taken=frozenset(_taken))
        _taken.add(inst)
    try:
        log(f"  flight {spec.name}: instance {inst} …")
        with CpuPin(_pin):     # the vehicle's processes inherit this thread's CPU
            rec = run_flight(spec.name, spec.script, spec.config(inst), spec.takeoff_alt_m,
                             keep_log_dir=log_dir)
        log(f"  flight {spec.name}: done in {rec.wall_s:.1f} s wall")
        return rec
    finally:
        release_instance(inst)
        with _lock:
            _taken.discard(inst)


def _fly(spec: FlightSpec, log, log_dir: str) -> FlightRecord | str:
    """The record, or why the flight failed (the report says so; the others go on)."""
    why = ""
    for attempt in range(ATTEMPTS):
        if _stopping.is_set():
            return why or "interrupted"
        try:
            return _fly_once(spec, log, log_dir)
        except (SitlError, ParamError, LinkError, OSError) as exc:
            why = f"{type(exc).__name__}: {str(exc)[-600:]}"
            log(f"  flight {spec.name}: attempt {attempt + 1} failed: {why}")
    return why


def load_all(records: list[FlightRecord], jobs: int) -> None:
    """Every record's flight log read, ``jobs`` at a time in processes of their own (reading
    and decoding a log is CPU work: ≈ 0.9 s for 30 simulated seconds)."""
    pending = [r for r in records if r.fd is None]
    if jobs < 2 or len(pending) < 2:
        for r in pending:
            r.load()
        return
    # Forked: by now the flights' threads are gone, and a fork neither imports anything
    # again nor needs the caller's __main__ to be importable (a notebook, a script on stdin).
    with ProcessPoolExecutor(max_workers=min(jobs, len(pending)),
                             mp_context=multiprocessing.get_context("fork")) as pool:
        for r, fd in zip(pending, pool.map(from_log, [r.log_path for r in pending])):
            r.fd = fd


def fly_all(specs, jobs: int = 1, log=None) -> dict[str, FlightRecord | str]:
    """Every spec flown (``jobs`` at a time): name → record, or → the reason it failed. The
    flight logs are read after the last flight, never while one is streaming."""
    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    t0 = time.monotonic()
    log_dir = tempfile.mkdtemp(prefix="quadsitl-experiments-")
    jobs = max(1, jobs)
    # More processes than cores: each flight's pair on a core of its own, where neither spins
    # (2 jobs on 2 cores unpinned: each flight 2-3× slower, the whole run slower than 1 job).
    global _pin
    _pin = pin_pairs(jobs)
    pool = ThreadPoolExecutor(max_workers=jobs)
    try:
        futures = {s.name: pool.submit(_fly, s, log, log_dir) for s in specs}
        out = {name: f.result() for name, f in futures.items()}
    except KeyboardInterrupt:
        # The vehicles got the SIGINT too; their flights fail and must not be retried.
        _stopping.set()
        pool.shutdown(wait=True, cancel_futures=True)
        shutil.rmtree(log_dir, ignore_errors=True)
        raise
    finally:
        pool.shutdown()
    try:
        load_all([r for r in out.values() if not isinstance(r, str)], jobs)
    finally:
        shutil.rmtree(log_dir, ignore_errors=True)
    log(f"  {len(out)} flights in {time.monotonic() - t0:.1f} s wall "
        f"({sum(r.fd.duration_s for r in out.values() if not isinstance(r, str)):.0f} s "
        "simulated)")
    return out
