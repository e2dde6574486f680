"""The MAVLink link every ground-station tool uses: connect, wait for the vehicle, send commands.

    link = connect("udpout:127.0.0.1:18570")          # waits for the vehicle's HEARTBEAT
    ack = command_long(link, MAV_CMD_COMPONENT_ARM_DISARM, [1])

URLs: pymavlink's ``udpin:HOST:PORT`` (bind and wait), ``udpout:HOST:PORT`` (send first),
``udp:HOST:PORT`` (= udpin), ``tcp:HOST:PORT``, ``tcpin:HOST:PORT``, and MAVSDK's
``udp://[HOST]:PORT`` (bind, empty host = all interfaces), ``udpin://``, ``udpout://``,
``tcp://``/``tcpout://`` and ``tcpin://``. We speak MAVLink 2 (the mission and fence
protocols need its extension fields) with the common dialect, as PX4 does.

With a signing key (``connect(..., signing_key=)`` or, for every connection of a tool,
``--signing-key`` through ``use_signing_key``) everything we send is signed (MAVLink 2
signing, timestamps from the wall clock as the spec asks of a ground station); what the vehicle
sends is taken signed or not, so the same tool talks to a vehicle before and after its key is set.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_COMP_ID_MISSIONPLANNER = 190
MAV_RESULT_IN_PROGRESS = 5
HEARTBEAT_PERIOD_S = 1.0   # MAVLink's recommended 1 Hz; vehicles time a GCS out after a few s
HELLO_PERIOD_S = 0.1       # ``connect``: hellos this often …
HELLO_FOR_S = 1.0          # … for this long while no vehicle has answered yet


_default_signing_key: bytes | None = None


def use_signing_key(key: bytes | None) -> None:
    """Sign every later ``connect`` that names no key itself (the tools' ``--signing-key``)."""
    global _default_signing_key
    _default_signing_key = key


class LinkError(Exception):
    """The link could not be opened, the vehicle did not answer, or a reply never came."""


def pymavlink_device(url: str) -> tuple[str, bool]:
    """(pymavlink device string, whether a ``udp:`` device binds) for a connection URL."""
    scheme, sep, rest = url.partition("://")
    if sep:
        mapping = {"udp": "udpin", "udpin": "udpin", "udpout": "udpout", "tcp": "tcp",
                   "tcpout": "tcp", "tcpin": "tcpin"}
        if scheme not in mapping:
            raise LinkError(f"unsupported URL scheme {scheme!r} in {url!r}")
        host, _, port = rest.rpartition(":")
        if mapping[scheme] in ("udpin", "tcpin") and host == "":
            host = "0.0.0.0"
        kind = mapping[scheme]
    else:
        kind, sep, rest = url.partition(":")
        host, _, port = rest.rpartition(":")
        if not sep or kind not in ("udpin", "udpout", "udp", "tcp", "tcpin"):
            raise LinkError(f"unsupported connection URL {url!r}: expected udpin:HOST:PORT, "
                            "udpout:HOST:PORT, tcp:HOST:PORT, udp://HOST:PORT or similar")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise LinkError(f"bad connection URL {url!r}: expected HOST:PORT with a port in 1..65535")
    return f"{'udpin' if kind == 'udp' else kind}:{host}:{int(port)}", kind != "udpout"


ANY = "*"   # Link.recv(ANY, …): a message of any type


@dataclass
class Link:
    """An open connection to one vehicle (system ``target_system``, component
    ``target_component``); ``recv`` keeps our GCS heartbeat going while it waits."""
    conn: object
    url: str
    target_system: int = 0
    target_component: int = 0
    statustexts: list[tuple[int, str]] = field(default_factory=list)
    _next_heartbeat: float = 0.0

    @property
    def mav(self):
        return self.conn.mav

    @property
    def source_system(self) -> int:
        return self.conn.source_system

    def heartbeat_if_due(self, now_due: bool = False) -> None:
        """Our GCS heartbeat once per HEARTBEAT_PERIOD_S (``now_due``: now, whatever the last)."""
        now = time.monotonic()
        if now_due or now >= self._next_heartbeat:
            self._next_heartbeat = now + HEARTBEAT_PERIOD_S
            self.conn.mav.heartbeat_send(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def _next_message(self):
        """One decoded message from the vehicle, or None if nothing is waiting."""
        while True:
            try:
                m = self.conn.recv_msg()
            except OSError as exc:
                raise LinkError(f"{self.url}: receive failed: {exc}") from None
            if m is None:
                return None
            if m.get_type() == "BAD_DATA":
                continue
            if self.target_system and m.get_srcSystem() != self.target_system:
                continue
            if m.get_type() == "STATUSTEXT":
                self.statustexts.append((m.severity, m.text))
            return m

    def recv(self, types: str | set[str], timeout_s: float, condition=None):
        """The next message of ``types`` (from the target system) for which ``condition(m)``
        holds, or None after ``timeout_s``."""
        wanted = None if types is ANY else {types} if isinstance(types, str) else set(types)
        deadline = time.monotonic() + timeout_s
        while True:
            self.heartbeat_if_due()
            m = self._next_message()
            if m is not None:
                if (wanted is None or m.get_type() in wanted) and (
                        condition is None or condition(m)):
                    return m
                continue
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            # Wake for the next heartbeat too; 50 ms caps the latency of a missed wake-up.
            self.conn.select(max(0.0, min(remaining, self._next_heartbeat - time.monotonic(),
                                          0.05)))

    def drain(self) -> None:
        """Drop what has already arrived, so a reply cannot be confused with an older one."""
        while self._next_message() is not None:
            pass

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> "Link":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _is_vehicle(m) -> bool:
    return m.type != MAV_TYPE_GCS and m.autopilot != MAV_AUTOPILOT_INVALID


def connect(url: str, timeout_s: float = 10.0, source_system: int = 255,
            source_component: int = MAV_COMP_ID_MISSIONPLANNER,
            target_system: int | None = None, signing_key: bytes | None = None) -> Link:
    """Open ``url`` and wait up to ``timeout_s`` for a vehicle's HEARTBEAT (sending ours, which
    is how a vehicle on a ``udpout`` link learns where to answer: ten a second for the first
    second, then at 1 Hz). ``signing_key``: 32 bytes to sign with (default the one given to
    ``use_signing_key``, if any)."""
    device, binds = pymavlink_device(url)
    try:
        # No dialect argument: that would switch pymavlink's process-wide module (and MAVLink 1
        # unless MAVLINK20 is set). We give this one connection its own MAVLink 2 codec instead.
        conn = mavutil.mavlink_connection(device, source_system=source_system,
                                          source_component=source_component,
                                          input=binds, retries=0, autoreconnect=False)
    except (OSError, ValueError) as exc:
        raise LinkError(f"cannot open {url}: {getattr(exc, 'strerror', None) or exc}") from None
    conn.mav = mavlink2.MAVLink(conn, srcSystem=source_system, srcComponent=source_component)
    conn.mav.robust_parsing = True
    conn.WIRE_PROTOCOL_VERSION = "2.0"   # stops pymavlink's auto-switch from touching globals
    key = signing_key if signing_key is not None else _default_signing_key
    if key is not None:
        if len(key) != 32:
            conn.close()
            raise LinkError(f"a MAVLink signing key has 32 bytes, got {len(key)}")
        conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=lambda mav, mid: True)
    link = Link(conn, url)
    # For the first HELLO_FOR_S, a hello every HELLO_PERIOD_S, then the usual 1 Hz: a vehicle
    # that is still starting misses the first one, and on a udpin link it learns where to
    # answer only from us (at 1 Hz that cost every start up to a second of waiting).
    def ours(m) -> bool:
        return _is_vehicle(m) and (target_system is None or m.get_srcSystem() == target_system)

    started = time.monotonic()
    deadline = started + timeout_s
    hb = None
    while hb is None and (remaining := deadline - time.monotonic()) > 0:
        fast = time.monotonic() - started < HELLO_FOR_S
        if fast:
            link.heartbeat_if_due(now_due=True)
        hb = link.recv("HEARTBEAT", min(remaining, HELLO_PERIOD_S) if fast else remaining, ours)
    if hb is None:
        link.close()
        who = f"system {target_system}" if target_system is not None else "a vehicle"
        raise LinkError(f"no HEARTBEAT from {who} on {url} within {timeout_s:g} s "
                        "(is it running, and is this the right address/port?)")
    link.target_system, link.target_component = hb.get_srcSystem(), hb.get_srcComponent()
    return link


@dataclass(frozen=True)
class CommandAck:
    command: int
    result: int               # MAV_RESULT
    result_name: str
    attempts: int             # COMMAND_LONGs sent (confirmation 0 .. attempts-1)
    progress: int = 0
    result_param2: int = 0

    @property
    def accepted(self) -> bool:
        return self.result == 0


def result_name(enum: str, value: int) -> str:
    entry = mavlink2.enums.get(enum, {}).get(value)
    return entry.name if entry is not None else f"{enum} {value}"


def command_long(link: Link, command: int, params=(), timeout_s: float = 1.0,
                 retries: int = 3) -> CommandAck:
    """Send COMMAND_LONG and return its final COMMAND_ACK (the MAVLink command protocol).

    Unanswered within ``timeout_s``: resend with confirmation + 1, up to ``retries`` times.
    MAV_RESULT_IN_PROGRESS: stop resending and wait (another ``timeout_s`` after each progress
    report) for the final result. Raises LinkError if no final ACK comes.
    """
    p = [float(v) for v in params]
    if len(p) > 7:
        raise ValueError("COMMAND_LONG has 7 parameters")
    p += [0.0] * (7 - len(p))

    def is_ack(m):
        return (m.command == command and m.get_srcComponent() == link.target_component
                and getattr(m, "target_system", 0) in (0, link.source_system))

    link.drain()
    for confirmation in range(retries + 1):
        link.mav.command_long_send(link.target_system, link.target_component, command,
                                   confirmation, *p)
        ack = link.recv("COMMAND_ACK", timeout_s, is_ack)
        while ack is not None and ack.result == MAV_RESULT_IN_PROGRESS:
            progress = ack.progress
            ack = link.recv("COMMAND_ACK", timeout_s, is_ack)
            if ack is None:
                raise LinkError(f"{result_name('MAV_CMD', command)}: in progress ({progress} %) "
                                f"but no further COMMAND_ACK within {timeout_s:g} s")
        if ack is not None:
            return CommandAck(command, ack.result, result_name("MAV_RESULT", ack.result),
                              confirmation + 1, ack.progress, ack.result_param2)
    raise LinkError(f"{result_name('MAV_CMD', command)}: no COMMAND_ACK after {retries + 1} "
                    f"attempts {timeout_s:g} s apart")
