"""The flight recorder: the control loop hands over references, a writer thread does the rest.

The calls the node makes (``datagram``, ``tick``, ``event``) only append a tuple to a bounded
queue — no encoding, no I/O, no lock — so recording never blocks the control loop. When the
queue is full the item is dropped and counted. In lockstep the node lets the writer catch up
between ticks (``behind``, ``catch_up``) before the queue fills: the simulator waits for the
answer, so the wait costs wall time only and the log stays whole at any speed factor. A
background thread encodes (encode.py) and writes MCAP (mcap_file.py), closing a chunk at
least every ``flush_period_s`` of wall time.
A write error (a full disk: ENOSPC) stops the file, never the vehicle: the recorder keeps an
error the node turns into a STATUSTEXT (``take_error``), and tries again at the next file.

Files: one per flight (``split="flight"``: arming opens one, disarming closes it, as PX4's
default SDLOG_MODE) or one per run (``split="run"``: from construction to ``close``), named
``YYYY-MM-DD_HH-MM-SS_sys<N>.mcap`` by the UTC wall time at the start. The last ``preroll``
datagrams and events before a file opens go into it at their own times (the arming command
and its ACK come before the armed tick); the file's opening records (its log_start event, the
NED origin and the mission plan, written again into each file) are stamped at the first of
them, so log time never runs backwards in a file.

Live view (``live``, a live_view.LiveView): every message made for the file goes to it as
well, from this same writer thread — and, while no file is open (disarmed, or no ``log_dir``
at all: live only), ticks and datagrams are still queued for it. Messages only the live view
would get are not even encoded while no client subscribes to their topic. The pre-roll
replayed into a new file is not sent live again (it was sent when it happened).

Clocks: log time is the simulated time the caller passes (µs). The wall clock (``wall_clock``)
only decides flushes and the stats topic; the UTC clock (``utc_clock``) only names files. Both
are injectable, and ``start_thread=False`` with ``pump()`` runs everything in the caller's
thread, so tests are deterministic.
"""
from __future__ import annotations

import errno
import os
import threading
import time
from collections import deque
from dataclasses import dataclass
from datetime import datetime, timezone

from quadsitl.flightlog import topics
from quadsitl.flightlog.frames import split_frames
from quadsitl.geodesy import LocalTangentPlane

from . import encode
from .mcap_file import LogFile

SPLITS = ("flight", "run")
LOG_QUEUE_ITEMS = 20_000    # default queue bound (a tick is 3 items, a datagram 1)
# Lockstep: above this share of the bound the loop lets the writer catch up, down to the low
# share, before the next sample (see ``catch_up``).
CATCH_UP_HIGH, CATCH_UP_LOW = 0.4, 0.1

# Queue item kinds (first element of each tuple).
_DGRAM, _TICK, _EVENT, _PLAN, _ORIGIN, _START, _STOP, _CLOSE, _MUTE = range(9)
_CONTROL = (_PLAN, _ORIGIN, _START, _STOP, _CLOSE, _MUTE)   # never dropped
_TRUTH_TOPICS = (topics.TRUTH_STATE, topics.TF, topics.TRUTH_POSE)


@dataclass(frozen=True)
class RecorderStatus:
    recording: bool
    path: str | None          # the file being written
    queued: int
    dropped: int              # items the full queue turned away
    lost: int                 # items discarded because the file had failed
    written: int              # MCAP messages written, all files
    files: int                # files started
    error: str | None         # the last write error, if the current file failed


def log_file_name(utc_s: float, sysid: int) -> str:
    stamp = datetime.fromtimestamp(utc_s, tz=timezone.utc).strftime("%Y-%m-%d_%H-%M-%S")
    return f"{stamp}_sys{sysid}.mcap"


