"""UDP MAVLink endpoints: datagrams in, decoded messages out, bad data counted, never fatal.

Out, too: a message with a value its field cannot hold (a time past uint32 in time_boot_ms, a
NaN where an integer goes, a float beyond float32) is clamped to the field's range, or skipped
if it cannot be packed at all, counted (``clamped_out``, ``dropped_out``) and said once per
message type on stderr and in a STATUSTEXT on the link: telemetry never takes down the
program that sends it (``MavlinkUdp.queue`` / ``queue_fast``, the one place all packing goes).
"""
from __future__ import annotations

import math
import select
import socket
import struct
import sys
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from fastcrc.crc16 import mcrf4xx

from quadsitl.mavlink_fast import CODECS, HEADER_LEN, STX_V2, codec_for, split_frames
from quadsitl.signing import IFLAG_SIGNED, SIGNATURE_LEN

STX_V1 = 0xFE
HEADER_LEN_V1 = 6

@dataclass
class LinkCounters:
    """What came in and what was refused, per category (SYS_STATUS.errors_comm is their sum)."""
    datagrams_in: int = 0
    messages_in: int = 0
    bad_datagrams: int = 0     # datagrams with anything refused by the framing checks below
    # Framing, counted here: one per bad frame (a run of stray bytes counts once).
    bad_crc: int = 0           # garbage bytes, bad CRC, unknown incompatibility flags
    truncated: int = 0         # a frame running past its datagram's end, empty datagrams
    oversized: int = 0         # a payload longer than its message's definition
    unknown_id: int = 0        # a message id the dialect does not define
    # Messages, counted by their receivers:
    bad_values: int = 0        # NaN/inf/out-of-range fields a handler refused
    wrong_target: int = 0      # addressed to another system (MAVLink routing: not ours)
    # Signing (quadsitl.signing), counted here:
    unsigned: int = 0
    bad_signature: int = 0
    replay: int = 0
    ignored_messages: int = 0  # well-formed messages the receiver has no use for
    datagrams_out: int = 0
    clamped_out: int = 0       # outgoing messages with a value clamped to fit its field
    dropped_out: int = 0       # outgoing messages that could not be packed at all: skipped

    REJECTIONS = ("bad_crc", "truncated", "oversized", "unknown_id", "bad_values",
                  "wrong_target", "unsigned", "bad_signature", "replay")

    def rejected(self) -> int:
        return sum(getattr(self, name) for name in self.REJECTIONS)


# What packing raises on a value its field cannot hold (struct.error: an integer out of range
# or not an integer; OverflowError: a float beyond float32, int(inf); ValueError: int(nan)).
PACK_ERRORS = (struct.error, OverflowError, ValueError, TypeError)
_INT_RANGES = {"uint8_t": (0, 2**8 - 1), "int8_t": (-2**7, 2**7 - 1),
               "uint16_t": (0, 2**16 - 1), "int16_t": (-2**15, 2**15 - 1),
               "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1),
               "uint64_t": (0, 2**64 - 1), "int64_t": (-2**63, 2**63 - 1)}
FLOAT32_MAX = 3.4028234663852886e38


def _fit(value, ftype: str):
    """``value`` made to fit a field of MAVLink type ``ftype`` (arrays element-wise): integers
    clamped to the range (NaN → 0, ±inf → the ends, fractions rounded), floats to ±FLOAT32_MAX
    (inf and NaN are valid floats and stay)."""
    if isinstance(value, (list, tuple)):
        return [_fit(v, ftype) for v in value]
    if ftype in ("float", "double"):
        try:
            v = float(value)
        except (TypeError, ValueError):
            return math.nan
        if ftype == "float" and math.isfinite(v) and abs(v) > FLOAT32_MAX:
            return math.copysign(FLOAT32_MAX, v)
        return v
    limits = _INT_RANGES.get(ftype)
    if limits is None:
        return value                   # char: pymavlink encodes and truncates it
    lo, hi = limits
    if not isinstance(value, int):
        try:
            v = float(value)
        except (TypeError, ValueError):
            return 0
        if math.isnan(v):
            return 0
        if math.isinf(v):
            return hi if v > 0 else lo
        value = int(round(v))
    return min(hi, max(lo, value))


def fitted_values(msg) -> tuple[list, list[str]]:
    """(the field values of pymavlink message ``msg`` in its constructor's order, fitted to
    their fields; the names of the fields that changed)."""
    cls = type(msg)
    out, changed = [], []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes):
        # text fields: the bytes given (the attribute is their decoded str)
        v = getattr(msg, f"_{name}_raw", None) if ftype == "char" else None
        v = getattr(msg, name) if v is None else v
        f = _fit(v, ftype)
        if not _same(f, v, ftype in _INT_RANGES):
            changed.append(name)
        out.append(f)
    return out, changed


