"""A struct-level MAVLink 2 codec for the few messages of the lockstep hot path.

pymavlink decodes one byte-state at a time in Python and builds its messages through generic
machinery; at thousands of HIL ticks per second that was a fifth of each process's compute.
The layouts, CRC extras and field orders here come from the pymavlink dialect classes
themselves, so the wire format cannot drift from the definition: the frames are byte-identical
to pymavlink's (tests/quadsitl/test_mavlink_fast.py proves it both ways).

Only unsigned MAVLink 2 frames take this path; anything else (signed, MAVLink 1, torn, other
message ids) is left to pymavlink by the caller.
"""
from __future__ import annotations

import hashlib
import keyword
import operator
import struct

from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import common as mavlink2

STX_V2 = 0xFD
HEADER_LEN = 10   # STX … msgid, the CRC covers bytes 1..9 of it
_header = struct.Struct("<BBBBBBBHB")


class FastMessage:
    """Attribute access and the accessors of a pymavlink message that receivers use."""
    __slots__ = ("_src_system", "_src_component", "_seq")
    msg_type = ""
    msg_id = -1
    fieldnames: tuple = ()

    def get_type(self) -> str:
        return self.msg_type

    def get_msgId(self) -> int:  # noqa: N802 - pymavlink's name
        return self.msg_id

    def get_srcSystem(self) -> int:  # noqa: N802
        return self._src_system

    def get_srcComponent(self) -> int:  # noqa: N802
        return self._src_component

    def get_seq(self) -> int:
        return self._seq

    def to_dict(self) -> dict:
        d = {"mavpackettype": self.msg_type}
        d.update((name, getattr(self, name)) for name in self.fieldnames)
        return d

    def __repr__(self) -> str:
        return f"{self.msg_type} {self.to_dict()}"


class FastCodec:
    """Encode/decode one message type; built from its pymavlink class."""

    def __init__(self, cls):
        self.msg_id = cls.id
        self.crc_extra_byte = bytes([cls.crc_extra])
        self.struct = struct.Struct(cls.unpacker.format)
        self.full_len = self.struct.size
        names = list(cls.fieldnames)
        ordered = list(cls.ordered_fieldnames)
        lengths = dict(zip(ordered, cls.array_lengths))  # pymavlink lists them in wire order
        # Wire order → (attribute, array length or 0); constructor order → wire position.
        self._wire = [(n, lengths[n]) for n in ordered]
        self._to_wire = [names.index(n) for n in ordered]
        self.message_class = type(f"Fast_{cls.msgname}", (FastMessage,),
                                  {"__slots__": tuple(names), "msg_type": cls.msgname,
                                   "msg_id": cls.id, "fieldnames": tuple(names)})
        self._flatten, self._assign = _layout_functions(self._wire, self._to_wire)
        get = operator.attrgetter(*names) if names else (lambda m: ())
        self._values_of = get if len(names) != 1 else (lambda m: (get(m),))

    # ---- encoding ----------------------------------------------------------------------
    def frame(self, seq: int, sysid: int, compid: int, *values, signing=None) -> bytes:
        """One MAVLink 2 frame; ``values`` in the pymavlink constructor's order. ``signing``:
        pymavlink's MAVLinkSigning of the link; when it signs outgoing frames, so does this
        (and advances its timestamp, as pymavlink does)."""
        payload = self.struct.pack(*self._flatten(values)).rstrip(b"\0") or b"\0"  # truncation
        mid = self.msg_id
        signed = signing is not None and signing.sign_outgoing
        head = _header.pack(STX_V2, len(payload), mavlink2.MAVLINK_IFLAG_SIGNED if signed else 0,
                            0, seq, sysid, compid, mid & 0xFFFF, mid >> 16)
        body = head[1:] + payload
        crc = mcrf4xx(self.crc_extra_byte, mcrf4xx(body))
        frame = head[:1] + body + crc.to_bytes(2, "little")
        if not signed:
            return frame
        # The MAVLink 2 signature: link id, 48-bit timestamp, then the first 6 bytes of
        # SHA-256(key + frame + link id + timestamp).
        stamp = signing.timestamp
        signing.timestamp += 1
        tail = bytes([signing.link_id]) + stamp.to_bytes(6, "little")
        digest = hashlib.sha256(signing.secret_key + frame + tail).digest()[:6]
        return frame + tail + digest

    def frame_of(self, msg, seq: int, sysid: int, compid: int, signing=None) -> bytes:
        """``frame`` of a message object of this type (a pymavlink one): the same bytes as
        its ``pack``."""
        return self.frame(seq, sysid, compid, *self._values_of(msg), signing=signing)

    # ---- decoding ----------------------------------------------------------------------
    def decode(self, payload: bytes, seq: int, sysid: int, compid: int) -> FastMessage:
        if len(payload) < self.full_len:
            payload = payload + bytes(self.full_len - len(payload))  # truncated zeros
        values = self.struct.unpack(payload[:self.full_len])
        m = self.message_class()
        m._seq, m._src_system, m._src_component = seq, sysid, compid
        self._assign(m, values)
        return m