class Recorder:
    def __init__(self, log_dir: str | None, sysid: int, *, split: str = "flight",
                 queue_max: int = LOG_QUEUE_ITEMS, flush_period_s: float = 1.0, viz_every: int = 5,
                 chunk_size: int = 1 << 20, compression: str = "zstd",
                 wall_clock=time.monotonic, utc_clock=time.time, open_file=None,
                 start_thread: bool = True, metadata: dict[str, str] | None = None,
                 preroll: int = 256, live=None):
        """``log_dir`` None: no files, only the ``live`` view (which then must be given)."""
        if log_dir is None and live is None:
            raise ValueError("a recorder needs a log_dir, a live view or both")
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        if queue_max < 1 or viz_every < 1:
            raise ValueError("queue_max and viz_every must be >= 1")
        self.log_dir = log_dir
        self.sysid = sysid
        self.split = split
        self._queue: deque = deque()
        self._preroll: deque = deque(maxlen=preroll)
        self._queue_max = queue_max
        self._high_water = int(CATCH_UP_HIGH * queue_max)
        self._flush_period_s = flush_period_s
        self._viz_every = viz_every
        self._chunk_size = chunk_size
        self._compression = compression
        self._wall = wall_clock
        self._utc = utc_clock
        self._open = open_file or (lambda path: open(path, "xb"))
        self._metadata = dict(metadata or {})
        self._live = live
        self._files = log_dir is not None
        # Main-thread state.
        self._recording = False
        self.active_path: str | None = None
        self.dropped = 0
        self.catch_up_s = 0.0       # wall seconds the node waited for the writer (lockstep)
        self.files = 0
        self._last_t_us = 0
        # Writer-thread state.
        self._file: LogFile | None = None
        self._failed_path: str | None = None
        self._error: str | None = None
        self._error_reported: str | None = None
        self._lost = 0
        self._written = 0
        self._file_wanted = False   # between _START and _STOP: a missing file loses messages
        self._live_muted = False    # replaying the pre-roll into a new file
        self.encode_errors = 0      # items that could not be encoded (skipped)
        self.last_encode_error: str | None = None
        self._ltp: LocalTangentPlane | None = None
        self._origin: tuple | None = None
        self._plan: tuple | None = None
        self._prev_state: tuple | None = None
        self._ticks_in_file = 0
        self._truths_in_file = 0
        self._next_stats_wall = 0.0
        self._closed = False
        self._thread: threading.Thread | None = None
        if log_dir is not None:
            os.makedirs(log_dir, exist_ok=True)
        if split == "run" and self._files:
            self.start_log(0, reason="run")
        if start_thread:
            self._thread = threading.Thread(target=self._run, name="flightlog", daemon=True)
            self._thread.start()

    # ---- the control loop's calls (cheap: one append) ----------------------------------
    def _put(self, item: tuple) -> None:
        q = self._queue
        if len(q) >= self._queue_max:
            self.dropped += 1
        else:
            q.append(item)

    @property
    def behind(self) -> bool:
        """The queue is past its catch-up mark (CATCH_UP_HIGH of its bound); cheap, the node
        asks every loop pass."""
        return len(self._queue) > self._high_water

    def catch_up(self, low_water: int | None = None, timeout_s: float = 0.1) -> float:
        """Wait, sleeping, until the writer has the queue down to ``low_water`` items
        (default CATCH_UP_LOW of its bound) or ``timeout_s`` of wall time passed; the wall
        seconds waited. Only for a caller whose clock stands still meanwhile (a lockstep
        simulator waits for the answer): a real vehicle's loop never calls it, and there a
        full queue drops."""
        if low_water is None:
            low_water = int(CATCH_UP_LOW * self._queue_max)
        thread = self._thread
        start = self._wall()
        if thread is None:          # no writer thread (tests): write here
            while len(self._queue) > low_water:
                if not self.pump(max_items=256):
                    break
        else:
            while (len(self._queue) > low_water and thread.is_alive()
                   and self._wall() - start < timeout_s):
                time.sleep(0.0005)
        waited_s = self._wall() - start
        self.catch_up_s += waited_s
        return waited_s

    def datagram(self, link: str, direction: str, t_us: int, data: bytes) -> None:
        """Raw MAVLink bytes (one datagram, any number of frames) that crossed ``link``;
        ``direction`` "in" or "out"; ``t_us`` the autopilot's clock at the time."""
        item = (_DGRAM, link, direction, t_us, data)
        if self._recording:
            self._put(item)
        else:
            # Kept for the next file: the arming command and its ACK precede the armed tick.
            if self._files:
                self._preroll.append(item)
            if self._live is not None:
                self._put(item)

    def tick(self, t_us: int, estimate, setpoint, cascade, motor_cmd, mode, armed: bool,
             landed: bool, controller: str = "pid", branch: str = "",
             solve_s: float | None = None, cycle_s: float | None = None) -> None:
        """One control tick: the EKF's EstimatorOutput, the navigator's TrajectorySetpoint,
        the CascadeStatus (None before the first), the motor commands sent, the flight mode,
        arming and landing. The objects are referenced, not copied: pass fresh ones.
        With split="flight" the arming edge opens a file and the disarming tick closes it."""
        if armed and not self._recording and self.split == "flight" and self._files:
            self.start_log(t_us, reason="armed")
        if self._recording or self._live is not None:
            self._put((_TICK, t_us, estimate, setpoint, cascade, motor_cmd, mode, armed,
                       landed, controller, branch, solve_s, cycle_s))
            if not armed and self.split == "flight" and self._recording:
                self.stop_log(t_us)

    def event(self, t_us: int, kind: str, text: str, **fields) -> None:
        """Something worth a line in the timeline (a STATUSTEXT sent, a failsafe, …)."""
        item = (_EVENT, t_us, kind, text, fields)
        if self._recording:
            self._put(item)
        else:
            if self._files:
                self._preroll.append(item)
            if self._live is not None:
                self._put(item)

    def mission_plan(self, t_us: int, items, points_ned_m=None) -> None:
        """The mission as the vehicle now holds it (MissionItem list) and each item's NED
        place (or None); kept and written again at the start of every file."""
        self._queue.append((_PLAN, t_us, tuple(items),
                            None if points_ned_m is None else tuple(points_ned_m)))

    def attach_live(self, live) -> None:
        """Feed a live view (live_view.LiveView) from now on; before the node runs."""
        self._live = live

    def set_origin(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        """The EKF's NED origin, so ground truth (lat/lon) is logged in the same frame."""
        self._queue.append((_ORIGIN, lat_deg, lon_deg, alt_m))

    # ---- files ------------------------------------------------------------------------------
    def start_log(self, t_us: int, reason: str = "") -> str | None:
        """Open a new file (closing one that is open); returns its path (None: no log_dir)."""
        if not self._files:
            return None
        if self._recording:
            self.stop_log(t_us)
        utc_s = self._utc()
        base = log_file_name(utc_s, self.sysid)
        path = os.path.join(self.log_dir, base)
        n = 2
        while os.path.exists(path) or path == self.active_path:
            path = os.path.join(self.log_dir, f"{base[:-5]}_{n}.mcap")
            n += 1
        self._recording = True
        self.active_path = path
        self.files += 1
        # The file begins where its pre-roll does: its first records are stamped then, so
        # log time runs forward through the pre-roll into the flight.
        t0_us = min(t_us, _item_time_us(self._preroll[0])) if self._preroll else t_us
        self._queue.append((_START, path, t_us, reason, utc_s, t0_us))
        if self._preroll:
            # The live view had these when they happened: into the file only.
            self._queue.append((_MUTE, True))
            self._queue.extend(self._preroll)
            self._queue.append((_MUTE, False))
        self._preroll.clear()
        return path

    def stop_log(self, t_us: int) -> None:
        if self._recording:
            self._recording = False
            self._queue.append((_STOP, t_us))

    def close(self, timeout_s: float = 10.0) -> None:
        """Finish the open file (summary and index) and stop the writer thread."""
        if self._closed:
            return
        self._closed = True
        self.stop_log(self._last_t_us)
        self._recording = False
        self._queue.append((_CLOSE,))
        if self._thread is not None:
            self._thread.join(timeout_s)
        else:
            self.pump()
        if self._live is not None:
            self._live.close()

    # ---- state for the node -----------------------------------------------------------------
    @property
    def recording(self) -> bool:
        return self._recording

    def status(self) -> RecorderStatus:
        return RecorderStatus(self._recording, self.active_path, len(self._queue),
                              self.dropped, self._lost, self._written, self.files, self._error)

    def take_error(self) -> str | None:
        """A write error not reported yet (for one STATUSTEXT), else None."""
        err = self._error
        if err is not None and err != self._error_reported:
            self._error_reported = err
            return err
        return None

    # ---- writer thread ----------------------------------------------------------------------
    def _run(self) -> None:
        try:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 10)
        except (OSError, AttributeError):
            pass  # lower priority than the control loop where the OS lets us
        while True:
            if not self.pump(max_items=256):
                return
            if not self._queue:
                time.sleep(0.005)
            else:
                time.sleep(0)  # let the control loop have the GIL between batches

    def pump(self, max_items: int | None = None) -> bool:
        """Process queued items in the calling thread (the writer thread's body; tests call
        it directly). False once the recorder is closed."""
        q = self._queue
        n = 0
        while q and (max_items is None or n < max_items):
            item = q.popleft()
            n += 1
            kind = item[0]
            if kind == _CLOSE:
                self._file_wanted = False
                self._finish_file()
                return False
            try:
                self._handle(kind, item)
            except OSError as exc:
                self._fail(exc)
            except Exception as exc:  # noqa: BLE001 — a bad item must not stop the recorder
                self.encode_errors += 1
                self.last_encode_error = f"{type(exc).__name__}: {exc}"
        self._housekeeping()
        return True

    def _handle(self, kind: int, item: tuple) -> None:
        if kind == _DGRAM:
            self._write_datagram(*item[1:])
        elif kind == _TICK:
            self._write_tick(item)
        elif kind == _EVENT:
            _, t_us, ev_kind, text, fields = item
            self._write_event(t_us, ev_kind, text, fields)
        elif kind == _PLAN:
            self._plan = item[1:]
            self._write_plan()
        elif kind == _ORIGIN:
            self._origin = item[1:]
            self._ltp = LocalTangentPlane(*self._origin)
            self._write_origin(self._last_t_us)
        elif kind == _START:
            self._start_file(*item[1:])
        elif kind == _STOP:
            self._file_wanted = False
            self._finish_file()
        elif kind == _MUTE:
            self._live_muted = item[1]

    def _start_file(self, path: str, t_us: int, reason: str, utc_s: float,
                    t0_us: int) -> None:
        self._finish_file()
        self._file_wanted = True
        self._error = None
        self._failed_path = None
        self._prev_state = None
        self._ticks_in_file = 0
        self._truths_in_file = 0
        try:
            stream = self._open(path)
            self._file = LogFile(stream, wall_s=self._wall(), flush_period_s=self._flush_period_s,
                                 chunk_size=self._chunk_size, compression=self._compression)
            meta = {"sysid": self.sysid, "reason": reason, "start_time_us": t_us,
                    "start_utc": datetime.fromtimestamp(utc_s, tz=timezone.utc)
                    .isoformat(timespec="seconds"), **self._metadata}
            self._file.add_metadata("quadsitl", meta)
            # The file's own opening, stamped at its start: not for the live view, which had
            # the origin and the plan when they came and has moved on in time since.
            muted, self._live_muted = self._live_muted, True
            try:
                self._write_event(t0_us, "log_start", f"log started ({reason})" if reason
                                  else "log started", {"path": os.path.basename(path)})
                self._write_origin(t0_us)
                self._write_plan(at_us=t0_us)
            finally:
                self._live_muted = muted
            self._file.flush(self._wall())  # the header and definitions are on disk at once
        except OSError as exc:
            self._failed_path = path
            self._fail(exc)

    def _finish_file(self) -> None:
        f, self._file = self._file, None
        if f is not None:
            try:
                f.finish()
            except OSError as exc:
                f.abandon()
                self._error = _describe(exc)

    def _fail(self, exc: OSError) -> None:
        self._error = _describe(exc)
        f, self._file = self._file, None
        if f is not None:
            f.abandon()

    def _housekeeping(self) -> None:
        f = self._file
        live = self._live_on()
        if f is None and not live:
            return
        wall = self._wall()
        try:
            if wall >= self._next_stats_wall:
                self._next_stats_wall = wall + 1.0
                st = {"written": self._written, "dropped": self.dropped, "lost": self._lost,
                      "queued": len(self._queue), "catch_up_s": round(self.catch_up_s, 3),
                      "time_regressions": f.time_regressions if f is not None else 0}
                self._write(topics.RECORDER_STATS, self._last_t_us, encode.generic_json(st))
            if f is not None:
                f.maybe_flush(wall)
        except OSError as exc:
            self._fail(exc)
        if live:
            try:
                self._live.poll()
            except Exception as exc:  # noqa: BLE001 — the live view must not stop the file
                self.encode_errors += 1
                self.last_encode_error = f"live view: {type(exc).__name__}: {exc}"

    # ---- where messages go: the file, the live view, both ----------------------------------
    def _live_on(self) -> bool:
        return self._live is not None and not self._live_muted

    def _wanted(self, topic: str) -> bool:
        """Is a message on ``topic`` worth encoding now?"""
        return self._file is not None or (self._live_on() and self._live.wants(topic))

    def _nowhere(self) -> bool:
        """Neither a file nor the live view takes messages now (one lost if a file should)."""
        if self._file is None and not self._live_on():
            if self._file_wanted:
                self._lost += 1
            return True
        return False

    def _write(self, topic: str, t_us: int, data: bytes) -> None:
        f = self._file
        if f is not None:
            f.write(topic, t_us * 1000, data)
            self._written += 1
        elif self._file_wanted:
            self._lost += 1
        if self._live is not None and not self._live_muted:
            self._live.write(topic, t_us * 1000, data)

    def _write_datagram(self, link: str, direction: str, t_us: int, data: bytes) -> None:
        self._last_t_us = t_us
        if self._nowhere():
            return
        topic = topics.mavlink_topic(link, direction)
        frames_wanted = self._wanted(topic)
        if not frames_wanted and not (direction == "in" and
                                      any(self._wanted(t) for t in _TRUTH_TOPICS)):
            return   # live only, and no client wants these frames nor the truth in them
        frames, _skipped = split_frames(data)
        for fr in frames:
            if frames_wanted:
                self._write(topic, t_us, encode.mavlink_frame(fr))
            if fr.msgid == encode.HIL_STATE_QUATERNION_ID and direction == "in":
                self._write_truth(t_us, fr.raw)

    def _write_truth(self, t_us: int, raw: bytes) -> None:
        if not any(self._wanted(t) for t in _TRUTH_TOPICS):
            self._truths_in_file += 1
            return
        msg, pos, quat = encode.truth_from_frame(raw, self._ltp)
        self._write(topics.TRUTH_STATE, t_us, msg)
        n = self._truths_in_file
        self._truths_in_file += 1
        if pos is not None and n % self._viz_every == 0:
            t_ns = t_us * 1000
            self._write(topics.TF, t_us,
                        encode.transforms(t_ns, topics.FRAME_TRUTH, pos, quat, with_map=False))
            self._write(topics.TRUTH_POSE, t_us, encode.pose_in_frame(t_ns, pos, quat))

    def _write_tick(self, item: tuple) -> None:
        (_, t_us, est, sp, cascade, motor_cmd, mode, armed, landed, controller, branch,
         solve_s, cycle_s) = item
        self._last_t_us = t_us
        if self._nowhere():
            return
        t_s = t_us * 1e-6
        state = (encode._mode_name(mode), bool(armed), bool(landed))
        prev = self._prev_state
        if state != prev:
            for key, new, old in zip(("mode", "armed", "landed"), state,
                                     prev or (None, None, None)):
                if new != old:
                    self._write_event(t_us, key, f"{key}: {new}", {"value": new})
            if state[1] and (prev is None or not prev[1]) and self._live_on():
                self._live.new_flight()
            self._prev_state = state
        if self._wanted(topics.ESTIMATOR_STATE):
            self._write(topics.ESTIMATOR_STATE, t_us, encode.estimator_state(t_s, est))
        if self._wanted(topics.CONTROL_CASCADE):
            tick = _Tick(sp, cascade, motor_cmd, mode, armed, landed, controller, branch,
                         solve_s, cycle_s)
            self._write(topics.CONTROL_CASCADE, t_us, encode.cascade(t_s, tick))
        if self._ticks_in_file % self._viz_every == 0:
            t_ns = t_us * 1000
            pos, q = encode.estimator_pose(est)
            if self._live_on():
                self._live.vehicle_pose(pos)   # the flown path grows whoever is watching
            if self._wanted(topics.TF):
                self._write(topics.TF, t_us,
                            encode.transforms(t_ns, topics.FRAME_BODY, pos, q, with_map=True))
            if self._wanted(topics.VEHICLE_POSE):
                self._write(topics.VEHICLE_POSE, t_us, encode.pose_in_frame(t_ns, pos, q))
            if self._wanted(topics.SETPOINT_POSE):
                sp_pose = encode.setpoint_pose(t_ns, sp)
                if sp_pose is not None:
                    self._write(topics.SETPOINT_POSE, t_us, sp_pose)
        self._ticks_in_file += 1

    def _write_event(self, t_us: int, kind: str, text: str, fields: dict) -> None:
        payload = {**fields, "kind": kind, "text": text, "t_s": t_us * 1e-6}
        self._write(topics.EVENTS, t_us, encode.text_json(payload))

    def _write_origin(self, t_us: int) -> None:
        if self._origin is None or (self._file is None and not self._live_on()):
            return
        lat, lon, alt = self._origin
        self._write_event(t_us, "origin", f"NED origin {lat:.7f}, {lon:.7f}, {alt:.2f} m",
                          {"lat_deg": lat, "lon_deg": lon, "alt_m": alt})

    def _write_plan(self, at_us: int | None = None) -> None:
        """The plan at ``at_us`` (a new file's start), else now (its upload, or the latest
        time written if that was later)."""
        if self._plan is None or (self._file is None and not self._live_on()):
            return
        t_us, items, points = self._plan
        t_us = max(t_us, self._last_t_us) if at_us is None else at_us
        self._write(topics.MISSION_PLAN, t_us, encode.mission_plan(items, points))
        if points is not None:
            self._write(topics.MISSION_PATH, t_us, encode.path_poses(t_us * 1000, points))
        if self._live_on():
            self._live.plan(points)


