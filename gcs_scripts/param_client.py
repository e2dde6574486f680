"""The MAVLink parameter protocol from the ground-station side: read, set (confirmed by the
echoed PARAM_VALUE) and list, with PX4's bytewise encoding of integer parameters.

Bytewise (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, what PX4 and QGroundControl use): an
integer parameter's bytes are stored in the 4-byte float field as they are, so INT32 7 travels
as the float whose bit pattern is 0x00000007, not as 7.0. Smaller integer types use the
leading bytes. A vehicle that refuses a set answers with the value it kept.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from gcs_scripts.link import Link

# MAV_PARAM_TYPE
UINT8, INT8, UINT16, INT16, UINT32, INT32, REAL32 = 1, 2, 3, 4, 5, 6, 9
_INT_FORMATS = {UINT8: "<B", INT8: "<b", UINT16: "<H", INT16: "<h", UINT32: "<I", INT32: "<i"}
TYPE_NAMES = {UINT8: "UINT8", INT8: "INT8", UINT16: "UINT16", INT16: "INT16", UINT32: "UINT32",
              INT32: "INT32", REAL32: "REAL32"}
NAME_MAX_CHARS = 16
TIMEOUT_S = 1.0
RETRIES = 3
STALE_ECHO_S = 0.3       # a mismatching echo: wait this long for the matching one behind it


class ParamError(Exception):
    """A parameter could not be read or set; the message says which and why."""


def int_range(param_type: int) -> tuple[int, int]:
    size = struct.calcsize(_INT_FORMATS[param_type])
    if _INT_FORMATS[param_type][1].isupper():
        return 0, 2 ** (8 * size) - 1
    return -2 ** (8 * size - 1), 2 ** (8 * size - 1) - 1


def encode(value: float, param_type: int) -> float:
    """The PARAM_SET/PARAM_VALUE float field for ``value`` of ``param_type``."""
    if param_type == REAL32:
        return float(value)
    if param_type not in _INT_FORMATS:
        raise ParamError(f"parameter type {param_type} cannot travel in a 4-byte field")
    raw = struct.pack(_INT_FORMATS[param_type], int(value)).ljust(4, b"\0")
    return struct.unpack("<f", raw)[0]


def decode(raw: float, param_type: int) -> float:
    if param_type == REAL32:
        return float(raw)
    if param_type not in _INT_FORMATS:
        raise ParamError(f"parameter type {param_type} is not supported")
    fmt = _INT_FORMATS[param_type]
    return float(struct.unpack(fmt, struct.pack("<f", raw)[:struct.calcsize(fmt)])[0])


def as_real32(value: float) -> float:
    return struct.unpack("<f", struct.pack("<f", value))[0]


def same_value(a: float, b: float, param_type: int) -> bool:
    """Equal as the vehicle stores them (REAL32 compares after rounding to float32)."""
    if param_type == REAL32:
        return as_real32(a) == as_real32(b) or (math.isnan(a) and math.isnan(b))
    return int(a) == int(b)


def check_value(name: str, value: float, param_type: int) -> None:
    if param_type == REAL32:
        if not math.isfinite(value):
            raise ParamError(f"{name}: value must be finite, got {value!r}")
        return
    if param_type not in _INT_FORMATS:
        raise ParamError(f"{name}: parameter type {param_type} is not supported")
    lo, hi = int_range(param_type)
    if value != int(value) or not lo <= value <= hi:
        raise ParamError(f"{name}: {TYPE_NAMES[param_type]} needs a whole number in "
                         f"[{lo}, {hi}], got {value!r}")


@dataclass(frozen=True)
class ParamValue:
    name: str
    value: float          # decoded: integer parameters hold whole numbers
    param_type: int
    index: int
    count: int
    component: int

    @property
    def text(self) -> str:
        """The value as a person (and a .params file) writes it."""
        if self.param_type == REAL32:
            return format_real32(self.value)
        return str(int(self.value))


def format_real32(value: float) -> str:
    """Shortest decimal that reads back to the same float32 (2.5, 0.1, 10.0 — not
    0.100000001490116), so a saved file shows what was typed."""
    if not math.isfinite(value):
        return repr(value)
    target = as_real32(value)
    for digits in range(1, 10):
        text = f"{value:.{digits}g}"
        if as_real32(float(text)) == target:
            return repr(float(text))
    return repr(target)


def _from_message(m) -> ParamValue:
    return ParamValue(m.param_id, decode(m.param_value, m.param_type), m.param_type,
                      m.param_index, m.param_count, m.get_srcComponent())


def _check_name(name: str) -> None:
    if not name or len(name) > NAME_MAX_CHARS or not name.isprintable() or " " in name:
        raise ParamError(f"bad parameter name {name!r}: 1–{NAME_MAX_CHARS} printable characters, "
                         "no spaces")


def _recent_texts(link: Link, since: int) -> str:
    texts = [t for _, t in link.statustexts[since:]]
    return f" (vehicle says: {'; '.join(texts)})" if texts else ""


def read(link: Link, name: str, timeout_s: float = TIMEOUT_S, retries: int = RETRIES,
         component: int | None = None) -> ParamValue:
    """PARAM_REQUEST_READ by name, resent on timeout."""
    _check_name(name)
    comp = link.target_component if component is None else component
    seen = len(link.statustexts)
    for _ in range(retries + 1):
        link.mav.param_request_read_send(link.target_system, comp, name.encode(), -1)
        m = link.recv("PARAM_VALUE", timeout_s,
                      lambda m: m.param_id == name and m.get_srcComponent() == comp)
        if m is not None:
            return _from_message(m)
    raise ParamError(f"{name}: no PARAM_VALUE after {retries + 1} requests {timeout_s:g} s "
                     f"apart; no such parameter?{_recent_texts(link, seen)}")


def set_value(link: Link, name: str, value: float, param_type: int | None = None,
              timeout_s: float = TIMEOUT_S, retries: int = RETRIES,
              component: int | None = None) -> ParamValue:
    """PARAM_SET, confirmed by the PARAM_VALUE the vehicle echoes; resent if none comes.

    Without ``param_type`` the parameter is read first to learn it (the encoding depends on it).
    Raises ParamError if the vehicle answers with a different value (it refused the set)."""
    comp = link.target_component if component is None else component
    if param_type is None:
        param_type = read(link, name, timeout_s, retries, comp).param_type
    check_value(name, value, param_type)
    seen = len(link.statustexts)
    link.drain()     # an older PARAM_VALUE of this name must not pass for the answer
    for _ in range(retries + 1):
        link.mav.param_set_send(link.target_system, comp, name.encode(),
                                encode(value, param_type), param_type)
        m = link.recv("PARAM_VALUE", timeout_s,
                      lambda m: m.param_id == name and m.get_srcComponent() == comp)
        if m is None:
            continue
        got = _from_message(m)
        if not same_value(got.value, value, param_type):
            # An older PARAM_VALUE of this name still in flight (another set's echo, a
            # broadcast, a retry's answer) looks like a refusal; the real echo follows it.
            later = link.recv("PARAM_VALUE", STALE_ECHO_S,
                              lambda m: m.param_id == name and m.get_srcComponent() == comp
                              and same_value(_from_message(m).value, value, param_type))
            if later is not None:
                return _from_message(later)
            link.recv("STATUSTEXT", 0.05)      # its reason usually follows in the same burst
            raise ParamError(f"{name}: vehicle kept {got.text} instead of "
                             f"{value:g}{_recent_texts(link, seen)}")
        return got
    raise ParamError(f"{name}: set not confirmed after {retries + 1} tries {timeout_s:g} s apart"
                     f"{_recent_texts(link, seen)}")


def list_all(link: Link, timeout_s: float = TIMEOUT_S, retries: int = RETRIES
             ) -> list[ParamValue]:
    """Every parameter of the target component, by index. After PARAM_REQUEST_LIST, any index
    still missing when the stream pauses for ``timeout_s`` is requested on its own."""
    comp = link.target_component
    got: dict[int, ParamValue] = {}
    count: int | None = None

    def take(until_quiet_s: float) -> None:
        nonlocal count
        while True:
            m = link.recv("PARAM_VALUE", until_quiet_s, lambda m: m.get_srcComponent() == comp)
            if m is None:
                return
            count = m.param_count
            if 0 <= m.param_index < m.param_count:
                got[m.param_index] = _from_message(m)
            if len(got) == count:
                return

    link.drain()
    for _ in range(retries + 1):
        link.mav.param_request_list_send(link.target_system, comp)
        take(timeout_s)
        if count is not None:
            break
    if count is None:
        raise ParamError(f"parameter list: no PARAM_VALUE after {retries + 1} requests "
                         f"{timeout_s:g} s apart")
    for _ in range(retries):
        missing = [i for i in range(count) if i not in got]
        if not missing:
            break
        for index in missing:
            link.mav.param_request_read_send(link.target_system, comp, b"", index)
        take(timeout_s)
    missing = [i for i in range(count) if i not in got]
    if missing:
        raise ParamError(f"parameter list: {len(missing)} of {count} never arrived "
                         f"(indices {missing[:10]}{'…' if len(missing) > 10 else ''})")
    return [got[i] for i in range(count)]