def _layout_functions(wire: list[tuple[str, int]], to_wire: list[int]):
    """(flatten, assign) for one layout: constructor-order values → the flat wire tuple, and
    the unpacked wire tuple → a message's attributes (arrays as lists). Generated as straight
    code once per message type, as namedtuple and dataclasses generate theirs: on the lockstep
    path a loop over 16 fields cost more than the packing itself."""
    flat = "".join(f"*v[{i}], " if n else f"v[{i}], " for i, (_, n) in zip(to_wire, wire))
    flatten = eval(f"lambda v: ({flat})")
    if any(keyword.iskeyword(name) or not name.isidentifier() for name, _ in wire):
        def assign(m, v):            # a name that cannot be written as code: the loop
            i = 0
            for name, n in wire:
                setattr(m, name, list(v[i:i + n]) if n else v[i])
                i += n or 1
        return flatten, assign
    lines, k = [], 0
    for name, n in wire:
        if n:
            lines.append(f"    m.{name} = list(v[{k}:{k + n}])")
            k += n
        else:
            lines.append(f"    m.{name} = v[{k}]")
            k += 1
    namespace: dict = {}
    exec("def assign(m, v):\n" + "\n".join(lines or ["    pass"]), namespace)
    return flatten, namespace["assign"]


_WIRE_TYPES = {"uint64_t": ("Q", 8), "int64_t": ("q", 8), "double": ("d", 8),
               "uint32_t": ("I", 4), "int32_t": ("i", 4), "float": ("f", 4),
               "uint16_t": ("H", 2), "int16_t": ("h", 2), "uint8_t": ("B", 1),
               "int8_t": ("b", 1)}


def crc_extra(name: str, base_fields: list[tuple[str, str, int]]) -> int:
    """The MAVLink CRC_EXTRA seed of a message: CRC-16/MCRF4XX over its name and its base
    (non-extension) fields in wire order, folded to a byte (the generator's rule)."""
    crc = mcrf4xx((name + " ").encode())
    for ftype, fname, n in _wire_order(base_fields):
        crc = mcrf4xx(f"{ftype} {fname} ".encode(), crc)
        if n:
            crc = mcrf4xx(bytes([n]), crc)
    return (crc & 0xFF) ^ (crc >> 8)


def _wire_order(fields: list[tuple[str, str, int]]) -> list[tuple[str, str, int]]:
    return sorted(fields, key=lambda f: -_WIRE_TYPES[f[0]][1])  # stable: ties keep order


class MessageDefinition:
    """A message pymavlink's dialect lacks, from its XML definition: (type, name, array
    length) per field in declared order, extensions separately. Shaped like a pymavlink
    message class, so FastCodec takes it."""

    def __init__(self, name: str, msg_id: int, fields: list[tuple[str, str, int]],
                 extensions: list[tuple[str, str, int]] = ()):
        wire = _wire_order(list(fields)) + list(extensions)
        self.msgname = name
        self.id = msg_id
        self.crc_extra = crc_extra(name, list(fields))
        self.fieldnames = [f[1] for f in list(fields) + list(extensions)]
        self.ordered_fieldnames = [f[1] for f in wire]
        self.array_lengths = [f[2] for f in wire]
        self.unpacker = struct.Struct("<" + "".join(
            (str(n) if n else "") + _WIRE_TYPES[t][0] for t, _, n in wire))


