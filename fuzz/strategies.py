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
