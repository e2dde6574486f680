"""A loopback UDP impairment proxy for tests: a bad radio link between two real processes.

    with LossyProxy(("127.0.0.1", 18570 + i), drop=0.3, duplicate=0.05, reorder=0.05,
                    delay_s=0.02, jitter_s=0.01, seed=7) as proxy:
        gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{proxy.port}", ...)
        proxy.outage(3.0)          # nothing gets through, either way, for the next 3 s

The proxy binds 127.0.0.1:``listen_port`` (0: any free port, see ``.port``). Every datagram a
client sends there goes on to ``target`` from a socket of that client's own (one upstream socket
per client address, as a NAT does, so the target can tell clients apart and answers each on its
own socket); every datagram the target sends back to that socket goes to that client.

Each direction ("up": client → target, "down": target → client) has its own seeded RNG and its
own impairments, decided per datagram in this order:

- outage: inside an outage window (``outages`` at start, ``outage()`` from now) it is lost;
- ``drop``: lost with this probability;
- ``duplicate``: a survivor is sent twice with this probability;
- ``reorder``: held back with this probability and sent right after the next datagram of that
  direction (or after ``reorder_hold_s`` if none comes), so two neighbours swap places;
- ``delay_s`` + uniform [0, ``jitter_s``): its latency (a duplicate draws its own jitter).
  Jitter larger than the spacing of datagrams reorders them too, as netem's does.

Every datagram draws the same count of random numbers whatever happens to it, so one decision
never shifts the others' stream: with one sender per direction the same seed makes the same
decisions for the same datagrams (outage windows are wall-time windows, by their nature; a
test may put them on a ``clock`` of its own, which it moves). Datagrams are never altered.
``stats`` counts what happened to each, per direction; a datagram's whole fate (counted,
held, sent) happens under one lock, so ``stats`` and ``held`` read together are consistent.
"""
from __future__ import annotations

import heapq
import itertools
import random
import selectors
import socket
import threading
import time
from dataclasses import dataclass, field

UP, DOWN = "up", "down"
MAX_DATAGRAM = 65535
_TICK_S = 0.01          # the thread wakes at least this often (hold timers, outage ends)


@dataclass
class DirectionStats:
    received: int = 0     # datagrams that reached the proxy in this direction
    dropped: int = 0      # lost at random (``drop``)
    blacked_out: int = 0  # lost in an outage window
    forwarded: int = 0    # datagrams sent on (each duplicate counts once more here)
    duplicated: int = 0
    reordered: int = 0    # datagrams held back to go after their successor
    delayed: int = 0      # datagrams (copies) that waited in the latency queue

    @property
    def lost(self) -> int:
        return self.dropped + self.blacked_out

    @property
    def drop_rate(self) -> float:
        return self.dropped / self.received if self.received else 0.0


@dataclass
class ProxyStats:
    up: DirectionStats = field(default_factory=DirectionStats)
    down: DirectionStats = field(default_factory=DirectionStats)

    def __getitem__(self, direction: str) -> DirectionStats:
        return self.up if direction == UP else self.down


@dataclass
class _Impairment:
    drop: float
    duplicate: float
    reorder: float
    rng: random.Random


def _check_probability(name: str, p: float | None) -> None:
    if p is not None and not 0.0 <= p <= 1.0:
        raise ValueError(f"{name} must be a probability in [0, 1], got {p}")