class EncodedMessage:
    """A message for ``MavlinkUdp.queue`` built by a FastCodec (``pack`` as pymavlink's)."""

    def __init__(self, codec: "FastCodec", *values):
        self.codec, self.values = codec, values

    def get_type(self) -> str:
        return self.codec.message_class.msg_type

    def pack(self, mav) -> bytes:
        # As pymavlink's pack: the sender (MavlinkUdp.queue, MAVLink.send) advances the
        # sequence; advancing it here too left a gap that stations counted as a lost message.
        return self.codec.frame(mav.seq, mav.srcSystem, mav.srcComponent, *self.values,
                                signing=mav.signing)


# Removed from common.xml after pymavlink 2.4.50's snapshot, still sent by PX4 on request
# (QGroundControl asks for it at connection): the definition as it stood in common.xml.
PROTOCOL_VERSION_DEF = MessageDefinition("PROTOCOL_VERSION", 300, [
    ("uint16_t", "version", 0), ("uint16_t", "min_version", 0), ("uint16_t", "max_version", 0),
    ("uint8_t", "spec_version_hash", 8), ("uint8_t", "library_version_hash", 8)])

_BY_CLASS: dict[type, "FastCodec | None"] = {}


def codec_for(cls) -> "FastCodec | None":
    """The codec of a pymavlink message class, built once; None for classes it does not take
    (text fields, which pymavlink encodes from str, and anything not a pymavlink message)."""
    try:
        return _BY_CLASS[cls]
    except KeyError:
        pass
    unpacker = getattr(cls, "unpacker", None)
    ok = (unpacker is not None and hasattr(cls, "crc_extra") and "s" not in unpacker.format
          and issubclass(cls, mavlink2.MAVLink_message))
    codec = _BY_CLASS[cls] = FastCodec(cls) if ok else None
    return codec


HIL_SENSOR = FastCodec(mavlink2.MAVLink_hil_sensor_message)
HIL_ACTUATOR_CONTROLS = FastCodec(mavlink2.MAVLink_hil_actuator_controls_message)
HIL_GPS = FastCodec(mavlink2.MAVLink_hil_gps_message)
HIL_STATE_QUATERNION = FastCodec(mavlink2.MAVLink_hil_state_quaternion_message)
PROTOCOL_VERSION = FastCodec(PROTOCOL_VERSION_DEF)
CODECS = {c.msg_id: c for c in (HIL_SENSOR, HIL_ACTUATOR_CONTROLS, HIL_GPS,
                                HIL_STATE_QUATERNION)}


def split_frames(data: bytes) -> list[tuple[int, int, int]] | None:
    """(start, end, msgid) of each frame if ``data`` is a clean sequence of unsigned MAVLink 2
    frames whose CRCs and lengths check out for the fast ids; None otherwise (the caller
    falls back)."""
    frames = []
    i, n = 0, len(data)
    if not n:
        return None  # an empty datagram: the caller counts it
    while i < n:
        if data[i] != STX_V2 or i + HEADER_LEN + 2 > n or data[i + 2] != 0:
            return None  # not v2, truncated, or signed / unknown incompatibility flags
        end = i + HEADER_LEN + data[i + 1] + 2
        if end > n:
            return None
        mid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
        codec = CODECS.get(mid)
        if codec is not None:
            crc = mcrf4xx(codec.crc_extra_byte, mcrf4xx(data[i + 1:end - 2]))
            if crc != (data[end - 2] | (data[end - 1] << 8)) or data[i + 1] > codec.full_len:
                return None  # bad CRC or oversized: the caller's slow path counts which
        frames.append((i, end, mid))
        i = end
    return frames
