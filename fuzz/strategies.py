"""Hypothesis strategies for hostile inputs: MAVLink messages with adversarial field values,
broken datagrams, and mutations of valid files."""
from __future__ import annotations

import json

from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

_INT_RANGES = {"uint8_t": (0, 2**8 - 1), "int8_t": (-2**7, 2**7 - 1),
               "uint16_t": (0, 2**16 - 1), "int16_t": (-2**15, 2**15 - 1),
               "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1),
               "uint64_t": (0, 2**64 - 1), "int64_t": (-2**63, 2**63 - 1)}
SPECIAL_FLOATS = (float("nan"), float("inf"), -float("inf"), 0.0, -0.0, 1e38, -1e38, 3.4e38,
                  1e-45, 21196.0, 1.0, -1.0)
SPECIAL_INTS = (0, 1, -1, 32767, -32768, 65535)


def floats() -> st.SearchStrategy:
    return st.one_of(st.sampled_from(SPECIAL_FLOATS), st.floats(width=32))


def ints(ftype: str) -> st.SearchStrategy:
    lo, hi = _INT_RANGES[ftype]
    special = [v for v in SPECIAL_INTS if lo <= v <= hi] + [lo, hi]
    return st.one_of(st.sampled_from(special), st.integers(lo, hi))


def _field(ftype: str, length: int, name: str, hints: dict) -> st.SearchStrategy:
    if name in hints:
        return hints[name]
    if ftype == "char":
        return st.binary(max_size=length)
    one = floats() if ftype in ("float", "double") else ints(ftype)
    if length > 1:
        return st.lists(one, min_size=length, max_size=length)
    return one


def message(cls, hints: dict | None = None) -> st.SearchStrategy:
    """An instance of pymavlink message class ``cls`` with every field adversarial
    (``hints``: field name → strategy, to reach deeper into a handler)."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    fields = [_field(t, lengths[n], n, hints or {}) for n, t in zip(cls.fieldnames, cls.fieldtypes)]
    return st.tuples(*fields).map(lambda values: cls(*values))


def targets(sysid: int) -> st.SearchStrategy:
    return st.one_of(st.sampled_from((0, sysid, sysid)), ints("uint8_t"))


# ---- datagrams -----------------------------------------------------------------------------
def _mutate(data: bytes, ops) -> bytes:
    b = bytearray(data)
    for kind, pos, val in ops:
        if not b:
            break
        i = pos % len(b)
        if kind == 0:
            b[i] = val
        elif kind == 1:
            del b[i:]
        elif kind == 2:
            b[i:i] = bytes([val]) * (val % 17)
        else:
            b[1 % len(b)] = val   # the length byte
    return bytes(b)


def datagrams(valid_frames: list[bytes]) -> st.SearchStrategy:
    """Random bytes, valid frames broken in a few places, and frames glued together."""
    ops = st.lists(st.tuples(st.integers(0, 3), st.integers(0, 2**16), st.integers(0, 255)),
                   max_size=4)
    frame = st.sampled_from(valid_frames)
    mutated = st.tuples(frame, ops).map(lambda a: _mutate(*a))
    glued = st.lists(st.one_of(frame, mutated), min_size=1, max_size=5).map(b"".join)
    return st.one_of(st.binary(max_size=600), mutated, glued)


# ---- a simulator's HIL stream ---------------------------------------------------------------
U64_MAX = 2**64 - 1
EPOCH_US = 1_798_000_000_000_000      # a PX4-HIL source stamping from the Unix epoch (2026)
TICK_US = 4000
HOME_E7 = (473977420, 85455940)       # PX4's default home, 1e-7 degrees
# time_usec values a source may well send: its start, the ends of the u64, the epoch, past the
# uint32 of milliseconds (49.7 days), half-way
SPECIAL_TIMES_US = (0, 1, U64_MAX, U64_MAX - TICK_US, EPOCH_US, 2**32 * 1000, 2**63)


def hil_time_steps() -> st.SearchStrategy:
    """How a tick's time_usec follows the previous one's (resolved by the target, which
    knows it): ("step", µs) from it, clamped into the u64 (a tick on, repeated, reordered
    back a little, jumped anywhere), or ("at", µs) anywhere."""
    tick = st.just(("step", TICK_US))
    return st.one_of(
        tick, tick, tick,
        st.tuples(st.just("step"), st.sampled_from((0, -TICK_US, -2 * TICK_US, 20 * TICK_US))),
        st.tuples(st.just("step"), st.integers(-2_000_000, 2_000_000)),    # reorder, ±1 s edge
        st.tuples(st.just("step"), st.integers(-2**64, 2**64)),            # any jump
        st.tuples(st.just("at"), st.sampled_from(SPECIAL_TIMES_US)),
        st.tuples(st.just("at"), ints("uint64_t")))


def _rest_or_any(value) -> st.SearchStrategy:
    """A vehicle at rest's reading, or any float (NaN, inf, huge)."""
    return st.one_of(st.just(value), st.just(value), floats())


def _home_or_any(e7: int) -> st.SearchStrategy:
    """Home, a jump of up to ~10 km from it, or anything an int32 holds."""
    near = st.integers(-10**6, 10**6).map(lambda d: max(-2**31, min(2**31 - 1, e7 + d)))
    return st.one_of(st.just(e7), near, ints("int32_t"))