class LossyProxy:
    """A thread forwarding UDP datagrams between clients and ``target`` with impairments."""

    def __init__(self, target: tuple[str, int], *, drop: float = 0.0,
                 drop_up: float | None = None, drop_down: float | None = None,
                 duplicate: float = 0.0, reorder: float = 0.0, reorder_hold_s: float = 0.05,
                 delay_s: float = 0.0, jitter_s: float = 0.0,
                 outages: tuple[tuple[float, float], ...] = (),
                 seed: int = 0, listen_port: int = 0, max_clients: int = 16,
                 clock=time.monotonic):
        """``drop`` applies to both directions unless ``drop_up``/``drop_down`` say otherwise;
        the others apply to both. ``outages``: (start_s, duration_s) windows counted from
        ``start()``, both directions. ``clock``: the one outage windows are on (latency and
        holds are always wall time)."""
        for name, p in (("drop", drop), ("drop_up", drop_up), ("drop_down", drop_down),
                        ("duplicate", duplicate), ("reorder", reorder)):
            _check_probability(name, p)
        for name, v in (("delay_s", delay_s), ("jitter_s", jitter_s),
                        ("reorder_hold_s", reorder_hold_s)):
            if not 0.0 <= v < 60.0:
                raise ValueError(f"{name} must be in [0, 60) s, got {v}")
        for start_s, duration_s in outages:
            if start_s < 0.0 or duration_s <= 0.0:
                raise ValueError(f"an outage needs start >= 0 and duration > 0, got "
                                 f"({start_s}, {duration_s})")
        if not target[0].startswith("127."):
            raise ValueError("the proxy only forwards on loopback")
        self.target = target
        self.reorder_hold_s = reorder_hold_s
        self.delay_s, self.jitter_s = delay_s, jitter_s
        self.max_clients = max_clients
        self._imp = {
            UP: _Impairment(drop if drop_up is None else drop_up, duplicate, reorder,
                            random.Random(f"{seed}/up")),
            DOWN: _Impairment(drop if drop_down is None else drop_down, duplicate, reorder,
                              random.Random(f"{seed}/down")),
        }
        self.stats = ProxyStats()
        self.clock = clock
        self._lock = threading.RLock()
        self._listen = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._listen.bind(("127.0.0.1", listen_port))
        self._listen.setblocking(False)
        self.port = self._listen.getsockname()[1]
        self._upstream: dict[tuple[str, int], socket.socket] = {}  # client → its socket
        self._client_of: dict[socket.socket, tuple[str, int]] = {}
        # Per (direction, destination key): the datagram held back and when it must go anyway.
        self._held: dict[tuple[str, object], tuple[bytes, float]] = {}
        # The latency queue: (due, arrival order, direction, key, datagram).
        self._queue: list[tuple[float, int, str, object, bytes]] = []
        self._order = itertools.count()
        self._relative_outages = tuple(outages)
        self._outages: list[tuple[float, float]] = []   # absolute (from, until), monotonic
        self._sel = selectors.DefaultSelector()
        self._sel.register(self._listen, selectors.EVENT_READ, None)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"lossy-proxy:{self.port}",
                                        daemon=True)
        self.error: BaseException | None = None

    @property
    def address(self) -> tuple[str, int]:
        return ("127.0.0.1", self.port)

    @property
    def held(self) -> int:
        """Datagrams not yet sent: held back for reordering or waiting out their latency."""
        with self._lock:
            return len(self._held) + len(self._queue)

    @property
    def clients(self) -> list[tuple[str, int]]:
        with self._lock:
            return list(self._upstream)

    # ---- outages -------------------------------------------------------------------------------
    def outage(self, duration_s: float, start_in_s: float = 0.0) -> tuple[float, float]:
        """Cut the link both ways for ``duration_s`` from ``start_in_s`` from now; returns the
        window as (from, until) on the proxy's clock (monotonic unless given)."""
        if duration_s <= 0.0 or start_in_s < 0.0:
            raise ValueError("an outage needs a positive duration and a start not in the past")
        t0 = self.clock() + start_in_s
        window = (t0, t0 + duration_s)
        with self._lock:
            self._outages.append(window)
        return window

    def in_outage(self, now: float | None = None) -> bool:
        now = self.clock() if now is None else now
        with self._lock:
            return any(a <= now < b for a, b in self._outages)

    # ---- lifecycle -----------------------------------------------------------------------------
    def start(self) -> "LossyProxy":
        now = self.clock()
        with self._lock:
            self._outages += [(now + a, now + a + d) for a, d in self._relative_outages]
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        for s in [self._listen, *self._client_of]:
            s.close()
        self._sel.close()

    def __enter__(self) -> "LossyProxy":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
        if self.error is not None and exc[0] is None:
            raise RuntimeError("lossy proxy thread failed") from self.error

    # ---- the thread ----------------------------------------------------------------------------
    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                timeout = _TICK_S
                if self._queue:
                    timeout = min(timeout, max(0.0, self._queue[0][0] - time.monotonic()))
                for key, _ in self._sel.select(timeout=timeout):
                    self._drain(key.fileobj)
                now = time.monotonic()
                self._release_due(now)
                self._release_expired(now)
        except BaseException as exc:  # noqa: BLE001 — reported by __exit__
            self.error = exc

    def _drain(self, sock: socket.socket) -> None:
        for _ in range(1000):  # bounded: come back to the selector (and the timers) regularly
            try:
                data, addr = sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionRefusedError:
                continue  # an ICMP port-unreachable from an earlier send: not a datagram
            if sock is self._listen:
                if self._upstream_for(addr) is not None:
                    self._impair(UP, addr, data)
            elif addr == self.target:   # only the target's answers go back to the client
                self._impair(DOWN, self._client_of[sock], data)

    def _upstream_for(self, client: tuple[str, int]) -> socket.socket | None:
        up = self._upstream.get(client)
        if up is None:
            if len(self._upstream) >= self.max_clients:
                return None
            up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            up.bind(("127.0.0.1", 0))
            up.setblocking(False)
            with self._lock:
                self._upstream[client] = up
                self._client_of[up] = client
            self._sel.register(up, selectors.EVENT_READ, None)
        return up

    def _impair(self, direction: str, key, data: bytes) -> None:
        """``key``: the client the datagram comes from (up) or goes to (down)."""
        imp, st = self._imp[direction], self.stats[direction]
        rng = imp.rng
        # Always draw the same five numbers, so one decision never shifts the others' stream.
        r_drop, r_dup, r_reorder = rng.random(), rng.random(), rng.random()
        jitters = (rng.random() * self.jitter_s, rng.random() * self.jitter_s)
        now, outage_now = time.monotonic(), self.clock()
        with self._lock:   # received, and then forwarded or held: never seen half-way
            st.received += 1
            if any(a <= outage_now < b for a, b in self._outages):
                st.blacked_out += 1
                return
            if r_drop < imp.drop:
                st.dropped += 1
                return
            copies = 2 if r_dup < imp.duplicate else 1
            st.duplicated += copies - 1
            held = self._held.pop((direction, key), None)
            hold = held is None and r_reorder < imp.reorder
            if hold:
                st.reordered += 1
                self._held[(direction, key)] = (data, now + self.reorder_hold_s)
                if copies == 2:  # one copy now, the other after the next datagram
                    self._forward(direction, key, data, jitters[1])
                return
            for i in range(copies):
                self._forward(direction, key, data, jitters[i])
            if held is not None:
                self._forward(direction, key, held[0], 0.0)

    def _forward(self, direction: str, key, data: bytes, jitter_s: float) -> None:
        latency = self.delay_s + jitter_s
        if latency <= 0.0:
            self._deliver(direction, key, data)
            return
        with self._lock:
            self.stats[direction].delayed += 1
            heapq.heappush(self._queue, (time.monotonic() + latency, next(self._order),
                                         direction, key, data))

    def _deliver(self, direction: str, key, data: bytes) -> None:
        with self._lock:
            self.stats[direction].forwarded += 1
        try:
            if direction == UP:
                up = self._upstream.get(key)
                if up is not None:
                    up.sendto(data, self.target)
            else:
                self._listen.sendto(data, key)
        except OSError:
            pass  # a peer not listening (yet): the datagram is lost, as on a real link

    def _release_due(self, now: float) -> None:
        with self._lock:
            while self._queue and self._queue[0][0] <= now:
                _, _, direction, key, data = heapq.heappop(self._queue)
                self._deliver(direction, key, data)

    def _release_expired(self, now: float) -> None:
        with self._lock:
            due = [(k, d) for k, (d, t) in self._held.items() if now >= t]
            for (direction, key), data in due:
                del self._held[(direction, key)]
                self._forward(direction, key, data, 0.0)
