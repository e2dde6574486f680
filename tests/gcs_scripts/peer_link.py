"""TEST PEER, not a vehicle: a loopback MAVLink 2 endpoint that plays the vehicle's side of a
protocol so the ground-station clients can be tested alone (and with faults a real vehicle
rarely shows). It runs in a thread, answers from system 1 component 1, heartbeats as a PX4
quadrotor once it knows where the client is, and records everything it receives.

Subclasses implement ``handle(msg)`` and optionally ``tick(now_s)`` (timers).
"""
from __future__ import annotations

import select
import socket
import threading
import time

from pymavlink.dialects.v20 import common as mavlink2

PEER_SYSID = 1
PEER_COMPID = 1


class LoopbackTestPeer:
    def __init__(self, transport: str = "udp", speak_first_to: tuple[str, int] | None = None,
                 heartbeat_after_s: float = 0.0, heartbeat_period_s: float = 0.2):
        self.transport = transport
        self.mav = mavlink2.MAVLink(None, srcSystem=PEER_SYSID, srcComponent=PEER_COMPID)
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True
        self.received: list = []
        self.lock = threading.Lock()
        self._heartbeat_at = time.monotonic() + heartbeat_after_s
        self._heartbeat_period_s = heartbeat_period_s
        self._stream: socket.socket | None = None
        if transport == "udp":
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.bind(("127.0.0.1", 0))
            self.peer_addr = speak_first_to
            self.url = f"udpout:127.0.0.1:{self.sock.getsockname()[1]}"
        elif transport == "tcp":
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind(("127.0.0.1", 0))
            self.sock.listen(1)
            self.peer_addr = None
            self.url = f"tcp:127.0.0.1:{self.sock.getsockname()[1]}"
        else:
            raise ValueError(transport)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=type(self).__name__, daemon=True)
        self._thread.start()

    # ---- to override ----------------------------------------------------------------------
    def handle(self, msg) -> None:
        pass

    def tick(self, now_s: float) -> None:
        pass

    # ---- helpers ----------------------------------------------------------------------------
    def send(self, msg) -> None:
        data = msg.pack(self.mav)
        if self.transport == "tcp":
            if self._stream is not None:
                self._stream.sendall(data)
        elif self.peer_addr is not None:
            self.sock.sendto(data, self.peer_addr)

    def of_type(self, type_: str) -> list:
        with self.lock:
            return [m for m in self.received if m.get_type() == type_]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        if self._stream is not None:
            self._stream.close()
        self.sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ---- loop ---------------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= self._heartbeat_at and (self.peer_addr or self._stream):
                self._heartbeat_at = now + self._heartbeat_period_s
                self.send(mavlink2.MAVLink_heartbeat_message(
                    mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4,
                    mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, mavlink2.MAV_STATE_STANDBY, 3))
            self.tick(now)
            src = self._stream if self._stream is not None else self.sock
            ready, _, _ = select.select([src], [], [], 0.005)
            if not ready:
                continue
            if self.transport == "tcp" and self._stream is None:
                self._stream, self.peer_addr = self.sock.accept()
                continue
            try:
                if self.transport == "tcp":
                    data = self._stream.recv(65536)
                else:
                    data, self.peer_addr = self.sock.recvfrom(65536)
            except OSError:
                continue
            for m in self._parser.parse_buffer(data) or []:
                if m.get_type() == "BAD_DATA":
                    continue
                with self.lock:
                    self.received.append(m)
                self.handle(m)
