"""A loopback UDP impairment proxy for tests: a bad radio link between two real processes.

    with LossyProxy(("127.0.0.1", 18570 + i), drop=0.3, seed=7) as proxy:
        gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{proxy.port}", ...)

The proxy binds 127.0.0.1:``listen_port`` (0: any free port, see ``.port``). Every datagram a
client sends there goes on to ``target`` from a socket of that client's own (one upstream socket
per client address, as a NAT does, so the target can tell clients apart and answers each on its
own socket); every datagram the target sends back to that socket goes to that client.

Each direction ("up": client → target, "down": target → client) has its own seeded RNG and its
own impairments: a datagram is dropped with probability ``drop``; a surviving one is sent twice
with probability ``duplicate``; and with probability ``reorder`` it is held back and sent right
after the next datagram of that direction (or after ``reorder_hold_s`` if none comes), so two
neighbours swap places. With one sender per direction the same seed drops the same datagrams.
Datagrams are never altered. ``stats`` counts what happened to each, per direction.
"""
from __future__ import annotations

import random
import selectors
import socket
import threading
import time
from dataclasses import dataclass, field

UP, DOWN = "up", "down"
MAX_DATAGRAM = 65535


@dataclass
class DirectionStats:
    received: int = 0     # datagrams that reached the proxy in this direction
    dropped: int = 0
    forwarded: int = 0    # datagrams sent on (each duplicate counts once more here)
    duplicated: int = 0
    reordered: int = 0    # datagrams held back to go after their successor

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


class LossyProxy:
    """A thread forwarding UDP datagrams between clients and ``target`` with impairments."""

    def __init__(self, target: tuple[str, int], *, drop: float = 0.0,
                 drop_up: float | None = None, drop_down: float | None = None,
                 duplicate: float = 0.0, reorder: float = 0.0, reorder_hold_s: float = 0.05,
                 seed: int = 0, listen_port: int = 0, max_clients: int = 16):
        """``drop`` applies to both directions unless ``drop_up``/``drop_down`` say otherwise;
        ``duplicate`` and ``reorder`` apply to both."""
        for name, p in (("drop", drop), ("drop_up", drop_up), ("drop_down", drop_down),
                        ("duplicate", duplicate), ("reorder", reorder)):
            if p is not None and not 0.0 <= p <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {p}")
        if target[0] != "127.0.0.1" and not target[0].startswith("127."):
            raise ValueError("the proxy only forwards on loopback")
        self.target = target
        self.reorder_hold_s = reorder_hold_s
        self.max_clients = max_clients
        self._imp = {
            UP: _Impairment(drop if drop_up is None else drop_up, duplicate, reorder,
                            random.Random(f"{seed}/up")),
            DOWN: _Impairment(drop if drop_down is None else drop_down, duplicate, reorder,
                              random.Random(f"{seed}/down")),
        }
        self.stats = ProxyStats()
        self._lock = threading.Lock()
        self._listen = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._listen.bind(("127.0.0.1", listen_port))
        self._listen.setblocking(False)
        self.port = self._listen.getsockname()[1]
        self._upstream: dict[tuple[str, int], socket.socket] = {}  # client → its socket
        self._client_of: dict[socket.socket, tuple[str, int]] = {}
        # Per (direction, destination key): the datagram held back and when it must go anyway.
        self._held: dict[tuple[str, object], tuple[bytes, float]] = {}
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
        """Datagrams held back for reordering, not yet sent."""
        return len(self._held)

    @property
    def clients(self) -> list[tuple[str, int]]:
        with self._lock:
            return list(self._upstream)

    # ---- lifecycle -----------------------------------------------------------------------------
    def start(self) -> "LossyProxy":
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
                for key, _ in self._sel.select(timeout=0.01):
                    self._drain(key.fileobj)
                self._release_expired(time.monotonic())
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
                up = self._upstream_for(addr)
                if up is not None:
                    self._impair(UP, data, lambda d, s=up: s.sendto(d, self.target), addr)
            else:
                if addr != self.target:
                    continue  # only the target's answers go back to the client
                client = self._client_of[sock]
                self._impair(DOWN, data, lambda d, c=client: self._listen.sendto(d, c), client)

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

    def _send(self, send, data: bytes) -> None:
        try:
            send(data)
        except OSError:
            pass  # a peer not listening (yet): the datagram is lost, as on a real link

    def _impair(self, direction: str, data: bytes, send, key) -> None:
        imp, st = self._imp[direction], self.stats[direction]
        rng = imp.rng
        # Always draw three numbers, so one decision never shifts the others' random stream.
        r_drop, r_dup, r_reorder = rng.random(), rng.random(), rng.random()
        with self._lock:
            st.received += 1
            if r_drop < imp.drop:
                st.dropped += 1
                return
        copies = 2 if r_dup < imp.duplicate else 1
        held = self._held.pop((direction, key), None)
        if held is None and r_reorder < imp.reorder:
            with self._lock:
                st.reordered += 1
                st.duplicated += copies - 1
            self._held[(direction, key)] = (data, time.monotonic() + self.reorder_hold_s)
            if copies == 2:  # one copy now, the other after the next datagram
                self._forward(direction, send, data)
            return
        with self._lock:
            st.duplicated += copies - 1
        for _ in range(copies):
            self._forward(direction, send, data)
        if held is not None:
            self._forward(direction, send, held[0])

    def _forward(self, direction: str, send, data: bytes) -> None:
        with self._lock:
            self.stats[direction].forwarded += 1
        self._send(send, data)

    def _release_expired(self, now: float) -> None:
        for (direction, key), (data, due) in list(self._held.items()):
            if now >= due:
                del self._held[(direction, key)]
                if direction == UP:
                    up = self._upstream.get(key)
                    if up is not None:
                        self._forward(direction, lambda d, s=up: s.sendto(d, self.target), data)
                else:
                    self._forward(direction, lambda d, c=key: self._listen.sendto(d, c), data)