def hil_messages(mav) -> dict[str, st.SearchStrategy]:
    """HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION and BATTERY_STATUS with extreme but
    well-formed values (each field within its type; time_usec set by the target); ``mav``:
    the dialect module."""
    rest = {"xacc": 0.0, "yacc": 0.0, "zacc": -9.81, "xgyro": 0.0, "ygyro": 0.0, "zgyro": 0.0,
            "xmag": 0.21, "ymag": 0.015, "zmag": 0.43, "abs_pressure": 954.6,
            "diff_pressure": 0.0, "pressure_alt": 488.0, "temperature": 20.0}
    sensor = {n: _rest_or_any(v) for n, v in rest.items()}
    sensor.update(time_usec=st.just(0),
                  fields_updated=st.one_of(st.just(0x1FFF), st.just(0x3F), ints("uint32_t")))
    gps = {"time_usec": st.just(0),
           # fix 0 → 3 → 0: the fix comes and goes (and values no receiver sends)
           "fix_type": st.sampled_from((0, 0, 1, 2, 3, 3, 3, 3, 4, 6, 8, 255)),
           "lat": _home_or_any(HOME_E7[0]), "lon": _home_or_any(HOME_E7[1]),
           "alt": st.one_of(st.just(488_000), ints("int32_t")),
           "eph": st.one_of(st.just(80), ints("uint16_t")),
           "epv": st.one_of(st.just(120), ints("uint16_t")),
           "satellites_visible": st.one_of(st.just(12), ints("uint8_t"))}
    state = {"time_usec": st.just(0),
             "attitude_quaternion": st.one_of(st.just([1.0, 0.0, 0.0, 0.0]),
                                              st.lists(floats(), min_size=4, max_size=4)),
             "lat": _home_or_any(HOME_E7[0]), "lon": _home_or_any(HOME_E7[1])}
    battery = {"voltages": st.one_of(st.just([4000] * 4 + [65535] * 6),
                                     st.lists(ints("uint16_t"), min_size=10, max_size=10))}
    return {"HIL_SENSOR": message(mav.MAVLink_hil_sensor_message, sensor),
            "HIL_GPS": message(mav.MAVLink_hil_gps_message, gps),
            "HIL_STATE_QUATERNION": message(mav.MAVLink_hil_state_quaternion_message, state),
            "BATTERY_STATUS": message(mav.MAVLink_battery_status_message, battery)}


def hil_ticks(mav, max_ticks: int = 6) -> st.SearchStrategy:
    """A few simulator ticks: per tick (time step, [messages of its datagram]), HIL_SENSOR
    last as the simulator sends it, when there is one."""
    m = hil_messages(mav)
    maybe = {name: st.one_of(st.none(), s) for name, s in m.items()}
    tick = st.tuples(hil_time_steps(), maybe["HIL_GPS"], maybe["HIL_STATE_QUATERNION"],
                     maybe["BATTERY_STATUS"],
                     st.one_of(m["HIL_SENSOR"], m["HIL_SENSOR"], m["HIL_SENSOR"], st.none()))
    return st.lists(tick.map(lambda t: (t[0], [x for x in t[1:] if x is not None])),
                    min_size=1, max_size=max_ticks)


# ---- files ---------------------------------------------------------------------------------
json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats(allow_nan=False)
    | st.text(max_size=12),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                max_size=4),
    max_leaves=12)


def _paths(doc, prefix=()):
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _paths(v, prefix + (i,))


def _replace(doc, path, value):
    if not path:
        return doc if value is _DELETE else value
    doc = json.loads(json.dumps(doc))
    node = doc
    for k in path[:-1]:
        node = node[k]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


_DELETE = object()


def json_mutations(doc) -> st.SearchStrategy:
    """``doc`` with a few of its values replaced by arbitrary JSON, or removed."""
    paths = list(_paths(doc))

    def apply(edits):
        out = doc
        for i, value in edits:
            try:
                out = _replace(out, paths[i % len(paths)], value)
            except (KeyError, IndexError, TypeError):
                pass
        return out

    edit = st.tuples(st.integers(0, 10**6), st.one_of(json_values, st.just(_DELETE)))
    return st.lists(edit, min_size=1, max_size=3).map(apply)


def text_mutations(text: str) -> st.SearchStrategy:
    """``text`` with lines dropped, duplicated or with a token replaced."""
    lines = text.splitlines()
    token = st.one_of(st.sampled_from(["nan", "inf", "-inf", "1e999", "", "x", "-1", "0",
                                       "\t", "\"", "[", "]", "=", "9" * 30]),
                      st.text(max_size=8))

    def apply(edits):
        out = list(lines)
        for kind, i, tok in edits:
            if not out:
                out = [tok]
                continue
            j = i % len(out)
            if kind == 0:
                del out[j]
            elif kind == 1:
                out.insert(j, out[j])
            else:
                words = out[j].replace("\t", " \t ").split(" ")
                words[i % len(words)] = tok
                out[j] = " ".join(words).replace(" \t ", "\t")
        return "\n".join(out) + "\n"

    edit = st.tuples(st.integers(0, 2), st.integers(0, 10**6), token)
    return st.one_of(st.text(max_size=200), st.lists(edit, min_size=1, max_size=4).map(apply))


COMMON = mavlink2