def _same(a, b, integer: bool) -> bool:
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y, integer) for x, y in zip(a, b))
    if integer and not isinstance(b, int):
        return False      # 3.0 for 3 is what made an integer field fail
    return a == b or (a != a and b != b)    # (NaN stays NaN)


def parse_endpoint(text: str) -> tuple[str, str, int]:
    """``udpout:HOST:PORT`` (send first) or ``udpin:HOST:PORT`` (bind and wait)."""
    try:
        kind, host, port = text.split(":")
        port_n = int(port)
    except ValueError as exc:
        raise ValueError(f"expected udpout:HOST:PORT or udpin:HOST:PORT, got {text!r}") from exc
    if kind not in ("udpout", "udpin") or not (0 < port_n < 65536):
        raise ValueError(f"expected udpout:HOST:PORT or udpin:HOST:PORT, got {text!r}")
    return kind, host, port_n


class MavlinkUdp:
    """One UDP socket speaking MAVLink 2.

    In ``udpout`` mode the peer address is fixed and we speak first; in ``udpin`` mode we bind
    and answer whoever sent to us last (as PX4's and jMAVSim's UDP links do), starting with
    ``default_peer`` if one is given (PX4 sends its GCS link to 14550 before anyone speaks).
    With ``multi_peer`` every sender heard within PEER_TIMEOUT_S of wall time (a link timer)
    gets what the link sends, so several ground stations can share one port.
    """

    PEER_TIMEOUT_S = 10.0
    COALESCE_S = 0.008        # periodic telemetry waits at most this long (wall) for company
    COALESCE_BYTES = 1200     # … or until a datagram's worth is pending

    def __init__(self, kind: str, host: str, port: int, system_id: int, component_id: int,
                 default_peer: tuple[str, int] | None = None, multi_peer: bool = False,
                 dialect=mavlink2):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self._answer_sender = kind == "udpin"
        if kind == "udpin":
            self.sock.bind((host, port))
            self.peer: tuple[str, int] | None = default_peer
        else:
            self.sock.bind(("127.0.0.1" if host.startswith("127.") else "", 0))
            self.peer = (host, port)
        self.sock.setblocking(False)
        self._poller = select.poll()
        self._poller.register(self.sock, select.POLLIN)
        self._dialect = dialect
        self._map = dialect.mavlink_map
        self.mav = dialect.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._parser = self._new_parser()
        self.signing = None   # quadsitl.signing.Signing once the owner attaches one
        self._default_peer = default_peer
        self._multi = multi_peer
        self.peers: dict[tuple[str, int], float] = {}
        self.counters = LinkCounters()
        self._pending = bytearray()
        self._pending_since = 0.0
        self._said_out_of_range: set[str] = set()   # message types already reported
        # tap(direction, datagram) sees every datagram in ("in") and out ("out", once however
        # many peers get it): the flight recorder's hook.
        self.tap = None

    def _new_parser(self):
        parser = self._dialect.MAVLink(None)
        parser.robust_parsing = True
        return parser

    def _destinations(self) -> list[tuple[str, int]]:
        """Where a many-peer link sends: every peer heard lately, else the default one."""
        now = time.monotonic()
        alive = [a for a, seen in self.peers.items() if now - seen < self.PEER_TIMEOUT_S]
        if alive:
            return alive
        return [self._default_peer] if self._default_peer is not None else []

    def readable(self) -> bool:
        """A datagram is waiting. Busy-wait loops ask this rather than calling ``receive``:
        poll reads the queue state without the lock a receive on an empty queue takes, which
        the sender on the other core would otherwise fight for at every send."""
        return bool(self._poller.poll(0))

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, msg) -> None:
        self.queue(msg)
        self.flush()

    def queue(self, msg) -> None:
        """Pack a message into the pending datagram (MAVLink allows several per datagram).
        ``None`` (a builder with nothing to say) is nothing; a value that does not fit its
        field is clamped or the message skipped, never raised (the module docstring)."""
        if msg is None:
            return
        mav = self.mav
        try:
            frame = self._frame(msg, mav)
        except PACK_ERRORS as exc:
            self._queue_fitted(msg, exc)
            return
        if not self._pending:
            self._pending_since = time.monotonic()
        self._pending += frame
        # pymavlink's send() advances the sequence, pack() does not: without this every
        # message would carry the same number and a ground station count them all as lost
        mav.seq = (mav.seq + 1) % 256

    @staticmethod
    def _frame(msg, mav) -> bytes:
        codec = codec_for(type(msg))
        if codec is None:
            return msg.pack(mav)
        # the struct-level codec: the same bytes as pymavlink's pack in half the time
        return codec.frame_of(msg, mav.seq, mav.srcSystem, mav.srcComponent, signing=mav.signing)

    def queue_fast(self, codec, *values) -> None:
        """As ``queue`` for a hot-path message (quadsitl.mavlink_fast), from its field values
        in the pymavlink constructor's order; same bytes, a fraction of the cost."""
        mav = self.mav
        try:
            frame = codec.frame(mav.seq, mav.srcSystem, mav.srcComponent, *values)
        except PACK_ERRORS as exc:
            cls = self._map.get(codec.msg_id)
            self._queue_fitted(cls(*values) if cls is not None else None, exc,
                               codec.message_class.msg_type)
            return
        if not self._pending:
            self._pending_since = time.monotonic()
        self._pending += frame
        mav.seq = (mav.seq + 1) % 256

    def _queue_fitted(self, msg, exc: Exception, name: str | None = None) -> None:
        """Queue ``msg`` (whose packing raised ``exc``) with its values fitted to their
        fields, or skip it if even that does not pack. Counted either way, said once per
        message type (stderr, and a STATUSTEXT after it on this link)."""
        name = name or getattr(msg, "get_type", lambda: type(msg).__name__)()
        cls = type(msg)
        frame, changed = None, []
        if hasattr(cls, "fieldtypes") and hasattr(cls, "fieldnames"):
            try:
                values, changed = fitted_values(msg)
                frame = self._frame(cls(*values), self.mav)
            except PACK_ERRORS + (AttributeError,):
                frame = None
        if frame is None:
            self.counters.dropped_out += 1
        else:
            self.counters.clamped_out += 1
            if not self._pending:
                self._pending_since = time.monotonic()
            self._pending += frame
            self.mav.seq = (self.mav.seq + 1) % 256
        if name in self._said_out_of_range:
            return
        self._said_out_of_range.add(name)
        what = f"{name}.{','.join(changed)}" if changed and frame is not None else name
        done = "clamped" if frame is not None else "skipped"
        print(f"mavlink link {self._where()}: {what} out of range ({exc}): {done}; "
              "further ones counted, not said", file=sys.stderr, flush=True)
        self.queue(self._dialect.MAVLink_statustext_message(
            mavlink2.MAV_SEVERITY_WARNING, f"{name} out of range: {done}"[:50].encode()))

    def _where(self) -> str:
        try:
            host, port = self.sock.getsockname()[:2]
            return f"{host}:{port}"
        except OSError:
            return "(closed)"

    @property
    def has_pending(self) -> bool:
        return bool(self._pending)

    def flush_coalesced(self) -> None:
        """Flush periodic telemetry once it has waited COALESCE_S of wall time or filled a
        datagram: many times faster than real time, several ticks then share one datagram
        instead of each paying for a send (a send that wakes a sleeping station costs tens of
        µs on a VM: 2 ms → 8 ms took the PID mission from ≈ 21× to ≈ 22× real time). At real
        time a message waits at most two ticks, nothing next to a radio link's latency. A
        link timer on wall time, like the peer timeout; replies to requests use ``flush``."""
        if self._pending and (len(self._pending) >= self.COALESCE_BYTES
                              or time.monotonic() - self._pending_since >= self.COALESCE_S):
            self.flush()

    def flush(self) -> None:
        if not self._pending:
            return
        data, self._pending = bytes(self._pending), bytearray()
        if self.tap is not None:
            self.tap("out", data)
        if not self._multi:    # one peer (the HIL link): no list of destinations to build
            if self.peer is not None:
                self._send_to(data, self.peer)
            return
        for dest in self._destinations():
            self._send_to(data, dest)

    def _send_to(self, data: bytes, dest) -> None:
        try:
            self.sock.sendto(data, dest)
            self.counters.datagrams_out += 1
        except OSError:
            # A peer that is not (yet) listening must not stop the simulation.
            pass

    def receive(self, max_datagrams: int = 1_000_000) -> list:
        """Messages of up to ``max_datagrams`` datagrams waiting on the socket (non-blocking)."""
        out = []
        counters = self.counters
        signing = self.signing
        strict = signing is not None and signing.required   # unsigned fast frames refused
        for _ in range(max_datagrams):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:
                return out
            counters.datagrams_in += 1
            if self.tap is not None:
                self.tap("in", data)
            before = len(out)
            self.decode_into(data, out, strict)
            if self._answer_sender and len(out) > before:
                # Only a sender of something we took becomes a peer: garbage (or a spoofed
                # source address) must not earn anyone our telemetry.
                self.peer = addr
                if self._multi:
                    self.peers[addr] = time.monotonic()
        return out

    def decode_into(self, data: bytes, out: list, strict: bool = False) -> None:
        """The messages of one datagram onto ``out``, refusals counted; ``strict``: signing
        is required, so unsigned hot-path frames are refused."""
        frames = split_frames(data)
        if frames is None:
            self._decode_slow(data, out)
            return
        counters = self.counters
        for start, end, mid in frames:
            codec = CODECS.get(mid)
            if codec is None:
                self._decode_slow(data[start:end], out)
            elif strict:
                counters.unsigned += 1
            else:
                out.append(codec.decode(data[start + HEADER_LEN:end - 2], data[start + 4],
                                        data[start + 5], data[start + 6]))
                counters.messages_in += 1

    def _decode_slow(self, data: bytes, out: list) -> None:
        """Frame by frame, for everything the fast codec does not take: MAVLink 1 and 2,
        signed frames, other message ids and anything broken, each refusal counted by kind.
        A datagram is self-contained: nothing carries over to the next one."""
        c = self.counters
        signing = self.signing
        n = len(data)
        refused = 0
        i = 0
        stray = False   # inside bytes that belong to no frame: count the run once
        if n == 0:
            c.truncated += 1
            refused = 1
        while i < n:
            stx = data[i]
            if stx == STX_V2:
                hlen = HEADER_LEN
            elif stx == STX_V1:
                hlen = HEADER_LEN_V1
            else:
                if not stray:
                    stray = True
                    c.bad_crc += 1
                    refused += 1
                i += 1
                continue
            why, end = self._check_frame(data, i, hlen)
            if why is None:
                stray = False
                msg = self._decode_frame(data, i, end, hlen, signing)
                if msg is not None:
                    out.append(msg)
                    c.messages_in += 1
                i = end
                continue
            if why in ("unknown_id", "oversized"):
                # The CRC could not be checked or did check out: the length is believable.
                setattr(c, why, getattr(c, why) + 1)
                refused += 1
                stray = False
                i = end
                continue
            if not stray:
                setattr(c, why, getattr(c, why) + 1)
                refused += 1
                stray = True   # what follows a broken frame is its remains
            i += 1
        if refused:
            c.bad_datagrams += 1

    def _check_frame(self, data: bytes, i: int, hlen: int) -> tuple[str | None, int]:
        """(why the frame at ``i`` is refused or None, its end)."""
        mavlink_map = self._map
        n = len(data)
        if i + hlen + 2 > n:
            return "truncated", n
        plen = data[i + 1]
        if hlen == HEADER_LEN:
            flags = data[i + 2]
            if flags & ~IFLAG_SIGNED:
                return "bad_crc", n   # incompatibility flags we do not know: drop (spec)
            end = i + hlen + plen + 2 + (SIGNATURE_LEN if flags & IFLAG_SIGNED else 0)
            mid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
        else:
            end = i + hlen + plen + 2
            mid = data[i + 5]
        if end > n:
            return "truncated", n
        cls = mavlink_map.get(mid)
        if cls is None:
            return "unknown_id", end
        crc_end = i + hlen + plen
        crc = mcrf4xx(bytes([cls.crc_extra]), mcrf4xx(data[i + 1:crc_end]))
        if crc != data[crc_end] | (data[crc_end + 1] << 8):
            return "bad_crc", end
        if plen > cls.unpacker.size:
            return "oversized", end
        return None, end

    def _decode_frame(self, data: bytes, i: int, end: int, hlen: int, signing):
        """The message of a checked frame, or None if signing refuses it (counted)."""
        frame = bytearray(data[i:end])
        try:
            msg = self._parser.decode(frame)
        except Exception:  # noqa: BLE001 — pymavlink raises several types on odd payloads
            self.counters.bad_crc += 1
            return None
        if signing is not None:
            ok, why = signing.check(frame, msg.get_msgId(), msg.get_srcSystem(),
                                    msg.get_srcComponent())
            if why is not None:
                setattr(self.counters, why, getattr(self.counters, why) + 1)
            if not ok:
                return None
        return msg

    def close(self) -> None:
        self.sock.close()
