"""The live view: the flight log's topics served while flying, over Foxglove's WebSocket
protocol (foxglove-sdk's server), plus a 3D scene of the flown and planned paths (scene.py).

The recorder's writer thread drives it (``Recorder(live=LiveView(...))``): every message it
makes for the MCAP file goes here too, same topic, schema (topics.py) and bytes, stamped with
the same simulated log time — nothing here runs in the control loop. The SDK's server runs on
its own threads; a ``log`` call only hands bytes to it, and a channel nobody subscribes to
costs nothing more (the recorder asks ``wants`` before encoding for the live view alone).

The server advertises the "time" capability and broadcasts the simulated time (the last log
time) several times a wall second: the app's clock is then the vehicle's, as when it plays the
MCAP file, instead of the wall clock it falls back to (and which --speed max would leave behind).

Foxglove's WebSocket protocol has no latching: a client that connects mid-flight would never
see the mission, which is sent once. So the last message of each latched topic is kept and
sent again when a client subscribes to it (the listener runs on the SDK's threads and only
marks the topic; the writer thread sends it at its next ``poll``).
"""
from __future__ import annotations

import threading
import time

from quadsitl.flightlog import topics
from .scene import FlownPath, flown_path_update, planned_path_update

DEFAULT_PORT = 8765             # Foxglove's default for a WebSocket connection
HOST = "127.0.0.1"              # loopback only: the live view has no authentication
LATCHED = (topics.MISSION_PLAN, topics.MISSION_PATH, topics.MISSION_SCENE)
# Advertised from the start, so a client that connects before take-off sees the whole list;
# /mavlink/* channels appear as their links first carry traffic.
_FIXED = tuple(topics.SCHEMAS)


class LiveView:
    def __init__(self, port: int = DEFAULT_PORT, *, host: str = HOST, name: str = "quadsitl",
                 path_period_s: float = 0.25, time_period_s: float = 0.05,
                 wall_clock=time.monotonic):
        """Starts the server; raises RuntimeError (the SDK's FoxgloveError) if the port is
        taken, ValueError for a port out of range."""
        if not 0 <= port <= 65535:
            raise ValueError(f"port must be 0..65535, got {port}")
        import foxglove   # here: the SDK loads a native library, needed only with a live view

        self._fg = foxglove
        self._ctx = foxglove.Context()
        self._channels: dict[str, object] = {}
        self._latched: dict[str, bytes] = {}
        self._resend: set[str] = set()
        self._lock = threading.Lock()
        self._wall = wall_clock
        self._path_period_s = path_period_s
        self._next_path_wall = 0.0
        self._time_period_s = time_period_s
        self._next_time_wall = 0.0
        self._time_sent_ns = -1
        self.path = FlownPath()
        self.last_t_ns = 0
        self.time_regressions = 0   # messages stamped before one already sent (then clamped)
        self.errors = 0             # SDK calls that failed (counted, never raised)
        self.last_error: str | None = None
        self._server = foxglove.start_server(
            name=name, host=host, port=port, context=self._ctx, server_listener=_listener(self),
            capabilities=[foxglove.Capability.Time])
        self.port: int = self._server.port
        for topic in _FIXED:
            self._channel(topic)

    # ---- channels ---------------------------------------------------------------------------
    def _channel(self, topic: str):
        ch = self._channels.get(topic)
        if ch is None:
            schema = topics.schema_for(topic)
            ch = self._fg.Channel(topic, schema=self._fg.Schema(
                name=schema["title"], encoding="jsonschema", data=topics.schema_bytes(schema)),
                message_encoding="json", context=self._ctx)
            self._channels[topic] = ch
        return ch

    def wants(self, topic: str) -> bool:
        """Is a client subscribed to ``topic``? (Advertises it if it is new.)"""
        try:
            return self._channel(topic).has_sinks()
        except Exception as exc:  # noqa: BLE001 — the live view must never stop the recorder
            self._failed(exc)
            return False

    # ---- the recorder's calls (writer thread) -----------------------------------------------
    def write(self, topic: str, t_ns: int, data: bytes) -> None:
        # Log time never runs backwards (Foxglove's player assumes it, as in the file).
        if t_ns < self.last_t_ns:
            self.time_regressions += 1
            t_ns = self.last_t_ns
        self.last_t_ns = t_ns
        if topic in LATCHED:
            self._latched[topic] = data
        try:
            self._channel(topic).log(data, log_time=t_ns)
        except Exception as exc:  # noqa: BLE001
            self._failed(exc)

    def vehicle_pose(self, pos_ned_m) -> None:
        """The estimate's position at each viz tick: the flown path grows from these."""
        self.path.add(pos_ned_m)

    def new_flight(self) -> None:
        """Arming: the flown path starts again."""
        self.path.clear()

    def plan(self, points_ned_m) -> None:
        """The mission's places changed: the planned path is drawn again."""
        self.write(topics.MISSION_SCENE, self.last_t_ns,
                   planned_path_update(self.last_t_ns, points_ned_m))

    def poll(self) -> None:
        """Periodic work: the simulated time and the flown path a few times a wall second
        (while they change), and latched topics again for clients that have just subscribed
        to them."""
        with self._lock:
            resend, self._resend = self._resend, set()
        for topic in resend:
            data = self._latched.get(topic)
            if data is not None:
                self.write(topic, self.last_t_ns, data)
        wall = self._wall()
        if topics.VEHICLE_PATH in resend:
            self.path.changed = True
            self._next_path_wall = wall
        if wall >= self._next_time_wall and self.last_t_ns != self._time_sent_ns:
            self._next_time_wall = wall + self._time_period_s
            self._time_sent_ns = self.last_t_ns
            try:
                self._server.broadcast_time(self.last_t_ns)
            except Exception as exc:  # noqa: BLE001
                self._failed(exc)
        if self.path.changed and wall >= self._next_path_wall:
            self._next_path_wall = wall + self._path_period_s
            self.path.changed = False
            self.write(topics.VEHICLE_PATH, self.last_t_ns,
                       flown_path_update(self.last_t_ns, self.path.line()))

    def close(self) -> None:
        try:
            self._server.stop()
        except Exception as exc:  # noqa: BLE001
            self._failed(exc)

    # ---- the SDK's threads ------------------------------------------------------------------
    def _subscribed(self, topic: str) -> None:
        with self._lock:
            self._resend.add(topic)

    def _failed(self, exc: Exception) -> None:
        self.errors += 1
        self.last_error = f"{type(exc).__name__}: {exc}"


def _listener(view: LiveView):
    """A foxglove.websocket.ServerListener (its other callbacks keep the protocol's no-op
    bodies: the SDK calls them too) that marks subscribed topics for ``poll``."""
    from foxglove.websocket import ServerListener

    class _Listener(ServerListener):
        def on_subscribe(self, client, channel) -> None:
            view._subscribed(channel.topic)

    return _Listener()