@dataclass(slots=True)
class _Tick:
    setpoint: object
    cascade: object
    motor_cmd: tuple
    mode: object
    armed: bool
    landed: bool
    controller: str
    branch: str
    solve_s: float | None
    cycle_s: float | None


def _item_time_us(item: tuple) -> int:
    """The log time of a queued datagram or event (the kinds the pre-roll keeps)."""
    return item[3] if item[0] == _DGRAM else item[1]


def _describe(exc: OSError) -> str:
    if exc.errno == errno.ENOSPC:
        return "Logging stopped: disk full"
    return f"Logging stopped: {exc.strerror or exc}"


class NullRecorder:
    """The recorder's interface doing nothing: the node without --log-dir calls this one and
    needs no ``if`` at each call site."""
    split = "flight"
    active_path = None
    recording = False
    dropped = 0
    behind = False

    def catch_up(self, *args, **kwargs) -> float:
        return 0.0

    def datagram(self, *args) -> None: ...
    def tick(self, *args, **kwargs) -> None: ...
    def event(self, *args, **kwargs) -> None: ...
    def mission_plan(self, *args, **kwargs) -> None: ...
    def set_origin(self, *args) -> None: ...
    def start_log(self, *args, **kwargs) -> None: ...
    def stop_log(self, *args) -> None: ...
    def close(self, *args) -> None: ...

    def take_error(self) -> None:
        return None

    def status(self) -> RecorderStatus:
        return RecorderStatus(False, None, 0, 0, 0, 0, 0, None)
